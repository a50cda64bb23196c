"""The fast simulator's world: estimator error, estimator resets and wind.

The same three models as the bundled stub's (``sitl_stub/environment.py``; the two
share no code, as the stub shares none with the controller), in the mission frame
(east, north), with the mission's ``simulation`` settings as their one set of
defaults:

- the position and velocity the controller is told are the truth plus a first-order
  Gauss-Markov error each, drawn exactly for any step (e ← φe + σ√(1−φ²)·w,
  φ = e^(−dt/τ)), started stationary;
- an estimator reset adds a jump of ``size`` m in a random direction to the position
  error (Poisson, mean ``interval`` s per vehicle), which then decays at the noise's
  correlation time;
- wind (steady plus Gauss-Markov gusts per vehicle and axis) pulls each vehicle as linear
  drag ``drag``·(wind − velocity); the flight controller's velocity loop (PX4's PI,
  :data:`VEL_I_RATIO`) fights it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarm_ctl.control.params import FloatArray
from swarm_ctl.mission import EkfResets, Noise, Simulation, Wind

#: PX4's horizontal velocity loop: MPC_XY_VEL_I_ACC / MPC_XY_VEL_P_ACC = 0.4 / 1.8
#: (src/modules/mc_pos_control/multicopter_position_control_gain_params.yaml). With the
#: simulator's proportional gain 1/lag, the integral gain keeps this ratio to it.
VEL_I_RATIO = 0.4 / 1.8
_STREAM = 0x5E15  # the seed stream of these draws (the stub uses its own generator)


def _gauss_markov(
    state: FloatArray, sigma: float, tau: float, dt: float, rng: np.random.Generator
) -> None:
    phi = math.exp(-dt / tau)
    state *= phi
    state += sigma * math.sqrt(1.0 - phi * phi) * rng.standard_normal(state.shape)


@dataclass
class SimEnvironment:
    """The models' state for ``n`` vehicles (None: that model is off)."""

    n: int
    noise: Noise | None = None
    resets: EkfResets | None = None
    wind: Wind | None = None
    seed: int = 0
    pos_err: FloatArray = field(init=False)  # (n,2) told − true position, m
    vel_err: FloatArray = field(init=False)  # (n,2) m/s
    gust: FloatArray = field(init=False)  # (n,2) m/s
    vel_int: FloatArray = field(init=False)  # (n,2) the velocity loop's integral, m/s²
    reset_count: FloatArray = field(init=False)  # (n,) resets so far
    reset_times: list[tuple[float, int]] = field(init=False)

    @classmethod
    def from_settings(cls, n: int, sim: Simulation) -> SimEnvironment | None:
        """The mission's models, or None when all are off."""
        if sim.noise is None and sim.ekf_resets is None and sim.wind is None:
            return None
        return cls(n, sim.noise, sim.ekf_resets, sim.wind, sim.seed)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng([self.seed, _STREAM])
        n = self.n
        self.pos_err, self.vel_err = np.zeros((n, 2)), np.zeros((n, 2))
        self.gust, self.vel_int = np.zeros((n, 2)), np.zeros((n, 2))
        self.reset_count = np.zeros(n)
        self.reset_times = []
        if self.noise is not None:
            self.pos_err[:] = self.noise.position * self.rng.standard_normal((n, 2))
            self.vel_err[:] = self.noise.velocity * self.rng.standard_normal((n, 2))
        wind = self.wind
        if wind is not None:
            self.gust[:] = wind.gust * self.rng.standard_normal((n, 2))
            heading = np.array([math.cos(wind.direction), math.sin(wind.direction)])
            self.steady = wind.speed * heading

    def step(self, t: float, dt: float) -> None:
        """Advance the error and gust processes by ``dt`` (to time ``t``)."""
        noise, resets, wind = self.noise, self.resets, self.wind
        if noise is not None:
            _gauss_markov(self.pos_err, noise.position, noise.correlation_time, dt, self.rng)
            _gauss_markov(
                self.vel_err, noise.velocity, noise.velocity_correlation_time, dt, self.rng
            )
        elif resets is not None:
            self.pos_err *= math.exp(-dt / Noise().correlation_time)
        if wind is not None:
            _gauss_markov(self.gust, wind.gust, wind.gust_time, dt, self.rng)
        if resets is not None:
            hit = self.rng.random(self.n) < -math.expm1(-dt / resets.interval)
            if hit.any():
                angle = self.rng.uniform(0.0, 2 * math.pi, int(hit.sum()))
                self.pos_err[hit] += resets.size * np.column_stack([np.cos(angle), np.sin(angle)])
                self.reset_count += hit
                self.reset_times.extend((t, int(i)) for i in np.flatnonzero(hit))

    def told(self, pos: FloatArray, vel: FloatArray) -> tuple[FloatArray, FloatArray]:
        """What the controller is told: the estimate of each vehicle."""
        return pos + self.pos_err, vel + self.vel_err

    def command(self, v_cmd: FloatArray, vel: FloatArray, lag: float, dt: float) -> FloatArray:
        """The velocity each vehicle's lag tracks this period: the setpoint, minus its
        velocity estimate's error (the loop closes on the estimate), plus τ times the
        wind's drag and the loop's integral term (held over the period), so the exact
        first-order step of the engine integrates them."""
        if self.wind is None:
            return v_cmd - self.vel_err
        told = vel + self.vel_err
        self.vel_int += VEL_I_RATIO / lag * (v_cmd - told) * dt
        drag = self.wind.drag * (self.steady + self.gust - vel)
        return v_cmd - self.vel_err + lag * (drag + self.vel_int)
