"""Eq. 21 for every vehicle, its saturation, and the velocity-setpoint rule.

The damping terms use the velocity the caller passes, which is the commanded one: the
vehicles' velocity lag then stays out of the damping loop (docs/control-law.md, "The
velocity-setpoint rule", gives the stability argument and maps every equation to code).
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from swarm_ctl.control.assignment import (
    INACTIVE,
    BranchArray,
    assign_kernel,
    node_attraction_kernel,
)
from swarm_ctl.control.fields import (
    _approach_error,
    _orientation,
    _target_attraction,
    escape_kernel,
    obstacle_kernel,
    repulsion_kernel,
    yield_kernel,
)
from swarm_ctl.control.geometry import (
    ObstacleSet,
    leader_node,
    leader_node_index,
    line_direction,
    node_positions,
)
from swarm_ctl.control.jit import kernel
from swarm_ctl.control.leader import LeaderChanged, LeaderMemory, hand_over, update_leader
from swarm_ctl.control.params import (
    P_APPROACH_X,
    P_APPROACH_Y,
    P_CENTRED,
    P_K_ADVANCE,
    P_K_FREE,
    P_K_HOLD,
    P_K_OBS1,
    P_K_OBS2,
    P_K_ORIENT,
    P_K_REP1,
    P_K_REP2,
    P_K_ROT,
    P_K_TARGET,
    P_KD_NODE,
    P_KD_OBS,
    P_KD_REP,
    P_KD_TARGET,
    P_MAX_ACCEL,
    P_OBS_RANGE,
    P_RADIAL,
    P_REACH,
    P_REP_RADIUS,
    P_SPACING,
    P_TARGET_VX,
    P_TARGET_VY,
    P_TARGET_X,
    P_TARGET_Y,
    P_TURN_X,
    P_TURN_Y,
    ControlParams,
    FloatArray,
    pack,
)
from swarm_ctl.control.plane import ComplexArray, to_complex, to_xy
from swarm_ctl.control.target import TargetState

BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

TERMS = ("node", "repulsion", "obstacle", "rotation", "target", "orientation")
#: The formation counts as reached when every node is owned by a robot within this
#: fraction of d of it, and as lost again beyond twice that (hysteresis).
FORMATION_TOLERANCE = 0.1
#: ... and only once that has held for this long [s]: robots passing through their
#: nodes on the way in (the line still braking behind the leader) are not a formation.
FORMATION_DWELL = 2.0


@dataclass(frozen=True)
class FormationReached:
    """Every node is taken, each owner within ``FORMATION_TOLERANCE·d`` of its node."""

    t: float


@dataclass(frozen=True)
class FormationLost:
    """The formation error rose above twice the tolerance (or a node became free)."""

    t: float


Event = LeaderChanged | FormationReached | FormationLost


@dataclass(frozen=True)
class ControllerMemory:
    """Everything the controller remembers between steps (replaced, never mutated)."""

    leader: LeaderMemory = field(default_factory=LeaderMemory)
    formed: bool = False
    within_since: float = math.inf  # start of the current run of error ≤ tolerance


class StepResult(NamedTuple):
    """The outcome of one control step for N vehicles (a NamedTuple: built every step,
    and a frozen dataclass costs several µs to construct).

    u: (N,2) saturated total control input (acceleration); zeros for dropped vehicles.
    terms: name → (N,2) unsaturated field terms (see :data:`TERMS`); obstacle includes
        its damping, target includes the leader's damping.
    nodes: (N_active,2) virtual nodes in line order; ``nodes[leader_node]`` is p_l.
    node_of: (N,) node whose active circle each vehicle is in, −1 if none.
    branch: (N,) Algorithm 1 branch code (see :mod:`swarm_ctl.control.assignment`).
    leader: row index of the leader (−1 if no vehicle is active).
    alpha: α = ∠(p_l − p_t, p_β − p_t) [rad].
    formation_error: max distance of a node from the robot owning it; inf if a node is
        free.
    events: leader changes and formation reached/lost during this step.
    """

    u: FloatArray
    terms: Mapping[str, FloatArray]
    nodes: FloatArray
    node_of: IntArray
    branch: BranchArray
    leader: int
    leader_node: int
    alpha: float
    formation_error: float
    events: tuple[Event, ...]


def saturate(vec: FloatArray, limit: float) -> FloatArray:
    """Scale each (N,2) row down to norm ≤ limit, keeping its direction."""
    z = to_complex(vec).copy()
    saturate_kernel(z, limit)
    return to_xy(z)


@kernel
def saturate_kernel(z: ComplexArray, limit: float) -> None:
    """:func:`saturate` in place on complex vectors."""
    for i in range(z.shape[0]):
        norm = abs(z[i])
        if norm > limit:
            z[i] *= limit / norm


_TERM_ROW = {name: row for row, name in enumerate(TERMS)}


class Terms(Mapping[str, FloatArray]):
    """Field terms per vehicle as (N,2) views of one (6, N) complex array (rows in
    :data:`TERMS` order); terms that did not act are zero rows."""

    def __init__(self, rows: ComplexArray) -> None:
        self._rows = rows

    def __getitem__(self, name: str) -> FloatArray:
        return to_xy(self._rows[_TERM_ROW[name]])  # KeyError for unknown names

    def __iter__(self) -> Iterator[str]:
        return iter(TERMS)

    def __len__(self) -> int:
        return len(TERMS)


def velocity_setpoint(
    v_cmd_prev: FloatArray, u: FloatArray, dt: float, params: ControlParams
) -> FloatArray:
    """The velocity setpoint sent to the vehicles: integrate the model, then saturate.

    v_cmd = sat_vmax(v_cmd_prev + sat_amax(u)·dt). v_cmd_prev is the previous
    *setpoint* (the controller's model state, not the measured velocity), so the
    setpoint is continuous, its rate never exceeds max_accel and its norm never
    exceeds max_speed; initialise it with the measured velocity when a vehicle joins.
    """
    v = to_complex(v_cmd_prev).copy()
    setpoint_kernel(v, to_complex(u), dt, params.max_accel, params.max_speed)
    return to_xy(v)


@kernel
def setpoint_kernel(
    v_cmd: ComplexArray, u: ComplexArray, dt: float, max_accel: float, max_speed: float
) -> None:
    """:func:`velocity_setpoint` in place on the complex setpoints ``v_cmd``."""
    for i in range(v_cmd.shape[0]):
        accel = u[i]
        norm = abs(accel)
        if norm > max_accel:
            accel *= max_accel / norm
        v = v_cmd[i] + accel * dt
        speed = abs(v)
        v_cmd[i] = v * (max_speed / speed) if speed > max_speed else v


class Controller:
    """The control law bound to one parameter set (obstacles compiled once).

    :meth:`step` is pure: same inputs, same outputs; memory goes in and comes out.
    """

    def __init__(self, params: ControlParams) -> None:
        leader_node_index(params.shape, 1)  # validates the shape early
        if params.repulsion_damping not in ("relative", "radial"):
            raise ValueError(
                f"repulsion_damping must be 'relative' or 'radial', "
                f"not {params.repulsion_damping!r}"
            )
        self.params = params
        self.obstacles = ObstacleSet(params.obstacles)
        self._packed = pack(params)

    def initial_memory(self) -> ControllerMemory:
        """Memory before the first step (no leader yet: the first step elects one)."""
        return ControllerMemory()

    def warm_up(self) -> None:
        """Load (or, on a machine's first run, compile) every kernel a step and the
        setpoint rule use, on a throw-away state.

        numba compiles on first call; a flight controller must not discover that in
        the middle of its 20 Hz loop (a 10 s stall is an offboard-loss failsafe on
        every vehicle), so ``fly`` runs this in a worker thread before it opens any
        link. Once loaded, it costs one step.
        """
        pos = np.array([[0.0, 0.0], [1.0, 1.0]])
        res, _ = self.step(self.initial_memory(), pos, np.zeros((2, 2)), np.ones(2, bool), 0.0)
        velocity_setpoint(np.zeros((2, 2)), res.u, 0.05, self.params)

    def step(
        self,
        memory: ControllerMemory,
        pos: FloatArray,
        vel: FloatArray,
        active: BoolArray,
        t: float,
        target: TargetState | None = None,
    ) -> tuple[StepResult, ControllerMemory]:
        """One control step for all vehicles.

        pos: (N,2) measured positions [m, x east, y north]; NaN rows = unknown.
        vel: (N,2) the velocities the damping terms use: the commanded ones (see
            :func:`velocity_setpoint`). active: (N,) bool. t: time [s] (given, never read).
        target: the target now (position and velocity); None: the fixed
            ``params.target`` with velocity zero, the paper's case.
        Returns the result and the new memory (the old one is left untouched).
        """
        z, v, active = _sanitise(pos, vel, active)
        packed, aim = self._packed, self.params.target
        if target is not None:
            packed = self._packed.copy()
            packed[P_TARGET_X], packed[P_TARGET_Y] = target.position
            packed[P_TARGET_VX], packed[P_TARGET_VY] = target.velocity
            aim = (float(target.position[0]), float(target.position[1]))
        lmem, events = update_leader(memory.leader, z, active, t, self.params, aim)
        leader = lmem.leader
        if leader < 0:
            return _idle(z.shape[0]), ControllerMemory(lmem, False)
        obstacles = self.obstacles
        rows, node_of, branch, error, alpha, n_nodes, lead_node = law_kernel(
            z, v, active, leader, packed,
            obstacles.centers, obstacles.radii, obstacles.seg_a, obstacles.seg_ab, obstacles.inv_ab,
        )  # fmt: skip
        formed, since, fevents = _formation_events(memory, error, t, self.params)
        if lmem is memory.leader and formed == memory.formed and since == memory.within_since:
            new_memory = memory
        else:
            new_memory = ControllerMemory(lmem, formed, since)
        result = StepResult(
            u=to_xy(rows[ROW_U]),
            terms=Terms(rows[: len(TERMS)]),
            nodes=to_xy(rows[ROW_NODES, :n_nodes]),
            node_of=node_of,
            branch=branch,
            leader=leader,
            leader_node=lead_node,
            alpha=alpha,
            formation_error=error,
            events=events + fevents,
        )
        return result, new_memory

    def begin_leg(
        self,
        memory: ControllerMemory,
        pos: FloatArray,
        active: BoolArray,
        t: float,
        keep_leader: bool,
        target: TargetState | None = None,
    ) -> tuple[ControllerMemory, tuple[Event, ...]]:
        """The memory a new leg (this controller's parameters) starts from: unformed,
        and the leader chosen again by the paper's rule, closest to the new target
        (``target``, else ``params.target``), unless ``keep_leader``; a change is a
        ``LeaderChanged`` with reason ``"leg"``."""
        z, _, active = _sanitise(pos, np.zeros_like(pos), active)
        aim = self.params.target
        if target is not None:
            aim = (float(target.position[0]), float(target.position[1]))
        lmem, events = hand_over(memory.leader, z, active, t, aim, keep_leader)
        return ControllerMemory(lmem, False), events


#: Rows of the kernel's output block after the six terms.
ROW_U, ROW_NODES = len(TERMS), len(TERMS) + 1


@kernel
def law_kernel(
    z: ComplexArray,
    v: ComplexArray,
    active: BoolArray,
    leader: int,
    packed: FloatArray,
    centers: ComplexArray,
    radii: FloatArray,
    seg_a: ComplexArray,
    seg_ab: ComplexArray,
    inv_ab: ComplexArray,
) -> tuple[ComplexArray, IntArray, BranchArray, float, float, int, int]:
    """Eq. 21 for every vehicle, given the leader; ``packed`` is :func:`pack`'s vector.

    Returns (rows, node_of, branch, formation error, α, n_nodes, leader's node) where
    rows is one (8, N) block: the six terms in :data:`TERMS` order, then u, then the
    nodes (first n_nodes entries) — one array to hand back instead of eight.
    """
    n = z.shape[0]
    n_nodes = 0
    for i in range(n):
        n_nodes += active[i]
    lead_node = leader_node(packed[P_CENTRED] > 0.5, n_nodes)  # eq. 4–6
    zl, vl = z[leader], v[leader]
    zt = complex(packed[P_TARGET_X], packed[P_TARGET_Y])
    vt = complex(packed[P_TARGET_VX], packed[P_TARGET_VY])  # zero: the paper's fixed target
    a = complex(packed[P_APPROACH_X], packed[P_APPROACH_Y])
    turn = complex(packed[P_TURN_X], packed[P_TURN_Y])
    direction = line_direction(zl, zt, a, packed[P_REACH], turn)  # n_ld (eq. 2–4)
    rows = np.zeros((ROW_NODES + 1, n), dtype=np.complex128)
    nodes = rows[ROW_NODES, :n_nodes]
    nodes[:] = node_positions(zl, direction * packed[P_SPACING], n_nodes, lead_node)
    node_of = np.empty(n, dtype=np.int64)
    branch = np.empty(n, dtype=np.int8)
    goal = np.empty(n, dtype=np.int64)
    occupied = np.empty(n_nodes, dtype=np.bool_)
    error = assign_kernel(
        z, active, leader, zl, direction, lead_node, packed[P_SPACING],
        node_of, branch, goal, occupied,
    )  # fmt: skip
    node_attraction_kernel(
        z, v, branch, goal, nodes, vl,
        packed[P_K_HOLD], packed[P_K_ADVANCE], packed[P_K_FREE], packed[P_KD_NODE], rows[0],
    )  # fmt: skip
    receivers = active.copy()
    receivers[leader] = False
    normals = np.empty(n, dtype=np.complex128)
    repulsion_kernel(
        z, v, receivers, packed[P_REP_RADIUS],
        packed[P_K_REP1], packed[P_K_REP2], packed[P_KD_REP], packed[P_RADIAL] > 0.5, rows[1],
    )  # fmt: skip
    obstacle_kernel(
        z, v, active, centers, radii, seg_a, seg_ab, inv_ab,
        packed[P_OBS_RANGE], packed[P_K_OBS1], packed[P_K_OBS2], packed[P_KD_OBS], packed[P_K_ROT],
        rows[2], rows[3], normals,
    )  # fmt: skip
    escape_kernel(rows[0], rows[3], receivers)
    yield_kernel(rows[1], normals, receivers)
    rows[4, leader] = _target_attraction(  # damping on v_l − v_t (eq. 10)
        zl, vl - vt, zt, packed[P_K_TARGET], packed[P_KD_TARGET], packed[P_REACH]
    )
    rows[5, leader] = _orientation(zl, zt, a, packed[P_K_ORIENT])
    u = rows[ROW_U]
    for i in range(n):
        u[i] = rows[0, i] + rows[1, i] + rows[2, i] + rows[3, i] + rows[4, i] + rows[5, i]
    saturate_kernel(u, packed[P_MAX_ACCEL])
    alpha = _approach_error(zl, zt, a, packed[P_REACH])
    return rows, node_of, branch, error, alpha, n_nodes, lead_node


def _sanitise(
    pos: FloatArray, vel: FloatArray, active: BoolArray
) -> tuple[ComplexArray, ComplexArray, BoolArray]:
    """Coerce inputs to complex; vehicles with unknown (non-finite) position are
    dropped and moved far away from everything so they neither count nor repel."""
    z = to_complex(pos)
    v = to_complex(vel)
    active = np.ascontiguousarray(active, dtype=np.bool_)  # one array type: one compile
    if cmath.isfinite(np.vdot(z, v)):  # any NaN/inf in either makes the sum non-finite
        return z, v, active
    bad = ~np.isfinite(z)
    z = z.copy()
    z[bad] = 1e9 + 1e7 * np.arange(int(bad.sum()))
    v = np.where(np.isfinite(v), v, 0.0)
    return z, v, active & ~bad


def _idle(n: int) -> StepResult:
    return StepResult(
        u=np.zeros((n, 2)),
        terms=Terms(np.zeros((len(TERMS), n), dtype=np.complex128)),
        nodes=np.zeros((0, 2)),
        node_of=np.full(n, -1, dtype=np.int64),
        branch=np.full(n, INACTIVE, dtype=np.int8),
        leader=-1,
        leader_node=-1,
        alpha=0.0,
        formation_error=math.inf,
        events=(),
    )


def _formation_events(
    memory: ControllerMemory, error: float, t: float, params: ControlParams
) -> tuple[bool, float, tuple[Event, ...]]:
    """(formed, within_since, events): reached after FORMATION_DWELL within tolerance,
    lost beyond twice the tolerance."""
    tol = FORMATION_TOLERANCE * params.spacing
    if memory.formed:
        if error > 2.0 * tol:
            return False, math.inf, (FormationLost(t),)
        return True, memory.within_since, ()
    if not error <= tol:
        return False, math.inf, ()
    since = min(memory.within_since, t)
    if t - since >= FORMATION_DWELL - 1e-9:
        return True, since, (FormationReached(t),)
    return False, since, ()


@lru_cache(maxsize=16)
def _controller(params: ControlParams) -> Controller:
    return Controller(params)


def step(
    params: ControlParams,
    memory: ControllerMemory,
    pos: FloatArray,
    vel: FloatArray,
    active: BoolArray,
    t: float,
    target: TargetState | None = None,
) -> tuple[StepResult, ControllerMemory]:
    """Functional form of :meth:`Controller.step` (controllers cached per params)."""
    return _controller(params).step(memory, pos, vel, active, t, target)
