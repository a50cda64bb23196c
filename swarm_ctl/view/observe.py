"""What the mission's control law makes of vehicles it does not fly: ``watch`` and ``replay``.

The law runs on the telemetry exactly as in ``fly`` but commands nothing: the leader,
the virtual nodes, α, the formation error and the force-field terms it would act on.
Damping uses the measured velocities (or the setpoints a flight log recorded), since
no setpoint of ours is being flown. The observer flies the mission's legs as it is
told (:meth:`FormationObserver.begin_leg`, the target of each step): ``replay`` knows
from the log when each leg began; ``watch`` cannot, and shows the first leg.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from swarm_ctl.control import Controller, ControllerMemory, StepResult
from swarm_ctl.control.target import TargetState
from swarm_ctl.mavlink.fleet import BoolArray, FleetState, FloatArray
from swarm_ctl.mission import Mission
from swarm_ctl.view.snapshot import SwarmSnapshot, vehicle_views

#: A vehicle below this height above home is on the ground, not in the formation.
AIRBORNE_ALT = 1.0


class FormationObserver:
    """The mission's law stepped on observed telemetry, one step per call."""

    def __init__(self, mission: Mission, vehicle_ids: Sequence[int]) -> None:
        self.mission = mission
        self.vehicle_ids = vehicle_ids
        self.params = mission.control_params
        self.controller = Controller(mission.control_params)
        self.memory: ControllerMemory = self.controller.initial_memory()
        self.last: StepResult | None = None
        self.leg = 0  # the leg of the mission's route the law flies
        self.target: TargetState | None = None  # given at the last step (None: fixed)

    def in_formation(self, fleet: FleetState, now: float) -> BoolArray:
        """Heard within the link timeout, armed and airborne: the law counts these."""
        heard = fleet.link_ok(now, self.mission.flight.link_timeout)
        return heard & fleet.armed & (np.nan_to_num(fleet.alt) > AIRBORNE_ALT)

    def step(
        self,
        fleet: FleetState,
        now: float,
        damping: FloatArray | None = None,
        target: TargetState | None = None,
    ) -> StepResult:
        """The law at ``now`` on ``fleet``; damping on ``damping`` (default: measured),
        toward ``target`` (default: the leg's fixed target)."""
        active = self.in_formation(fleet, now)
        vel = np.nan_to_num(fleet.vel) if damping is None else damping
        self.target = target
        self.last, self.memory = self.controller.step(
            self.memory, fleet.pos, vel, active, now, target
        )
        return self.last

    def begin_leg(
        self, leg: int, fleet: FleetState, now: float, target: TargetState | None = None
    ) -> None:
        """Fly leg ``leg`` from now on, as the flight did (``Flight._leg_step``): its
        parameters, the leader chosen again for its target unless the leg keeps it.
        Attributes are replaced, never mutated, so a shallow copy stays a checkpoint."""
        self.leg = leg
        self.params = self.mission.leg_params(leg)
        self.controller = Controller(self.params)
        self.memory, _ = self.controller.begin_leg(
            self.memory,
            fleet.pos,
            self.in_formation(fleet, now),
            now,
            self.mission.route[leg].keep_leader,
            target,
        )
        self.target = target

    def snapshot(
        self,
        fleet: FleetState,
        now: float,
        phase: str,
        message: str = "",
        v_cmd: FloatArray | None = None,
        drops: Mapping[int, str] | None = None,
    ) -> SwarmSnapshot:
        """The swarm now, with what the law made of it at its last step."""
        aim = self.target
        return vehicle_views(
            fleet,
            self.vehicle_ids,
            now=now,
            link_timeout=self.mission.flight.link_timeout,
            phase=phase,
            law=self.last,
            target=self.params.target if aim is None else _pair(aim.position),
            drops=drops or {},
            message=message,
            v_cmd=v_cmd,
            target_velocity=(0.0, 0.0) if aim is None else _pair(aim.velocity),
            leg=self.leg,
            legs=len(self.mission.route),
        )


def _pair(xy: FloatArray) -> tuple[float, float]:
    return float(xy[0]), float(xy[1])
