"""The batch setpoint encoder against pymavlink, the oracle: the same bytes, every time."""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.clock import VehicleClock
from swarm_ctl.mavlink import signing
from swarm_ctl.mavlink.batch_encode import BatchEncoder, x25_rows
from swarm_ctl.mavlink.gcs import GCS_COMPONENT_ID, GCS_SYSTEM_ID
from swarm_ctl.mavlink.links import parse_link
from swarm_ctl.mavlink.swarm import VELOCITY_MASK, Swarm
from tests.mavlink.conftest import HOME, free_udp_port, open_peer, px4_heartbeat

SETPOINT = mavlink2.MAVLink_set_position_target_local_ned_message
FIELDS = SETPOINT.fieldnames  # constructor order
FLOATS = [n for n, t in zip(FIELDS, SETPOINT.fieldtypes, strict=True) if t == "float"]


def _random_fields(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    """Random setpoints, a third of each field zero so payloads truncate at every length
    (coordinate_frame is the last byte on the wire: zero there truncates)."""
    out: dict[str, np.ndarray] = {
        "time_boot_ms": rng.integers(0, 2**32, n),
        "target_system": rng.integers(0, 256, n),
        "target_component": rng.integers(0, 256, n),
        "coordinate_frame": rng.integers(0, 256, n),
        "type_mask": rng.integers(0, 2**16, n),
    }
    for name in FLOATS:
        out[name] = rng.normal(0.0, 10.0 ** rng.integers(-3, 6), n).astype(np.float32)
    for name, values in out.items():
        values[rng.random(n) < 1 / 3] = 0
        out[name] = values
    zeros = rng.random(n) < 0.05  # some all-zero payloads: one byte stays
    for values in out.values():
        values[zeros] = 0
    return out


def _oracle(mav: mavlink2.MAVLink, fields: dict[str, np.ndarray], row: int) -> bytes:
    args = [fields[name][row].item() for name in FIELDS]
    return bytes(SETPOINT(*args).pack(mav))


@pytest.mark.parametrize("seed", range(20))
def test_frames_equal_pymavlink(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 300))
    fields = _random_fields(rng, n)
    seq = rng.integers(0, 1000, n)  # taken mod 256: wraps
    enc = BatchEncoder(SETPOINT, GCS_SYSTEM_ID, GCS_COMPONENT_ID)
    frames = enc.frames(enc.payloads(n, fields), seq)
    mav = mavlink2.MAVLink(None, GCS_SYSTEM_ID, GCS_COMPONENT_ID)
    lengths = set()
    for row in range(n):
        mav.seq = int(seq[row]) % 256
        assert frames[row] == _oracle(mav, fields, row), f"seed {seed} row {row}"
        lengths.add(frames[row][1])
    if n > 100:
        assert len(lengths) > 1 and 1 in lengths  # truncation really exercised


@pytest.mark.parametrize("seed", range(5))
def test_signed_frames_equal_pymavlink(seed: int, tmp_path: Any) -> None:
    rng = np.random.default_rng(100 + seed)
    n = 64
    fields = _random_fields(rng, n)
    key = signing.SigningKey(tmp_path / "key", rng.bytes(32))
    seq = (np.arange(n) + 240) % 256  # wraps through 255 → 0
    mav = signing.framer(key, link_id=int(rng.integers(0, 256)))
    start = mav.signing.timestamp + 10**9  # far enough ahead that the clock never passes it
    enc = BatchEncoder(SETPOINT, GCS_SYSTEM_ID, GCS_COMPONENT_ID)
    signs = [(key.secret, mav.signing.link_id, start + row) for row in range(n)]
    frames = enc.frames(enc.payloads(n, fields), seq, signs)
    mav.signing.timestamp = start
    for row in range(n):
        mav.seq = int(seq[row])
        expected = _oracle(mav, fields, row)  # pymavlink advances the timestamp itself
        assert frames[row] == expected, f"seed {seed} row {row}"
    # and the ground station's own verifier takes them
    reader = signing.framer(key, link_id=0)
    reader.signing.timestamp = start - 1
    msgs = reader.parse_buffer(b"".join(frames)) or []
    assert [m.get_type() for m in msgs] == ["SET_POSITION_TARGET_LOCAL_NED"] * n


def test_checksum_of_rows_is_x25() -> None:
    rng = np.random.default_rng(7)
    rows = rng.integers(0, 256, (200, 70)).astype(np.uint8)
    rows[:, 3] = 17  # a column the same in every row: the constant part
    for row, crc in zip(rows, x25_rows(rows), strict=True):
        assert int(crc) == mavlink2.x25crc(bytes(row)).crc


def test_overflowing_float_refused_like_struct() -> None:
    enc = BatchEncoder(SETPOINT, GCS_SYSTEM_ID, GCS_COMPONENT_ID)
    with pytest.raises(OverflowError, match="vx"):
        enc.payloads(2, {"vx": np.array([1.0, 1e39])})


async def test_swarm_setpoints_on_the_wire_are_pymavlink_bytes() -> None:
    """What the swarm sends (and records in the tlog) is, byte for byte, pymavlink's
    encoding of the setpoint with the link's sequence number, which keeps counting
    across heartbeats and setpoints."""
    port = free_udp_port()
    tapped: list[bytes] = []
    swarm = Swarm(
        [1],
        [7],
        [parse_link(f"udpin://127.0.0.1:{port}")],
        HOME,
        VehicleClock(1.0),
        20.0,
        tap=tapped.append,
    )
    endpoint = swarm.endpoints[0]
    await endpoint.open()
    vehicle = await open_peer(system_id=7)
    try:
        vehicle.send(px4_heartbeat(), ("127.0.0.1", port))
        async with asyncio.timeout(5):
            while not endpoint.reply:
                await asyncio.sleep(0.005)
        swarm.v_sp[0] = (1.25, -0.5, -2.0)
        swarm.streaming[0] = True
        oracle = mavlink2.MAVLink(None, GCS_SYSTEM_ID, GCS_COMPONENT_ID)
        for k in range(300):  # through a sequence wrap
            swarm.send_setpoints()
            raw = tapped[-1]
            msg = SETPOINT(
                raw_field(raw, "time_boot_ms"),
                7,
                mavlink2.MAV_COMP_ID_AUTOPILOT1,
                mavlink2.MAV_FRAME_LOCAL_NED,
                VELOCITY_MASK,
                0.0,
                0.0,
                0.0,
                1.25,
                -0.5,
                -2.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            )
            oracle.seq = k % 256
            assert raw == bytes(msg.pack(oracle))
        got = await vehicle.next("SET_POSITION_TARGET_LOCAL_NED")
        assert (got.vx, got.vy, got.vz, got.target_system) == (1.25, -0.5, -2.0, 7)
        assert endpoint.sent == 300 and endpoint.mav.seq == 300 % 256
    finally:
        endpoint.close()
        assert vehicle.transport is not None
        vehicle.transport.close()


def raw_field(raw: bytes, name: str) -> Any:
    """A field of the frame ``raw``, as pymavlink decodes it."""
    (msg,) = mavlink2.MAVLink(None, 1, 1).parse_buffer(raw) or []
    return getattr(msg, name)


async def test_signed_swarm_setpoints_verify_and_are_pymavlinks(tmp_path: Any) -> None:
    """With a key the batch path signs each setpoint with its link's next timestamp:
    the vehicle, holding the key, verifies every one, and each is byte for byte what
    pymavlink's signing framer makes of the same setpoint, sequence and timestamp."""
    secret = bytes(range(1, 33))
    key = signing.SigningKey(tmp_path / "key", secret)
    port = free_udp_port()
    tapped: list[bytes] = []
    swarm = Swarm(
        [1],
        [1],
        [parse_link(f"udpin://127.0.0.1:{port}")],
        HOME,
        VehicleClock(1.0),
        20.0,
        tap=tapped.append,
        key=key,
    )
    endpoint = swarm.endpoints[0]
    await endpoint.open()
    vehicle = await open_peer()
    s = vehicle.mav.signing
    s.secret_key, s.sign_outgoing, s.timestamp = secret, True, signing.wall_timestamp()
    assert vehicle.transport is not None
    try:
        vehicle.send(px4_heartbeat(), ("127.0.0.1", port))
        async with asyncio.timeout(5):
            while not endpoint.reply:
                await asyncio.sleep(0.005)
        swarm.v_sp[0] = (0.5, 2.0, -1.0)
        swarm.streaming[0] = True
        for _ in range(20):
            swarm.send_setpoints()
        for _ in range(20):
            got = await vehicle.next("SET_POSITION_TARGET_LOCAL_NED")
            assert got._signed and (got.vx, got.vy, got.vz) == (0.5, 2.0, -1.0)
        assert s.badsig_count == 0 and s.reject_count == 0
        oracle = signing.framer(key, link_id=0)
        for k, raw in enumerate(tapped[-20:]):
            (msg,) = mavlink2.MAVLink(None, 1, 1).parse_buffer(raw) or []
            oracle.seq = k
            oracle.signing.timestamp = int.from_bytes(raw[-12:-6], "little")
            assert raw == bytes(msg.pack(oracle))
    finally:
        endpoint.close()
        vehicle.transport.close()
