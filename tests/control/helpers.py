"""Shared builders for the control-core tests."""

from __future__ import annotations

import math

import numpy as np

from swarm_ctl.control import ControlParams
from swarm_ctl.control.params import Obstacle


def params(
    *,
    shape: str = "row",
    spacing: float = 60.0,
    angle_deg: float = 90.0,
    target: tuple[float, float] = (700.0, 350.0),
    approach_deg: float = 0.0,
    obstacles: tuple[Obstacle, ...] = (),
    **overrides: float | str,
) -> ControlParams:
    """Table I parameters (d = 60, λ = 0.5, r^τ = r^β = 25) unless overridden."""
    return ControlParams(
        shape=shape,
        spacing=spacing,
        angle=math.radians(angle_deg),
        lam=0.5,
        target=target,
        approach_angle=math.radians(approach_deg),
        reach_radius=25.0,
        obstacles=obstacles,
        **overrides,  # type: ignore[arg-type]
    )


def xy(*points: tuple[float, float]) -> np.ndarray:
    return np.array(points, dtype=np.float64)
