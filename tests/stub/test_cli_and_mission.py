"""The command line (ready line, SIGTERM, --report), mission files, and collision truth."""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sitl_stub import Stub, StubConfig
from sitl_stub.collisions import CollisionMonitor
from sitl_stub.geo import PX4_DEFAULT_HOME, MissionFrame
from sitl_stub.mission_file import Circle, MissionError, Polyline, load, sample_starts
from sitl_stub.modes import Mode
from sitl_stub.wire import parse_datagram
from tests.stub.conftest import (
    ACCEPTED,
    VEL_MASK,
    Gcs,
    free_base_port,
    open_gcs,
    set_mode,
    stream_until,
    take_off,
    until,
)

REPO = Path(__file__).resolve().parents[2]


def reference_starts(
    count: int, x: tuple[float, float], y: tuple[float, float], seed: int, spacing: float
) -> list[tuple[float, float]]:
    """docs/mission-format.md's rule, written out independently of the stub."""
    rng = np.random.default_rng(seed)
    starts: list[np.ndarray] = []
    while len(starts) < count:
        p = rng.uniform((x[0], y[0]), (x[1], y[1]))
        if all(np.linalg.norm(p - q) >= spacing for q in starts):
            starts.append(p)
    return [(float(p[0]), float(p[1])) for p in starts]


def test_bundled_mission_starts_follow_the_documented_rule() -> None:
    info = load(REPO / "missions" / "line_formation.yaml")
    expected = reference_starts(5, (0, 30), (0, 30), 7, 2 * 2.0)  # min_spacing = 2 × safety
    assert [(s.x, s.y) for s in info.starts] == expected
    assert [s.sysid for s in info.starts] == [1, 2, 3, 4, 5]
    assert info.safety_radius == 2.0
    assert info.home.lat == 47.397742 and info.home.alt == 488.0


def test_mission_list_obstacles_and_errors(tmp_path: Path) -> None:
    f = tmp_path / "m.yaml"
    f.write_text(
        "name: x\nhome: {lat: 10, lon: 20, alt: 5}\n"
        "vehicles:\n  list:\n    - {id: 7, start: [1, 2]}\n    - {id: 3, start: [10, 0], link: x}\n"
        "obstacles:\n  - circle: {center: [5, 5], radius: 2}\n"
        "  - polyline: {points: [[0, 0], [0, 10]]}\nformation: {whatever: 1}\n"
    )
    info = load(f)
    assert [(s.sysid, s.x, s.y) for s in info.starts] == [(7, 1.0, 2.0), (3, 10.0, 0.0)]
    assert info.obstacles == (Circle((5.0, 5.0), 2.0), Polyline(((0.0, 0.0), (0.0, 10.0))))
    assert info.safety_radius == 1.0
    f.write_text("vehicles: {count: 3}\n")
    with pytest.raises(MissionError):
        load(f)
    with pytest.raises(MissionError):
        sample_starts(50, (0, 1), (0, 1), 0, 5.0)


def test_collision_monitor_pairs_and_obstacles() -> None:
    starts = np.array([[0.0, 0.0], [10.0, 0.0], [50.0, 50.0]])
    mon = CollisionMonitor(
        [1, 2, 3],
        2.0,
        (Circle((50.0, 55.0), 2.0), Polyline(((0.0, 20.0), (10.0, 20.0)))),
        MissionFrame.from_starts(PX4_DEFAULT_HOME, starts),
    )
    pos = np.zeros((3, 3))  # local NED, each at its own start
    mon.check(0.0, pos)
    assert mon.contacts == [] and mon.closest_dict() is None  # parked: nobody airborne
    pos[0] = (0.0, 5.0, -5.0)  # vehicle 1: 5 m east, 5 m up: 5 m from vehicle 2
    pos[1] = (0.0, 0.0, -5.0)
    mon.check(1.0, pos)
    assert mon.contacts == []
    pos[0] = (0.0, 9.0, -4.0)
    pos[1] = (0.0, 0.5, -4.0)  # 1.5 m apart
    pos[2] = (2.5, 0.0, 0.0)  # 0.5 m from the circle's edge
    mon.check(2.0, pos)
    pos[0] = (0.0, 5.0, -4.0)
    mon.check(3.0, pos)
    kinds = {(c.kind, c.a, c.b): c for c in mon.contacts}
    assert set(kinds) == {("vehicle", 1, 2), ("obstacle", 3, 0)}
    pair = kinds[("vehicle", 1, 2)]
    assert (pair.t_start, pair.t_end) == (2.0, 3.0)
    assert pair.min_distance == pytest.approx(1.5)
    # the closest airborne pair: 1 and 2 at t=2 (3 is on the ground beside the circle)
    assert mon.closest_dict() == {"a": 1, "b": 2, "t": 2.0, "distance": 1.5}
    pos[0] = (19.5, 5.0, -3.0)  # 0.5 m south of the wall at y = 20
    mon.check(4.0, pos)
    assert ("obstacle", 1, 1) in {(c.kind, c.a, c.b) for c in mon.contacts}


async def test_collision_recorded_in_flight(base_port: int) -> None:
    from sitl_stub.mission_file import MissionInfo, StartSpec

    mission = MissionInfo(
        starts=(StartSpec(1, 0.0, 0.0), StartSpec(2, 10.0, 0.0)), safety_radius=1.5
    )
    async with Stub(StubConfig(base_port=base_port, mission=mission, speed=6.0)) as stub:
        gcs = await open_gcs(base_port)
        gcs.start_heartbeats()
        await take_off(stub, gcs)
        gcs.setpoint(VEL_MASK)
        assert await set_mode(gcs, Mode.OFFBOARD) == ACCEPTED
        # Vehicle 2 sits on the ground 10 m east; vehicle 1 descends onto it.
        await stream_until(
            gcs,
            lambda: gcs.setpoint(0xDF8, pos=(0.0, 10.0, 0.0)),
            lambda: bool(stub.collisions.contacts),
            timeout=15,
        )
        c = stub.truth()["collisions"][0]
        assert (c["kind"], c["a"], c["b"]) == ("vehicle", 1, 2)
        gcs.close()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_cli_ready_line_signal_and_report(tmp_path: Path, sig: int) -> None:
    base = free_base_port(6)
    gcs_port = base + 5
    report = tmp_path / "report.json"
    mission = REPO / "missions" / "line_formation.yaml"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_stub",
            "--mission",
            str(mission),
            "--base-port",
            str(base),
            "--speed",
            "5",
            "--seed",
            "3",
            "--report",
            str(report),
            "--kill",
            "2@1",
            "--gcs-port",
            str(gcs_port),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith(
            f"sitl-stub: 5 vehicles up, sending to 127.0.0.1:{base}..{base + 4}, "
            f"GCS link to :{gcs_port}"
        )
        # Vehicle 2 talks to base + 1 until it is killed at t = 1 s: wait for its silence.
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", base + 1))
            s.settimeout(1.0)
            deadline = time.monotonic() + 10
            heard = 0
            while time.monotonic() < deadline:
                try:
                    s.recvfrom(4096)
                    heard += 1
                except TimeoutError:
                    break
            assert heard > 0 and time.monotonic() < deadline
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "collisions" in out
    data = json.loads(report.read_text())
    assert data["sim_time"] > 1.0
    assert [v["sysid"] for v in data["vehicles"]] == [1, 2, 3, 4, 5]
    assert data["vehicles"][1]["killed"] and not data["vehicles"][0]["killed"]
    assert data["collisions"] == []
    v0 = data["vehicles"][0]
    assert set(v0) >= {"position", "local_ned", "mode", "armed", "log", "start"}
    assert math.dist(v0["position"][:2], v0["start"]) < 1e-3
    assert {v["gcs_target_port"] for v in data["vehicles"]} == {gcs_port}
    assert len({v["gcs_local_port"] for v in data["vehicles"]} - {None}) == 5


def test_cli_rejects_bad_arguments() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "sitl_stub"], capture_output=True, text=True, cwd=REPO
    )
    assert r.returncode != 0 and "--vehicles" in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "sitl_stub", "--vehicles", "1", "--kill", "x"],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert r.returncode != 0


async def test_many_ports_past_nine(base_port: int) -> None:
    base = free_base_port(12)
    async with Stub(StubConfig(vehicles=12, base_port=base, speed=1.0)) as stub:
        gcs = await open_gcs(base + 11)  # PX4 would use 14549 for i > 9; the stub keeps base + i
        hb = await gcs.wait_type("HEARTBEAT")
        assert hb._src == (12, 1)
        await until(lambda: stub.sim_time > 0.1)
        gcs.close()


class Listener(asyncio.DatagramProtocol):
    """Who sends to one port: system id → the source addresses it came from."""

    def __init__(self) -> None:
        self.senders: dict[int, set[tuple[str, int]]] = {}

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        for inc in parse_datagram(data):
            self.senders.setdefault(inc.src_sys, set()).add((addr[0], addr[1]))


async def _listen(port: int) -> tuple[asyncio.DatagramTransport, Listener]:
    loop = asyncio.get_running_loop()
    return await loop.create_datagram_endpoint(Listener, local_addr=("127.0.0.1", port))


async def test_px4_ports_put_every_vehicle_past_nine_on_base_plus_nine() -> None:
    """PX4 SITL's scheme (px4-rc.mavlink): vehicle i on base + i up to i = 9, then
    every vehicle on base + 9, each from its own socket."""
    base = free_base_port(10)
    async with Stub(StubConfig(vehicles=12, base_port=base, px4_ports=True, speed=1.0)) as stub:
        ears = [await _listen(base + k) for k in (8, 9)]
        await until(lambda: len(ears[1][1].senders) == 3 and bool(ears[0][1].senders))
        assert set(ears[0][1].senders) == {9}
        shared = ears[1][1].senders
        assert set(shared) == {10, 11, 12}
        ports = [stub.local_ports[i] for i in (9, 10, 11)]
        assert [shared[s] for s in (10, 11, 12)] == [{("127.0.0.1", p)} for p in ports]
        truth = stub.truth()["vehicles"]
        assert [v["target_port"] for v in truth] == [base + i for i in range(9)] + [base + 9] * 3
        for transport, _ in ears:
            transport.close()


async def test_shared_port_sends_every_vehicle_to_one_port_and_each_latches_its_partner() -> None:
    """``--shared-port``: all vehicles on one port; a ground station there answering
    vehicle 2 from another socket becomes vehicle 2's partner only."""
    port = free_base_port(1)
    async with Stub(StubConfig(vehicles=3, shared_port=port, speed=2.0)) as stub:
        transport, ear = await _listen(port)
        await until(lambda: set(ear.senders) == {1, 2, 3})
        gcs = Gcs()
        gcs.peer = next(iter(ear.senders[2]))
        loop = asyncio.get_running_loop()
        reply, _ = await loop.create_datagram_endpoint(lambda: gcs, local_addr=("127.0.0.1", 0))
        gcs.heartbeat()
        await until(lambda: stub.links.latched[1])
        partners = [v["partner"] for v in stub.truth()["vehicles"]]
        assert partners[1] == ["127.0.0.1", reply.get_extra_info("sockname")[1]]
        assert partners[0] == partners[2] == ["127.0.0.1", port]  # still the shared port
        reply.close()
        transport.close()


def test_cli_wiring_flags() -> None:
    from sitl_stub.cli import _parser, config_from_args

    shared = config_from_args(_parser().parse_args(["--vehicles", "3", "--shared-port", "14550"]))
    assert (shared.shared_port, shared.px4_ports) == (14550, False)
    px4 = config_from_args(_parser().parse_args(["--vehicles", "12", "--px4-ports"]))
    assert (px4.shared_port, px4.px4_ports, px4.base_port) == (None, True, 14540)
    both = subprocess.run(
        [sys.executable, "-m", "sitl_stub", "--vehicles", "2", "--shared-port", "1", "--px4-ports"],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert both.returncode != 0 and "not allowed with argument" in both.stderr
    with pytest.raises(SystemExit, match="--shared-port must be a port number"):
        config_from_args(_parser().parse_args(["--vehicles", "3", "--shared-port", "0"]))


def test_cli_arguments_build_the_config(tmp_path: Path) -> None:
    from sitl_stub import telemetry
    from sitl_stub.cli import _parser, config_from_args

    args = _parser().parse_args(
        ["--mission", str(REPO / "missions" / "line_formation.yaml"), "--vehicles", "3",
         "--rate", "LOCAL_POSITION_NED=20", "--param", "COM_OBL_RC_ACT=4", "--drop", "0.1",
         "--latency", "0.02", "--kill", "2@30", "--battery-fail", "1@12.5", "--home",
         "47.0,8.0,400", "--rates", "light", "--battery-charge", "3=0.4"]
    )  # fmt: skip
    cfg = config_from_args(args)
    assert cfg.faults.charges == [(3, 0.4)]
    assert len(cfg.starts()) == 3 and cfg.origin_home().alt == 400.0
    assert cfg.rate_overrides == {telemetry.LOCAL_POSITION_NED: 20.0}
    assert cfg.params == {"COM_OBL_RC_ACT": 4.0} and cfg.rates == "light"
    assert cfg.faults.kills == [(2, 30.0)] and cfg.faults.battery_fails == [(1, 12.5)]
    assert (cfg.faults.drop, cfg.faults.latency) == (0.1, 0.02)


@pytest.mark.parametrize("flag", ["--kill=4@1", "--battery-fail=4@1", "--battery-charge=4=0.5"])
def test_a_fault_for_a_vehicle_that_does_not_exist_is_one_line(flag: str) -> None:
    from sitl_stub.cli import _parser, config_from_args

    with pytest.raises(SystemExit) as refused:
        config_from_args(_parser().parse_args(["--vehicles", "3", flag]))
    line = f"sitl-stub: {flag}: no vehicle has system id 4 (the stub's are 1..3)"
    assert str(refused.value) == line
