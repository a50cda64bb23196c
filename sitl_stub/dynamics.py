"""Point-mass multicopters, all vehicles stepped at once with numpy.

Each vehicle's velocity follows a commanded velocity with a first-order lag (time constant
``tau``), under horizontal/vertical acceleration limits and speed limits, roughly how PX4's
position controller makes a multicopter respond. The commanded velocity comes from the
vehicle's Guidance: position targets through a P gain, velocity targets directly,
acceleration-only targets as feed-forward. Positions are each vehicle's local NED frame
(origin at its start point on the ground, so the ground is z = 0 and z < 0 is up).

With an :class:`~sitl_stub.environment.Environment` the controller acts on the estimate
(truth plus the estimator's error), as PX4's does, and what it reports is the estimate;
the arrays ``pos``/``vel`` stay the truth (collisions, the report). Wind pushes the mass,
and PX4's velocity integrator (MPC_XY_VEL_I_ACC) pushes back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .environment import Environment

NAN = float("nan")
Vec3 = tuple[float, float, float]
NAN3: Vec3 = (NAN, NAN, NAN)
GRAVITY = 9.81
POS_GAIN = 1.0  # 1/s, PX4 MPC_XY_P / MPC_Z_P ≈ 0.95 / 1.0
YAW_GAIN = 2.0  # 1/s
YAW_RATE_MAX = math.radians(60.0)
GROUND_EPS = 0.02  # m above ground that still counts as ground contact
LIFTOFF_VZ = -0.3  # m/s: a commanded climb faster than this lifts off
#: PX4's horizontal velocity gains, MPC_XY_VEL_P_ACC = 1.8 and MPC_XY_VEL_I_ACC = 0.4
#: (src/modules/mc_pos_control/multicopter_position_control_gain_params.yaml). The stub's
#: proportional gain is 1/tau; its integral gain keeps PX4's ratio to it, so a steady
#: wind is worked off on PX4's time scale (about 4 s).
PX4_VEL_P, PX4_VEL_I = 1.8, 0.4


class Guidance(NamedTuple):
    """What the flight controller asks of the point mass; NaN = not controlled.

    A NamedTuple, not a dataclass: one is built per setpoint received, so it must be cheap.
    """

    pos: Vec3 = NAN3
    vel: Vec3 = (0.0, 0.0, 0.0)
    acc: Vec3 = NAN3
    yaw: float = NAN
    yaw_rate: float = NAN
    max_xy: float = 12.0
    max_up: float = 3.0
    max_down: float = 1.5
    acc_hor: float = 5.0  # MPC_ACC_HOR_MAX
    acc_up: float = 4.0  # MPC_ACC_UP_MAX
    acc_down: float = 3.0  # MPC_ACC_DOWN_MAX


@dataclass(frozen=True)
class Kin:
    """One point mass at one instant, local NED: what a vehicle's commander sees of it."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    yaw: float = 0.0

    @property
    def on_ground(self) -> bool:
        return self.z >= -GROUND_EPS


@dataclass
class Snapshot:
    """Plain-Python copies of the fleet arrays for one tick (numpy scalars are slow)."""

    now: float
    pos: list[list[float]]
    vel: list[list[float]]
    acc: list[list[float]]
    yaw: list[float]
    yaw_rate: list[float]
    roll: list[float]
    pitch: list[float]
    _kins: dict[int, Kin] = field(default_factory=dict, repr=False, compare=False)

    def kin(self, i: int) -> Kin:
        """Vehicle i's point mass (built once per snapshot)."""
        kin = self._kins.get(i)
        if kin is None:
            p, v = self.pos[i], self.vel[i]
            kin = self._kins[i] = Kin(p[0], p[1], p[2], v[0], v[1], v[2], self.yaw[i])
        return kin


class Fleet:
    """State and guidance arrays of all vehicles; ``step`` advances them together."""

    def __init__(self, n: int, tau: float = 0.25, env: Environment | None = None) -> None:
        self.n = n
        self.tau = tau
        self.env = env
        self.now = 0.0
        #: the velocity loop's integral term (N,2) m/s², stepped only under wind: without
        #: a disturbance PX4's stays near zero and the lag above is the whole response
        self.vel_int = np.zeros((n, 2))
        self.vel_i_gain = PX4_VEL_I * (1.0 / tau) / PX4_VEL_P
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.acc = np.zeros((n, 3))
        self.yaw = np.zeros(n)
        self.yaw_rate = np.zeros(n)
        self.armed = np.zeros(n, dtype=bool)
        self.g_pos = np.full((n, 3), NAN)
        self.g_vel = np.zeros((n, 3))
        self.g_acc = np.full((n, 3), NAN)
        self.g_yaw = np.full(n, NAN)
        self.g_yaw_rate = np.full(n, NAN)
        self.max_xy = np.full(n, 12.0)
        self.max_up = np.full(n, 3.0)
        self.max_down = np.full(n, 1.5)
        self.acc_hor = np.full(n, 5.0)
        self.acc_up = np.full(n, 4.0)
        self.acc_down = np.full(n, 3.0)

    def set_guidances(self, idx: list[int], guidances: list[Guidance]) -> None:
        """Install several vehicles' guidance at once (one array assignment per field)."""
        self.g_pos[idx] = [g.pos for g in guidances]
        self.g_vel[idx] = [g.vel for g in guidances]
        self.g_acc[idx] = [g.acc for g in guidances]
        self.g_yaw[idx] = [g.yaw for g in guidances]
        self.g_yaw_rate[idx] = [g.yaw_rate for g in guidances]
        self.max_xy[idx] = [g.max_xy for g in guidances]
        self.max_up[idx] = [g.max_up for g in guidances]
        self.max_down[idx] = [g.max_down for g in guidances]
        self.acc_hor[idx] = [g.acc_hor for g in guidances]
        self.acc_up[idx] = [g.acc_up for g in guidances]
        self.acc_down[idx] = [g.acc_down for g in guidances]

    def on_ground(self) -> np.ndarray:
        """Vehicles touching the ground."""
        return self.pos[:, 2] >= -GROUND_EPS

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity as the vehicle's estimator has them (the truth without
        an environment)."""
        if self.env is None:
            return self.pos, self.vel
        return self.pos + self.env.pos_err, self.vel + self.env.vel_err

    def _commanded_velocity(self, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """Velocity each controller asks for, before limits, from the estimate."""
        has_pos = ~np.isnan(self.g_pos)
        has_vel = ~np.isnan(self.g_vel)
        has_acc = ~np.isnan(self.g_acc)
        v = np.where(has_pos, POS_GAIN * (np.nan_to_num(self.g_pos) - pos), 0.0)
        v = v + np.where(has_vel, np.nan_to_num(self.g_vel), 0.0)
        acc_only = has_acc & ~has_pos & ~has_vel
        v = np.where(acc_only, vel + np.nan_to_num(self.g_acc) * self.tau, v)
        # Speed limits of the controller.
        h = np.hypot(v[:, 0], v[:, 1])
        scale = np.where(h > self.max_xy, self.max_xy / np.maximum(h, 1e-9), 1.0)
        v[:, 0] *= scale
        v[:, 1] *= scale
        v[:, 2] = np.clip(v[:, 2], -self.max_up, self.max_down)
        return v

    def _acceleration(self, v_cmd: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """First-order lag toward v_cmd plus feed-forward, under acceleration limits."""
        a = (v_cmd - vel) / self.tau
        ff = ~np.isnan(self.g_acc) & (~np.isnan(self.g_vel) | ~np.isnan(self.g_pos))
        a = a + np.where(ff, np.nan_to_num(self.g_acc), 0.0)
        h = np.hypot(a[:, 0], a[:, 1])
        scale = np.where(h > self.acc_hor, self.acc_hor / np.maximum(h, 1e-9), 1.0)
        a[:, 0] *= scale
        a[:, 1] *= scale
        a[:, 2] = np.clip(a[:, 2], -self.acc_up, self.acc_down)
        return a

    def _wind(
        self, env: Environment, v_cmd: np.ndarray, vel: np.ndarray, grounded: np.ndarray, dt: float
    ) -> np.ndarray:
        """(N,2) drag of the wind on every airborne mass, plus the velocity loop's integral
        term that works it off (clamped to the tilt the controller may use)."""
        wind = env.spec.wind
        assert wind is not None
        airborne = (self.armed & ~grounded)[:, None]
        # the velocity loop runs under position and velocity targets (acceleration-only
        # setpoints bypass it in PX4, and so they do here)
        looped = ~(
            np.isnan(self.g_pos[:, :2]).all(axis=1) & np.isnan(self.g_vel[:, :2]).all(axis=1)
        )
        error = np.where(looped[:, None], v_cmd[:, :2] - vel[:, :2], 0.0)
        self.vel_int += self.vel_i_gain * error * dt
        self.vel_int = np.where(airborne, self.vel_int, 0.0)
        h = np.hypot(self.vel_int[:, 0], self.vel_int[:, 1])
        scale = np.where(h > self.acc_hor, self.acc_hor / np.maximum(h, 1e-9), 1.0)
        self.vel_int *= scale[:, None]
        drag = wind.drag * (env.wind_velocity() - self.vel[:, :2])
        return np.where(airborne, drag + self.vel_int, 0.0)

    def _yaw_step(self, dt: float) -> None:
        err = np.mod(np.nan_to_num(self.g_yaw) - self.yaw + np.pi, 2 * np.pi) - np.pi
        rate = np.where(
            ~np.isnan(self.g_yaw),
            YAW_GAIN * err,
            np.where(~np.isnan(self.g_yaw_rate), np.nan_to_num(self.g_yaw_rate), 0.0),
        )
        rate = np.where(self.armed & ~self.on_ground(), rate, 0.0)
        self.yaw_rate = np.clip(rate, -YAW_RATE_MAX, YAW_RATE_MAX)
        self.yaw = np.mod(self.yaw + self.yaw_rate * dt + np.pi, 2 * np.pi) - np.pi

    def step(self, dt: float) -> None:
        """Advance every vehicle by dt seconds."""
        self.now += dt
        env = self.env
        if env is not None:
            jump = env.step(self.now, dt)
            if jump is not None:  # PX4's flight tasks move a position setpoint with it
                self.g_pos[:, :2] += jump
        pos, vel = self.estimate()
        v_cmd = self._commanded_velocity(pos, vel)
        a = self._acceleration(v_cmd, vel)
        grounded = self.on_ground()
        if env is not None and env.spec.wind is not None:
            a[:, :2] += self._wind(env, v_cmd, vel, grounded, dt)
        # Armed on the ground: no lift-off unless a climb is commanded (thrust too low).
        stay = grounded & (v_cmd[:, 2] > LIFTOFF_VZ)
        a[stay] = 0.0
        # Disarmed: on the ground nothing moves, in the air it falls.
        falling = ~self.armed
        a[falling] = (0.0, 0.0, GRAVITY)
        self.acc = a
        self.vel += a * dt
        self.pos += self.vel * dt
        below = self.pos[:, 2] > 0.0
        self.pos[below, 2] = 0.0
        # Ground contact stops the mass (no bounce, no sliding without a climb command).
        self.vel[below | stay | (grounded & falling)] = 0.0
        self._yaw_step(dt)

    def snapshot(self, now: float) -> Snapshot:
        """The fleet's state now, as plain Python lists."""
        roll, pitch = self.attitude()
        pos, vel = self.estimate()
        return Snapshot(
            now,
            pos.tolist(),
            vel.tolist(),
            self.acc.tolist(),
            self.yaw.tolist(),
            self.yaw_rate.tolist(),
            roll.tolist(),
            pitch.tolist(),
        )

    def attitude(self) -> tuple[np.ndarray, np.ndarray]:
        """Roll and pitch (rad) that would produce the current acceleration."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        fwd = c * self.acc[:, 0] + s * self.acc[:, 1]
        right = -s * self.acc[:, 0] + c * self.acc[:, 1]
        lift = np.maximum(GRAVITY - self.acc[:, 2], 1.0)
        pitch = np.arctan2(-fwd, lift)
        roll = np.arctan2(right * np.cos(pitch), lift)
        flying = self.armed & ~self.on_ground()
        return np.where(flying, roll, 0.0), np.where(flying, pitch, 0.0)
