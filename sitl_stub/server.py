"""The stub process: N simulated PX4 vehicles on one asyncio loop and one simulated clock.

Each tick advances simulated time, steps the physics of every vehicle at once, runs the
commanders on their period, sends the telemetry that is due (all of one vehicle's messages
of a link bundled into one datagram, as PX4 does), and records collisions. Incoming
datagrams are handled as they arrive. ``Stub`` composes the parts: ``links`` (sockets,
partners, faults on each datagram), ``clock``, the vehicles and their ``fleet`` of point
masses, telemetry, and ground truth (``collisions``, ``report``).

Every vehicle has two links, as PX4 SITL starts two MAVLink instances
(``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink``): the API link to base_port + i
(onboard rates) and the ground-station link to 14550 (normal rates), each latching its
own partner and numbering its own frames. Both feed the same vehicle: a command, a
parameter or a GCS heartbeat counts wherever it arrives. The reply to a request goes back
on the link it came in on; COMMAND_ACK and STATUSTEXT go out on every link, as each PX4
instance streams them.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from . import report, telemetry
from .actions import Action, Out, SendNow, SetInterval, SetSigning
from .clock import COMMANDER_PERIOD, SimClock
from .collisions import CollisionMonitor
from .dynamics import Fleet, Snapshot
from .environment import Environment, EnvironmentSpec
from .faults import FaultPlan, FaultSchedule, LinkFaults
from .geo import PX4_DEFAULT_HOME, GeoPoint, MissionFrame
from .links import API_BASE_PORT, API_LINK, GCS_LINK, Address, Links, target_ports
from .mission_file import MissionInfo, StartSpec, grid_starts
from .params import ParamStore
from .receiver import Receiver
from .signing import UNSIGNED_ALLOWED, Signing, is_blank
from .vehicle import Vehicle, VehicleConfig
from .wire import Incoming, parse_datagram

PHYSICS_DT = 0.01  # simulated s per physics substep
#: message ids the vehicles handle (others are skipped undecoded)
HANDLED = frozenset(getattr(mavlink2, f"MAVLINK_MSG_ID_{name}") for name in Receiver.ROUTES)
#: what a vehicle says on every link, whichever the request came in on
EVERY_LINK = frozenset({"COMMAND_ACK", "STATUSTEXT"})


@dataclass
class StubConfig:
    """Everything that defines a stub run (the CLI builds one of these).

    In-process, a stub opens its ground-station link only when given ``gcs_port``: a test
    then never talks to whatever ground station listens on this machine's 14550. The
    ``sitl-stub`` program opens it on GCS_PORT unless told otherwise, as PX4 SITL does."""

    vehicles: int | None = None
    base_port: int = API_BASE_PORT
    shared_port: int | None = None  # every vehicle sends here (one GCS port for all)
    px4_ports: bool = False  # PX4 SITL's scheme: base + i, and base + 9 past instance 9
    bind_base_port: int = 0  # 0: each vehicle binds an ephemeral port
    gcs_port: int | None = None  # every ground-station link sends here; None: no such link
    gcs_bind_base_port: int = 0  # 0: ephemeral; PX4 SITL binds PX4_GCS_BIND_BASE_PORT + i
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
    #: every vehicle starts with this MAVLink 2 signing key (PX4 booting with a key
    #: file), its signing clock at ``signing_timestamp`` (10 µs units since 2015)
    signing_key: bytes | None = None
    signing_timestamp: int = 0
    #: estimator noise, estimator resets and wind (``environment``; all off by default)
    environment: EnvironmentSpec = field(default_factory=EnvironmentSpec)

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
        config.faults.check(roster.sysids)  # ValueError, before anything is bound
        self.n = len(roster.starts)
        self.vehicles = [self._vehicle(sysid) for sysid in roster.sysids]
        for sysid, charge in config.faults.charges:
            self.vehicles[roster.index_of(sysid)].set_charge(charge)
        spec = config.environment
        self.environment = None if spec.quiet else Environment(spec, self.n, config.seed)
        self.fleet = Fleet(self.n, env=self.environment)
        self.snapshot: Snapshot = self.fleet.snapshot(0.0)
        rng = np.random.default_rng(config.seed)
        rates = telemetry.PROFILES[config.rates] if isinstance(config.rates, str) else config.rates
        self.scheduler = telemetry.Scheduler(self.n, {**rates, **config.rate_overrides}, rng)
        self.schedulers = [self.scheduler]  # by link id
        if config.gcs_port is not None:
            gcs_rates = telemetry.GCS_PROFILES.get(str(config.rates), telemetry.GCS_RATES)
            self.schedulers.append(telemetry.Scheduler(self.n, gcs_rates, rng))
        self.encoder = telemetry.Encoder(self.vehicles, roster.origins, len(self.schedulers))
        if config.signing_key is not None:
            for i in range(self.n):
                self.encoder.signing[i] = Signing(config.signing_key, config.signing_timestamp, 0.0)
        #: per vehicle, (system, component) → message name → messages it acted on
        #: (signature checks passed), on any link; and → messages its check refused
        self.handled_from: list[dict[tuple[int, int], Counter[str]]] = [
            defaultdict(Counter) for _ in range(self.n)
        ]
        self.refused_from: list[Counter[tuple[int, int]]] = [Counter() for _ in range(self.n)]
        mission = config.mission
        self.collisions = CollisionMonitor(
            roster.sysids,
            mission.safety_radius if mission else 1.0,
            mission.obstacles if mission else (),
            MissionFrame(roster.home, roster.origins),  # each local frame around its origin
        )
        self.link_faults = LinkFaults(config.faults, config.seed, self.n)
        self.fault_schedule = FaultSchedule(config.faults)
        host = config.target_host
        self.links = Links(
            [
                (host, port)
                for port in target_ports(
                    self.n, config.base_port, config.shared_port, config.px4_ports
                )
            ],
            self.link_faults,
            partial(self._on_datagram, API_LINK),
            speed=config.speed,
            sim_now=self._sim_now,
        )
        self.gcs_links: Links | None = None
        if config.gcs_port is not None:
            self.gcs_links = Links(
                [(host, config.gcs_port)] * self.n,
                self.link_faults,
                partial(self._on_datagram, GCS_LINK),
                self.links.traffic,  # one set of counters for the report
                speed=config.speed,
                sim_now=self._sim_now,
            )
        self.all_links = [self.links] if self.gcs_links is None else [self.links, self.gcs_links]
        self.clock = SimClock(config.speed, config.tick)
        self._guidance_changed: set[int] = set()

    def _sim_now(self) -> float:
        return self.clock.sim_time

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
        try:
            self.links.open(self.config.bind_base_port)
            if self.gcs_links is not None:
                self.gcs_links.open(self.config.gcs_bind_base_port)
        except OSError:
            self._close_links()
            raise
        self.snapshot = self.fleet.snapshot(self.sim_time)
        self.clock.start(self.step)

    async def stop(self) -> None:
        """Stop the clock and close every socket."""
        await self.clock.stop()
        self._close_links()

    def _close_links(self) -> None:
        for links in self.all_links:
            links.close()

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
        """The port each vehicle's API link bound (empty before start)."""
        return self.links.local_ports

    @property
    def gcs_local_ports(self) -> list[int]:
        """The port each vehicle's ground-station link bound (empty before start or
        without that link)."""
        return [] if self.gcs_links is None else self.gcs_links.local_ports

    @property
    def last_error(self) -> str:
        """The last exception a datagram raised in its handler."""
        return self.links.traffic.last_error

    # ------------------------------------------------------------ faults / truth
    def index_of(self, sysid: int) -> int:
        return self.roster.index_of(sysid)

    def kill(self, sysid: int) -> None:
        """Every link of the vehicle goes silent both ways (it keeps flying on its failsafes)."""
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
        """Extra loss on one vehicle's links, per direction (1.0 = that direction is dead)."""
        self.link_faults.set_link_drop(self.index_of(sysid), up, down)

    def set_latency(self, seconds: float) -> None:
        """Simulated seconds added to every datagram, each way."""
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
        build = self.encoder.build
        for link, (scheduler, links) in enumerate(
            zip(self.schedulers, self.all_links, strict=True)
        ):
            by_vehicle: dict[int, list[bytes]] = {}
            for msgid, indices in scheduler.due(self.sim_time, active):
                for i in indices.tolist():
                    frame = build(i, msgid, snapshot, link)
                    frames = by_vehicle.get(i)
                    if frames is None:
                        by_vehicle[i] = [frame]
                    else:
                        frames.append(frame)
            for i, frames in by_vehicle.items():
                links.send(i, frames)

    # ------------------------------------------------------------ I/O
    def _apply(self, i: int, actions: list[Action], origin: int | None = None) -> None:
        """Carry out what vehicle i asked for; its messages go out as one bundle per link.

        ``origin`` is the link the request came in on, where the reply goes (and whose
        streams SET_MESSAGE_INTERVAL changes); None (the commander speaking on its own),
        COMMAND_ACK and STATUSTEXT go on every link."""
        every = range(len(self.all_links))
        frames: list[list[bytes]] = [[] for _ in every]
        for action in actions:
            on = every if origin is None else (origin,)
            if isinstance(action, Out):
                if action.name == "COMMAND_ACK" and self._ack_lost(i, action.fields["command"]):
                    continue
                if action.name in EVERY_LINK:
                    on = every
                parts = (
                    self.encoder.text_parts(i, action.fields)
                    if action.name == "STATUSTEXT"
                    else [action.fields]
                )
                for link in on:
                    for part in parts:
                        frames[link].append(self.encoder.frame(i, action.name, part, link))
            elif isinstance(action, SetInterval):
                for link in on:
                    self.schedulers[link].set_interval(
                        i, action.msgid, action.interval, self.sim_time
                    )
            elif isinstance(action, SendNow):
                for link in on:
                    frames[link].append(self.encoder.build(i, action.msgid, self.snapshot, link))
            elif isinstance(action, SetSigning):
                self.encoder.signing[i] = (
                    None
                    if is_blank(action.key, action.initial_timestamp)
                    else Signing(action.key, action.initial_timestamp, self.sim_time)
                )
        if self.link_faults.killed[i]:
            return
        for link in every:
            if frames[link]:
                self.all_links[link].send(i, frames[link])

    def _ack_lost(self, i: int, command: int) -> bool:
        """The plan's --drop-ack: the command was carried out, its ACK never leaves."""
        sysid = self.roster.sysids[i]
        if not self.fault_schedule.ack_lost(sysid, command, self.sim_time):
            return False
        self.link_faults.acks_dropped += 1
        return True

    def _on_datagram(self, link: int, i: int, data: bytes, sender: Address) -> None:
        """A datagram that reached vehicle i on ``link``: latch that link's partner, check
        signatures, handle."""
        if self.all_links[link].latch(i, sender):
            # Tell the new partner where the local frame is anchored.
            origin, home = telemetry.GPS_GLOBAL_ORIGIN, telemetry.HOME_POSITION
            self._apply(i, [SendNow(origin), SendNow(home)], link)
        vehicle = self.vehicles[i]
        signing = self.encoder.signing[i]
        traffic = self.links.traffic
        try:
            for incoming in parse_datagram(data, HANDLED):
                sender_id = (incoming.src_sys, incoming.src_comp)
                if signing is not None and not _signature_accepted(signing, incoming):
                    traffic.unsigned_dropped += 1
                    self.refused_from[i][sender_id] += 1
                    continue
                self.handled_from[i][sender_id][incoming.msg.get_type()] += 1
                actions = vehicle.handle(
                    incoming.msg, sender_id, self.sim_time, self.snapshot.kin(i)
                )
                if actions:
                    self._apply(i, actions, link)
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
