"""The swarm's MAVLink I/O: every vehicle's link, receiving, heartbeats, setpoints.

This module knows how to talk to N vehicles and nothing about the flight: it folds
every received message into :class:`FleetState`, routes COMMAND_ACKs, sends the GCS
heartbeat and TIMESYNC pings, and streams the current velocity setpoints at a fixed
rate. The flight sequence (:mod:`swarm_ctl.flight.sequence`) decides what the setpoints are.

Setpoint path. The control task calls :meth:`Swarm.publish` with new setpoints; the
streamer task wakes at once and sends them, and otherwise re-sends the last ones every
period, which is PX4's offboard proof of life. Receiving happens in the transports'
callbacks, so neither a slow consumer nor the control computation can hold a setpoint
back for longer than one event-loop turn.

Passive mode (``open(passive=True)``, for ``watch``: aircraft somebody else flies). The
swarm receives and folds telemetry as always but sends nothing except, with
``heartbeat=True``, the GCS HEARTBEAT at 1 Hz (so PX4 and routers see a ground station
on the link; it commands nothing); with ``heartbeat=False`` it sends nothing at all.
There is no TIMESYNC and no setpoint stream; :meth:`Swarm.publish` and
:meth:`Swarm.start_streaming` raise :class:`PassiveError`, and every connection refuses
any other message (a command, a parameter request) with the same error, so no code
path above can reach a watched aircraft. ``reads=True`` (for ``check``, the pre-flight
check) lets questions out as well: PARAM_REQUEST_READ and MAV_CMD_REQUEST_MESSAGE,
which change nothing on the vehicle; a mode, arming, a setpoint or a PARAM_SET still
cannot leave.

Shared links. Vehicles whose links are equal share one endpoint (one socket), which
tells them apart by system id (:mod:`swarm_ctl.mavlink.connection`). A system id heard
there that the mission does not put on the link is never folded in; it comes out of
:meth:`Swarm.stranger_reports` once when first heard and then at most once every
:data:`STRANGER_REPORT_PERIOD` while it keeps talking, never per datagram.

A followed target (:meth:`Swarm.follow`, a mission's ``target.follow``) is another
system listened to on a link: on a vehicles' link its system id is taken out before it
could count as a stranger; on a link of its own the endpoint is passive and sends
nothing. Its reports go to a :class:`~swarm_ctl.mavlink.target_source.FollowedTarget`,
never into the fleet.

Who may speak for a vehicle (``docs/security.md``). A vehicle's messages come from one
address, latched at its first (:class:`~swarm_ctl.mavlink.connection.Spoof`); with a
signing key only correctly signed ones count
(:class:`~swarm_ctl.mavlink.connection.Rejected`); a position that moved faster than a
multicopter can fly is held back (:class:`~swarm_ctl.mavlink.fleet.FleetState`); and a
COMMAND_ACK for a command this ground station did not send means somebody else commands
the vehicle. :meth:`Swarm.security_reports` gives each of these as an event, rate-limited
like the strangers.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.clock import VehicleClock
from swarm_ctl.mavlink import gcs
from swarm_ctl.mavlink.batch_encode import BatchEncoder
from swarm_ctl.mavlink.commands import ack_is_ours, ack_mailbox
from swarm_ctl.mavlink.connection import (
    LinkEndpoint,
    MavConnection,
    OnMessage,
    Reported,
    Stranger,
    Tap,
)
from swarm_ctl.mavlink.fleet import BoolArray, FleetState, FloatArray
from swarm_ctl.mavlink.gcs import GCS_COMPONENT_ID, GCS_SYSTEM_ID
from swarm_ctl.mavlink.links import Link
from swarm_ctl.mavlink.param_protocol import param_mailbox
from swarm_ctl.mavlink.signing import SigningKey
from swarm_ctl.mavlink.target_source import FollowedTarget
from swarm_ctl.mavlink.transport import Address

#: SET_POSITION_TARGET_LOCAL_NED type_mask: use vx, vy, vz only (ignore position,
#: acceleration, yaw and yaw rate; PX4 then holds the current heading).
VELOCITY_MASK = (
    mavlink2.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_Z_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)


#: Vehicle seconds between two reports of one unknown system id that keeps talking,
#: and of any other thing a link keeps hearing (spoofs, rejected frames, foreign ACKs).
STRANGER_REPORT_PERIOD = 10.0
REPORT_PERIOD = STRANGER_REPORT_PERIOD


def _address(addr: Address | None) -> str | None:
    return None if addr is None else f"{addr[0]}:{addr[1]}"


@dataclass
class ForeignAcks(Reported):
    """COMMAND_ACKs from one vehicle for commands this ground station did not send (or
    addressed to another ground station): somebody else commands the vehicle."""

    last: dict[str, Any] = field(default_factory=dict)  # the last one's fields


class PassiveError(RuntimeError):
    """Something tried to send to a vehicle over a passive (watch-only) swarm."""


def _is_gcs_heartbeat(msg: Any) -> bool:
    return bool(msg.get_type() == "HEARTBEAT" and msg.type == mavlink2.MAV_TYPE_GCS)


def _is_question(msg: Any) -> bool:
    """A message that only asks: read a parameter, or send one message once."""
    kind = msg.get_type()
    if kind == "PARAM_REQUEST_READ":
        return True
    return bool(kind == "COMMAND_LONG" and msg.command == mavlink2.MAV_CMD_REQUEST_MESSAGE)


class _Endpoint(LinkEndpoint):
    """A link that a passive swarm restricts to the GCS heartbeat (or to nothing): the
    wire-level guarantee of passive mode, whoever calls :meth:`send` or :meth:`broadcast`."""

    def __init__(
        self,
        link: Link,
        on_message: OnMessage,
        tap: Tap | None,
        key: SigningKey | None = None,
        link_id: int = 0,
    ) -> None:
        super().__init__(link, on_message, tap, key, link_id)
        self.passive = False
        self.heartbeat = True  # when passive: the GCS heartbeat may still go out
        self.commands = False  # when passive: an operator's COMMAND_LONG may go out
        self.reads = False  # when passive: parameter reads and message requests may go out

    def _allowed(self, msg: Any) -> bool:
        if not self.passive:
            return True
        if self.commands and msg.get_type() == "COMMAND_LONG":
            return True
        if self.reads and _is_question(msg):
            return True
        return self.heartbeat and _is_gcs_heartbeat(msg)

    def send_frame(self, raw: bytes, row: int) -> bool:
        if self.passive:  # only setpoints come this way, and a passive link sends none
            raise PassiveError(f"link {self.link} is passive: refusing a setpoint frame")
        return super().send_frame(raw, row)

    def _write(self, msg: Any, to: tuple[Address | None, ...] | list[Address]) -> bool:
        if not self._allowed(msg):
            allowed = "nothing but the GCS heartbeat" if self.heartbeat else "nothing"
            if self.reads:
                allowed += " and questions (parameter reads, message requests)"
            raise PassiveError(
                f"link {self.link} is passive (it sends {allowed}): refusing {msg.get_type()}"
            )
        return super()._write(msg, to)


class Swarm:
    """MAVLink connections to every vehicle of a mission, plus the shared telemetry."""

    def __init__(
        self,
        vehicle_ids: list[int],
        system_ids: list[int],
        links: list[Link],
        home: tuple[float, float, float],
        clock: VehicleClock,
        rate: float,
        tap: Callable[[bytes], None] | None = None,
        key: SigningKey | None = None,
        max_speed: float | None = None,
    ) -> None:
        """``key``: sign every link with it and fold in only what is signed with it.
        ``max_speed``: the mission's horizontal speed limit, from which the fleet
        bounds how fast a vehicle can plausibly move (:class:`FleetState`)."""
        self.vehicle_ids = vehicle_ids  # the mission's names for the vehicles (logs, people)
        self.system_ids = system_ids  # MAVLink system ids (1..255; unique on a link)
        self.clock = clock
        self.rate = rate
        self.fleet = FleetState(np.array(system_ids, dtype=np.int64), home)
        if max_speed is not None:
            self.fleet.bound_speed(max_speed)
        self.key = key
        self.acks = ack_mailbox()
        self.foreign_acks = [ForeignAcks() for _ in vehicle_ids]
        self.jump_reports = [Reported() for _ in vehicle_ids]
        self._accepted_reported = np.zeros(len(vehicle_ids), np.int64)
        self.params = param_mailbox()
        self.endpoints: list[_Endpoint] = []  # one per distinct link, in first-use order
        self._tap = tap
        self.conns = self._connect(links, tap)  # one per vehicle row
        self._endpoint_of = [conn.endpoint for conn in self.conns]
        n = len(vehicle_ids)
        self.v_sp = np.zeros((n, 3))  # NED velocity setpoints
        self._system_ids = np.array(system_ids, np.int64)
        self._setpoints = BatchEncoder(
            mavlink2.MAVLink_set_position_target_local_ned_message, GCS_SYSTEM_ID, GCS_COMPONENT_ID
        )
        self.streaming = np.zeros(n, bool)
        self._new_setpoints = asyncio.Event()
        self._tasks: list[asyncio.Task[None]] = []
        self.setpoints_sent = 0
        self.passive = False
        self.home = home
        self.followed: dict[tuple[Link, int], FollowedTarget] = {}
        #: links that carry no vehicle, only a followed target: listened to, sent nothing
        self.listening: list[_Endpoint] = []
        self._opened = False

    def follow(self, link: Link, system_id: int) -> FollowedTarget:
        """Listen to ``system_id`` on ``link`` as a target (before :meth:`open`): on a
        vehicles' link its messages are taken out before they could count as a
        stranger's; another link gets an endpoint of its own that flies nothing."""
        key = (link, system_id)
        if key in self.followed:
            return self.followed[key]
        known = self.endpoints + self.listening
        endpoint = next((e for e in known if e.link == link), None)
        if endpoint is None:
            if self._opened:
                raise RuntimeError(f"follow {link} before the swarm opens its links")
            endpoint = _Endpoint(link, self._on_message, self._tap, self.key, len(known))
            self.listening.append(endpoint)
        if system_id in endpoint.routes:
            raise ValueError(f"system id {system_id} on link {link} is a vehicle of the mission")
        target = self.followed[key] = FollowedTarget(system_id, (self.home[0], self.home[1]))
        endpoint.listeners[system_id] = lambda msg: target.apply(msg, self.clock.now())
        return target

    def _connect(self, links: list[Link], tap: Tap | None) -> list[MavConnection]:
        """Each vehicle's handle on its link; vehicles with equal links share one
        endpoint. ValueError if two of them share a link and a system id."""
        by_link: dict[Link, _Endpoint] = {}
        conns = []
        for i, link in enumerate(links):
            endpoint = by_link.get(link)
            if endpoint is None:
                endpoint = by_link[link] = _Endpoint(
                    link, self._on_message, tap, self.key, len(self.endpoints)
                )
                self.endpoints.append(endpoint)
            try:
                endpoint.attach(i, self.system_ids[i])
            except ValueError:
                other = self.vehicle_ids[endpoint.routes[self.system_ids[i]]]
                raise ValueError(
                    f"vehicles {other} and {self.vehicle_ids[i]} share link {link} and "
                    f"system id {self.system_ids[i]}: nothing could tell them apart"
                ) from None
            conns.append(MavConnection.on(endpoint, i))
        return conns

    def _vehicles(self, endpoint: LinkEndpoint) -> str:
        ids = [str(self.vehicle_ids[row]) for row in endpoint.rows]
        if not ids:
            return "the followed target"
        return f"vehicle{'s' if len(ids) > 1 else ''} {', '.join(ids)}"

    # -- lifecycle ----------------------------------------------------------------------

    async def open(
        self,
        passive: bool = False,
        heartbeat: bool = True,
        commands: bool = False,
        reads: bool = False,
    ) -> None:
        """Open every link and start the background tasks.

        ``passive``: receive only; send the GCS heartbeat (``heartbeat``) or nothing
        (see the module docstring). ``heartbeat=False`` applies to passive mode only: an
        active swarm always sends it, or PX4 would refuse to arm (NAV_DLL_ACT). A link
        that cannot be opened raises OSError naming it; the links opened before it
        are closed again. ``commands``: a passive swarm may still send COMMAND_LONG
        (``watch --allow-commands``: an operator's land/hold/RTL all), nothing else.
        ``reads``: a passive swarm may ask (PARAM_REQUEST_READ, MAV_CMD_REQUEST_MESSAGE),
        as the pre-flight check does, and nothing more.
        """
        self.passive = passive
        self._opened = True
        for endpoint in self.endpoints:
            endpoint.passive, endpoint.heartbeat, endpoint.commands = passive, heartbeat, commands
            endpoint.reads = reads
        for endpoint in self.listening:  # a followed target's own link hears only
            endpoint.passive, endpoint.heartbeat = True, False
        for endpoint in self.endpoints + self.listening:
            try:
                await endpoint.open()
            except OSError as exc:
                self._close_links()
                raise OSError(f"link {endpoint.link} ({self._vehicles(endpoint)}): {exc}") from exc
        if passive:
            self._tasks = (
                [asyncio.create_task(self._heartbeats(), name="gcs-heartbeat")] if heartbeat else []
            )
            return
        self._tasks = [
            asyncio.create_task(self._heartbeats(), name="gcs-heartbeat"),
            asyncio.create_task(self._timesync(), name="timesync"),
            asyncio.create_task(self._stream(), name="setpoint-stream"),
        ]

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._close_links()

    def _close_links(self) -> None:
        for endpoint in self.endpoints + self.listening:
            endpoint.close()

    # -- receiving ----------------------------------------------------------------------

    def _on_message(self, index: int, msg: Any) -> None:
        self.fleet.apply(index, msg, self.clock.now())
        if msg.get_srcSystem() != self.system_ids[index]:
            return
        if msg.get_srcComponent() != mavlink2.MAV_COMP_ID_AUTOPILOT1:
            return  # commands and parameters go to the autopilot: only it answers them
        mtype = msg.get_type()
        if mtype == "COMMAND_ACK":
            # PX4 addresses an ACK to the command's sender
            if not (ack_is_ours(msg) and self.acks.deliver(index, msg)):
                self._foreign_ack(index, msg)
        elif mtype == "PARAM_VALUE":
            self.params.deliver(index, msg)

    def _foreign_ack(self, index: int, msg: Any) -> None:
        acks = self.foreign_acks[index]
        acks.messages += 1
        acks.last = {
            "command": int(msg.command),
            "result": int(msg.result),
            "to": [int(msg.target_system), int(msg.target_component)],
        }

    # -- unknown system ids -------------------------------------------------------------

    def strangers(self, index: int) -> list[Stranger]:
        """The unknown system ids heard on vehicle ``index``'s link (a shared one; on a
        vehicle's own link another id is :attr:`FleetState.foreign`)."""
        return list(self.conns[index].endpoint.strangers.values())

    def stranger_reports(self) -> list[dict[str, Any]]:
        """Unknown system ids to report now: each one when first heard, then at most
        once every :data:`STRANGER_REPORT_PERIOD` vehicle seconds while it keeps talking
        (``messages``: how many it has sent so far)."""
        now = self.clock.now()
        out = []
        for endpoint in self.endpoints:
            for s in endpoint.strangers.values():
                first = s.reported < 0
                if s.due(now, STRANGER_REPORT_PERIOD):
                    out.append(
                        {
                            "link": str(endpoint.link),
                            "system_id": s.system_id,
                            "component_id": s.component_id,
                            "messages": s.messages,
                            "first": first,
                        }
                    )
        return out

    def security_reports(self) -> list[tuple[str, dict[str, Any]]]:
        """(event kind, fields) to report now, each thing when first seen and then at
        most once every :data:`REPORT_PERIOD` vehicle seconds while it goes on:

        - ``spoof_suspected``: a vehicle's system id speaking from a second address
          (``latched``, ``address``), none of it folded in;
        - ``unsigned_rejected``: frames claiming ``system_id`` that the signing check
          refused (``unsigned``, ``bad_signature`` so far);
        - ``foreign_ack``: the vehicle acknowledged a command this ground station did
          not send (``command``, ``result``, ``to``: whom the ACK was for);
        - ``implausible_position``: positions that moved faster than the vehicle can
          fly, not used (``rejected`` so far, the last ``jump`` in m, ``speed_bound``);
          again at once when such a jump persisted and was taken (``accepted``).
        """
        now = self.clock.now()
        out: list[tuple[str, dict[str, Any]]] = []
        for endpoint in self.endpoints:
            link = str(endpoint.link)
            for spoof in endpoint.spoofs.values():
                first = spoof.reported < 0
                if spoof.due(now, REPORT_PERIOD):
                    fields = {
                        "link": link,
                        "system_id": spoof.system_id,
                        "latched": _address(spoof.latched),
                        "address": _address(spoof.address),
                        "messages": spoof.messages,
                        "first": first,
                    }
                    out.append(("spoof_suspected", self._vehicle_fields(endpoint, fields)))
            for rejected in endpoint.rejected.values():
                first = rejected.reported < 0
                if rejected.due(now, REPORT_PERIOD):
                    fields = {
                        "link": link,
                        "system_id": rejected.system_id,
                        "unsigned": rejected.unsigned,
                        "bad_signature": rejected.bad_signature,
                        "address": _address(rejected.address),
                        "first": first,
                    }
                    out.append(("unsigned_rejected", self._vehicle_fields(endpoint, fields)))
        out += self._row_reports(now)
        return out

    def _vehicle_fields(self, endpoint: LinkEndpoint, fields: dict[str, Any]) -> dict[str, Any]:
        """``fields`` with the mission's ``vehicle`` id when the system id is one of the
        link's vehicles."""
        row = endpoint.routes.get(fields["system_id"])
        return fields if row is None else {"vehicle": self.vehicle_ids[row], **fields}

    def _row_reports(self, now: float) -> list[tuple[str, dict[str, Any]]]:
        out: list[tuple[str, dict[str, Any]]] = []
        fleet = self.fleet
        for i, acks in enumerate(self.foreign_acks):
            first = acks.reported < 0
            if acks.messages and acks.due(now, REPORT_PERIOD):
                fields = {"vehicle": self.vehicle_ids[i], **acks.last}
                out.append(("foreign_ack", {**fields, "messages": acks.messages, "first": first}))
        for row in np.flatnonzero(fleet.jumps_rejected).tolist():
            jumps = self.jump_reports[row]
            first = jumps.reported < 0
            jumps.messages = int(fleet.jumps_rejected[row])
            accepted = int(fleet.jumps_accepted[row])
            if jumps.due(now, REPORT_PERIOD) or accepted > self._accepted_reported[row]:
                self._accepted_reported[row] = accepted
                fields = {
                    "vehicle": self.vehicle_ids[row],
                    "jump": round(float(fleet.jump_last[row]), 2),
                    "speed_bound": round(fleet.plausible_speed, 2),
                    "rejected": jumps.messages,
                    "accepted": accepted,
                    "first": first,
                }
                out.append(("implausible_position", fields))
        return out

    # -- periodic senders ---------------------------------------------------------------

    def _boot_ms(self) -> int:
        return int(self.clock.now() * 1000) & 0xFFFFFFFF

    async def _heartbeats(self) -> None:
        """GCS heartbeat at 1 Hz: PX4 refuses to arm without one (NAV_DLL_ACT)."""
        while True:
            for endpoint in self.endpoints:
                endpoint.broadcast(gcs.heartbeat())
            await self.clock.sleep(1.0)

    async def _timesync(self) -> None:
        """TIMESYNC pings at 1 Hz; the answers give each link's round-trip time."""
        while True:
            ts1 = int(self.clock.now() * 1e9)
            for endpoint in self.endpoints:
                endpoint.broadcast(mavlink2.MAVLink_timesync_message(0, ts1))
            await self.clock.sleep(1.0)

    # -- setpoints ----------------------------------------------------------------------

    def publish(self, v_en: FloatArray, vz_up: FloatArray, rows: BoolArray) -> None:
        """New velocity setpoints (mission frame, up positive) for the ``rows`` vehicles,
        turned into each vehicle's own LOCAL_NED frame (north at its origin)."""
        self._refuse_if_passive("publish setpoints")
        local = self.fleet.to_local(v_en)
        self.v_sp[rows, 0] = local[rows, 0]
        self.v_sp[rows, 1] = local[rows, 1]
        self.v_sp[rows, 2] = -vz_up[rows]
        self._new_setpoints.set()

    def start_streaming(self, rows: BoolArray) -> None:
        """Begin (or keep) streaming the current setpoints to ``rows``."""
        self._refuse_if_passive("stream setpoints")
        self.streaming |= rows
        self._new_setpoints.set()

    def stop_streaming(self, rows: BoolArray) -> None:
        """Stop streaming to ``rows`` (dropped vehicles, vehicles told to land)."""
        self.streaming &= ~rows

    def _refuse_if_passive(self, what: str) -> None:
        if self.passive:
            raise PassiveError(f"cannot {what}: the swarm is passive (watching, not flying)")

    async def _stream(self) -> None:
        period = 1.0 / self.rate
        while True:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._new_setpoints.wait(), self.clock.wall(period))
            self._new_setpoints.clear()
            self.send_setpoints()

    def send_setpoints(self) -> None:
        """Send the current setpoint to every streaming vehicle, now: one
        SET_POSITION_TARGET_LOCAL_NED each, all encoded at once (:mod:`batch_encode`,
        the bytes pymavlink would send), each with its link's next sequence number."""
        endpoints = self._endpoint_of
        rows = [i for i in np.flatnonzero(self.streaming).tolist() if endpoints[i].ready(i)]
        if rows:
            taken = [endpoints[i].take_seq() for i in rows]
            seq = np.array([s for s, _ in taken], np.int64)
            signs = [sign for _, sign in taken if sign is not None]
            payloads = self._setpoint_payloads(np.array(rows))
            frames = self._setpoints.frames(payloads, seq, signs if self.key else None)
            for i, raw in zip(rows, frames, strict=True):
                endpoints[i].send_frame(raw, i)
        self.setpoints_sent += 1

    def _setpoint_payloads(self, rows: np.ndarray[Any, np.dtype[np.int64]]) -> Any:
        """The SET_POSITION_TARGET_LOCAL_NED payloads of vehicle ``rows``: velocity only,
        in each vehicle's LOCAL_NED frame, addressed to its autopilot."""
        v = self.v_sp[rows]
        return self._setpoints.payloads(
            len(rows),
            {
                "time_boot_ms": self._boot_ms(),
                "target_system": self._system_ids[rows],
                "target_component": mavlink2.MAV_COMP_ID_AUTOPILOT1,
                "coordinate_frame": mavlink2.MAV_FRAME_LOCAL_NED,
                "type_mask": VELOCITY_MASK,
                "vx": v[:, 0],
                "vy": v[:, 1],
                "vz": v[:, 2],
            },
        )
