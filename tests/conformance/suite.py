"""Running the checks on a target, and comparing two targets' observations row by row."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from tests.conformance.checks import (
    CHECKS,
    READY_TIMEOUT,
    Check,
    Observations,
    render,
    rest,
    same,
    wait_ready,
)
from tests.conformance.client import open_client
from tests.conformance.differences import EXPLAINED
from tests.conformance.targets import Px4Target, StubTarget, Target

REST_TIMEOUT = 90.0  # s to land, disarm and settle between checks


@dataclass
class TargetRun:
    """What one target showed: each check's observations, or the error that ended it."""

    name: str
    observations: dict[str, Observations] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    realtime_factor: float = float("nan")  # the vehicle's clock against the wall's


async def run_target(target: Target, checks: Sequence[Check] = CHECKS) -> TargetRun:
    """Start the target, wait until it is healthy, run ``checks`` in order, stop it."""
    run = TargetRun(target.name)
    client = await open_client(target.reserve())
    try:
        await target.start()
        await asyncio.wait_for(wait_ready(client), READY_TIMEOUT)
        for check in checks:
            if not check.before_gcs:
                client.start_heartbeats()  # a ground station, as every check but the first
            t0 = time.monotonic()
            try:
                run.observations[check.name] = await asyncio.wait_for(
                    check.run(client), check.timeout
                )
            except (AssertionError, TimeoutError) as exc:
                run.errors[check.name] = f"{type(exc).__name__}: {exc}"
            try:
                await asyncio.wait_for(rest(client), REST_TIMEOUT)
            except (AssertionError, TimeoutError) as exc:
                error = f"not back at rest: {type(exc).__name__}: {exc}"
                run.errors[check.name] = "; ".join(
                    filter(None, (run.errors.get(check.name), error))
                )
                break
            finally:
                run.seconds[check.name] = time.monotonic() - t0
    finally:
        run.realtime_factor = client.realtime_factor()
        client.close()
        await target.stop()
    return run


async def run_both(
    workdir: Path, bundle: Path, checks: Sequence[Check] = CHECKS
) -> list[TargetRun]:
    """The checks on the stub and on one PX4 instance at once (they share nothing)."""
    stub = StubTarget(workdir / "stub")
    px4 = Px4Target(workdir / "px4", bundle)
    return list(await asyncio.gather(run_target(stub, checks), run_target(px4, checks)))


@dataclass(frozen=True)
class Row:
    """One observation of one check on both targets."""

    check: str
    key: str
    stub: str
    px4: str
    match: bool
    explanation: str

    @property
    def explained(self) -> bool:
        return bool(self.explanation)


def compare(stub: TargetRun, px4: TargetRun, checks: Sequence[Check] = CHECKS) -> list[Row]:
    """Every observation of every check, stub beside PX4, with the allow-list's reason
    where they are known to differ."""
    rows: list[Row] = []
    for check in checks:
        a = stub.observations.get(check.name, {})
        b = px4.observations.get(check.name, {})
        keys = list(dict.fromkeys([*a, *b]))
        for key in keys:
            va, vb = a.get(key), b.get(key)
            missing_a, missing_b = key not in a, key not in b
            match = not missing_a and not missing_b and same(va, vb)
            rows.append(
                Row(
                    check.name,
                    key,
                    "(not observed)" if missing_a else render(va),
                    "(not observed)" if missing_b else render(vb),
                    match,
                    EXPLAINED.get((check.name, key), ""),
                )
            )
    return rows
