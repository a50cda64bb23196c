"""The ground-station link: PX4 SITL's second MAVLink instance, beside the API link.

PX4 SITL starts, per vehicle, an API/offboard instance (onboard rates, to 14540 + i) and a
ground-station instance (normal rates with SITL's 50 Hz overrides, from 18570 + i to
14550; ``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink``). Each latches its own partner
and numbers its own frames; both feed the one vehicle. The reference figures here are
PX4's (its source, and PX4 SITL SIH measured on this machine), not the stub's tables.
Real UDP on loopback; every wait is on a condition with a deadline.
"""

from __future__ import annotations

import asyncio
import socket
from collections import Counter
from collections.abc import AsyncIterator
from itertools import pairwise
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_stub import Stub, StubConfig
from sitl_stub.cli import _parser, config_from_args
from sitl_stub.links import GCS_PORT
from sitl_stub.modes import Mode
from tests.stub.conftest import (
    ACCEPTED,
    ARM,
    GCS_COMPID,
    GCS_SYSID,
    NAN,
    TAKEOFF,
    Gcs,
    open_gcs,
    until,
)

#: What PX4 SITL streams on its ground-station link, Hz (mavlink_main.cpp's normal mode
#: with px4-rc.mavlink's ``mavlink stream -r 50`` lines; measured on PX4 SITL SIH: 49.3-49.4
#: for the 50 Hz ones, 4.9 for GPS_RAW_INT), for the messages the stub has.
PX4_GCS_LINK_HZ = {
    "LOCAL_POSITION_NED": 50.0,
    "GLOBAL_POSITION_INT": 50.0,
    "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "POSITION_TARGET_LOCAL_NED": 50.0,
    "GPS_RAW_INT": 5.0,
    "ALTITUDE": 1.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "HEARTBEAT": 1.0,
    "BATTERY_STATUS": 0.5,
    "HOME_POSITION": 0.5,
}
#: Not on PX4's ground-station link: TIMESYNC is no normal-mode stream, GPS_GLOBAL_ORIGIN
#: is sent on change only (none seen in PX4 SITL's first minute).
PX4_GCS_LINK_ABSENT = ("TIMESYNC", "GPS_GLOBAL_ORIGIN")
PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
WINDOW = 6.0  # simulated seconds of counting


@pytest.fixture
async def two(link_ports: tuple[int, int]) -> AsyncIterator[tuple[Stub, int, int]]:
    """Two vehicles at speed 2 with a 5 ms tick (100 Hz of simulated time per stream)."""
    base, gcs_port = link_ports
    cfg = StubConfig(vehicles=2, base_port=base, gcs_port=gcs_port, speed=2.0, tick=0.005)
    async with Stub(cfg) as stub:
        yield stub, base, gcs_port


async def sim_window(stub: Stub, listeners: list[Gcs], seconds: float) -> tuple[list[int], float]:
    """Marks on every listener, then wait ``seconds`` of simulated time; (marks, elapsed)."""
    marks = [gcs.mark() for gcs in listeners]
    t0 = stub.sim_time
    await until(lambda: stub.sim_time - t0 >= seconds, timeout=seconds * 3)
    return marks, stub.sim_time - t0


def rates(messages: list[Any], elapsed: float) -> dict[tuple[int, str], float]:
    counts = Counter((m._src[0], m.get_type()) for m in messages)
    return {key: count / elapsed for key, count in counts.items()}


def near(measured: float, wanted: float, elapsed: float) -> bool:
    """Within one message of the window, or 8 %, whichever is more."""
    return abs(measured - wanted) * elapsed <= max(1.5, 0.08 * wanted * elapsed)


async def test_every_vehicle_streams_px4s_gcs_rates_to_one_port(two: tuple[Stub, int, int]) -> None:
    """Both vehicles' GCS links send to the one ground-station port, each from its own
    socket, at PX4's GCS-link rates, while the API link keeps PX4's onboard rates."""
    stub, base, gcs_port = two
    gcs = await open_gcs(gcs_port)
    api = await open_gcs(base)
    await until(lambda: {m._src[0] for m in gcs.messages} == {1, 2}, timeout=5)
    (mark, api_mark), elapsed = await sim_window(stub, [gcs, api], WINDOW)
    seen = rates(gcs.messages[mark:], elapsed)
    for sysid in (1, 2):
        for name, hz in PX4_GCS_LINK_HZ.items():
            assert near(seen.get((sysid, name), 0.0), hz, elapsed), (sysid, name, seen)
        for name in PX4_GCS_LINK_ABSENT:
            assert (sysid, name) not in seen, (sysid, name)
        sources = {m._addr[1] for m in gcs.messages if m._src[0] == sysid}
        assert sources == {stub.gcs_local_ports[sysid - 1]}  # one socket per vehicle
    assert set(stub.gcs_local_ports).isdisjoint(stub.local_ports)
    on_api = rates(api.messages[api_mark:], elapsed)
    assert near(on_api[(1, "LOCAL_POSITION_NED")], 30.0, elapsed)  # PX4's onboard rate
    assert near(on_api[(1, "TIMESYNC")], 10.0, elapsed)
    assert {m._src[0] for m in api.messages} == {1}  # base + 0 is vehicle 1's alone
    for g in (gcs, api):
        g.close()


async def test_each_link_latches_its_own_partner_and_numbers_its_own_frames(
    two: tuple[Stub, int, int],
) -> None:
    """A ground station that speaks first (from anywhere) becomes the partner of vehicle
    1's GCS link only: vehicle 1's GCS telemetry follows it, vehicle 2's and vehicle 1's
    API link stay where they were. Each link's sequence numbers run on without gaps."""
    stub, base, gcs_port = two
    shared = await open_gcs(gcs_port)
    api = await open_gcs(base)
    loop = asyncio.get_running_loop()
    _, roaming = await loop.create_datagram_endpoint(Gcs, local_addr=("127.0.0.1", 0))
    roaming.send_to(
        mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), ("127.0.0.1", stub.gcs_local_ports[0])
    )
    await roaming.wait_type("HEARTBEAT")
    assert {m._src[0] for m in roaming.messages} == {1}
    mark = shared.mark()
    (roam_mark, api_mark), _ = await sim_window(stub, [roaming, api], 2.0)
    assert {m._src[0] for m in shared.messages[mark:]} == {2}  # vehicle 1 left this port
    assert any(m._src[0] == 1 for m in api.messages[api_mark:])  # its API link did not move
    for listener, since in ((roaming, roam_mark), (api, api_mark)):
        seqs = [m._seq for m in listener.messages[since:] if m._src[0] == 1]
        assert len(seqs) > 20
        assert all((b - a) % 256 == 1 for a, b in pairwise(seqs)), seqs
    for g in (shared, api, roaming):
        g.close()


async def test_commands_and_parameters_work_on_the_gcs_link(link_ports: tuple[int, int]) -> None:
    """On the GCS link, as on the API link: a parameter read is answered there (only), a
    COMMAND_ACK goes out on both links (PX4 SITL sends it on every instance), the vehicle
    arms and takes off, and SET_MESSAGE_INTERVAL changes that link's stream alone."""
    base, gcs_port = link_ports
    cfg = StubConfig(vehicles=1, base_port=base, gcs_port=gcs_port, speed=2.0, tick=0.005)
    async with Stub(cfg) as stub:
        gcs = await open_gcs(gcs_port)
        api = await open_gcs(base)
        gcs.start_heartbeats()
        api_mark = api.mark()
        gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1))
        value = await gcs.wait_type("PARAM_VALUE")
        assert value.param_id == "MIS_TAKEOFF_ALT" and value.param_value == pytest.approx(2.5)
        assert (await gcs.command(ARM, 1)).result == ACCEPTED
        ack = await api.wait_for(lambda m: m.get_type() == "COMMAND_ACK", since=api_mark)
        assert (ack.command, ack.result) == (ARM, ACCEPTED)
        assert (ack.target_system, ack.target_component) == (GCS_SYSID, GCS_COMPID)
        assert not any(m.get_type() == "PARAM_VALUE" for m in api.messages[api_mark:])
        assert (await gcs.command(TAKEOFF, 0, 0, 0, 0, 0, 0, NAN)).result == ACCEPTED
        await until(lambda: stub.vehicles[0].in_air and stub.vehicles[0].mode == Mode.LOITER)
        lpn = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
        interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        assert (await gcs.command(interval, lpn, 200_000)).result == ACCEPTED  # 5 Hz
        (mark, api_mark), elapsed = await sim_window(stub, [gcs, api], WINDOW)
        assert near(rates(gcs.messages[mark:], elapsed)[(1, "LOCAL_POSITION_NED")], 5.0, elapsed)
        assert near(rates(api.messages[api_mark:], elapsed)[(1, "LOCAL_POSITION_NED")], 30, elapsed)
        for g in (gcs, api):
            g.close()


async def test_no_gcs_link_when_switched_off(link_ports: tuple[int, int]) -> None:
    """``gcs_port=None`` (in-process, the default; ``--no-gcs-link``): the API link only,
    nothing to the GCS port."""
    base, gcs_port = link_ports
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", gcs_port))
    sink.setblocking(False)
    try:
        async with Stub(StubConfig(vehicles=2, base_port=base, gcs_port=None)) as stub:
            api = await open_gcs(base)
            t0 = stub.sim_time
            await until(lambda: stub.sim_time - t0 >= 2.0, timeout=5)
            with pytest.raises(BlockingIOError):
                sink.recv(65536)
            assert (
                stub.gcs_local_ports == [] and stub.truth()["vehicles"][0]["gcs_local_port"] is None
            )
            api.close()
    finally:
        sink.close()


def test_the_cli_defaults_to_px4s_gcs_port_and_can_move_or_drop_it() -> None:
    parse = _parser().parse_args
    assert config_from_args(parse(["--vehicles", "2"])).gcs_port == GCS_PORT == 14550
    assert config_from_args(parse(["--vehicles", "2", "--gcs-port", "14555"])).gcs_port == 14555
    assert config_from_args(parse(["--vehicles", "2", "--no-gcs-link"])).gcs_port is None
    moved = config_from_args(parse(["--vehicles", "2", "--gcs-bind-base-port", "18570"]))
    assert moved.gcs_bind_base_port == 18570
    with pytest.raises(SystemExit, match="--gcs-port must be a UDP port"):
        config_from_args(parse(["--vehicles", "2", "--gcs-port", "0"]))
