"""``watch --signing-key-file`` against the bundled stub started with the same key file
(as ``fly`` starts it): every vehicle heard and placed, the watch's heartbeat accepted
as signed, and a forger on a vehicle's port refused and reported."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import pytest

from swarm_ctl.flight.embedded_stub import EmbeddedStub, StubOptions
from swarm_ctl.flight.watch import watch_links
from swarm_ctl.mavlink import signing
from swarm_ctl.mavlink.gcs import GCS_SYSTEM_ID
from swarm_ctl.mavlink.signing import read_key_file
from swarm_ctl.record.flight_log import TLOG
from swarm_ctl.record.tlog import read_tlog
from tests.flight.conftest import line_formation, until, watching
from tests.mavlink.conftest import open_peer, px4_heartbeat
from tests.ports import free_base_port

SPEED = 5.0
N = 3


@pytest.mark.slow
async def test_watch_with_the_key_hears_the_signed_stub_and_refuses_a_forger(
    tmp_path: Path,
) -> None:
    key_path = tmp_path / "swarm.key"
    key_path.write_text(hashlib.sha256(b"watch").hexdigest() + "\n")
    key_path.chmod(0o600)
    key = read_key_file(key_path)
    mission = line_formation(N)
    base = free_base_port(N)
    options = StubOptions(
        speed=SPEED, base_port=base, signing_key_file=key_path, extra_args=["--no-gcs-link"]
    )
    async with EmbeddedStub(mission, tmp_path / "stub", options) as process:
        assert process.ready_line.endswith(", signing")
        links = watch_links(mission, base_port=base)
        log_dir = tmp_path / "watch"
        async with watching(
            mission, links, clock_speed=SPEED, signing_key=key, log_dir=log_dir
        ) as run:

            def placed() -> bool:
                views = run.viewer.snapshots[-1].vehicles if run.viewer.snapshots else ()
                return len(views) == N and all(math.isfinite(v.x) for v in views)

            await until(placed, what="every vehicle placed")
            # past the first vehicle second: the first heartbeat (sent before any
            # vehicle was heard) went nowhere, the next one reached them
            await until(lambda: run.viewer.last().t > 2.0, what="two heartbeat periods")
            forger = await open_peer(system_id=2)
            forger.send(px4_heartbeat(), ("127.0.0.1", base + 1))  # unsigned, as vehicle 2
            await until(lambda: run.viewer.has("unsigned_rejected", 2), what="the refusal")
            outcome = await run.stop()
            assert forger.transport is not None
            forger.transport.close()
        assert outcome.heard == mission.vehicle_ids()
        (refusal,) = run.viewer.of("unsigned_rejected")
        assert refusal["system_id"] == 2 and refusal["unsigned"] == 1 and refusal["first"]
        tlog = read_tlog(log_dir / TLOG)
        senders = {
            signing.sender_of(tlog.data[start : start + size])
            for start, size in zip(tlog.start.tolist(), tlog.size.tolist(), strict=True)
        }
        assert {s[0] for s in senders if s} == {1, 2, 3, GCS_SYSTEM_ID}  # in and out
        assert all(s is not None and s[2] for s in senders)  # every one signed
        await process.stop()
    report = process.report()
    assert report is not None
    for v in report["vehicles"]:
        assert v["signing"] and v["refused_from"] == {}
        assert v["handled_from"]["255/190"]["HEARTBEAT"] >= 1  # watch's heartbeat
