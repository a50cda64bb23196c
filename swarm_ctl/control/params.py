"""Plain numbers the control core needs, and the home of their defaults.

The core never sees YAML or pydantic: :attr:`swarm_ctl.mission.Mission.control_params`
builds this frozen dataclass, and the mission file's defaults are its field defaults.
Angles are radians, distances metres (or the paper's units), times seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
#: How eq. 9 damps two robots inside each other's repulsion radius (see ControlParams).
RepulsionDamping = Literal["relative", "radial"]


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
    """Everything the control law needs; names follow the paper (Table I).

    The defaults are Table I's values and the limits and trap rule that reproduce the
    paper; the mission file's ``gains``, ``limits`` and ``leader`` take them from here.
    """

    # formation (section III)
    shape: str  # "row" or "centred"
    spacing: float  # d
    angle: float  # δ_d [rad]
    lam: float  # λ, r_r = d − λ
    # target (eq. 10–15)
    target: tuple[float, float]  # p_t (a moving target's is given per step instead)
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
    # limits (horizontal)
    max_speed: float = 15.0  # ‖v_cmd‖ ≤ max_speed
    max_accel: float = 50.0  # ‖u‖ ≤ max_accel
    # leader election (Remark 2): trapped = less than trap_progress of progress toward
    # the target in the last trap_window seconds while farther than trap_min_factor·r^τ
    trap_window: float = 15.0
    trap_progress: float = 10.0
    trap_min_factor: float = 2.0
    obstacles: tuple[Obstacle, ...] = field(default_factory=tuple)
    # inter-robot damping (eq. 9): "relative" damps the whole relative velocity, as the
    # paper writes it; "radial" only its component along the line between the two
    # robots (the closing speed), so robots sliding past each other feel no friction
    repulsion_damping: RepulsionDamping = "radial"

    @property
    def repulsion_radius(self) -> float:
        """r_r = d − λ (section IV-A)."""
        return self.spacing - self.lam

    @property
    def active_radius(self) -> float:
        """r_a = d / 2 (Definition 1)."""
        return self.spacing / 2.0


# --- the same numbers as one float64 vector, for the compiled kernels -----------------
# A kernel call pays a type check per argument; one vector instead of ~25 scalars keeps
# that cost flat. Kernels index it with these names (numba folds them to constants).
(
    P_SPACING,
    P_REP_RADIUS,
    P_TARGET_X,
    P_TARGET_Y,
    P_APPROACH_X,
    P_APPROACH_Y,
    P_REACH,
    P_TURN_X,
    P_TURN_Y,
    P_K_TARGET,
    P_K_ORIENT,
    P_K_REP1,
    P_K_REP2,
    P_K_OBS1,
    P_K_OBS2,
    P_K_HOLD,
    P_K_ADVANCE,
    P_K_FREE,
    P_KD_NODE,
    P_KD_TARGET,
    P_KD_REP,
    P_KD_OBS,
    P_K_ROT,
    P_OBS_RANGE,
    P_MAX_ACCEL,
    P_RADIAL,
    P_CENTRED,
    P_TARGET_VX,
    P_TARGET_VY,
    P_SIZE,
) = range(30)


def pack(params: ControlParams) -> FloatArray:
    """``params`` as the float64 vector the kernels read (see the ``P_*`` indices).

    Angles enter as unit vectors: the approach direction a = (cos β_d, sin β_d) and
    the formation turn (cos δ_d, sin δ_d).
    """
    values = {
        P_SPACING: params.spacing,
        P_REP_RADIUS: params.repulsion_radius,
        P_TARGET_X: params.target[0],
        P_TARGET_Y: params.target[1],
        P_APPROACH_X: np.cos(params.approach_angle),
        P_APPROACH_Y: np.sin(params.approach_angle),
        P_REACH: params.reach_radius,
        P_TURN_X: np.cos(params.angle),
        P_TURN_Y: np.sin(params.angle),
        P_K_TARGET: params.k_target,
        P_K_ORIENT: params.k_orientation,
        P_K_REP1: params.k_rep1,
        P_K_REP2: params.k_rep2,
        P_K_OBS1: params.k_obs1,
        P_K_OBS2: params.k_obs2,
        P_K_HOLD: params.k_node_hold,
        P_K_ADVANCE: params.k_node_advance,
        P_K_FREE: params.k_node_free,
        P_KD_NODE: params.k_damp_node,
        P_KD_TARGET: params.k_damp_target,
        P_KD_REP: params.k_damp_rep,
        P_KD_OBS: params.k_damp_obs,
        P_K_ROT: params.k_rotation,
        P_OBS_RANGE: params.obstacle_range,
        P_MAX_ACCEL: params.max_accel,
        P_RADIAL: 1.0 if params.repulsion_damping == "radial" else 0.0,
        P_CENTRED: 1.0 if params.shape == "centred" else 0.0,
        # the target's velocity v_t: zero for the paper's fixed target; a moving target
        # is written per step (:meth:`swarm_ctl.control.law.Controller.step`)
        P_TARGET_VX: 0.0,
        P_TARGET_VY: 0.0,
    }
    vec = np.empty(P_SIZE, dtype=np.float64)
    for index, value in values.items():
        vec[index] = value
    return vec
