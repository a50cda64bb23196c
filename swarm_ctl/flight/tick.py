"""One control period, from telemetry to the setpoints that may be sent: pure, no I/O.

``fly`` runs it on MAVLink telemetry and ``simulate`` on point masses, so both fly the
same tick: the control law, the velocity-setpoint rule, then the safety envelope. What
still differs between them is written in docs/simulation.md.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from swarm_ctl.control import Controller, ControllerMemory, ControlParams, Event, StepResult
from swarm_ctl.control import velocity_setpoint as integrate_setpoint
from swarm_ctl.control.estimator import VehicleEstimate
from swarm_ctl.control.target import TargetState
from swarm_ctl.flight.predict import Predictor
from swarm_ctl.safety import envelope
from swarm_ctl.safety.envelope import Envelope, EnvelopeResult

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

ALT_GAIN = 1.0  # 1/s, altitude hold: vz = k·(alt* − alt), clipped to max_climb
HOLD_GAIN = 0.5  # 1/s, horizontal position hold while climbing
CLIMB_DONE = 0.5  # m from the mission altitude: the climb is over


class TickResult(NamedTuple):
    """What one formation period computed (a NamedTuple: one is built every period)."""

    law: StepResult  # the control law's step: u, terms, nodes, leader, α, events
    v: FloatArray  # (N,2) horizontal setpoints that may be sent, east/north m/s
    vz: FloatArray  # (N,) climb rates that may be sent, up positive
    envelope: EnvelopeResult | None  # what the envelope changed (None: no envelope)


class FormationTick:
    """The control law, its memory and the envelope of one mission, stepped per period.

    ``lead`` is the vehicles' velocity time constant τ: the law acts on where each
    vehicle is going (:class:`~swarm_ctl.flight.predict.Predictor`), not on the position
    it has left behind (docs/control-law.md, "Acting on where the vehicles are going").
    """

    def __init__(
        self, params: ControlParams, env: Envelope | None, dt: float, lead: float = 0.0
    ) -> None:
        self.params = params
        self.envelope = env
        self.dt = dt
        self.predictor = Predictor(lead, dt)
        self.controller = Controller(params)
        self.memory: ControllerMemory = self.controller.initial_memory()
        #: the law's view of every vehicle: reported states with estimator resets
        #: re-anchored (swarm_ctl.control.estimator)
        self.estimate = VehicleEstimate(params.max_accel)

    def step(
        self,
        t: float,
        pos: FloatArray,
        alt: FloatArray,
        v_prev: FloatArray,
        vz_request: FloatArray,
        vz_prev: FloatArray,
        active: BoolArray,
        vel: FloatArray | None = None,
        damping_velocity: FloatArray | None = None,
        delay: FloatArray | None = None,
        target: TargetState | None = None,
        sample_time: FloatArray | None = None,
    ) -> TickResult:
        """Setpoints for every vehicle at time ``t`` from measured ``pos``, ``vel``, ``alt``.

        ``v_prev``/``vz_prev`` are the setpoints sent last period: the law damps on
        ``v_prev`` (see docs/control-law.md) unless ``damping_velocity`` is given, the
        setpoint rule integrates from it, and the envelope limits the change from it.
        The law sees the predicted positions (``vel`` None: ``pos``; ``delay`` (N,): each
        vehicle's sample age plus round trip, None: no delay) of the controller's
        estimate (``sample_time`` (N,): when each row was sampled, None: all now);
        the envelope judges the measured ``pos``, never a filtered one. ``target``: the
        target now (None: the fixed ``params.target``); the law sees it where it will be
        as far ahead as the vehicles, p_t + τ·v_t.
        """
        damping = v_prev if damping_velocity is None else damping_velocity
        self.predictor.record(v_prev)
        seen, seen_vel = self.estimate.update(t, pos, v_prev if vel is None else vel, sample_time)
        ahead = self.predictor.predict(seen, None if vel is None else seen_vel, delay)
        target = self.predictor.predict_target(target)
        law, self.memory = self.controller.step(self.memory, ahead, damping, active, t, target)
        v = integrate_setpoint(v_prev, law.u, self.dt, self.params)
        if self.envelope is None:
            return TickResult(law, v, vz_request, None)
        out = envelope.apply(self.envelope, pos, alt, v, vz_request, v_prev, vz_prev, self.dt)
        return TickResult(law, out.v, out.vz, out)

    def begin_leg(
        self,
        params: ControlParams,
        t: float,
        pos: FloatArray,
        active: BoolArray,
        keep_leader: bool,
        target: TargetState | None = None,
    ) -> tuple[Event, ...]:
        """Fly the next leg's ``params`` from now on: the leader chosen again for its
        target (or kept), the formation to be reached anew. The setpoints and the
        predictor's record go on unchanged, so the switch is no jump in what is sent."""
        self.params = params
        self.controller = Controller(params)
        self.memory, events = self.controller.begin_leg(
            self.memory, pos, active, t, keep_leader, target
        )
        return events


def altitude_rate(alt_setpoint: FloatArray, alt: FloatArray, max_climb: float) -> FloatArray:
    """Climb rates that hold each vehicle's altitude (unknown altitude: no climb)."""
    error = np.nan_to_num(alt_setpoint - alt)
    return np.clip(ALT_GAIN * error, -max_climb, max_climb)


def position_hold(hold_xy: FloatArray, pos: FloatArray) -> FloatArray:
    """Horizontal setpoints that keep each vehicle over ``hold_xy`` while it climbs."""
    return HOLD_GAIN * np.nan_to_num(hold_xy - pos)


def climbed(alt_setpoint: FloatArray, alt: FloatArray, active: BoolArray) -> bool:
    """Every active vehicle is within :data:`CLIMB_DONE` of its altitude."""
    return bool(np.all(np.abs(alt - alt_setpoint)[active] < CLIMB_DONE))
