"""Figures in the style of the paper: trajectories (Figs. 5, 6, 8) and α(t) (Fig. 7).

Works from a :class:`~swarm_ctl.record.trajectory.Trajectory` so the flight log gets the same
pictures as the simulator. Drawn as in the paper: the desired formation's nodes as red
circles (active-circle radius r_a) at a few instants, the robots as blue markers at
those instants with their paths, obstacles in black, the target as a star and the
approach line dashed; leader changes are marked and listed in the legend.
Uses matplotlib's Agg backend (no display needed).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Circle as CirclePatch

from swarm_ctl.control import Circle, ControlParams, LeaderChanged
from swarm_ctl.control.geometry import formation_nodes
from swarm_ctl.record.metrics import RouteTrace, alpha_series
from swarm_ctl.record.trajectory import Trajectory

MARKERS = ("s", "^", "D", "o", "v", "p", "h", "<", ">", "*", "P", "X")


def _snapshots(traj: Trajectory, count: int) -> list[int]:
    """Sample indices of `count` evenly spaced instants, the last one included."""
    return sorted({int(np.rint(k)) for k in np.linspace(0, traj.t.size - 1, count)})


def _draw_obstacles(ax: Axes, params: ControlParams) -> None:
    for obs in params.obstacles:
        if isinstance(obs, Circle):
            ax.add_patch(CirclePatch(obs.center, obs.radius, color="black", zorder=3))
        else:
            pts = np.asarray(obs.points)
            ax.plot(pts[:, 0], pts[:, 1], color="black", lw=3, zorder=3, solid_capstyle="round")


def _draw_route(ax: Axes, params: ControlParams, route: RouteTrace | None, span: float) -> None:
    """Every leg's target where it began; a moving target's path dotted."""
    if route is None:
        _draw_target(ax, params, span)
        return
    ax.plot(*route.target.T, ls=":", color="darkgoldenrod", lw=1.2, label="target's path")
    for leg, leg_params in enumerate(route.params):
        rows = np.flatnonzero(route.leg == leg)
        if rows.size:
            at = dataclasses.replace(leg_params, target=tuple(route.target[rows[-1]]))
            _draw_target(ax, at, span, first=leg == 0)
            ax.annotate(f"leg {leg + 1}", at.target, textcoords="offset points",
                        xytext=(8, 6), fontsize=8)  # fmt: skip


def _draw_target(ax: Axes, params: ControlParams, span: float, first: bool = True) -> None:
    tx, ty = params.target
    a = (math.cos(params.approach_angle), math.sin(params.approach_angle))
    ax.plot(
        [tx - span * a[0], tx + 0.1 * span * a[0]],
        [ty - span * a[1], ty + 0.1 * span * a[1]],
        ls="--",
        color="grey",
        lw=0.8,
        label="approach line (β_d)" if first else None,
    )
    label = "target" if first else None
    ax.plot(tx, ty, marker="*", ms=16, color="gold", mec="black", zorder=5, label=label)
    ax.add_patch(CirclePatch((tx, ty), params.reach_radius, fill=False, ls=":", color="grey"))


def _draw_nodes(ax: Axes, traj: Trajectory, params: ControlParams, k: int, first: bool) -> None:
    """The nodes the controller aimed at at sample ``k`` (``params``: that sample's)."""
    lead = int(traj.leader[k])
    if lead < 0:
        return
    known = int(np.isfinite(traj.pos[k]).all(axis=1).sum())
    nodes = formation_nodes(complex(*traj.pos[k, lead]), known, params)
    for m, (x, y) in enumerate(nodes):
        ax.add_patch(
            CirclePatch(
                (x, y),
                params.active_radius,
                fill=False,
                color="red",
                lw=0.8,
                label="nodes (r_a)" if first and m == 0 else None,
            )
        )


def plot_trajectories(
    traj: Trajectory,
    params: ControlParams,
    path: str | Path,
    *,
    events: Sequence[object] = (),
    title: str = "",
    snapshots: int = 5,
    route: RouteTrace | None = None,
) -> Path:
    """Write the trajectory figure (PNG) and return its path (``route``: the legs and
    the target per sample, for a run of several legs or a moving target)."""
    fig, ax = plt.subplots(figsize=(10, 8))
    cmap = plt.get_cmap("tab10")
    n = traj.ids.size
    snaps = _snapshots(traj, snapshots)
    for i in range(n):
        color = cmap(i % 10)
        ax.plot(traj.pos[:, i, 0], traj.pos[:, i, 1], lw=0.9, color=color, alpha=0.8)
        ax.plot(
            *traj.pos[0, i],
            marker="o",
            ms=4,
            color="black",
            zorder=4,
            label="start" if i == 0 else None,
        )
        marker = MARKERS[i % len(MARKERS)]
        ax.plot(
            traj.pos[snaps, i, 0],
            traj.pos[snaps, i, 1],
            ls="none",
            marker=marker,
            ms=6,
            color="tab:blue",
            mec=color,
            mew=1.5,
            zorder=4,
            label=f"id {traj.ids[i]}" if n <= 12 else None,
        )
    for j, k in enumerate(snaps):
        _draw_nodes(ax, traj, params if route is None else route.at(k), k, first=j == 0)
        lead = int(traj.leader[k])
        if lead >= 0:
            ax.annotate(
                f"t={traj.t[k]:.0f}s",
                traj.pos[k, lead],
                textcoords="offset points",
                xytext=(6, -12),
                fontsize=7,
                color="dimgray",
            )
    _draw_leader_changes(ax, traj, events)
    _draw_obstacles(ax, params)
    finite = traj.pos[np.isfinite(traj.pos).all(axis=2)]
    span = float(np.ptp(finite[:, 0])) if finite.size else 100.0
    _draw_route(ax, params, route, max(span, 1.0))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(title or "trajectories")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7, loc="best", ncol=2)
    return _save(fig, path)


def _draw_leader_changes(ax: Axes, traj: Trajectory, events: Sequence[object]) -> None:
    changes = [e for e in events if isinstance(e, LeaderChanged) and e.reason != "initial"]
    for e in changes:
        k = int(np.searchsorted(traj.t, e.t))
        k = min(k, traj.t.size - 1)
        for row, label in ((e.old, "old leader"), (e.new, "new leader")):
            if 0 <= row < traj.ids.size:
                ax.plot(*traj.pos[k, row], marker="x", ms=12, mew=2, color="magenta", zorder=6)
                ax.annotate(
                    f"{label} ({e.reason}, t={e.t:.0f}s)",
                    traj.pos[k, row],
                    textcoords="offset points",
                    xytext=(8, 8),
                    fontsize=8,
                    color="magenta",
                )


def plot_alpha(
    traj: Trajectory,
    params: ControlParams,
    path: str | Path,
    *,
    events: Sequence[object] = (),
    title: str = "",
    route: RouteTrace | None = None,
) -> Path:
    """Write α(t) in degrees (Fig. 7) with leader changes marked; return the path."""
    alpha = np.degrees(alpha_series(traj, params, route))
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(traj.t, alpha, color="tab:blue", lw=1.2, label="α")
    ax.axhline(0.0, color="grey", lw=0.6)
    for e in events:
        if isinstance(e, LeaderChanged) and e.reason != "initial":
            ax.axvline(e.t, color="magenta", ls="--", lw=1.0, label=f"leader change ({e.reason})")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("α [deg]")
    ax.set_title(title or "motion direction α = ∠(p_l − p_t, p_β − p_t)")
    ax.grid(True, lw=0.3)
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    ax.legend(unique.values(), unique.keys(), fontsize=8)
    return _save(fig, path)


def _save(fig: plt.Figure, path: str | Path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
