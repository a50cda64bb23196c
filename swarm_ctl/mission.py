"""Mission files: a validated model of one formation flight.

A mission is YAML (see ``docs/mission-format.md``). :func:`load_mission` parses and
validates it with pydantic and turns every problem into a :class:`MissionError` whose
``problems`` are one line each, ``FILE: field.path: what is wrong``, so the CLI can
print them and exit 2 instead of showing a traceback. The model is the only place that
knows the file format; the control core gets plain numbers via
:attr:`Mission.control_params`.

Every number has physical bounds (the ``Field(ge=..., le=...)`` below, the table in
``docs/mission-format.md``): a spacing of 1e300 m or a gain of 1e300 is a typo, not a
mission, and NaN or infinity is never a value. Beyond the single fields, the geometry
must be possible: starts and target clear of the obstacles and inside the geofence,
the flight altitudes inside its altitude band, one link per vehicle.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from functools import cached_property
from pathlib import Path
from typing import Annotated, Any, Literal, Self

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from swarm_ctl.control.params import (
    Circle,
    ControlParams,
    Obstacle,
    Polyline,
    RepulsionDamping,
)
from swarm_ctl.control.target import Constant, TargetMotion, Track
from swarm_ctl.mavlink.links import Link, LinkError, parse_link

FloatArray = np.ndarray[Any, np.dtype[np.float64]]

_ANGLE = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(deg|rad)\s*$")


def parse_angle(value: object) -> float:
    """Read ``60deg`` or ``1.047rad`` as radians; a bare number is refused.

    Angles in missions must carry their unit: a bare ``90`` could mean degrees or
    radians, and guessing wrong turns the formation by a large angle.
    """
    if isinstance(value, bool) or not isinstance(value, str | int | float):
        raise ValueError("an angle is a string with a unit, e.g. 60deg or 1.047rad")
    if isinstance(value, int | float):
        raise ValueError(f"angle {value!r} needs a unit: write {value}deg or {value}rad")
    match = _ANGLE.match(value)
    if match is None:
        raise ValueError(f"cannot read angle {value!r}: write e.g. 60deg or 1.047rad")
    number, unit = float(match.group(1)), match.group(2)
    return math.radians(number) if unit == "deg" else number


#: The largest angle a mission may write (one full turn either way).
MAX_ANGLE = 2 * math.pi


def parse_bounded_angle(value: object) -> float:
    """:func:`parse_angle`, and within one turn either way (±360deg)."""
    angle = parse_angle(value)
    if not (math.isfinite(angle) and abs(angle) <= MAX_ANGLE):
        raise ValueError(f"angle {value!r} is more than one turn: write it within ±360deg")
    return angle


# -- the bounds (docs/mission-format.md, "Bounds") --------------------------------------
#: metres from home any position may be: far beyond a radio's range, short of the
#: distances where the flat local frame stops being one
MAX_DISTANCE = 100_000.0
MAX_LENGTH = 10_000.0  # m: a radius, a range, a spacing-like length
MAX_GAIN = 1_000.0  # Table I's gains are 0.6..90
MAX_SPEED = 100.0  # m/s: past any multicopter (PX4's MPC_XY_VEL_MAX tops out at 20)
MAX_ACCEL = 100.0  # m/s², about 10 g (the paper's missions need 50)
MAX_ALTITUDE = 10_000.0  # m above home
MAX_DURATION = 86_400.0  # s: one day
MAX_RATE = 1_000.0  # Hz
MAX_VEHICLES = 5000
MAX_VEHICLE_ID = 1_000_000
FLOAT32_MAX = 3.4028234663852886e38  # PX4 parameters travel as float32 (PARAM_SET)

Angle = Annotated[float, BeforeValidator(parse_bounded_angle)]
Coordinate = Annotated[float, Field(ge=-MAX_DISTANCE, le=MAX_DISTANCE)]
Length = Annotated[float, Field(gt=0, le=MAX_LENGTH)]
Gain = Annotated[float, Field(gt=0, le=MAX_GAIN)]
Duration = Annotated[float, Field(gt=0, le=MAX_DURATION)]
Point = tuple[Coordinate, Coordinate]


class _Model(BaseModel):
    """Strict base: unknown keys are errors, numbers are not silently coerced from text,
    NaN and infinity are not numbers."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=False, allow_inf_nan=False)


class Home(_Model):
    """Geodetic anchor of the mission's local east/north frame."""

    lat: Annotated[float, Field(ge=-90, le=90)] = 47.397742
    lon: Annotated[float, Field(ge=-180, le=180)] = 8.545594
    alt: Annotated[float, Field(ge=-500, le=9000)] = (
        488.0  # m AMSL: the Dead Sea shore to above Everest
    )


class StartRegion(_Model):
    """Rectangle in which start positions are drawn, reproducibly from ``seed``."""

    x: Point
    y: Point
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)] = 0
    min_spacing: Length | None = None

    @model_validator(mode="after")
    def _ordered(self) -> StartRegion:
        if self.x[0] > self.x[1]:
            raise ValueError("x must be [min, max]")
        if self.y[0] > self.y[1]:
            raise ValueError("y must be [min, max]")
        return self


MAX_SYSTEM_ID = 255


def _check_link(value: str | None) -> str | None:
    if value is not None:
        try:
            parse_link(value)
        except LinkError as exc:
            raise ValueError(str(exc)) from None
    return value


def _same_port(a: Link, b: Link) -> bool:
    """Two different udpin links that would bind one socket (same port, and the same or
    a wildcard address)."""
    wildcard = ("0.0.0.0", "::")
    return a != b and (a.host == b.host or a.host in wildcard or b.host in wildcard)


class VehicleSpec(_Model):
    """One vehicle: its id, start position, (optionally) its link and MAVLink system id.

    ``system_id`` defaults to ``id``. Vehicles on one link are told apart by system id,
    so system ids are unique on a link; MAVLink has only 255 of them, so a larger swarm
    spreads over several links, and ids may then repeat across links.
    """

    id: Annotated[int, Field(ge=1, le=MAX_VEHICLE_ID)]
    start: Point
    link: str | None = None
    system_id: Annotated[int, Field(ge=1, le=MAX_SYSTEM_ID)] | None = None

    @model_validator(mode="after")
    def _system_id(self) -> VehicleSpec:
        if self.system_id is None and self.id > MAX_SYSTEM_ID:
            raise ValueError(
                f"id {self.id} is no MAVLink system id (1..255): give system_id as well"
            )
        return self

    @property
    def sysid(self) -> int:
        """The MAVLink system id the vehicle answers with."""
        return self.system_id if self.system_id is not None else self.id

    @field_validator("link")
    @classmethod
    def _link_parses(cls, value: str | None) -> str | None:
        return _check_link(value)


class Vehicles(_Model):
    """Either ``count`` vehicles placed in ``start_region``, or an explicit ``list``.

    ``link`` is the link of every vehicle that names none of its own: one radio, router
    or UDP port that carries them all, told apart by system id.
    """

    count: Annotated[int, Field(ge=1, le=MAX_VEHICLES)] | None = None
    start_region: StartRegion | None = None
    list: Annotated[tuple[VehicleSpec, ...], Field(max_length=MAX_VEHICLES)] | None = None
    link: str | None = None

    @field_validator("link")
    @classmethod
    def _link_parses(cls, value: str | None) -> str | None:
        return _check_link(value)

    @model_validator(mode="after")
    def _one_form(self) -> Vehicles:
        if (self.count is None) == (self.list is None):
            raise ValueError("give either count (with start_region) or list")
        if self.count is not None and self.start_region is None:
            raise ValueError("count needs a start_region to place the vehicles")
        if self.list is not None:
            if self.start_region is not None:
                raise ValueError("start_region goes with count, not with list")
            if not self.list:
                raise ValueError("list is empty")
            ids = [v.id for v in self.list]
            dup = sorted({i for i in ids if ids.count(i) > 1})
            if dup:
                raise ValueError(f"duplicate vehicle id(s) {dup}")
            with_link = sum(v.link is not None for v in self.list)
            if self.link is None and 0 < with_link < len(self.list):
                missing = [v.id for v in self.list if v.link is None]
                raise ValueError(
                    "give a link for every vehicle (real aircraft) or for none (bundled "
                    f"stub), or vehicles.link for those without one: vehicle(s) {missing} "
                    "have none"
                )
        return self

    @property
    def n(self) -> int:
        """Number of vehicles."""
        return self.count if self.count is not None else len(self.list or ())


class Formation(_Model):
    """Section III: the collinear formation of virtual nodes."""

    shape: Literal["row", "centred"] = "row"
    spacing: Annotated[float, Field(ge=0.5, le=1000.0)]
    angle: Angle
    lambda_: Annotated[float, Field(gt=0, le=1000.0, alias="lambda")] = 0.5

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


Speed = Annotated[float, Field(ge=-MAX_SPEED, le=MAX_SPEED)]


class Waypoint(_Model):
    """One point of a target's track: where it is ``t`` seconds after its leg began."""

    t: Annotated[float, Field(ge=0, le=MAX_DURATION)]
    position: Point


class Follow(_Model):
    """A live target: the position another MAVLink system reports on a link (a ground
    vehicle, a boat), from its GLOBAL_POSITION_INT or LOCAL_POSITION_NED."""

    link: str
    system_id: Annotated[int, Field(ge=1, le=MAX_SYSTEM_ID)]

    @field_validator("link")
    @classmethod
    def _link_parses(cls, value: str) -> str:
        _check_link(value)
        return value


class Target(_Model):
    """The target, the approach direction β_d and the reach radius r^τ.

    The target is one of: a fixed ``position`` (the paper's), a ``position`` that moves
    at a constant ``velocity`` [m/s east, north] from the start of its leg, a ``track``
    of timed waypoints flown piecewise linearly, or ``follow``: another system's live
    position on a link.
    """

    position: Point | None = None
    velocity: tuple[Speed, Speed] | None = None
    track: Annotated[tuple[Waypoint, ...], Field(min_length=1, max_length=100_000)] | None = None
    follow: Follow | None = None
    approach_angle: Angle
    reach_radius: Length

    @model_validator(mode="after")
    def _one_kind(self) -> Self:
        given = [k for k in ("position", "track", "follow") if getattr(self, k) is not None]
        if len(given) != 1:
            which = " and ".join(given) if given else "none of them"
            raise ValueError(f"give one of position, track or follow, not {which}")
        if self.velocity is not None and self.position is None:
            raise ValueError("velocity moves a position: give position with it")
        for k in range(1, len(self.track or ())):
            assert self.track is not None
            if self.track[k].t <= self.track[k - 1].t:
                raise ValueError(
                    f"track[{k}].t: {self.track[k].t:g} s is not after track[{k - 1}].t "
                    f"{self.track[k - 1].t:g} s: waypoint times must increase"
                )
        return self

    @property
    def start(self) -> tuple[float, float] | None:
        """Where the target is when its leg begins (None: a live target, not known yet)."""
        if self.track is not None:
            return self.track[0].position
        return self.position

    @property
    def motion(self) -> TargetMotion | None:
        """The target over leg time for the core (None: live, from ``follow``)."""
        if self.track is not None:
            return Track(
                times=tuple(w.t for w in self.track),
                points=tuple(w.position for w in self.track),
            )
        if self.position is None:
            return None
        return Constant(self.position, self.velocity or (0.0, 0.0))

    def top_speed(self) -> float:
        """The fastest the written target moves [m/s] (0 for a live one: unknown)."""
        if self.track is not None and len(self.track) > 1:
            return float(np.max(Track(
                times=tuple(w.t for w in self.track),
                points=tuple(w.position for w in self.track),
            ).speeds()))  # fmt: skip
        return float(math.hypot(*self.velocity)) if self.velocity is not None else 0.0


class LegFormation(_Model):
    """A leg's own formation; what it leaves out is the mission's ``formation``."""

    shape: Literal["row", "centred"] | None = None
    spacing: Annotated[float, Field(ge=0.5, le=1000.0)] | None = None
    angle: Angle | None = None


class Leg(Target):
    """One leg of a mission: a target (any kind) and how to arrive there.

    ``formation`` overrides the mission's for this leg; ``hold_time`` the flight's hold
    at this leg's target; ``keep_leader`` keeps the previous leg's leader instead of
    choosing the robot closest to this target (the paper's rule).
    """

    formation: LegFormation | None = None
    hold_time: Annotated[float, Field(ge=0, le=3600.0)] | None = None
    keep_leader: bool = False


class CircleObstacle(_Model):
    center: Point
    radius: Length


class PolylineObstacle(_Model):
    points: Annotated[tuple[Point, ...], Field(min_length=2, max_length=10_000)]

    @field_validator("points")
    @classmethod
    def _segments(cls, points: tuple[Point, ...]) -> tuple[Point, ...]:
        for k in range(1, len(points)):
            if points[k] == points[k - 1]:
                raise ValueError(f"point {k} repeats point {k - 1}: a segment needs length")
        return points


class ObstacleSpec(_Model):
    """One obstacle: exactly one of ``circle`` or ``polyline``."""

    circle: CircleObstacle | None = None
    polyline: PolylineObstacle | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> ObstacleSpec:
        if (self.circle is None) == (self.polyline is None):
            raise ValueError("an obstacle is either circle or polyline")
        return self

    def to_core(self) -> Obstacle:
        if self.circle is not None:
            return Circle(center=self.circle.center, radius=self.circle.radius)
        assert self.polyline is not None
        return Polyline(points=self.polyline.points)


class Gains(_Model):
    """Table I of the paper (paper units); the defaults are :class:`ControlParams`'s."""

    k_target: Gain = ControlParams.k_target
    k_orientation: Gain = ControlParams.k_orientation
    k_rep1: Gain = ControlParams.k_rep1
    k_rep2: Gain = ControlParams.k_rep2
    k_obs1: Gain = ControlParams.k_obs1
    k_obs2: Gain = ControlParams.k_obs2
    k_node_hold: Gain = ControlParams.k_node_hold
    k_node_advance: Gain = ControlParams.k_node_advance
    k_node_free: Gain = ControlParams.k_node_free
    k_damp_node: Gain = ControlParams.k_damp_node
    k_damp_target: Gain = ControlParams.k_damp_target
    k_damp_rep: Gain = ControlParams.k_damp_rep
    k_damp_obs: Gain = ControlParams.k_damp_obs
    k_rotation: Annotated[float, Field(ge=0, le=MAX_GAIN)] = ControlParams.k_rotation
    obstacle_range: Length = ControlParams.obstacle_range
    repulsion_damping: RepulsionDamping = ControlParams.repulsion_damping


class Limits(_Model):
    """Horizontal speed and acceleration limits of the vehicles."""

    max_speed: Annotated[float, Field(gt=0, le=MAX_SPEED)] = ControlParams.max_speed
    max_accel: Annotated[float, Field(gt=0, le=MAX_ACCEL)] = ControlParams.max_accel


class Leader(_Model):
    """Trap detector of Remark 2: too little progress toward the target for too long."""

    trap_window: Annotated[float, Field(gt=0, le=3600.0)] = ControlParams.trap_window
    trap_progress: Length = ControlParams.trap_progress
    trap_min_factor: Annotated[float, Field(gt=0, le=100.0)] = ControlParams.trap_min_factor


class Geofence(_Model):
    """Horizontal polygon (mission frame) and altitude band the setpoints never leave."""

    polygon: Annotated[tuple[Point, ...], Field(min_length=3, max_length=10_000)] | None = None
    min_alt: Annotated[float, Field(ge=0, le=MAX_ALTITUDE)] = 0.0
    max_alt: Annotated[float, Field(gt=0, le=MAX_ALTITUDE)] = 120.0

    @field_validator("polygon")
    @classmethod
    def _has_area(cls, polygon: tuple[Point, ...] | None) -> tuple[Point, ...] | None:
        if polygon is not None and abs(_signed_area(np.array(polygon))) < 1e-9:
            raise ValueError("the polygon encloses no area (its points are on one line)")
        return polygon


class FlightSettings(_Model):
    """How ``swarm-ctl fly`` flies the mission over MAVLink.

    ``altitude`` (+ ``layer_step`` per vehicle rank, for stacked layers) is height above
    home; ``link_timeout`` is how long a silent vehicle stays in the formation;
    ``timeout`` bounds the whole flight (vehicle seconds) before the abort action.
    Once the leader is at the target the followers get ``formation_timeout`` seconds
    to complete the formation before the hold starts anyway.
    ``telemetry_rates`` asks each vehicle for these stream rates (message name → Hz,
    0 = off) with MAV_CMD_SET_MESSAGE_INTERVAL, as a swarm GCS must on a shared radio.
    ``px4_params`` are set on every vehicle before arming (PARAM_SET, verified), e.g.
    MPC_XY_VEL_MAX and MPC_ACC_HOR_MAX so the vehicles can follow ``limits``.
    The pre-flight check (``swarm-ctl check``, and ``fly`` before arming) wants every
    battery at ``min_battery`` (remaining fraction) or more and every vehicle standing
    within ``start_tolerance`` metres of its start position (docs/preflight.md).
    ``response_time`` is the time constant τ with which the vehicles' velocity loop
    follows a setpoint; the law acts on p + τ·v, where each vehicle is going
    (docs/control-law.md). 0.25 s is the bundled stub's; PX4 is in docs/px4-behaviour.md.
    """

    altitude: Annotated[float, Field(gt=0, le=MAX_ALTITUDE)] = 10.0
    layer_step: Annotated[float, Field(ge=0, le=100.0)] = 0.0
    control_rate: Annotated[float, Field(ge=2, le=100)] = 20.0
    hold_time: Annotated[float, Field(ge=0, le=3600.0)] = 5.0
    formation_timeout: Annotated[float, Field(ge=0, le=3600.0)] = 120.0
    end_action: Literal["land", "rtl"] = "land"
    abort_action: Literal["hold", "land"] = "land"
    link_timeout: Annotated[float, Field(gt=0, le=60.0)] = 1.5
    min_vehicles: Annotated[int, Field(ge=1, le=MAX_VEHICLES)] = 2
    min_separation: Length | None = None
    max_climb: Annotated[float, Field(gt=0, le=20.0)] = 3.0
    response_time: Annotated[float, Field(ge=0.0, le=5.0)] = 0.25
    connect_timeout: Annotated[float, Field(gt=0, le=600.0)] = 30.0
    min_battery: Annotated[float, Field(ge=0, le=1)] = 0.8
    start_tolerance: Annotated[float, Field(gt=0, le=10_000.0)] = 5.0
    timeout: Duration = 600.0
    telemetry_rates: dict[str, Annotated[float, Field(ge=0, le=MAX_RATE)]] = {}
    px4_params: dict[Annotated[str, Field(pattern=r"^[A-Z0-9_]{1,16}$")], float] = {}
    geofence: Geofence = Geofence()

    @field_validator("px4_params")
    @classmethod
    def _float32(cls, params: dict[str, float]) -> dict[str, float]:
        """PX4's ranges are PX4's to check (PARAM_SET is verified); the wire's is ours."""
        for name, value in params.items():
            if abs(value) > FLOAT32_MAX:
                raise ValueError(
                    f"{name} = {value:g} does not fit a PX4 parameter (float32, "
                    f"|value| <= {FLOAT32_MAX:.3g})"
                )
        return params

    @field_validator("telemetry_rates")
    @classmethod
    def _known_messages(cls, rates: dict[str, float]) -> dict[str, float]:
        from pymavlink.dialects.v20 import common as mavlink2

        for name in rates:
            if not hasattr(mavlink2, f"MAVLINK_MSG_ID_{name}"):
                raise ValueError(f"{name!r} is not a MAVLink message name (e.g. ATTITUDE)")
        return rates


class Telemetry(_Model):
    """Where the swarm's state goes besides the flight log (``--mqtt`` overrides it)."""

    mqtt: str | None = None  # mqtt[s]://[user:pass@]host[:port][/prefix]
    mqtt_rate: Annotated[float, Field(gt=0, le=100.0)] = 5.0  # Hz of each vehicle's state topic

    @field_validator("mqtt")
    @classmethod
    def _broker_url(cls, value: str | None) -> str | None:
        if value is not None:
            from swarm_ctl.view.mqtt.url import BrokerUrlError, parse_broker_url

            try:
                parse_broker_url(value)
            except BrokerUrlError as exc:  # its text never holds the password
                raise ValueError(str(exc)) from None
        return value


class Security(_Model):
    """Who the vehicles listen to (``docs/security.md``).

    ``signing_key_file``: MAVLink 2 signing with the key in this file (a path relative
    to the mission file, or absolute; the key itself never goes in a mission). The
    file is read when a flight starts, never by :func:`load_mission`.
    """

    signing_key_file: Annotated[str, Field(min_length=1)] | None = None


Seconds = Annotated[float, Field(gt=0, le=3600.0)]


class Noise(_Model):
    """Each vehicle's estimator error, like a GNSS-aided EKF: first-order Gauss-Markov on
    the horizontal position and velocity (1σ and correlation time each)."""

    position: Annotated[float, Field(ge=0, le=50.0)] = 0.3  # m
    velocity: Annotated[float, Field(ge=0, le=10.0)] = 0.1  # m/s
    correlation_time: Seconds = 5.0
    velocity_correlation_time: Seconds = 1.0


class EkfResets(_Model):
    """Estimator resets: the position estimate jumps ``size`` m in a random direction,
    on average once per ``interval`` s per vehicle (a Poisson process)."""

    interval: Seconds = 120.0
    size: Annotated[float, Field(ge=0, le=100.0)] = 2.0  # m


class Wind(_Model):
    """Steady wind toward ``direction`` (mission-frame angle, 0deg = east) plus gusts (a
    Gauss-Markov velocity per vehicle and axis), acting as linear drag on each vehicle."""

    speed: Annotated[float, Field(ge=0, le=40.0)] = 0.0  # m/s
    direction: Angle = 0.0
    gust: Annotated[float, Field(ge=0, le=20.0)] = 1.0  # m/s, 1σ per axis
    gust_time: Seconds = 2.0
    drag: Annotated[float, Field(gt=0, le=10.0)] = 0.3  # 1/s: drag acceleration per m/s of air


class Simulation(_Model):
    """Fast-simulator settings, and the world both simulators fly in.

    ``noise``, ``ekf_resets`` and ``wind`` are off unless given; ``simulate`` applies
    them, and ``fly`` passes them to the bundled stub; both draw from ``seed``. These
    are the models' one set of defaults on this side (docs/simulation.md, "Noise and wind").
    """

    duration: Duration = 300.0
    dt: Annotated[float, Field(ge=0.001, le=0.5)] = 0.02
    output_interval: Annotated[float, Field(gt=0, le=3600.0)] = 0.1
    lag: Annotated[float, Field(ge=0, le=10.0)] = 0.0
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)] = 0
    noise: Noise | None = None
    ekf_resets: EkfResets | None = None
    wind: Wind | None = None

    @model_validator(mode="after")
    def _wind_needs_lag(self) -> Simulation:
        if self.wind is not None and self.lag <= 0:
            raise ValueError(
                "wind: simulation.lag must be > 0 with wind (an ideal vehicle that flies "
                "its setpoint exactly cannot be pushed; the stub's is 0.25 s)"
            )
        return self

    def stub_args(self) -> list[str]:
        """The bundled stub's flags for these models, every number given explicitly."""
        args: list[str] = []
        if self.noise is not None:
            n = self.noise
            args += [
                "--noise",
                f"pos={n.position!r},vel={n.velocity!r},tau={n.correlation_time!r},"
                f"vel_tau={n.velocity_correlation_time!r}",
            ]
        if self.ekf_resets is not None:
            r = self.ekf_resets
            args += ["--ekf-resets", f"every={r.interval!r},size={r.size!r}"]
        if self.wind is not None:
            w = self.wind
            args += [
                "--wind",
                f"speed={w.speed!r},toward={math.degrees(w.direction)!r},gust={w.gust!r},"
                f"gust_tau={w.gust_time!r},drag={w.drag!r}",
            ]
        return args


class Mission(_Model):
    """A whole mission file."""

    name: Annotated[str, Field(min_length=1, max_length=200)]
    description: str = ""
    home: Home = Home()
    vehicles: Vehicles
    formation: Formation
    target: Target | None = None
    legs: Annotated[tuple[Leg, ...], Field(max_length=1000)] | None = None
    obstacles: Annotated[tuple[ObstacleSpec, ...], Field(max_length=10_000)] = ()
    gains: Gains = Gains()
    limits: Limits = Limits()
    leader: Leader = Leader()
    flight: FlightSettings = FlightSettings()
    safety_radius: Annotated[float, Field(gt=0, le=1000.0)] = 1.0
    simulation: Simulation = Simulation()
    telemetry: Telemetry = Telemetry()
    security: Security = Security()

    @model_validator(mode="after")
    def _consistent(self) -> Mission:
        problem = self._route_problem()
        if problem:
            raise ValueError(problem)
        spacing, lam = self.formation.spacing, self.formation.lambda_
        if lam >= spacing:
            raise ValueError(
                "formation.lambda: r_r = spacing - lambda must be > 0 "
                f"(spacing {spacing}, lambda {lam})"
            )
        if self.safety_radius >= spacing - lam:
            raise ValueError(
                f"safety_radius: {self.safety_radius} must be below the repulsion radius "
                f"r_r = spacing - lambda = {spacing - lam:g}"
            )
        if self.flight.min_vehicles > self.vehicles.n:
            raise ValueError(
                f"flight.min_vehicles: {self.flight.min_vehicles} is more than the "
                f"{self.vehicles.n} vehicles of the mission"
            )
        if self.flight.geofence.min_alt >= self.flight.geofence.max_alt:
            raise ValueError("flight.geofence: min_alt must be below max_alt")
        problem = self._shared_link_problem()
        if problem:
            raise ValueError(problem)
        sep = self.flight.min_separation
        if sep is not None and sep < self.safety_radius:
            raise ValueError(
                f"flight.min_separation: {sep:g} is below safety_radius "
                f"{self.safety_radius:g}: the envelope would let vehicles collide"
            )
        return self

    def _route_problem(self) -> str:
        """Exactly one of target and legs; every leg's formation and target possible."""
        if self.target is not None and self.legs is not None:
            return "legs: give either target (one leg) or legs, not both"
        if self.target is None and self.legs is None:
            return "target: Field required (or legs: several targets in turn)"
        if self.legs is not None and not self.legs:
            return "legs: is empty: give at least one leg"
        lam = self.formation.lambda_
        for k, leg in enumerate(self.route):
            where = "target" if self.legs is None else f"legs[{k}]"
            spacing = self.leg_formation(k).spacing
            if self.legs is not None and not spacing - lam > self.safety_radius:
                return (
                    f"{where}.formation.spacing: {spacing:g} leaves a repulsion radius "
                    f"spacing - lambda = {spacing - lam:g}, not above safety_radius "
                    f"{self.safety_radius:g}"
                )
            speed = leg.top_speed()
            kind = "track" if leg.track is not None else "velocity"
            if speed >= self.limits.max_speed:
                return (
                    f"{where}.{kind}: the target moves at up to {speed:g} m/s, not below "
                    f"limits.max_speed {self.limits.max_speed:g}: the swarm could never "
                    "catch it"
                )
            # a leader closing slower than the trap rule's progress counts as trapped
            closing = self.leader.trap_progress / self.leader.trap_window
            if speed > self.limits.max_speed - closing:
                return (
                    f"{where}.{kind}: the target moves at up to {speed:g} m/s: the leader "
                    f"(limits.max_speed {self.limits.max_speed:g}) would close on it slower "
                    f"than the trap rule's {closing:.3g} m/s (leader.trap_progress / "
                    "trap_window) and lose the lead as trapped"
                )
        return ""

    def _shared_link_problem(self) -> str:
        """The first vehicle whose system id another vehicle of its link has, or whose
        udpin port another link binds: vehicles on one link are told apart by system id
        alone, and one port is one link (write the same URL to share it)."""
        count = self.vehicles.count
        if count is not None and self.vehicles.link is not None and count > MAX_SYSTEM_ID:
            return (
                f"vehicles.count: {count} vehicles on one link (vehicles.link) need as many "
                f"system ids, MAVLink has {MAX_SYSTEM_ID}"
            )
        owners: dict[tuple[Link, int], int] = {}
        ports: dict[int, Link] = {}
        ids, system_ids = self.vehicle_ids(), self.system_ids()
        for i, url in enumerate(self.links()):
            if url is None:
                continue
            link = parse_link(url)
            field = self._link_field(i)
            if link.kind == "udpin" and _same_port(ports.setdefault(link.port, link), link):
                return (
                    f"{field}: {link} binds port {link.port}, which {ports[link.port]} binds "
                    "too: give vehicles that share a port the same link"
                )
            owner = owners.setdefault((link, system_ids[i]), i)
            if owner != i:
                where = f"vehicles.list[{i}].system_id" if self.vehicles.list else field
                return (
                    f"{where}: system id {system_ids[i]} is vehicle {ids[owner]}'s too, on "
                    f"the same link {link}: system ids must be unique on a link"
                )
        return ""

    def _link_field(self, i: int) -> str:
        """Where vehicle ``i``'s link is written."""
        if self.vehicles.list is not None and self.vehicles.list[i].link is not None:
            return f"vehicles.list[{i}].link"
        return "vehicles.link"

    # -- derived values -------------------------------------------------------------

    def vehicle_ids(self) -> list[int]:
        """The mission's vehicle ids, in vehicle order (``count``: 1..N)."""
        if self.vehicles.list is not None:
            return [v.id for v in self.vehicles.list]
        return list(range(1, self.vehicles.n + 1))

    def system_ids(self) -> list[int]:
        """MAVLink system ids, in vehicle order (``count``: 1..255, then again from 1,
        as the SITL stub numbers them; each vehicle has its own port)."""
        if self.vehicles.list is not None:
            return [v.sysid for v in self.vehicles.list]
        return [i % MAX_SYSTEM_ID + 1 for i in range(self.vehicles.n)]

    def altitudes(self) -> FloatArray:
        """Each vehicle's flight altitude above home: ``altitude`` + its layer."""
        layers = self.flight.layer_step * np.arange(self.vehicles.n, dtype=np.float64)
        return self.flight.altitude + layers

    def start_positions(self) -> FloatArray:
        """Start positions (N, 2), east/north metres; random ones reproducibly seeded."""
        if self.vehicles.list is not None:
            return np.array([v.start for v in self.vehicles.list], dtype=np.float64)
        region = self.vehicles.start_region
        assert region is not None and self.vehicles.count is not None
        spacing = region.min_spacing or 2.0 * self.safety_radius
        return sample_starts(region.x, region.y, self.vehicles.count, spacing, region.seed)

    def links(self) -> list[str | None]:
        """Each vehicle's link URL (its own, else ``vehicles.link``), or None where the
        mission names none. Equal links are one link that carries several vehicles."""
        shared = self.vehicles.link
        if self.vehicles.list is not None:
            return [v.link if v.link is not None else shared for v in self.vehicles.list]
        return [shared] * self.vehicles.n

    @cached_property
    def route(self) -> tuple[Leg, ...]:
        """The legs flown in turn; a single ``target`` is one leg."""
        if self.legs is not None:
            return self.legs
        assert self.target is not None  # validated: one of the two
        return (Leg.model_construct(**dict(self.target)),)

    def leg_formation(self, k: int) -> Formation:
        """Leg ``k``'s formation: the mission's, with the leg's overrides."""
        override = self.route[k].formation
        if override is None:
            return self.formation
        changes = {name: value for name, value in override if value is not None}
        return self.formation.model_copy(update=changes)

    def leg_params(self, k: int) -> ControlParams:
        """The core's numbers for leg ``k`` (a live target's position: home until the
        source reports one; each step is given the target then)."""
        leg, formation = self.route[k], self.leg_formation(k)
        return ControlParams(
            shape=formation.shape,
            spacing=formation.spacing,
            angle=formation.angle,
            lam=formation.lambda_,
            target=leg.start or (0.0, 0.0),
            approach_angle=leg.approach_angle,
            reach_radius=leg.reach_radius,
            obstacles=tuple(obstacle.to_core() for obstacle in self.obstacles),
            **self.gains.model_dump(),
            **self.limits.model_dump(),
            **self.leader.model_dump(),
        )

    @cached_property
    def control_params(self) -> ControlParams:
        """The plain numbers the control core reads for the first leg, built once per
        mission and shared by every consumer. ``gains``, ``limits`` and ``leader`` hold
        ControlParams fields under their own names; the formation and the target are
        renamed here."""
        return self.leg_params(0)

    def model_copy(self, *, update: Mapping[str, Any] | None = None, deep: bool = False) -> Self:
        """A copy (pydantic's), whose :attr:`control_params` is built from its own fields
        rather than carried over from this mission."""
        copy = super().model_copy(update=update, deep=deep)
        copy.__dict__.pop("control_params", None)
        copy.__dict__.pop("route", None)
        return copy


class MissionError(Exception):
    """A mission that cannot be flown; ``problems`` holds one line per problem."""

    def __init__(self, problems: list[str]) -> None:
        super().__init__("\n".join(problems))
        self.problems = problems


def sample_starts(x: Point, y: Point, count: int, min_spacing: float, seed: int) -> FloatArray:
    """Draw ``count`` start points in the rectangle, at least ``min_spacing`` apart.

    The rule is written down in docs/mission-format.md because the SITL stub applies
    it independently: the same file must mean the same start positions everywhere.
    """
    rng = np.random.default_rng(seed)
    starts: list[FloatArray] = []
    for _ in range(100_000):
        if len(starts) == count:
            break
        candidate = rng.uniform((x[0], y[0]), (x[1], y[1]))
        if all(float(np.hypot(*(candidate - start))) >= min_spacing for start in starts):
            starts.append(candidate)
    if len(starts) < count:
        raise ValueError(
            f"cannot place {count} vehicles {min_spacing:g} m apart in the start region"
        )
    return np.array(starts, dtype=np.float64)


def _loc(loc: tuple[int | str, ...]) -> str:
    """Pydantic's error location as a field path (``obstacles[1].circle.radius``)."""
    out = ""
    for part in loc:
        if part in ("function-after", "[key]"):
            continue
        out += f"[{part}]" if isinstance(part, int) else f".{part}" if out else str(part)
    return out or "(top level)"


def _problems(path: Path, exc: ValidationError) -> list[str]:
    lines = []
    for err in exc.errors(include_url=False):
        msg = err["msg"].removeprefix("Value error, ").removeprefix("Assertion failed, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        where = _loc(tuple(err["loc"]))
        # model-level messages that already name their field start with "field:".
        if where == "(top level)" and ":" in msg.split(" ")[0]:
            lines.append(f"{path}: {msg}")
        else:
            lines.append(f"{path}: {where}: {msg}")
    return lines


def _start_problems(path: Path, mission: Mission) -> list[str]:
    """Start positions closer than the safety radius are a collision before take-off."""
    try:
        starts = mission.start_positions()
    except ValueError as exc:
        return [f"{path}: vehicles.start_region: {exc}"]
    ids = mission.vehicle_ids()
    diff = starts[:, None, :] - starts[None, :, :]
    dist = np.hypot(diff[..., 0], diff[..., 1])
    np.fill_diagonal(dist, np.inf)
    out = []
    for i, j in zip(*np.nonzero(np.triu(dist < mission.safety_radius)), strict=True):
        out.append(
            f"{path}: vehicles.list: vehicles {ids[i]} and {ids[j]} start {dist[i, j]:.2f} m "
            f"apart, closer than safety_radius {mission.safety_radius:g}"
        )
    return out + _geometry_problems(path, mission, starts)


MAX_LINES_PER_PROBLEM = 10  # vehicles named for one kind of problem, then "and N more"


def _geometry_problems(path: Path, mission: Mission, starts: FloatArray) -> list[str]:
    """What no flight can do: start in (or at) an obstacle, aim at a target inside one,
    start or aim outside the geofence, fly outside its altitude band."""
    ids, r = mission.vehicle_ids(), mission.safety_radius
    aims = _written_targets(mission)
    target = np.array([p for _, p in aims], dtype=np.float64).reshape(-1, 2)
    out: list[str] = []

    def starts_at(bad: np.ndarray, what: str) -> None:
        rows = np.flatnonzero(bad)
        for k in rows[:MAX_LINES_PER_PROBLEM]:
            field = (
                f"vehicles.list[{k}].start" if mission.vehicles.list else "vehicles.start_region"
            )
            out.append(f"{path}: {field}: vehicle {ids[k]} starts {what}")
        if rows.size > MAX_LINES_PER_PROBLEM:
            out.append(f"{path}: vehicles: and {rows.size - MAX_LINES_PER_PROBLEM} more {what}")

    for o, obstacle in enumerate(mission.obstacles):
        near = f"within safety_radius {r:g} of obstacles[{o}]"
        starts_at(_clearance(obstacle, starts) < r, near)
        for (where, _), clear in zip(aims, _clearance(obstacle, target), strict=True):
            if clear < r:
                out.append(f"{path}: {where}: is {near}: the leader can never reach it")
    fence = mission.flight.geofence
    if fence.polygon is not None:
        polygon = np.array(fence.polygon, dtype=np.float64)
        starts_at(~_inside(starts, polygon), "outside flight.geofence.polygon")
        for (where, _), inside in zip(aims, _inside(target, polygon), strict=True):
            if not inside:
                out.append(f"{path}: {where}: is outside flight.geofence.polygon")
    alts = mission.altitudes()
    if alts.min() < fence.min_alt or alts.max() > fence.max_alt:
        out.append(
            f"{path}: flight.altitude: the vehicles fly at {alts.min():g}..{alts.max():g} m "
            f"(altitude + layer_step per vehicle), outside flight.geofence's band "
            f"{fence.min_alt:g}..{fence.max_alt:g} m"
        )
    return out


def _written_targets(mission: Mission) -> list[tuple[str, tuple[float, float]]]:
    """Every target point the file writes (positions, track waypoints), with its field."""
    out: list[tuple[str, tuple[float, float]]] = []
    for k, leg in enumerate(mission.route):
        where = "target" if mission.legs is None else f"legs[{k}]"
        if leg.position is not None:
            out.append((f"{where}.position", leg.position))
        for j, waypoint in enumerate(leg.track or ()):
            out.append((f"{where}.track[{j}].position", waypoint.position))
    return out


def _clearance(obstacle: ObstacleSpec, points: FloatArray) -> FloatArray:
    """Distance from each point to the obstacle (negative inside a circle)."""
    if obstacle.circle is not None:
        c = np.array(obstacle.circle.center)
        return np.hypot(*(points - c).T) - obstacle.circle.radius
    assert obstacle.polyline is not None
    v = np.array(obstacle.polyline.points, dtype=np.float64)
    a, b = v[:-1], v[1:]  # segments, each of non-zero length (validated)
    ab = b - a
    ap = points[:, None, :] - a[None, :, :]
    s = np.clip((ap * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    closest = a[None] + s[..., None] * ab[None]
    dist: FloatArray = np.hypot(*(points[:, None, :] - closest).transpose(2, 0, 1)).min(axis=1)
    return dist


def _inside(points: FloatArray, polygon: FloatArray) -> np.ndarray:
    """Even-odd rule: which points lie inside the polygon."""
    x, y = points[:, 0:1], points[:, 1:2]
    x0, y0 = polygon[:, 0], polygon[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return np.asarray(((crosses & (x < x_cross)).sum(axis=1) % 2) == 1)


def _signed_area(polygon: FloatArray) -> float:
    """Shoelace formula: positive counter-clockwise."""
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, except that a key given twice in one mapping is an error
    (PyYAML keeps the last silently: a second ``formation:`` would replace the first)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        first: dict[Any, yaml.Node] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if isinstance(key, str | int | float | bool) and key in first:
                raise yaml.constructor.ConstructorError(
                    None,
                    None,
                    f"duplicate key {key!r} (first at line {first[key].start_mark.line + 1})",
                    key_node.start_mark,
                )
            if isinstance(key, str | int | float | bool):
                first[key] = key_node
        return super().construct_mapping(node, deep)


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file; raise :class:`MissionError` with every problem."""
    path = Path(path)
    try:
        raw = yaml.load(path.read_text(encoding="utf-8"), Loader=_UniqueKeyLoader)  # a SafeLoader
    except FileNotFoundError:
        raise MissionError([f"{path}: no such file"]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionError([f"{path}: cannot read: {exc}"]) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise MissionError([f"{path}: {where}invalid YAML: {problem}"]) from None
    if not isinstance(raw, dict):
        raise MissionError([f"{path}: a mission is a mapping of keys (name, vehicles, ...)"])
    try:
        mission = Mission.model_validate(raw)
    except ValidationError as exc:
        raise MissionError(_problems(path, exc)) from None
    problems = _start_problems(path, mission)
    if problems:
        raise MissionError(problems)
    return _resolve_paths(path, mission)


def _resolve_paths(path: Path, mission: Mission) -> Mission:
    """File names in the mission, relative to the mission file's folder."""
    key_file = mission.security.signing_key_file
    if key_file is None or Path(key_file).is_absolute():
        return mission
    resolved = Security(signing_key_file=str(path.parent / key_file))
    return mission.model_copy(update={"security": resolved})
