"""Commands and refusals over real UDP with raw pymavlink, as PX4 answers them."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_stub import Stub, StubConfig
from sitl_stub.modes import Mode
from tests.stub.conftest import (
    ACCEPTED,
    ARM,
    HOME,
    LAND,
    RTL,
    TAKEOFF,
    TEMP_REJECTED,
    UNSUPPORTED,
    VEL_MASK,
    Gcs,
    mode_of,
    open_gcs,
    set_mode,
    set_mode_acks,
    stream_until,
    take_off,
    until,
)


async def test_heartbeat_encoding(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    _stub, gcs = stub_and_gcs
    hb = await gcs.heartbeat_from_vehicle(lambda m: m.system_status == 3)  # STANDBY: armable
    assert hb._src == (1, 1)
    assert (hb.type, hb.autopilot) == (2, 12)
    assert hb.custom_mode == 50593792  # AUTO.LOITER
    assert hb.base_mode == 1 | 4 | 8 | 16  # custom, AUTO|GUIDED|STABILIZE in AUTO modes
    assert (await gcs.command(ARM, 1)).result == ACCEPTED
    hb = await gcs.heartbeat_from_vehicle(lambda m: m.base_mode & 128)
    assert hb.system_status == 4  # ACTIVE


async def test_heartbeat_base_mode_follows_the_control_flags(
    stub_and_gcs: tuple[Stub, Gcs],
) -> None:
    """PX4's base_mode comes from the mode's control flags: manual modes hold the
    attitude (STABILIZE) but are not GUIDED, ACRO holds rates only, OFFBOARD holds the
    attitude once a setpoint has arrived; a disarmed vehicle that cannot arm in its mode
    reports UNINIT."""
    stub, gcs = stub_and_gcs
    expected = {Mode.POSCTL: 81, Mode.ALTCTL: 81, Mode.STABILIZED: 81, Mode.ACRO: 65}
    for mode, base in expected.items():
        assert await set_mode(gcs, mode) == ACCEPTED  # disarmed: any mode (no RC here)
        hb = await gcs.heartbeat_from_vehicle(lambda m, mode=mode: mode_of(m) == mode)
        assert (hb.base_mode, hb.system_status) == (base, 0)  # UNINIT: no RC to arm with
    assert await set_mode(gcs, Mode.OFFBOARD) == ACCEPTED
    hb = await gcs.heartbeat_from_vehicle(lambda m: mode_of(m) == Mode.OFFBOARD)
    assert hb.base_mode == 1
    since = gcs.mark()

    def armable_offboard() -> bool:  # attitude control, and armable while setpoints come
        return any(
            m.get_type() == "HEARTBEAT" and (m.base_mode, m.system_status) == (17, 3)
            for m in gcs.messages[since:]
        )

    await stream_until(gcs, lambda: gcs.setpoint(VEL_MASK), armable_offboard)
    assert stub.vehicles[0].mode == Mode.OFFBOARD


async def test_arm_refused_without_gcs_heartbeat(base_port: int) -> None:
    async with Stub(StubConfig(vehicles=1, base_port=base_port, speed=4.0)):
        gcs = await open_gcs(base_port)
        since = gcs.mark()
        ack = await gcs.command(ARM, 1)
        assert ack.result == TEMP_REJECTED
        text = await gcs.wait_type("STATUSTEXT", since=since)
        assert text.text == "Arming denied: Resolve system health failures first"[:50]
        gcs.heartbeat()
        assert (await gcs.command(ARM, 1)).result == ACCEPTED
        gcs.close()


async def test_no_gcs_heartbeat_needed_when_nav_dll_act_is_zero(base_port: int) -> None:
    cfg = StubConfig(vehicles=1, base_port=base_port, speed=4.0, params={"NAV_DLL_ACT": 0})
    async with Stub(cfg):
        gcs = await open_gcs(base_port)
        assert (await gcs.command(ARM, 1)).result == ACCEPTED
        gcs.close()


async def test_disarm_refused_in_air_unless_forced(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    stub, gcs = stub_and_gcs
    await take_off(stub, gcs)
    since = gcs.mark()
    assert (await gcs.command(ARM, 0)).result == TEMP_REJECTED
    assert "not landed" in (await gcs.wait_type("STATUSTEXT", since=since)).text
    assert stub.vehicles[0].armed
    assert (await gcs.command(ARM, 0, 21196)).result == ACCEPTED
    await until(lambda: stub.fleet.pos[0, 2] == 0.0)  # falls to the ground, not through it


async def test_forced_arm_from_mavlink_still_runs_the_checks(
    stub_and_gcs: tuple[Stub, Gcs],
) -> None:
    """PX4 arms a MAVLink command with the checks even when param2 says force
    (``arm(reason, cmd.from_external || !forced)``): no arming in AUTO.LAND."""
    stub, gcs = stub_and_gcs
    assert await set_mode(gcs, Mode.LAND) == ACCEPTED
    assert (await gcs.command(ARM, 1, 21196)).result == TEMP_REJECTED
    assert not stub.vehicles[0].armed


async def test_arm_refused_in_land_and_rtl(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    _stub, gcs = stub_and_gcs
    for mode in (Mode.LAND, Mode.RTL):
        assert await set_mode(gcs, mode) == ACCEPTED
        assert (await gcs.command(ARM, 1)).result == TEMP_REJECTED
    assert await set_mode(gcs, Mode.LOITER) == ACCEPTED
    assert (await gcs.command(ARM, 1)).result == ACCEPTED


async def test_offboard_arming_needs_a_setpoint_stream(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    _stub, gcs = stub_and_gcs
    assert await set_mode(gcs, Mode.OFFBOARD) == ACCEPTED  # disarmed: switch accepted
    await gcs.heartbeat_from_vehicle(lambda m: mode_of(m) == Mode.OFFBOARD)
    assert (await gcs.command(ARM, 1)).result == TEMP_REJECTED
    gcs.setpoint(VEL_MASK, vel=(0.0, 0.0, -1.0))  # one valid setpoint is proof of life
    assert (await gcs.command(ARM, 1)).result == ACCEPTED


async def test_offboard_switch_in_air_needs_signal(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    stub, gcs = stub_and_gcs
    await take_off(stub, gcs)
    since = gcs.mark()
    assert await set_mode(gcs, Mode.OFFBOARD) == TEMP_REJECTED
    text = await gcs.wait_type("STATUSTEXT", since=since)
    assert text.text == "Switching to Offboard is currently not available"
    # A setpoint for another vehicle, or in an unsupported frame, is no proof of life.
    gcs.setpoint(VEL_MASK, target=(2, 1))
    gcs.setpoint(VEL_MASK, target=(1, 2))
    gcs.setpoint(VEL_MASK, frame=7)
    assert await set_mode(gcs, Mode.OFFBOARD) == TEMP_REJECTED
    assert stub.vehicles[0].setpoints_dropped == 3
    gcs.setpoint(VEL_MASK, target=(0, 0))
    assert await set_mode(gcs, Mode.OFFBOARD) == ACCEPTED


async def test_unknown_command_and_wrong_target(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    stub, gcs = stub_and_gcs
    ack = await gcs.command(31000)
    assert ack.result == UNSUPPORTED
    assert (ack.target_system, ack.target_component) == (255, 190)  # addressed to the sender
    # another system or component: no answer at all (PX4 does not reject it)
    for target in ((7, 1), (1, 42)):
        with pytest.raises(AssertionError, match="timed out"):
            await gcs.command(ARM, 1, target=target, timeout=1.0)
    assert not stub.vehicles[0].armed
    assert (await gcs.command(520, 1, target=(0, 7))).result == ACCEPTED
    # a broadcast (system 0, component 0) is for everyone, this vehicle too
    assert (await gcs.command(ARM, 1, target=(0, 0))).result == ACCEPTED
    assert stub.vehicles[0].armed


async def test_unsupported_mode_rejected(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    """Unknown modes are refused after PX4's first ACCEPTED, with PX4's texts."""
    stub, gcs = stub_and_gcs
    for (base, main, sub), text in (
        ((1, 99, 0), "Unsupported main mode"),
        ((1, 4, 1), "Unsupported auto mode"),  # AUTO.READY
        ((0, 4, 3), "Unsupported base mode"),  # no CUSTOM_MODE_ENABLED, no base flags
    ):
        since = gcs.mark()
        assert await set_mode_acks(gcs, main, sub, base) == [ACCEPTED, TEMP_REJECTED]
        assert (await gcs.wait_type("STATUSTEXT", since=since)).text == text
    assert stub.vehicles[0].mode == Mode.LOITER


async def test_modes_that_cannot_run_are_refused_only_in_the_air(
    stub_and_gcs: tuple[Stub, Gcs],
) -> None:
    """While disarmed every mode is accepted (PX4: "Always allow mode change while
    disarmed"); arming is then refused. In the air POSCTL needs RC."""
    stub, gcs = stub_and_gcs
    assert await set_mode(gcs, Mode.MISSION) == ACCEPTED
    assert await set_mode(gcs, Mode.POSCTL) == ACCEPTED
    assert (await gcs.command(ARM, 1)).result == TEMP_REJECTED
    assert await set_mode(gcs, Mode.LOITER) == ACCEPTED
    await take_off(stub, gcs)
    assert await set_mode(gcs, Mode.POSCTL) == TEMP_REJECTED
    gcs.send(mavlink.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
    assert await set_mode(gcs, Mode.POSCTL) == ACCEPTED
    assert stub.vehicles[0].mode == Mode.POSCTL


async def test_takeoff_climbs_to_mis_takeoff_alt_then_loiters(
    stub_and_gcs: tuple[Stub, Gcs],
) -> None:
    stub, gcs = stub_and_gcs
    await take_off(stub, gcs)
    await until(lambda: abs(stub.fleet.pos[0, 2] + 2.5) < 0.05)
    log = [e.event for e in stub.vehicles[0].log]
    assert log[-3:] == ["armed", "AUTO.TAKEOFF", "AUTO.LOITER"]
    ext = await gcs.wait_for(lambda m: m.get_type() == "EXTENDED_SYS_STATE", since=gcs.mark())
    assert ext.landed_state == 2  # IN_AIR


async def test_land_disarms_after_touchdown(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    stub, gcs = stub_and_gcs
    await take_off(stub, gcs)
    assert (await gcs.command(LAND)).result == ACCEPTED
    await gcs.wait_for(lambda m: m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == 4)
    hb = await gcs.heartbeat_from_vehicle(lambda m: not m.base_mode & 128, timeout=15)
    assert stub.fleet.pos[0, 2] == 0.0
    # disarmed, PX4 goes back to the last mode the user chose that allows arming
    assert mode_of(hb) == Mode.LOITER
    events = [e.event for e in stub.vehicles[0].log]
    assert events[-2:] == ["disarmed (landing)", "AUTO.LOITER"]


async def test_rtl_returns_to_home_and_lands(base_port: int) -> None:
    params = {"RTL_RETURN_ALT": 8.0, "RTL_DESCEND_ALT": 4.0}
    async with Stub(StubConfig(vehicles=1, base_port=base_port, speed=8.0, params=params)) as stub:
        gcs = await open_gcs(base_port)
        gcs.start_heartbeats()
        await take_off(stub, gcs)
        gcs.setpoint(VEL_MASK, vel=(5.0, 0.0, 0.0))
        assert await set_mode(gcs, Mode.OFFBOARD) == ACCEPTED
        await stream_until(
            gcs,
            lambda: gcs.setpoint(VEL_MASK, vel=(5.0, 0.0, 0.0)),
            lambda: stub.fleet.pos[0, 0] > 20,
        )
        assert (await gcs.command(RTL)).result == ACCEPTED
        await until(lambda: stub.fleet.pos[0, 2] < -7.5, timeout=15)
        await until(lambda: not stub.vehicles[0].armed, timeout=30)
        assert abs(stub.fleet.pos[0, 0]) < 1.5 and abs(stub.fleet.pos[0, 1]) < 1.5
        gcs.close()


async def test_auto_disarm_after_arming_without_takeoff(base_port: int) -> None:
    async with Stub(StubConfig(vehicles=1, base_port=base_port, speed=10.0)) as stub:
        gcs = await open_gcs(base_port)
        gcs.start_heartbeats()
        assert (await gcs.command(ARM, 1)).result == ACCEPTED
        t_arm = stub.sim_time
        await gcs.heartbeat_from_vehicle(lambda m: not m.base_mode & 128, timeout=10)
        assert 9.5 <= stub.sim_time - t_arm <= 12.0
        assert "preflight" in stub.vehicles[0].log[-1].event
        gcs.close()


async def test_takeoff_in_the_air_climbs_to_the_new_altitude(
    stub_and_gcs: tuple[Stub, Gcs],
) -> None:
    """PX4 takes NAV_TAKEOFF in the air too: AUTO.TAKEOFF to the altitude, then hold."""
    stub, gcs = stub_and_gcs
    await take_off(stub, gcs)
    since = gcs.mark()
    assert (await gcs.command(TAKEOFF, 0, 0, 0, 0, 0, 0, HOME[2] + 6.0)).result == ACCEPTED
    await until(lambda: stub.vehicles[0].mode == Mode.LOITER and stub.fleet.pos[0, 2] < -5.0)
    texts = [m.text for m in gcs.messages[since:] if m.get_type() == "STATUSTEXT"]
    assert "Using default takeoff altitude: 2.5 m" not in texts  # an altitude was given


async def test_takeoff_to_param7_amsl_altitude(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    stub, gcs = stub_and_gcs
    assert (await gcs.command(ARM, 1)).result == ACCEPTED
    assert (await gcs.command(TAKEOFF, 0, 0, 0, 0, 0, 0, 488.0 + 6.0)).result == ACCEPTED
    await until(lambda: stub.vehicles[0].mode == Mode.LOITER and stub.vehicles[0].in_air)
    await until(lambda: abs(stub.fleet.pos[0, 2] + 6.0) < 0.1)
