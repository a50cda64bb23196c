"""The MQTT payloads without a broker: schema, geodesy, topics, and the way back to snapshots."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jsonschema import Draft202012Validator

from swarm_ctl.control import TERMS
from swarm_ctl.mavlink.geo import MapProjection
from swarm_ctl.view import serialize
from swarm_ctl.view.mqtt import Topics, payloads
from swarm_ctl.view.mqtt.topics import topic_level
from swarm_ctl.view.snapshot import SwarmSnapshot, VehicleView
from tests.view import fakes
from tests.view.mqtt.broker import Heard, validate

HOME = fakes.mission().home
GEO = payloads.Geo(HOME.lat, HOME.lon, HOME.alt)


def heard(topic: str, payload: object) -> Heard:
    return Heard(f"swarm/line_formation/{topic}", payload, 0, False, 0.0)


def test_the_schema_file_is_valid_draft_2020_12() -> None:
    schema = payloads.schema()
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    Draft202012Validator.check_schema(schema)


def test_state_is_the_snapshot_vehicle_plus_where_it_is_on_earth() -> None:
    snap = fakes.snap(3.0)
    for v in snap.vehicles:
        message = payloads.state(snap, v, GEO)
        validate(heard(f"vehicle/{v.vehicle_id}/state", message))
        assert message["vehicle"] == serialize.vehicle(v)
        assert message["leader"] == (v.vehicle_id == snap.leader_vehicle_id)
        geo = message["geo"]
        north, east = MapProjection(HOME.lat, HOME.lon).project(geo["lat_deg"], geo["lon_deg"])
        assert (east, north) == pytest.approx((v.x, v.y), abs=0.01)  # 1e-7° ≈ 1 cm
        assert geo["alt_amsl_m"] == pytest.approx(HOME.alt + v.alt)


def test_unknown_position_is_null_on_earth_too() -> None:
    snap = fakes.snap(0.0, 1)
    v = dataclasses.replace(snap.vehicles[0], x=math.nan, alt=math.inf)
    message = payloads.state(snap, v, GEO)
    validate(heard("vehicle/1/state", message))
    assert message["geo"] == {"lat_deg": None, "lon_deg": None, "alt_amsl_m": None}


def test_formation_is_the_snapshot_without_vehicles() -> None:
    snap = fakes.snap(2.0)
    message = payloads.formation(snap)
    validate(heard("formation", message))
    whole = serialize.snapshot(snap)
    assert message["vehicle_ids"] == [1, 2, 3, 4, 5]
    assert {k: v for k, v in message.items() if k not in ("type", "vehicle_ids")} == {
        k: v for k, v in whole.items() if k not in ("type", "vehicles")
    }


@pytest.mark.parametrize("state", ["online", "done", "aborted", "offline"])
def test_status_carries_the_scene(state: payloads.Status) -> None:
    scene = fakes.scene()
    message = payloads.status(scene, state, "ab12cd34", None if state == "done" else "why")
    validate(heard("status", message))
    assert message["scene"] == scene and message["mission"] == "line_formation"


def test_events_are_the_serializers() -> None:
    fields = {"old": 1, "new": 2, "reason": "trapped"}
    validate(heard("events", serialize.event("leader_change", 4.0, fields)))


def test_topics() -> None:
    t = Topics("lab/a", "line formation/#2+")
    assert t.root == "lab/a/line formation__2_"
    assert t.state(7) == "lab/a/line formation__2_/vehicle/7/state"
    assert t.kind(t.state(7)) == ("state", 7)
    assert t.kind(t.formation) == ("formation", None)
    assert t.kind(t.events) == ("events", None)
    assert t.kind(t.status) == ("status", None)
    for other in ("lab/a/other/status", f"{t.root}/vehicle/x/state", f"{t.root}/vehicle/1"):
        assert t.kind(other) is None
    assert topic_level("") == "_"


def test_the_snapshot_comes_back_from_its_messages() -> None:
    snap = fakes.snap(5.0, 7)
    states = [payloads.state(snap, v, GEO) for v in snap.vehicles]
    back = payloads.swarm_snapshot(payloads.formation(snap), states)
    assert serialize.snapshot(back) == serialize.snapshot(snap)


def test_formation_carries_the_leg_and_the_target_where_it_is_now() -> None:
    snap = dataclasses.replace(
        fakes.snap(9.0), target=(131.5, 60.0), target_velocity=(3.0, 0.0), leg=1, legs=3
    )
    message = payloads.formation(snap)
    validate(heard("formation", message))
    assert message["target_m"] == [131.5, 60.0]
    assert message["target_velocity_m_s"] == [3.0, 0.0]
    assert (message["leg"], message["leg_count"]) == (1, 3)
    # the fields every older subscriber reads are still there, unchanged
    assert message["distance_to_target_m"] == serialize.snapshot(snap)["distance_to_target_m"]
    states = [payloads.state(snap, v, GEO) for v in snap.vehicles]
    back = payloads.swarm_snapshot(message, states)
    assert (back.target, back.target_velocity, back.leg, back.legs) == (
        (131.5, 60.0), (3.0, 0.0), 1, 3
    )  # fmt: skip


def test_a_formation_from_an_older_publisher_still_validates_and_reads_back() -> None:
    """A publisher older than legs sends no target, leg or leg count: a remote dashboard
    takes its messages as one leg with its target unknown (the page draws the scene's)."""
    snap = fakes.snap(2.0)
    old = payloads.formation(snap)
    for key in ("target_m", "target_velocity_m_s", "leg", "leg_count"):
        del old[key]
    validate(heard("formation", old))
    back = payloads.swarm_snapshot(old, [payloads.state(snap, v, GEO) for v in snap.vehicles])
    assert all(math.isnan(c) for c in back.target)
    assert (back.target_velocity, back.leg, back.legs) == ((0.0, 0.0), 0, 1)


_reals = st.floats(allow_nan=True, allow_infinity=True, width=64)
_fraction = st.one_of(st.none(), st.floats(0.0, 1.0))
_terms = st.sampled_from(TERMS)


@st.composite
def _vehicles(draw: st.DrawFn) -> VehicleView:
    return VehicleView(
        vehicle_id=draw(st.integers(1, 10_000)),
        mode=draw(st.sampled_from(["OFFBOARD", "AUTO.LAND", "UNKNOWN"])),
        armed=draw(st.booleans()),
        link_ok=draw(st.booleans()),
        x=draw(_reals), y=draw(_reals), alt=draw(_reals), vx=draw(_reals), vy=draw(_reals),
        battery=draw(_fraction),
        role=draw(st.sampled_from(["leader", "follower", "dropped"])),
        loss=draw(st.floats(0.0, 1.0) | st.just(math.nan)),
        rtt=draw(_reals),
        drop_reason=draw(st.text(max_size=8)),
        vx_cmd=draw(_reals), vy_cmd=draw(_reals),
        forces={name: (draw(_reals), draw(_reals)) for name in draw(st.sets(_terms))},
    )  # fmt: skip


@settings(max_examples=150, deadline=None)
@given(
    st.lists(_vehicles(), max_size=4),
    _reals,
    st.one_of(st.none(), st.integers(1, 9)),
    st.tuples(_reals, _reals, _reals, _reals),
    st.integers(0, 20),
)
def test_any_snapshot_comes_back_as_it_was_serialised(
    vehicles: list[VehicleView],
    t: float,
    leader: int | None,
    aim: tuple[float, float, float, float],
    leg: int,
) -> None:
    """The reader (vehicle_view) and the writer (serialize.vehicle) cannot drift apart."""
    snap = SwarmSnapshot(
        t=t, phase="formation", leader_vehicle_id=leader, formation_error=t,
        distance_to_target=1.0, alpha=t, vehicles=tuple(vehicles), message="m",
        nodes=((t, 1.0),), target=aim[:2], target_velocity=aim[2:], leg=leg, legs=leg + 1,
    )  # fmt: skip
    states = [payloads.state(snap, v, GEO) for v in snap.vehicles]
    back = payloads.swarm_snapshot(payloads.formation(snap), states)
    assert serialize.dumps(serialize.snapshot(back)) == serialize.dumps(serialize.snapshot(snap))
