"""Fuzz targets: the controller's and the stub's receive paths, in process, no sockets.

Each target takes raw datagrams exactly where its UDP reader hands them over, and after
each one checks that its state is still one the rest of the program can live with
(:meth:`check`, raising :class:`InvariantError`). An exception escaping ``feed`` or
``tick`` is a finding too; the targets never catch one.

- :class:`ControllerTarget`: a :class:`~swarm_ctl.mavlink.swarm.Swarm` of five vehicle
  rows on three links that are never opened: row 0 alone on a UDP link, rows 1-3 sharing
  one (told apart by system id), row 4 on a TCP byte stream (frames may span reads).
  Every datagram goes to all three through ``LinkEndpoint._received``, the transports'
  ``on_data`` callback: pymavlink's parser → routing by system id → the flight log's tap
  → ``FleetState.apply`` → the COMMAND_ACK and PARAM_VALUE mailboxes, which have
  requests outstanding so replies really get delivered.
- :class:`StubTarget`: a :class:`~sitl_stub.Stub` of three vehicles whose sockets are
  replaced by a capture (what the stub sends is kept and checked: every frame it sends
  must parse, with pymavlink, as a good frame). Datagrams go in through
  ``Stub._on_datagram`` (the endpoint's receive callback: signing, ``parse_datagram``,
  the receiver, commander, commands, parameters, setpoints), and ``tick`` runs the
  stub's whole step (physics, commanders, failsafes, telemetry). The stub counts a
  handler exception instead of dying (``traffic.handler_errors``): for the fuzzer any
  such count is an escaped exception.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from sitl_stub import Stub, StubConfig
from sitl_stub.dynamics import Guidance
from sitl_stub.links import API_LINK
from sitl_stub.modes import Mode
from swarm_ctl.clock import VehicleClock
from swarm_ctl.mavlink.fleet import ORIGIN_UNKNOWN
from swarm_ctl.mavlink.links import Link
from swarm_ctl.mavlink.swarm import Swarm
from swarm_ctl.record.flight_log import FlightLog
from swarm_ctl.view import serialize
from swarm_ctl.view.snapshot import vehicle_views

#: vehicle seconds between two fuzzed datagrams (the stub ticks that much after each)
DATAGRAM_DT = 0.05
#: A MAVLink 2 frame's largest size: header 10, payload 255, CRC 2, signature 13.
MAX_FRAME = 280
HOME = (47.397742, 8.545594, 488.0)
#: commands and parameters the controller's mailboxes wait for while it is fuzzed
ACK_KEYS = (
    mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
    mavlink2.MAV_CMD_DO_SET_MODE,
    mavlink2.MAV_CMD_NAV_LAND,
)
PARAM_KEYS = ("MPC_XY_VEL_MAX", "MPC_ACC_HOR_MAX", "NOPE")


class StepClock(VehicleClock):
    """Vehicle time that moves only when told (one tick per datagram): replays repeat."""

    def __init__(self) -> None:
        super().__init__(1.0)
        self.t = 0.0

    def now(self) -> float:
        return self.t


class InvariantError(AssertionError):
    """A target's state after a datagram is one the program cannot live with."""


def _require(ok: bool, what: str) -> None:
    if not ok:
        raise InvariantError(what)


def _no_inf(a: np.ndarray, what: str) -> None:
    _require(not np.isinf(a).any(), f"{what} holds ±inf: {a.tolist()}")


# ====================================================================== controller
class ControllerTarget:
    """The controller's receive path for five vehicles on three links."""

    SYSTEM_IDS = (1, 2, 3, 4, 5)
    ADDRESSES = (("127.0.0.1", 14540), ("10.0.0.2", 14550), ("10.0.0.3", 14551))

    def __init__(self, log_dir: Path | None = None) -> None:
        own, shared, stream = (
            Link("udpin", "0.0.0.0", 14540),
            Link("udpin", "0.0.0.0", 14549),
            Link("tcp", "127.0.0.1", 5760),
        )
        self.log = FlightLog(log_dir) if log_dir is not None else None
        tap = self.log.mavlink if self.log is not None else self._count_tap
        self.tapped = 0
        self.clock = StepClock()
        self.swarm = Swarm(
            list(range(1, 6)),
            list(self.SYSTEM_IDS),
            [own, shared, shared, shared, stream],
            HOME,
            self.clock,
            20.0,
            tap=tap,
        )
        self.endpoints = self.swarm.endpoints
        self.queues: dict[tuple[str, int, Hashable], Any] = {}
        self._expect()
        self.datagrams = 0
        self.delivered = 0  # replies that reached a waiting mailbox queue

    def _count_tap(self, raw: bytes) -> None:
        _require(isinstance(raw, bytes | bytearray), f"tap got {type(raw).__name__}")
        self.tapped += 1

    def _expect(self) -> None:
        """Outstanding requests on every row, as bring-up has them."""
        for row in range(len(self.SYSTEM_IDS)):
            for command in ACK_KEYS:
                self.queues["ack", row, command] = self.swarm.acks.expect(row, command)
            for name in PARAM_KEYS:
                self.queues["param", row, name] = self.swarm.params.expect(row, name)

    def close(self) -> None:
        if self.log is not None:
            self.log.close()

    # -- driving ---------------------------------------------------------------
    @property
    def frames_in(self) -> int:
        """Frames that parsed, summed over the three links."""
        return self.log.packets if self.log is not None else self.tapped

    def feed(self, data: bytes, k: int = 0) -> None:
        """One datagram to every link (the shared one from the ``k``-th address)."""
        self.datagrams += 1
        self.clock.t += DATAGRAM_DT
        addr = self.ADDRESSES[k % len(self.ADDRESSES)]
        self.endpoints[0]._received(data, self.ADDRESSES[0])
        self.endpoints[1]._received(data, addr)
        self.endpoints[2]._received(data, None)

    def tick(self) -> None:
        """What the flight reads every control tick, and what a viewer shows."""
        fleet = self.swarm.fleet
        now = self.clock.now()
        views = vehicle_views(
            fleet,
            list(range(1, 6)),
            now=now,
            link_timeout=1.0,
            phase="fuzz",
            law=None,
            target=(0.0, 0.0),
            drops={},
            message="",
        )
        serialize.dumps(serialize.snapshot(views))  # refuses NaN: the dashboard's promise
        for row in range(fleet.n):
            fleet.recent_text(row, -math.inf)
        fleet.failsafe()
        fleet.battery_critical()
        fleet.to_local(np.ones((fleet.n, 2)))
        self.swarm.stranger_reports()

    # -- invariants --------------------------------------------------------------
    def check(self) -> None:
        self._check_fleet()
        self._check_links()
        self._check_mailboxes()

    def _check_fleet(self) -> None:
        f = self.swarm.fleet
        ids = f.expected_system_ids
        _require(bool((f.received >= 0).all() and (f.lost >= 0).all()), "negative counters")
        _require(bool(((f.last_seq >= -1) & (f.last_seq <= 255)).all()), "sequence off 0..255")
        _require(bool(((f.heard_system_id == 0) | (f.heard_system_id == ids)).all()), "heard id")
        battery = f.battery[~np.isnan(f.battery)]
        _require(bool(((battery >= 0) & (battery <= 1)).all()), f"battery {f.battery.tolist()}")
        for name in ("local", "local_vel", "boot_s", "origin_up", "convergence", "rtt"):
            _no_inf(getattr(f, name), name)
        rtt = f.rtt[~np.isnan(f.rtt)]
        _require(bool((rtt >= 0).all()), f"rtt {f.rtt.tolist()}")
        known = f.origin_source != ORIGIN_UNKNOWN
        located = np.isfinite(f.origin_en).all(axis=1) & np.isfinite(f.frames).all(axis=(0, 1))
        _require(
            bool((known == located).all()),
            f"origin source {f.origin_source.tolist()} but origin {f.origin_en.tolist()}",
        )
        _require(bool(np.isfinite(f.convergence).all()), "convergence not finite")
        turn = np.hypot(f._turn[:, 0], f._turn[:, 1])
        _require(bool(np.allclose(turn, 1.0)), f"turn not a rotation: {turn.tolist()}")
        pos, alt = f.pos, f.alt
        where = f.located
        _require(bool(np.isfinite(pos[where]).all()), f"located but position {pos.tolist()}")
        _no_inf(alt, "alt")
        loss = f.loss()
        _require(bool(((loss >= 0) & (loss <= 1)).all()), f"loss {loss.tolist()}")
        for row in range(f.n):
            _require(isinstance(f.mode(row), str), "mode name")
            _require(len(f.texts[row]) <= 20, "texts unbounded")
            _require(all(isinstance(t, str) for _, _, t in f.texts[row]), "text not str")
            _require(all(0 <= s < 256 for s in f.foreign[row]), f"foreign {f.foreign[row]}")
            _require(len(f.foreign[row]) <= 255, "foreign unbounded")

    def _check_links(self) -> None:
        for endpoint in self.endpoints:
            _require(endpoint.bad >= 0 and endpoint.sent == 0, "link counters")
            pending = len(endpoint.mav.buf) - endpoint.mav.buf_index
            _require(pending <= 4 * MAX_FRAME, f"parser buffer holds {pending} bytes")
            for system_id, stranger in endpoint.strangers.items():
                _require(system_id not in endpoint.routes, f"stranger {system_id} is routed")
                _require(stranger.messages >= 1, "stranger without messages")
            _require(set(endpoint.reply) <= set(endpoint.rows), "reply for a row not on link")
            _require(len(endpoint.destinations) <= len(endpoint.rows), "destinations unbounded")

    def _check_mailboxes(self) -> None:
        for (kind, row, key), queue in self.queues.items():
            while not queue.empty():
                msg = queue.get_nowait()
                self.delivered += 1
                _require(msg.get_srcSystem() == self.SYSTEM_IDS[row], "reply from another id")
                _require(msg.get_srcComponent() == 1, "reply not from the autopilot")
                if kind == "ack":
                    _require(msg.command == key, f"ACK of {msg.command} for {key}")
                    _require(msg.target_system in (0, 255), "ACK for another GCS")
                else:
                    name = msg.param_id
                    _require(name.rstrip("\x00") == key, f"PARAM_VALUE {name!r} for {key}")

    def signature(self) -> tuple[Hashable, ...]:
        """What the last datagram did, coarsely (a new one makes the datagram
        interesting for the corpus)."""
        f = self.swarm.fleet
        return (
            tuple(e.bad > 0 for e in self.endpoints),
            tuple(bool(e.strangers) for e in self.endpoints),
            tuple(f.origin_source.tolist()),
            tuple(f.heard_system_id.tolist()),
            tuple(bool(f) for f in f.foreign),
        )


# ====================================================================== stub
class _Capture:
    """Stands in for a vehicle's UDP endpoint: keeps what the stub sends."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.closed = False
        self.sent: list[bytes] = []

    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        self.sent.append(bytes(data))

    def close(self) -> None:
        self.closed = True


class StubTarget:
    """Three stub vehicles (system ids 1-3) fed datagrams and ticked, no sockets."""

    SENDERS = (("127.0.0.1", 14540), ("127.0.0.1", 14541), ("10.0.0.9", 5000))
    N = 3

    def __init__(self, tick: float = DATAGRAM_DT) -> None:
        self.stub = Stub(StubConfig(vehicles=self.N, seed=0))
        self.captures = [_Capture(14580 + i) for i in range(self.N)]
        self.stub.links.endpoints = self.captures  # type: ignore[assignment]
        self.dt = tick
        # pymavlink, not the stub's own parser, checks what the stub sends
        self.reader = mavlink2.MAVLink(None)
        self.reader.robust_parsing = True
        self.frames_out = 0
        self.acks: set[tuple[int, int]] = set()
        self.datagrams = 0
        self.frames_in = 0  # frames that reached a vehicle's receiver
        self.recorded: list[bytes] | None = None  # a list: vehicle 0's datagrams go there too
        for vehicle in self.stub.vehicles:
            vehicle.handle = self._counted(vehicle.handle)  # type: ignore[method-assign]

    def _counted(self, handle: Any) -> Any:
        def counted(*args: Any) -> Any:
            self.frames_in += 1
            return handle(*args)

        return counted

    def close(self) -> None:
        self.stub.links.close()

    def feed(self, data: bytes, k: int = 0) -> None:
        """One datagram to vehicle ``k mod N`` from one of three senders."""
        self.datagrams += 1
        self.stub._on_datagram(API_LINK, k % self.N, data, self.SENDERS[k % len(self.SENDERS)])
        _require(
            self.stub.links.traffic.handler_errors == 0,
            f"a datagram raised in the stub: {self.stub.last_error}",
        )
        self._read_output()

    def tick(self) -> None:
        self.stub.step(self.dt)
        self._read_output()

    def _read_output(self) -> None:
        if self.recorded is not None:
            self.recorded += self.captures[0].sent
        for capture in self.captures:
            for datagram in capture.sent:
                self.reader.buf = bytearray()
                self.reader.buf_index = 0
                self.reader.expected_length = mavlink2.HEADER_LEN_V1 + 2
                for msg in self.reader.parse_buffer(datagram) or ():
                    if msg.get_type() == "BAD_DATA":
                        raise InvariantError(f"stub sent a bad frame: {msg}")
                    self.frames_out += 1
                    if msg.get_type() == "COMMAND_ACK":
                        self.acks.add((msg.command, msg.result))
                leftover = len(self.reader.buf) - self.reader.buf_index
                _require(leftover == 0, f"stub sent {leftover} bytes that are no frame")
            capture.sent.clear()

    def check(self) -> None:
        stub = self.stub
        pos, vel = stub.fleet.pos, stub.fleet.vel
        _require(bool(np.isfinite(pos).all()), f"position {pos.tolist()}")
        _require(bool(np.isfinite(vel).all()), f"velocity {vel.tolist()}")
        for i, v in enumerate(stub.vehicles):
            c = v.commander
            _require(isinstance(c.mode, Mode) and isinstance(c.intent, Mode), "mode not a Mode")
            _require(not c.in_air or c.armed, f"vehicle {i} in the air disarmed")
            _require(c.failsafe is None or c.armed, f"vehicle {i} failsafe while disarmed")
            _require(c.armed or c.guidance == Guidance(), f"vehicle {i} guided while disarmed")
            _require(bool(stub.fleet.armed[i]) == c.armed, f"vehicle {i} arming out of sync")
            _require(0.0 <= c.battery.charge <= 1.0, f"battery {c.battery.charge}")
            _require(all(math.isfinite(x) for x in v.params.values), f"params {v.params.values}")
            _require(all(math.isfinite(x) for x in c.home), f"home {c.home}")
        for msgid, interval in stub.scheduler.interval.items():
            _require(bool((np.isfinite(interval) & (interval >= 0)).all()), f"interval {msgid}")

    def signature(self) -> tuple[Hashable, ...]:
        vehicles = self.stub.vehicles
        return (
            tuple(v.mode.name for v in vehicles),
            tuple(v.armed for v in vehicles),
            tuple(v.in_air for v in vehicles),
            tuple(v.failsafe.cause if v.failsafe else "" for v in vehicles),
            tuple(self.stub.encoder.signing[i] is not None for i in range(self.N)),
            len(self.acks),
        )

    def report(self) -> None:
        """The ground truth the stub writes at exit must still be JSON."""
        import json

        json.dumps(self.stub.truth(), allow_nan=False)
