"""Helpers for link tests: free ports and a scripted MAVLink peer on real sockets."""

from __future__ import annotations

import asyncio
import socket
from typing import Any, cast

import pytest
from pymavlink.dialects.v20 import common as mavlink2


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def udp_port() -> int:
    return free_udp_port()


class ScriptedPeer(asyncio.DatagramProtocol):
    """A UDP MAVLink peer whose answers a test scripts (for protocol edge cases only;
    the vehicle behaviour itself is tested against sitl_stub)."""

    def __init__(self, sysid: int = 1) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self.received: asyncio.Queue[Any] = asyncio.Queue()
        self.transport: asyncio.DatagramTransport | None = None
        self.addr: tuple[str, int] | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        self.addr = (str(addr[0]), int(addr[1]))
        for msg in self.mav.parse_buffer(data) or ():
            self.received.put_nowait(msg)

    def send(self, msg: Any, addr: tuple[str, int] | None = None) -> None:
        raw = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        assert self.transport is not None
        self.transport.sendto(raw, addr or self.addr)

    async def next(self, mtype: str, timeout: float = 5.0) -> Any:
        """The next received message of ``mtype`` (others are skipped)."""

        async def find() -> Any:
            while True:
                msg = await self.received.get()
                if msg.get_type() == mtype:
                    return msg

        return await asyncio.wait_for(find(), timeout)


async def open_peer(port: int = 0, sysid: int = 1) -> ScriptedPeer:
    loop = asyncio.get_running_loop()
    _, peer = await loop.create_datagram_endpoint(
        lambda: ScriptedPeer(sysid), local_addr=("127.0.0.1", port)
    )
    return peer
