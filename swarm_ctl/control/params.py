"""Plain numbers the control core needs, decoupled from the mission file format.

The core never sees YAML or pydantic: :func:`swarm_ctl.mission.Mission.control_params`
builds this frozen dataclass, and the core reads only it. That keeps the core a pure
function that the simulator, the MAVLink controller and the benchmarks call alike.
Angles are radians, distances metres (or the paper's units), times seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Circle:
    """A circular obstacle."""

    center: tuple[float, float]
    radius: float


@dataclass(frozen=True)
class Polyline:
    """An open polyline obstacle (a wall, a U); its closest point stands for p_o."""

    points: tuple[tuple[float, float], ...]


Obstacle = Circle | Polyline


@dataclass(frozen=True)
class ControlParams:
    """Everything the control law needs; names follow the paper (Table I)."""

    # formation (section III)
    shape: str  # "row" or "centred"
    spacing: float  # d
    angle: float  # δ_d [rad]
    lam: float  # λ, r_r = d − λ
    # target (eq. 10–15)
    target: tuple[float, float]  # p_t
    approach_angle: float  # β_d [rad]
    reach_radius: float  # r^τ
    # gains (Table I)
    k_target: float = 9.0  # k_l1^t
    k_orientation: float = 0.6  # k_l2^t
    k_rep1: float = 80.0  # k_i1^k
    k_rep2: float = 12.0  # k_i2^k
    k_obs1: float = 90.0  # k_i1^o
    k_obs2: float = 15.0  # k_i2^o
    k_node_hold: float = 3.0  # k_i1^j
    k_node_advance: float = 4.0  # k_i2^j
    k_node_free: float = 9.0  # k_i3^j
    k_damp_node: float = 1.4  # k_iv^j
    k_damp_target: float = 1.4  # k_lv^t
    k_damp_rep: float = 1.4  # k_iv^k
    k_damp_obs: float = 1.4  # k_iv^o
    k_rotation: float = 10.0  # w (rotational escape field magnitude)
    obstacle_range: float = 25.0  # r^β
    # limits
    max_speed: float = 15.0
    max_accel: float = 50.0
    # leader election (Remark 2): trapped = less than trap_progress of progress toward
    # the target in the last trap_window seconds while farther than trap_min_factor·r^τ
    trap_window: float = 15.0
    trap_progress: float = 10.0
    trap_min_factor: float = 2.0
    obstacles: tuple[Obstacle, ...] = field(default_factory=tuple)
    # inter-robot damping (eq. 9): "relative" damps the whole relative velocity, as the
    # paper writes it; "radial" only its component along the line between the two
    # robots (the closing speed), so robots sliding past each other feel no friction —
    # formation completes much sooner (fig5a: ≈ 150 s instead of ≈ 250 s).
    repulsion_damping: str = "relative"

    @property
    def repulsion_radius(self) -> float:
        """r_r = d − λ (section IV-A)."""
        return self.spacing - self.lam

    @property
    def active_radius(self) -> float:
        """r_a = d / 2 (Definition 1)."""
        return self.spacing / 2.0
