"""End-to-end helpers: fly a mission through the bundled stub over real UDP sockets."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import yaml
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.flight.fly import FlyOptions, FlyOutcome, fly
from swarm_ctl.flight.operator import OperatorChannel
from swarm_ctl.mavlink.gcs import GCS_SYSTEM_ID
from swarm_ctl.mission import load_mission
from swarm_ctl.record.tlog import read_tlog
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
