"""MAVLink 2 signing on the ground station's side: the key file, what the links fold in
and what they send, on real loopback sockets (the stub's side: tests/stub/test_signing.py)."""

from __future__ import annotations

import asyncio
import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl_stub import Stub, StubConfig
from swarm_ctl.clock import VehicleClock
from swarm_ctl.flight import bringup
from swarm_ctl.mavlink import gcs, signing
from swarm_ctl.mavlink.links import parse_link
from swarm_ctl.mavlink.signing import KeyFileError, SigningKey, read_key_file, wall_timestamp
from swarm_ctl.mavlink.swarm import REPORT_PERIOD, Swarm
from tests.mavlink.conftest import HOME, ScriptedPeer, free_udp_port, open_peer, pack, px4_heartbeat

SECRET = hashlib.sha256(b"swarm-ctl test key").digest()
ARMED = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED


def key_file(tmp_path: Path, content: bytes, mode: int = 0o600) -> Path:
    path = tmp_path / "signing.key"
    path.write_bytes(content)
    path.chmod(mode)
    return path


@pytest.fixture
def key(tmp_path: Path) -> SigningKey:
    return read_key_file(key_file(tmp_path, SECRET.hex().encode() + b"\n"))


async def until(cond: Callable[[], bool], timeout: float = 10.0) -> None:
    async with asyncio.timeout(timeout):
        while not cond():
            await asyncio.sleep(0.005)


def signs(peer: ScriptedPeer, secret: bytes | None, timestamp: int | None = None) -> None:
    """The peer's frames from now on: signed with ``secret`` (None: unsigned)."""
    s = peer.mav.signing
    s.secret_key = secret
    s.sign_outgoing = secret is not None
    s.timestamp = wall_timestamp() if timestamp is None else timestamp


def heartbeat(armed: bool) -> Any:
    hb = px4_heartbeat()
    hb.base_mode = ARMED if armed else mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    return hb


# -- the key file ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("content", "stamp"),
    [
        (SECRET.hex().encode() + b"\n", 0),
        (b"  " + SECRET.hex().upper().encode(), 0),
        (SECRET, 0),
        (SECRET + (987654321).to_bytes(8, "little"), 987654321),
    ],
    ids=["hex", "hex-upper-padded", "raw", "px4-key-file"],
)
def test_key_file_formats(tmp_path: Path, content: bytes, stamp: int) -> None:
    got = read_key_file(key_file(tmp_path, content))
    assert got.secret == SECRET and got.timestamp == stamp


@pytest.mark.parametrize(
    ("content", "mode", "why"),
    [
        (SECRET.hex().encode(), 0o644, "permissions 0644 are too open"),
        (SECRET.hex().encode(), 0o604, "permissions 0604 are too open"),
        (SECRET.hex().encode(), 0o640, "permissions 0640 are too open"),
        (bytes(32), 0o600, "all zeros"),
        (SECRET[:20], 0o600, "not a signing key (20 bytes)"),
        (b"g" * 64, 0o600, "not a signing key (64 bytes)"),
    ],
)
def test_unusable_key_files_say_why_in_one_line(
    tmp_path: Path, content: bytes, mode: int, why: str
) -> None:
    path = key_file(tmp_path, content, mode)
    with pytest.raises(KeyFileError) as exc:
        read_key_file(path)
    text = str(exc.value)
    assert text.startswith(f"{path}: ") and why in text and "\n" not in text
    assert SECRET.hex() not in text.lower()
    with pytest.raises(KeyFileError, match="no such file"):
        read_key_file(tmp_path / "missing")
    with pytest.raises(KeyFileError, match="not a regular file"):
        read_key_file(tmp_path)


def test_a_key_prints_as_its_path_only(key: SigningKey) -> None:
    for text in (repr(key), str(key), f"{key}", f"{key!r}", repr([key])):
        assert str(key.path) in text
        assert SECRET.hex() not in text and repr(SECRET) not in text


# -- what a signed link folds in ------------------------------------------------------


async def signed_swarm(key: SigningKey, clock: VehicleClock | None = None) -> tuple[Swarm, int]:
    port = free_udp_port()
    link = parse_link(f"udpin://127.0.0.1:{port}")
    swarm = Swarm([1], [1], [link], HOME, clock or VehicleClock(), 20.0, key=key)
    await swarm.open()
    return swarm, port


async def test_a_signed_link_folds_in_only_what_is_signed_with_its_key(key: SigningKey) -> None:
    """The vehicle's signed HEARTBEAT (armed) is folded in; from the same address, an
    unsigned one (disarmed), one signed with another key, and a replay of a signed
    position are refused, counted per kind, and leave no trace in the fleet state or
    the tap (the flight log)."""
    port = free_udp_port()
    link = parse_link(f"udpin://127.0.0.1:{port}")
    tapped: list[bytes] = []
    swarm = Swarm([1], [1], [link], HOME, VehicleClock(), 20.0, tapped.append, key=key)
    await swarm.open()
    vehicle = await open_peer()
    assert vehicle.transport is not None
    try:
        to = ("127.0.0.1", port)
        signs(vehicle, SECRET)
        vehicle.send(heartbeat(armed=True), to)
        await until(lambda: bool(swarm.fleet.armed[0]))
        signs(vehicle, None)
        vehicle.send(heartbeat(armed=False), to)
        signs(vehicle, hashlib.sha256(b"not the key").digest())
        vehicle.send(heartbeat(armed=False), to)
        signs(vehicle, SECRET)
        position = mavlink2.MAVLink_local_position_ned_message(1, 3.0, 4.0, -5.0, 0, 0, 0)
        raw = pack(vehicle.mav, position)
        vehicle.transport.sendto(raw, to)
        await until(lambda: swarm.fleet.local[0, 0] == 3.0)
        vehicle.transport.sendto(raw, to)  # the same frame again: a replay
        rejected = swarm.endpoints[0].rejected
        await until(lambda: 1 in rejected and rejected[1].messages == 3)
        assert rejected[1].unsigned == 1 and rejected[1].bad_signature == 2
        assert rejected[1].address == vehicle.transport.get_extra_info("sockname")[:2]
        assert bool(swarm.fleet.armed[0])  # neither disarmed heartbeat was believed
        assert swarm.fleet.received[0] == 2
        senders = [signing.sender_of(r) for r in tapped]
        assert [s for s in senders if s is not None and s[0] == 1] == [(1, 1, True)] * 2
    finally:
        await swarm.close()
        vehicle.transport.close()


async def test_a_forged_frame_cannot_make_the_vehicle_look_replayed(key: SigningKey) -> None:
    """A frame claiming the vehicle, wrongly signed, with the largest timestamp there is:
    refused, and the vehicle's own frames after it still count (pymavlink alone would
    have recorded that timestamp for the vehicle's stream before checking the
    signature, and refused every genuine frame after it as a replay)."""
    swarm, port = await signed_swarm(key)
    vehicle = await open_peer()
    assert vehicle.transport is not None
    forger = mavlink2.MAVLink(None, srcSystem=1, srcComponent=mavlink2.MAV_COMP_ID_AUTOPILOT1)
    forger.signing.secret_key = os.urandom(32)
    forger.signing.sign_outgoing = True
    forger.signing.timestamp = (1 << 48) - 2
    try:
        to = ("127.0.0.1", port)
        signs(vehicle, SECRET)
        vehicle.send(heartbeat(armed=False), to)
        await until(lambda: swarm.fleet.received[0] == 1)
        forged = mavlink2.MAVLink_local_position_ned_message(1, 500.0, 0.0, -5.0, 0, 0, 0)
        vehicle.transport.sendto(pack(forger, forged), to)
        rejected = swarm.endpoints[0].rejected
        await until(lambda: 1 in rejected)
        vehicle.send(mavlink2.MAVLink_local_position_ned_message(2, 1.0, 2.0, -5.0, 0, 0, 0), to)
        await until(lambda: swarm.fleet.local[0, 0] == 1.0)
        assert rejected[1].bad_signature == 1 and swarm.fleet.received[0] == 2
    finally:
        await swarm.close()
        vehicle.transport.close()


async def test_what_a_signed_link_sends_is_signed_on_the_wall_clock(key: SigningKey) -> None:
    """The GCS heartbeat and TIMESYNC reach the vehicle signed with the key, their
    timestamps strictly increasing and never behind the wall clock."""
    start = wall_timestamp()
    swarm, port = await signed_swarm(key)
    vehicle = await open_peer()
    assert vehicle.transport is not None
    signs(vehicle, SECRET)
    try:
        vehicle.send(heartbeat(armed=False), ("127.0.0.1", port))
        got = [await vehicle.next("HEARTBEAT"), await vehicle.next("TIMESYNC")]
        got.append(await vehicle.next("HEARTBEAT"))
        stamps = [int.from_bytes(bytes(m.get_msgbuf()[-12:-6]), "little") for m in got]
        assert all(m._signed and m.get_srcSystem() == gcs.GCS_SYSTEM_ID for m in got)
        assert (
            start <= stamps[0] and stamps == sorted(set(stamps)) and stamps[-1] <= wall_timestamp()
        )
        # the vehicle's parser, holding the key, refused nothing: every frame was signed
        assert vehicle.mav.signing.badsig_count == 0 and vehicle.mav.signing.reject_count == 0
    finally:
        await swarm.close()
        vehicle.transport.close()


async def test_a_restarted_controller_signs_above_every_timestamp_it_used(key: SigningKey) -> None:
    """A burst counts the timestamp up faster than the clock; the next controller starts
    on the wall clock, which by then is past the burst: its first timestamp is above the
    last one the first controller used (the vehicle would refuse it as a replay else)."""
    first = signing.framer(key, 0)
    last = 0
    for _ in range(2000):
        signing.keep_up_with_the_clock(first)
        last = int.from_bytes(bytes(gcs.heartbeat().pack(first)[-12:-6]), "little")
    await until(lambda: wall_timestamp() > last, timeout=5.0)
    second = signing.framer(key, 0)
    signing.keep_up_with_the_clock(second)
    assert int.from_bytes(bytes(gcs.heartbeat().pack(second)[-12:-6]), "little") > last


async def test_refusals_are_reported_once_then_once_a_period(key: SigningKey) -> None:
    """``unsigned_rejected``: once when the first refused frame comes, then at most once
    every REPORT_PERIOD vehicle seconds while more come, with the counts so far."""
    clock = VehicleClock(100.0)  # REPORT_PERIOD passes in a tenth of a wall second
    swarm, port = await signed_swarm(key, clock)
    intruder = await open_peer()
    assert intruder.transport is not None
    try:
        to = ("127.0.0.1", port)
        intruder.send(heartbeat(armed=False), to)  # unsigned
        await until(lambda: 1 in swarm.endpoints[0].rejected)
        (kind, fields), *rest = swarm.security_reports()
        assert kind == "unsigned_rejected" and not rest
        assert fields == {
            "vehicle": 1,
            "link": f"udpin://127.0.0.1:{port}",
            "system_id": 1,
            "unsigned": 1,
            "bad_signature": 0,
            "address": f"127.0.0.1:{intruder.transport.get_extra_info('sockname')[1]}",
            "first": True,
        }
        for _ in range(5):
            intruder.send(heartbeat(armed=False), to)
        await until(lambda: swarm.endpoints[0].rejected[1].messages == 6)
        assert swarm.security_reports() == []  # too soon
        since = clock.now()
        await until(lambda: clock.now() - since >= REPORT_PERIOD)
        ((kind, fields),) = swarm.security_reports()
        assert kind == "unsigned_rejected" and fields["unsigned"] == 6 and not fields["first"]
        assert swarm.security_reports() == []  # nothing new since
        assert not swarm.fleet.heard_system_id[0]  # and nothing of it folded in
    finally:
        await swarm.close()
        intruder.transport.close()


async def test_a_signed_shared_link_serves_every_vehicle() -> None:
    """Three stub vehicles started with the key on one port, the swarm with the same
    key: every vehicle connects, answers its requests and is placed where the stub says
    it is."""
    port = free_udp_port()
    ids = [1, 2, 3]
    config = StubConfig(
        vehicles=3,
        shared_port=port,
        speed=2.0,
        signing_key=SECRET,
        signing_timestamp=wall_timestamp(),
    )
    key = SigningKey(Path("(test)"), SECRET)
    async with Stub(config) as stub:
        links = [parse_link(f"udpin://127.0.0.1:{port}")] * 3
        swarm = Swarm(ids, ids, links, HOME, VehicleClock(2.0), 20.0, key=key)
        await swarm.open()
        try:
            await asyncio.gather(*(bringup.connect(swarm, i, 10.0) for i in range(3)))
            await asyncio.gather(*(bringup.request_state(swarm, i) for i in range(3)))
            assert await bringup.until(swarm, lambda: bool(swarm.fleet.located.all()), 10.0)
            truth = [v["position"][:2] for v in stub.truth()["vehicles"]]
            assert np.allclose(swarm.fleet.pos, truth, atol=0.01)
            assert swarm.endpoints[0].rejected == {} and swarm.security_reports() == []
            report = stub.truth()
            assert all(v["signing"] and v["refused_from"] == {} for v in report["vehicles"])
        finally:
            await swarm.close()
