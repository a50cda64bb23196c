"""Offboard loss, GCS loss and battery failsafes, with PX4's hold-then-act timing."""

from __future__ import annotations

import math

import pytest

from sitl_stub import Stub, StubConfig
from sitl_stub.modes import Mode
from tests.stub.conftest import (
    ACCEPTED,
    TEMP_REJECTED,
    VEL_MASK,
    Gcs,
    mode_of,
    open_gcs,
    set_mode,
    stream_until,
    take_off,
    until,
)


async def start_offboard(stub: Stub, gcs: Gcs) -> None:
    await take_off(stub, gcs)
    gcs.setpoint(VEL_MASK)
    assert await set_mode(gcs, Mode.OFFBOARD) == ACCEPTED
    start = stub.sim_time
    await stream_until(gcs, lambda: gcs.setpoint(VEL_MASK), lambda: stub.sim_time - start > 1.0)


async def test_offboard_loss_returns_then_resumes(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    """COM_OBL_RC_ACT = 0 (position mode) needs RC; without it PX4's fallback chain
    (position, altitude, stabilized, then "cannot run") ends in Return, at once."""
    stub, gcs = stub_and_gcs
    await start_offboard(stub, gcs)
    t_last = stub.vehicles[0].last_setpoint
    hover = 488.0 - stub.fleet.pos[0, 2]  # AMSL: the stub's home is at 488 m
    since = gcs.mark()
    hb = await gcs.heartbeat_from_vehicle(lambda m: mode_of(m) == Mode.RTL)
    assert hb.system_status == 5  # CRITICAL while in failsafe
    log = stub.vehicles[0].log
    lost_at = next(e.t for e in log if e.event.startswith("failsafe offboard"))
    assert 1.0 <= lost_at - t_last <= 1.2  # COM_OF_LOSS_T = 1 s
    texts = [m.text for m in gcs.messages[since:] if m.get_type() == "STATUSTEXT"]
    assert texts[0] == "Failsafe activated"
    # next to home, the return altitude is the current one (RTL_CONE_ANG): no climb
    above = float(texts[1].split("(")[1].split(" m")[0])
    assert texts[1].startswith("RTL: start return at ")
    assert above == pytest.approx(math.ceil(hover - 488.0), abs=1.0)  # PX4 rounds up
    # The stream comes back: PX4 returns to the intended mode (offboard).
    since = gcs.mark()

    def offboard_reported() -> bool:
        return any(
            m.get_type() == "HEARTBEAT" and mode_of(m) == Mode.OFFBOARD
            for m in gcs.messages[since:]
        )

    await stream_until(gcs, lambda: gcs.setpoint(VEL_MASK), offboard_reported, timeout=5)
    assert stub.vehicles[0].failsafe is None


async def test_offboard_loss_lands_at_once(base_port: int) -> None:
    """COM_OBL_RC_ACT = 4 lands as soon as COM_OF_LOSS_T has passed, with no Hold first:
    offboard loss is PX4's mode fallback, which a pilot may always take over, so
    COM_FAIL_ACT_T's hold (failsafe framework, UserTakeoverAllowed::Auto only) does not
    apply to it."""
    cfg = StubConfig(vehicles=1, base_port=base_port, speed=8.0, params={"COM_OBL_RC_ACT": 4})
    async with Stub(cfg) as stub:
        gcs = await open_gcs(base_port)
        gcs.start_heartbeats()
        await start_offboard(stub, gcs)
        t_last = stub.vehicles[0].last_setpoint
        await gcs.heartbeat_from_vehicle(lambda m: mode_of(m) == Mode.LAND, timeout=5)
        log = stub.vehicles[0].log
        land_at = next(e.t for e in log if e.event == Mode.LAND.label and e.t > t_last)
        assert 1.0 <= land_at - t_last <= 1.2  # COM_OF_LOSS_T = 1 s, then Land
        # no Hold, however short (1 Hz heartbeats could miss one): the mode log has it all
        assert not any(e.event == Mode.LOITER.label and t_last <= e.t <= land_at for e in log)
        await until(lambda: not stub.vehicles[0].armed, timeout=10)
        gcs.close()


async def test_gcs_loss_triggers_rtl(base_port: int) -> None:
    params = {"RTL_RETURN_ALT": 5.0, "COM_FAIL_ACT_T": 1.0}
    async with Stub(StubConfig(vehicles=1, base_port=base_port, speed=10.0, params=params)) as stub:
        gcs = await open_gcs(base_port)
        gcs.start_heartbeats()
        await take_off(stub, gcs)
        gcs.stop_heartbeats()
        await until(lambda: stub.vehicles[0].mode == Mode.RTL, timeout=5)
        assert any(e.event == "failsafe gcs" for e in stub.vehicles[0].log)
        await until(lambda: not stub.vehicles[0].armed, timeout=10)
        gcs.close()


async def test_battery_failure_refuses_arming_and_lands(base_port: int) -> None:
    cfg = StubConfig(vehicles=1, base_port=base_port, speed=4.0, params={"COM_LOW_BAT_ACT": 2})
    async with Stub(cfg) as stub:
        gcs = await open_gcs(base_port)
        gcs.start_heartbeats()
        await take_off(stub, gcs)
        stub.fail_battery(1)
        failed_at = stub.sim_time
        # A battery failsafe may be taken over by a pilot: Hold for COM_FAIL_ACT_T first.
        await gcs.heartbeat_from_vehicle(lambda m: mode_of(m) == Mode.LOITER)
        await gcs.heartbeat_from_vehicle(lambda m: mode_of(m) == Mode.LAND, timeout=10)
        assert 4.5 <= stub.sim_time - failed_at <= 6.5  # COM_FAIL_ACT_T = 5 s
        status = await gcs.wait_type("SYS_STATUS", since=gcs.mark())
        assert not status.onboard_control_sensors_health & 0x2000000  # battery unhealthy
        assert not status.onboard_control_sensors_health & 0x10000000  # not armable
        bat = await gcs.wait_type("BATTERY_STATUS", since=gcs.mark(), timeout=10)
        assert bat.fault_bitmask and bat.battery_remaining == 0
        await until(lambda: not stub.vehicles[0].armed, timeout=15)
        assert (await gcs.command(400, 1)).result == TEMP_REJECTED
        gcs.close()


async def test_battery_failure_warns_only_with_action_0(base_port: int) -> None:
    cfg = StubConfig(vehicles=1, base_port=base_port, speed=4.0, params={"COM_LOW_BAT_ACT": 0})
    async with Stub(cfg) as stub:
        gcs = await open_gcs(base_port)
        gcs.start_heartbeats()
        await take_off(stub, gcs)
        since = gcs.mark()
        stub.fail_battery(1)
        await gcs.wait_for(
            lambda m: m.get_type() == "STATUSTEXT" and "attery" in m.text, since=since
        )
        start = stub.sim_time
        await until(lambda: stub.sim_time - start > 6.0)  # longer than COM_FAIL_ACT_T
        assert stub.vehicles[0].mode == Mode.LOITER  # COM_LOW_BAT_ACT = 0: warning only
        gcs.close()
