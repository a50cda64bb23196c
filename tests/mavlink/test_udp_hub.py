"""Many UDP links behind the loop's one epoll: a burst on every link all delivered, each
link's datagrams in their order, and a link closed from inside a delivery is harmless."""

from __future__ import annotations

import asyncio
import socket
from typing import Any

from swarm_ctl.mavlink.links import parse_link
from swarm_ctl.mavlink.transport import Transport, open_transport
from tests.mavlink.conftest import free_udp_port
from tests.ports import free_base_port

LINKS = 40
BURST = 100  # datagrams per link, sent before the loop reads any


async def test_burst_on_many_links_all_delivered_in_order() -> None:
    got: dict[int, list[int]] = {k: [] for k in range(LINKS)}
    base = free_base_port(LINKS, "127.0.0.1")
    ports = [base + k for k in range(LINKS)]
    transports: list[Transport] = []

    def on_data(k: int) -> Any:
        return lambda data, addr: got[k].append(int.from_bytes(data, "big"))

    for k, port in enumerate(ports):
        link = parse_link(f"udpin://127.0.0.1:{port}")
        transports.append(await open_transport(link, on_data(k)))
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for i in range(BURST):  # no await: the whole burst waits in the sockets
            for port in ports:
                sender.sendto(i.to_bytes(4, "big"), ("127.0.0.1", port))
        async with asyncio.timeout(10):
            while sum(len(v) for v in got.values()) < LINKS * BURST:
                await asyncio.sleep(0.005)
        assert all(v == list(range(BURST)) for v in got.values())
    finally:
        sender.close()
        for t in transports:
            t.close()


async def test_closing_links_from_a_delivery() -> None:
    """The first datagram of the burst closes every link (as a flight ending on a
    message does): nothing more is delivered, nothing raises, new links work after."""
    ports = [free_udp_port() for _ in range(3)]
    transports: list[Transport] = []
    delivered: list[bytes] = []
    errors: list[dict[str, Any]] = []  # an exception in a reader callback lands here
    asyncio.get_running_loop().set_exception_handler(lambda loop, ctx: errors.append(ctx))

    def on_data(data: bytes, addr: Any) -> None:
        delivered.append(data)
        for t in transports:
            t.close()

    for port in ports:
        transports.append(await open_transport(parse_link(f"udpin://127.0.0.1:{port}"), on_data))
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for port in ports:
            sender.sendto(b"x", ("127.0.0.1", port))
            sender.sendto(b"y", ("127.0.0.1", port))
        async with asyncio.timeout(5):
            while not delivered:
                await asyncio.sleep(0.005)
        await asyncio.sleep(0)  # one more loop turn: nothing else arrives
        assert delivered == [b"x"] and errors == []
        again: list[bytes] = []
        port = free_udp_port()
        link = await open_transport(
            parse_link(f"udpin://127.0.0.1:{port}"), lambda d, a: again.append(d)
        )
        sender.sendto(b"z", ("127.0.0.1", port))
        async with asyncio.timeout(5):
            while not again:
                await asyncio.sleep(0.005)
        link.close()
        assert again == [b"z"] and errors == []
    finally:
        sender.close()
