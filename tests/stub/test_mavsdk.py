"""MAVSDK (a client nobody here wrote) flies stub vehicles: the proof that the stub speaks
PX4 well enough for a real ground-station library.

Two vehicles at once, each with its own MAVSDK instance listening like a GCS
(``udpin://0.0.0.0:base+i``), exactly as against PX4 multi-vehicle SITL; and MAVSDK on
either link arming the moment it sees "armable", as MAVSDK users write it.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator
from typing import Any

import pytest

from sitl_stub import Stub, StubConfig
from sitl_stub.modes import Mode

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

SPEED = 4.0


class Drone:
    """One MAVSDK connection and its plugins."""

    def __init__(self, mav: Any, system: Any) -> None:
        self.mav = mav
        self.system = system
        self.telemetry = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.param = ParamAsync(system)


async def connect(port: int) -> Drone:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    mav = Mavsdk(cfg)
    await mav.add_any_connection(f"udpin://0.0.0.0:{port}")
    system = await mav.first_autopilot(timeout_s=10.0)
    assert system is not None, "MAVSDK did not discover the stub vehicle"
    return Drone(mav, system)


async def first(gen: AsyncIterator[Any], pred: Any, timeout: float = 15.0) -> Any:
    """First item of a MAVSDK subscription satisfying pred, within a wall-clock deadline."""

    async def scan() -> Any:
        async for item in gen:
            if pred(item):
                return item
        raise AssertionError("subscription ended")

    try:
        return await asyncio.wait_for(scan(), timeout)
    finally:
        await gen.aclose()


async def wait_healthy(d: Drone) -> None:
    await first(
        d.telemetry.subscribe_health(),
        lambda h: h.is_armable and h.is_global_position_ok and h.is_home_position_ok,
    )


async def take_off(d: Drone) -> None:
    await wait_healthy(d)
    await d.action.arm()
    await first(d.telemetry.subscribe_armed(), bool)
    await d.action.takeoff()
    await first(d.telemetry.subscribe_in_air(), bool)
    await first(d.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD)


async def fly_mission(d: Drone, stub: Stub, sysid: int) -> None:
    """Arm, take off, offboard velocity, see the motion, land and disarm."""
    await take_off(d)
    home = await d.telemetry.position()
    assert home.relative_altitude_m == pytest.approx(2.5, abs=0.9)  # MIS_TAKEOFF_ALT
    await d.offboard.set_velocity_ned(VelocityNedYaw(2.0, -1.0, 0.0, 0.0))
    await d.offboard.start()
    await first(d.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD)
    pv = await first(
        d.telemetry.subscribe_position_velocity_ned(), lambda p: p.position.north_m > 8.0
    )
    assert pv.velocity.north_m_s == pytest.approx(2.0, abs=0.3)
    assert pv.velocity.east_m_s == pytest.approx(-1.0, abs=0.3)
    assert pv.position.east_m < -2.0
    # Ground truth agrees with what MAVSDK saw.
    i = stub.index_of(sysid)
    assert stub.fleet.pos[i, 0] >= pv.position.north_m - 0.5
    gpos = await d.telemetry.position()
    assert gpos.latitude_deg > home.latitude_deg  # flew north
    await d.offboard.stop()
    await d.action.land()
    await first(d.telemetry.subscribe_landed_state(), lambda s: s.name == "ON_GROUND", 30)
    await first(d.telemetry.subscribe_armed(), lambda a: not a, 30)
    log = [e.event for e in stub.vehicles[i].log]
    assert "OFFBOARD" in log and "AUTO.LAND" in log
    assert log[-2:] == ["disarmed (landing)", "AUTO.LOITER"]  # PX4 holds again once disarmed


@pytest.fixture
async def two_vehicle_stub() -> AsyncIterator[tuple[Stub, int]]:
    from tests.stub.conftest import free_base_port

    base = free_base_port(2)
    async with Stub(StubConfig(vehicles=2, base_port=base, speed=SPEED, seed=3)) as stub:
        yield stub, base


@pytest.mark.slow
@pytest.mark.timeout(120)
async def test_mavsdk_flies_two_vehicles(two_vehicle_stub: tuple[Stub, int]) -> None:
    stub, base = two_vehicle_stub
    drones = [await connect(base), await connect(base + 1)]
    try:
        assert [await d.system.get_system_id() for d in drones] == [1, 2]
        await asyncio.gather(fly_mission(drones[0], stub, 1), fly_mission(drones[1], stub, 2))
        assert stub.truth()["collisions"] == []
    finally:
        for d in drones:
            d.mav.destroy()


@pytest.mark.slow
@pytest.mark.timeout(120)
async def test_mavsdk_sees_offboard_loss_failsafe(two_vehicle_stub: tuple[Stub, int]) -> None:
    """Vehicle 1's uplink dies mid-offboard: MAVSDK sees the COM_OBL_RC_ACT land once
    COM_OF_LOSS_T has passed, with no Hold first (a mode fallback is not delayed by
    COM_FAIL_ACT_T). Vehicle 2 keeps streaming and stays in offboard."""
    stub, base = two_vehicle_stub
    drones = [await connect(base), await connect(base + 1)]
    try:
        await drones[0].param.set_param_int("COM_OBL_RC_ACT", 4)  # land (bytewise INT32)
        assert await drones[0].param.get_param_int("COM_OBL_RC_ACT") == 4
        await asyncio.gather(*(take_off(d) for d in drones))
        for d in drones:
            await d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -0.5, 0.0))
            await d.offboard.start()
        for d in drones:
            await first(d.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD)
        seen: list[FlightMode] = []

        def landing(mode: FlightMode) -> bool:
            seen.append(mode)
            return bool(mode == FlightMode.LAND)

        stub.set_link_drop(1, up=1.0)  # MAVSDK keeps sending, nothing arrives
        t0 = time.monotonic()
        await first(drones[0].telemetry.subscribe_flight_mode(), landing)
        assert (time.monotonic() - t0) * SPEED < 3.0  # COM_OF_LOSS_T = 1 s, then Land
        assert FlightMode.HOLD not in seen
        assert await drones[1].telemetry.flight_mode() == FlightMode.OFFBOARD
        assert stub.vehicles[1].mode == Mode.OFFBOARD
        await first(drones[0].telemetry.subscribe_armed(), lambda a: not a, 40)
    finally:
        for d in drones:
            d.mav.destroy()


async def arm_as_users_write_it(drone: Drone) -> None:
    """MAVSDK's idiom: wait for ``is_armable`` in the health stream, then arm at once."""
    async for health in drone.telemetry.subscribe_health():
        if health.is_armable:
            break
    await drone.action.arm()


@pytest.mark.slow
@pytest.mark.timeout(60)
@pytest.mark.parametrize("link", ["api", "gcs"])
async def test_mavsdk_arms_the_moment_it_sees_armable(
    link: str, link_ports: tuple[int, int]
) -> None:
    """NAV_DLL_ACT 2: the stub refuses arming until a GCS heartbeat, and says so in the
    PREARM_CHECK bit, so MAVSDK's ``is_armable`` holds back until its own first heartbeat
    has arrived and the arm that follows, with no pause, is accepted. On the API link
    (14540 + i) and on the ground-station link (14550's stand-in) alike."""
    base, gcs_port = link_ports
    cfg = StubConfig(vehicles=1, base_port=base, gcs_port=gcs_port, speed=SPEED, seed=5)
    async with Stub(cfg) as stub:
        drone = await connect(base if link == "api" else gcs_port)
        try:
            await asyncio.wait_for(arm_as_users_write_it(drone), 20.0)
            await first(drone.telemetry.subscribe_armed(), bool)
            commander = stub.vehicles[0].commander
            assert commander.armed and commander.inputs.last_gcs > float("-inf")
            assert [e.event for e in stub.vehicles[0].log][-1] == "armed"
        finally:
            drone.mav.destroy()
