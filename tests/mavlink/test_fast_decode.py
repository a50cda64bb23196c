"""The fast telemetry decoder against pymavlink's parser, the oracle: the same messages
from the same datagrams (truncated payloads, several frames a datagram, garbage, a wrong
checksum), and a link that folds in nothing a wrong checksum carried."""

from __future__ import annotations

import asyncio
import math
import struct
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.mavlink.connection import MavConnection
from swarm_ctl.mavlink.fast_decode import DECODERS, parse_datagram
from swarm_ctl.mavlink.gcs import GCS_COMPONENT_ID, GCS_SYSTEM_ID
from swarm_ctl.mavlink.links import parse_link
from tests.mavlink.conftest import free_udp_port, open_peer, pack, px4_heartbeat, vehicle_mav


def _parser() -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, GCS_SYSTEM_ID, GCS_COMPONENT_ID)
    mav.robust_parsing = True
    return mav


def _same(a: Any, b: Any) -> bool:
    """Equal, NaN equal to NaN (a random payload decodes to NaN floats)."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return bool(a == b)


def _state(msg: Any) -> dict[str, Any]:
    state = dict(msg.__dict__)
    header = state.pop("_header")
    return {**state, **{f"header.{k}": v for k, v in header.__dict__.items()}}


def assert_same_messages(got: list[Any], expected: list[Any]) -> None:
    assert [type(m) for m in got] == [type(m) for m in expected]
    for a, b in zip(got, expected, strict=True):
        sa, sb = _state(a), _state(b)
        assert sa.keys() == sb.keys(), a.get_type()
        for key in sa:
            assert _same(sa[key], sb[key]), f"{a.get_type()}.{key}: {sa[key]!r} != {sb[key]!r}"


def _frame(rng: np.random.Generator, msgid: int, seq: int) -> bytes:
    """A frame of ``msgid`` with random payload bytes, a random tail of them zero (so
    MAVLink 2 truncates it, to any length down to one byte), the right checksum."""
    cls = mavlink2.mavlink_map[msgid]
    payload = bytearray(rng.integers(0, 256, cls.unpacker.size, dtype=np.uint8).tobytes())
    cut = int(rng.integers(0, len(payload) + 1))
    payload[cut:] = bytes(len(payload) - cut)
    length = len(payload)
    while length > 1 and payload[length - 1] == 0:
        length -= 1
    sysid, compid = int(rng.integers(1, 256)), int(rng.integers(0, 256))
    header = struct.pack("<BBBBBBBHB", 253, length, 0, 0, seq % 256, sysid, compid, msgid, 0)
    body = header + bytes(payload[:length])
    crc = mavlink2.x25crc(body[1:] + bytes((cls.crc_extra,))).crc
    return body + struct.pack("<H", crc)


@pytest.mark.parametrize("msgid", sorted(DECODERS))
def test_each_fast_id_decodes_as_pymavlink(msgid: int) -> None:
    rng = np.random.default_rng(msgid)
    for k in range(300):
        frame = _frame(rng, msgid, k)
        fast, oracle = _parser(), _parser()
        got = parse_datagram(fast, frame)
        assert_same_messages(got, oracle.parse_buffer(frame) or [])
        assert got[0].get_type() == mavlink2.mavlink_map[msgid].msgname
        assert fast.total_packets_received == oracle.total_packets_received == 1


def _mixed_datagram(rng: np.random.Generator, k: int) -> bytes:
    """Several frames: fast ids, other ids, MAVLink 1, a signed one, and now and then
    garbage, a flipped checksum byte or a frame cut short."""
    mav = vehicle_mav(int(rng.integers(1, 10)))
    parts: list[bytes] = []
    for _ in range(int(rng.integers(1, 6))):
        pick = int(rng.integers(0, 8))
        if pick < 4:
            parts.append(_frame(rng, int(rng.choice(sorted(DECODERS))), k))
        elif pick == 4:
            ack = mavlink2.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190)
            parts.append(pack(mav, ack))
        elif pick == 5:
            text = mavlink2.MAVLink_statustext_message(6, b"Takeoff detected")
            parts.append(pack(mav, text))
        elif pick == 6:
            v1 = mavlink2.MAVLink(None, 3, 1)
            v1.WIRE_PROTOCOL_VERSION = "1.0"
            parts.append(bytes(px4_heartbeat().pack(v1, force_mavlink1=True)))
        else:
            frame = bytearray(_frame(rng, mavlink2.MAVLINK_MSG_ID_HEARTBEAT, k))
            frame[2] = mavlink2.MAVLINK_IFLAG_SIGNED  # signed, no key: not checked
            parts.append(bytes(frame) + rng.bytes(13))
    data = bytearray(b"".join(parts))
    trouble = int(rng.integers(0, 5))
    if trouble == 1:
        data[int(rng.integers(0, len(data)))] ^= 1 << int(rng.integers(0, 8))
    elif trouble == 2:
        data = data[: int(rng.integers(1, len(data) + 1))]
    elif trouble == 3:
        at = int(rng.integers(0, len(data) + 1))
        data[at:at] = rng.bytes(int(rng.integers(1, 20)))
    return bytes(data)


def test_mixed_datagrams_give_pymavlinks_messages_in_order() -> None:
    rng = np.random.default_rng(11)
    kinds: set[str] = set()
    for k in range(3000):
        data = _mixed_datagram(rng, k)
        fast, oracle = _parser(), _parser()
        got = parse_datagram(fast, data)
        assert_same_messages(got, oracle.parse_buffer(data) or [])
        kinds |= {m.get_type() for m in got}
    assert {"BAD_DATA", "COMMAND_ACK", "STATUSTEXT", "HEARTBEAT", "LOCAL_POSITION_NED"} <= kinds


def test_wrong_checksum_is_bad_data_not_a_position() -> None:
    mav = vehicle_mav(1)
    position = mavlink2.MAVLink_local_position_ned_message(1000, 5.0, 6.0, -7.0, 0.0, 0.0, 0.0)
    frame = bytearray(pack(mav, position))
    frame[14] ^= 0x40  # a payload bit: the checksum no longer matches
    (msg,) = parse_datagram(_parser(), bytes(frame))
    assert msg.get_type() == "BAD_DATA" and "CRC" in msg.reason


async def test_link_folds_a_burst_and_nothing_with_a_wrong_checksum() -> None:
    """A burst of datagrams (several frames each) into a udpin link: every good frame
    reaches the vehicle row and the tap, in order; the corrupted ones reach neither and
    are counted bad."""
    port = free_udp_port()
    got: list[Any] = []
    tapped: list[bytes] = []
    conn = MavConnection(
        0, parse_link(f"udpin://127.0.0.1:{port}"), lambda i, m: got.append(m), tapped.append
    )
    await conn.open()
    vehicle = await open_peer()
    mav = vehicle_mav(1)
    assert vehicle.transport is not None
    good = corrupt = 0
    try:
        for k in range(400):
            frames = []
            for j in range(3):
                position = mavlink2.MAVLink_local_position_ned_message(k, k, j, 0, 0, 0, 0)
                frames.append(bytearray(pack(mav, position)))
            if k % 10 == 0:
                frames[1][12] ^= 0x01
                corrupt += 1
            good += 3 - (k % 10 == 0)
            vehicle.transport.sendto(b"".join(frames), ("127.0.0.1", port))
        async with asyncio.timeout(10):
            while len(got) + conn.bad < good + corrupt:
                await asyncio.sleep(0.01)
        assert len(got) == good and conn.bad == corrupt
        assert len(tapped) == good
        order = [(m.time_boot_ms, m.y) for m in got]
        assert order == sorted(order)  # datagrams and frames in the order sent
        assert all(bytes(m.get_msgbuf()) == t for m, t in zip(got, tapped, strict=True))
    finally:
        conn.close()
        vehicle.transport.close()
