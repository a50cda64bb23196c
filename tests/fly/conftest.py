"""End-to-end helpers: fly a mission through the bundled stub over real UDP sockets."""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.flight.fly import FlyOptions, FlyOutcome, fly
from swarm_ctl.flight.operator import OperatorChannel
from swarm_ctl.mavlink.fleet import FloatArray
from swarm_ctl.mavlink.gcs import GCS_SYSTEM_ID
from swarm_ctl.mission import load_mission
from swarm_ctl.record.tlog import read_tlog
from swarm_ctl.view.replay_log import LogEvent, read_events
from swarm_ctl.view.snapshot import SwarmSnapshot
from swarm_ctl.view.viewer import Viewer
from tests.ports import free_base_port

ROOT = Path(__file__).resolve().parents[2]

#: Streams the controller asks for in tests (SET_MESSAGE_INTERVAL, as a swarm GCS
#: would on a shared radio): position fast enough for 20 Hz control, the rest lean,
#: so an accelerated stub keeps up on a 2-core machine.
LEAN_RATES = {
    "LOCAL_POSITION_NED": 50.0,
    "ATTITUDE": 0.0,
    "ATTITUDE_QUATERNION": 0.0,
    "GLOBAL_POSITION_INT": 5.0,
    "ALTITUDE": 0.0,
    "POSITION_TARGET_LOCAL_NED": 0.0,
}


def next_base(n: int) -> int:
    """A free block of ``n`` UDP ports for one flight's vehicles."""
    return free_base_port(n)


def variant(src: Path, dst: Path, **overrides: Any) -> Path:
    """A copy of mission ``src`` with top-level sections merged from ``overrides``."""
    data = yaml.safe_load(src.read_text())
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    dst.write_text(yaml.safe_dump(data, sort_keys=False))
    return dst


async def fly_file(
    path: Path,
    log_dir: Path,
    speed: float = 5.0,
    stub_args: list[str] | None = None,
    viewers: Sequence[Viewer] = (),
    operator: OperatorChannel | None = None,
    sitl: Literal["stub", "px4"] | None = None,
    gcs_port: int | None = None,
) -> FlyOutcome:
    """Fly ``path`` on the embedded stub. Its ground-station link is off unless a test
    watches it on ``gcs_port``: a flight never meets another ground station listening on
    this machine's 14550, and the accelerated stub stays light."""
    mission = load_mission(path)
    gcs = ["--no-gcs-link"] if gcs_port is None else [f"--gcs-port={gcs_port}"]
    opts = FlyOptions(
        log_dir=log_dir,
        sitl_speed=speed,
        base_port=next_base(mission.vehicles.n),
        stub_args=[*gcs, *(stub_args or [])],
        live=False,
        viewers=viewers,
        operator=operator,
        sitl=sitl,
    )
    return await fly(mission, path, opts)


class Recorder:
    """A viewer that keeps every snapshot and event it is given."""

    def __init__(self) -> None:
        self.snapshots: list[SwarmSnapshot] = []
        self.events: list[tuple[str, float, dict[str, Any]]] = []
        self.started = self.stopped = False

    async def start(self) -> None:
        self.started = True

    def snapshot(self, snapshot: SwarmSnapshot) -> None:
        self.snapshots.append(snapshot)

    def event(self, kind: str, t: float, fields: Mapping[str, Any]) -> None:
        self.events.append((kind, t, dict(fields)))

    async def stop(self) -> None:
        self.stopped = True


def lean(src: Path, dst: Path, **flight: Any) -> Path:
    """``variant`` with the lean telemetry rates and extra flight settings."""
    return variant(src, dst, flight={"telemetry_rates": LEAN_RATES, **flight})


def sent_by_us(tlog: Path) -> list[Any]:
    """Every message the ground station sent, decoded from the tlog."""
    log = read_tlog(tlog)
    return [log.decode(k) for k in range(len(log)) if log.system[k] == GCS_SYSTEM_ID]


def assert_only_questions(tlog: Path, *also: str) -> None:
    """Nothing left the ground station but the GCS heartbeat, PARAM_REQUEST_READ and
    MAV_CMD_REQUEST_MESSAGE (and ``also``): no arming, mode, setpoint or PARAM_SET."""
    sent = sent_by_us(tlog)
    assert sent
    kinds = {m.get_type() for m in sent}
    assert kinds <= {"HEARTBEAT", "PARAM_REQUEST_READ", "COMMAND_LONG", *also}, kinds
    assert {m.type for m in sent if m.get_type() == "HEARTBEAT"} == {mavlink2.MAV_TYPE_GCS}
    assert {m.command for m in sent if m.get_type() == "COMMAND_LONG"} == {
        mavlink2.MAV_CMD_REQUEST_MESSAGE
    }


def logged(log: Path, kind: str) -> list[LogEvent]:
    """The flight log's events of one kind."""
    return [e for e in read_events(log / "events.jsonl") if e.kind == kind]


def phase_wall(log: Path, phase: str) -> float:
    """Wall time (s since the epoch) at which the flight entered ``phase``."""
    return next(e.wall for e in logged(log, "phase") if e.fields["phase"] == phase)


def vehicle_time(tlog: Path, system_id: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """From the tlog: the wall stamps and ``time_boot_ms`` (s) of ``system_id``'s
    LOCAL_POSITION_NED, and the wall stamps of our setpoints to it. The vehicle's own
    stamps say how much of its time passed, whatever the controller's clock believed."""
    walls, boots, sent = _stamps(str(tlog), tlog.stat().st_size)
    return (
        np.array(walls.get(system_id, [])),
        np.array(boots.get(system_id, [])),
        np.array(sent.get(system_id, [])),
    )


@functools.lru_cache(maxsize=4)
def _stamps(
    tlog: str, size: int
) -> tuple[dict[int, list[float]], dict[int, list[float]], dict[int, list[float]]]:
    """Every system's stamps, read once per tlog (pymavlink: a reader we did not write)."""
    walls: dict[int, list[float]] = {}
    boots: dict[int, list[float]] = {}
    sent: dict[int, list[float]] = {}
    mlog = mavutil.mavlink_connection(tlog)
    types = ["LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED"]
    while (msg := mlog.recv_match(type=types)) is not None:
        if msg.get_type() == "LOCAL_POSITION_NED":
            walls.setdefault(msg.get_srcSystem(), []).append(msg._timestamp)
            boots.setdefault(msg.get_srcSystem(), []).append(msg.time_boot_ms / 1000.0)
        elif msg.get_srcSystem() == GCS_SYSTEM_ID:
            sent.setdefault(msg.target_system, []).append(msg._timestamp)
    return walls, boots, sent


def own_rate(tlog: Path, system_id: int, w0: float, w1: float) -> float:
    """``system_id``'s clock rate between wall times w0 and w1 from all its stamps there,
    by a method other than the controller's: least squares, refitted four times to the
    quarter of the samples that arrived least late by the last fit (a plain line is
    tilted by the bursts a loaded host reads: 2.5 % off in 1.5 s under load 5)."""
    wall, boot, _ = vehicle_time(tlog, system_id)
    inside = (wall >= w0) & (wall <= w1)
    w, b = wall[inside] - w0, boot[inside]
    keep = np.ones(len(w), bool)
    for _ in range(4):
        rate, offset = np.polyfit(w[keep], b[keep], 1)
        late = w - (b - offset) / rate
        keep = late <= np.quantile(late, 0.25)
    return float(np.polyfit(w[keep], b[keep], 1)[0])


def setpoints_per_vehicle_second(tlog: Path, system_id: int, w0: float, w1: float) -> float:
    """Our setpoints to ``system_id`` per second of *its* clock between wall times w0
    and w1 (the control rate in the vehicle's time: every tick sends one)."""
    wall, boot, sent = vehicle_time(tlog, system_id)
    inside = np.flatnonzero((wall >= w0) & (wall <= w1))
    first, last = inside[0], inside[-1]
    ticks = np.count_nonzero((sent >= wall[first]) & (sent <= wall[last]))
    return float(ticks / (boot[last] - boot[first]))


def assert_ticks_in_vehicle_time(rate: float, control_rate: float) -> None:
    """Setpoints per vehicle second at the control rate: never more (a late tick is
    skipped, never made up in a burst), and at most a quarter fewer, which a loaded
    host's skipped ticks can cost; ticking on the wall instead gives control_rate / S."""
    assert 0.75 * control_rate <= rate <= 1.05 * control_rate, rate
