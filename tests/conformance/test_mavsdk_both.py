"""MAVSDK, written the way its users write it, flies the stub and PX4 SITL alike.

Connect, wait for the autopilot, wait until health says global position, home and
armable, arm at once, take off, land, wait until landed and disarmed: no sleeps, every
wait on a telemetry stream with a deadline. The same function runs against both targets;
a stub that advertised "armable" too early, or landed without disarming, fails here.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest

from tests.conformance.conftest import TARGETS, bundle_or_skip
from tests.conformance.targets import Px4Target, StubTarget, Target

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]
FLIGHT_DEADLINE = 150.0  # s for the whole flight, PX4's start-up and landing included


async def fly_a_mission(address: str) -> list[str]:
    """What a MAVSDK user writes to take off and land; returns the flight modes seen."""
    mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await mav.add_any_connection(address)
        drone = await mav.first_autopilot(timeout_s=60.0)
        assert drone is not None, "MAVSDK found no autopilot"
        telemetry, action = TelemetryAsync(drone), ActionAsync(drone)
        async with contextlib.aclosing(telemetry.subscribe_health()) as healths:
            async for health in healths:
                ready = health.is_global_position_ok and health.is_home_position_ok
                if ready and health.is_armable:
                    break
        await action.arm()
        await action.takeoff()
        modes: list[str] = []
        async with contextlib.aclosing(telemetry.subscribe_flight_mode()) as flight_modes:
            async for mode in flight_modes:
                modes.append(mode.name)
                if mode == FlightMode.HOLD and FlightMode.TAKEOFF.name in modes:
                    break  # the takeoff is done: PX4 holds at the takeoff altitude
        # PX4 holds once within NAV_MC_ALT_RAD (0.8 m) of MIS_TAKEOFF_ALT (2.5 m); on SIH its
        # estimate of the height above home is up to half a metre short of the stub's
        assert await telemetry.in_air()
        assert (await telemetry.position()).relative_altitude_m > 1.0
        await action.land()
        async with contextlib.aclosing(telemetry.subscribe_landed_state()) as landed:
            async for state in landed:
                if state == LandedState.ON_GROUND:
                    break
        async with contextlib.aclosing(telemetry.subscribe_armed()) as armed:
            async for is_armed in armed:
                if not is_armed:
                    break
        modes.append((await telemetry.flight_mode()).name)
        return modes
    finally:
        mav.destroy()


@contextlib.asynccontextmanager
async def running(target: Target) -> AsyncIterator[int]:
    """The target up, sending to its port (which MAVSDK listens on)."""
    port = target.reserve()
    try:
        yield port
    finally:
        await target.stop()


def make_target(name: str, workdir: Path) -> Target:
    if name == "stub":
        return StubTarget(workdir)
    return Px4Target(workdir, bundle_or_skip())


@pytest.mark.parametrize("target_name", TARGETS)
async def test_mavsdk_takes_off_and_lands(target_name: str, tmp_path: Path) -> None:
    target = make_target(target_name, tmp_path / target_name)
    async with running(target) as port:
        flight = asyncio.create_task(fly_a_mission(f"udpin://0.0.0.0:{port}"))
        await target.start()  # MAVSDK listens first, as a ground station does
        modes: Any = await asyncio.wait_for(flight, FLIGHT_DEADLINE)
    assert modes[0] in ("HOLD", "TAKEOFF") and "TAKEOFF" in modes
    assert modes[-1] == "HOLD"  # landed and disarmed, PX4 is back in Hold
