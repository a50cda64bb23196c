"""The artificial force fields of section IV: repulsion (eq. 7–9), target reaching and
orientation (eq. 10–15), obstacles (eq. 16–20).

Each public function wraps a compiled kernel that :mod:`swarm_ctl.control.law` calls
directly. docs/control-law.md maps the equations to these functions and says how the
misprinted ones (eq. 12–17) are read.
"""

from __future__ import annotations

import cmath
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from swarm_ctl.control.geometry import ObstacleSet, obstacle_offset
from swarm_ctl.control.jit import kernel
from swarm_ctl.control.params import ControlParams, FloatArray
from swarm_ctl.control.plane import ComplexArray, point

BoolArray = NDArray[np.bool_]

#: Up to this many vehicles the repulsion checks every pair (N²/2 distance checks,
#: ~8,000 at 128); above, a uniform grid of r_r cells finds the pairs, so the cost
#: stays O(N log N + pairs).
DENSE_MAX = 128
ESCAPE = 2.0
#: Distances are clamped to this fraction of the field radius, so that coincident
#: points give a large finite push instead of inf/NaN (the saturation caps it anyway).
MIN_DIST_FRACTION = 1e-4


Distance = TypeVar("Distance", float, FloatArray)


@kernel
def magnitude(dist: Distance, radius: float, k1: float, k2: float) -> Distance:
    """((1/d − 1/r)·k1/d² − k2(d − r)), the common radial magnitude of eq. 7 and 18
    (for a distance or an array of them)."""
    inv = 1.0 / dist
    return inv * inv * (k1 * inv - k1 / radius) - k2 * (dist - radius)


def repulsion(
    z: ComplexArray, v: ComplexArray, receivers: BoolArray | None, params: ControlParams
) -> ComplexArray | None:
    """Eq. 9: Σ_k c_i^k (F_i^k − k_iv^k (v_i − v_k)) for each receiving robot i.

    Every entry of ``z`` is a source (a dropped vehicle still physically exists); only
    ``receivers`` (all if None) get a force — eq. 21: not the leader, not dropped.
    ``params.repulsion_damping`` = "radial" damps only the closing component of the
    relative velocity (see :class:`~swarm_ctl.control.params.ControlParams`).
    Returns None when no pair is within r_r (the common case in formation).
    Positions must be finite.
    """
    z = np.ascontiguousarray(z, dtype=np.complex128)
    v = np.ascontiguousarray(v, dtype=np.complex128)
    n = z.shape[0]
    if receivers is None:
        receivers = np.ones(n, dtype=np.bool_)
    out = np.empty(n, dtype=np.complex128)
    acted = repulsion_kernel(
        z,
        v,
        np.ascontiguousarray(receivers, dtype=np.bool_),
        params.repulsion_radius,
        params.k_rep1,
        params.k_rep2,
        params.k_damp_rep,
        params.repulsion_damping == "radial",
        out,
    )
    return out if acted else None


@kernel
def repulsion_kernel(
    z: ComplexArray,
    v: ComplexArray,
    receivers: BoolArray,
    rr: float,
    k1: float,
    k2: float,
    kd: float,
    radial: bool,
    out: ComplexArray,
) -> bool:
    """Eq. 7–9 into ``out``; True if any pair was within r_r.

    Each pair's force is computed once and applied to both robots with opposite signs.
    Pairs come from checking all of them up to :data:`DENSE_MAX` robots, from
    :func:`_grid_repulsion` above.
    """
    n = z.shape[0]
    out[:] = 0j
    acted = False
    if n <= DENSE_MAX:
        for i in range(n):
            for j in range(i + 1, n):
                acted |= _pair_force(z, v, i, j, rr, k1, k2, kd, radial, out)
    else:
        acted = _grid_repulsion(z, v, rr, k1, k2, kd, radial, out)
    for i in range(n):
        if not receivers[i]:
            out[i] = 0j
    return acted


#: Grid cells are clamped to ±2^29 per axis so that the cell key, column·2^32 + row,
#: fits an int64 (2^62); clamping is monotone, so neighbours stay neighbours.
_CELL_LIMIT = 2**29
_COLUMN = 2**32


@kernel
def _grid_repulsion(
    z: ComplexArray,
    v: ComplexArray,
    rr: float,
    k1: float,
    k2: float,
    kd: float,
    radial: bool,
    out: ComplexArray,
) -> bool:
    """All pair forces within r_r via a uniform grid of r_r-sized cells, in O(N log N).

    Robots are sorted by cell key = column·2^32 + row, so that a cell and the one
    above it are consecutive keys, and the three cells of the next column are one key
    range. Each robot is paired with the robots after it in its own column range
    (its cell and the cell above) and with the next column's three cells: every
    neighbouring pair is met exactly once. The next column's range only moves
    forward as robots are visited in key order, so it is tracked by one pointer.
    """
    n = z.shape[0]
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        col = min(max(np.floor(z[i].real / rr), -_CELL_LIMIT), _CELL_LIMIT) + _CELL_LIMIT
        row = min(max(np.floor(z[i].imag / rr), -_CELL_LIMIT), _CELL_LIMIT) + _CELL_LIMIT
        keys[i] = np.int64(col) * _COLUMN + np.int64(row)
    order = np.argsort(keys)
    keys = keys[order]
    acted = False
    ahead = 0
    for a in range(n):
        i, key = order[a], keys[a]
        b = a + 1
        while b < n and keys[b] <= key + 1:  # own cell, then the cell above
            acted |= _pair_force(z, v, i, order[b], rr, k1, k2, kd, radial, out)
            b += 1
        while ahead < n and keys[ahead] < key + _COLUMN - 1:
            ahead += 1
        b = ahead
        while b < n and keys[b] <= key + _COLUMN + 1:  # next column, rows −1 … +1
            acted |= _pair_force(z, v, i, order[b], rr, k1, k2, kd, radial, out)
            b += 1
    return acted


@kernel
def _pair_force(
    z: ComplexArray,
    v: ComplexArray,
    i: int,
    j: int,
    rr: float,
    k1: float,
    k2: float,
    kd: float,
    radial: bool,
    out: ComplexArray,
) -> bool:
    """Add the force of robot j on robot i (and its opposite to j) if within r_r."""
    diff = z[i] - z[j]
    dist = max(abs(diff), MIN_DIST_FRACTION * rr)
    if dist > rr:
        return False
    dv = v[i] - v[j]
    if radial:  # only the closing speed along the line between the two
        unit = diff / dist
        dv = (dv * unit.conjugate()).real * unit
    f = magnitude(dist, rr, k1, k2) / dist * diff - kd * dv
    out[i] += f
    out[j] -= f
    return True


@kernel
def _target_attraction(
    zl: complex, vl: complex, zt: complex, k: float, kd: float, r: float
) -> complex:
    rel = zl - zt
    dist = abs(rel)
    damping = -kd * vl
    if dist == 0.0:
        return damping
    mag = -k * (dist / r if dist < r else 1.0)
    return mag * rel / dist + damping


def target_attraction(zl: complex, vl: complex, params: ControlParams) -> complex:
    """Eq. 10–11 without the orientation part: F_l^t · n_l^t − k_lv^t (v_l − v_t).

    F_l^t = −k_l1 outside r^τ and −k_l1·‖p_l − p_t‖/r^τ inside (so the pull fades to
    zero at the target); n_l^t points from the target to the leader.
    """
    return complex(
        _target_attraction(
            complex(zl),
            complex(vl),
            point(params.target),
            params.k_target,
            params.k_damp_target,
            params.reach_radius,
        )
    )


def approach_direction(params: ControlParams) -> complex:
    """a = (cos β_d, sin β_d): the direction of travel along the approach line."""
    return cmath.exp(1j * params.approach_angle)


@kernel
def _projection(zl: complex, zt: complex, a: complex) -> complex:
    return zt + ((zl - zt) * a.conjugate()).real * a


def desired_leader_position(zl: complex, params: ControlParams) -> complex:
    """p_β (eq. 12 with x'_l of eq. 14): the leader projected onto the approach line.

    The approach line passes through the target at angle β_d. Eq. 15 (negative β_d)
    is eq. 14 under the clockwise sign convention, i.e. the same projection, so one
    formula with a signed β_d serves both.
    """
    return complex(_projection(complex(zl), point(params.target), approach_direction(params)))


@kernel
def _orientation(zl: complex, zt: complex, a: complex, k: float) -> complex:
    return -k * (zl - _projection(zl, zt, a))


def orientation(zl: complex, params: ControlParams) -> complex:
    """The orientation controller of eq. 10: −k_l2^t (p_l − p_β)."""
    a = approach_direction(params)
    return complex(_orientation(complex(zl), point(params.target), a, params.k_orientation))


@kernel
def _approach_error(zl: complex, zt: complex, a: complex, r: float) -> float:
    lead = zl - zt
    beta = _projection(zl, zt, a) - zt
    if abs(lead) < 1e-3 * r:
        return 0.0
    if beta == 0.0:  # on the perpendicular through the target
        return np.pi / 2
    return np.angle(lead / beta)


def approach_error(zl: complex, params: ControlParams) -> float:
    """α = ∠(p_l − p_t, p_β − p_t) in radians, signed (counter-clockwise positive).

    α is the motion-direction error of Fig. 7, 0 on the approach line. Within
    1e-3·r^τ of the target the angle is meaningless (both vectors vanish) and is
    reported as 0.
    """
    zt, a = point(params.target), approach_direction(params)
    return float(_approach_error(complex(zl), zt, a, params.reach_radius))


def obstacle_fields(
    z: ComplexArray, v: ComplexArray, obstacles: ObstacleSet, params: ControlParams
) -> tuple[ComplexArray | None, ComplexArray | None]:
    """Eq. 16–20 for every robot: (repulsion + damping, rotational field).

    Both act inside the detecting range r^β of each obstacle's closest point; the
    rotational field is w·n^or with n^or = −i·n^o (eq. 20) and w = ``k_rotation``.
    Returns (None, None) when no robot is within range of any obstacle.
    """
    n = z.shape[0]
    repel = np.empty(n, dtype=np.complex128)
    rotation = np.empty(n, dtype=np.complex128)
    normals = np.empty(n, dtype=np.complex128)
    acted = obstacle_kernel(
        np.ascontiguousarray(z, dtype=np.complex128),
        np.ascontiguousarray(v, dtype=np.complex128),
        np.ones(n, dtype=np.bool_),
        obstacles.centers,
        obstacles.radii,
        obstacles.seg_a,
        obstacles.seg_ab,
        obstacles.inv_ab,
        params.obstacle_range,
        params.k_obs1,
        params.k_obs2,
        params.k_damp_obs,
        params.k_rotation,
        repel,
        rotation,
        normals,
    )
    return (repel, rotation) if acted else (None, None)


@kernel
def obstacle_kernel(
    z: ComplexArray,
    v: ComplexArray,
    active: BoolArray,
    centers: ComplexArray,
    radii: FloatArray,
    seg_a: ComplexArray,
    seg_ab: ComplexArray,
    inv_ab: ComplexArray,
    rb: float,
    k1: float,
    k2: float,
    kv: float,
    w: float,
    repel: ComplexArray,
    rotation: ComplexArray,
    normal_sum: ComplexArray,
) -> bool:
    """:func:`obstacle_fields` into ``repel`` and ``rotation`` (zero for inactive
    robots) with range r^β, gains k1, k2, damping kv and rotation w; ``normal_sum`` gets
    the sum of the unit normals n^o of the obstacles in range. True if any robot is
    within range."""
    n_obstacles = centers.shape[0] + seg_a.shape[0]
    acted = False
    for i in range(z.shape[0]):
        push, normals, count = 0j, 0j, 0
        if active[i]:
            for obstacle in range(n_obstacles):
                d, offset, length = obstacle_offset(
                    z[i], obstacle, centers, radii, seg_a, seg_ab, inv_ab
                )
                if d <= rb:
                    normal = offset / max(length, 1e-12)
                    push += magnitude(max(d, MIN_DIST_FRACTION * rb), rb, k1, k2) * normal
                    normals += normal
                    count += 1
        repel[i] = push - kv * count * v[i]  # eq. 16, damping opposing v_i − v_o
        rotation[i] = -1j * w * normals
        normal_sum[i] = normals
        acted |= count > 0
    return acted


@kernel
def escape_kernel(goal: ComplexArray, rotation: ComplexArray, receivers: BoolArray) -> None:
    """Raise each receiving robot's rotational gain w so that the tangential part of
    its goal pull (``goal``, Algorithm 1's term) never opposes the rotational field.

    With a constant w the node pull of a free robot (k_i3 = 9 against w = 10) cancels
    the slide along a wall that leads away from its node, and the robot sits inside a
    U for minutes (docs/control-law.md, "Escaping along a wall").
    """
    for i in range(goal.shape[0]):
        turn = rotation[i]
        if receivers[i] and turn != 0j:
            tangent = turn / abs(turn)
            along = (goal[i] * tangent.conjugate()).real
            if along < 0.0:
                rotation[i] = turn - ESCAPE * along * tangent


@kernel
def yield_kernel(repulsion: ComplexArray, normal_sum: ComplexArray, receivers: BoolArray) -> None:
    """Drop the part of each receiving robot's inter-robot repulsion that pushes it into
    the obstacles in range (``normal_sum`` points away from them).

    Robots are soft and obstacles are hard: without this, a robot between a wall and a
    neighbour that does not yield (the leader feels no repulsion, eq. 21) is pressed
    onto the wall (docs/control-law.md, "Walls before neighbours").
    """
    for i in range(repulsion.shape[0]):
        away = normal_sum[i]
        if receivers[i] and away != 0j:
            unit = away / abs(away)
            into = (repulsion[i] * unit.conjugate()).real
            if into < 0.0:
                repulsion[i] -= into * unit
