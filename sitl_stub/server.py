"""The stub process: N simulated PX4 vehicles on one asyncio loop and one simulated clock.

Each tick advances simulated time, steps the physics of every vehicle at once, runs the
commanders on their period, sends the telemetry that is due (all of one vehicle's messages
bundled into one datagram, as PX4 does), and records collisions. Incoming datagrams are
handled as they arrive. ``Stub`` composes the parts: ``links`` (sockets, partners,
faults on each datagram), ``clock``, the vehicles and their ``fleet`` of point masses,
telemetry, and ground truth (``collisions``, ``report``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from . import report, telemetry
from .actions import Action, Out, SendNow, SetInterval, SetSigning
from .clock import COMMANDER_PERIOD, SimClock
from .collisions import CollisionMonitor
from .dynamics import Fleet, Snapshot
from .faults import FaultPlan, FaultSchedule, LinkFaults
from .geo import PX4_DEFAULT_HOME, GeoPoint, MissionFrame
from .links import Address, Links
from .mission_file import MissionInfo, StartSpec, grid_starts
from .params import ParamStore
from .receiver import Receiver
from .signing import UNSIGNED_ALLOWED, Signing
from .vehicle import Vehicle, VehicleConfig
from .wire import Incoming, parse_datagram

PHYSICS_DT = 0.01  # simulated s per physics substep
#: message ids the vehicles handle (others are skipped undecoded)
HANDLED = frozenset(getattr(mavlink2, f"MAVLINK_MSG_ID_{name}") for name in Receiver.ROUTES)


@dataclass
class StubConfig:
    """Everything that defines a stub run (the CLI builds one of these)."""

    vehicles: int | None = None
    base_port: int = 14540
    bind_base_port: int = 0  # 0: each vehicle binds an ephemeral port
    speed: float = 1.0
    home: GeoPoint | None = None
    mission: MissionInfo | None = None
    seed: int = 0
    rates: str | dict[int, float] = "onboard"
    rate_overrides: dict[int, float] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    faults: FaultPlan = field(default_factory=FaultPlan)
    tick: float = 0.01  # wall seconds between ticks (caps every stream at one per tick)
    target_host: str = "127.0.0.1"

    def starts(self) -> tuple[StartSpec, ...]:
        """Start positions and system ids (mission file, else a 5 m grid)."""
        if self.mission is not None and self.mission.starts:
            starts = self.mission.starts
            n = self.vehicles if self.vehicles is not None else len(starts)
            if n > len(starts):
                raise ValueError(f"mission places {len(starts)} vehicles, {n} requested")
            return starts[:n]
        return grid_starts(self.vehicles if self.vehicles is not None else 1)

    def origin_home(self) -> GeoPoint:
        if self.home is not None:
            return self.home
        if self.mission is not None:
            return self.mission.home
        return PX4_DEFAULT_HOME


class Roster:
    """Who flies where: start points and system ids, the mission home, each local origin."""

    def __init__(self, starts: tuple[StartSpec, ...], home: GeoPoint) -> None:
        self.starts = starts
        self.home = home
        self.origins = [home.offset(start.y, start.x) for start in starts]
        self.sysids = [start.sysid for start in starts]
        self._index: dict[int, int] = {}  # sysid → first vehicle index with that id
        for i, sysid in enumerate(self.sysids):
            self._index.setdefault(sysid, i)

    def index_of(self, sysid: int) -> int:
        return self._index[sysid]


class Stub:
    """N simulated PX4 vehicles. Use ``async with Stub(cfg) as stub:`` inside a loop."""

    def __init__(self, config: StubConfig) -> None:
        self.config = config
        self.roster = roster = Roster(config.starts(), config.origin_home())
        self.n = len(roster.starts)
        self.vehicles = [self._vehicle(sysid) for sysid in roster.sysids]
        self.fleet = Fleet(self.n)
        self.snapshot: Snapshot = self.fleet.snapshot(0.0)
        rates = telemetry.PROFILES[config.rates] if isinstance(config.rates, str) else config.rates
        self.scheduler = telemetry.Scheduler(
            self.n, {**rates, **config.rate_overrides}, np.random.default_rng(config.seed)
        )
        self.encoder = telemetry.Encoder(self.vehicles, roster.origins)
        mission = config.mission
        self.collisions = CollisionMonitor(
            roster.sysids,
            mission.safety_radius if mission else 1.0,
            mission.obstacles if mission else (),
            MissionFrame(roster.home, roster.origins),  # each local frame around its origin
        )
        self.link_faults = LinkFaults(config.faults, config.seed, self.n)
        self.fault_schedule = FaultSchedule(config.faults)
        self.links = Links(
            self.n, config.target_host, config.base_port, self.link_faults, self._on_datagram
        )
        self.clock = SimClock(config.speed, config.tick)
        self._guidance_changed: set[int] = set()

    def _vehicle(self, sysid: int) -> Vehicle:
        cfg = VehicleConfig(
            sysid,
            streamable=telemetry.STREAMABLE,
            requestable=telemetry.REQUESTABLE,
            origin_alt=self.roster.home.alt,
        )
        return Vehicle(cfg, ParamStore(self.config.params))

    # ------------------------------------------------------------ lifecycle
    async def start(self) -> None:
        """Bind every endpoint and start the clock."""
        self.links.open(self.config.bind_base_port)
        self.snapshot = self.fleet.snapshot(self.sim_time)
        self.clock.start(self.step)

    async def stop(self) -> None:
        """Stop the clock and close every socket."""
        await self.clock.stop()
        self.links.close()

    async def __aenter__(self) -> Stub:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    @property
    def running(self) -> bool:
        """True while the clock runs (False after stop() or an internal error)."""
        return self.clock.running

    @property
    def crashed(self) -> str:
        """The traceback of the internal error that stopped the clock, or ""."""
        return self.clock.crashed

    @property
    def sim_time(self) -> float:
        return self.clock.sim_time

    @property
    def realtime_factor(self) -> float:
        """Achieved simulated seconds per wall second, divided by the requested speed."""
        return self.clock.realtime_factor

    @property
    def origins(self) -> list[GeoPoint]:
        """Each vehicle's local origin (where it booted)."""
        return self.roster.origins

    @property
    def local_ports(self) -> list[int]:
        """The port each vehicle bound (empty before start)."""
        return self.links.local_ports

    @property
    def last_error(self) -> str:
        """The last exception a datagram raised in its handler."""
        return self.links.traffic.last_error

    # ------------------------------------------------------------ faults / truth
    def index_of(self, sysid: int) -> int:
        return self.roster.index_of(sysid)

    def kill(self, sysid: int) -> None:
        """The vehicle's link goes silent both ways (it keeps flying on its failsafes)."""
        i = self.index_of(sysid)
        if self.link_faults.kill(i):
            self.vehicles[i].record(self.sim_time, "link killed")

    def fail_battery(self, sysid: int) -> None:
        """The vehicle's battery reports failure (PX4 then runs COM_LOW_BAT_ACT)."""
        vehicle = self.vehicles[self.index_of(sysid)]
        vehicle.fail_battery()
        vehicle.record(self.sim_time, "battery failed")

    def set_drop(self, probability: float) -> None:
        self.config.faults.drop = probability

    def set_link_drop(self, sysid: int, up: float | None = None, down: float | None = None) -> None:
        """Extra loss on one vehicle's link, per direction (1.0 = that direction is dead)."""
        self.link_faults.set_link_drop(self.index_of(sysid), up, down)

    def set_latency(self, seconds: float) -> None:
        self.config.faults.latency = seconds

    def position_world(self, sysid: int) -> tuple[float, float, float]:
        """Ground-truth (east, north, up) in the mission frame."""
        i = self.index_of(sysid)
        east, north, up = self.collisions.world(self.fleet.pos[i : i + 1])[0]
        return float(east), float(north), float(up)

    def truth(self) -> dict[str, Any]:
        """Ground truth for tests and the ``--report`` JSON file (schema: ``report``)."""
        return report.truth(self)

    # ------------------------------------------------------------ tick
    def step(self, advance: float) -> None:
        """Advance simulated time by ``advance`` seconds and do one tick's work."""
        substeps = max(1, math.ceil(advance / PHYSICS_DT - 1e-9))
        self._install_guidance()
        for _ in range(substeps):
            self.fleet.step(advance / substeps)
        self.clock.advance(advance)
        self.encoder.now = self.sim_time
        self.snapshot = self.fleet.snapshot(self.sim_time)
        self._scheduled_faults()
        if self.clock.commanders_due():
            self._commanders(COMMANDER_PERIOD)
            self._install_guidance()
        self._telemetry()
        self.collisions.check(self.sim_time, self.fleet.pos)

    def _scheduled_faults(self) -> None:
        kills, battery_fails = self.fault_schedule.due(self.sim_time)
        for sysid in kills:
            self.kill(sysid)
        for sysid in battery_fails:
            self.fail_battery(sysid)

    def _commanders(self, dt: float) -> None:
        now = self.sim_time
        for i, vehicle in enumerate(self.vehicles):
            actions = vehicle.update(now, self.snapshot.kin(i), dt)
            if actions:
                self._apply(i, actions)
            self._sync(i, vehicle)

    def _sync(self, i: int, vehicle: Vehicle) -> None:
        """Note a changed guidance (installed in the arrays once per tick) and arming."""
        if vehicle.take_guidance_change():
            self._guidance_changed.add(i)
        if self.fleet.armed[i] != vehicle.armed:
            self.fleet.armed[i] = vehicle.armed

    def _install_guidance(self) -> None:
        if self._guidance_changed:
            changed = sorted(self._guidance_changed)
            self._guidance_changed.clear()
            self.fleet.set_guidances(changed, [self.vehicles[i].guidance for i in changed])

    def _telemetry(self) -> None:
        snapshot = self.snapshot
        active = ~self.link_faults.killed
        by_vehicle: dict[int, list[bytes]] = {}
        build = self.encoder.build
        for msgid, indices in self.scheduler.due(self.sim_time, active):
            for i in indices.tolist():
                frame = build(i, msgid, snapshot)
                frames = by_vehicle.get(i)
                if frames is None:
                    by_vehicle[i] = [frame]
                else:
                    frames.append(frame)
        for i, frames in by_vehicle.items():
            self.links.send(i, frames)

    # ------------------------------------------------------------ I/O
    def _apply(self, i: int, actions: list[Action]) -> None:
        """Carry out what vehicle i asked for; its messages go out as one bundle."""
        frames: list[bytes] = []
        for action in actions:
            if isinstance(action, Out) and action.name == "STATUSTEXT":
                frames.extend(self.encoder.status_text(i, action.fields))
            elif isinstance(action, Out):
                frames.append(self.encoder.frame(i, action.name, action.fields))
            elif isinstance(action, SetInterval):
                self.scheduler.set_interval(i, action.msgid, action.interval, self.sim_time)
            elif isinstance(action, SendNow):
                frames.append(self.encoder.build(i, action.msgid, self.snapshot))
            elif isinstance(action, SetSigning):
                self.encoder.signing[i] = (
                    Signing(action.key, action.initial_timestamp, self.sim_time)
                    if any(action.key)
                    else None
                )
        if frames and not self.link_faults.killed[i]:
            self.links.send(i, frames)

    def _on_datagram(self, i: int, data: bytes, sender: Address) -> None:
        """A datagram that reached vehicle i: latch the partner, check signatures, handle."""
        if self.links.latch(i, sender):
            # Tell the new partner where the local frame is anchored.
            origin, home = telemetry.GPS_GLOBAL_ORIGIN, telemetry.HOME_POSITION
            self._apply(i, [SendNow(origin), SendNow(home)])
        vehicle = self.vehicles[i]
        signing = self.encoder.signing[i]
        traffic = self.links.traffic
        try:
            for incoming in parse_datagram(data, HANDLED):
                if signing is not None and not _signature_accepted(signing, incoming):
                    traffic.unsigned_dropped += 1
                    continue
                sender_id = (incoming.src_sys, incoming.src_comp)
                actions = vehicle.handle(
                    incoming.msg, sender_id, self.sim_time, self.snapshot.kin(i)
                )
                if actions:
                    self._apply(i, actions)
        except Exception as exc:  # a hostile datagram must never take the stub down
            traffic.handler_errors += 1
            traffic.last_error = f"{type(exc).__name__}: {exc}"
            return
        self._sync(i, vehicle)


def _signature_accepted(signing: Signing, incoming: Incoming) -> bool:
    """With signing on: exempt from signing, or correctly signed and not a replay."""
    if incoming.msgid in UNSIGNED_ALLOWED:
        return True
    return incoming.signed and signing.check(incoming.raw, incoming.src_sys, incoming.src_comp)
