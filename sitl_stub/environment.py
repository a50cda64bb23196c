"""The world around the point masses: what each vehicle's estimator gets wrong, and wind.

Three models, each off unless asked for (``--noise``, ``--ekf-resets``, ``--wind``) and
all drawn from one generator seeded by ``--seed``, so a run repeats:

- Estimator error, like a GNSS-aided EKF: the horizontal position and velocity the vehicle
  believes are the truth plus a first-order Gauss-Markov error each (standard deviation
  ``pos``/``vel``, correlation time ``tau``/``vel_tau``), drawn exactly for any step:
  e ← φe + σ√(1−φ²)·w, φ = e^(−dt/τ), started in its stationary distribution. Altitude
  and vertical speed stay exact (PX4 fuses the barometer there; the land detector and
  the altitude hold are not what these models are about).
- Estimator resets: at random times (a Poisson process, mean interval ``every`` s per
  vehicle) the position error jumps by ``size`` metres in a random horizontal direction,
  then decays back at the noise's correlation time. PX4 counts such resets in
  ``vehicle_local_position.xy_reset_counter`` with the jump in ``delta_xy``
  (``msg/VehicleLocalPosition.msg``), and its flight tasks move their position setpoint
  by the same delta (``FlightTask::_checkEkfResetCounters`` in
  ``src/modules/flight_mode_manager/tasks/FlightTask/FlightTask.cpp``), so a hold does not
  fly the jump; the fleet does the same. LOCAL_POSITION_NED carries no counter
  (``src/modules/mavlink/streams/LOCAL_POSITION_NED.hpp``): a ground station sees the jump.
- Wind: a steady wind of ``speed`` m/s blowing toward ``toward`` (degrees counter-clockwise
  from east, the mission frame's angles) plus gusts, a Gauss-Markov velocity per vehicle
  and axis (``gust`` m/s, ``gust_tau`` s: a first-order stand-in for the Dryden spectrum),
  acting on each airborne mass as linear drag ``drag``·(wind − velocity).

The defaults below are this program's own (the stub shares no code with the controller);
the controller's mission ``simulation`` section has the same numbers and ``fly`` passes
every one explicitly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, TypeVar

import numpy as np

#: seed-stream tag so these draws never share a stream with the telemetry jitter
_STREAM = 0x5E15


@dataclass(frozen=True)
class Noise:
    """Estimator error: 1σ horizontal position (m) and velocity (m/s), correlation times (s)."""

    pos: float = 0.3
    vel: float = 0.1
    tau: float = 5.0
    vel_tau: float = 1.0


@dataclass(frozen=True)
class Resets:
    """Estimator resets: mean interval per vehicle (s) and jump size (m)."""

    every: float = 120.0
    size: float = 2.0


@dataclass(frozen=True)
class Wind:
    """Steady wind (m/s, toward degrees CCW from east), gusts (1σ m/s, s), drag (1/s)."""

    speed: float = 0.0
    toward: float = 0.0
    gust: float = 1.0
    gust_tau: float = 2.0
    drag: float = 0.3


M = TypeVar("M", Noise, Resets, Wind)
#: the numbers that must be > 0 (the rest must be >= 0; ``toward`` is any angle)
_POSITIVE = {"tau", "vel_tau", "every", "gust_tau", "drag"}


def parse_model(kind: type[M], text: str) -> M:
    """``KEY=VALUE,...`` (a bare first number is the first key) into a model; keys not
    given keep their defaults. ValueError names the key and what is wrong."""
    names = [f.name for f in fields(kind)]
    values: dict[str, float] = {}
    for k, item in enumerate(part.strip() for part in text.split(",") if part.strip()):
        key, sep, raw = item.partition("=")
        if not sep:
            if k > 0:
                raise ValueError(f"{item!r}: write KEY=VALUE ({', '.join(names)})")
            key, raw = names[0], item
        key = key.strip()
        if key not in names:
            raise ValueError(f"{key!r} is not one of {', '.join(names)}")
        try:
            value = float(raw)
        except ValueError:
            raise ValueError(f"{key}={raw!r} is not a number") from None
        if not math.isfinite(value):
            raise ValueError(f"{key}={raw} must be finite")
        if key != "toward" and (value <= 0 if key in _POSITIVE else value < 0):
            raise ValueError(f"{key}={raw} must be {'> 0' if key in _POSITIVE else '>= 0'}")
        values[key] = value
    return kind(**values)


@dataclass(frozen=True)
class EnvironmentSpec:
    """Which models run (None: off)."""

    noise: Noise | None = None
    resets: Resets | None = None
    wind: Wind | None = None

    @property
    def quiet(self) -> bool:
        return self.noise is None and self.resets is None and self.wind is None


def _gauss_markov(
    state: np.ndarray, sigma: float, tau: float, dt: float, rng: np.random.Generator
) -> None:
    """One exact step of a first-order Gauss-Markov process, in place."""
    phi = math.exp(-dt / tau)
    state *= phi
    state += sigma * math.sqrt(1.0 - phi * phi) * rng.standard_normal(state.shape)


@dataclass
class Environment:
    """The models' state for ``n`` vehicles, stepped with the physics (local NED axes)."""

    spec: EnvironmentSpec
    n: int
    seed: int = 0
    pos_err: np.ndarray = field(init=False)  # (n,3) estimate − truth, m (z stays 0)
    vel_err: np.ndarray = field(init=False)  # (n,3) m/s
    gust: np.ndarray = field(init=False)  # (n,2) north/east gust velocity, m/s
    reset_count: np.ndarray = field(init=False)  # (n,) resets so far (PX4's counter)
    resets: list[tuple[float, int, float, float]] = field(init=False)  # t, i, dN, dE

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng([self.seed, _STREAM])
        self.pos_err = np.zeros((self.n, 3))
        self.vel_err = np.zeros((self.n, 3))
        self.gust = np.zeros((self.n, 2))
        self.reset_count = np.zeros(self.n, dtype=np.int64)
        self.resets = []
        noise, wind = self.spec.noise, self.spec.wind
        if noise is not None:  # stationary from the start: no warm-up transient
            self.pos_err[:, :2] = noise.pos * self.rng.standard_normal((self.n, 2))
            self.vel_err[:, :2] = noise.vel * self.rng.standard_normal((self.n, 2))
        if wind is not None:
            self.gust[:] = wind.gust * self.rng.standard_normal((self.n, 2))
        toward = math.radians(wind.toward) if wind is not None else 0.0
        speed = wind.speed if wind is not None else 0.0
        #: the steady wind in NED (north = sin, east = cos of the mission-frame angle)
        self.steady = np.array([speed * math.sin(toward), speed * math.cos(toward)])

    def step(self, now: float, dt: float) -> np.ndarray | None:
        """Advance the models by ``dt`` to ``now``; the (n,2) reset jumps of this step
        (zero rows for vehicles without one), or None if no vehicle reset."""
        noise, resets, wind = self.spec.noise, self.spec.resets, self.spec.wind
        if noise is not None:
            _gauss_markov(self.pos_err[:, :2], noise.pos, noise.tau, dt, self.rng)
            _gauss_markov(self.vel_err[:, :2], noise.vel, noise.vel_tau, dt, self.rng)
        elif resets is not None:  # a jump still decays, at the default correlation time
            self.pos_err[:, :2] *= math.exp(-dt / Noise.tau)
        if wind is not None:
            _gauss_markov(self.gust, wind.gust, wind.gust_tau, dt, self.rng)
        if resets is None:
            return None
        hit = self.rng.random(self.n) < -math.expm1(-dt / resets.every)
        if not hit.any():
            return None
        angle = self.rng.uniform(0.0, 2 * math.pi, self.n)
        jump = np.zeros((self.n, 2))
        jump[hit, 0] = resets.size * np.cos(angle[hit])
        jump[hit, 1] = resets.size * np.sin(angle[hit])
        self.pos_err[:, :2] += jump
        self.reset_count += hit
        for i in np.flatnonzero(hit).tolist():
            self.resets.append((now, i, float(jump[i, 0]), float(jump[i, 1])))
        return jump

    def wind_velocity(self) -> np.ndarray:
        """(n,2) north/east wind at each vehicle, m/s."""
        return self.steady + self.gust

    def report(self) -> dict[str, Any]:
        """The models and what they did, for the ground-truth report."""
        return {
            "noise": None if self.spec.noise is None else vars(self.spec.noise),
            "ekf_resets": None if self.spec.resets is None else vars(self.spec.resets),
            "wind": None if self.spec.wind is None else vars(self.spec.wind),
            "resets": [
                {"t": round(t, 3), "index": i, "delta_ned": [round(dn, 3), round(de, 3)]}
                for t, i, dn, de in self.resets
            ],
        }
