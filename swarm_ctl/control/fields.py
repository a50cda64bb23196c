"""The artificial force fields of section IV, each a pure function of complex arrays.

Positions and velocities are complex (N,) arrays z = x + i·y (see
:mod:`swarm_ctl.control.plane`); each function returns the (N,) complex force.

- :func:`repulsion` — inter-robot repulsion with relative-velocity damping (eq. 7–9).
- :func:`target_attraction`, :func:`orientation`, :func:`desired_leader_position`,
  :func:`approach_error` — the leader's target reaching and orientation control
  (eq. 10–15) and the motion-direction angle α of Fig. 7 (Python scalars: one robot).
- :func:`obstacle_fields` — obstacle repulsion, damping and the
  rotational escape field against each obstacle's closest point (eq. 16–20).

All magnitudes follow the paper's form  ((1/d − 1/r)·k1/d² − k2·(d − r))  inside a
radius r: both parts are positive for d < r, so the field pushes away and vanishes
continuously at d = r. Eq. 16 writes the obstacle damping with a ``+``; that is a typo
(damping must oppose the relative velocity), so it is ``−k_iv^o (v_i − v_o)`` here.
Obstacles are static (v_o = 0) and so is the target (v_t = 0).
"""

from __future__ import annotations

import cmath
import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from swarm_ctl.control.geometry import ObstacleSet
from swarm_ctl.control.params import ControlParams, FloatArray
from swarm_ctl.control.plane import ComplexArray, point, to_xy

BoolArray = NDArray[np.bool_]

#: Above this many vehicles the repulsion uses a k-d tree instead of dense N×N math.
DENSE_MAX = 40
#: Distances are clamped to this fraction of the field radius, so that coincident
#: points give a large finite push instead of inf/NaN (the saturation caps it anyway).
MIN_DIST_FRACTION = 1e-4


def magnitude(dist: FloatArray, radius: float, k1: float, k2: float) -> FloatArray:
    """((1/d − 1/r)·k1/d² − k2(d − r)), the common radial magnitude of eq. 7 and 18."""
    inv = 1.0 / dist
    result: FloatArray = inv * inv * (k1 * inv - k1 / radius) - k2 * (dist - radius)
    return result


def repulsion(
    z: ComplexArray, v: ComplexArray, receivers: BoolArray | None, params: ControlParams
) -> ComplexArray | None:
    """Eq. 9: Σ_k c_i^k (F_i^k − k_iv^k (v_i − v_k)) for each receiving robot i.

    Every entry of ``z`` is a source (a dropped vehicle still physically exists); only
    ``receivers`` (all if None) get a force — eq. 21: not the leader, not dropped.
    ``params.repulsion_damping`` = "radial" damps only the closing component of the
    relative velocity (see :class:`~swarm_ctl.control.params.ControlParams`).
    Returns None when no pair is within r_r (the common case in formation: the
    caller then skips the term). Positions must be finite. Dense pairwise math up to
    :data:`DENSE_MAX` vehicles, a k-d tree above, so the cost stays O(N log N + pairs).
    """
    if z.shape[0] > DENSE_MAX:
        force = _repulsion_tree(z, v, params)
    else:
        force = _repulsion_dense(z, v, params)
    if force is not None and receivers is not None:
        force *= receivers
    return force


def _distance_floor(n: int, radius: float) -> FloatArray:
    """Lower bounds for the pair-distance matrix: 2·radius on the diagonal (self-pairs
    fall outside the field) and the clamp distance elsewhere (coincident robots)."""
    floor = np.full((n, n), MIN_DIST_FRACTION * radius)
    np.fill_diagonal(floor, 2.0 * radius)
    return floor


_FLOORS: dict[tuple[int, float], FloatArray] = {}


def _repulsion_dense(
    z: ComplexArray, v: ComplexArray, params: ControlParams
) -> ComplexArray | None:
    rr = params.repulsion_radius
    n = z.shape[0]
    floor = _FLOORS.get((n, rr))
    if floor is None:
        floor = _FLOORS.setdefault((n, rr), _distance_floor(n, rr))
    diff = z[:, None] - z
    dist = np.maximum(np.abs(diff), floor)
    within = dist <= rr
    if not np.count_nonzero(within):
        return None
    coef = magnitude(dist, rr, params.k_rep1, params.k_rep2) / dist * within
    damp: ComplexArray = within * (v[:, None] - v)
    if params.repulsion_damping == "radial":
        damp = _radial_part(damp, diff, dist)
    result: ComplexArray = (coef * diff - params.k_damp_rep * damp).sum(axis=1)
    return result


def _radial_part(dv: ComplexArray, diff: ComplexArray, dist: FloatArray) -> ComplexArray:
    """The component of relative velocities dv along the unit vectors diff/dist."""
    unit = diff / dist
    radial: ComplexArray = (dv * unit.conj()).real * unit
    return radial


def _repulsion_tree(z: ComplexArray, v: ComplexArray, params: ControlParams) -> ComplexArray | None:
    rr = params.repulsion_radius
    n = z.shape[0]
    pairs = cKDTree(to_xy(z)).query_pairs(rr, output_type="ndarray")
    if pairs.shape[0] == 0:
        return None
    i, j = pairs[:, 0], pairs[:, 1]
    diff = z[i] - z[j]
    dist = np.maximum(np.abs(diff), MIN_DIST_FRACTION * rr)
    f = magnitude(dist, rr, params.k_rep1, params.k_rep2) / dist * diff
    dv = v[i] - v[j]
    if params.repulsion_damping == "radial":
        dv = _radial_part(dv, diff, dist)
    f -= params.k_damp_rep * dv  # force on i; the opposite acts on j
    fx = np.bincount(i, f.real, n) - np.bincount(j, f.real, n)
    fy = np.bincount(i, f.imag, n) - np.bincount(j, f.imag, n)
    result: ComplexArray = fx + 1j * fy
    return result


def target_attraction(zl: complex, vl: complex, params: ControlParams) -> complex:
    """Eq. 10–11 without the orientation part: F_l^t · n_l^t − k_lv^t (v_l − v_t).

    F_l^t = −k_l1 outside r^τ and −k_l1·‖p_l − p_t‖/r^τ inside (so the pull fades to
    zero at the target); n_l^t points from the target to the leader.
    """
    rel = zl - point(params.target)
    dist = abs(rel)
    damping = -params.k_damp_target * vl
    if dist == 0.0:
        return damping
    r = params.reach_radius
    mag = -params.k_target * (dist / r if dist < r else 1.0)
    return mag * rel / dist + damping


def approach_direction(params: ControlParams) -> complex:
    """a = (cos β_d, sin β_d): the direction of travel along the approach line."""
    return cmath.exp(1j * params.approach_angle)


def desired_leader_position(zl: complex, params: ControlParams) -> complex:
    """p_β (eq. 12 with x'_l of eq. 14): the leader projected onto the approach line.

    The approach line passes through the target at angle β_d. Eq. 15 (negative β_d)
    is eq. 14 under the clockwise sign convention, i.e. the same projection, so one
    formula with a signed β_d serves both.
    """
    a = approach_direction(params)
    zt = point(params.target)
    xl = ((zl - zt) * a.conjugate()).real
    return zt + xl * a


def orientation(zl: complex, params: ControlParams) -> complex:
    """The orientation controller of eq. 10: −k_l2^t (p_l − p_β)."""
    return -params.k_orientation * (zl - desired_leader_position(zl, params))


def approach_error(zl: complex, params: ControlParams) -> float:
    """α = ∠(p_l − p_t, p_β − p_t) in radians, signed (counter-clockwise positive).

    α is the motion-direction error of Fig. 7, 0 on the approach line. Within
    1e-3·r^τ of the target the angle is meaningless (both vectors vanish) and is
    reported as 0.
    """
    zt = point(params.target)
    lead = zl - zt
    beta = desired_leader_position(zl, params) - zt
    if abs(lead) < 1e-3 * params.reach_radius:
        return 0.0
    if beta == 0.0:  # on the perpendicular through the target
        return math.pi / 2
    return cmath.phase(lead / beta)


def obstacle_fields(
    z: ComplexArray, v: ComplexArray, obstacles: ObstacleSet, params: ControlParams
) -> tuple[ComplexArray | None, ComplexArray | None]:
    """Eq. 16–20 for every robot: (repulsion + damping, rotational field).

    Repulsion (eq. 18) and damping act inside the detecting range r^β of each
    obstacle's closest point. The rotational field (eq. 19/20) is w·n^or with
    n^or = (n_y, −n_x) = −i·n^o: n^o turned clockwise by 90°, exactly eq. 20, so robots
    slide clockwise around every obstacle, which is what carries a trapped robot along
    the inside of a U and out of it. w = ``k_rotation`` is constant; the saturation of
    u and of the velocity setpoint keeps the speed limit. Returns (None, None) when no
    robot is within range of any obstacle.
    """
    if obstacles.count == 0:
        return None, None
    rb = params.obstacle_range
    dist, offset, length = obstacles.clearance_raw(z)
    within = dist <= rb
    if not np.count_nonzero(within):
        return None, None
    normal = offset / np.maximum(length, 1e-12)
    dcl = np.maximum(dist, MIN_DIST_FRACTION * rb)
    mag = magnitude(dcl, rb, params.k_obs1, params.k_obs2) * within
    repel = (mag * normal).sum(axis=1) - params.k_damp_obs * within.sum(axis=1) * v
    rotation = (-1j * params.k_rotation) * (normal * within).sum(axis=1)
    return repel, rotation
