"""A ground station beside the controller: MAVSDK, or ``swarm-ctl watch``, on the stub's
ground-station port watches a flight that ``fly`` flies, as QGroundControl on 14550
watches PX4 SITL.

Every vehicle's second MAVLink link sends to the one port (PX4 SITL's wiring,
``px4-rc.mavlink``), so one MAVSDK instance there sees the whole swarm, one System per
system id, while the controller flies it on the API links. A free port stands in for
14550 so the test cannot meet another ground station of this machine.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

from swarm_ctl.flight.journal import Phase
from swarm_ctl.mavlink.links import parse_link
from swarm_ctl.mission import load_mission
from tests.flight.conftest import watching
from tests.fly.conftest import ROOT, fly_file, lean, variant
from tests.ports import free_base_port

DEFAULT = ROOT / "missions" / "line_formation.yaml"


@dataclass
class Seen:
    """What MAVSDK reported of one vehicle, in order."""

    armed: list[bool] = field(default_factory=list)
    modes: list[FlightMode] = field(default_factory=list)
    landed: list[LandedState] = field(default_factory=list)
    positions: list[tuple[float, float, float]] = field(default_factory=list)  # lat, lon, rel alt

    def travelled(self) -> float:
        """Metres between the first and the farthest reported position (flat, enough here)."""
        lat0, lon0, _ = self.positions[0]
        k = 111_320.0
        return max(
            math.hypot((lat - lat0) * k, (lon - lon0) * k * math.cos(math.radians(lat0)))
            for lat, lon, _ in self.positions
        )


class Watcher:
    """One MAVSDK instance on the ground-station port, following every system it finds."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        self.seen: dict[int, Seen] = {}
        self._tasks: list[asyncio.Task[None]] = []

    async def start(self) -> None:
        await self.mav.add_any_connection(f"udpin://127.0.0.1:{self.port}")
        self._tasks.append(asyncio.create_task(self._discover()))

    async def _discover(self) -> None:
        while True:
            for system in await self.mav.get_systems():
                sysid = await system.get_system_id()
                if sysid not in self.seen:
                    self.seen[sysid] = seen = Seen()
                    self._follow(TelemetryAsync(system), seen)
            await asyncio.sleep(0.05)  # polling MAVSDK's system list, not waiting on the stub

    def _follow(self, telemetry: TelemetryAsync, seen: Seen) -> None:
        def keep(gen: AsyncIterator[Any], add: Callable[[Any], None]) -> None:
            async def run() -> None:
                async for item in gen:
                    add(item)

            self._tasks.append(asyncio.create_task(run()))

        keep(telemetry.subscribe_armed(), seen.armed.append)
        keep(telemetry.subscribe_flight_mode(), seen.modes.append)
        keep(telemetry.subscribe_landed_state(), seen.landed.append)
        keep(
            telemetry.subscribe_position(),
            lambda p: seen.positions.append(
                (p.latitude_deg, p.longitude_deg, p.relative_altitude_m)
            ),
        )

    async def stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self.mav.destroy()


@pytest.mark.slow
@pytest.mark.timeout(240)
async def test_mavsdk_on_the_gcs_port_watches_the_whole_swarm_while_fly_flies(
    tmp_path: Path,
) -> None:
    """MAVSDK sees every vehicle of the mission armed, in OFFBOARD, at the mission's
    altitude, flying to the target, then landing and on the ground; the flight still ends
    done. (The stub stops once the controller has seen every vehicle disarm on its API
    link, which may be before the GCS link's next 1 Hz HEARTBEAT says so.)"""
    path = lean(DEFAULT, tmp_path / "line_formation.yaml")
    mission = load_mission(path)
    watcher = Watcher(free_base_port(1))
    await watcher.start()
    try:
        outcome = await fly_file(path, tmp_path / "log", gcs_port=watcher.port)
    finally:
        await watcher.stop()
    assert outcome.result.ok and outcome.result.phase == Phase.DONE, outcome.result.reason
    assert sorted(watcher.seen) == sorted(mission.system_ids())
    altitude = mission.flight.altitude
    for sysid, seen in watcher.seen.items():
        assert True in seen.armed, (sysid, seen.armed)
        assert FlightMode.OFFBOARD in seen.modes, (sysid, seen.modes)
        assert FlightMode.LAND in seen.modes[seen.modes.index(FlightMode.OFFBOARD) :]
        landing = seen.landed.index(LandedState.LANDING)  # ValueError: never seen landing
        assert LandedState.ON_GROUND in seen.landed[landing:], (sysid, seen.landed)
        assert max(alt for _, _, alt in seen.positions) == pytest.approx(altitude, abs=2.0)
        assert seen.travelled() > 150.0  # the target is ~240 m from the start region
    report = outcome.stub_report
    assert report is not None
    for vehicle in report["vehicles"]:
        assert vehicle["gcs_target_port"] == watcher.port


@pytest.mark.slow
@pytest.mark.timeout(240)
async def test_watch_on_the_gcs_port_follows_a_one_vehicle_fly_flight(tmp_path: Path) -> None:
    """``swarm-ctl watch --link udpin://…:14550`` beside ``fly`` on the embedded stub: watch
    hears the vehicle on its ground-station link and reports it arming, switching to
    OFFBOARD, landing and disarming, while fly, on the API link, ends done."""
    one = variant(DEFAULT, tmp_path / "one.yaml", vehicles={"count": 1})
    path = lean(one, tmp_path / "one_lean.yaml", min_vehicles=1)
    mission = load_mission(path)
    port = free_base_port(1)
    link = parse_link(f"udpin://127.0.0.1:{port}")
    async with watching(mission, [link], clock_speed=5.0) as run:
        outcome = await fly_file(path, tmp_path / "log", gcs_port=port)
        watched = await run.stop()
    assert outcome.result.ok and outcome.result.phase == Phase.DONE, outcome.result.reason
    seen = run.viewer
    assert watched.heard == [1] and watched.unlocated == []
    assert [e["state"] for e in seen.of("arming", 1)][:2] == ["disarmed", "armed"]
    modes = [e["mode"] for e in seen.of("mode", 1)]
    assert "OFFBOARD" in modes and "AUTO.LAND" in modes[modes.index("OFFBOARD") :], modes
    altitudes = [v.alt for s in seen.snapshots for v in s.vehicles if math.isfinite(v.alt)]
    assert max(altitudes) == pytest.approx(mission.flight.altitude, abs=2.0)
