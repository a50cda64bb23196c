"""Fault injection (kill, battery, loss, latency) and hostile input."""

from __future__ import annotations

import asyncio
import random
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_stub import FaultPlan, Stub, StubConfig
from sitl_stub.modes import Mode
from sitl_stub.wire import x25crc
from swarm_ctl.clock import sleep_after_poll
from tests.stub.conftest import ACCEPTED, ARM, Gcs, open_gcs, take_off, until


async def test_kill_silences_vehicle_at_sim_time(base_port: int) -> None:
    plan = FaultPlan(kills=[(2, 3.0)])
    async with Stub(StubConfig(vehicles=2, base_port=base_port, speed=4.0, faults=plan)) as stub:
        g1, g2 = await open_gcs(base_port), await open_gcs(base_port + 1)
        await until(lambda: stub.sim_time > 3.2)
        since2, since1 = g2.mark(), g1.mark()
        await g1.wait_type("HEARTBEAT", since=since1)
        await g1.wait_type("HEARTBEAT", since=g1.mark())
        assert len(g2.messages) == since2  # vehicle 2 is silent
        assert stub.truth()["vehicles"][1]["killed"]
        g2.heartbeat()
        g2.send(mavlink.MAVLink_command_long_message(2, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))
        await g1.wait_type("HEARTBEAT", since=g1.mark())
        assert not stub.vehicles[1].armed and len(g2.messages) == since2
        g1.close()
        g2.close()


async def test_killed_vehicle_runs_its_failsafes(base_port: int) -> None:
    async with Stub(StubConfig(vehicles=1, base_port=base_port, speed=10.0)) as stub:
        gcs = await open_gcs(base_port)
        gcs.start_heartbeats()
        await take_off(stub, gcs)
        stub.kill(1)
        # No GCS heartbeats reach it any more: COM_DL_LOSS_T then NAV_DLL_ACT = 2 (RTL).
        await until(lambda: stub.vehicles[0].mode == Mode.RTL, timeout=10)
        gcs.close()


async def test_battery_fail_from_plan(base_port: int) -> None:
    plan = FaultPlan(battery_fails=[(1, 1.0)])
    async with Stub(StubConfig(vehicles=1, base_port=base_port, speed=4.0, faults=plan)) as stub:
        gcs = await open_gcs(base_port)
        gcs.heartbeat()
        await until(lambda: stub.vehicles[0].battery_failed)
        assert (await gcs.command(ARM, 1)).result == 1
        gcs.close()


async def test_a_battery_charged_part_way_at_boot(base_port: int) -> None:
    """--battery-charge 2=0.3: vehicle 2 reports 30 % from the start, warns of nothing
    (PX4's lowest level, BAT_LOW_THR, is 15 %) and still arms; vehicle 1 is full."""
    plan = FaultPlan(charges=[(2, 0.3)])
    async with Stub(StubConfig(vehicles=2, base_port=base_port, speed=4.0, faults=plan)):
        g1, g2 = await open_gcs(base_port), await open_gcs(base_port + 1)
        s1, s2 = await g1.wait_type("SYS_STATUS"), await g2.wait_type("SYS_STATUS")
        assert (s1.battery_remaining, s2.battery_remaining) == (100, 30)
        g2.heartbeat()
        ack = await g2.command(ARM, 1, target=(2, 1))
        assert ack.result == ACCEPTED
        texts = [m.text for m in g2.messages if m.get_type() == "STATUSTEXT"]
        assert not [t for t in texts if "batter" in t.lower()], texts  # no low-battery warning
        g1.close()
        g2.close()


def test_a_charge_outside_0_1_is_refused() -> None:
    with pytest.raises(ValueError, match="battery charge of 2 must be in"):
        FaultPlan(charges=[(2, 1.5)])


async def test_full_loss_means_silence(base_port: int) -> None:
    async with Stub(StubConfig(vehicles=1, base_port=base_port, speed=4.0)) as stub:
        gcs = await open_gcs(base_port)
        stub.set_drop(1.0)
        await asyncio.sleep(0.05)  # let datagrams already in flight land
        since = gcs.mark()
        start = stub.sim_time
        await until(lambda: stub.sim_time - start > 2.0)
        assert len(gcs.messages) == since
        stub.set_drop(0.0)
        await gcs.wait_type("HEARTBEAT", since=gcs.mark())
        gcs.close()


async def test_partial_loss_is_seeded_and_roughly_right(base_port: int) -> None:
    plan = FaultPlan(drop=0.3)
    cfg = StubConfig(vehicles=1, base_port=base_port, speed=2.0, faults=plan, seed=11)
    async with Stub(cfg) as stub:
        gcs = await open_gcs(base_port)
        start = stub.sim_time
        await until(lambda: stub.sim_time - start > 2.0)
        t = stub.truth()["datagrams"]
        lost = t["dropped_by_fault"] / (t["dropped_by_fault"] + t["out"])
        assert lost == pytest.approx(0.3, abs=0.07)
        gcs.close()


async def test_latency_delays_replies(base_port: int) -> None:
    plan = FaultPlan(latency=0.15)
    async with Stub(StubConfig(vehicles=1, base_port=base_port, faults=plan)):
        gcs = await open_gcs(base_port)
        t0 = time.monotonic()
        ack = await gcs.command(31000)
        assert ack.result == 3
        assert time.monotonic() - t0 >= 0.3  # 0.15 s each way
        gcs.close()


def _frame(msgid: int, crc_extra: int, payload: bytes, sysid: int = 255) -> bytes:
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, sysid, 190, msgid, 0)
    crc = x25crc(bytes((crc_extra,)), x25crc(header[1:] + payload))
    return header + payload + crc.to_bytes(2, "little")


async def test_hostile_datagrams_never_crash(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    stub, gcs = stub_and_gcs
    rng = random.Random(5)
    good = mavlink.MAVLink_command_long_message(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0)
    raw = good.pack(gcs.mav)
    cl = mavlink.MAVLink_command_long_message
    for _ in range(300):
        gcs.send_raw(rng.randbytes(rng.randrange(0, 300)))
        gcs.send_raw(raw[: rng.randrange(1, len(raw))])  # truncated
        gcs.send_raw(b"\xfd" * rng.randrange(1, 40))
        # Valid CRC, hostile content: random payload of every handled message type.
        for msgid, cls in (
            (76, cl),
            (84, mavlink.MAVLink_set_position_target_local_ned_message),
            (23, mavlink.MAVLink_param_set_message),
            (20, mavlink.MAVLink_param_request_read_message),
            (11, mavlink.MAVLink_set_mode_message),
        ):
            payload = rng.randbytes(rng.randrange(1, cls.unpacker.size + 1))
            gcs.send_raw(_frame(msgid, cls.crc_extra, payload))
        await asyncio.sleep(0.002)  # pace the flood so the socket buffer does not overflow
    # NaN / inf everywhere in a well-formed command
    for cmd in (400, 176, 22, 21, 20, 511, 512):
        inf = float("inf")
        gcs.send(cl(1, 1, cmd, 0, float("nan"), inf, -inf, float("nan"), inf, 0, float("nan")))
    assert (await gcs.command(31000)).result == 3  # still answering
    assert stub.truth()["datagrams"]["handler_errors"] == 0, stub.last_error
    assert (await gcs.command(ARM, 1)).result in (ACCEPTED, 1)


async def test_a_stall_backlog_is_read_in_one_poll(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    """PX4's receiver reads all it is sent; so does the stub after its loop stalled.

    The heartbeats are sent with nothing awaited, so they wait in the vehicle's socket
    as they would behind a stall. One poll of the loop later the stub has read them all.
    """
    stub, gcs = stub_and_gcs
    before = stub.truth()["datagrams"]["in"]
    for _ in range(100):
        gcs.heartbeat()
    await sleep_after_poll(0.0)
    assert stub.truth()["datagrams"]["in"] - before >= 100


# -- faults checked at start, in vehicle time ------------------------------------------


@pytest.mark.parametrize(
    ("plan", "flag"),
    [
        (FaultPlan(kills=[(9, 10.0)]), "--kill=9@10"),
        (FaultPlan(battery_fails=[(6, 0.0)]), "--battery-fail=6@0"),
        (FaultPlan(ack_drops=[(7, None, 1.0)]), "--drop-ack=7@1"),
    ],
)
def test_a_fault_for_a_vehicle_the_stub_lacks_is_refused_at_start(
    plan: FaultPlan, flag: str
) -> None:
    """Not a KeyError mid-flight: the stub does not start."""
    with pytest.raises(ValueError, match=f"{flag}: no vehicle has system id") as info:
        Stub(StubConfig(vehicles=5, faults=plan))
    assert "the stub's are 1..5" in str(info.value)


def test_fault_arguments_parse_or_say_why() -> None:
    from sitl_stub.faults import parse_ack_drop, parse_at

    assert parse_ack_drop("3@12.5") == (3, None, 12.5)
    assert parse_ack_drop("3:COMPONENT_ARM_DISARM@0") == (3, ARM, 0.0)
    assert parse_ack_drop("2:MAV_CMD_DO_SET_MODE@1") == (2, mavlink.MAV_CMD_DO_SET_MODE, 1.0)
    assert parse_ack_drop("2:400@1") == (2, 400, 1.0)
    for bad, words in [
        ("3", "SYSID[:COMMAND]@SECONDS"),
        ("x:400@1", "SYSID[:COMMAND]@SECONDS"),
        ("3:FLY@1", "'FLY' is not a MAV_CMD"),
        ("3@-1", "seconds >= 0"),
        ("3@nan", "seconds >= 0"),
    ]:
        with pytest.raises(ValueError, match=words.replace("[", r"\[").replace("]", r"\]")):
            parse_ack_drop(bad)
    with pytest.raises(ValueError, match="seconds >= 0"):
        parse_at("2@inf")


async def test_drop_ack_carries_the_command_out_and_loses_its_ack(base_port: int) -> None:
    """The half-done command of a lossy link: the vehicle arms, the ground station never
    hears that it did. Other commands are still acknowledged."""
    plan = FaultPlan(ack_drops=[(1, ARM, 0.0)])
    async with Stub(StubConfig(vehicles=1, base_port=base_port, speed=2.0, faults=plan)) as stub:
        gcs = await open_gcs(base_port)
        gcs.heartbeat()
        assert (await gcs.command(31000)).result == 3  # unknown command: still answered
        with pytest.raises(AssertionError, match="timed out"):
            await gcs.command(ARM, 1, timeout=1.0)
        assert stub.vehicles[0].armed  # carried out all the same
        assert stub.truth()["datagrams"]["acks_dropped_by_fault"] == 1
        gcs.close()


async def test_latency_is_vehicle_time(base_port: int) -> None:
    """--latency, like --kill's time, is in simulated seconds: at 4x the same latency
    is a quarter of the wall time."""
    plan = FaultPlan(latency=0.4)
    async with Stub(StubConfig(vehicles=1, base_port=base_port, speed=4.0, faults=plan)) as stub:
        gcs = await open_gcs(base_port)
        sim0, wall0 = stub.sim_time, time.monotonic()
        assert (await gcs.command(31000)).result == 3
        sim, wall = stub.sim_time - sim0, time.monotonic() - wall0
        assert sim >= 0.8  # 0.4 s of vehicle time each way
        assert wall < 0.6  # 0.2 s wall; wall-second latency would have been 0.8 s
        gcs.close()
