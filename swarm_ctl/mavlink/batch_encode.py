"""MAVLink 2 frames of one message type for many vehicles at once, packed with numpy.

Every control tick sends one SET_POSITION_TARGET_LOCAL_NED to each vehicle; the frames
differ in a few payload fields, the sequence number and the checksum. pymavlink builds
each one in Python (a message object, ``struct.pack``, a header object: ~15 µs a frame,
a third of a core at 1,000 vehicles and 20 Hz). :class:`BatchEncoder` packs all payloads
as one structured numpy array in pymavlink's wire order, truncates trailing zero bytes
as MAVLink 2 does (``MAVLink_message._pack``: never below one byte), and computes the
X.25 checksum (CRC-16/MCRF4XX over header, payload and the message's CRC_EXTRA) for the
whole batch with one table lookup per byte column. Signing (MAVLink 2 signatures with
SHA-256, ``swarm_ctl.mavlink.signing``) is per frame, as each frame has its own
timestamp. pymavlink's encoder is the oracle: ``tests/mavlink/test_batch_encode.py``
compares bytes for many random inputs.
"""

from __future__ import annotations

import hashlib
import struct
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

UInt8Array = np.ndarray[Any, np.dtype[np.uint8]]
UInt16Array = np.ndarray[Any, np.dtype[np.uint16]]

#: struct codes of the scalar MAVLink field types → little-endian numpy types
_NUMPY = {
    "B": "u1",
    "b": "i1",
    "H": "<u2",
    "h": "<i2",
    "I": "<u4",
    "i": "<i4",
    "Q": "<u8",
    "q": "<i8",
    "f": "<f4",
    "d": "<f8",
}
HEADER_LEN = mavlink2.HEADER_LEN_V2
CRC_LEN = 2
SIGNATURE_LEN = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN
FLOAT32_MAX = float(np.finfo(np.float32).max)


def _crc_table() -> UInt16Array:
    """CRC-16/MCRF4XX one byte at a time: crc' = (crc >> 8) ^ T[(crc ^ byte) & 0xFF]."""
    table = np.zeros(256, np.uint16)
    for byte in range(256):
        acc = byte
        for _ in range(8):  # reflected polynomial 0x1021
            acc = (acc >> 1) ^ (0x8408 if acc & 1 else 0)
        table[byte] = acc
    return table


CRC_TABLE = _crc_table()
#: The longest checksummed run: header after the magic byte, payload, CRC_EXTRA.
_CRC_SPAN = HEADER_LEN - 1 + 255 + 1


def _step(crc: UInt16Array) -> UInt16Array:
    """One checksum step on a zero byte, S(c) = (c >> 8) ^ T[c & 0xFF]: linear over
    GF(2), and the step on byte b is S(c ^ b) = S(c) ^ S(b)."""
    return (crc >> 8) ^ CRC_TABLE[crc & 0xFF]


def _position_tables() -> UInt16Array:
    """``P[d, b]``: what byte ``b`` contributes to the checksum when ``d`` bytes (itself
    included) are checksummed from it on, S^d(b). The checksum of bytes b_0..b_{L-1}
    is then S^L(0xFFFF) ^ XOR_j P[L - j, b_j]: one gather per byte column, and none
    for a column that is the same in every frame."""
    tables = np.zeros((_CRC_SPAN + 1, 256), np.uint16)
    acc = np.arange(256, dtype=np.uint16)
    for d in range(1, _CRC_SPAN + 1):
        acc = _step(acc)
        tables[d] = acc
    return tables


_POSITION = _position_tables()
_START = np.zeros(_CRC_SPAN + 1, np.uint16)  # S^L(0xFFFF): where the checksum starts
_START[0] = 0xFFFF
for _d in range(1, _CRC_SPAN + 1):
    _START[_d] = _step(_START[_d - 1 : _d])[0]


def x25_rows(rows: UInt8Array) -> UInt16Array:
    """The X.25 checksum (from 0xFFFF) of every row of ``rows`` (n, width)."""
    n, width = rows.shape
    distance = width - np.arange(width)
    varies = (rows != rows[:1]).any(axis=0)
    same = np.flatnonzero(~varies)
    crc = int(_START[width]) ^ int(
        np.bitwise_xor.reduce(_POSITION[distance[same], rows[0, same]], initial=0)
    )
    cols = np.flatnonzero(varies)
    if cols.size == 0:
        return np.full(n, crc, np.uint16)
    parts = _POSITION[distance[cols], rows[:, cols]]
    return np.bitwise_xor.reduce(parts, axis=1) ^ np.uint16(crc)


def wire_dtype(cls: Any) -> np.dtype[Any]:
    """The packed numpy dtype of a message class's payload, fields in wire order;
    ValueError for a message with array fields (not needed for setpoints)."""
    if any(cls.array_lengths):
        raise ValueError(f"{cls.msgname}: array fields are not batch-encoded")
    codes = cls.unpacker.format.lstrip("<")
    names = cls.ordered_fieldnames
    if len(codes) != len(names):
        raise ValueError(f"{cls.msgname}: format {codes!r} does not match its fields")
    return np.dtype([(name, _NUMPY[code]) for name, code in zip(names, codes, strict=True)])


class BatchEncoder:
    """MAVLink 2 frames of message class ``cls`` from one source (system, component)."""

    def __init__(self, cls: Any, src_system: int, src_component: int) -> None:
        self.cls = cls
        self.dtype = wire_dtype(cls)
        self.size = self.dtype.itemsize
        self._id = cls.id
        self._extra = np.uint8(cls.crc_extra)
        self._floats = [n for n in self.dtype.names or () if self.dtype[n].kind == "f"]
        self._src = (src_system, src_component)

    def payloads(self, n: int, fields: dict[str, Any]) -> UInt8Array:
        """(n, size) payload bytes; ``fields`` maps field names to scalars or (n,)
        arrays (missing fields are zero). OverflowError for a finite float past
        float32's range, which pymavlink's ``struct.pack`` refuses too."""
        packed = np.zeros(n, self.dtype)
        for name, value in fields.items():
            if name in self._floats:
                value = np.asarray(value, np.float64)
                if (np.abs(value[np.isfinite(value)]) > FLOAT32_MAX).any():
                    raise OverflowError(f"{self.cls.msgname}.{name}: float too large to pack")
            packed[name] = value
        return packed.view(np.uint8).reshape(n, self.size)

    def frames(
        self,
        payloads: UInt8Array,
        seq: np.ndarray[Any, np.dtype[np.int64]],
        signing: list[tuple[bytes, int, int]] | None = None,
    ) -> list[bytes]:
        """One frame per payload row, with sequence numbers ``seq`` (taken mod 256).

        ``signing``: per row (secret key, link id, timestamp) to sign with, as
        pymavlink's ``sign_packet`` does; None: unsigned."""
        if payloads[:, -1].all():  # the usual case: nothing to truncate
            out = self._frames(payloads, seq, signing is not None)
        else:
            out = self._truncated(payloads, seq, signing is not None)
        if signing is not None:
            out = [_signed(frame, *sign) for frame, sign in zip(out, signing, strict=True)]
        return out

    def _truncated(
        self, payloads: UInt8Array, seq: np.ndarray[Any, Any], signed: bool
    ) -> list[bytes]:
        """Frames of payloads with trailing zero bytes, grouped by truncated length."""
        nonzero = payloads != 0
        last = self.size - np.argmax(nonzero[:, ::-1], axis=1)  # one past the last non-zero
        lengths = np.where(nonzero.any(axis=1), last, 1)  # all zero: one byte stays
        out: list[bytes] = [b""] * payloads.shape[0]
        for length in np.unique(lengths).tolist():
            rows = np.flatnonzero(lengths == length)
            group = self._frames(payloads[rows, :length], seq[rows], signed)
            for row, frame in zip(rows.tolist(), group, strict=True):
                out[row] = frame
        return out

    def _frames(self, body: UInt8Array, seq: np.ndarray[Any, Any], signed: bool) -> list[bytes]:
        """Frames of payloads that all have one (truncated) length."""
        n, length = body.shape
        frame = np.empty((n, HEADER_LEN + length + CRC_LEN), np.uint8)
        frame[:, 0] = mavlink2.PROTOCOL_MARKER_V2
        frame[:, 1] = length
        frame[:, 2] = mavlink2.MAVLINK_IFLAG_SIGNED if signed else 0
        frame[:, 3] = 0  # compat flags
        frame[:, 4] = seq & 0xFF
        frame[:, 5], frame[:, 6] = self._src
        frame[:, 7] = self._id & 0xFF
        frame[:, 8] = (self._id >> 8) & 0xFF
        frame[:, 9] = self._id >> 16
        frame[:, HEADER_LEN : HEADER_LEN + length] = body
        crc = x25_rows(frame[:, 1 : HEADER_LEN + length])
        crc = _step(crc ^ self._extra)
        frame[:, -2] = crc & 0xFF
        frame[:, -1] = crc >> 8
        width = frame.shape[1]
        flat = frame.tobytes()
        return [flat[i : i + width] for i in range(0, n * width, width)]


_LINK_TIMESTAMP = struct.Struct("<BQ")


def _signed(frame: bytes, key: bytes, link_id: int, timestamp: int) -> bytes:
    """``frame`` with its signature block: link id, 48-bit timestamp, and the first six
    bytes of SHA-256(key + everything before them) (pymavlink's ``sign_packet``)."""
    frame += _LINK_TIMESTAMP.pack(link_id, timestamp)[:7]
    return frame + hashlib.sha256(key + frame).digest()[: SIGNATURE_LEN - 7]
