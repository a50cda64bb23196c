"""MAVLink over a transport: framing, parsing and encoding, and who each message is for.

pymavlink's ``MAVLink`` object does the MAVLink 2 framing (on an unsigned UDP link the
telemetry the fleet folds in is decoded by :mod:`swarm_ctl.mavlink.fast_decode` into the
same message objects, every other frame by pymavlink; setpoints come encoded from
:mod:`swarm_ctl.mavlink.batch_encode`, :meth:`LinkEndpoint.send_frame`);
:class:`LinkEndpoint` binds one
to a :mod:`swarm_ctl.mavlink.transport` and hands every parsed message to the callback
with the vehicle row it comes from, and its raw bytes to the tap, so the flight log
records exactly what crossed the wire. It never blocks: parsing runs in the transport's
callback and sending only queues bytes.

A link carries one vehicle (its own UDP port, as PX4 SITL's API link 14540 + i) or
several: a telemetry radio or a mesh, a mavlink-router or companion-computer endpoint,
PX4 SITL's port 14549, which every instance from 9 on sends to. That is a *shared* link,
and its vehicles are told apart by system id:

- A link of one vehicle gives that vehicle every message; another system id there is a
  wiring error the fleet notices (:attr:`FleetState.foreign`), as it always was.
- A shared link routes each message by its sender's system id. A system id the mission
  does not put on the link is a :class:`Stranger`: counted, never folded into any
  vehicle's state and never sent anything.
- On a ``udpin`` link each vehicle is answered at the address its autopilot's
  (component 1's) datagrams come from, latched at the first as PX4 latches its partner:
  several vehicles behind one router share an address, PX4 SITL instances each come
  from their own port. What goes to every vehicle (the GCS heartbeat, TIMESYNC) goes
  once to each such address (:meth:`LinkEndpoint.broadcast`), so a router that fans
  it out gets one copy, not one per vehicle.
- One source per vehicle. On every UDP link the address of a system id's first
  autopilot message is latched (:attr:`LinkEndpoint.sources`); an autopilot message
  claiming that system id from another address is a :class:`Spoof`: counted, never
  folded in, never recorded in the tlog (a replay of the log could not tell it from the
  vehicle), and reported with both addresses. A byte stream (TCP, serial) has one peer
  and no addresses; there signing is the only defence.
- With a signing key (:mod:`swarm_ctl.mavlink.signing`) every frame sent is signed, and
  a frame unsigned, wrongly signed or replayed is :class:`Rejected` by the parser before
  anything else looks at it: counted per claimed system id, never folded in or recorded.

:class:`MavConnection` is one vehicle's handle on its link, what commands and parameter
requests need: :meth:`MavConnection.send` goes to that vehicle. Every message swarm-ctl
sends a vehicle names it in ``target_system``, which is what a router or a shared radio
(and PX4 itself, ``evaluate_target_ok``) goes by.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.mavlink import fast_decode, signing
from swarm_ctl.mavlink.links import Link
from swarm_ctl.mavlink.signing import SigningKey
from swarm_ctl.mavlink.transport import Address, Transport, open_transport

OnMessage = Callable[[int, Any], None]
Tap = Callable[[bytes], None]

_AUTOPILOT = mavlink2.MAV_COMP_ID_AUTOPILOT1


@dataclass
class Reported:
    """Something a link keeps hearing that is reported now and then, never per datagram:
    ``messages`` so far, and how many there were at the last report (-1: never)."""

    messages: int = 0
    reported: int = -1
    reported_at: float = -math.inf  # vehicle s of that report

    def due(self, now: float, period: float) -> bool:
        """Report now? When first heard, then once a ``period`` while it keeps coming;
        marks it reported."""
        first = self.reported < 0
        if not first and (self.messages <= self.reported or now - self.reported_at < period):
            return False
        self.reported, self.reported_at = self.messages, now
        return True


@dataclass
class Stranger(Reported):
    """A system id heard on a shared link that the mission does not put there."""

    system_id: int = 0
    component_id: int = 0  # of its first message


@dataclass
class Spoof(Reported):
    """Autopilot messages claiming a vehicle's system id from an address other than the
    one its first came from (the latched source); none is folded in."""

    system_id: int = 0
    latched: Address = ("", 0)
    address: Address = ("", 0)  # the other address, the last one heard


@dataclass
class Rejected(Reported):
    """Frames claiming a system id that the signing check refused: unsigned (or MAVLink
    1, which cannot be signed), or signed with another key or replayed."""

    system_id: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    address: Address | None = None  # where the last one came from (UDP)


class LinkEndpoint:
    """One link's transport and framing, serving the vehicle rows attached to it."""

    def __init__(
        self,
        link: Link,
        on_message: OnMessage,
        tap: Tap | None,
        key: SigningKey | None = None,
        link_id: int = 0,
    ) -> None:
        self.link = link
        self.signed = key is not None
        self.mav = signing.framer(key, link_id)
        self._on_message = on_message
        self._tap = tap
        self._transport: Transport | None = None
        self._datagrams = link.kind in ("udpin", "udpout")
        self.routes: dict[int, int] = {}  # system id → vehicle row
        self.rows: list[int] = []
        self._system_of: dict[int, int] = {}  # vehicle row → its system id (0: any)
        self._only = -1  # the row of a one-vehicle link (it gets every message)
        self._learn = link.kind == "udpin"  # each vehicle answered where it speaks from
        self.sources: dict[int, Address] = {}  # system id → its autopilot's address (UDP)
        self.reply: dict[int, Address] = {}  # row → where that vehicle is (udpin)
        self.destinations: list[Address] = []  # distinct reply addresses, first heard first
        self.strangers: dict[int, Stranger] = {}
        #: system ids that are no vehicle but are listened to (a followed target)
        self.listeners: dict[int, Callable[[Any], None]] = {}
        self.spoofs: dict[int, Spoof] = {}
        self.rejected: dict[int, Rejected] = {}
        self.sent = 0
        self.unsent = 0
        self.bad = 0

    def attach(self, row: int, system_id: int) -> None:
        """Serve vehicle ``row``, which answers with ``system_id`` (0: whatever it says,
        a link of one vehicle only); ValueError if another vehicle of the link has that
        system id (then nothing could tell them apart)."""
        if system_id in self.routes:
            other = self.routes[system_id]
            raise ValueError(
                f"link {self.link}: rows {other} and {row} both have system id {system_id}"
            )
        self.routes[system_id] = row
        self._system_of[row] = system_id
        self.rows.append(row)
        self._only = -1 if self.shared else row

    @property
    def shared(self) -> bool:
        """More than one vehicle on this link."""
        return len(self.rows) > 1

    async def open(self) -> None:
        """Open the transport (OSError if the address is unusable); once."""
        if self._transport is None:
            vehicles = max(1, len(self.rows))  # a listening-only link: one system's telemetry
            self._transport = await open_transport(self.link, self._received, vehicles)

    def _received(self, data: bytes, addr: Address | None) -> None:
        if self._datagrams:
            # A MAVLink frame never spans UDP datagrams: forget any partial frame a
            # corrupt or hostile datagram left behind, or it would swallow the next one.
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            self.mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        source = None if addr is None else (str(addr[0]), int(addr[1]))
        if self._datagrams and not self.signed:  # whole frames: the fast decoder's case
            msgs = fast_decode.parse_datagram(self.mav, data)
        else:
            msgs = self.mav.parse_buffer(data) or []
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self._bad_data(msg, source)
                continue
            listener = self.listeners.get(msg.get_srcSystem())
            if listener is not None and msg.get_srcSystem() not in self.routes:
                self._record(msg)
                listener(msg)
                continue
            row = self._only if self._only >= 0 else self.routes.get(msg.get_srcSystem())
            if row is None:
                self._record(msg)
                self._stranger(msg)
                continue
            if not self._from_its_source(row, msg, source):
                continue
            self._record(msg)
            self._on_message(row, msg)

    def _record(self, msg: Any) -> None:
        if self._tap is not None:
            self._tap(msg.get_msgbuf())

    def _from_its_source(self, row: int, msg: Any, source: Address | None) -> bool:
        """Latch the source of a system id's first autopilot message (and, on udpin,
        answer the vehicle there); False for one from anywhere else, a :class:`Spoof`.
        Other components are not the vehicle (nothing of theirs is folded in) and may
        speak from elsewhere; a byte stream has no addresses."""
        if source is None or msg.get_srcComponent() != _AUTOPILOT:
            return True
        system_id = msg.get_srcSystem()
        latched = self.sources.get(system_id)
        if latched is None:
            self.sources[system_id] = source
            if self._learn and self._system_of[row] in (0, system_id) and row not in self.reply:
                self.reply[row] = source
                if source not in self.destinations:
                    self.destinations.append(source)
            return True
        if latched == source:
            return True
        spoof = self.spoofs.get(system_id)
        if spoof is None:
            spoof = self.spoofs[system_id] = Spoof(system_id=system_id, latched=latched)
        spoof.address = source
        spoof.messages += 1
        return False

    def _bad_data(self, msg: Any, source: Address | None) -> None:
        """A frame the parser refused: garbage, or (signing on) one the check refused."""
        sender = signing.sender_of(msg.data)
        if msg.reason != signing.REJECTED_REASON or sender is None:
            self.bad += 1
            return
        system_id, _, signed = sender
        rejected = self.rejected.get(system_id)
        if rejected is None:
            rejected = self.rejected[system_id] = Rejected(system_id=system_id)
        rejected.messages += 1
        if signed:
            rejected.bad_signature += 1
        else:
            rejected.unsigned += 1
        rejected.address = source

    def _stranger(self, msg: Any) -> None:
        system_id = msg.get_srcSystem()
        stranger = self.strangers.get(system_id)
        if stranger is None:
            stranger = self.strangers[system_id] = Stranger(
                system_id=system_id, component_id=msg.get_srcComponent()
            )
        stranger.messages += 1

    # -- sending ----------------------------------------------------------------------

    def send(self, msg: Any, row: int) -> bool:
        """Encode and queue one message to vehicle ``row``; False if it has nowhere to
        go yet (a udpin link before that vehicle was heard)."""
        to: Address | None = None
        if self._learn:
            to = self.reply.get(row)
            if to is None:
                self.unsent += 1
                return False
        return self._write(msg, (to,))

    def broadcast(self, msg: Any) -> bool:
        """One copy of ``msg`` to each address the link's vehicles are at (one send on a
        link with a single peer); False if none could go."""
        if not self._learn:
            return self._write(msg, (None,))
        if not self.destinations:
            self.unsent += 1
            return False
        return self._write(msg, self.destinations)

    def ready(self, row: int) -> bool:
        """Can a frame go to vehicle ``row`` now (open, and on udpin heard from)? If
        not, counted unsent, as :meth:`send` counts it."""
        if self._transport is not None and (not self._learn or row in self.reply):
            return True
        self.unsent += 1
        return False

    def send_frame(self, raw: bytes, row: int) -> bool:
        """Queue one frame encoded elsewhere (:mod:`batch_encode`) for vehicle ``row``,
        which :meth:`ready` said can be sent, with a sequence number from
        :meth:`take_seq`."""
        return self._deliver(raw, (self.reply[row] if self._learn else None,))

    def take_seq(self) -> tuple[int, tuple[bytes, int, int] | None]:
        """The sequence number (and, signing, the key, link id and timestamp) of the
        next frame this link sends, which is then taken: what :meth:`_write` gives
        ``msg.pack``, for a frame encoded elsewhere."""
        seq = self.mav.seq
        self.mav.seq = (seq + 1) % 256
        if not self.signed:
            return seq, None
        sign = self.mav.signing
        signing.keep_up_with_the_clock(self.mav)
        stamp = sign.timestamp
        sign.timestamp += 1
        return seq, (sign.secret_key, sign.link_id, stamp)

    def _write(self, msg: Any, to: tuple[Address | None, ...] | list[Address]) -> bool:
        """Pack once (one sequence number), send to each of ``to`` (None: the peer)."""
        if self._transport is None:
            return False
        if self.signed:
            signing.keep_up_with_the_clock(self.mav)
        raw = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256  # pack() does not advance it; send() would
        return self._deliver(raw, to)

    def _deliver(self, raw: bytes, to: tuple[Address | None, ...] | list[Address]) -> bool:
        """Send one encoded frame to each of ``to``, count it, record it once."""
        assert self._transport is not None
        ok = False
        for addr in to:
            if self._transport.send(raw, addr):
                ok = True
                self.sent += 1
            else:
                self.unsent += 1
        if ok and self._tap is not None:
            self._tap(raw)
        return ok

    def peer(self, row: int) -> str:
        """Where vehicle ``row`` is, as far as this link knows."""
        if self._transport is None:
            return "(closed)"
        if self._learn:
            addr = self.reply.get(row)
            return f"{addr[0]}:{addr[1]}" if addr else "(not heard yet)"
        return self._transport.peer

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None


class MavConnection:
    """Vehicle row ``index``'s MAVLink connection: its handle on the link it is on."""

    def __init__(self, index: int, link: Link, on_message: OnMessage, tap: Tap | None) -> None:
        """Vehicle ``index`` alone on ``link`` (its own endpoint)."""
        endpoint = LinkEndpoint(link, on_message, tap)
        endpoint.attach(index, 0)  # alone on the link: every message is its own
        self._bind(index, endpoint)

    @classmethod
    def on(cls, endpoint: LinkEndpoint, index: int) -> MavConnection:
        """Vehicle ``index``'s handle on ``endpoint`` (already attached to it)."""
        conn = cls.__new__(cls)
        conn._bind(index, endpoint)
        return conn

    def _bind(self, index: int, endpoint: LinkEndpoint) -> None:
        self.index = index
        self.endpoint = endpoint
        self.link = endpoint.link

    async def open(self) -> None:
        """Open the link (OSError if the address is unusable); a no-op if it is open."""
        await self.endpoint.open()

    def send(self, msg: Any) -> bool:
        """Encode and queue one message to this vehicle; False if it has nowhere to go."""
        return self.endpoint.send(msg, self.index)

    @property
    def mav(self) -> Any:
        """The link's pymavlink framer (shared with the link's other vehicles)."""
        return self.endpoint.mav

    @property
    def sent(self) -> int:
        """Messages sent on the link (all its vehicles' on a shared link)."""
        return self.endpoint.sent

    @property
    def unsent(self) -> int:
        """Messages the link could not send (all its vehicles' on a shared link)."""
        return self.endpoint.unsent

    @property
    def bad(self) -> int:
        """Garbled frames the link received."""
        return self.endpoint.bad

    @property
    def peer(self) -> str:
        """Where the vehicle is, as far as this link knows."""
        return self.endpoint.peer(self.index)

    def close(self) -> None:
        self.endpoint.close()
