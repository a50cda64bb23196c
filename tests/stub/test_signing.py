"""MAVLink 2 signing: SETUP_SIGNING, signed-only commands, replay protection."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_stub import Stub, StubConfig
from sitl_stub.cli import _parser, config_from_args
from sitl_stub.signing import Signing, wall_timestamp
from tests.stub.conftest import ACCEPTED, ARM, TEMP_REJECTED, Gcs, open_gcs

KEY = hashlib.sha256(b"swarm").digest()
T0 = 300_000_000_000  # 10 µs units since 2015-01-01 (about 2024)


def sign_gcs(gcs: Gcs, timestamp: int = T0 + 1000) -> None:
    gcs.mav.signing.secret_key = KEY
    gcs.mav.signing.link_id = 1
    gcs.mav.signing.timestamp = timestamp
    gcs.mav.signing.sign_outgoing = True


async def install_key(stub: Stub, gcs: Gcs) -> None:
    gcs.send(mavlink.MAVLink_setup_signing_message(1, 1, list(KEY), T0))
    await gcs.wait_type("HEARTBEAT", since=gcs.mark())
    assert stub.encoder.signing[0] is not None


async def test_signed_commands_only_after_setup(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    stub, gcs = stub_and_gcs
    assert (await gcs.command(31000)).result == 3  # unsigned accepted before a key
    await install_key(stub, gcs)
    with pytest.raises(AssertionError):
        await gcs.command(31000, timeout=1.0)  # unsigned: dropped, no ACK
    sign_gcs(gcs)
    since = len(gcs.datagrams)
    ack = await gcs.command(31000)
    assert ack.result == 3
    # The vehicle signs what it sends: pymavlink with the key verifies it.
    verifier = mavlink.MAVLink(None)
    verifier.signing.secret_key = KEY
    msgs = [m for d in gcs.datagrams[since:] for m in (verifier.parse_buffer(d) or [])]
    assert msgs and all(m._signed for m in msgs)
    assert stub.truth()["datagrams"]["rejected_unsigned_or_bad_signature"] >= 1


async def test_replay_and_wrong_key_rejected(stub_and_gcs: tuple[Stub, Gcs]) -> None:
    stub, gcs = stub_and_gcs
    await install_key(stub, gcs)
    sign_gcs(gcs)
    cmd = mavlink.MAVLink_command_long_message(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0)
    raw = cmd.pack(gcs.mav)
    since = gcs.mark()
    gcs.send_raw(raw)
    await gcs.wait_type("COMMAND_ACK", since=since)
    since = gcs.mark()
    gcs.send_raw(raw)  # replayed: same timestamp
    with pytest.raises(AssertionError):
        await gcs.wait_type("COMMAND_ACK", since=since, timeout=1.0)
    gcs.mav.signing.secret_key = hashlib.sha256(b"other").digest()
    with pytest.raises(AssertionError):
        await gcs.command(31000, timeout=1.0)


async def test_heartbeats_unsigned_and_key_locked_while_armed(
    stub_and_gcs: tuple[Stub, Gcs],
) -> None:
    stub, gcs = stub_and_gcs
    await install_key(stub, gcs)
    sign_gcs(gcs)
    gcs.mav.signing.sign_outgoing = False
    gcs.heartbeat()  # HEARTBEAT may stay unsigned
    gcs.mav.signing.sign_outgoing = True
    assert (await gcs.command(ARM, 1)).result == ACCEPTED
    since = gcs.mark()
    gcs.send(mavlink.MAVLink_setup_signing_message(1, 1, [0] * 32, 0))
    text = await gcs.wait_type("STATUSTEXT", since=since)
    assert "armed" in text.text
    assert stub.encoder.signing[0] is not None
    assert (await gcs.command(ARM, 0)).result == ACCEPTED
    gcs.send(mavlink.MAVLink_setup_signing_message(1, 1, [0] * 32, 0))  # all zero: off
    gcs.mav.signing.sign_outgoing = False
    assert (await gcs.command(ARM, 1)).result in (ACCEPTED, TEMP_REJECTED)
    assert stub.encoder.signing[0] is None


def test_new_stream_too_old_is_rejected() -> None:
    s = Signing(KEY, T0, 0.0)
    s.timestamp(100.0)  # our clock: 100 s after T0
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    mav.signing.secret_key = KEY
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = T0  # 100 s behind: more than the 60 s window
    old = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav)
    assert not s.check(bytes(old), 255, 190)
    mav.signing.timestamp = T0 + 9_000_000
    fresh = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav)
    assert s.check(bytes(fresh), 255, 190)


# -- a key from the start: sitl-stub --signing-key-file, PX4 booting with its key file --


def signed_with(gcs: Gcs, key: bytes, timestamp: int) -> None:
    gcs.mav.signing.secret_key = key
    gcs.mav.signing.link_id = 2
    gcs.mav.signing.timestamp = timestamp
    gcs.mav.signing.sign_outgoing = True


async def test_a_stub_started_with_a_key_signs_and_obeys_only_signed(base_port: int) -> None:
    """Signed from its first datagram; an unsigned command, one signed with another key
    and a replayed one are refused (no ACK, counted by sender in the report), the
    unsigned HEARTBEAT PX4 lets through is taken, and a signed command with a wall-clock
    timestamp is obeyed."""
    start = wall_timestamp()
    config = StubConfig(
        vehicles=1, base_port=base_port, speed=4.0, signing_key=KEY, signing_timestamp=start
    )
    async with Stub(config) as stub:
        gcs = await open_gcs(base_port)
        try:
            verifier = mavlink.MAVLink(None)
            verifier.signing.secret_key = KEY
            first = [m for d in gcs.datagrams[:3] for m in (verifier.parse_buffer(d) or [])]
            assert first and all(m._signed for m in first)
            stamp = int.from_bytes(bytes(first[0].get_msgbuf()[-12:-6]), "little")
            assert start <= stamp < start + 100_000 * 60  # the wall clock's, not 2015's
            gcs.heartbeat()  # unsigned: PX4's allowlist
            with pytest.raises(AssertionError):
                await gcs.command(ARM, 1, timeout=1.0)
            signed_with(gcs, hashlib.sha256(b"other").digest(), wall_timestamp())
            with pytest.raises(AssertionError):
                await gcs.command(ARM, 1, timeout=1.0)
            signed_with(gcs, KEY, wall_timestamp())
            raw = mavlink.MAVLink_command_long_message(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0).pack(
                gcs.mav
            )
            since = gcs.mark()
            gcs.send_raw(raw)
            await gcs.wait_type("COMMAND_ACK", since=since)
            since = gcs.mark()
            gcs.send_raw(raw)  # a replay
            with pytest.raises(AssertionError):
                await gcs.wait_type("COMMAND_ACK", since=since, timeout=1.0)
            truth = stub.truth()
            vehicle = truth["vehicles"][0]
            assert vehicle["signing"] is True
            assert vehicle["refused_from"] == {"255/190": 3}
            assert vehicle["handled_from"] == {"255/190": {"HEARTBEAT": 1, "COMMAND_LONG": 1}}
            assert not vehicle["armed"]
        finally:
            gcs.close()


def _key_file(tmp_path: Path, content: bytes, mode: int = 0o600) -> Path:
    path = tmp_path / "key"
    path.write_bytes(content)
    path.chmod(mode)
    return path


@pytest.mark.parametrize(
    "content",
    [KEY.hex().encode() + b"\n", KEY, KEY + (123).to_bytes(8, "little")],
    ids=["hex", "raw", "px4"],
)
def test_key_file_formats(tmp_path: Path, content: bytes) -> None:
    """64 hex digits, 32 raw bytes, or PX4's key file (key, then its stored timestamp);
    the signing clock starts at the wall clock (PX4's stored stamp is older)."""
    path = _key_file(tmp_path, content)
    before = wall_timestamp()
    config = config_from_args(
        _parser().parse_args(["--vehicles", "1", "--signing-key-file", str(path)])
    )
    assert config.signing_key == KEY
    assert before <= config.signing_timestamp <= wall_timestamp()


@pytest.mark.parametrize(
    ("content", "mode", "why"),
    [
        (KEY.hex().encode(), 0o644, "permissions 0644 are too open"),
        (KEY.hex().encode(), 0o620, "permissions 0620 are too open"),
        (b"0" * 64, 0o600, "not a signing key"),
        (KEY[:31], 0o600, "not a signing key"),
        (b"zz" * 32, 0o600, "not a signing key"),
    ],
)
def test_unusable_key_files_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes, mode: int, why: str
) -> None:
    path = _key_file(tmp_path, content, mode)
    with pytest.raises(SystemExit) as exc:
        config_from_args(_parser().parse_args(["--vehicles", "1", "--signing-key-file", str(path)]))
    message = str(exc.value.code)
    assert message.startswith(f"sitl-stub: --signing-key-file: {path}: ") and why in message
    assert KEY.hex() not in message and "\n" not in message


async def test_only_a_blank_key_and_zero_timestamp_turn_signing_off(
    stub_and_gcs: tuple[Stub, Gcs],
) -> None:
    """PX4's ``new_key_blank``: an all-zero key with a non-zero timestamp is a key."""
    stub, gcs = stub_and_gcs
    await install_key(stub, gcs)
    sign_gcs(gcs)
    since = gcs.mark()
    gcs.send(mavlink.MAVLink_setup_signing_message(1, 1, [0] * 32, T0 + 5000))
    await gcs.wait_type("HEARTBEAT", since=since)
    assert stub.encoder.signing[0] is not None  # now the key is 32 zero bytes
    gcs.mav.signing.secret_key = bytes(32)
    since = gcs.mark()
    gcs.send(mavlink.MAVLink_setup_signing_message(1, 1, [0] * 32, 0))
    await gcs.wait_type("HEARTBEAT", since=since)
    assert stub.encoder.signing[0] is None
