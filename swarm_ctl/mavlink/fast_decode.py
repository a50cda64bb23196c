"""Decoding the telemetry the controller folds in, without pymavlink's per-byte parser.

pymavlink's ``parse_buffer`` costs ~25 µs a frame in Python (a parser state machine,
two copies of the frame, a header object, a message object through its constructor),
about a core at 1,000 vehicles of telemetry. A UDP datagram holds whole frames (PX4
packs several into one), so :func:`parse_datagram` walks it frame by frame with the
lengths from the headers, and a frame of one of the :data:`FAST_IDS` (unsigned
MAVLink 2, every field a scalar) is checked and decoded here: its X.25 checksum with
the message's CRC_EXTRA (``fastcrc``, pymavlink's own C CRC), its payload zero-padded
to full size as MAVLink 2 truncates it, unpacked with the class's precompiled struct,
and made into the same pymavlink message object pymavlink would make (same class,
fields, header, buffers; ``tests/mavlink/test_fast_decode.py`` compares them).

Everything else goes to pymavlink unchanged and in order: any other message id, MAVLink
1, signed frames (with a signing key every frame is signed, so a signed link uses
pymavlink's parser and its signature check throughout), and whatever does not look
like a well-formed frame, from that byte on to the end of the datagram, so garbage,
a wrong checksum or a cut-off frame gets pymavlink's BAD_DATA exactly as before.
"""

from __future__ import annotations

import struct
from typing import Any

from fastcrc import crc16
from pymavlink.dialects.v20 import common as mavlink2

#: The messages the controller folds in at telemetry rates (FleetState's handlers and
#: what PX4 streams most); only those without array fields are decoded here.
FAST_IDS = (
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE,
    mavlink2.MAVLINK_MSG_ID_TIMESYNC,
    mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT,
    mavlink2.MAVLINK_MSG_ID_ALTITUDE,
    mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
)
_STX = mavlink2.PROTOCOL_MARKER_V2
_HEADER = mavlink2.HEADER_LEN_V2
_FRAME_MIN = _HEADER + 2  # header and checksum around an empty payload
_V1_OVERHEAD = mavlink2.HEADER_LEN_V1 + 2
_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED
_SIGNATURE = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN
_CRC = struct.Struct("<H")
_mcrf4xx = crc16.mcrf4xx


class _Decoder:
    """One message class: its struct, its field order, a template of the attributes a
    decoded instance carries besides its fields."""

    __slots__ = ("cls", "extra", "header", "names", "size", "template", "unpack")

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.extra = bytes((cls.crc_extra,))
        self.unpack = cls.unpacker.unpack
        self.size = cls.unpacker.size
        #: wire-order field names, so a dict(zip(...)) sets each field from its slot
        self.names = tuple(cls.ordered_fieldnames)
        blank = cls(*[0] * len(cls.fieldnames))
        self.template = dict(blank.__dict__)
        self.header = mavlink2.MAVLink_header


def _decoders() -> dict[int, _Decoder]:
    out = {}
    for msgid in FAST_IDS:
        cls = mavlink2.mavlink_map[msgid]
        if not any(cls.array_lengths):
            out[msgid] = _Decoder(cls)
    return out


DECODERS = _decoders()


def decode_frame(frame: bytes, decoder: _Decoder) -> Any | None:
    """The message in one unsigned MAVLink 2 ``frame`` of ``decoder``'s id, or None
    if its checksum is wrong (pymavlink then says why)."""
    mlen = frame[1]
    end = _HEADER + mlen
    if _mcrf4xx(frame[1:end] + decoder.extra, 0xFFFF) != _CRC.unpack_from(frame, end)[0]:
        return None
    payload = frame[_HEADER:end]
    full = payload + bytes(decoder.size - mlen) if mlen < decoder.size else payload
    values = decoder.unpack(full[: decoder.size])
    msg = decoder.cls.__new__(decoder.cls)
    state = msg.__dict__
    state.update(decoder.template)
    state.update(zip(decoder.names, values, strict=True))
    msgbuf = bytearray(frame)
    state["_msgbuf"] = msgbuf
    state["_payload"] = msgbuf[6:end]
    state["_crc"] = _CRC.unpack_from(frame, end)[0]
    state["_header"] = decoder.header(
        decoder.cls.id, 0, frame[3], mlen, frame[4], frame[5], frame[6]
    )
    return msg


def parse_datagram(mav: mavlink2.MAVLink, data: bytes) -> list[Any]:
    """Every message in one datagram, in order, as ``mav.parse_buffer`` would return
    them from a parser with an empty buffer (the caller resets it per datagram)."""
    out: list[Any] = []
    size = len(data)
    at = 0
    while at < size:
        if data[at] != _STX or size - at < _FRAME_MIN:
            return out + _pymavlink(mav, data[at:])
        mlen, flags = data[at + 1], data[at + 2]
        end = at + _FRAME_MIN + mlen + (_SIGNATURE if flags == _SIGNED else 0)
        if flags & ~_SIGNED or end > size:
            return out + _pymavlink(mav, data[at:])
        frame = data[at:end]
        decoder = DECODERS.get(frame[7] | frame[8] << 8 | frame[9] << 16) if not flags else None
        msg = None if decoder is None else decode_frame(frame, decoder)
        if msg is None:
            out += _pymavlink(mav, frame)
        else:
            mav.total_packets_received += 1
            mav.total_bytes_received += len(frame)
            out.append(msg)
        at = end
    return out


def _pymavlink(mav: mavlink2.MAVLink, data: bytes) -> list[Any]:
    """pymavlink's messages from ``data`` (the parser is at a frame boundary with an
    empty buffer, as it is after the last whole frame of a datagram)."""
    return mav.parse_buffer(data) or []
