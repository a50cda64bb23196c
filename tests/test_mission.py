"""Mission validation: good files load, bad ones give one clear line per problem."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from swarm_ctl.control import ControlParams
from swarm_ctl.mission import Gains, Leader, Limits, MissionError, load_mission, parse_angle

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = sorted((ROOT / "missions").rglob("*.yaml"))

BASE = {
    "name": "t",
    "vehicles": {"count": 3, "start_region": {"x": [0, 20], "y": [0, 20], "seed": 1}},
    "formation": {"spacing": 10, "angle": "90deg"},
    "target": {"position": [100, 0], "approach_angle": "0deg", "reach_radius": 5},
}


def write(tmp_path: Path, data: object) -> Path:
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return path


def problems(tmp_path: Path, data: object) -> list[str]:
    with pytest.raises(MissionError) as info:
        load_mission(write(tmp_path, data))
    return info.value.problems


def with_(path: str, value: object) -> dict:
    """BASE with one dotted key replaced (or added)."""
    data = yaml.safe_load(yaml.safe_dump(BASE))
    *parents, last = path.split(".")
    node = data
    for key in parents:
        node = node.setdefault(key, {})
    node[last] = value
    return data


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.name)
def test_shipped_missions_validate(path: Path) -> None:
    mission = load_mission(path)
    assert mission.vehicles.n == len(mission.start_positions())


def test_angles_need_units() -> None:
    assert parse_angle("60deg") == pytest.approx(math.pi / 3)
    assert parse_angle("1.5rad") == 1.5
    assert parse_angle("-45 deg") == pytest.approx(-math.pi / 4)
    for bad in (90, "90", "90 degrees", True, None):
        with pytest.raises(ValueError):
            parse_angle(bad)


@pytest.mark.parametrize(
    ("path", "value", "field", "words"),
    [
        ("formation.angle", 90, "formation.angle", "needs a unit"),
        ("formation.spacing", -1, "formation.spacing", "greater than or equal to 0.5"),
        ("formation.shape", "circle", "formation.shape", "row"),
        ("gains.k_rep1", -3, "gains.k_rep1", "greater than 0"),
        ("gains.k_target", "fast", "gains.k_target", "number"),
        ("target.bogus", 1, "target.bogus", "unknown key"),
        ("flight.end_action", "crash", "flight.end_action", "land"),
        ("gains.repulsion_damping", "sticky", "gains.repulsion_damping", "radial"),
        ("vehicles.list", [{"id": 1, "start": [0, 0]}], "vehicles", "either count"),
    ],
)
def test_field_errors_name_the_field(
    tmp_path: Path, path: str, value: object, field: str, words: str
) -> None:
    lines = problems(tmp_path, with_(path, value))
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"{tmp_path / 'm.yaml'}: {field}")
    assert words in lines[0]


def test_repulsion_damping_reaches_the_core(tmp_path: Path) -> None:
    assert load_mission(write(tmp_path, BASE)).control_params.repulsion_damping == "radial"
    relative = with_("gains.repulsion_damping", "relative")
    assert load_mission(write(tmp_path, relative)).control_params.repulsion_damping == "relative"


def test_file_defaults_are_the_cores(tmp_path: Path) -> None:
    """gains, limits and leader are ControlParams fields with ControlParams's defaults,
    and together with formation, target and obstacles they are all of them."""
    core = {f.name: f for f in dataclasses.fields(ControlParams)}
    sections = [name for section in (Gains, Limits, Leader) for name in section.model_fields]
    assert len(sections) == len(set(sections))
    renamed = {"shape", "spacing", "angle", "lam", "target", "approach_angle", "reach_radius"}
    assert set(sections) | renamed | {"obstacles"} == set(core)
    for section in (Gains, Limits, Leader):
        for name, info in section.model_fields.items():
            assert info.default == core[name].default, name
    expected = ControlParams(
        shape="row",
        spacing=10.0,
        angle=math.pi / 2,
        lam=0.5,
        target=(100.0, 0.0),
        approach_angle=0.0,
        reach_radius=5.0,
    )
    assert load_mission(write(tmp_path, BASE)).control_params == expected


def test_control_params_are_built_once_and_shared(tmp_path: Path) -> None:
    mission = load_mission(write(tmp_path, BASE))
    assert mission.control_params is mission.control_params
    same = mission.model_copy(update={"name": "u"})
    assert same.control_params == mission.control_params
    faster = mission.model_copy(
        update={"limits": mission.limits.model_copy(update={"max_speed": 3.0})}
    )
    assert faster.control_params.max_speed == 3.0
    assert mission.control_params.max_speed == ControlParams.max_speed


def test_every_problem_is_reported(tmp_path: Path) -> None:
    data = with_("gains.k_rep1", -3)
    data["formation"]["angle"] = 90
    data["extra"] = 1
    lines = problems(tmp_path, data)
    assert len(lines) == 3
    assert any("extra: unknown key" in line for line in lines)


def test_repulsion_radius_must_exceed_lambda_and_safety(tmp_path: Path) -> None:
    (line,) = problems(tmp_path, with_("formation.lambda", 12))
    assert "r_r" in line and "formation.lambda" in line
    (line,) = problems(tmp_path, with_("safety_radius", 9.8))
    assert "safety_radius" in line and "r_r" in line


def test_starts_closer_than_safety_radius(tmp_path: Path) -> None:
    data = dict(BASE)
    data["vehicles"] = {"list": [{"id": 1, "start": [0, 0]}, {"id": 2, "start": [0.5, 0]}]}
    (line,) = problems(tmp_path, data)
    assert "vehicles 1 and 2 start 0.50 m apart" in line


def test_duplicate_ids_and_bad_links(tmp_path: Path) -> None:
    data = dict(BASE)
    data["vehicles"] = {
        "list": [
            {"id": 3, "start": [0, 0]},
            {"id": 3, "start": [10, 0], "link": "udp://x:1"},
        ]
    }
    lines = problems(tmp_path, data)
    assert any("vehicles.list[1].link" in s and "unknown scheme" in s for s in lines)
    data["vehicles"]["list"][1]["link"] = "udpin://0.0.0.0:14541"
    (line,) = problems(tmp_path, data)
    assert "duplicate vehicle id(s) [3]" in line


def test_mqtt_broker_url_is_checked_without_showing_the_password(tmp_path: Path) -> None:
    (line,) = problems(tmp_path, with_("telemetry.mqtt", "http://pilot:hunter22@broker/swarm"))
    assert "telemetry.mqtt" in line and "expected mqtt://" in line
    assert "hunter22" not in line and "pilot:***@" in line
    mission = load_mission(write(tmp_path, with_("telemetry.mqtt", "mqtts://broker:8884/fleet")))
    assert mission.telemetry.mqtt == "mqtts://broker:8884/fleet"
    assert mission.telemetry.mqtt_rate == 5.0


def test_yaml_syntax_and_shape(tmp_path: Path) -> None:
    (line,) = problems(tmp_path, "name: [unclosed\n")
    assert "invalid YAML" in line
    (line,) = problems(tmp_path, "- just a list\n")
    assert "mapping" in line
    with pytest.raises(MissionError, match="no such file"):
        load_mission(tmp_path / "missing.yaml")


def test_random_starts_are_seeded_and_spaced(tmp_path: Path) -> None:
    a = load_mission(write(tmp_path, BASE)).start_positions()
    b = load_mission(write(tmp_path, BASE)).start_positions()
    assert np.array_equal(a, b)
    d = np.hypot(*(a[:, None, :] - a[None, :, :]).transpose(2, 0, 1))
    assert d[np.triu_indices(3, 1)].min() >= 2.0
    # the documented rule, written out independently
    rng = np.random.default_rng(1)
    first = rng.uniform((0, 0), (20, 20))
    assert np.array_equal(a[0], first)


def test_validate_cli_exit_codes(tmp_path: Path) -> None:
    good = subprocess.run(
        [sys.executable, "-m", "swarm_ctl.cli", "validate", str(write(tmp_path, BASE))],
        capture_output=True,
        text=True,
    )
    assert good.returncode == 0, good.stderr
    bad = subprocess.run(
        [sys.executable, "-m", "swarm_ctl.cli", "validate", str(write(tmp_path, with_("x", 1)))],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2
    assert bad.stderr.strip() == f"{tmp_path / 'm.yaml'}: x: unknown key"
    assert "Traceback" not in bad.stderr


def test_large_swarms_reuse_system_ids(tmp_path: Path) -> None:
    data = with_("vehicles.count", 300)
    data["vehicles"]["start_region"] = {"x": [0, 600], "y": [0, 600], "seed": 1}
    mission = load_mission(write(tmp_path, data))
    assert mission.vehicle_ids()[-1] == 300
    sysids = mission.system_ids()
    assert sysids[:2] == [1, 2] and sysids[254] == 255 and sysids[255] == 1
    listed = dict(BASE)
    listed["vehicles"] = {"list": [{"id": 300, "start": [0, 0]}]}
    listed["flight"] = {"min_vehicles": 1}
    (line,) = problems(tmp_path, listed)
    assert "vehicles.list[0]" in line and "give system_id" in line
    listed["vehicles"]["list"][0]["system_id"] = 45
    assert load_mission(write(tmp_path, listed)).system_ids() == [45]


def _listed(*entries: dict[str, object], link: str | None = None) -> dict[str, object]:
    """BASE with these vehicles listed (and ``vehicles.link``)."""
    vehicles: dict[str, object] = {"list": list(entries)}
    if link is not None:
        vehicles["link"] = link
    return {**BASE, "vehicles": vehicles}


SHARED = "udpin://0.0.0.0:14549"


def test_vehicles_link_is_every_vehicles_link_unless_it_has_its_own(tmp_path: Path) -> None:
    counted = {**BASE, "vehicles": {**BASE["vehicles"], "link": SHARED}}  # type: ignore[dict-item]
    assert load_mission(write(tmp_path, counted)).links() == [SHARED] * 3
    own = "udpin://0.0.0.0:14540"
    data = _listed(
        {"id": 1, "start": [0, 0], "link": own}, {"id": 2, "start": [10, 0]}, link=SHARED
    )
    assert load_mission(write(tmp_path, data)).links() == [own, SHARED]
    (line,) = problems(tmp_path, _listed({"id": 1, "start": [0, 0]}, link="udp://x:1"))
    assert line.endswith(
        "vehicles.link: link 'udp://x:1': unknown scheme 'udp' (udpin, udpout, tcp, serial)"
    )


def test_system_ids_are_unique_on_a_link(tmp_path: Path) -> None:
    """Vehicles on one link are told apart by system id: a repeated one names the
    entry and its field; across links ids may repeat."""
    data = _listed(
        {"id": 1, "start": [0, 0]},
        {"id": 2, "start": [10, 0]},
        {"id": 3, "start": [20, 0], "system_id": 2},
        link=SHARED,
    )
    (line,) = problems(tmp_path, data)
    assert line == (
        f"{tmp_path / 'm.yaml'}: vehicles.list[2].system_id: system id 2 is vehicle 2's too, "
        f"on the same link {SHARED}: system ids must be unique on a link"
    )
    data["vehicles"]["list"][2]["link"] = "udpin://0.0.0.0:14540"  # type: ignore[index]
    assert load_mission(write(tmp_path, data)).system_ids() == [1, 2, 2]
    many = {**BASE, "vehicles": {"count": 256, "link": SHARED,
                                 "start_region": {"x": [0, 400], "y": [0, 400]}}}  # fmt: skip
    (line,) = problems(tmp_path, many)
    assert (
        "vehicles.count: 256 vehicles on one link (vehicles.link) need as many system ids" in line
    )


def test_one_port_is_one_link(tmp_path: Path) -> None:
    """Two spellings of one socket would each try to bind it: write the same URL."""
    data = _listed(
        {"id": 1, "start": [0, 0], "link": SHARED},
        {"id": 2, "start": [10, 0], "link": "udpin://127.0.0.1:14549"},
    )
    (line,) = problems(tmp_path, data)
    assert "vehicles.list[1].link: udpin://127.0.0.1:14549 binds port 14549" in line
    data["vehicles"]["list"][0]["link"] = "udpin://10.0.0.1:14549"  # type: ignore[index]
    data["vehicles"]["list"][1]["link"] = "udpin://10.0.1.1:14549"  # type: ignore[index]
    assert len(set(load_mission(write(tmp_path, data)).links())) == 2  # two interfaces


def test_some_links_and_no_shared_one_is_refused(tmp_path: Path) -> None:
    data = _listed({"id": 1, "start": [0, 0], "link": SHARED}, {"id": 2, "start": [10, 0]})
    (line,) = problems(tmp_path, data)
    assert "give a link for every vehicle" in line and "vehicles.link" in line


def test_a_single_target_is_one_leg_and_legs_override_the_formation(tmp_path: Path) -> None:
    one = load_mission(write(tmp_path, BASE))
    assert len(one.route) == 1 and one.route[0].position == (100.0, 0.0)
    assert one.leg_params(0) == one.control_params
    legs = {k: v for k, v in BASE.items() if k != "target"}
    legs["legs"] = [
        {"position": [100, 0], "approach_angle": "0deg", "reach_radius": 5, "hold_time": 2},
        {"position": [100, 80], "approach_angle": "90deg", "reach_radius": 5,
         "formation": {"shape": "centred", "angle": "60deg"}, "keep_leader": True},
    ]  # fmt: skip
    m = load_mission(write(tmp_path, legs))
    assert [leg.hold_time for leg in m.route] == [2.0, None]
    second = m.leg_params(1)
    assert second.shape == "centred" and second.angle == pytest.approx(math.radians(60))
    assert second.spacing == 10 and second.target == (100.0, 80.0)
    assert second.approach_angle == pytest.approx(math.pi / 2) and m.route[1].keep_leader
    assert m.control_params == m.leg_params(0)


def test_moving_targets_give_their_motion(tmp_path: Path) -> None:
    moving = {**BASE, "target": {**BASE["target"], "velocity": [2, 0]}}
    motion = load_mission(write(tmp_path, moving)).route[0].motion
    assert motion is not None and motion.moving
    assert motion.state(5.0).position.tolist() == [110.0, 0.0]
    track = {**BASE, "target": {"track": [{"t": 0, "position": [100, 0]},
                                          {"t": 10, "position": [100, 30]}],
                                "approach_angle": "0deg", "reach_radius": 5}}  # fmt: skip
    m = load_mission(write(tmp_path, track))
    assert m.control_params.target == (100.0, 0.0)  # where the track starts
    assert m.route[0].motion is not None
    assert m.route[0].motion.state(5.0).velocity.tolist() == [0.0, 3.0]
    follow = {**BASE, "target": {"follow": {"link": "udpin://127.0.0.1:15600", "system_id": 42},
                                 "approach_angle": "0deg", "reach_radius": 5}}  # fmt: skip
    assert load_mission(write(tmp_path, follow)).route[0].motion is None
