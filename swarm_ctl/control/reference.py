"""The control law as a plain per-vehicle Python loop: the tests' oracle and the
benchmark's baseline.

It reads the paper straightforwardly, with none of the compiled core's shortcuts, and
computes u for a *given* leader (election is :mod:`swarm_ctl.control.leader`'s job).
"""

from __future__ import annotations

import itertools
import math

from swarm_ctl.control.fields import ESCAPE
from swarm_ctl.control.params import Circle, ControlParams, Polyline

Vec = tuple[float, float]


def _sub(a: Vec, b: Vec) -> Vec:
    return a[0] - b[0], a[1] - b[1]


def _norm(a: Vec) -> float:
    return math.hypot(a[0], a[1])


def _radial(dist: float, radius: float, k1: float, k2: float) -> float:
    return (1.0 / dist - 1.0 / radius) * k1 / (dist * dist) - k2 * (dist - radius)


def _nodes(leader: Vec, n_nodes: int, params: ControlParams) -> tuple[list[Vec], int]:
    """Eq. 2–6 with the heading rule near the target, nodes in line order."""
    tx, ty = params.target
    dx, dy = tx - leader[0], ty - leader[1]
    dist = math.hypot(dx, dy)
    ax, ay = math.cos(params.approach_angle), math.sin(params.approach_angle)
    r = params.reach_radius
    if dist <= r:
        hx, hy = ax, ay
    else:
        w = min(1.0, (dist - r) / r)
        hx, hy = w * dx / dist + (1 - w) * ax, w * dy / dist + (1 - w) * ay
        hn = math.hypot(hx, hy)
        hx, hy = (ax, ay) if hn < 1e-9 else (hx / hn, hy / hn)
    c, s = math.cos(params.angle), math.sin(params.angle)
    nx, ny = c * hx - s * hy, s * hx + c * hy
    lead = 0 if params.shape == "row" else n_nodes // 2
    d = params.spacing
    nodes = [
        (leader[0] + (j - lead) * d * nx, leader[1] + (j - lead) * d * ny) for j in range(n_nodes)
    ]
    return nodes, lead


def _closest_on_obstacle(p: Vec, obstacle: Circle | Polyline) -> tuple[float, Vec]:
    """(distance, unit normal from the closest point to p)."""
    if isinstance(obstacle, Circle):
        rel = _sub(p, obstacle.center)
        dc = _norm(rel)
        return dc - obstacle.radius, (rel[0] / dc, rel[1] / dc)
    best: tuple[float, Vec] = (math.inf, (0.0, 0.0))
    pts = obstacle.points
    for a, b in itertools.pairwise(pts):
        ab = _sub(b, a)
        ap = _sub(p, a)
        len2 = ab[0] ** 2 + ab[1] ** 2
        t = 0.0 if len2 == 0 else max(0.0, min(1.0, (ap[0] * ab[0] + ap[1] * ab[1]) / len2))
        rel = (ap[0] - t * ab[0], ap[1] - t * ab[1])
        dist = _norm(rel)
        if dist < best[0]:
            best = (dist, (rel[0] / dist, rel[1] / dist) if dist > 0 else (0.0, 0.0))
    return best


def reference_law(
    params: ControlParams,
    pos: list[Vec],
    vel: list[Vec],
    active: list[bool],
    leader: int,
    target_velocity: Vec = (0.0, 0.0),
) -> list[Vec]:
    """u for every robot (saturated), one robot at a time; the target is
    ``params.target`` moving at ``target_velocity`` (the leader damps on v_l − v_t)."""
    n = len(pos)
    members = [i for i in range(n) if active[i]]
    nodes, lead = _nodes(pos[leader], len(members), params)
    ra, rb = params.active_radius, params.obstacle_range
    vl = vel[leader]
    # Definition 1/2: which robots are inside which active circle; closest one owns it
    owner: dict[int, int] = {lead: leader}
    best_dist: dict[int, float] = {lead: -1.0}
    inside_node: dict[int, int] = {}
    for i in members:
        if i == leader:
            continue
        dists = [_norm(_sub(pos[i], q)) for q in nodes]
        j = min(range(len(nodes)), key=lambda node: dists[node])
        if dists[j] < ra:
            inside_node[i] = j
            if j not in owner or dists[j] < best_dist[j]:
                owner[j], best_dist[j] = i, dists[j]
    u: list[Vec] = []
    for i in range(n):
        if not active[i]:
            u.append((0.0, 0.0))
            continue
        g, r = (0.0, 0.0), (0.0, 0.0)  # goal pull (node or target), repulsion
        if i == leader:
            rel_v = (vel[i][0] - target_velocity[0], vel[i][1] - target_velocity[1])
            g = _leader_terms(pos[i], rel_v, params)
        else:
            g = _node_pull(i, pos, vel[i], vl, nodes, inside_node, owner, lead, params)
            r = _repulsion(i, pos, vel, params)
        o, normal = (0.0, 0.0), (0.0, 0.0)  # obstacle push with damping, Σ n^o
        for obstacle in params.obstacles:
            dist, (nx, ny) = _closest_on_obstacle(pos[i], obstacle)
            if dist <= rb:
                mag = _radial(max(dist, 1e-4 * rb), rb, params.k_obs1, params.k_obs2)
                o = (o[0] + mag * nx - params.k_damp_obs * vel[i][0],
                     o[1] + mag * ny - params.k_damp_obs * vel[i][1])  # fmt: skip
                normal = (normal[0] + nx, normal[1] + ny)
        rot = (params.k_rotation * normal[1], -params.k_rotation * normal[0])
        if i != leader and normal != (0.0, 0.0):
            rot = _escape(g, rot)
            r = _yield(r, normal)
        fx = g[0] + r[0] + o[0] + rot[0]
        fy = g[1] + r[1] + o[1] + rot[1]
        norm = math.hypot(fx, fy)
        if norm > params.max_accel:
            fx, fy = fx * params.max_accel / norm, fy * params.max_accel / norm
        u.append((fx, fy))
    return u


def _leader_terms(p: Vec, v: Vec, params: ControlParams) -> Vec:
    """Eq. 10–15 for the leader; ``v`` its velocity relative to the target's."""
    rel = _sub(p, params.target)
    dist = _norm(rel)
    mag = -params.k_target * (dist / params.reach_radius if dist < params.reach_radius else 1.0)
    fx = mag * rel[0] / dist if dist > 0 else 0.0
    fy = mag * rel[1] / dist if dist > 0 else 0.0
    ax, ay = math.cos(params.approach_angle), math.sin(params.approach_angle)
    xl = rel[0] * ax + rel[1] * ay
    bx, by = params.target[0] + xl * ax, params.target[1] + xl * ay
    fx += -params.k_orientation * (p[0] - bx) - params.k_damp_target * v[0]
    fy += -params.k_orientation * (p[1] - by) - params.k_damp_target * v[1]
    return fx, fy


def _node_pull(
    i: int,
    pos: list[Vec],
    v: Vec,
    vl: Vec,
    nodes: list[Vec],
    inside_node: dict[int, int],
    owner: dict[int, int],
    lead: int,
    params: ControlParams,
) -> Vec:
    """Algorithm 1 for follower i, with its damping toward the leader's velocity."""
    j = inside_node.get(i, -1)
    if j >= 0 and owner.get(j) == i:
        pred = j - (1 if j > lead else -1 if j < lead else 0)
        goal, gain = (j, params.k_node_hold) if pred in owner else (pred, params.k_node_advance)
        e = _sub(pos[i], nodes[goal])
        fx, fy = -gain * e[0], -gain * e[1]
    else:
        free = [j for j in range(len(nodes)) if j not in owner]
        goal = min(free, key=lambda j: _norm(_sub(pos[i], nodes[j])))
        e = _sub(pos[i], nodes[goal])
        en = _norm(e)
        fx, fy = -params.k_node_free * e[0] / en, -params.k_node_free * e[1] / en
    return fx - params.k_damp_node * (v[0] - vl[0]), fy - params.k_damp_node * (v[1] - vl[1])


def _repulsion(i: int, pos: list[Vec], vel: list[Vec], params: ControlParams) -> Vec:
    """Eq. 7–9 on robot i from every other robot within r_r."""
    fx, fy = 0.0, 0.0
    for k in range(len(pos)):
        if k == i:
            continue
        rel = _sub(pos[i], pos[k])
        dist = _norm(rel)
        if dist <= params.repulsion_radius:
            mag = _radial(dist, params.repulsion_radius, params.k_rep1, params.k_rep2)
            dvx, dvy = vel[i][0] - vel[k][0], vel[i][1] - vel[k][1]
            if params.repulsion_damping == "radial":
                ux, uy = rel[0] / dist, rel[1] / dist
                closing = dvx * ux + dvy * uy
                dvx, dvy = closing * ux, closing * uy
            fx += mag * rel[0] / dist - params.k_damp_rep * dvx
            fy += mag * rel[1] / dist - params.k_damp_rep * dvy
    return fx, fy


def _escape(goal: Vec, rot: Vec) -> Vec:
    """The rotational field, raised by ESCAPE times the goal pull's opposing part."""
    norm = _norm(rot)
    if norm == 0.0:
        return rot
    tx, ty = rot[0] / norm, rot[1] / norm
    along = goal[0] * tx + goal[1] * ty
    if along >= 0.0:
        return rot
    return rot[0] - ESCAPE * along * tx, rot[1] - ESCAPE * along * ty


def _yield(rep: Vec, normal: Vec) -> Vec:
    """The repulsion without its part toward the obstacles (``normal`` points away)."""
    norm = _norm(normal)
    nx, ny = normal[0] / norm, normal[1] / norm
    into = rep[0] * nx + rep[1] * ny
    if into >= 0.0:
        return rep
    return rep[0] - into * nx, rep[1] - into * ny
