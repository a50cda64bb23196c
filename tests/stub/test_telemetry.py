"""Telemetry content, rates, SET_MESSAGE_INTERVAL / REQUEST_MESSAGE, parameters, frames."""

from __future__ import annotations

import math
import socket
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_stub import Stub, StubConfig
from sitl_stub.geo import GeoPoint
from sitl_stub.mission_file import MissionInfo, StartSpec
from tests.stub.conftest import Gcs, open_gcs, until

LPN = 32


def stream_period(gcs: Gcs, kind: str, since: int) -> float:
    """Median simulated period of a stream, from its time_boot_ms stamps.

    The median, not the mean: the stub runs on the wall clock, and on a loaded machine
    one late tick makes a stream skip a beat (PX4 never bursts to catch up either),
    which would bias a mean without saying anything about the configured rate."""
    stamps = np.array([m.time_boot_ms for m in gcs.messages[since:] if m.get_type() == kind])
    assert len(stamps) >= 3, stamps
    return float(np.median(np.diff(stamps))) / 1000.0


async def test_default_onboard_rates(base_port: int) -> None:
    async with Stub(StubConfig(vehicles=1, base_port=base_port, speed=1.0)) as stub:
        gcs = await open_gcs(base_port)
        since = gcs.mark()
        start = stub.sim_time
        await until(lambda: stub.sim_time - start > 2.1)
        got = [m.get_type() for m in gcs.messages[since:]]
        # PX4's onboard profile: 100 Hz streams run at the 100 Hz tick, lower rates exact
        assert got.count("ATTITUDE") >= 150
        assert 58 <= got.count("LOCAL_POSITION_NED") <= 68
        assert 80 <= got.count("ATTITUDE_QUATERNION") <= 110
        assert 80 <= got.count("GLOBAL_POSITION_INT") <= 110
        # PX4 sends GPS_GLOBAL_ORIGIN when it changes (and to a new partner: here, once)
        assert got.count("GPS_GLOBAL_ORIGIN") <= 1
        assert 14 <= got.count("GPS_RAW_INT") <= 18  # every GPS update, 8 Hz on SIH
        assert 18 <= got.count("ALTITUDE") <= 22
        assert 9 <= got.count("SYS_STATUS") <= 11
        assert 1 <= got.count("HEARTBEAT") <= 3
        gcs.close()


async def test_set_message_interval(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    stub, gcs = stub_and_gcs
    ack = await gcs.command(511, LPN, 200_000)  # 5 Hz
    assert ack.result == 0
    since = gcs.mark()
    start = stub.sim_time
    await until(lambda: stub.sim_time - start > 2.0)
    assert stream_period(gcs, "LOCAL_POSITION_NED", since) == pytest.approx(0.2, abs=0.02)
    assert (await gcs.command(511, LPN, -1)).result == 0  # off
    since = gcs.mark()
    await gcs.wait_type("SYS_STATUS", since=since)
    await gcs.wait_type("SYS_STATUS", since=gcs.mark())
    assert not any(m.get_type() == "LOCAL_POSITION_NED" for m in gcs.messages[since + 5 :])
    assert (await gcs.command(511, 9999, 1000)).result == 4  # unknown message: FAILED
    assert (await gcs.command(511, 0, 100_000)).result == 4  # HEARTBEAT's rate is fixed


async def test_request_message(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    _, gcs = stub_and_gcs
    since = gcs.mark()
    assert (await gcs.command(512, 148)).result == 0
    ver = await gcs.wait_type("AUTOPILOT_VERSION", since=since)
    assert ver.capabilities & 16  # PARAM_ENCODE_BYTEWISE, as PX4
    assert (await gcs.command(512, 49)).result == 0
    await gcs.wait_type("GPS_GLOBAL_ORIGIN", since=since)
    assert (await gcs.command(512, 12345)).result == 2  # unknown message: DENIED


async def test_timesync_answered(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    _, gcs = stub_and_gcs
    since = gcs.mark()
    gcs.send(mavlink.MAVLink_timesync_message(0, 123456789))
    reply = await gcs.wait_for(
        lambda m: m.get_type() == "TIMESYNC" and m.ts1 == 123456789, since=since
    )
    assert reply.tc1 > 0


async def test_params_list_read_set(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    stub, gcs = stub_and_gcs
    since = gcs.mark()
    gcs.send(mavlink.MAVLink_param_request_list_message(1, 1))
    first = await gcs.wait_type("PARAM_VALUE", since=since)
    count = first.param_count
    await until(lambda: sum(m.get_type() == "PARAM_VALUE" for m in gcs.messages[since:]) >= count)
    names = {m.param_id for m in gcs.messages[since:] if m.get_type() == "PARAM_VALUE"}
    assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MIS_TAKEOFF_ALT", "MPC_XY_VEL_MAX"} <= names

    since = gcs.mark()
    gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1))
    pv = await gcs.wait_type("PARAM_VALUE", since=since)
    assert (pv.param_id, pv.param_value, pv.param_type) == ("MIS_TAKEOFF_ALT", 2.5, 9)

    # INT32 is bytewise-encoded, as PX4 does; a change is echoed twice (the reply, then
    # PX4's notice of a changed parameter), the same value again once
    four = struct.unpack("<f", struct.pack("<i", 4))[0]
    for echoes in (2, 1):
        since = gcs.mark()
        gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", four, 6))
        await gcs.wait_type("PARAM_VALUE", since=since)
        await gcs.wait_type("HEARTBEAT", since=gcs.mark())  # the rest of the answer is in
        values = [m for m in gcs.messages[since:] if m.get_type() == "PARAM_VALUE"]
        assert len(values) == echoes
        assert all(struct.unpack("<i", struct.pack("<f", v.param_value))[0] == 4 for v in values)
    assert stub.vehicles[0].params["COM_OBL_RC_ACT"] == 4

    # the wrong type, or an unknown name: ignored without a word, as PX4 does
    since = gcs.mark()
    gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", 2.0, 9))
    gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"NO_SUCH_PARAM", -1))
    gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, 9))
    await gcs.wait_type("HEARTBEAT", since=since)
    await gcs.wait_type("HEARTBEAT", since=gcs.mark())
    assert not any(m.get_type() in ("PARAM_VALUE", "STATUSTEXT") for m in gcs.messages[since:])
    assert stub.vehicles[0].params["COM_OBL_RC_ACT"] == 4


async def test_param_outside_its_range_is_kept(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    """PX4 stores what PARAM_SET sends, its documented range notwithstanding (the paper
    missions' MPC_ACC_HOR_MAX 50, range 2..15): the stub reads it back the same."""
    stub, gcs = stub_and_gcs
    since = gcs.mark()
    gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"MPC_ACC_HOR_MAX", 50.0, 9))
    pv = await gcs.wait_type("PARAM_VALUE", since=since)
    assert (pv.param_id, pv.param_value) == ("MPC_ACC_HOR_MAX", 50.0)
    assert stub.vehicles[0].params["MPC_ACC_HOR_MAX"] == 50.0


async def test_frames_are_consistent_across_vehicles(base_port: int) -> None:
    """Every vehicle's local origin is its own start; global/home let a GCS share a frame."""
    home = GeoPoint(47.397742, 8.545594, 488.0)
    starts = (StartSpec(3, 0.0, 0.0), StartSpec(8, 30.0, -20.0))  # x east, y north
    mission = MissionInfo(home=home, starts=starts)
    async with Stub(StubConfig(base_port=base_port, mission=mission, speed=2.0)):
        for i, start in enumerate(starts):
            gcs = await open_gcs(base_port + i)
            lpn = await gcs.wait_type("LOCAL_POSITION_NED")
            gpi = await gcs.wait_type("GLOBAL_POSITION_INT")
            assert lpn._src == (start.sysid, 1) and gpi._src == (start.sysid, 1)
            assert (lpn.x, lpn.y, lpn.z) == (0.0, 0.0, 0.0)
            since = gcs.mark()
            assert (await gcs.command(512, 242, target=(start.sysid, 1))).result == 0
            hp = await gcs.wait_type("HOME_POSITION", since=since)
            assert (hp.x, hp.y, hp.z) == (0.0, 0.0, 0.0)
            here = GeoPoint(gpi.lat * 1e-7, gpi.lon * 1e-7, gpi.alt * 1e-3)
            north, east, down = home.ned_to(here)
            assert east == pytest.approx(start.x, abs=0.02)
            assert north == pytest.approx(start.y, abs=0.02)
            assert down == pytest.approx(0.0, abs=0.01)
            assert hp.latitude == gpi.lat and hp.longitude == gpi.lon
            assert gpi.relative_alt == 0
            gcs.close()


def test_geo_round_trip() -> None:
    home = GeoPoint(47.397742, 8.545594, 488.0)
    p = home.offset(123.4, -56.7, 10.0)
    n, e, d = home.ned_to(p)
    assert (n, e, d) == pytest.approx((123.4, -56.7, -10.0), abs=1e-6)
    assert math.isclose(p.alt, 498.0)


def test_fast_builders_match_generic_ones() -> None:
    """The hot-path packers produce exactly what the by-name builders describe."""
    import numpy as np

    from sitl_stub import telemetry
    from sitl_stub.geo import PX4_DEFAULT_HOME
    from sitl_stub.vehicle import Vehicle, VehicleConfig

    v = Vehicle(VehicleConfig(7))
    enc = telemetry.Encoder([v], [PX4_DEFAULT_HOME.offset(10.0, -5.0)])
    rng = np.random.default_rng(0)
    snap = telemetry.Snapshot(
        12.345,
        [list(rng.normal(size=3) * 50)],
        [list(rng.normal(size=3))],
        [[0.1, 0.2, 0.3]],
        [2.5],
        [0.3],
        [0.05],
        [-0.07],
    )
    mav = mavlink.MAVLink(None)
    for msgid, fast in enc.fast.items():
        got = mav.decode(bytearray(enc.build(0, msgid, snap)))
        want = enc.builders[msgid](0, snap)
        for name, value in want.items():
            assert getattr(got, name) == pytest.approx(value, rel=1e-6, abs=1e-6), name
        assert got.get_srcSystem() == 7 and fast is not None


async def test_rates_are_simulated_time_rates(base_port: int) -> None:
    """At --speed 5 a 10 Hz stream is 10 Hz of simulated time (50 Hz wall); 100 Hz streams
    are capped at one per tick, so a 2 ms tick keeps them at 100 Hz of simulated time."""
    cfg = StubConfig(vehicles=1, base_port=base_port, speed=5.0, tick=0.002)
    async with Stub(cfg) as stub:
        gcs = await open_gcs(base_port)
        since = gcs.mark()
        start = stub.sim_time
        await until(lambda: stub.sim_time - start > 3.0)
        assert stream_period(gcs, "POSITION_TARGET_LOCAL_NED", since) == pytest.approx(
            0.1, rel=0.05
        )
        assert stream_period(gcs, "ATTITUDE", since) == pytest.approx(0.01, rel=0.25)
        gcs.close()


async def test_first_sender_is_latched_as_the_partner(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    """Like PX4 SITL, a vehicle sends to the first ground station it heard; a second
    sender on its port is read, but the telemetry keeps going to the first."""
    stub, gcs = stub_and_gcs
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as intruder:
        intruder.bind(("127.0.0.1", 0))
        intruder.setblocking(False)
        mav = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
        gcs.stop_heartbeats()  # so the count below can only grow by the intruder's datagram
        before = stub.truth()["datagrams"]["in"]
        hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
        intruder.sendto(hb.pack(mav), ("127.0.0.1", stub.local_ports[0]))
        await until(lambda: stub.truth()["datagrams"]["in"] > before)
        since = gcs.mark()
        await gcs.wait_type("HEARTBEAT", since=since)
        await gcs.wait_type("HEARTBEAT", since=gcs.mark())  # the partner is still served
        with pytest.raises(BlockingIOError):
            intruder.recvfrom(65535)
