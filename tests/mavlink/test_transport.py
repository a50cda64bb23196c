"""Transports on real sockets: udpin latches its first sender, udpout, tcp, serial (pty)."""

from __future__ import annotations

import asyncio
import os
import socket
import tty

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.clock import VehicleClock
from swarm_ctl.mavlink import gcs
from swarm_ctl.mavlink.connection import MavConnection
from swarm_ctl.mavlink.links import LinkError, default_link, parse_link
from tests.mavlink.conftest import (
    free_udp_port,
    gcs_parser,
    open_peer,
    pack,
    px4_heartbeat,
    vehicle_mav,
)


def test_link_urls() -> None:
    assert parse_link("udpin://0.0.0.0:14540").port == 14540
    assert parse_link("udpout://192.168.1.5:14550").host == "192.168.1.5"
    assert parse_link("tcp://localhost:5760").kind == "tcp"
    s = parse_link("serial:///dev/ttyUSB0:57600")
    assert (s.device, s.baud) == ("/dev/ttyUSB0", 57600)
    assert str(default_link(12)) == "udpin://0.0.0.0:14552"
    for bad, words in [
        ("udp://x:1", "unknown scheme"),
        ("udpin://0.0.0.0", "HOST:PORT"),
        ("udpin://0.0.0.0:99999", "1..65535"),
        ("serial://ttyUSB0", "serial:///dev/DEVICE:BAUD"),
        ("14540", "SCHEME://"),
        ("udpout://300.1.1.1:5", "not a valid IP"),
    ]:
        with pytest.raises(LinkError, match=words):
            parse_link(bad)


def _collector() -> tuple[list[object], object]:
    got: list[object] = []
    return got, lambda i, msg: got.append(msg)


async def _wait(cond: object, timeout: float = 5.0) -> None:
    assert callable(cond)
    async with asyncio.timeout(timeout):
        while not cond():
            await asyncio.sleep(0.005)


async def test_udpin_latches_first_sender_and_taps_both_ways() -> None:
    """Answers go to the vehicle's first address, as PX4 latches its partner; the same
    system id from another address is a spoof: not delivered, not in the tap, counted
    with both addresses, and still nothing goes there."""
    port = free_udp_port()
    got, on_msg = _collector()
    tapped: list[bytes] = []
    conn = MavConnection(0, parse_link(f"udpin://127.0.0.1:{port}"), on_msg, tapped.append)  # type: ignore[arg-type]
    await conn.open()
    hb = gcs.heartbeat()
    assert not conn.send(hb)  # no peer yet: nowhere to send, and nothing blocks
    vehicle = await open_peer()
    vehicle.send(px4_heartbeat(), ("127.0.0.1", port))
    await _wait(lambda: got)
    assert conn.send(hb)
    answer = await vehicle.next("HEARTBEAT")
    assert answer.type == mavlink2.MAV_TYPE_GCS and answer.get_srcSystem() == gcs.GCS_SYSTEM_ID
    intruder = await open_peer()
    intruder.send(px4_heartbeat(), ("127.0.0.1", port))
    spoofs = conn.endpoint.spoofs
    await _wait(lambda: 1 in spoofs)
    assert intruder.transport is not None and vehicle.transport is not None
    assert spoofs[1].latched == vehicle.transport.get_extra_info("sockname")[:2]
    assert spoofs[1].address == intruder.transport.get_extra_info("sockname")[:2]
    assert spoofs[1].messages == 1 and len(got) == 1
    conn.send(hb)
    await vehicle.next("HEARTBEAT")  # still to the first sender, as PX4 latches
    assert intruder.received.empty()
    assert len(tapped) == 3 and conn.sent == 2 and conn.unsent == 1
    conn.close()


async def test_udpout_and_garbage_is_counted_not_fatal() -> None:
    vehicle = await open_peer()
    assert vehicle.transport is not None
    port = vehicle.transport.get_extra_info("sockname")[1]
    got, on_msg = _collector()
    conn = MavConnection(0, parse_link(f"udpout://127.0.0.1:{port}"), on_msg, None)  # type: ignore[arg-type]
    await conn.open()
    conn.send(gcs.heartbeat())
    await vehicle.next("HEARTBEAT")
    assert vehicle.transport is not None and vehicle.addr is not None
    vehicle.transport.sendto(b"\xfd\x09garbage" + os.urandom(64), vehicle.addr)
    vehicle.send(px4_heartbeat())
    await _wait(lambda: got)
    assert got[-1].get_type() == "HEARTBEAT"  # type: ignore[attr-defined]
    conn.close()


async def test_tcp_client() -> None:
    received: asyncio.Queue[bytes] = asyncio.Queue()

    async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        mav = vehicle_mav()
        writer.write(px4_heartbeat().pack(mav))
        received.put_nowait(await reader.read(1024))
        writer.close()

    server = await asyncio.start_server(serve, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    got, on_msg = _collector()
    conn = MavConnection(0, parse_link(f"tcp://127.0.0.1:{port}"), on_msg, None)  # type: ignore[arg-type]
    await conn.open()
    await _wait(lambda: got)
    conn.send(gcs.heartbeat())
    data = await asyncio.wait_for(received.get(), 5)
    (msg,) = gcs_parser().parse_buffer(data)
    assert msg.type == mavlink2.MAV_TYPE_GCS
    conn.close()
    server.close()


async def test_serial_over_a_pty() -> None:
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    got, on_msg = _collector()
    conn = MavConnection(0, parse_link(f"serial://{os.ttyname(slave)}:57600"), on_msg, None)  # type: ignore[arg-type]
    await conn.open()
    mav = vehicle_mav()
    os.write(master, px4_heartbeat().pack(mav))
    await _wait(lambda: got)
    conn.send(gcs.heartbeat())
    loop = asyncio.get_running_loop()
    data = await asyncio.wait_for(loop.run_in_executor(None, os.read, master, 1024), 5)
    (msg,) = gcs_parser().parse_buffer(data)
    assert msg.type == mavlink2.MAV_TYPE_GCS
    conn.close()
    os.close(master)
    os.close(slave)


async def _stalled_sends(count: int) -> tuple[list[object], MavConnection]:
    """A udpin connection and ``count`` SYSTEM_TIME datagrams already waiting for it.

    They are sent with blocking sends and nothing awaited, so the loop does not run
    while they arrive: what a stall of the loop looks like from the socket's side."""
    port = free_udp_port()
    got, on_msg = _collector()
    conn = MavConnection(0, parse_link(f"udpin://127.0.0.1:{port}"), on_msg, None)  # type: ignore[arg-type]
    await conn.open()
    mav = vehicle_mav()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
        for k in range(count):
            msg = mavlink2.MAVLink_system_time_message(k, k)
            vehicle.sendto(pack(mav, msg), ("127.0.0.1", port))
    return got, conn


async def test_after_a_stall_one_poll_reads_everything_waiting() -> None:
    """A loop that stalled (GC pause, slow tick) resumes on the newest telemetry: one
    zero-length clock sleep later every waiting datagram has been parsed, in order."""
    got, conn = await _stalled_sends(200)
    await VehicleClock(speed=5.0).sleep(0.0)
    assert [m.time_boot_ms for m in got] == list(range(200))  # type: ignore[attr-defined]
    conn.close()


async def test_a_bare_yield_would_resume_before_the_sockets_are_read() -> None:
    """Why the clock never yields with asyncio.sleep(0): the task runs ahead of the poll."""
    got, conn = await _stalled_sends(1)
    await asyncio.sleep(0)
    assert got == []  # the telemetry is there, unread
    await VehicleClock().sleep(0.0)
    assert len(got) == 1
    conn.close()
