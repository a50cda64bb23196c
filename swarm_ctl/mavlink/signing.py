"""MAVLink 2 message signing: the key file, and pymavlink's framer set up to sign and verify.

With a key every link signs everything it sends and folds in only messages correctly
signed with that key and not replayed: pymavlink's :class:`MAVLinkSigning` does the
SHA-256 signature and the per-stream timestamps (``docs/security.md``). Nothing goes
through unsigned, not even a HEARTBEAT: PX4 signs everything it sends once it has a key
(``MAVLINK_SIGNING_FLAG_SIGN_OUTGOING``, ``src/modules/mavlink/mavlink_sign_control.cpp``),
so an unsigned message claiming a vehicle's system id is someone else's.

Two fixes over pymavlink's defaults, both what the MAVLink C library does:

- The signature is checked *before* the timestamp is recorded. pymavlink records a
  frame's timestamp for its stream first, so one forged frame with a wrong signature
  and a timestamp far in the future would make every genuine frame of that vehicle
  look like a replay.
- The timestamp we sign with never falls behind the wall clock (10 µs units since
  2015-01-01, as the MAVLink specification asks of a system with a clock), so a
  restarted controller continues above every timestamp it used before.

The key never leaves this module in a printable form: :class:`SigningKey` prints as its
file's path only.
"""

from __future__ import annotations

import hashlib
import os
import stat
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.mavlink.gcs import GCS_COMPONENT_ID, GCS_SYSTEM_ID

KEY_LEN = 32  # SETUP_SIGNING.secret_key, MAVLINK_SECRET_KEY_LENGTH
#: PX4's own key file (``/mavlink/mavlink-signing-key.bin`` on its SD card): the key,
#: then the signing timestamp as a little-endian uint64.
PX4_KEY_FILE_LEN = KEY_LEN + 8
#: 1 January 2015 00:00 UTC, the MAVLink signing epoch, in Unix seconds.
SIGNING_EPOCH = 1_420_070_400
TIMESTAMP_UNITS = 100_000  # per second: 10 µs
#: What pymavlink's parser says of a frame its signing check refused.
REJECTED_REASON = "Invalid signature"
_SIGNATURE = 6  # bytes of SHA-256 at the end of a signed frame
_TOO_OPEN = stat.S_IRWXG | stat.S_IRWXO


class KeyFileError(ValueError):
    """A signing key file that cannot be used (the message names the file, never the key)."""


@dataclass(frozen=True)
class SigningKey:
    """A MAVLink 2 signing key and the file it came from; prints as the path only."""

    path: Path
    secret: bytes = field(repr=False)
    timestamp: int = 0  # the timestamp a PX4 key file stores (0 for the other formats)

    def __repr__(self) -> str:
        return f"SigningKey({str(self.path)!r})"

    __str__ = __repr__


def read_key_file(path: str | Path) -> SigningKey:
    """The key in ``path``; :class:`KeyFileError` with one line saying what is wrong.

    The file holds 32 raw bytes, or PX4's 40-byte key file (key, then a uint64
    timestamp), or 64 hexadecimal digits (surrounding whitespace ignored). It must be a
    regular file that neither its group nor others may read or write (``chmod 600``),
    and the key must not be all zeros (which MAVLink reads as "signing off").
    """
    path = Path(path)
    try:
        info = os.stat(path)
        if not stat.S_ISREG(info.st_mode):
            raise KeyFileError(f"{path}: not a regular file")
        if info.st_mode & _TOO_OPEN:
            raise KeyFileError(
                f"{path}: permissions {stat.S_IMODE(info.st_mode):04o} are too open, the "
                f"signing key must be private to its owner (chmod 600 {path})"
            )
        data = path.read_bytes()
    except FileNotFoundError:
        raise KeyFileError(f"{path}: no such file") from None
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot read: {exc.strerror}") from None
    secret, timestamp = _parse(path, data)
    if not any(secret):
        raise KeyFileError(f"{path}: the key is all zeros, which MAVLink reads as signing off")
    return SigningKey(path, secret, timestamp)


def _parse(path: Path, data: bytes) -> tuple[bytes, int]:
    if len(data) == KEY_LEN:
        return data, 0
    if len(data) == PX4_KEY_FILE_LEN:
        return data[:KEY_LEN], int.from_bytes(data[KEY_LEN:], "little")
    text = data.strip()
    if len(text) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(text.decode("ascii")), 0
        except (UnicodeDecodeError, ValueError):
            pass
    raise KeyFileError(
        f"{path}: not a signing key ({len(data)} bytes): the file must hold 64 hexadecimal "
        f"digits, 32 raw bytes, or PX4's 40-byte key file"
    )


def wall_timestamp(now: float | None = None) -> int:
    """The signing timestamp of wall time ``now`` (default: the clock), 10 µs units since
    2015-01-01 UTC."""
    return int(((time.time() if now is None else now) - SIGNING_EPOCH) * TIMESTAMP_UNITS)


class SigningFramer(mavlink2.MAVLink):
    """pymavlink's framer that checks a frame's signature before it records the frame's
    timestamp (the C library's order; see the module docstring)."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        key = self.signing.secret_key
        assert key is not None
        if hashlib.sha256(key + msgbuf[:-_SIGNATURE]).digest()[:_SIGNATURE] != msgbuf[-_SIGNATURE:]:
            return False
        return bool(super().check_signature(msgbuf, srcSystem, srcComponent))


def framer(key: SigningKey | None, link_id: int = 0) -> mavlink2.MAVLink:
    """The ground station's framer for one link: plain, or signing with ``key`` (every
    outgoing frame signed, unsigned and wrongly signed incoming frames refused)."""
    if key is None:
        mav = mavlink2.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
    else:
        mav = SigningFramer(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
        mav.signing.secret_key = key.secret
        mav.signing.link_id = link_id & 0xFF
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = max(wall_timestamp(), key.timestamp)
        mav.signing.allow_unsigned_callback = None  # nothing unsigned is folded in
    mav.robust_parsing = True
    return mav


def keep_up_with_the_clock(mav: mavlink2.MAVLink) -> None:
    """Before signing: never sign with a timestamp behind the wall clock (pymavlink only
    counts one up per frame, far slower than time goes)."""
    mav.signing.timestamp = max(mav.signing.timestamp, wall_timestamp())


def sender_of(frame: bytes | bytearray) -> tuple[int, int, bool] | None:
    """(system id, component id, signed) from a frame's header, None if too short."""
    if len(frame) >= 10 and frame[0] == mavlink2.PROTOCOL_MARKER_V2:
        return frame[5], frame[6], bool(frame[2] & mavlink2.MAVLINK_IFLAG_SIGNED)
    if len(frame) >= 6 and frame[0] == mavlink2.PROTOCOL_MARKER_V1:
        return frame[3], frame[4], False
    return None
