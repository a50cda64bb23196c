"""The conformance suite's ground station: raw pymavlink over one UDP port, written once
for every target.

It listens where PX4 SITL sends its API link (``udpin``), learns the vehicle's address
from the first datagram, keeps every decoded message with its arrival time, and offers
what the checks need: commands with every COMMAND_ACK and STATUSTEXT they bring, PARAM_*,
setpoints, heartbeats as a GCS sends them, and waits on conditions with deadlines. It
shares no code with the stub or the controller: it is the observer.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import struct
import time
from collections.abc import AsyncIterator, Callable, Iterable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

GCS_SYSTEM = 255
GCS_COMPONENT = mavlink2.MAV_COMP_ID_MISSIONPLANNER  # 190, as QGroundControl
AUTOPILOT = mavlink2.MAV_COMP_ID_AUTOPILOT1
HEARTBEAT_PERIOD = 1.0  # s, QGroundControl's and MAVSDK's GCS heartbeat
#: MAVSDK's command timeout: what a ground station waits for an answer
REPLY_WINDOW = 0.5
ACK_WAIT = 2.0  # s a command waits for its first ACK (MAVSDK: 0.5 s, then retries)
ACK_SETTLE = 0.4  # s after an ACK in which the rest of the reply comes (PX4 under load)
#: STATUSTEXTs that are no behaviour toward the ground station: PX4's logger names the
#: ULog file it opened on arming (a new name every run; the stub keeps no ULog)
#: Texts that answer nothing: PX4's log file name, and what PX4 SIH says by itself while
#: its estimator settles after boot, whenever its health checks run (the stub models
#: neither).
IGNORED_TEXT_PREFIXES = ("[logger]", "Preflight Fail: heading estimate not stable")

PREARM_BIT = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
ARMED_FLAG = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
CUSTOM_MODE_FLAG = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
NAN = float("nan")
FORCE = 21196.0  # MAV_CMD_COMPONENT_ARM_DISARM param2 that forces it (MAVLink's magic)
SETPOINT_PERIOD = 0.05  # s: MAVSDK's offboard setpoint rate, 20 Hz


@dataclass(frozen=True)
class Received:
    """One message and when it arrived (wall clock, monotonic)."""

    t: float
    msg: Any

    @property
    def kind(self) -> str:
        return str(self.msg.get_type())


@dataclass(frozen=True)
class Text:
    """A STATUSTEXT, its chunks joined and PX4's trailing tab removed."""

    t: float
    severity: int
    text: str


@dataclass(frozen=True)
class Reply:
    """Everything a command brought within the reply window: ACK results, texts."""

    acks: tuple[str, ...]
    texts: tuple[str, ...]

    def __str__(self) -> str:
        acks = " + ".join(self.acks) if self.acks else "no ACK"
        texts = "".join(f" “{t}”" for t in self.texts)
        return acks + texts


def result_name(result: int) -> str:
    """MAV_RESULT without its prefix, e.g. ``TEMPORARILY_REJECTED``."""
    entry = mavlink2.enums["MAV_RESULT"].get(result)
    return str(entry.name).removeprefix("MAV_RESULT_") if entry is not None else str(result)


def mode_name(custom_mode: int) -> str:
    """HEARTBEAT.custom_mode as PX4 names it (``AUTO.LOITER``), numbers if unknown."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    mains = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STAB"}
    subs = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 9: "PRECLAND"}
    name = mains.get(main, str(main))
    if main == 4:
        return f"AUTO.{subs.get(sub, str(sub))}"
    return name


def int_as_float(value: int) -> float:
    """An INT32 parameter's value as PX4 puts it in a float field (bytewise)."""
    return float(struct.unpack("<f", struct.pack("<i", value))[0])


def float_as_int(value: float) -> int:
    return int(struct.unpack("<i", struct.pack("<f", value))[0])


class Client(asyncio.DatagramProtocol):
    """A ground station on one UDP port, talking to the one vehicle that sends there."""

    def __init__(self) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=GCS_SYSTEM, srcComponent=GCS_COMPONENT)
        self.mav.robust_parsing = True
        self.received: list[Received] = []
        self.texts: list[Text] = []
        self.peer: tuple[str, int] | None = None
        self.sysid = 0
        self.transport: asyncio.DatagramTransport | None = None
        self._arrived = asyncio.Event()
        self._heartbeats: asyncio.Task[None] | None = None
        self._last_text_id = -1
        self._raw = ""  # the text so far of a STATUSTEXT that may come in chunks

    # ------------------------------------------------------------ transport
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]  # a datagram endpoint's

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        now = time.monotonic()
        for msg in self.mav.parse_buffer(data) or ():
            if msg.get_type() == "BAD_DATA":
                continue
            if msg.get_srcComponent() != AUTOPILOT:
                continue  # PX4's other components (camera, gimbal managers) are not the vehicle
            if self.peer is None:
                self.peer = addr
                self.sysid = msg.get_srcSystem()
            if msg.get_srcSystem() != self.sysid:
                continue
            self.received.append(Received(now, msg))
            if msg.get_type() == "STATUSTEXT":
                self._text(now, msg)
        self._arrived.set()

    def _text(self, now: float, msg: Any) -> None:
        """Join a STATUSTEXT's chunks (same id, chunk_seq counting up) and drop the tab
        PX4 ends a text with when it also sends it as an event."""
        text = msg.text.rstrip("\x00")
        last = self.texts[-1] if self.texts else None
        if msg.chunk_seq > 0 and last is not None and self._last_text_id == msg.id:
            self.texts[-1] = Text(last.t, last.severity, (self._raw + text).rstrip("\t"))
            self._raw += text
        else:
            self.texts.append(Text(now, msg.severity, text.rstrip("\t")))
            self._raw = text
        self._last_text_id = msg.id

    def close(self) -> None:
        self.stop_heartbeats()
        if self.transport is not None:
            self.transport.close()

    def send(self, msg: Any) -> None:
        assert self.transport is not None and self.peer is not None, "no vehicle heard yet"
        self.transport.sendto(msg.pack(self.mav), self.peer)

    # ------------------------------------------------------------ heartbeats
    def heartbeat(self) -> None:
        self.send(
            mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
            )
        )

    def start_heartbeats(self) -> None:
        """A GCS heartbeat now and every second, as QGroundControl and MAVSDK send it."""
        if self._heartbeats is not None:
            return

        async def beat() -> None:
            while True:
                self.heartbeat()
                await asyncio.sleep(HEARTBEAT_PERIOD)

        self._heartbeats = asyncio.create_task(beat())

    def stop_heartbeats(self) -> None:
        if self._heartbeats is not None:
            self._heartbeats.cancel()
            self._heartbeats = None

    # ------------------------------------------------------------ observing
    def mark(self) -> int:
        """An index into ``received``: pass it as ``since`` to see only what comes next."""
        return len(self.received)

    def since(self, index: int, kind: str | None = None) -> list[Received]:
        items = self.received[index:]
        return [r for r in items if kind is None or r.kind == kind]

    def texts_after(self, t: float) -> list[Text]:
        return [x for x in self.texts if x.t >= t and not x.text.startswith(IGNORED_TEXT_PREFIXES)]

    async def wait(
        self, pred: Callable[[Received], bool], timeout: float, since: int | None = None
    ) -> Received | None:
        """The first message from ``since`` (default: now) matching pred, or None."""
        i = self.mark() if since is None else since
        deadline = time.monotonic() + timeout
        while True:
            while i < len(self.received):
                item = self.received[i]
                i += 1
                if pred(item):
                    return item
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._arrived.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._arrived.wait(), min(left, 0.1))

    async def wait_kind(
        self, kind: str, timeout: float, since: int | None = None
    ) -> Received | None:
        return await self.wait(lambda r: r.kind == kind, timeout, since)

    def realtime_factor(self) -> float:
        """The vehicle's clock (ATTITUDE.time_boot_ms) against the wall clock over the
        whole run: below 1 when the vehicle fell behind real time (PX4 on a loaded
        machine), which every timing it showed then shares."""
        stamps = [(r.t, r.msg.time_boot_ms) for r in self.received if r.kind == "ATTITUDE"]
        if len(stamps) < 2 or stamps[-1][0] <= stamps[0][0]:
            return math.nan
        (w0, b0), (w1, b1) = stamps[0], stamps[-1]
        return (b1 - b0) / 1000.0 / (w1 - w0)

    async def collect(self, seconds: float) -> list[Received]:
        """Everything that arrives in the next ``seconds``."""
        start = self.mark()
        await asyncio.sleep(seconds)  # an observation window, not a wait for an event
        return self.received[start:]

    async def heartbeat_where(self, pred: Callable[[Any], bool], timeout: float) -> Received | None:
        """The first vehicle HEARTBEAT from now on that satisfies pred."""
        return await self.wait(lambda r: r.kind == "HEARTBEAT" and pred(r.msg), timeout)

    async def state(self, timeout: float = 3.0) -> Any:
        """The vehicle's next HEARTBEAT (its mode and arming as of now)."""
        got = await self.wait_kind("HEARTBEAT", timeout)
        assert got is not None, "no HEARTBEAT from the vehicle"
        return got.msg

    async def prearm(self, timeout: float = 3.0) -> bool:
        """SYS_STATUS's PREARM_CHECK health bit in the next SYS_STATUS."""
        got = await self.wait_kind("SYS_STATUS", timeout)
        assert got is not None, "no SYS_STATUS from the vehicle"
        return bool(got.msg.onboard_control_sensors_health & PREARM_BIT)

    # ------------------------------------------------------------ commands
    async def command(
        self,
        command: int,
        *params: float,
        target: tuple[int, int] | None = None,
        window: float = REPLY_WINDOW,
    ) -> Reply:
        """Send COMMAND_LONG once; every ACK of it and every STATUSTEXT within ``window``."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        system, component = target if target is not None else (self.sysid, AUTOPILOT)
        start, t0 = self.mark(), time.monotonic()
        self.send(mavlink2.MAVLink_command_long_message(system, component, command, 0, *p))

        def is_ack(r: Received) -> bool:
            return r.kind == "COMMAND_ACK" and r.msg.command == command

        # the reply: what comes within the window, and after each late ACK what comes
        # within ACK_SETTLE of it (PX4 answers DO_SET_MODE twice)
        end = t0 + window
        last = await self.wait(is_ack, ACK_WAIT, start)
        while last is not None:
            end = max(end, last.t + ACK_SETTLE)
            index = self.received.index(last) + 1
            last = await self.wait(is_ack, max(0.0, end - time.monotonic()), index)
        await asyncio.sleep(max(0.0, end - time.monotonic()))
        acks = tuple(
            result_name(r.msg.result)
            for r in self.since(start, "COMMAND_ACK")
            if r.msg.command == command and r.t <= end
        )
        texts = tuple(x.text for x in self.texts_after(t0) if x.t <= end)
        return Reply(acks, texts)

    async def set_mode(self, main: int, sub: int = 0, base: int = CUSTOM_MODE_FLAG) -> Reply:
        """MAV_CMD_DO_SET_MODE with PX4's custom main and sub mode."""
        return await self.command(mavlink2.MAV_CMD_DO_SET_MODE, base, main, sub)

    async def arm(self, arm: bool = True, force: bool = False) -> Reply:
        return await self.command(
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0, FORCE if force else 0.0
        )

    async def arm_to(self, target: tuple[int, int]) -> Reply:
        """An arm command addressed to ``target`` (system, component)."""
        return await self.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=target)

    # ------------------------------------------------------------ parameters
    async def param_set(
        self,
        name: str,
        value: float,
        param_type: int = mavlink2.MAV_PARAM_TYPE_REAL32,
        target: tuple[int, int] | None = None,
        window: float = REPLY_WINDOW,
    ) -> list[Any]:
        """PARAM_SET once; every PARAM_VALUE of that name within ``window``."""
        system, component = target if target is not None else (self.sysid, AUTOPILOT)
        wire = int_as_float(int(value)) if param_type == mavlink2.MAV_PARAM_TYPE_INT32 else value
        start = self.mark()
        self.send(
            mavlink2.MAVLink_param_set_message(system, component, name.encode(), wire, param_type)
        )
        await asyncio.sleep(window)  # the reply window
        return [r.msg for r in self.since(start, "PARAM_VALUE") if r.msg.param_id == name]

    async def param_read(self, name: str, timeout: float = 2.0) -> Any | None:
        """PARAM_REQUEST_READ by name and its PARAM_VALUE (retried once), or None."""
        for _ in range(2):
            start = self.mark()
            self.send(
                mavlink2.MAVLink_param_request_read_message(
                    self.sysid, AUTOPILOT, name.encode(), -1
                )
            )
            got = await self.wait(
                lambda r: r.kind == "PARAM_VALUE" and r.msg.param_id == name, timeout / 2, start
            )
            if got is not None:
                return got.msg
        return None

    async def param_value(self, name: str) -> float | None:
        """A parameter's value, INT32 ones decoded from PX4's bytewise encoding."""
        msg = await self.param_read(name)
        if msg is None:
            return None
        if msg.param_type == mavlink2.MAV_PARAM_TYPE_INT32:
            return float(float_as_int(msg.param_value))
        return float(msg.param_value)

    # ------------------------------------------------------------ setpoints
    def setpoint(
        self,
        vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
        *,
        mask: int = 0x9C7,
        frame: int = mavlink2.MAV_FRAME_LOCAL_NED,
        target: tuple[int, int] | None = None,
    ) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED (default: MAVSDK's velocity setpoint)."""
        system, component = target if target is not None else (self.sysid, AUTOPILOT)
        self.send(
            mavlink2.MAVLink_set_position_target_local_ned_message(
                0, system, component, frame, mask, 0, 0, 0, *vel, 0, 0, 0, 0, 0
            )
        )

    async def stream_setpoints(
        self, seconds: float, vel: tuple[float, float, float] = (0.0, 0.0, 0.0), **kw: Any
    ) -> None:
        """Setpoints at 20 Hz (MAVSDK's offboard rate) for ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.setpoint(vel, **kw)
            await asyncio.sleep(SETPOINT_PERIOD)

    @contextlib.asynccontextmanager
    async def streaming(
        self, vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ) -> AsyncIterator[None]:
        """A 20 Hz setpoint stream in the background while the body runs, as MAVSDK's
        offboard plugin keeps one going."""

        async def stream() -> None:
            while True:
                self.setpoint(vel)
                await asyncio.sleep(SETPOINT_PERIOD)

        task = asyncio.create_task(stream())
        try:
            yield
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task


def rate(items: Iterable[Received], seconds: float) -> float:
    """Messages per second over a window."""
    return sum(1 for _ in items) / seconds if seconds > 0 else math.nan


async def open_client(port: int, host: str = "127.0.0.1") -> Client:
    """A client bound to ``port`` before the target starts, so it hears the first word."""
    loop = asyncio.get_running_loop()
    _, proto = await loop.create_datagram_endpoint(Client, local_addr=(host, port))
    return proto
