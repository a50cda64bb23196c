"""How fast and how far the MAVLink ground controller scales against the bundled stub.

Run on demand (``make bench`` or ``python benchmarks/bench_fly.py``); it prints figures,
it asserts nothing. Two measurements, both in real time (stub speed 1):

1. Latency, 9 vehicles: for every setpoint sent, the age of the LOCAL_POSITION_NED
   sample it was computed from (arrival → setpoint on the wire). This includes the
   wait for the next 20 Hz control tick, so it is compared with that baseline: the
   part above half a tick period on average is processing.
2. Scale: N vehicles through bring-up into the formation phase, then ``--seconds`` of
   formation flight at 20 Hz. Reported: achieved setpoint rate per vehicle (from the
   send timestamps), control ticks that fell a whole period behind, the controller's
   CPU share and resident memory. The stub runs in its own process on the other core
   with its light rate profile (20 Hz position), so the controller is what is measured.

``--shared``: every vehicle on one UDP port instead of a port each (``vehicles.link``,
the stub's ``--shared-port``, as a radio, a router or PX4 SITL's 14549 carry them), so
one socket and one parse path serve the whole swarm; at most 255 vehicles (one system
id each on the link).

Usage: ``python benchmarks/bench_fly.py [--sizes 9,100,500,1000] [--seconds 20] [--shared]``
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import yaml

from swarm_ctl.clock import VehicleClock
from swarm_ctl.flight.embedded_stub import EmbeddedStub, StubOptions
from swarm_ctl.flight.journal import Phase
from swarm_ctl.flight.sequence import Flight
from swarm_ctl.mavlink.links import default_link, parse_link
from swarm_ctl.mavlink.swarm import Swarm
from swarm_ctl.mission import load_mission
from swarm_ctl.record.flight_log import FlightLog
from swarm_ctl.view.viewer import Viewer, running


class ProbedSwarm(Swarm):
    """A Swarm that records, at every setpoint send, the age of each vehicle's data."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.ages: list[np.ndarray] = []
        self.send_times: list[float] = []
        self.tick_starts: list[float] = []  # control tick began (filled by timed_tick)
        self.to_wire: list[float] = []  # tick start → last setpoint of the tick sent
        self.recording = False
        self._tick_start = math.nan

    def send_setpoints(self) -> None:
        super().send_setpoints()
        if self.recording:
            now = time.perf_counter()
            rows = self.streaming
            self.ages.append(self.clock.now() - self.fleet.local_heard[rows])
            self.send_times.append(now)
            if math.isfinite(self._tick_start):
                self.to_wire.append(now - self._tick_start)
                self._tick_start = math.nan


def timed_tick(flight: Flight, swarm: ProbedSwarm) -> None:
    """Wrap the flight's control tick to stamp when each tick starts (bench only);
    the tick's telemetry has been read just before (one FleetState.pos/alt read)."""
    inner = flight._formation_tick

    def tick(t: float, pos: Any, alt: Any, dt: float) -> None:
        swarm._tick_start = time.perf_counter()
        inner(t, pos, alt, dt)

    flight._formation_tick = tick  # type: ignore[method-assign]


BASE_PORT = 24000


def mission_file(n: int, tmp: Path, shared: bool = False) -> Path:
    """``n`` vehicles on a grid, a centred line flying east, lean telemetry.

    Past 255 vehicles MAVLink system ids repeat (one link per vehicle), as the stub
    numbers them; ``shared``: all on one link, udpin on BASE_PORT."""
    side = math.ceil(math.sqrt(n))
    link = {"link": f"udpin://127.0.0.1:{BASE_PORT}"} if shared else {}
    data = {
        "name": f"bench{n}",
        "vehicles": {
            **link,
            "list": [
                {
                    "id": i + 1,
                    "system_id": i % 255 + 1,
                    "start": [12.0 * (i % side), 12.0 * (i // side)],
                }
                for i in range(n)
            ],
        },
        "formation": {"shape": "centred", "spacing": 10.0, "angle": "90deg"},
        "target": {"position": [5000.0, 0.0], "approach_angle": "0deg", "reach_radius": 10.0},
        "limits": {"max_speed": 8.0, "max_accel": 4.0},
        "flight": {
            "altitude": 15.0,
            "abort_action": "hold",
            "min_vehicles": 1,
            "connect_timeout": 120.0,
            "telemetry_rates": {"LOCAL_POSITION_NED": 20.0},
        },
        "safety_radius": 2.0,
    }
    path = tmp / f"bench{n}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


async def run(
    n: int, seconds: float, tmp: Path, viewers: Sequence[Viewer] = (), shared: bool = False
) -> dict[str, float]:
    mission = load_mission(mission_file(n, tmp, shared))
    n = mission.vehicles.n
    stub = EmbeddedStub(
        mission,
        tmp / f"stub{n}",
        StubOptions(
            speed=1.0,
            base_port=BASE_PORT,
            shared_port=BASE_PORT if shared else None,
            extra_args=["--rates", "light"],
        ),
    )
    proc = psutil.Process(os.getpid())
    async with stub:
        clock = VehicleClock(1.0)
        given = mission.links()
        links = [
            parse_link(url) if url else default_link(i, BASE_PORT) for i, url in enumerate(given)
        ]
        home = (mission.home.lat, mission.home.lon, mission.home.alt)
        with FlightLog(tmp / f"log{n}") as log:
            swarm = ProbedSwarm(
                mission.vehicle_ids(),
                mission.system_ids(),
                links,
                home,
                clock,
                20.0,
                tap=log.mavlink,
            )
            await swarm.open()
            try:
                async with running(viewers):
                    return await _measure(mission, swarm, log, seconds, proc, viewers)
            finally:
                await swarm.close()


async def _measure(
    mission: Any,
    swarm: ProbedSwarm,
    log: FlightLog,
    seconds: float,
    proc: psutil.Process,
    viewers: Sequence[Viewer] = (),
) -> dict[str, float]:
    """Fly into the formation phase, then record ``seconds`` of it."""
    stop = asyncio.Event()
    flight = Flight(mission, swarm, log, viewers, stop)
    timed_tick(flight, swarm)
    task = asyncio.create_task(flight.run())
    t_ready = time.perf_counter()
    while flight.phase is not Phase.FORMATION:
        if task.done():
            raise RuntimeError(f"flight ended early: {task.result().reason[:300]}")
        await asyncio.sleep(0.1)
    bringup_s = time.perf_counter() - t_ready
    t_flight = time.perf_counter()
    cpu0, wall0 = proc.cpu_times(), time.perf_counter()
    swarm.recording = True
    await asyncio.sleep(seconds)
    swarm.recording = False
    worst_lag = flight.result.worst_tick_lag  # over the flight so far
    cpu1, wall1 = proc.cpu_times(), time.perf_counter()
    rss = proc.memory_info().rss / 2**20
    stop.set()
    result = await task
    ages = np.concatenate(swarm.ages) if swarm.ages else np.array([math.nan])
    ages = ages[np.isfinite(ages)]
    sends = np.diff(np.array(swarm.send_times))
    wire = np.array(swarm.to_wire) if swarm.to_wire else np.array([math.nan])
    return {
        "n": mission.vehicles.n,
        "bringup_s": bringup_s,
        "setpoint_hz": len(swarm.send_times) / (wall1 - wall0),
        "send_gap_p99_ms": float(np.percentile(sends, 99) * 1e3) if sends.size else math.nan,
        "age_median_ms": float(np.median(ages) * 1e3),
        "age_p99_ms": float(np.percentile(ages, 99) * 1e3),
        "wire_median_ms": float(np.median(wire) * 1e3),
        "wire_p99_ms": float(np.percentile(wire, 99) * 1e3),
        "late_ticks": float(result.late_ticks),
        "worst_tick_lag_ms": worst_lag * 1e3,
        "flight_s": time.perf_counter() - t_flight,
        "cpu": (cpu1.user + cpu1.system - cpu0.user - cpu0.system) / (wall1 - wall0),
        "rss_mb": rss,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="9,100,250,500")
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--shared", action="store_true", help="every vehicle on one UDP port")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    wiring = "one shared UDP port" if args.shared else "a UDP port per vehicle"
    print(
        f"controller vs bundled stub, real time, 20 Hz control, {args.seconds:g} s each, {wiring}"
    )
    print("baseline: a sample waits on average half a tick (25 ms) for the next 20 Hz tick,")
    print("          and telemetry at 20 Hz is itself up to 50 ms old when a tick fires")
    header = (
        f"{'N':>5} {'bring-up s':>10} {'setpt Hz':>9} {'gap p99 ms':>10} "
        f"{'age med ms':>10} {'age p99 ms':>10} {'tick→wire med/p99 ms':>21} "
        f"{'late':>5} {'cpu':>5} {'RSS MB':>7}"
    )
    print(header)
    with tempfile.TemporaryDirectory() as d:
        for n in sizes:
            try:
                r = asyncio.run(run(n, args.seconds, Path(d), shared=args.shared))
            except RuntimeError as exc:  # the swarm never got airborne: that is a figure too
                print(f"{n:>5} did not reach the formation phase: {exc}", flush=True)
                continue
            print(
                f"{r['n']:>5} {r['bringup_s']:>10.1f} {r['setpoint_hz']:>9.1f} "
                f"{r['send_gap_p99_ms']:>10.1f} {r['age_median_ms']:>10.1f} "
                f"{r['age_p99_ms']:>10.1f} "
                f"{r['wire_median_ms']:>10.2f}/{r['wire_p99_ms']:<10.2f} "
                f"{r['late_ticks']:>5.0f} {r['cpu']:>5.2f} "
                f"{r['rss_mb']:>7.0f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
