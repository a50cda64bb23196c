"""The per-robot control law (eq. 21), saturation, and the velocity-setpoint rule.

One call of :meth:`Controller.step` computes u for every vehicle at once::

    u_i = f_i^k + f_i^j + f_i^o          (follower: repulsion + node + obstacle)
    u_l = f_l^t + f_l^o                  (leader: target/orientation + obstacle)

then saturates ‖u_i‖ ≤ max_accel. Dropped vehicles (``active[i] = False``) get u = 0,
take no node and cannot lead; the formation is rebuilt with N_active nodes. A dropped
vehicle whose position is still known (finite) keeps repelling the others — it is
still physically there; rows with NaN positions are ignored entirely.

Which velocity the damping uses — ``vel`` is whatever the caller passes. The
simulator and the flight controller pass the *commanded* velocity v_cmd (the state of
the controller's internal double integrator, see :func:`velocity_setpoint`), not the
measured one. Reason: the vehicles follow the setpoint with a first-order lag τ, and
damping on a lagged measurement adds that lag inside the damping loop. For the node
attraction (k1 = 3, kv = 1.4) the 1-D loop ẍ = −k x − kv ẋ becomes
τ s³ + s² + kv s + k with measured damping, which Routh–Hurwitz says is unstable as
soon as τ > kv/k ≈ 0.47 s; with commanded damping it is τ s³ + (1 + τ kv) s² + kv s + k,
stable while τ < kv/(k − kv²) ≈ 1.35 s. Positions are always the measured ones (the
obstacles and the other robots are real). The stiff repulsion contact (k_rep2 = 12)
is underdamped under lag either way, but it only acts during brief encounters: the
lagged scenario test (τ = 0.4 s) forms, settles and never collides, while damping on
the measured velocity leaves the paper missions in a limit cycle (≈ 10 m/s) at
τ = 0.3–0.6 s.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from swarm_ctl.control.assignment import (
    INACTIVE,
    Assignment,
    BranchArray,
    assign,
    gain_tables,
    node_attraction,
    predecessor,
)
from swarm_ctl.control.fields import (
    approach_error,
    obstacle_fields,
    orientation,
    repulsion,
    target_attraction,
)
from swarm_ctl.control.geometry import (
    ObstacleSet,
    formation_direction,
    leader_node_index,
    node_offsets,
)
from swarm_ctl.control.leader import LeaderChanged, LeaderMemory, update_leader
from swarm_ctl.control.params import ControlParams, FloatArray
from swarm_ctl.control.plane import ComplexArray, to_complex, to_xy

BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

TERMS = ("node", "repulsion", "obstacle", "rotation", "target", "orientation")
#: The formation counts as reached when every node is owned by a robot within this
#: fraction of d of it, and as lost again beyond twice that (hysteresis).
FORMATION_TOLERANCE = 0.1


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


@dataclass(frozen=True)
class StepResult:
    """The outcome of one control step for N vehicles.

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
    return to_xy(saturate_complex(to_complex(vec), limit))


def saturate_complex(z: ComplexArray, limit: float) -> ComplexArray:
    """:func:`saturate` on complex vectors."""
    norm = np.abs(z)
    if norm.max() <= limit:
        return z
    result: ComplexArray = z * np.minimum(1.0, limit / np.maximum(norm, 1e-300))
    return result


class Terms(Mapping[str, FloatArray]):
    """Field terms per vehicle, converted to (N,2) only when looked at.

    Building six (N,2) arrays every step would cost more than the law itself for
    small swarms, and the flight controller only reads them at the log rate. Terms
    that did not act are stored as None (zeros); the leader-only terms as scalars.
    """

    def __init__(
        self,
        n: int,
        arrays: dict[str, ComplexArray | None],
        leader: int = -1,
        leader_terms: dict[str, complex] | None = None,
    ) -> None:
        self._n = n
        self._arrays = arrays
        self._leader = leader
        self._leader_terms = leader_terms or {}

    def __getitem__(self, name: str) -> FloatArray:
        if name in self._leader_terms:
            out = np.zeros(self._n, dtype=np.complex128)
            out[self._leader] = self._leader_terms[name]
            return to_xy(out)
        arr = self._arrays[name]
        return np.zeros((self._n, 2)) if arr is None else to_xy(arr)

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
    v = velocity_setpoint_complex(to_complex(v_cmd_prev), to_complex(u), dt, params)
    return to_xy(v).copy()


def velocity_setpoint_complex(
    v_cmd_prev: ComplexArray,
    u: ComplexArray,
    dt: float,
    params: ControlParams,
    *,
    u_saturated: bool = False,
) -> ComplexArray:
    """:func:`velocity_setpoint` on complex vectors (the simulator's hot path);
    ``u_saturated`` skips re-saturating a u that comes straight from a step."""
    accel = u if u_saturated else saturate_complex(u, params.max_accel)
    return saturate_complex(v_cmd_prev + accel * dt, params.max_speed)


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
        self._offsets: dict[int, FloatArray] = {}
        self._preds: dict[int, IntArray] = {}
        self._gains = gain_tables(params)

    def initial_memory(self) -> ControllerMemory:
        """Memory before the first step (no leader yet: the first step elects one)."""
        return ControllerMemory()

    def _node_offsets(self, n_nodes: int) -> FloatArray:
        offs = self._offsets.get(n_nodes)
        if offs is None:
            offs = node_offsets(self.params.shape, n_nodes) * self.params.spacing
            self._offsets[n_nodes] = offs
        return offs

    def _pred_table(self, n_nodes: int, leader_node: int) -> IntArray:
        table = self._preds.get(n_nodes)
        if table is None:
            table = predecessor(np.arange(n_nodes), leader_node)
            self._preds[n_nodes] = table
        return table

    def step(
        self,
        memory: ControllerMemory,
        pos: FloatArray,
        vel: FloatArray,
        active: BoolArray,
        t: float,
    ) -> tuple[StepResult, ControllerMemory]:
        """One control step for all vehicles.

        pos: (N,2) measured positions [m, x east, y north]; NaN rows = unknown.
        vel: (N,2) the velocities the damping terms use (the commanded ones, see the
            module docstring). active: (N,) bool. t: time [s] (given, never read).
        Returns the result and the new memory (the old one is left untouched).
        """
        z, v, active = _sanitise(pos, vel, active)
        lmem, events = update_leader(memory.leader, z, active, t, self.params)
        leader = lmem.leader
        if leader < 0:
            return _idle(z.shape[0]), ControllerMemory(lmem, False)
        u, terms, nodes, asg, lead_node, zl = self._law(z, v, active, leader)
        formed, fevents = _formation_events(memory.formed, asg.formation_error, t, self.params)
        if lmem is memory.leader and formed == memory.formed:
            new_memory = memory
        else:
            new_memory = ControllerMemory(lmem, formed)
        result = StepResult(
            u=to_xy(u),
            terms=terms,
            nodes=to_xy(nodes),
            node_of=asg.node_of,
            branch=asg.branch,
            leader=leader,
            leader_node=lead_node,
            alpha=approach_error(zl, self.params),
            formation_error=asg.formation_error,
            events=events + fevents,
        )
        return result, new_memory

    def _law(
        self, z: ComplexArray, v: ComplexArray, active: BoolArray, leader: int
    ) -> tuple[ComplexArray, Terms, ComplexArray, Assignment, int, complex]:
        p = self.params
        n = z.shape[0]
        all_active = np.count_nonzero(active) == n
        n_nodes = n if all_active else int(np.count_nonzero(active))
        zl, vl = complex(z[leader]), complex(v[leader])
        direction = formation_direction(zl, p)
        nodes = zl + self._node_offsets(n_nodes) * direction
        lead_node = leader_node_index(p.shape, n_nodes)
        follower = active.copy()
        follower[leader] = False
        preds = self._pred_table(n_nodes, lead_node)
        asg = assign(
            z,
            active,
            leader,
            zl,
            direction,
            n_nodes,
            lead_node,
            p,
            follower=follower,
            pred_table=preds,
        )
        node = node_attraction(z, v, asg, nodes, vl, p, self._gains)
        rep = repulsion(z, v, follower, p)
        u = node + rep if rep is not None else node.copy()
        obs, rot = obstacle_fields(z, v, self.obstacles, p)
        if obs is not None and rot is not None:
            if not all_active:
                obs, rot = obs * active, rot * active
            u += obs + rot
        target, orient = target_attraction(zl, vl, p), orientation(zl, p)
        u[leader] += target + orient
        u = saturate_complex(u, p.max_accel)
        if not all_active:
            u = u * active
        terms = Terms(
            n,
            {"node": node, "repulsion": rep, "obstacle": obs, "rotation": rot},
            leader,
            {"target": target, "orientation": orient},
        )
        return u, terms, nodes, asg, lead_node, zl


def _sanitise(
    pos: FloatArray, vel: FloatArray, active: BoolArray
) -> tuple[ComplexArray, ComplexArray, BoolArray]:
    """Coerce inputs to complex; vehicles with unknown (non-finite) position are
    dropped and moved far away from everything so they neither count nor repel."""
    z = to_complex(pos)
    v = to_complex(vel)
    active = np.asarray(active, dtype=np.bool_)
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
        terms=Terms(n, dict.fromkeys(TERMS)),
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
    formed: bool, error: float, t: float, params: ControlParams
) -> tuple[bool, tuple[Event, ...]]:
    tol = FORMATION_TOLERANCE * params.spacing
    if not formed and error <= tol:
        return True, (FormationReached(t),)
    if formed and error > 2.0 * tol:
        return False, (FormationLost(t),)
    return formed, ()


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
) -> tuple[StepResult, ControllerMemory]:
    """Functional form of :meth:`Controller.step` (controllers cached per params)."""
    return _controller(params).step(memory, pos, vel, active, t)
