"""The fast in-process simulator: the control core closed around point masses.

Each vehicle is the double integrator of DESIGN.md driven through the same
velocity-setpoint rule the flight controller uses: every control period dt the core
computes u from the *measured* positions and the *commanded* velocities, and
:func:`~swarm_ctl.control.velocity_setpoint` turns it into v_cmd. The vehicle then
follows v_cmd either ideally (``lag = 0``: v = v_cmd, the pure double integrator) or
with a first-order lag ``τ v̇ = v_cmd − v`` like PX4's velocity loop. The lag is
integrated exactly over the period (zero-order hold on v_cmd), so the step size only
sets the control rate, not the accuracy of the vehicle model.

``drops`` maps a vehicle row to the time it is lost: from then on it is inactive and
coasts to a stop (as if hovering after a failsafe), still physically present.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from swarm_ctl.control import Controller, ControlParams, Event, velocity_setpoint
from swarm_ctl.control.params import FloatArray

ProgressCallback = Callable[[float, float], None]
DAMPING_SOURCES = ("command", "measured")


@dataclass(frozen=True)
class SimResult:
    """A recorded run, sampled every output interval (plus the first and last step).

    t: (T,) times; pos, vel: (T,N,2) measured positions/velocities; v_cmd: (T,N,2)
    setpoints; leader: (T,) leader row (−1 none); active: (T,N); alpha: (T,) rad;
    formation_error: (T,) metres (inf while a node is free); events: everything the
    core reported, at every step (not only at output samples).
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
    ) -> None:
        self.t.append(t)
        self.pos.append(pos.copy())
        self.vel.append(vel.copy())
        self.v_cmd.append(v_cmd.copy())
        self.leader.append(leader)
        self.active.append(active.copy())
        self.alpha.append(alpha)
        self.error.append(error)


def simulate(
    params: ControlParams,
    start: FloatArray,
    duration: float,
    dt: float,
    *,
    output_interval: float = 0.1,
    lag: float = 0.0,
    damping: str = "command",
    drops: Mapping[int, float] | None = None,
    start_velocity: FloatArray | None = None,
    progress: ProgressCallback | None = None,
) -> SimResult:
    """Fly N point masses from ``start`` (N,2) for ``duration`` seconds of simulated time.

    damping: which velocity the core's damping terms see — ``"command"`` (v_cmd, the
    default and what the flight controller does) or ``"measured"`` (for comparison).
    progress: called as progress(t, duration) about a hundred times per run.
    """
    if damping not in DAMPING_SOURCES:
        raise ValueError(f"damping must be one of {DAMPING_SOURCES}, not {damping!r}")
    if dt <= 0 or duration < 0 or lag < 0:
        raise ValueError("dt must be > 0, duration and lag >= 0")
    ctrl = Controller(params)
    mem = ctrl.initial_memory()
    n = start.shape[0]
    pos = np.array(start, dtype=np.float64)
    vel = np.zeros((n, 2)) if start_velocity is None else np.array(start_velocity, float)
    v_cmd = vel.copy()
    active = np.ones(n, dtype=np.bool_)
    drop_at = np.full(n, np.inf)
    for row, when in (drops or {}).items():
        drop_at[row] = when
    steps = math.floor(duration / dt + 1e-9)
    rec = _Recorder(every=max(1, round(output_interval / dt)))
    decay = math.exp(-dt / lag) if lag > 0 else 0.0
    events: list[Event] = []
    tick = max(1, steps // 100)
    for k in range(steps + 1):
        t = k * dt
        active = t < drop_at
        damp_vel = v_cmd if damping == "command" else vel
        res, mem = ctrl.step(mem, pos, damp_vel, active, t)
        if res.events:
            events.extend(res.events)
        if k % rec.every == 0 or k == steps:
            rec.add(t, pos, vel, v_cmd, res.leader, active, res.alpha, res.formation_error)
        if k == steps:
            break
        v_cmd = velocity_setpoint(v_cmd, res.u, dt, params)
        v_cmd[~active] *= decay  # a dropped vehicle is told nothing and slows down
        pos, vel = _advance(pos, vel, v_cmd, dt, lag, decay)
        if progress is not None and k % tick == 0:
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
    )


def _advance(
    pos: FloatArray, vel: FloatArray, v_cmd: FloatArray, dt: float, lag: float, decay: float
) -> tuple[FloatArray, FloatArray]:
    """Exact motion over one period for a constant setpoint: ideal or first-order lag."""
    if lag <= 0.0:
        return pos + v_cmd * dt, v_cmd.copy()
    gap = vel - v_cmd
    return pos + v_cmd * dt + gap * (lag * (1.0 - decay)), v_cmd + gap * decay
