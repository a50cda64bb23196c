"""Each PX4 vehicle's local frame is the projection around its own origin, not a shifted
copy of the mission frame: the controller's origin solve and frame change, against
values derived by hand with spherical trigonometry (not with either implementation).

The geometry used throughout: the mission home H at PX4 SITL's default position, and a
vehicle origin O 5 km due east of H, i.e. on the great circle leaving H at bearing 90°.
In the right spherical triangle pole–H–O (right angle at H, legs c = 5 km / R and
90° − φ_H), Napier's rules give

    sin φ_O = sin φ_H cos c,    tan(λ_O − λ_H) = tan c / cos φ_H,

and the angle at O between its meridian and the arc back to H, A, with
tan A = cot φ_H / sin c; so A = 90° − ε, tan ε = sin c · tan φ_H. Seen from O, H lies at
bearing 270° + ε, and the arc continuing away from H leaves O at bearing 90° + ε, while
in the mission projection that same arc is the east axis (bearing 90°): O's local
north is turned by γ = −ε in the mission frame (ε = 0.0489°, the meridian convergence).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.mavlink.fleet import ORIGIN_FROM_HOME, ORIGIN_REPORTED, FleetState
from swarm_ctl.mavlink.geo import MapProjection, origin_from_home, to_reference
from tests.mavlink.conftest import HOME, over_the_wire, vehicle_mav

R = 6_371_000.0
PHI_H = math.radians(HOME[0])
D = 5000.0
C = D / R

# O, 5 km due east of H (Napier, see the module doc)
O_LAT = math.degrees(math.asin(math.sin(PHI_H) * math.cos(C)))
O_LON = HOME[1] + math.degrees(math.atan(math.tan(C) / math.cos(PHI_H)))
EPS = math.atan(math.sin(C) * math.tan(PHI_H))  # meridian convergence between H and O
# H in O's local frame: 5 km at bearing 270° + ε
H_LOCAL = (D * math.sin(EPS), -D * math.cos(EPS))

UM_DEG = math.degrees(1e-6 / R)  # 1 µm of latitude, in degrees


def great_circle(lat1: float, lon1: float, lat2: float, lon2: float) -> tuple[float, float]:
    """Haversine distance (m) and initial bearing (rad) from 1 to 2.

    The azimuthal equidistant projection around 1 puts 2 at exactly this distance and
    bearing, so (d cos b, d sin b) is the projection, computed without it.
    """
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dl = math.radians(lon2 - lon1)
    h = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    brg = math.atan2(
        math.sin(dl) * math.cos(p2),
        math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl),
    )
    return 2 * R * math.asin(math.sqrt(h)), brg


def mission_ne(lat: float, lon: float) -> tuple[float, float]:
    """North, east of a point in the mission frame (around HOME), by haversine."""
    d, b = great_circle(HOME[0], HOME[1], lat, lon)
    return d * math.cos(b), d * math.sin(b)


# P: 5 km north of O along O's own meridian, i.e. O's local (5000, 0)
P_LAT, P_LON = O_LAT + math.degrees(C), O_LON
P_MISSION = mission_ne(P_LAT, P_LON)


def test_hand_values_are_consistent() -> None:
    """The hand-derived numbers (independent of the code under test) hang together."""
    assert math.degrees(EPS) == pytest.approx(0.04889, abs=1e-5)
    # O's bearing back to H, by haversine, is 270° + ε
    d, b = great_circle(O_LAT, O_LON, HOME[0], HOME[1])
    assert d == pytest.approx(D, abs=1e-6)
    assert math.remainder(b - math.radians(270) - EPS, math.tau) == pytest.approx(0, abs=1e-12)
    # O itself is on the mission east axis, 5 km out
    assert mission_ne(O_LAT, O_LON) == pytest.approx((0.0, D), abs=1e-6)
    # P: offset-only placement would say (5000, 5000); it is γ = −ε turned, 4.27 m west
    offset_error = math.hypot(P_MISSION[0] - D, P_MISSION[1] - D)
    assert offset_error == pytest.approx(D * EPS, rel=2e-3)  # 4.26 m, rotation-dominated
    assert 4.2 < offset_error < 4.3


def test_origin_from_home_position() -> None:
    """HOME_POSITION = (H, local H) gives back O, and the round trip holds."""
    lat, lon = origin_from_home(HOME[0], HOME[1], *H_LOCAL)
    assert lat == pytest.approx(O_LAT, abs=UM_DEG)
    assert lon == pytest.approx(O_LON, abs=UM_DEG / math.cos(PHI_H))
    # PX4's projection around the solved origin puts the home where HOME_POSITION said
    assert MapProjection(lat, lon).project(HOME[0], HOME[1]) == pytest.approx(H_LOCAL, abs=1e-6)


@pytest.mark.parametrize("bearing", [0.0, 45.0, 130.0, 200.0, 290.0])
@pytest.mark.parametrize("distance", [0.0, 0.5, 30.0, 1000.0, 5000.0])
def test_origin_from_home_round_trip(bearing: float, distance: float) -> None:
    """Origins in all directions: project_O(H) = the HOME_POSITION local x/y to 1 µm."""
    here = MapProjection(HOME[0], HOME[1])
    o = here.reproject(2000.0, -3000.0)  # some origin 3.6 km from the mission home
    b = math.radians(bearing)
    local = (distance * math.cos(b), distance * math.sin(b))
    h = MapProjection(*o).reproject(*local)  # PX4's home lat/lon for that local home
    lat, lon = origin_from_home(*h, *local)
    assert MapProjection(lat, lon).project(*h) == pytest.approx(local, abs=1e-6)
    assert math.hypot(*MapProjection(*o).project(lat, lon)) < 1e-6


def test_a_point_too_far_to_measure_has_no_place_on_earth() -> None:
    """Finite coordinates whose distance overflows (1e300 m east, 1.8e308 m north) are
    nowhere, not a math domain error in a viewer (found by the MQTT payload property)."""
    lat, lon = MapProjection(*HOME[:2]).reproject(1.7976931348623157e308, 1.9e300)
    assert math.isnan(lat) and math.isnan(lon)


def test_frame_change_hand_values() -> None:
    """O's local points land where spherical trigonometry puts them in the mission."""
    frame = MapProjection(HOME[0], HOME[1]).frame(O_LAT, O_LON)
    local = np.array([[0.0, 0.0], H_LOCAL, [D, 0.0], [-D, 0.0], [0.0, D]])
    frames = np.repeat(frame[:, :, None], len(local), axis=2)
    north, east = to_reference(frames, local[:, 0], local[:, 1])
    got = np.column_stack((north, east))
    # its origin: the mission east axis; the home seen from O: the mission origin
    np.testing.assert_allclose(got[0], (0.0, D), atol=1e-6)
    np.testing.assert_allclose(got[1], (0.0, 0.0), atol=1e-6)
    # 5 km north and south along O's meridian, 5 km east along O's east great circle
    south = mission_ne(O_LAT - math.degrees(C), O_LON)
    east_of_o = (  # O's east great circle: bearing 90° at O; Napier again, around O
        math.degrees(math.asin(math.sin(math.radians(O_LAT)) * math.cos(C))),
        O_LON + math.degrees(math.atan(math.tan(C) / math.cos(math.radians(O_LAT)))),
    )
    np.testing.assert_allclose(got[2], P_MISSION, atol=1e-6)
    np.testing.assert_allclose(got[3], south, atol=1e-6)
    np.testing.assert_allclose(got[4], mission_ne(*east_of_o), atol=1e-6)
    # and unknown origins stay unknown
    nan_frames = np.full((3, 3, 1), np.nan)
    assert np.isnan(to_reference(nan_frames, np.zeros(1), np.zeros(1))[0]).all()


# -- FleetState fed real MAVLink messages -------------------------------------------------


def feed(fleet: FleetState, msg: object, system_id: int = 1) -> None:
    fleet.apply(0, over_the_wire(vehicle_mav(system_id), msg), 0.0)


def home_position(lat: float, lon: float, alt: float, x: float, y: float, z: float) -> object:
    return mavlink2.MAVLink_home_position_message(
        round(lat * 1e7), round(lon * 1e7), round(alt * 1000), x, y, z, [1, 0, 0, 0], 0, 0, 0
    )


def gps_origin(lat: float, lon: float, alt: float) -> object:
    return mavlink2.MAVLink_gps_global_origin_message(
        round(lat * 1e7), round(lon * 1e7), round(alt * 1000), 0
    )


def local_ned(x: float, y: float, z: float, vx: float = 0.0, vy: float = 0.0) -> object:
    return mavlink2.MAVLink_local_position_ned_message(1000, x, y, z, vx, vy, 0.0)


# the origin is only known to MAVLink's 1e-7° (half a step: 5.6 mm north, 3.8 mm east)
WIRE = math.hypot(0.5 * math.radians(1e-7) * R, 0.5 * math.radians(1e-7) * R * math.cos(PHI_H))


@pytest.mark.parametrize("source", ["home", "origin"])
def test_fleet_places_a_vehicle_5km_east_flying_5km_north(source: str) -> None:
    fleet = FleetState(np.array([1]), HOME)
    if source == "home":  # home is H itself, 10 m below the origin's altitude
        feed(fleet, home_position(HOME[0], HOME[1], HOME[2], *H_LOCAL, 10.0))
        assert fleet.origin_source[0] == ORIGIN_FROM_HOME
    else:
        feed(fleet, gps_origin(O_LAT, O_LON, HOME[2] + 10.0))
        assert fleet.origin_source[0] == ORIGIN_REPORTED
    feed(fleet, local_ned(D, 0.0, -20.0, vx=10.0))
    assert fleet.located[0]
    east, north = fleet.pos[0]
    assert math.hypot(north - P_MISSION[0], east - P_MISSION[1]) < WIRE + 1e-6
    assert fleet.alt[0] == pytest.approx(30.0, abs=1e-3)
    # placing the sample by the origin's offset alone would be 4.2 m off
    offset_only = fleet.origin_en[0] + (0.0, D)
    assert math.hypot(*(offset_only - (P_MISSION[1], P_MISSION[0]))) > 4.2
    # velocity: local north at O points γ = −ε off mission north (first order)
    assert fleet.convergence[0] == pytest.approx(-EPS, abs=1e-8)
    np.testing.assert_allclose(fleet.vel[0], (10 * math.sin(-EPS), 10 * math.cos(EPS)), atol=1e-7)
    # and a mission-frame setpoint goes back by −γ
    v_en = np.array([[3.0, 4.0]])
    back = fleet.to_local(v_en)[0]  # local north, east
    fleet.local_vel[0, :2] = back
    np.testing.assert_allclose(fleet.vel, v_en, atol=1e-12)


def test_gps_global_origin_wins_over_home_position() -> None:
    """GPS_GLOBAL_ORIGIN is the projection reference itself; HOME_POSITION only implies it."""
    fleet = FleetState(np.array([1]), HOME)
    feed(fleet, gps_origin(O_LAT, O_LON, HOME[2]))
    before = fleet.frames.copy()
    feed(fleet, home_position(HOME[0], HOME[1], HOME[2], 0.0, 0.0, 0.0))  # inconsistent
    assert fleet.origin_source[0] == ORIGIN_REPORTED
    np.testing.assert_array_equal(fleet.frames, before)
    # a moved EKF origin (PX4 sends GPS_GLOBAL_ORIGIN again) is taken
    feed(fleet, gps_origin(HOME[0], HOME[1], HOME[2]))
    feed(fleet, local_ned(3.0, 4.0, -1.0))
    np.testing.assert_allclose(fleet.pos[0], (4.0, 3.0), atol=WIRE)
    assert fleet.convergence[0] == pytest.approx(0.0, abs=1e-9)


def test_home_position_updates_and_invalid_local_home() -> None:
    """A re-set home (new local x/y) re-solves the same origin; NaN x/y is not a fix."""
    fleet = FleetState(np.array([1]), HOME)
    feed(fleet, local_ned(D, 0.0, 0.0))
    feed(fleet, home_position(HOME[0], HOME[1], HOME[2], *H_LOCAL, 0.0))
    first = fleet.pos[0].copy()
    # home re-set after landing at P (PX4 sets home on arming): same frame, same place
    feed(fleet, home_position(P_LAT, P_LON, HOME[2], D, 0.0, 0.0))
    np.testing.assert_allclose(fleet.pos[0], first, atol=2 * WIRE)
    assert math.hypot(first[1] - P_MISSION[0], first[0] - P_MISSION[1]) < WIRE + 1e-6
    fresh = FleetState(np.array([1]), HOME)
    feed(fresh, home_position(HOME[0], HOME[1], HOME[2], math.nan, math.nan, math.nan))
    feed(fresh, local_ned(1.0, 2.0, 0.0))
    assert not fresh.located[0]
    np.testing.assert_allclose(fresh.vel[0], (0.0, 0.0))  # finite, unturned


def test_setpoints_go_out_in_each_vehicles_own_frame() -> None:
    """A mission-frame "due north" for a vehicle whose origin is O (5 km east) is
    sent as its local NED north turned by the convergence: local north points ε off
    mission north there, so the command must be turned back by it."""
    from swarm_ctl.clock import VehicleClock
    from swarm_ctl.mavlink.links import default_link
    from swarm_ctl.mavlink.swarm import Swarm

    swarm = Swarm([1, 2], [1, 2], [default_link(0), default_link(1)], HOME, VehicleClock(), 20.0)
    swarm.fleet.apply(0, over_the_wire(vehicle_mav(1), gps_origin(O_LAT, O_LON, HOME[2])), 0.0)
    swarm.fleet.apply(1, over_the_wire(vehicle_mav(2), gps_origin(*HOME)), 0.0)
    north = np.array([[0.0, 10.0], [0.0, 10.0]])  # east, north
    swarm.publish(north, np.zeros(2), np.ones(2, bool))
    vx, vy, _ = swarm.v_sp[0]  # NED: x north, y east, in O's frame
    assert math.atan2(vy, vx) == pytest.approx(EPS, abs=1e-9)  # mission north, seen from O
    assert math.hypot(vx, vy) == pytest.approx(10.0)
    np.testing.assert_allclose(swarm.v_sp[1], (10.0, 0.0, 0.0), atol=1e-12)  # origin at home
