"""The JSON every viewer sends: valid against the shipped schemas, strict JSON, units."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml
from jsonschema import Draft202012Validator

from swarm_ctl.mission import Mission, load_mission
from swarm_ctl.view import serialize
from swarm_ctl.view.dashboard.history import History
from swarm_ctl.view.snapshot import SwarmSnapshot, VehicleView
from tests.view import fakes
from tests.view.conftest import validate


def _strict(message: dict[str, object]) -> object:
    """Round trip through JSON text that refuses NaN/Infinity, as strict readers do."""

    def refuse(name: str) -> float:
        raise AssertionError(f"{name} in JSON")

    return json.loads(serialize.dumps(message), parse_constant=refuse)


@pytest.mark.parametrize("name", serialize.SCHEMAS)
def test_schema_files_are_valid_draft_2020_12(name: str) -> None:
    schema = serialize.schema(name)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    Draft202012Validator.check_schema(schema)


def test_unknown_schema_name_is_refused() -> None:
    with pytest.raises(ValueError, match="no schema"):
        serialize.schema("nope")


@pytest.mark.parametrize("path", ["line_formation.yaml", "paper/fig6.yaml", "paper/fig8.yaml"])
def test_scene_of_shipped_missions_validates(path: str) -> None:
    mission = load_mission(fakes.ROOT / "missions" / path)
    scene = serialize.scene(mission, mode="watch", commands_allowed=True)
    validate(_strict(scene), "scene")
    assert scene["active_radius_m"] == pytest.approx(mission.formation.spacing / 2)
    assert scene["vehicle_ids"] == mission.vehicle_ids()
    assert len(scene["obstacles"]) == len(mission.obstacles)


def test_scene_with_geofence_polygon_and_background() -> None:
    raw = yaml.safe_load((fakes.ROOT / "missions/paper/fig6.yaml").read_text())
    raw.setdefault("flight", {})["geofence"] = {
        "polygon": [[-50, -50], [900, -50], [900, 900], [-50, 900]],
        "max_alt": 60,
    }
    mission = Mission.model_validate(raw)
    bg = serialize.Background("/api/background", (-100.0, -100.0), (1000.0, 1000.0))
    scene = serialize.scene(mission, mode="replay", background=bg)
    validate(_strict(scene), "scene")
    assert scene["geofence"]["polygon_m"][1] == [900, -50]
    assert scene["geofence"]["max_alt_m"] == 60
    assert scene["background"] == {
        "url": "/api/background",
        "corner_sw_m": [-100.0, -100.0],
        "corner_ne_m": [1000.0, 1000.0],
    }
    circle = scene["obstacles"][0]["circle"]
    assert circle == {"center_m": [150.0, 470.0], "radius_m": 20.0}


@pytest.mark.parametrize("n", [0, 1, 5, 250])
def test_snapshot_validates_for_any_swarm_size(n: int) -> None:
    message = serialize.snapshot(fakes.snap(3.0, n))
    validate(_strict(message), "snapshot")
    assert len(message["vehicles"]) == n
    assert len(message["nodes_m"]) == n
    if n >= 2:
        v = message["vehicles"][1]
        assert v["vehicle_id"] == 2
        assert v["x_m"] == pytest.approx(16.1)
        assert v["speed_m_s"] == pytest.approx(math.hypot(2.0, 0.1), abs=1e-3)
        assert v["setpoint_m_s"] == [2.0, 0.5]
        assert set(v["forces_m_s2"]) == {
            "node", "repulsion", "obstacle", "rotation", "target", "orientation"
        }  # fmt: skip
        assert v["forces_m_s2"]["repulsion"] == [2.0, -0.5]


def test_snapshot_without_forces_outside_formation() -> None:
    message = serialize.snapshot(fakes.snap(0.0, 3, forces=False))
    validate(_strict(message), "snapshot")
    assert all(v["forces_m_s2"] == {} for v in message["vehicles"])


def test_non_finite_floats_become_null() -> None:
    nan, inf = math.nan, math.inf
    v = VehicleView(
        vehicle_id=7, mode="", armed=False, link_ok=False, x=nan, y=inf, alt=-inf, vx=nan, vy=0.0,
        battery=None, role="dropped", loss=nan, rtt=nan, drop_reason="link lost",
        vx_cmd=inf, vy_cmd=0.0, forces={"node": (nan, 1.0)},
    )  # fmt: skip
    snap = SwarmSnapshot(
        t=1.0, phase="abort", leader_vehicle_id=None, formation_error=inf, distance_to_target=nan,
        alpha=nan, vehicles=(v,), nodes=((nan, 2.0),),
    )  # fmt: skip
    message = _strict(serialize.snapshot(snap))
    validate(message, "snapshot")
    assert isinstance(message, dict)
    assert message["formation_error_m"] is None
    assert message["alpha_rad"] is None
    assert message["distance_to_target_m"] is None
    assert message["nodes_m"] == [[None, 2.0]]
    out = message["vehicles"][0]
    for key in ("x_m", "y_m", "alt_m", "vx_m_s", "speed_m_s", "battery_fraction", "rtt_s"):
        assert out[key] is None, key
    assert out["loss_fraction"] is None
    assert out["setpoint_m_s"] == [None, 0.0]
    assert out["forces_m_s2"] == {"node": [None, 1.0]}


def test_dumps_refuses_nan_rather_than_writing_invalid_json() -> None:
    with pytest.raises(ValueError):
        serialize.dumps({"x": math.nan})


EVENTS = [
    ("phase", {"phase": "formation"}),
    ("leader_change", {"old": 3, "new": 5, "reason": "trapped"}),
    ("leader_change", {"old": None, "new": 1, "reason": "initial"}),
    ("drop", {"vehicle": 2, "reason": "link lost", "action": "land"}),
    ("refusal", {"vehicle": 4, "message": "COMMAND_LONG 400 DENIED"}),
    ("envelope", {"state": "start", "vehicle": 1, "what": "geofence", "value": 0.3, "limit": 0.0}),
    ("envelope", {"state": "summary", "what": "speed", "since": 0.0, "vehicles": {"1": 3},
                  "max_excess": 0.4}),
    ("formation", {"state": "reached"}),
    ("info", {"message": "leader reached the target"}),
    ("error", {"message": "vehicles still armed"}),
    ("abort", {"reason": "operator", "action": "land"}),
    ("operator", {"action": "land", "result": "land sent to 5 vehicles"}),
    ("outcome", {"code": 6, "name": "lost", "summary": "vehicle 4 is silent at the end",
                 "reasons": [{"code": "lost", "text": "vehicle 4 is silent at the end"}]}),
    ("something_new", {"anything": [1, 2]}),
]  # fmt: skip


@pytest.mark.parametrize(("kind", "fields"), EVENTS)
def test_events_validate(kind: str, fields: dict[str, object]) -> None:
    message = serialize.event(kind, 12.5, fields)
    validate(_strict(message), "event")
    assert message["type"] == "event" and message["kind"] == kind and message["t_s"] == 12.5
    for key, value in fields.items():
        assert message[key] == value


def test_event_missing_required_field_is_invalid() -> None:
    bad = serialize.event("leader_change", 1.0, {"new": 2})
    with pytest.raises(AssertionError, match="old"):
        validate(bad, "event")


def test_event_fields_become_plain_json() -> None:
    fields = {
        "value": np.float64(1.5), "count": np.int64(3), "vec": np.array([1.0, math.nan]),
        "gone": math.inf, "type": "clash", "kind": "clash too", "obj": object,
    }  # fmt: skip
    message = _strict(serialize.event("info", math.nan, {"message": "m", **fields}))
    assert isinstance(message, dict)
    assert message["t_s"] is None
    assert message["value"] == 1.5 and message["count"] == 3
    assert message["vec"] == [1.0, None] and message["gone"] is None
    assert message["type"] == "event" and message["type_"] == "clash"
    assert message["kind"] == "info" and message["kind_"] == "clash too"
    assert message["obj"] == "<class 'object'>"


def test_history_and_replay_and_client_messages_validate() -> None:
    history = History(max_points=8)
    empty = history.message()
    validate(_strict(empty))
    for k in range(40):
        history.add(fakes.snap(0.5 * k))
    message = _strict(history.message())
    validate(message)
    assert isinstance(message, dict)
    assert 4 <= len(message["t_s"]) <= 8
    steps = np.diff(message["t_s"])
    assert np.allclose(steps, steps[0])  # evenly decimated
    validate({"type": "replay", "t_s": 3.0, "duration_s": 90.0, "speed": 2.0, "paused": False})
    for msg in ({"type": "seek", "t_s": 4.0}, {"type": "speed", "speed": 5}, {"type": "pause"}):
        validate(msg, "dashboard", "/$defs/client")
    validate({"action": "land"}, "dashboard", "/$defs/action_request")
    with pytest.raises(AssertionError):
        validate({"action": "explode"}, "dashboard", "/$defs/action_request")


def test_history_rewinds_when_time_goes_back() -> None:
    history = History()
    for k in range(10):
        history.add(fakes.snap(float(k)))
    history.add(fakes.snap(4.5))
    assert history.message()["t_s"] == [0.0, 1.0, 2.0, 3.0, 4.0, 4.5]


def _raw(path: str) -> dict[str, object]:
    loaded: dict[str, object] = yaml.safe_load((fakes.ROOT / "missions" / path).read_text())
    return loaded


def test_scene_lists_every_leg_and_keeps_the_first_target_for_older_readers() -> None:
    mission = load_mission(fakes.ROOT / "missions/legs_survey.yaml")
    scene = serialize.scene(mission)
    validate(_strict(scene), "scene")
    assert [leg["target_m"] for leg in scene["legs"]] == [[160, 40], [160, 160], [25, 25]]
    assert [leg["approach_angle_rad"] for leg in scene["legs"]] == pytest.approx(
        [0.0, math.pi / 2, 5 * math.pi / 4], abs=1e-5
    )
    assert all(leg["motion"] == "fixed" and leg["track_m"] == [] for leg in scene["legs"])
    first = scene["legs"][0]
    assert scene["target_m"] == first["target_m"]
    assert scene["approach_angle_rad"] == first["approach_angle_rad"]
    assert scene["reach_radius_m"] == first["reach_radius_m"]


def test_scene_says_how_each_target_moves() -> None:
    track = serialize.scene(load_mission(fakes.ROOT / "missions/moving_target.yaml"))
    validate(_strict(track), "scene")
    (leg,) = track["legs"]
    assert leg["motion"] == "track" and leg["target_m"] == [100, 60]
    assert leg["track_m"][1] == [205, 60] and len(leg["track_m"]) == 5
    raw = _raw("line_formation.yaml")
    aim = dict(raw["target"])  # type: ignore[call-overload]
    legs = [
        {**aim, "velocity": [3.0, -1.0]},
        {"follow": {"link": "udpin://127.0.0.1:15600", "system_id": 42},
         "approach_angle": "0deg", "reach_radius": 10.0},
    ]  # fmt: skip
    raw.pop("target")
    scene = serialize.scene(Mission.model_validate({**raw, "legs": legs}))
    validate(_strict(scene), "scene")
    moving, followed = scene["legs"]
    assert moving["motion"] == "velocity" and moving["velocity_m_s"] == [3.0, -1.0]
    assert followed["motion"] == "follow" and followed["target_m"] is None


def test_snapshot_carries_the_flown_legs_target_now() -> None:
    snap = fakes.snap(4.0)
    moving = SwarmSnapshot(
        t=4.0, phase="hold", leader_vehicle_id=1, formation_error=0.2, distance_to_target=1.0,
        alpha=0.0, target=(112.0004, 60.5), target_velocity=(3.0, 0.0), leg=1, legs=3,
    )  # fmt: skip
    message = _strict(serialize.snapshot(moving))
    validate(message, "snapshot")
    assert isinstance(message, dict)
    assert message["target_m"] == [112.0, 60.5]
    assert message["target_velocity_m_s"] == [3.0, 0.0]
    assert (message["leg"], message["leg_count"]) == (1, 3)
    # a snapshot that names no target (a followed one not heard yet): unknown, one leg
    unknown = serialize.snapshot(snap)
    validate(_strict(unknown), "snapshot")
    assert unknown["target_m"] == [None, None] and unknown["target_velocity_m_s"] == [0.0, 0.0]
    assert (unknown["leg"], unknown["leg_count"]) == (0, 1)
