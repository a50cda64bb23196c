"""Fuzz inputs: random and mutated MAVLink datagrams, and command sessions, from one RNG.

Everything here is built with pymavlink (so lengths, CRC extras and CRCs are right before
a mutation breaks them on purpose) and drawn from a ``random.Random`` handed in: the
standalone fuzzer seeds it, hypothesis hands in one it controls (``st.randoms``), so every
input is reproducible and hypothesis can shrink it. Nothing here imports the code under
test: a fuzzer that shared the parser's notion of a frame could not find its mistakes.

Kinds of datagram (:data:`KINDS`):

- ``noise``: random bytes, biased toward MAVLink's start bytes so the parsers resync often.
- ``valid``: one well-formed MAVLink 1 or 2 frame of any message of the common dialect,
  every field random with extremes (NaN, ±inf, float32 max, denormals, the int limits).
- ``mutated``: a valid frame with one to three mutations (:data:`MUTATIONS`): truncated,
  bits flipped, a wrong CRC, a wrong length byte (with and without a CRC that matches
  it), extension bytes past the known payload, the signed flag without a signature, a
  garbage signature, another message id under the old CRC, bytes inserted or deleted.
- ``bundle``: several frames in one datagram (PX4 and MAVSDK bundle), valid or mutated,
  with garbage between them.
- ``telemetry`` / ``command``: frames a ground station or a vehicle would really send
  (HEARTBEAT, LOCAL_POSITION_NED, HOME_POSITION, COMMAND_ACK, PARAM_VALUE...;
  COMMAND_LONG arm/disarm/mode/takeoff/land, PARAM_SET, setpoints, SETUP_SIGNING...)
  with extreme values, from random system ids.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator import mavcrc

STX_V1 = mavlink2.PROTOCOL_MARKER_V1
STX_V2 = mavlink2.PROTOCOL_MARKER_V2
SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED
SIGNATURE_LEN = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN
MSG_CLASSES = sorted(mavlink2.mavlink_map.items())
V1_CLASSES = [(i, c) for i, c in MSG_CLASSES if i < 256]
FLOAT32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]

_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "uint8_t_mavlink_version": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
_FLOAT_SPECIALS = (
    math.nan,
    math.inf,
    -math.inf,
    0.0,
    -0.0,
    FLOAT32_MAX,
    -FLOAT32_MAX,
    1e-45,  # the smallest float32 denormal
    1.0,
    -1.0,
    0.5,
    21196.0,  # MAV_CMD_COMPONENT_ARM_DISARM's force magic
    2.0**31,
    -(2.0**31),
    1e30,
)


# ------------------------------------------------------------------ field values
def int_value(rng: random.Random, ftype: str) -> int:
    lo, hi = _INT_RANGES[ftype]
    r = rng.random()
    if r < 0.3:
        return rng.choice((lo, hi, 0, 1, min(hi, 255), max(lo, -1)))
    if r < 0.6:
        return rng.randint(max(lo, -300), min(hi, 300))
    return rng.randint(lo, hi)


def float_value(rng: random.Random, double: bool = False) -> float:
    r = rng.random()
    if r < 0.35:
        return rng.choice(_FLOAT_SPECIALS)
    if r < 0.7:
        return rng.uniform(-1000.0, 1000.0)
    exponent = rng.randint(-45, 308 if double else 38)
    value = rng.choice((-1.0, 1.0)) * rng.random() * 10.0**exponent
    return value if double or abs(value) <= FLOAT32_MAX else math.copysign(FLOAT32_MAX, value)


def char_value(rng: random.Random, length: int) -> bytes:
    r = rng.random()
    n = rng.randint(0, length)
    if r < 0.4:
        return bytes(rng.choice(b"ABCDEFGHIJKLMNOPQRSTUVWXYZ_0123456789") for _ in range(n))
    if r < 0.6:
        return bytes(rng.randint(0x80, 0xFF) for _ in range(n))  # not ASCII, not UTF-8
    return bytes(rng.randint(0, 255) for _ in range(n))


def field_value(rng: random.Random, ftype: str, length: int) -> Any:
    """A random value of a pymavlink field type (``length``: array length, 0 scalar)."""
    if ftype == "char":
        return char_value(rng, length)
    one: Callable[[], Any]
    if ftype in ("float", "double"):

        def one() -> Any:
            return float_value(rng, ftype == "double")
    else:

        def one() -> Any:
            return int_value(rng, ftype)

    return [one() for _ in range(length)] if length else one()


def random_message(rng: random.Random, cls: Any, **fixed: Any) -> Any:
    """An instance of pymavlink message class ``cls``, each field random unless ``fixed``."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        args.append(fixed[name] if name in fixed else field_value(rng, ftype, lengths[name]))
    return cls(*args)


# ------------------------------------------------------------------ framing
class Packer:
    """pymavlink encoders, one per (system, component) it has been asked for."""

    def __init__(self) -> None:
        self._mavs: dict[tuple[int, int], Any] = {}

    def mav(self, sysid: int, compid: int) -> Any:
        key = (sysid, compid)
        found = self._mavs.get(key)
        if found is None:
            found = self._mavs[key] = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        return found

    def pack(
        self,
        msg: Any,
        sysid: int,
        compid: int,
        *,
        v1: bool = False,
        seq: int | None = None,
        key: bytes | None = None,
        timestamp: int = 0,
    ) -> bytes:
        """One frame of ``msg`` from ``sysid``/``compid``; signed with ``key`` (MAVLink 2)
        at signing ``timestamp`` if given."""
        mav = self.mav(sysid, compid)
        if seq is not None:
            mav.seq = seq & 0xFF
        mav.signing.sign_outgoing = key is not None and not v1
        if key is not None:
            mav.signing.secret_key = key
            mav.signing.timestamp = timestamp
        raw: bytes = msg.pack(mav, force_mavlink1=v1)
        mav.seq = (mav.seq + 1) % 256
        return bytes(raw)


def crc_extra(msgid: int) -> int:
    cls = mavlink2.mavlink_map.get(msgid)
    return int(cls.crc_extra) if cls is not None else 0


def _layout(frame: bytes) -> tuple[int, int, int] | None:
    """(header length, payload length, message id) of a frame, None if it is not one."""
    if len(frame) >= 10 and frame[0] == STX_V2:
        return 10, frame[1], frame[7] | frame[8] << 8 | frame[9] << 16
    if len(frame) >= 6 and frame[0] == STX_V1:
        return 6, frame[1], frame[5]
    return None


def with_crc(frame: bytes) -> bytes:
    """``frame`` with its CRC recomputed over its header's length and message id (so a
    mutated length or id is "valid" at the CRC level, and only the parser's other checks
    can refuse it)."""
    layout = _layout(frame)
    if layout is None:
        return frame
    head, plen, msgid = layout
    end = head + plen
    if len(frame) < end:
        return frame
    crc = mavcrc.x25crc(frame[1:end])
    crc.accumulate(bytes((crc_extra(msgid),)))
    return frame[:end] + struct.pack("<H", crc.crc) + frame[end + 2 :]


def reframe(frame: bytes, payload: bytes, incompat: int | None = None) -> bytes:
    """``frame``'s header around a new ``payload`` (length byte set to match), CRC fixed,
    no signature."""
    layout = _layout(frame)
    if layout is None:
        return frame
    head, _, _ = layout
    header = bytearray(frame[:head])
    header[1] = len(payload) & 0xFF
    if incompat is not None and head == 10:
        header[2] = incompat
    return with_crc(bytes(header) + payload + b"\0\0")


def _payload(frame: bytes) -> bytes:
    layout = _layout(frame)
    if layout is None:
        return b""
    head, plen, _ = layout
    return frame[head : head + plen]


# ------------------------------------------------------------------ mutations
def _truncate(rng: random.Random, f: bytes) -> bytes:
    return f[: rng.randint(0, max(0, len(f) - 1))]


def _bitflip(rng: random.Random, f: bytes) -> bytes:
    if not f:
        return f
    b = bytearray(f)
    for _ in range(rng.randint(1, 4)):
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
    return bytes(b)


def _byte(rng: random.Random, f: bytes) -> bytes:
    if not f:
        return f
    b = bytearray(f)
    b[rng.randrange(len(b))] = rng.choice((0, 0xFF, STX_V1, STX_V2, rng.randrange(256)))
    return bytes(b)


def _wrong_crc(rng: random.Random, f: bytes) -> bytes:
    layout = _layout(f)
    if layout is None or len(f) < layout[0] + layout[1] + 2:
        return _bitflip(rng, f)
    end = layout[0] + layout[1]
    bad = (int.from_bytes(f[end : end + 2], "little") ^ rng.randint(1, 0xFFFF)).to_bytes(
        2, "little"
    )
    return f[:end] + bad + f[end + 2 :]


def _wrong_len(rng: random.Random, f: bytes) -> bytes:
    if len(f) < 2:
        return f
    b = bytearray(f)
    b[1] = rng.choice((0, 1, 255, rng.randrange(256), max(0, b[1] - 1), min(255, b[1] + 1)))
    out = bytes(b)
    return with_crc(out) if rng.random() < 0.5 else out


def _extension(rng: random.Random, f: bytes) -> bytes:
    """Payload bytes past the message's known length (a newer dialect's extensions, or a
    lie), the CRC made to match."""
    extra = bytes(rng.randrange(256) for _ in range(rng.randint(1, 40)))
    payload = (_payload(f) + extra)[:255]
    return reframe(f, payload)


def _short_payload(rng: random.Random, f: bytes) -> bytes:
    """A payload cut short with a CRC that matches (MAVLink 2 truncates trailing zeros;
    a cut through non-zero bytes is legal on the wire too)."""
    payload = _payload(f)
    return reframe(f, payload[: rng.randint(0, len(payload))])


def _signed_flag(rng: random.Random, f: bytes) -> bytes:
    """MAVLink 2 incompat flag "signed", CRC fixed, but no signature (or a short one)."""
    if not f or f[0] != STX_V2:
        return f
    out = reframe(f, _payload(f), incompat=SIGNED)
    return out + bytes(rng.randrange(256) for _ in range(rng.randint(0, SIGNATURE_LEN - 1)))


def _garbage_signature(rng: random.Random, f: bytes) -> bytes:
    if not f or f[0] != STX_V2:
        return f
    out = reframe(f, _payload(f), incompat=SIGNED)
    return out + bytes(rng.randrange(256) for _ in range(SIGNATURE_LEN))


def _incompat(rng: random.Random, f: bytes) -> bytes:
    if not f or f[0] != STX_V2:
        return f
    return reframe(f, _payload(f), incompat=rng.randrange(256))


def _other_id(rng: random.Random, f: bytes) -> bytes:
    """Another message id in the header: with the old CRC (a corrupt id) or a fixed one
    (a well-formed frame whose payload is another message's)."""
    layout = _layout(f)
    if layout is None:
        return f
    b = bytearray(f)
    msgid = rng.choice(MSG_CLASSES)[0] if rng.random() < 0.8 else rng.randrange(1 << 24)
    if layout[0] == 10:
        b[7:10] = msgid.to_bytes(3, "little")
    else:
        b[5] = msgid & 0xFF
    return with_crc(bytes(b)) if rng.random() < 0.7 else bytes(b)


def _insert(rng: random.Random, f: bytes) -> bytes:
    i = rng.randint(0, len(f))
    junk = bytes(
        rng.choice((STX_V1, STX_V2, 0, rng.randrange(256))) for _ in range(rng.randint(1, 8))
    )
    return f[:i] + junk + f[i:]


def _delete(rng: random.Random, f: bytes) -> bytes:
    if not f:
        return f
    i = rng.randrange(len(f))
    return f[:i] + f[i + rng.randint(1, 8) :]


MUTATIONS: dict[str, Callable[[random.Random, bytes], bytes]] = {
    "truncate": _truncate,
    "bitflip": _bitflip,
    "byte": _byte,
    "wrong_crc": _wrong_crc,
    "wrong_len": _wrong_len,
    "extension": _extension,
    "short_payload": _short_payload,
    "signed_flag": _signed_flag,
    "garbage_signature": _garbage_signature,
    "incompat": _incompat,
    "other_id": _other_id,
    "insert": _insert,
    "delete": _delete,
}


def mutate(rng: random.Random, frame: bytes) -> bytes:
    for _ in range(rng.randint(1, 3)):
        frame = MUTATIONS[rng.choice(list(MUTATIONS))](rng, frame)
    return frame


# ------------------------------------------------------------------ generators
def sysid(rng: random.Random, usual: tuple[int, ...] = ()) -> int:
    """A system id: one of ``usual`` (the ones the target knows), or anything 0..255."""
    if usual and rng.random() < 0.6:
        return rng.choice(usual)
    return rng.choice((0, 1, 255, rng.randrange(256)))


def compid(rng: random.Random) -> int:
    return rng.choice((1, 1, 1, 0, 190, 191, 100, rng.randrange(256)))


class Generator:
    """Datagrams of every kind for a target whose own system ids are ``ids`` and whose
    peers (the vehicles a controller expects, the GCS a stub hears) are ``peers``."""

    def __init__(self, ids: tuple[int, ...], peers: tuple[int, ...]) -> None:
        self.ids = ids
        self.peers = peers
        self.packer = Packer()

    def noise(self, rng: random.Random) -> bytes:
        n = rng.choice((0, 1, 2, 6, 8, 10, 12, rng.randint(0, 300)))
        return bytes(
            rng.choice((STX_V1, STX_V2)) if rng.random() < 0.1 else rng.randrange(256)
            for _ in range(n)
        )

    def any_frame(self, rng: random.Random) -> bytes:
        v1 = rng.random() < 0.25
        _, cls = rng.choice(V1_CLASSES if v1 else MSG_CLASSES)
        return self._pack(rng, random_message(rng, cls), v1)

    def _pack(self, rng: random.Random, msg: Any, v1: bool = False) -> bytes:
        return self.packer.pack(
            msg, sysid(rng, self.peers), compid(rng), v1=v1, seq=rng.randrange(256)
        )

    def valid(self, rng: random.Random) -> bytes:
        return self.any_frame(rng)

    def mutated(self, rng: random.Random) -> bytes:
        base = self.semantic(rng) if rng.random() < 0.5 else self.any_frame(rng)
        return mutate(rng, base)

    def bundle(self, rng: random.Random) -> bytes:
        parts = []
        for _ in range(rng.randint(2, 6)):
            r = rng.random()
            if r < 0.4:
                parts.append(self.semantic(rng))
            elif r < 0.7:
                parts.append(self.any_frame(rng))
            elif r < 0.9:
                parts.append(mutate(rng, self.any_frame(rng)))
            else:
                parts.append(self.noise(rng)[:20])
        return b"".join(parts)

    def semantic(self, rng: random.Random) -> bytes:
        raise NotImplementedError

    def datagram(self, rng: random.Random, kind: str | None = None) -> tuple[str, bytes]:
        """(kind, datagram); ``kind`` drawn when not given."""
        kind = kind or rng.choices(KINDS, weights=(1, 2, 3, 2, 4))[0]
        return kind, getattr(self, kind)(rng)


KINDS = ("noise", "valid", "mutated", "bundle", "semantic")


# ------------------------------------------------------------------ vehicle → controller
_TELEMETRY = (
    "HEARTBEAT",
    "LOCAL_POSITION_NED",
    "HOME_POSITION",
    "GPS_GLOBAL_ORIGIN",
    "SYS_STATUS",
    "EXTENDED_SYS_STATE",
    "BATTERY_STATUS",
    "STATUSTEXT",
    "TIMESYNC",
    "COMMAND_ACK",
    "PARAM_VALUE",
)
#: parameter names the controller asks for (bring-up) and a few it never asks for
PARAM_NAMES = (b"MPC_XY_VEL_MAX", b"MPC_ACC_HOR_MAX", b"COM_OF_LOSS_T", b"NAV_DLL_ACT", b"NOPE")
COMMANDS = (
    mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
    mavlink2.MAV_CMD_DO_SET_MODE,
    mavlink2.MAV_CMD_NAV_TAKEOFF,
    mavlink2.MAV_CMD_NAV_LAND,
    mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
    mavlink2.MAV_CMD_REQUEST_MESSAGE,
    mavlink2.MAV_CMD_GET_HOME_POSITION,
    mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
)


class VehicleTraffic(Generator):
    """What a controller hears: its vehicles' telemetry and replies, with extremes."""

    def semantic(self, rng: random.Random) -> bytes:
        name = rng.choice(_TELEMETRY)
        cls = mavlink2.mavlink_map[getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")]
        fixed: dict[str, Any] = {}
        if name == "COMMAND_ACK":
            fixed["command"] = rng.choice(COMMANDS) if rng.random() < 0.8 else rng.randrange(65536)
            fixed["target_system"] = rng.choice((0, 255, rng.randrange(256)))
            fixed["target_component"] = rng.choice((0, 190, rng.randrange(256)))
        elif name == "PARAM_VALUE":
            fixed["param_id"] = rng.choice(PARAM_NAMES) if rng.random() < 0.8 else None
            if fixed["param_id"] is None:
                del fixed["param_id"]
        elif name == "HEARTBEAT" and rng.random() < 0.7:
            fixed["type"] = rng.choice((mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_TYPE_GCS))
        elif name in ("HOME_POSITION", "GPS_GLOBAL_ORIGIN") and rng.random() < 0.5:
            fixed["latitude"] = rng.choice((473977420, 900000000, -900000000, 2**31 - 1))
            fixed["longitude"] = rng.choice((85455940, 1800000000, -1800000000, -(2**31)))
        msg = random_message(rng, cls, **fixed)
        sender = rng.choice(self.peers) if rng.random() < 0.8 else sysid(rng)
        comp = 1 if rng.random() < 0.85 else compid(rng)
        return self.packer.pack(msg, sender, comp, seq=rng.randrange(256), v1=rng.random() < 0.1)


# ------------------------------------------------------------------ GCS → vehicle
#: PX4 parameters a vehicle holds (and a stub must serve), so that sets reach real ones
PX4_PARAMS = (
    b"COM_OF_LOSS_T",
    b"COM_OBL_RC_ACT",
    b"COM_FAIL_ACT_T",
    b"COM_DISARM_LAND",
    b"COM_DISARM_PRFLT",
    b"COM_DL_LOSS_T",
    b"COM_RC_LOSS_T",
    b"NAV_DLL_ACT",
    b"MIS_TAKEOFF_ALT",
    b"MPC_XY_VEL_MAX",
    b"MPC_XY_CRUISE",
    b"MPC_Z_VEL_MAX_UP",
    b"MPC_Z_VEL_MAX_DN",
    b"MPC_ACC_HOR_MAX",
    b"MPC_ACC_UP_MAX",
    b"MPC_ACC_DOWN_MAX",
    b"MPC_TKO_SPEED",
    b"MPC_LAND_SPEED",
    b"MPC_LAND_ALT2",
    b"RTL_RETURN_ALT",
    b"RTL_DESCEND_ALT",
    b"RTL_LAND_DELAY",
    b"COM_LOW_BAT_ACT",
    b"BAT_LOW_THR",
    b"BAT_CRIT_THR",
    b"BAT_EMERGEN_THR",
    b"MAV_SYS_ID",
    b"SYS_AUTOSTART",
)
_SETPOINT_MASKS = (0x9C7, 0xDF8, 0x0DFF, 0xFFFF, 0, 0x1000 | 0x0E3F)


class GcsTraffic(Generator):
    """What a vehicle hears: ground stations' heartbeats, commands, parameter requests,
    setpoints, mode changes, sticks and signing setups, from random system ids, with
    extreme values; and sessions of them (:meth:`session`)."""

    def __init__(self, ids: tuple[int, ...], peers: tuple[int, ...]) -> None:
        super().__init__(ids, peers)
        self.keys: list[bytes] = [bytes(32)]  # keys this generator has sent, newest last
        self.installed: dict[int, bytes] = {}  # system id → the key last sent to it
        self.timestamp = 10_000_000  # signing timestamp of the next well-signed frame

    def aim(self, ids: tuple[int, ...]) -> None:
        """Address what follows mostly to ``ids`` (the vehicle the next datagram reaches)."""
        self.ids = ids

    def _target(self, rng: random.Random) -> int:
        return rng.choice(self.ids) if rng.random() < 0.8 else sysid(rng)

    def _command(self, rng: random.Random) -> Any:
        command = rng.choice(COMMANDS) if rng.random() < 0.9 else rng.randrange(65536)
        params = [float_value(rng) if rng.random() < 0.5 else 0.0 for _ in range(7)]
        if command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            params[0] = rng.choice((1.0, 0.0, 0.5, math.nan, params[0]))
            params[1] = rng.choice((0.0, 21196.0, params[1]))
        elif command == mavlink2.MAV_CMD_DO_SET_MODE:
            params[0] = rng.choice((1.0, 0.0, 129.0, params[0]))
            params[1] = rng.choice((1.0, 2.0, 3.0, 4.0, 6.0, 7.0, 9.0, params[1]))
            params[2] = rng.choice((0.0, 2.0, 3.0, 4.0, 5.0, 6.0, 255.0, params[2]))
        target, comp = self._target(rng), rng.choice((1, 0, rng.randrange(256)))
        if rng.random() < 0.3:
            return mavlink2.MAVLink_command_int_message(
                target,
                comp,
                rng.choice((0, 3, 6, rng.randrange(256))),
                command,
                0,
                0,
                *params[:4],
                int_value(rng, "int32_t"),
                int_value(rng, "int32_t"),
                params[6],
            )
        return mavlink2.MAVLink_command_long_message(
            target, comp, command, rng.randrange(256), *params
        )

    def _param(self, rng: random.Random) -> Any:
        name = rng.choice(PX4_PARAMS) if rng.random() < 0.8 else char_value(rng, 16)
        target, comp = self._target(rng), rng.choice((1, 0, rng.randrange(256)))
        r = rng.random()
        if r < 0.2:
            return mavlink2.MAVLink_param_request_list_message(target, comp)
        if r < 0.5:
            index = rng.choice((-1, -1, 0, 1, 2**15 - 1, -(2**15), rng.randint(-5, 100)))
            return mavlink2.MAVLink_param_request_read_message(target, comp, name, index)
        return mavlink2.MAVLink_param_set_message(
            target, comp, name, float_value(rng), rng.choice((6, 9, rng.randrange(256)))
        )

    def _setpoint(self, rng: random.Random) -> Any:
        return random_message(
            rng,
            mavlink2.MAVLink_set_position_target_local_ned_message,
            target_system=self._target(rng),
            target_component=rng.choice((1, 0, rng.randrange(256))),
            coordinate_frame=rng.choice((1, 8, 1, rng.randrange(256))),
            type_mask=rng.choice(_SETPOINT_MASKS) if rng.random() < 0.7 else rng.randrange(65536),
        )

    def _signing(self, rng: random.Random) -> Any:
        key = bytes(32) if rng.random() < 0.5 else bytes(rng.randrange(256) for _ in range(32))
        self.keys.append(key)
        del self.keys[:-4]
        target = self._target(rng)
        self.installed[target] = key
        return mavlink2.MAVLink_setup_signing_message(
            target,
            rng.choice((1, 0)),
            list(key),
            self.timestamp if rng.random() < 0.7 else int_value(rng, "uint64_t"),
        )

    def semantic(self, rng: random.Random) -> bytes:
        r = rng.random()
        if r < 0.15:
            msg = mavlink2.MAVLink_heartbeat_message(
                rng.choice((mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_GCS, rng.randrange(256))),
                rng.randrange(256),
                0,
                0,
                0,
                3,
            )
        elif r < 0.45:
            msg = self._command(rng)
        elif r < 0.6:
            msg = self._param(rng)
        elif r < 0.845:
            msg = self._setpoint(rng)
        elif r < 0.85:
            msg = self._signing(rng)
        else:
            name = rng.choice(("SET_MODE", "MANUAL_CONTROL", "TIMESYNC"))
            cls = mavlink2.mavlink_map[getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")]
            msg = random_message(rng, cls)
        sender = rng.choice(self.peers) if rng.random() < 0.7 else sysid(rng)
        key, timestamp = None, 0
        mine = self.installed.get(self.ids[0]) if self.ids else None
        if mine is not None and any(mine) and rng.random() < 0.9:
            # signing is on there: mostly the right key, and a fresh timestamp
            key = mine if rng.random() < 0.9 else rng.choice(self.keys)
        elif rng.random() < 0.1:
            key = rng.choice(self.keys)
        if key is not None:
            self.timestamp += rng.randint(1, 5000)
            timestamp = self.timestamp
            if rng.random() < 0.1:  # a replay, a timestamp far ahead, or the edges
                timestamp = rng.choice((0, 1, 2**48 - 1, self.timestamp - 1, rng.randrange(2**48)))
        return self.packer.pack(
            msg,
            sender,
            rng.choice((190, 190, 0, 1, rng.randrange(256))),
            seq=rng.randrange(256),
            v1=key is None and rng.random() < 0.1 and msg.id < 256,
            key=key,
            timestamp=timestamp,
        )

    def session(self, rng: random.Random, length: int) -> list[bytes]:
        """A ground station's session: heartbeat, then ``length`` commands and
        setpoints of the kinds above, some mutated."""
        gcs = mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_GCS, 8, 0, 0, 0, 3)
        out = [self.packer.pack(gcs, rng.choice(self.peers), 190)]
        for _ in range(length):
            frame = self.semantic(rng)
            out.append(mutate(rng, frame) if rng.random() < 0.1 else frame)
        return out
