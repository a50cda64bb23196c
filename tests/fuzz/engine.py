"""The fuzz loop: generate, feed, tick, check; on a failure, shrink it to a replayable case.

Shared by the fast test (``tests/fuzz/test_fuzz.py``) and the long run
(``benchmarks/fuzz_mavlink.py``). Every datagram is drawn from one seeded RNG, so a run
is reproducible from its seed. When a datagram breaks a target (an exception escapes,
or an invariant fails) the loop looks for the shortest tail of the datagrams since the
target was made that still breaks a fresh one (the last datagram alone, then the last
3, 30, 300, then all of them), records it as a :class:`Finding` with the error, makes a
fresh target and goes on. A datagram after which the target's coarse state
(:meth:`signature`) is one not seen before is kept as interesting.
"""

from __future__ import annotations

import random
import re
import tempfile
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from tests.fuzz.corpus import Case, make_target, replay
from tests.fuzz.frames import GcsTraffic, Generator, VehicleTraffic
from tests.fuzz.targets import ControllerTarget, InvariantError, StubTarget

#: a case's datagrams are routed by their index (address, vehicle): tails keep it mod this
ROUTING_PERIOD = 3
TAILS = (1, 3, 30, 300)


def generator(target: str) -> Generator:
    """Traffic for ``target``: vehicles' telemetry for the controller (its system ids
    1-5), ground stations' commands for the stub (its vehicles 1-3, GCS ids 255/254/1)."""
    if target == "controller":
        ids = ControllerTarget.SYSTEM_IDS
        return VehicleTraffic(ids, ids)
    return GcsTraffic(tuple(range(1, StubTarget.N + 1)), (255, 254, 1))


@dataclass
class Finding:
    """A case that breaks a fresh target, and what it raised."""

    target: str
    error: str
    case: Case


@dataclass
class Stats:
    """One target's run."""

    target: str
    datagrams: int = 0
    frames: int = 0  # frames that parsed (controller: summed over its three links)
    kinds: Counter[str] = field(default_factory=Counter)
    findings: list[Finding] = field(default_factory=list)
    failures: int = 0  # datagrams that broke a target (findings: the distinct ones)
    states: int = 0  # distinct coarse states reached
    interesting: list[bytes] = field(default_factory=list)
    wall: float = 0.0


def error_key(exc: BaseException) -> str:
    """Which bug an exception is: its type and where it was raised, or for a broken
    invariant which one (its message without the values)."""
    if isinstance(exc, InvariantError):
        what = re.sub(r"[\[{:(].*", "", str(exc), flags=re.S)
        return "InvariantError: " + re.sub(r"-?\d+(\.\d+)?", "N", what).strip()
    frames = traceback.extract_tb(exc.__traceback__)
    where = f"{Path(frames[-1].filename).name}:{frames[-1].lineno}" if frames else "?"
    return f"{type(exc).__name__} at {where}"


def _breaks(target: str, datagrams: list[bytes], key: str) -> bool:
    try:
        replay(Case("probe", target, datagrams))
    except Exception as exc:
        return error_key(exc) == key
    return False


def shrink(target: str, history: list[bytes], key: str) -> list[bytes]:
    """The shortest tail of ``history`` (kept aligned to the routing) that still breaks a
    fresh target with the same error; ``history`` itself if none does."""
    for n in TAILS:
        if n >= len(history):
            break
        start = len(history) - n
        start -= start % ROUTING_PERIOD
        tail = history[start:]
        if _breaks(target, tail, key):
            return tail
    return history


def run(
    target: str,
    datagrams: int,
    seed: int,
    *,
    tick_every: int = 1,
    keep: int = 300,
    fresh_every: int = 2000,
    log_dir: Path | None = None,
) -> Stats:
    """Fuzz ``target`` with ``datagrams`` datagrams from ``seed``, on a fresh target
    every ``fresh_every`` of them (a stub vehicle that took a signing key the generator
    lost track of drops everything unsigned from then on: realistic, but a dead end)."""
    rng = random.Random(seed)
    gen = generator(target)
    stats = Stats(target)
    seen: set[object] = set()
    known: set[str] = set()
    with tempfile.TemporaryDirectory() as tmp:
        root = log_dir or Path(tmp)
        made = 0

        def fresh() -> ControllerTarget | StubTarget:
            nonlocal made
            made += 1
            return make_target(target, root / f"log{made}")

        t = fresh()
        history: list[bytes] = []
        frames_before = 0
        start = time.perf_counter()
        for _ in range(datagrams):
            if len(history) >= fresh_every:
                frames_before += t.frames_in
                t.close()
                t, history = fresh(), []
            k = len(history)
            if isinstance(gen, GcsTraffic):
                gen.aim((k % StubTarget.N + 1,))
            kind, data = gen.datagram(rng)
            stats.kinds[kind] += 1
            history.append(data)
            try:
                t.feed(data, k)
                if k % tick_every == 0:
                    t.tick()
                t.check()
            except Exception as exc:
                stats.failures += 1
                key = error_key(exc)
                if key not in known:
                    known.add(key)
                    case = Case(f"{target}-{len(stats.findings)}", target, [])
                    case.datagrams = shrink(target, history, key)
                    case.comments = [f"{key}: {str(exc)[:200]}"]
                    stats.findings.append(Finding(target, f"{key}: {exc}", case))
                frames_before += t.frames_in
                t.close()
                t, history = fresh(), []
                continue
            signature = t.signature()
            if signature not in seen:
                seen.add(signature)
                if len(stats.interesting) < keep:
                    stats.interesting.append(data)
        stats.wall = time.perf_counter() - start
        stats.frames = frames_before + t.frames_in
        stats.datagrams = datagrams
        stats.states = len(seen)
        t.close()
    return stats


def seed_cases(seed: int = 0) -> list[Case]:
    """The seed set: for each target, ten datagrams of each kind, each mutation applied
    to one of its real frames, and (the stub) a ground station's command session."""
    from tests.fuzz.frames import KINDS, MUTATIONS

    cases = []
    for target in ("controller", "stub"):
        rng = random.Random(seed)
        gen = generator(target)
        for kind in KINDS:
            datagrams = [gen.datagram(rng, kind)[1] for _ in range(10)]
            cases.append(Case(f"{target}-{kind}", target, datagrams))
        for name, mutation in MUTATIONS.items():
            datagrams = [mutation(rng, gen.semantic(rng)) for _ in range(3)]
            cases.append(Case(f"{target}-{name}", target, datagrams))
        if isinstance(gen, GcsTraffic):
            cases.append(Case("stub-session", target, gen.session(rng, 60)))
    return cases
