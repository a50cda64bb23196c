"""Byte transports for MAVLink links: UDP (in/out), TCP and serial, all non-blocking.

A transport moves bytes only; framing and parsing live in :mod:`swarm_ctl.mavlink.connection`.
UDP reads its own non-blocking socket from the event loop's reader callbacks, draining
it each time (see :class:`_Udp`); on Linux every UDP socket of the loop sits behind one
epoll and one reader callback (:class:`_UdpHub`); TCP uses asyncio's streams. A serial port has no
asyncio driver in the standard library, so its blocking reads and writes run on two
worker threads that hand data to the event loop; nothing blocking ever runs on the
loop itself.
"""

from __future__ import annotations

import asyncio
import contextlib
import queue
import select
import socket
import threading
import weakref
from collections.abc import Callable
from typing import Protocol

from swarm_ctl.mavlink.links import Link

#: The source address of a datagram (UDP); None on a byte stream (TCP, serial).
Address = tuple[str, int]
OnData = Callable[[bytes, Address | None], None]

UDP_MAX_DATAGRAM = 65535
UDP_DRAIN_MAX = 1024  # datagrams per readiness callback, so one flooded link cannot starve the rest
UDP_RCVBUF = 1 << 20  # per vehicle on the socket: room for a stall's worth of telemetry


class Transport(Protocol):
    """What a MAVLink connection needs from its transport."""

    def send(self, data: bytes, to: Address | None = None) -> bool:
        """Queue ``data`` (UDP: to ``to``, else the peer); False when there is nowhere to
        send yet (udpin before a peer). Byte streams have one peer and ignore ``to``."""
        ...

    def close(self) -> None:
        """Release the socket or port."""
        ...

    @property
    def peer(self) -> str:
        """Where data goes, for messages."""
        ...


class _Udp:
    """UDP endpoint. ``udpin`` latches the first sender as its peer, as PX4 does; a
    shared link (several vehicles on one port) sends each vehicle's datagrams to the
    address that vehicle's come from (``send(data, to)``), see :mod:`connection`.

    Not asyncio's datagram transport: that reads one datagram per socket per loop
    iteration, so after the loop stalls (a GC pause, a slow tick) the flight would act on
    telemetry up to the whole stall old while newer datagrams wait unread in the socket.
    Each readiness callback here drains the socket, so once the loop has polled its
    sockets the fleet state is as fresh as the wire.
    """

    def __init__(self, sock: socket.socket, on_data: OnData, remote: tuple[str, int] | None):
        self.sock = sock
        self.on_data = on_data
        self.remote = remote
        self._loop = asyncio.get_running_loop()
        self._hub = _UdpHub.of(self._loop)
        if self._hub is None:
            self._loop.add_reader(sock.fileno(), self._read_ready)
        else:
            self._hub.add(sock.fileno(), self)

    def read_one(self) -> None:
        """One datagram, if there is one (the hub knows there is)."""
        try:
            data, addr = self.sock.recvfrom(UDP_MAX_DATAGRAM)
        except OSError:  # nothing after all, ICMP port unreachable and the like
            return
        if self.remote is None:
            self.remote = (str(addr[0]), int(addr[1]))
        self.on_data(data, addr)

    def _read_ready(self) -> None:
        for _ in range(UDP_DRAIN_MAX):
            try:
                data, addr = self.sock.recvfrom(UDP_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable and the like: not there (yet)
                return
            if self.remote is None:
                self.remote = (str(addr[0]), int(addr[1]))
            self.on_data(data, addr)

    def send(self, data: bytes, to: Address | None = None) -> bool:
        to = to or self.remote
        if to is None or self.sock.fileno() < 0:
            return False
        try:
            self.sock.sendto(data, to)
        except OSError:  # buffer full or no route: a lost datagram, as on a radio
            return False
        return True

    def close(self) -> None:
        if self.sock.fileno() >= 0:
            if self._hub is None:
                self._loop.remove_reader(self.sock.fileno())
            else:
                self._hub.remove(self.sock.fileno())
            self.sock.close()

    @property
    def peer(self) -> str:
        return f"{self.remote[0]}:{self.remote[1]}" if self.remote else "(no peer yet)"


class _UdpHub:
    """Every UDP socket of one event loop behind one level-triggered epoll, with one
    reader callback for all of them.

    asyncio makes each ready socket its own callback (a selector key, a handle, a
    context switch into it), and draining a socket ends with a ``recvfrom`` that fails;
    at 1,000 vehicles that is per datagram and a good part of a core. Here one callback
    asks the epoll which sockets hold data and reads one datagram from each, round
    after round until none does (at most :data:`UDP_DRAIN_MAX` rounds, so a flooded
    link cannot starve the loop): every socket drained, as :class:`_Udp` promises, each
    in its own order, none before the others.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = weakref.ref(loop)  # the registry's value must not keep its key alive
        self._epoll = select.epoll()
        self._socks: dict[int, _Udp] = {}
        loop.add_reader(self._epoll.fileno(), self._ready)

    @classmethod
    def of(cls, loop: asyncio.AbstractEventLoop) -> _UdpHub | None:
        """The loop's hub (made on first use); None where there is no epoll."""
        if not hasattr(select, "epoll"):
            return None
        hub = _HUBS.get(loop)
        if hub is None:
            hub = _HUBS[loop] = cls(loop)
        return hub

    def add(self, fd: int, udp: _Udp) -> None:
        self._epoll.register(fd, select.EPOLLIN)
        self._socks[fd] = udp

    def remove(self, fd: int) -> None:
        """Forget a socket (before it is closed); the last one closes the hub."""
        self._epoll.unregister(fd)
        del self._socks[fd]
        loop = self._loop()
        if not self._socks and loop is not None:
            loop.remove_reader(self._epoll.fileno())
            self._epoll.close()
            _HUBS.pop(loop, None)

    def _ready(self) -> None:
        socks = self._socks
        for _ in range(UDP_DRAIN_MAX):
            if self._epoll.closed:  # a callback closed the last socket
                return
            events = self._epoll.poll(0, len(socks) or 1)
            if not events:
                return
            for fd, _ in events:
                udp = socks.get(fd)
                if udp is not None:  # a callback may have closed it meanwhile
                    udp.read_one()


_HUBS: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, _UdpHub] = weakref.WeakKeyDictionary()


def _udp_socket(host: str, port: int, vehicles: int = 1) -> socket.socket:
    """A bound non-blocking UDP socket (OSError if the address is unusable), with a
    receive buffer for ``vehicles`` vehicles' telemetry (a shared link carries several)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.setblocking(False)
        with contextlib.suppress(OSError):  # the kernel caps it at net.core.rmem_max
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF * vehicles)
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    return sock


class _Tcp:
    """TCP client; a reader task feeds ``on_data``."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, on_data: OnData):
        self.writer = writer
        self._task = asyncio.get_running_loop().create_task(self._read(reader, on_data))
        host, port = writer.get_extra_info("peername")[:2]
        self._peer = f"{host}:{port}"

    async def _read(self, reader: asyncio.StreamReader, on_data: OnData) -> None:
        while chunk := await reader.read(4096):
            on_data(chunk, None)

    def send(self, data: bytes, to: Address | None = None) -> bool:
        if self.writer.is_closing():
            return False
        self.writer.write(data)
        return True

    def close(self) -> None:
        self._task.cancel()
        self.writer.close()

    @property
    def peer(self) -> str:
        return self._peer


class _Serial:
    """Serial port via pyserial; one reader and one writer thread."""

    def __init__(self, link: Link, on_data: OnData, loop: asyncio.AbstractEventLoop) -> None:
        import serial

        self.port = serial.Serial(link.device, link.baud, timeout=0.1)
        self._stop = threading.Event()
        self._out: queue.Queue[bytes] = queue.Queue(maxsize=1000)
        self._peer = str(link)
        threading.Thread(target=self._read, args=(on_data, loop), daemon=True).start()
        threading.Thread(target=self._write, daemon=True).start()

    def _read(self, on_data: OnData, loop: asyncio.AbstractEventLoop) -> None:
        while not self._stop.is_set():
            try:
                chunk = self.port.read(self.port.in_waiting or 1)
            except Exception:  # port gone: supervision sees the silence
                return
            if chunk:
                with contextlib.suppress(RuntimeError):  # loop already closed
                    loop.call_soon_threadsafe(on_data, chunk, None)

    def _write(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._out.get(timeout=0.1)
                self.port.write(data)
            except queue.Empty:
                continue
            except Exception:
                return

    def send(self, data: bytes, to: Address | None = None) -> bool:
        try:
            self._out.put_nowait(data)
        except queue.Full:
            return False  # a radio that cannot keep up drops, it never blocks the loop
        return True

    def close(self) -> None:
        self._stop.set()
        self.port.close()

    @property
    def peer(self) -> str:
        return self._peer


async def open_transport(link: Link, on_data: OnData, vehicles: int = 1) -> Transport:
    """Open the transport a link URL names for ``vehicles`` vehicles; OSError if the
    address is unusable."""
    loop = asyncio.get_running_loop()
    if link.kind == "udpin":
        return _Udp(_udp_socket(link.host, link.port, vehicles), on_data, None)
    if link.kind == "udpout":
        wildcard = "::" if ":" in link.host else "0.0.0.0"
        return _Udp(_udp_socket(wildcard, 0, vehicles), on_data, (link.host, link.port))
    if link.kind == "tcp":
        reader, writer = await asyncio.open_connection(link.host, link.port)
        return _Tcp(reader, writer, on_data)
    return await loop.run_in_executor(None, lambda: _Serial(link, on_data, loop))
