"""Byte transports for MAVLink links: UDP (in/out), TCP and serial, all non-blocking.

A transport moves bytes only; framing and parsing live in :mod:`swarm_ctl.mavconn`.
UDP and TCP use asyncio's own machinery. A serial port has no asyncio driver in the
standard library, so its blocking reads and writes run on two worker threads that hand
data to the event loop; nothing blocking ever runs on the loop itself.
"""

from __future__ import annotations

import asyncio
import contextlib
import queue
import threading
from collections.abc import Callable
from typing import Protocol, cast

from swarm_ctl.links import Link

OnData = Callable[[bytes], None]


class Transport(Protocol):
    """What a MAVLink connection needs from its transport."""

    def send(self, data: bytes) -> bool:
        """Queue ``data``; False when there is nowhere to send yet (udpin before a peer)."""
        ...

    def close(self) -> None:
        """Release the socket or port."""
        ...

    @property
    def peer(self) -> str:
        """Where data goes, for messages."""
        ...


class _Udp(asyncio.DatagramProtocol):
    """UDP endpoint. ``udpin`` latches the first sender as its peer, as PX4 does."""

    def __init__(self, on_data: OnData, remote: tuple[str, int] | None) -> None:
        self.on_data = on_data
        self.remote = remote
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        if self.remote is None:
            self.remote = (str(addr[0]), int(addr[1]))
        self.on_data(data)

    def error_received(self, exc: Exception) -> None:
        """ICMP port unreachable and the like: the vehicle is not there (yet)."""

    def send(self, data: bytes) -> bool:
        if self.transport is None or self.remote is None or self.transport.is_closing():
            return False
        self.transport.sendto(data, self.remote)
        return True

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()

    @property
    def peer(self) -> str:
        return f"{self.remote[0]}:{self.remote[1]}" if self.remote else "(no peer yet)"


class _Tcp:
    """TCP client; a reader task feeds ``on_data``."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, on_data: OnData):
        self.writer = writer
        self._task = asyncio.get_running_loop().create_task(self._read(reader, on_data))
        host, port = writer.get_extra_info("peername")[:2]
        self._peer = f"{host}:{port}"

    async def _read(self, reader: asyncio.StreamReader, on_data: OnData) -> None:
        while chunk := await reader.read(4096):
            on_data(chunk)

    def send(self, data: bytes) -> bool:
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
                    loop.call_soon_threadsafe(on_data, chunk)

    def _write(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._out.get(timeout=0.1)
                self.port.write(data)
            except queue.Empty:
                continue
            except Exception:
                return

    def send(self, data: bytes) -> bool:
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


async def open_transport(link: Link, on_data: OnData) -> Transport:
    """Open the transport a link URL names; OSError if the address is unusable."""
    loop = asyncio.get_running_loop()
    if link.kind == "udpin":
        _, proto = await loop.create_datagram_endpoint(
            lambda: _Udp(on_data, None), local_addr=(link.host, link.port)
        )
        return proto
    if link.kind == "udpout":
        remote = (link.host, link.port)
        _, proto = await loop.create_datagram_endpoint(
            lambda: _Udp(on_data, remote), local_addr=("0.0.0.0", 0)
        )
        return proto
    if link.kind == "tcp":
        reader, writer = await asyncio.open_connection(link.host, link.port)
        return _Tcp(reader, writer, on_data)
    return await loop.run_in_executor(None, lambda: _Serial(link, on_data, loop))
