"""The default mission flown end to end through the bundled stub, and its flight log."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pymavlink import mavutil

from swarm_ctl.control import TERMS
from swarm_ctl.mission import load_mission
from swarm_ctl.record.trajectory import read_trajectory
from swarm_ctl.sim.run import run_simulation
from tests.default_flight import DefaultFlight
from tests.fly.conftest import ROOT, Recorder

DEFAULT = ROOT / "missions" / "line_formation.yaml"


@pytest.fixture(scope="module")
def flown(default_flight: DefaultFlight, tmp_path_factory: pytest.TempPathFactory) -> tuple:
    """The session's default flight (tests/default_flight.py), and the same mission
    simulated."""
    sim = run_simulation(
        load_mission(default_flight.path), tmp_path_factory.mktemp("sim"), progress=False
    )
    return default_flight.outcome, default_flight.log_dir, sim


@pytest.fixture
def recorder(default_flight: DefaultFlight) -> Recorder:
    """Every snapshot and event the default flight gave its viewers."""
    return default_flight.recorder


def test_snapshots_carry_what_the_law_made_of_the_telemetry(recorder: Recorder) -> None:
    """Observers (the dashboard's and MQTT's seam) see every phase; in formation each
    vehicle comes with its force-field terms and setpoint, and the nodes come along."""
    phases = [s.phase for s in recorder.snapshots]
    for phase in ("connect", "climb", "formation", "hold", "land"):
        assert phase in phases, phase
    n = load_mission(DEFAULT).vehicles.n
    steering = [s for s in recorder.snapshots if s.phase in ("formation", "hold")]
    assert steering and all(len(s.nodes) == n for s in steering)
    assert all(not v.forces for s in recorder.snapshots if s.phase == "climb" for v in s.vehicles)
    moving = 0
    for snap in steering:
        for v in snap.vehicles:
            assert set(v.forces) == set(TERMS)
            # eq. 21: the leader feels target + orientation, never node attraction;
            # the followers the other way round
            if v.role == "leader":
                assert v.forces["node"] == (0.0, 0.0) != v.forces["target"]
            else:
                assert v.forces["target"] == (0.0, 0.0) == v.forces["orientation"]
            moving += math.hypot(v.vx_cmd, v.vy_cmd) > 0.5
    assert moving > len(steering)  # setpoints are in the snapshots, not zeros


def test_viewers_get_every_event_of_the_log_and_a_lifecycle(
    flown: tuple, recorder: Recorder
) -> None:
    """A viewer is started before and stopped after the flight, and sees each event of
    events.jsonl, in order, with the same fields."""
    _, log_dir, _ = flown
    assert recorder.started and recorder.stopped
    logged = [json.loads(line) for line in (log_dir / "events.jsonl").read_text().splitlines()]
    seen = [{"t": t, "kind": kind, **fields} for kind, t, fields in recorder.events]
    assert [{k: v for k, v in e.items() if k != "wall"} for e in logged] == json.loads(
        json.dumps(seen)
    )
    assert {"phase", "leader_change", "formation"} <= {e["kind"] for e in logged}


def test_mission_completes_and_lands(flown: tuple) -> None:
    outcome, _, _ = flown
    r = outcome.result
    assert r.ok, r.reason
    assert str(r.phase) == "done" and r.arrived and not r.drops
    truth = outcome.stub_report
    assert truth is not None and truth["collisions"] == []
    for v in truth["vehicles"]:
        # landed and disarmed: PX4 returns to the last armable mode chosen, OFFBOARD
        assert not v["armed"] and v["mode"] == "OFFBOARD", v
        assert v["position"][2] == pytest.approx(0.0, abs=0.05)  # on the ground
    # the stub's ground truth: every vehicle ended near the target area it was flown to
    target = np.array(load_mission(DEFAULT).target.position)
    ends = np.array([v["position"][:2] for v in truth["vehicles"]])
    assert np.linalg.norm(ends - target, axis=1).max() < 5 * 10.0


def test_same_outcome_as_simulate(flown: tuple) -> None:
    """The closed loop through MAVLink and the stub's lagging point masses matches
    the ideal double integrator within stated tolerances (times are measured from
    the start of the formation phase in the flight, from t = 0 in the simulation)."""
    outcome, _, sim = flown
    m = outcome.metrics
    assert m["collisions"]["total"] == 0 and sim["collisions"]["total"] == 0
    assert m["time_to_formation"] is not None and sim["time_to_formation"] is not None
    assert m["time_to_target"] == pytest.approx(sim["time_to_target"], rel=0.15)
    assert m["time_to_formation"] == pytest.approx(sim["time_to_formation"], rel=0.25)
    assert abs(m["alpha_at_reach_deg"]) < 2.0 and abs(sim["alpha_at_reach_deg"]) < 2.0
    assert m["min_pairwise_distance"] > 2 * load_mission(DEFAULT).safety_radius
    assert m["leader_changes"] == sim["leader_changes"] == []


def test_flight_log_is_complete(flown: tuple) -> None:
    _, log, _ = flown
    mlog = mavutil.mavlink_connection(str(log / "flight.tlog"))
    seen: dict[str, int] = {}
    last_ts = 0.0
    while (msg := mlog.recv_match()) is not None:
        seen[msg.get_type()] = seen.get(msg.get_type(), 0) + 1
        if msg.get_type() == "TIMESYNC" and msg.tc1 != 0:
            seen["TIMESYNC answer"] = seen.get("TIMESYNC answer", 0) + 1
        assert msg._timestamp >= last_ts - 1e-3
        last_ts = msg._timestamp
    for mtype in (
        "HEARTBEAT",
        "LOCAL_POSITION_NED",
        "SET_POSITION_TARGET_LOCAL_NED",
        "COMMAND_LONG",
        "COMMAND_ACK",
        "HOME_POSITION",
        "TIMESYNC answer",
    ):
        assert seen.get(mtype, 0) > 0, mtype
    events = [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]
    phases = [e["phase"] for e in events if e["kind"] == "phase"]
    assert phases == ["connect", "arm", "climb", "formation", "hold", "land", "done"]
    traj = read_trajectory(log / "trajectory.csv")
    assert traj.ids.tolist() == [1, 2, 3, 4, 5] and traj.t.size > 100
    metrics = json.loads((log / "metrics.json").read_text())
    assert metrics["ok"] is True
    for png in ("trajectories.png", "alpha.png"):
        assert (log / png).stat().st_size > 10_000
