"""MAVLink over a transport: framing, parsing and encoding, and who each message is for.

pymavlink's ``MAVLink`` object does the MAVLink 2 framing; :class:`LinkEndpoint` binds one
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
- On a shared ``udpin`` link each vehicle is answered at the address its autopilot's
  (component 1's) datagrams come from, latched at the first as PX4 latches its partner:
  several vehicles behind one router share an address, PX4 SITL instances each come
  from their own port. What goes to every vehicle (the GCS heartbeat, TIMESYNC) goes
  once to each such address (:meth:`LinkEndpoint.broadcast`), so a router that fans
  it out gets one copy, not one per vehicle.

:class:`MavConnection` is one vehicle's handle on its link, what commands and parameter
requests need: :meth:`MavConnection.send` goes to that vehicle. Every message swarm-ctl
sends a vehicle names it in ``target_system``, which is what a router or a shared radio
(and PX4 itself, ``evaluate_target_ok``) goes by.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.mavlink.gcs import GCS_COMPONENT_ID, GCS_SYSTEM_ID
from swarm_ctl.mavlink.links import Link
from swarm_ctl.mavlink.transport import Address, Transport, open_transport

OnMessage = Callable[[int, Any], None]
Tap = Callable[[bytes], None]

_AUTOPILOT = mavlink2.MAV_COMP_ID_AUTOPILOT1


@dataclass
class Stranger:
    """A system id heard on a shared link that the mission does not put there."""

    system_id: int
    component_id: int  # of its first message
    messages: int = 0
    reported: int = -1  # ``messages`` when last reported (-1: never)
    reported_at: float = float("-inf")  # vehicle s of that report


class LinkEndpoint:
    """One link's transport and framing, serving the vehicle rows attached to it."""

    def __init__(self, link: Link, on_message: OnMessage, tap: Tap | None) -> None:
        self.link = link
        self.mav = mavlink2.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
        self.mav.robust_parsing = True
        self._on_message = on_message
        self._tap = tap
        self._transport: Transport | None = None
        self._datagrams = link.kind in ("udpin", "udpout")
        self.routes: dict[int, int] = {}  # system id → vehicle row
        self.rows: list[int] = []
        self._only = -1  # the row of a one-vehicle link (it gets every message)
        self._learn = False  # shared udpin: each vehicle answered at its own address
        self.reply: dict[int, Address] = {}  # row → where that vehicle is (shared udpin)
        self.destinations: list[Address] = []  # distinct reply addresses, first heard first
        self.strangers: dict[int, Stranger] = {}
        self.sent = 0
        self.unsent = 0
        self.bad = 0

    def attach(self, row: int, system_id: int) -> None:
        """Serve vehicle ``row``, which answers with ``system_id``; ValueError if another
        vehicle of the link has that system id (then nothing could tell them apart)."""
        if system_id in self.routes:
            other = self.routes[system_id]
            raise ValueError(
                f"link {self.link}: rows {other} and {row} both have system id {system_id}"
            )
        self.routes[system_id] = row
        self.rows.append(row)
        shared = len(self.rows) > 1
        self._only = -1 if shared else row
        self._learn = shared and self.link.kind == "udpin"

    @property
    def shared(self) -> bool:
        """More than one vehicle on this link."""
        return len(self.rows) > 1

    async def open(self) -> None:
        """Open the transport (OSError if the address is unusable); once."""
        if self._transport is None:
            self._transport = await open_transport(self.link, self._received, len(self.rows))

    def _received(self, data: bytes, addr: Address | None) -> None:
        if self._datagrams:
            # A MAVLink frame never spans UDP datagrams: forget any partial frame a
            # corrupt or hostile datagram left behind, or it would swallow the next one.
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            self.mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        msgs = self.mav.parse_buffer(data) or ()
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.bad += 1
                continue
            if self._tap is not None:
                self._tap(msg.get_msgbuf())
            if self._only >= 0:
                self._on_message(self._only, msg)
                continue
            row = self.routes.get(msg.get_srcSystem())
            if row is None:
                self._stranger(msg)
                continue
            if self._learn and row not in self.reply and addr is not None:
                self._latch(row, addr, msg)
            self._on_message(row, msg)

    def _latch(self, row: int, addr: Address, msg: Any) -> None:
        """The vehicle's autopilot is at ``addr``: answer it there from now on (its
        camera or a companion computer may speak from elsewhere, and is not it)."""
        if msg.get_srcComponent() != _AUTOPILOT:
            return
        self.reply[row] = addr
        if addr not in self.destinations:
            self.destinations.append(addr)

    def _stranger(self, msg: Any) -> None:
        system_id = msg.get_srcSystem()
        stranger = self.strangers.get(system_id)
        if stranger is None:
            stranger = self.strangers[system_id] = Stranger(system_id, msg.get_srcComponent())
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

    def _write(self, msg: Any, to: tuple[Address | None, ...] | list[Address]) -> bool:
        """Pack once (one sequence number), send to each of ``to`` (None: the peer)."""
        if self._transport is None:
            return False
        raw = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256  # pack() does not advance it; send() would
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
