"""Algorithm 1: which node each robot is drawn to, and the node attraction it feels.

Reading of the garbled algorithm (see DESIGN.md), per non-leader robot i:

1. **hold** — i is in the active circle (radius r_a = d/2) of node j and j's
   predecessor is active: ``−k1 (p_i − q_j) − kv (v_i − v_q)``.
2. **advance** — i is in the active circle of node j but j's predecessor is free:
   ``−k2 (p_i − q_pred) − kv (v_i − v_q)``; the robot moves up toward the leader.
3. **free** — i is in no active circle: pulled with the constant magnitude k3 toward
   the closest *free* node (Remark 1): ``−k3 (p_i − q)/‖p_i − q‖ − kv (v_i − v_q)``.

"Predecessor" is the neighbour one step closer to the leader along the line (node
``m − sign(m − L)`` in line order), not index j−1: at the seam of the centred formation
the two differ. The leader's node is always active (the leader holds it).

Two refinements the paper leaves open, both needed for every node to be taken:

- If several robots are inside the same active circle, only the closest one *owns*
  the node (holds or advances); the others are treated as free robots. Otherwise two
  robots can hold one node forever while another node stays empty.
- A follower inside the leader's own circle is free (the node is the leader's).

Node velocity v_q is the leader's velocity: the nodes translate with the leader
(DESIGN.md). Since the nodes are spaced d on a line and r_a = d/2, a robot's closest
node is its rounded, clamped projection onto the line, it is inside at most one active
circle, and the closest free node is the nearest free index to its projection
(``searchsorted``): everything is O(N log N), with no robot × node matrix.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from swarm_ctl.control.params import ControlParams, FloatArray
from swarm_ctl.control.plane import ComplexArray

IntArray = NDArray[np.int64]
BranchArray = NDArray[np.int8]
BoolArray = NDArray[np.bool_]

#: Branch codes reported per robot (StepResult.branch).
INACTIVE, LEADER, HOLD, ADVANCE, FREE = -1, 0, 1, 2, 3
BRANCH_NAMES = {
    INACTIVE: "inactive",
    LEADER: "leader",
    HOLD: "hold",
    ADVANCE: "advance",
    FREE: "free",
}


class Assignment(NamedTuple):
    """Result of Algorithm 1 for one instant (a NamedTuple: cheap to build per step).

    node_of: node index (line order) whose active circle each robot is in, else −1.
    branch:  per-robot branch code (:data:`HOLD`, :data:`ADVANCE`, :data:`FREE`, …).
    goal:    node index each robot is attracted to (its own node for leader/dropped).
    occupied: (n_nodes,) True where a robot is inside the active circle (node active).
    formation_error: max distance of a node from its owner [m], inf if a node is free.
    """

    node_of: IntArray
    branch: BranchArray
    goal: IntArray
    occupied: BoolArray
    formation_error: float


def predecessor(node: IntArray, leader_node: int) -> IntArray:
    """The neighbour one step closer to the leader along the line (the leader's own
    node is its own predecessor)."""
    result: IntArray = node - np.sign(node - leader_node)
    return result


def assign(
    z: ComplexArray,
    active: BoolArray,
    leader: int,
    zl: complex,
    direction: complex,
    n_nodes: int,
    leader_node: int,
    params: ControlParams,
    *,
    follower: BoolArray | None = None,
    pred_table: IntArray | None = None,
) -> Assignment:
    """Classify every robot into Algorithm 1's branches and pick its goal node.

    ``zl`` is p_l (where node ``leader_node`` sits), ``direction`` the unit vector
    n_ld along the line; dropped robots (``~active``) take no part. ``follower``
    (active and not the leader) and ``pred_table`` (:func:`predecessor` of every node)
    may be passed in by a caller that keeps them; they are derived otherwise. Written
    for few numpy calls: each costs ~1 µs, which dominates for small swarms.
    """
    # positions in node units: real part = index along the line, imag = across it
    scale = direction.conjugate() / params.spacing
    w = z * scale + (leader_node - zl * scale)
    s = w.real
    kf = np.minimum(np.maximum(np.rint(s), 0.0), n_nodes - 1.0)
    dist = np.abs(w - kf)  # distance to the closest node, in units of d
    inside = dist < 0.5  # r_a = d/2
    if follower is None:
        follower = active.copy()
        follower[leader] = False
    all_active = active.shape[0] == n_nodes
    if not all_active:
        inside &= active
    k = kf.astype(np.int64)
    k[leader] = leader_node
    dist[leader] = 0.0
    inside[leader] = True
    occupied = np.zeros(n_nodes, dtype=np.bool_)
    occupied[k[inside]] = True
    n_occupied = np.count_nonzero(occupied)
    unique = n_occupied == np.count_nonzero(inside)
    owner = inside if unique else _owners(k, dist, inside, leader)
    if pred_table is None:
        pred_table = predecessor(np.arange(n_nodes), leader_node)
    pred = pred_table[k]  # the neighbour one step closer to the leader
    owner_f = owner & follower
    advance = owner_f & ~occupied[pred]
    free = follower ^ owner_f
    goal = np.where(advance, pred, k)
    branch = owner_f.view(np.int8) + advance.view(np.int8)  # HOLD = 1, ADVANCE = 2
    if np.count_nonzero(free):
        goal[free] = nearest_free_node(s[free], occupied, k[free])
        branch[free] = FREE
    if not all_active:
        branch[~active] = INACTIVE
    full = n_occupied == n_nodes
    error = params.spacing * float((dist * owner).max()) if full else float("inf")
    return Assignment(np.where(inside, k, -1), branch, goal, occupied, error)


def _owners(k: IntArray, dist: FloatArray, inside: BoolArray, leader: int) -> BoolArray:
    """Among robots inside the same active circle, the closest one owns the node.

    One argsort on key = node + distance (< ½ in node units for robots inside)
    groups robots by node and orders each group by distance; the leader's key is
    lowered so it always owns its node.
    """
    ids = np.flatnonzero(inside)
    key = k[ids] + dist[ids]
    key[ids == leader] -= 0.5
    order = ids[np.argsort(key, kind="stable")]
    ks = k[order]
    first = np.ones(ks.shape[0], dtype=np.bool_)
    first[1:] = ks[1:] != ks[:-1]
    owner = np.zeros(k.shape[0], dtype=np.bool_)
    owner[order[first]] = True
    return owner


#: Up to this many (free robots × free nodes) the closest free node is found densely.
_DENSE_FREE = 256


def nearest_free_node(
    s: NDArray[np.floating[Any]], occupied: BoolArray, fallback: IntArray
) -> IntArray:
    """Nearest free node index to each line coordinate s (ties go toward lower index).

    The nodes lie on a line, so Euclidean nearness equals nearness of indices to s:
    a dense |s − free| argmin for few robots, ``searchsorted`` (O(N log N)) for many.
    With no free node (impossible with as many nodes as robots and some robot free)
    the robot's closest node ``fallback`` is returned.
    """
    free_nodes = np.flatnonzero(~occupied)
    if free_nodes.size == 0:
        return fallback
    if free_nodes.size * s.size <= _DENSE_FREE:
        dense: IntArray = free_nodes[np.abs(s[:, None] - free_nodes).argmin(axis=1)]
        return dense
    last = free_nodes.size - 1
    idx = np.searchsorted(free_nodes, s)
    lo = free_nodes[np.maximum(idx - 1, 0)]
    hi = free_nodes[np.minimum(idx, last)]
    result: IntArray = np.where(np.abs(s - lo) <= np.abs(s - hi), lo, hi)
    return result


def gain_tables(params: ControlParams) -> tuple[FloatArray, FloatArray]:
    """(position gain, damping gain) per branch code, signs folded in; index −1 is
    INACTIVE. The free branch's position gain is k3/‖e‖ and is filled in per robot."""
    kv = params.k_damp_node
    gains = np.array([0.0, -params.k_node_hold, -params.k_node_advance, 0.0, 0.0])
    damps = np.array([0.0, -kv, -kv, -kv, 0.0])
    return gains, damps


def node_attraction(
    z: ComplexArray,
    v: ComplexArray,
    assignment: Assignment,
    nodes: ComplexArray,
    node_vel: complex,
    params: ControlParams,
    tables: tuple[FloatArray, FloatArray] | None = None,
) -> ComplexArray:
    """Algorithm 1's force on every robot (zero for the leader and dropped robots).

    ``tables`` are :func:`gain_tables` (a caller may keep them between steps).
    """
    gains, damps = gain_tables(params) if tables is None else tables
    branch = assignment.branch
    e = z - nodes[assignment.goal]
    gain = gains[branch]
    free = branch == FREE
    if np.count_nonzero(free):
        ef = e[free]
        gain[free] = -params.k_node_free / np.maximum(np.abs(ef), 1e-9)
    result: ComplexArray = gain * e + damps[branch] * (v - node_vel)
    return result
