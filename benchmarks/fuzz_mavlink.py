"""Fuzz the controller's and the stub's MAVLink receive paths (run on demand).

For each target (``tests/fuzz/targets.py``: the controller's links → FleetState and
mailboxes; the stub's receiver → commander, commands, parameters, setpoints, its whole
step run every ``--stub-tick`` datagrams, 0.05 s of vehicle time each) this feeds
``--datagrams`` datagrams from one seeded generator (``tests/fuzz/frames.py``: random
bytes, valid MAVLink 1/2 frames of every common message with extreme fields, mutated
frames, bundles, real telemetry and command traffic from random system ids) and checks
the target's invariants after each one.
Prints, per target, the datagrams and frames fed, throughput, distinct states reached
and every distinct failure (an escaped exception or a broken invariant), each shrunk to
the shortest tail of datagrams that still breaks a fresh target (replayed with a tick
and the checks after every datagram). Exit status 1 if there was any.

    python benchmarks/fuzz_mavlink.py                       # 100,000 datagrams per target
    python benchmarks/fuzz_mavlink.py --datagrams 20000 --seed 7
    python benchmarks/fuzz_mavlink.py --save-found          # keep what it found in the corpus
    python benchmarks/fuzz_mavlink.py --write-seed          # rewrite tests/fuzz/corpus/seed.hex

``--save-found`` writes ``tests/fuzz/corpus/found.hex`` (the datagrams that moved a
target into a state not seen before) and appends every failure to
``tests/fuzz/corpus/failures.hex``; the test suite replays every ``*.hex`` there, so a
failure stays red until it is fixed (then move it into ``regressions.hex`` with a note).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.fuzz import corpus
from tests.fuzz.engine import Stats, run, seed_cases


def _print(stats: Stats) -> None:
    rate = stats.datagrams / stats.wall if stats.wall else 0.0
    kinds = ", ".join(f"{k} {n}" for k, n in sorted(stats.kinds.items()))
    print(
        f"{stats.target:<10} {stats.datagrams:>9,} {stats.frames:>10,} {stats.wall:>8.1f} "
        f"{rate:>9,.0f} {stats.states:>7} {stats.failures:>8} {len(stats.findings):>8}"
    )
    print(f"{'':<10} kinds: {kinds}")
    for finding in stats.findings:
        print(f"{'':<10} FAILURE ({len(finding.case.datagrams)} datagrams): {finding.error[:300]}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datagrams", type=int, default=100_000, help="per target")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--targets", default="controller,stub")
    ap.add_argument(
        "--controller-tick", type=int, default=10, help="read the fleet views every N datagrams"
    )
    ap.add_argument("--stub-tick", type=int, default=4, help="step the stub every N datagrams")
    ap.add_argument("--save-found", action="store_true", help="write found.hex, failures.hex")
    ap.add_argument("--write-seed", action="store_true", help="rewrite seed.hex and stop")
    args = ap.parse_args()
    if args.write_seed:
        path = corpus.CORPUS / "seed.hex"
        corpus.write(path, seed_cases(), "Seed set: benchmarks/fuzz_mavlink.py --write-seed")
        print(f"wrote {path}")
        return 0
    print(f"seed {args.seed}, {args.datagrams:,} datagrams per target")
    print(
        f"{'target':<10} {'datagrams':>9} {'frames':>10} {'wall s':>8} {'dgram/s':>9} "
        f"{'states':>7} {'failures':>8} {'distinct':>8}"
    )
    results = []
    for target in args.targets.split(","):
        tick = args.controller_tick if target == "controller" else args.stub_tick
        stats = run(target, args.datagrams, args.seed, tick_every=tick)
        results.append(stats)
        _print(stats)
    if args.save_found:
        _save(results, args.seed)
    return 1 if any(s.findings for s in results) else 0


def _save(results: list[Stats], seed: int) -> None:
    found = [
        corpus.Case(f"{s.target}-found", s.target, s.interesting, [f"seed {seed}"]) for s in results
    ]
    note = f"benchmarks/fuzz_mavlink.py --seed {seed}: datagrams that reached a new state"
    corpus.write(corpus.CORPUS / "found.hex", found, note)
    failures = [f.case for s in results for f in s.findings]
    if failures:
        path = corpus.CORPUS / "failures.hex"
        with path.open("a", encoding="ascii") as out:
            for case in failures:
                out.write(corpus.format_case(case))
        print(f"{len(failures)} failing case(s) appended to {path}")


if __name__ == "__main__":
    sys.exit(main())
