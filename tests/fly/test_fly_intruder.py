"""An intruder on loopback during a flight of the default mission, with and without
MAVLink 2 signing (the issue's findings: one forged HEARTBEAT disarmed a vehicle in the
controller's eyes, a forged position made a false "trapped" leader change).

The intruder has its own UDP socket and forges, while the swarm flies in formation:
toward every stub vehicle (another ground station, system 254) a forced DISARM
(COMMAND_LONG), a velocity setpoint and a HEARTBEAT; toward the controller, on every
vehicle's port, a HEARTBEAT claiming that vehicle disarmed and its position 500 m away.

- Signed: no vehicle acts on any of it but the HEARTBEAT PX4 lets through unsigned (the
  stub's ground truth says what each vehicle acted on, and from whom); no vehicle
  disarms or changes mode outside the flight's own sequence; the controller folds in
  none of it (every forged frame is refused and reported), the law changes leader only
  at the start, and the flight completes formed. The key is nowhere in the log.
- Unsigned (the documented baseline): the forced DISARM reaches vehicle 1 and it obeys,
  as PX4 does; the controller reports the ACK of a command it never sent, the vehicle
  dropped, and the forged telemetry as a second source, and folds none of that in.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from jsonschema import Draft202012Validator
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.flight.fly import FlyOptions, FlyOutcome, fly
from swarm_ctl.flight.outcome import Exit
from swarm_ctl.mavlink.signing import read_key_file
from swarm_ctl.mission import load_mission
from swarm_ctl.record.trajectory import read_trajectory
from swarm_ctl.view import serialize
from tests.fly.conftest import ROOT, Recorder, lean, next_base
from tests.mavlink.conftest import open_peer, pack, px4_heartbeat

DEFAULT = ROOT / "missions" / "line_formation.yaml"
SECRET = hashlib.sha256(b"the swarm's signing key").digest()
INTRUDER = (254, mavlink2.MAV_COMP_ID_MISSIONPLANNER)  # another ground station
FORCE = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in the air
N = 5
#: What every vehicle of an undisturbed flight logs: the flight's own sequence.
#: the flight's own sequence; after the disarm PX4 returns to the last armable mode the
#: operator chose (OFFBOARD), as the conformance suite found
OWN_SEQUENCE = [
    "boot AUTO.LOITER", "OFFBOARD", "armed", "AUTO.LAND", "disarmed (landing)", "OFFBOARD"
]  # fmt: skip


class PhaseWatch(Recorder):
    """A viewer that also tells the intruder when the swarm is in formation, and when
    it holds at the target."""

    def __init__(self) -> None:
        super().__init__()
        self.formation = asyncio.Event()
        self.hold = asyncio.Event()

    def event(self, kind: str, t: float, fields: Mapping[str, Any]) -> None:
        super().event(kind, t, fields)
        if kind == "phase" and fields.get("phase") == "formation":
            self.formation.set()
        if kind == "phase" and fields.get("phase") in ("hold", "land", "abort", "done"):
            self.hold.set()


def disarm(system_id: int) -> Any:
    return mavlink2.MAVLink_command_long_message(
        system_id, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0.0, FORCE, 0, 0, 0, 0, 0
    )


def setpoint(system_id: int) -> Any:
    mask = 0b110111000111  # velocity only
    return mavlink2.MAVLink_set_position_target_local_ned_message(
        0, system_id, 1, mavlink2.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, 10.0, 0, 0, 0, 0, 0, 0, 0
    )


def gcs_heartbeat() -> Any:
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
    )


def vehicle_mav(system_id: int) -> mavlink2.MAVLink:
    return mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)


async def intrude(
    watch: PhaseWatch, controller_base: int, vehicle_base: int, flood: bool
) -> dict[str, int]:
    """Forge while the swarm flies in formation (from the formation phase until the hold);
    ``flood``: everything at every vehicle at 20 Hz, else the issue's attack (one
    DISARM to vehicle 1, its forged telemetry at 50 Hz). Returns what was sent."""
    peer = await open_peer()
    assert peer.transport is not None
    as_gcs = mavlink2.MAVLink(None, srcSystem=INTRUDER[0], srcComponent=INTRUDER[1])
    wrong = mavlink2.MAVLink(None, srcSystem=INTRUDER[0], srcComponent=INTRUDER[1])
    wrong.signing.secret_key = hashlib.sha256(b"a guess").digest()
    wrong.signing.sign_outgoing = True
    as_vehicle = {i + 1: vehicle_mav(i + 1) for i in range(N)}
    sent = {"to_vehicles": 0, "to_controller": 0}

    def send(mav: mavlink2.MAVLink, msg: Any, port: int, key: str) -> None:
        assert peer.transport is not None
        peer.transport.sendto(pack(mav, msg), ("127.0.0.1", port))
        sent[key] += 1

    await watch.formation.wait()
    targets = range(N) if flood else range(1)
    if not flood:
        send(as_gcs, disarm(1), vehicle_base, "to_vehicles")
    try:
        while not watch.hold.is_set():
            for i in targets:
                system_id, mav = i + 1, as_vehicle[i + 1]
                hb = px4_heartbeat()  # vehicle i, disarmed, and 500 m off
                send(mav, hb, controller_base + i, "to_controller")
                lpos = mavlink2.MAVLink_local_position_ned_message(0, 500.0, 500.0, -15, 0, 0, 0)
                send(mav, lpos, controller_base + i, "to_controller")
                if flood:
                    for framer in (as_gcs, wrong):
                        send(framer, disarm(system_id), vehicle_base + i, "to_vehicles")
                        send(framer, setpoint(system_id), vehicle_base + i, "to_vehicles")
                    send(as_gcs, gcs_heartbeat(), vehicle_base + i, "to_vehicles")
            await asyncio.sleep(0.05 if flood else 0.02)
    finally:
        peer.transport.close()
    return sent


async def fly_with_intruder(tmp: Path, signed: bool) -> tuple[FlyOutcome, dict[str, int]]:
    path = lean(DEFAULT, tmp / "line_formation.yaml")
    key = None
    if signed:
        key_path = tmp / "swarm.key"
        key_path.write_bytes(SECRET.hex().encode() + b"\n")
        key_path.chmod(0o600)
        key = read_key_file(key_path)
    controller_base, vehicle_base = next_base(N), next_base(N)
    watch = PhaseWatch()
    opts = FlyOptions(
        log_dir=tmp / "log",
        sitl_speed=5.0,
        base_port=controller_base,
        # where the intruder aims; no ground-station link (14550 is this machine's, shared)
        stub_args=["--bind-base-port", str(vehicle_base), "--no-gcs-link"],
        live=False,
        viewers=[watch],
        signing_key=key,
    )
    task = asyncio.create_task(intrude(watch, controller_base, vehicle_base, flood=signed))
    try:
        outcome = await fly(load_mission(path), path, opts)
    finally:  # a flight that ended early releases the intruder too
        watch.formation.set()
        watch.hold.set()
        sent = await task
    return outcome, sent


SECURITY_KINDS = ("spoof_suspected", "unsigned_rejected", "foreign_ack", "implausible_position")


def events(log: Path) -> list[dict[str, Any]]:
    """The flight's events; those of the security kinds checked against the event
    schema, as a dashboard or an MQTT subscriber gets them."""
    out = [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]
    validator = Draft202012Validator(serialize.schema("event"))
    for e in out:
        if e["kind"] in SECURITY_KINDS:
            fields = {k: v for k, v in e.items() if k not in ("t", "wall", "kind")}
            validator.validate(serialize.event(e["kind"], e["t"], fields))
    return out


@pytest.fixture(scope="module")
def signed(tmp_path_factory: pytest.TempPathFactory) -> tuple[FlyOutcome, dict[str, int]]:
    return asyncio.run(fly_with_intruder(tmp_path_factory.mktemp("signed"), signed=True))


@pytest.fixture(scope="module")
def unsigned(tmp_path_factory: pytest.TempPathFactory) -> tuple[FlyOutcome, dict[str, int]]:
    return asyncio.run(fly_with_intruder(tmp_path_factory.mktemp("unsigned"), signed=False))


def test_signed_no_vehicle_acts_on_the_intruder(signed: tuple[FlyOutcome, dict[str, int]]) -> None:
    """Ground truth: every forged command and setpoint was refused by every vehicle;
    the only thing of the intruder's a vehicle took is the unsigned HEARTBEAT PX4 lets
    through; each vehicle armed, flew OFFBOARD and landed as the flight told it to."""
    outcome, sent = signed
    assert sent["to_vehicles"] > 20 * N  # the intruder was at it for seconds
    truth = outcome.stub_report
    assert truth is not None
    who = f"{INTRUDER[0]}/{INTRUDER[1]}"
    for v in truth["vehicles"]:
        assert v["signing"] is True
        assert set(v["handled_from"].get(who, {})) <= {"HEARTBEAT"}, v["handled_from"]
        assert v["refused_from"][who] >= 4 * 20, v["refused_from"]  # 4 per round, ≥ 1 s
        assert [e["event"] for e in v["log"]] == OWN_SEQUENCE, v["log"]
        assert not v["armed"] and v["mode"] == "OFFBOARD"
    assert truth["collisions"] == []


def test_signed_the_controller_folds_in_none_of_it(
    signed: tuple[FlyOutcome, dict[str, int]],
) -> None:
    """The flight completes formed and nobody is dropped; every vehicle's forged
    telemetry is refused and reported (``unsigned_rejected`` for systems 1..5), none of
    it is a second source (it never got that far), the leader never changes after the
    start, and no recorded position is anywhere near the forged 500 m."""
    outcome, sent = signed
    assert sent["to_controller"] > 20 * N
    r = outcome.result
    assert r.ok, r.reason
    assert str(r.phase) == "done" and r.arrived and not r.drops
    assert outcome.verdict.code == Exit.OK, outcome.verdict.as_dict()
    log = outcome.log_dir
    evs = events(log)
    hold = [e for e in evs if e["kind"] == "phase" and e["phase"] == "hold"]
    assert hold and hold[0]["formed"] is True
    rejected = [e for e in evs if e["kind"] == "unsigned_rejected"]
    assert {e["system_id"] for e in rejected if e["first"]} == set(range(1, N + 1))
    assert all(e["bad_signature"] == 0 and e["unsigned"] > 0 for e in rejected)
    kinds = {e["kind"] for e in evs}
    assert not kinds & {"spoof_suspected", "foreign_ack", "implausible_position", "drop"}
    assert [e["reason"] for e in evs if e["kind"] == "leader_change"] == ["initial"]
    traj = read_trajectory(log / "trajectory.csv")
    assert np.nanmax(np.abs(traj.pos)) < 260.0  # the mission's area, not 500 m off


def test_signed_the_key_is_nowhere_in_the_log(signed: tuple[FlyOutcome, dict[str, int]]) -> None:
    """Not in events, metrics, the mission copy, the stub's files or the tlog: neither
    the raw bytes nor their hex, in either case. The mission copy names no key at all
    (it came from the command line here) and the stub got the file's path only."""
    outcome, _ = signed
    files = [p for p in outcome.log_dir.rglob("*") if p.is_file()]
    assert {p.name for p in files} >= {
        "flight.tlog",
        "events.jsonl",
        "metrics.json",
        "mission.yaml",
    }
    needles = [SECRET, SECRET.hex().encode(), SECRET.hex().upper().encode()]
    for path in files:
        data = path.read_bytes()
        assert not [n for n in needles if n in data], path
    assert "signing" not in (outcome.log_dir / "mission.yaml").read_text()


def test_unsigned_the_forged_disarm_is_obeyed_and_reported(
    unsigned: tuple[FlyOutcome, dict[str, int]],
) -> None:
    """The baseline: PX4 obeys a forced DISARM from anyone on its link when it has no
    key, and so does the stub. The controller did not send it, and says so: the ACK of
    somebody else's DISARM, then vehicle 1 dropped."""
    outcome, _ = unsigned
    truth = outcome.stub_report
    assert truth is not None
    one = truth["vehicles"][0]
    assert "disarmed (external command)" in [e["event"] for e in one["log"]]  # PX4's words
    assert one["handled_from"][f"{INTRUDER[0]}/{INTRUDER[1]}"] == {"COMMAND_LONG": 1}
    evs = events(outcome.log_dir)
    acks = [e for e in evs if e["kind"] == "foreign_ack"]
    assert acks and acks[0]["vehicle"] == 1 and acks[0]["first"] is True
    assert acks[0]["command"] == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
    assert acks[0]["result"] == mavlink2.MAV_RESULT_ACCEPTED and acks[0]["to"] == list(INTRUDER)
    drops = [e for e in evs if e["kind"] == "drop"]
    assert [d["vehicle"] for d in drops] == [1]
    assert drops[0]["t"] >= acks[0]["t"] - 1.0
    # and the flight does not pass for a success: a vehicle disarmed in the air fell
    assert outcome.verdict.code is Exit.COLLISION
    assert "vehicle 1 was disarmed in flight" in outcome.verdict.reasons()


def test_unsigned_forged_telemetry_is_a_second_source_never_folded_in(
    unsigned: tuple[FlyOutcome, dict[str, int]],
) -> None:
    """Vehicle 1's forged HEARTBEAT and position from the intruder's port: one
    ``spoof_suspected`` naming both addresses (then one a period), no position near
    500 m in the trajectory, and no "trapped" leader change."""
    outcome, sent = unsigned
    assert sent["to_controller"] > 50
    evs = events(outcome.log_dir)
    spoofs = [e for e in evs if e["kind"] == "spoof_suspected"]
    assert spoofs and spoofs[0]["first"] and spoofs[0]["vehicle"] == 1
    assert spoofs[0]["latched"] != spoofs[0]["address"]
    assert len(spoofs) <= 2 + outcome.result.t_end / 10.0
    assert "trapped" not in [e["reason"] for e in evs if e["kind"] == "leader_change"]
    traj = read_trajectory(outcome.log_dir / "trajectory.csv")
    assert np.nanmax(np.abs(traj.pos)) < 260.0
