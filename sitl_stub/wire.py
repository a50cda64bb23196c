"""MAVLink 2 framing with a fast CRC: encode outgoing frames, split and check incoming ones.

pymavlink supplies the message definitions (struct layout, CRC extra, field order) but its
pure-Python CRC costs ~10 µs per frame, which alone would eat a core at 1,000 vehicles.
CRC-16/MCRF4XX is the bit-reflected form of CRC-CCITT, so it can be computed with the C
implementation in ``binascii.crc_hqx`` on bit-reversed bytes (~0.4 µs per frame).
"""

from __future__ import annotations

import binascii
import math
import struct
from collections.abc import Iterator
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from .signing import Signing

_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
_REV16 = [int(f"{i:016b}"[::-1], 2) for i in range(65536)]
_HEADER = struct.Struct("<BBBBBBBHB")  # stx len incompat compat seq sys comp msgid(lo16) msgid(hi8)
_V1_HEADER = struct.Struct("<BBBBBB")
STX_V2 = mavlink2.PROTOCOL_MARKER_V2
STX_V1 = mavlink2.PROTOCOL_MARKER_V1
SIGNED_FLAG = mavlink2.MAVLINK_IFLAG_SIGNED
SIGNATURE_LEN = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN
_STX_V2_BYTE = bytes((STX_V2,))
_STX_V1_BYTE = bytes((STX_V1,))


def x25crc(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX of ``data`` (MAVLink's checksum), continuing from ``crc``."""
    return _REV16[binascii.crc_hqx(data.translate(_REV8), _REV16[crc])]


class MessageSpec:
    """Everything needed to pack and unpack one message type, taken from pymavlink."""

    __slots__ = (
        "array_lengths",
        "cls",
        "crc_extra",
        "extra",
        "flat",
        "id_hi",
        "id_lo",
        "msgid",
        "names",
        "perm",
        "size",
        "struct",
    )

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.msgid: int = cls.id
        self.crc_extra: int = cls.crc_extra
        self.extra = bytes((cls.crc_extra,))
        self.id_lo: int = cls.id & 0xFFFF
        self.id_hi: int = cls.id >> 16
        self.struct: struct.Struct = cls.unpacker
        self.size: int = cls.unpacker.size
        self.names: list[str] = list(cls.ordered_fieldnames)
        # pymavlink lists array_lengths in wire (ordered_fieldnames) order.
        self.array_lengths: list[int] = list(cls.array_lengths)
        # Without numeric arrays the wire tuple maps 1:1 to constructor arguments.
        self.perm: list[int] | None = None
        # Scalars only (no arrays, no strings): values() is one comprehension.
        self.flat = not any(self.array_lengths)
        if not any(
            a and cls.fieldtypes[cls.fieldnames.index(n)] != "char"
            for n, a in zip(self.names, self.array_lengths, strict=True)
        ):
            self.perm = [self.names.index(n) for n in cls.fieldnames]

    def values(self, fields: dict[str, Any]) -> list[Any]:
        """Flatten named fields into struct order (arrays expanded, missing fields zero)."""
        if self.flat:
            get = fields.get
            return [get(n, 0) for n in self.names]
        out: list[Any] = []
        for name, alen in zip(self.names, self.array_lengths, strict=True):
            value = fields.get(name, 0)
            if alen and not isinstance(value, bytes | str):
                seq = [] if isinstance(value, int) else list(value)
                seq += [0] * (alen - len(seq))
                out.extend(seq[:alen])
            elif isinstance(value, str):
                out.append(value.encode())
            else:
                out.append(value)
        return out


_SPECS: dict[int, MessageSpec] = {}


def spec(msgid: int) -> MessageSpec | None:
    """The MessageSpec for a message id of the common dialect, or None if unknown."""
    found = _SPECS.get(msgid)
    if found is None:
        cls = mavlink2.mavlink_map.get(msgid)
        if cls is None:
            return None
        found = _SPECS[msgid] = MessageSpec(cls)
    return found


def frame(
    seq: int,
    sysid: int,
    compid: int,
    ms: MessageSpec,
    payload: bytes,
    signing: Signing | None = None,
    now: float = 0.0,
) -> bytes:
    """One MAVLink 2 frame around an already packed payload (trailing zeros truncated),
    signed when a signing key is installed."""
    body = payload.rstrip(b"\0") or b"\0"
    flags = SIGNED_FLAG if signing is not None else 0
    header = _HEADER.pack(
        STX_V2,
        len(body),
        flags,
        0,
        seq & 0xFF,
        sysid,
        compid,
        ms.id_lo,
        ms.id_hi,
    )
    crc = _REV16[binascii.crc_hqx((header[1:] + body + ms.extra).translate(_REV8), 0xFFFF)]
    out = header + body + crc.to_bytes(2, "little")
    if signing is not None:
        out += signing.sign(out, now)
    return out


FLOAT32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
_INT_LIMITS = {
    code: (-(1 << (8 * size - 1)), (1 << (8 * size - 1)) - 1)
    if code.islower()
    else (0, (1 << (8 * size)) - 1)
    for code, size in (
        ("b", 1),
        ("B", 1),
        ("h", 2),
        ("H", 2),
        ("i", 4),
        ("I", 4),
        ("q", 8),
        ("Q", 8),
    )
}


def _codes(fmt: str) -> list[str]:
    """One struct code per packed value (``50s`` is one value, ``4f`` four)."""
    out: list[str] = []
    count = ""
    for ch in fmt.lstrip("<>=!@"):
        if ch.isdigit():
            count += ch
            continue
        out += [ch] if ch == "s" else [ch] * int(count or 1)
        count = ""
    return out


def _saturated(code: str, value: Any) -> Any:
    """``value`` as C stores it in a field of struct ``code``: a float past float32's
    range is ±inf (the ``(float)`` cast), an integer past the field's range its limit."""
    if code == "f" and isinstance(value, float) and math.isfinite(value):
        return value if abs(value) <= FLOAT32_MAX else math.copysign(math.inf, value)
    limits = _INT_LIMITS.get(code)
    if limits is not None and isinstance(value, int):
        return min(max(value, limits[0]), limits[1])
    return value


def pack(layout: struct.Struct, *values: Any) -> bytes:
    """``layout.pack(*values)``, with values past a field's range saturated as PX4's C
    casts them instead of raised (a guidance or a speed computed from an absurd parameter
    must not take the stub's tick down; it goes out as ±inf or the field's limit)."""
    try:
        return layout.pack(*values)
    except (OverflowError, struct.error):
        codes = _codes(layout.format)
        return layout.pack(*[_saturated(c, v) for c, v in zip(codes, values, strict=True)])


def encode(
    seq: int,
    sysid: int,
    compid: int,
    ms: MessageSpec,
    fields: dict[str, Any],
    signing: Signing | None = None,
    now: float = 0.0,
) -> bytes:
    """Pack named fields into one MAVLink 2 frame."""
    return frame(
        seq,
        sysid,
        compid,
        ms,
        pack(ms.struct, *ms.values(fields)),
        signing,
        now,
    )


class Incoming:
    """A decoded message plus who sent it (the pymavlink object carries the fields);
    ``raw`` is the whole frame, signature included, for signature checks."""

    __slots__ = ("msg", "msgid", "raw", "signed", "src_comp", "src_sys")

    def __init__(
        self, msg: Any, src_sys: int, src_comp: int, msgid: int, signed: bool, raw: bytes
    ) -> None:
        self.msg = msg
        self.src_sys = src_sys
        self.src_comp = src_comp
        self.msgid = msgid
        self.signed = signed
        self.raw = raw


def _decode(ms: MessageSpec, payload: bytes) -> Any:
    """Build the pymavlink message object from a (possibly truncated) payload."""
    if len(payload) < ms.size:
        payload = payload + bytes(ms.size - len(payload))
    flat = ms.struct.unpack(payload[: ms.size])
    if ms.perm is not None:
        return ms.cls(*[flat[j] for j in ms.perm])
    fields: dict[str, Any] = {}
    i = 0
    for name, alen in zip(ms.names, ms.array_lengths, strict=True):
        if alen and not isinstance(flat[i], bytes):
            fields[name] = list(flat[i : i + alen])
            i += alen
        else:
            fields[name] = flat[i]  # char arrays stay bytes: pymavlink decodes them
            i += 1
    return ms.cls(**fields)


def _next_stx(data: bytes, start: int) -> int:
    """Index of the next possible frame start at or after ``start`` (len(data) if none)."""
    v2_at = data.find(_STX_V2_BYTE, start)
    v1_at = data.find(_STX_V1_BYTE, start)
    if v2_at < 0:
        return v1_at if v1_at >= 0 else len(data)
    return v2_at if v1_at < 0 or v2_at < v1_at else v1_at


def parse_datagram(data: bytes, wanted: frozenset[int] | None = None) -> Iterator[Incoming]:
    """Yield every valid frame in a datagram; garbage and bad CRCs are skipped, never raised.

    A datagram may hold several frames (PX4 and MAVSDK both bundle). ``wanted`` limits
    decoding to the message ids the caller handles; others are checked and dropped.
    """
    i = 0
    n = len(data)
    while i < n:
        stx = data[i]
        if stx == STX_V2:
            if i + 12 > n:
                return
            plen = data[i + 1]
            sig = SIGNATURE_LEN if data[i + 2] & SIGNED_FLAG else 0
            head = 10
            msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
        elif stx == STX_V1:
            if i + 8 > n:
                return
            plen = data[i + 1]
            sig = 0
            head = 6
            msgid = data[i + 5]
        else:
            i = _next_stx(data, i + 1)
            continue
        body_end = i + head + plen
        end = body_end + 2 + sig
        if body_end + 2 > n:
            return
        ms = _SPECS.get(msgid) or spec(msgid)
        if ms is None or (wanted is not None and msgid not in wanted):
            i = end  # a frame we do not handle: skip it whole (its CRC cannot be checked
            continue  # without the message's CRC extra)
        crc = _REV16[binascii.crc_hqx((data[i + 1 : body_end] + ms.extra).translate(_REV8), 0xFFFF)]
        if crc != data[body_end] | (data[body_end + 1] << 8) or plen > ms.size or end > n:
            i = _next_stx(data, i + 1)  # not a frame after all: resynchronise
            continue
        try:
            msg = _decode(ms, data[i + head : body_end])
        except (struct.error, TypeError, ValueError):
            i = end
            continue
        src = i + (5 if head == 10 else 3)
        yield Incoming(msg, data[src], data[src + 1], msgid, sig > 0, data[i:end])
        i = end
