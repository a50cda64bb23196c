"""The fast in-process simulator: the control core closed around point masses.

Each vehicle is a double integrator driven through the flight controller's
velocity-setpoint rule; it follows v_cmd ideally or with a first-order lag integrated
exactly over each period (docs/control-law.md, "The velocity-setpoint rule").
With a :class:`~swarm_ctl.sim.environment.SimEnvironment` the controller is told each
vehicle's estimate (truth plus the estimator's error) and wind pushes the masses; the
record keeps the truth (docs/simulation.md, "Noise and wind").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_ctl.control import ControlParams, Event, StepResult
from swarm_ctl.control.jit import kernel
from swarm_ctl.control.params import FloatArray
from swarm_ctl.control.plane import ComplexArray, to_complex
from swarm_ctl.control.target import Constant
from swarm_ctl.flight.legs import FORMATION_TIMEOUT, LegPlan, Route
from swarm_ctl.flight.tick import FormationTick
from swarm_ctl.safety.envelope import Envelope
from swarm_ctl.sim.environment import SimEnvironment

ProgressCallback = Callable[[float, float], None]
DAMPING_SOURCES = ("command", "measured")


@dataclass(frozen=True)
class SimResult:
    """A recorded run, sampled every output interval (plus the first and last step).

    t: (T,) times; pos, vel: (T,N,2) the vehicles' positions/velocities (the truth: with
    an environment the law is told them with the estimator's error); v_cmd: (T,N,2)
    setpoints; leader: (T,) leader row (−1 none); active: (T,N); alpha: (T,) rad;
    formation_error: (T,) metres (inf while a node is free); events: everything the
    core reported, at every step (not only at output samples); target: (T,2) where the
    target was; leg: (T,) the leg flown; legs: each leg's record
    (:meth:`~swarm_ctl.flight.legs.LegRecord.fields`); leg_params: each leg's parameters;
    true_error: (T,) the
    formation error of the true positions (each owner's offset from the leader against
    its node's; inf while a node is free): equal to the shape the law sees without an
    environment, the figure that matters under noise.
    """

    t: FloatArray
    pos: FloatArray
    vel: FloatArray
    v_cmd: FloatArray
    leader: NDArray[np.int64]
    active: NDArray[np.bool_]
    alpha: FloatArray
    formation_error: FloatArray
    events: tuple[Event, ...]
    params: ControlParams
    dt: float
    final_nodes: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    target: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    leg: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    legs: tuple[dict[str, Any], ...] = ()
    leg_params: tuple[ControlParams, ...] = ()
    true_error: FloatArray = field(default_factory=lambda: np.zeros(0))
    #: (time, row) of every estimator reset the environment made (each seen by a later
    #: tick), and how many resets the controller's estimate detected per row
    resets: tuple[tuple[float, int], ...] = ()
    resets_detected: FloatArray = field(default_factory=lambda: np.zeros(0))


@dataclass
class _Recorder:
    every: int
    t: list[float] = field(default_factory=list)
    pos: list[FloatArray] = field(default_factory=list)
    vel: list[FloatArray] = field(default_factory=list)
    v_cmd: list[FloatArray] = field(default_factory=list)
    leader: list[int] = field(default_factory=list)
    active: list[NDArray[np.bool_]] = field(default_factory=list)
    alpha: list[float] = field(default_factory=list)
    error: list[float] = field(default_factory=list)
    target: list[tuple[float, float]] = field(default_factory=list)
    leg: list[int] = field(default_factory=list)
    true_error: list[float] = field(default_factory=list)

    def add(
        self,
        t: float,
        pos: FloatArray,
        vel: FloatArray,
        v_cmd: FloatArray,
        leader: int,
        active: NDArray[np.bool_],
        alpha: float,
        error: float,
        target: tuple[float, float],
        leg: int,
        true_error: float,
    ) -> None:
        self.target.append(target)
        self.leg.append(leg)
        self.t.append(t)
        self.pos.append(pos.copy())
        self.vel.append(vel.copy())
        self.v_cmd.append(v_cmd.copy())
        self.leader.append(leader)
        self.active.append(active.copy())
        self.alpha.append(alpha)
        self.error.append(error)
        self.true_error.append(true_error)


def simulate(
    params: ControlParams,
    start: FloatArray,
    duration: float,
    dt: float,
    *,
    output_interval: float = 0.1,
    lag: float = 0.0,
    lead: float | None = None,
    damping: str = "command",
    drops: Mapping[int, float] | None = None,
    start_velocity: FloatArray | None = None,
    envelope: Envelope | None = None,
    altitudes: FloatArray | None = None,
    progress: ProgressCallback | None = None,
    legs: Sequence[LegPlan] | None = None,
    formation_timeout: float = FORMATION_TIMEOUT,
    environment: SimEnvironment | None = None,
) -> SimResult:
    """Fly N point masses from ``start`` (N,2) for ``duration`` seconds of simulated time.

    damping: which velocity the core's damping terms see — ``"command"`` (v_cmd, the
    default and what the flight controller does) or ``"measured"`` (for comparison).
    lead: how far ahead the law looks (p + lead·v, see :class:`FormationTick`); None:
    ``lag``, the controller knowing its vehicles' time constant as ``fly`` does.
    drops: vehicle row → the time it is lost; from then on it is inactive and coasts to
    a stop (as if hovering after a failsafe), still physically present.
    envelope: the safety envelope every setpoint passes, as in ``fly`` (None: the bare
    law), with each vehicle flying at ``altitudes`` (default: all at 0).
    progress: called as progress(t, duration) about a hundred times per run.
    legs: the legs flown in turn (:mod:`swarm_ctl.flight.legs`, ``params`` is then the
    first one's); None: one leg to the fixed ``params.target``. After the last leg's
    hold the swarm stays with its target until ``duration``.
    environment: estimator noise, resets and wind (None: exact states, still air).
    """
    if damping not in DAMPING_SOURCES:
        raise ValueError(f"damping must be one of {DAMPING_SOURCES}, not {damping!r}")
    if dt <= 0 or duration < 0 or lag < 0:
        raise ValueError("dt must be > 0, duration and lag >= 0")
    if legs is None:
        legs = (LegPlan(0, params, Constant(params.target), 0.0, False),)
    route = Route(tuple(legs), formation_timeout)
    tick = FormationTick(legs[0].params, envelope, dt, lead=lag if lead is None else lead)
    n = start.shape[0]
    alt = np.zeros(n) if altitudes is None else np.asarray(altitudes, dtype=np.float64)
    no_climb = np.zeros(n)
    pos = np.array(start, dtype=np.float64)
    vel = np.zeros((n, 2)) if start_velocity is None else np.array(start_velocity, float)
    v_cmd = vel.copy()
    # complex views share memory with the (N,2) arrays the core and the recorder see
    z, v, vc = to_complex(pos), to_complex(vel), to_complex(v_cmd)
    drop_at = np.full(n, np.inf)
    for row, when in (drops or {}).items():
        drop_at[row] = when
    dropping = bool(np.isfinite(drop_at).any())
    active = np.ones(n, dtype=np.bool_)
    steps = math.floor(duration / dt + 1e-9)
    rec = _Recorder(every=max(1, round(output_interval / dt)))
    decay = math.exp(-dt / lag) if lag > 0 else 0.0
    events: list[Event] = []
    report_every = max(1, steps // 100)
    damp_source = None if damping == "command" else vel
    env = environment
    for k in range(steps + 1):
        t = k * dt
        if dropping:
            active = t < drop_at
        target = route.target(t)
        told_pos, told_vel = (pos, vel) if env is None else env.told(pos, vel)
        damp = damp_source if damp_source is None or env is None else told_vel
        out = tick.step(
            t, told_pos, alt, v_cmd, no_climb, no_climb, active, told_vel, damp, target=target
        )
        res = out.law
        if res.events:
            events.extend(res.events)
        if k % rec.every == 0 or k == steps:
            aim = route.target_position(t)
            true_err = res.formation_error if env is None else shape_error(res, pos)
            rec.add(
                t, pos, vel, v_cmd, res.leader, active, res.alpha, res.formation_error,
                aim, route.index, true_err,
            )  # fmt: skip
        # the legs are the controller's: it judges them on what it is told
        lead_pos = told_pos[res.leader] if res.leader >= 0 else None
        if route.update(t, res, lead_pos, tick.memory.formed) == "next":
            leg = route.leg
            events.extend(
                tick.begin_leg(leg.params, t, told_pos, active, leg.keep_leader, route.target(t))
            )
        if k == steps:
            break
        v_cmd[:] = out.v
        if dropping:
            vc[~active] *= decay  # a dropped vehicle is told nothing and slows down
        if env is None:
            advance(z, v, vc, dt, lag, decay)
        else:
            pushed = env.command(v_cmd, vel, lag, dt)
            advance(z, v, to_complex(pushed), dt, lag, decay)
            env.step(t + dt, dt)
        if progress is not None and k % report_every == 0:
            progress(t, duration)
    if progress is not None:
        progress(duration, duration)
    return SimResult(
        t=np.asarray(rec.t),
        pos=np.asarray(rec.pos),
        vel=np.asarray(rec.vel),
        v_cmd=np.asarray(rec.v_cmd),
        leader=np.asarray(rec.leader, dtype=np.int64),
        active=np.asarray(rec.active),
        alpha=np.asarray(rec.alpha),
        formation_error=np.asarray(rec.error),
        events=tuple(events),
        params=params,
        dt=dt,
        final_nodes=res.nodes,
        target=np.asarray(rec.target, dtype=np.float64).reshape(-1, 2),
        leg=np.asarray(rec.leg, dtype=np.int64),
        legs=tuple(route.summary()),
        leg_params=tuple(leg.params for leg in legs),
        true_error=np.asarray(rec.true_error),
        resets=() if env is None else tuple(env.reset_times),
        resets_detected=tick.estimate.resets.copy(),
    )


def shape_error(res: StepResult, pos: FloatArray) -> float:
    """The largest distance of a node's owner from where its node sits relative to the
    leader, in true positions (inf while a node is free, as the law's error)."""
    if not math.isfinite(res.formation_error) or res.leader < 0:
        return res.formation_error
    owners = np.flatnonzero(res.node_of >= 0)
    if owners.size == 0:
        return 0.0
    offsets = res.nodes[res.node_of[owners]] - res.nodes[res.leader_node]
    true = pos[owners] - pos[res.leader]
    return float(np.max(np.hypot(*(true - offsets).T)))


@kernel
def advance(
    z: ComplexArray, v: ComplexArray, vc: ComplexArray, dt: float, lag: float, decay: float
) -> None:
    """Exact motion over one period for a constant setpoint, in place: ideal (v = v_cmd)
    or first-order lag τ v̇ = v_cmd − v (decay = e^(−dt/τ))."""
    for i in range(z.shape[0]):
        if lag <= 0.0:
            z[i] += vc[i] * dt
            v[i] = vc[i]
        else:
            gap = v[i] - vc[i]
            z[i] += vc[i] * dt + gap * (lag * (1.0 - decay))
            v[i] = vc[i] + gap * decay
