"""MAVLink 2 message signing, as PX4 enforces it once a key is installed.

PX4 (``src/modules/mavlink/mavlink_sign_control.cpp``, ``docs/en/mavlink/message_signing.md``)
starts with the key of its key file, or a GCS installs one with SETUP_SIGNING (refused
while armed; once a key is active, only a correctly signed SETUP_SIGNING changes it, and
an all-zero key with a zero timestamp turns signing off). From then on the vehicle signs
what it sends and accepts only correctly signed messages, except HEARTBEAT,
RADIO_STATUS, ADSB_VEHICLE and COLLISION (``unsigned_messages``). A signature is the
first 6 bytes of SHA-256(key + frame up to the signature's timestamp); timestamps (10 µs
units since 2015-01-01) must increase per (link id, system, component), and a new stream
more than 60 s behind the vehicle's own timestamp is rejected (replay protection).

``sitl-stub --signing-key-file FILE`` is PX4 booting with a key file: every vehicle
starts with the key (:func:`read_key_file` for the formats), its signing clock at the
wall clock (or the file's stored timestamp, if later) and running with simulated time.
"""

from __future__ import annotations

import hashlib
import os
import stat
import struct
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

UNSIGNED_ALLOWED = frozenset(
    {
        mavlink2.MAVLINK_MSG_ID_HEARTBEAT,
        mavlink2.MAVLINK_MSG_ID_RADIO_STATUS,
        mavlink2.MAVLINK_MSG_ID_ADSB_VEHICLE,
        mavlink2.MAVLINK_MSG_ID_COLLISION,
    }
)
NEW_STREAM_WINDOW = 6_000_000  # 60 s in 10 µs units
SIGNATURE_LEN = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN  # link id, 6-byte timestamp, 6-byte hash
MIN_FRAME_LEN = 12  # MAVLink 2 header (10) and CRC (2)
KEY_LEN = 32
PX4_KEY_FILE_LEN = 40  # PX4's mavlink-signing-key.bin: the key, then a uint64 timestamp
SIGNING_EPOCH = 1_420_070_400  # 2015-01-01 00:00 UTC in Unix seconds
_TS = struct.Struct("<Q")
#: The signature's timestamp field is 48 bits; SETUP_SIGNING's initial_timestamp is 64, so
#: the clock is written as its low six bytes (the C library's memcpy of them), never packed
#: past what a uint64 holds.
TIMESTAMP_MASK = (1 << 48) - 1


def read_key_file(path: str | Path) -> tuple[bytes, int]:
    """(key, stored timestamp) from a key file: 64 hexadecimal digits, 32 raw bytes or
    PX4's 40-byte key file. ValueError naming the file if it cannot be used: missing,
    readable or writable by its group or others, or not a key (all zeros included)."""
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise ValueError(
                f"{path}: permissions {stat.S_IMODE(mode):04o} are too open for a signing "
                f"key (chmod 600 {path})"
            )
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror}") from None
    if len(data) == KEY_LEN:
        key, stored = data, 0
    elif len(data) == PX4_KEY_FILE_LEN:
        key, stored = data[:KEY_LEN], int.from_bytes(data[KEY_LEN:], "little")
    else:
        try:
            key, stored = bytes.fromhex(data.strip().decode("ascii")), 0
        except (UnicodeDecodeError, ValueError):
            key, stored = b"", 0
    if len(key) != KEY_LEN or not any(key):
        raise ValueError(
            f"{path}: not a signing key: 64 hexadecimal digits, 32 raw bytes or PX4's "
            f"40-byte key file, not all zeros"
        )
    return key, stored


def wall_timestamp() -> int:
    """Now on the signing clock: 10 µs units since 2015-01-01 UTC."""
    return int((time.time() - SIGNING_EPOCH) * 100_000)


def is_blank(key: bytes, initial_timestamp: int) -> bool:
    """A SETUP_SIGNING that turns signing off: all-zero key and zero timestamp (PX4's
    ``new_key_blank``)."""
    return initial_timestamp == 0 and not any(key)


class Signing:
    """One vehicle's key, clock and per-stream timestamps."""

    def __init__(self, key: bytes, initial_timestamp: int, now: float, link_id: int = 0) -> None:
        self.key = bytes(key)
        self.link_id = link_id
        self._base = int(initial_timestamp)
        self._base_time = now
        self._last = int(initial_timestamp)
        self.streams: dict[tuple[int, int, int], int] = {}
        self.rejected = 0

    def timestamp(self, now: float) -> int:
        """Our signing clock: the key's initial timestamp plus simulated time, never
        behind a timestamp we accepted, strictly increasing."""
        timestamp = max(self._base + int((now - self._base_time) * 100_000), self._last + 1)
        self._last = timestamp
        return timestamp

    def sign(self, unsigned_part: bytes, now: float) -> bytes:
        """The 13 signature bytes (link id, timestamp, signature) for a frame whose
        incompat flag already says "signed"."""
        tail = bytes((self.link_id,)) + _TS.pack(self.timestamp(now) & TIMESTAMP_MASK)[:6]
        digest = hashlib.sha256(self.key + unsigned_part + tail).digest()[:6]
        return tail + digest

    def check(self, frame: bytes, src_sys: int, src_comp: int) -> bool:
        """True if a signed frame (signature included) is authentic and not a replay."""
        if len(frame) < SIGNATURE_LEN + MIN_FRAME_LEN:
            return False
        body, signature = frame[:-6], frame[-6:]
        if hashlib.sha256(self.key + body).digest()[:6] != signature:
            self.rejected += 1
            return False
        link_id = frame[-SIGNATURE_LEN]
        timestamp = int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, src_sys, src_comp)
        last = self.streams.get(stream)
        if (last is not None and timestamp <= last) or (
            last is None and timestamp + NEW_STREAM_WINDOW < self._last
        ):
            self.rejected += 1
            return False
        self.streams[stream] = timestamp
        self._last = max(self._last, timestamp)
        return True
