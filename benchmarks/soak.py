"""Soak: fly missions back to back in one controller process until hours of vehicle time
have passed, and measure what the process keeps (run on demand; it takes a while).

Each mission is flown exactly as ``swarm-ctl fly MISSION --sitl-speed S`` flies it
(:func:`swarm_ctl.flight.fly.fly`: the bundled stub as a child process, real UDP on
loopback, the flight log written and closed), one after the other in this one process,
until the stubs' simulated clocks add up to ``--hours`` of vehicle time. Measured:

- the controller (this process) before the first mission, and after each one: resident
  memory, open file descriptors, threads, asyncio tasks, objects the garbage collector
  tracks (after a full collection);
- each mission's stub (a child process, sampled every ``--sample`` wall seconds while it
  runs, from 3 s after its launch, when it is up): its memory and file descriptors at
  the first and the last sample.

The first mission loads and compiles the control kernels, so growth is judged from the
end of mission 1 to the end of the last one: the printed summary gives the change and
the least-squares slope per mission of each figure. A leak (an unclosed socket, a task
or a list that outlives its flight) shows as a steady slope; allocator noise does not.
Ctrl-C or SIGTERM ends the mission in flight as ``fly`` does (the swarm lands) and the
soak with it.

    nice python benchmarks/soak.py                                  # 1 h of line_formation at 10x
    nice python benchmarks/soak.py --hours 0.1 --speed 20 --mission missions/paper/fig5a.yaml
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import shutil
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm_ctl.flight.fly import FlyOptions, fly
from swarm_ctl.mission import load_mission
from tests.ports import free_base_port

MB = 2**20
STUB_SETTLED = 3.0  # wall s after its launch before a stub's first sample counts


@dataclass
class Sample:
    """One process's resources at one moment."""

    rss: float  # MB
    fds: int

    @classmethod
    def of(cls, proc: psutil.Process) -> Sample:
        return cls(proc.memory_info().rss / MB, proc.num_fds())


@dataclass
class ControllerSample(Sample):
    threads: int = 0
    tasks: int = 0
    objects: int = 0

    @classmethod
    def now(cls, proc: psutil.Process) -> ControllerSample:
        gc.collect()
        base = Sample.of(proc)
        return cls(
            base.rss,
            base.fds,
            threading.active_count(),
            len(asyncio.all_tasks()),
            len(gc.get_objects()),
        )


@dataclass
class StubWatch:
    """The first and last sample of every child process seen while a mission flew."""

    first: dict[int, Sample] = field(default_factory=dict)
    last: dict[int, Sample] = field(default_factory=dict)

    def sample(self, me: psutil.Process) -> None:
        now = time.time()
        for child in me.children(recursive=True):
            try:
                s = Sample.of(child)
                age = now - child.create_time()
            except psutil.Error:  # it exited between the listing and the reading
                continue
            if age < STUB_SETTLED or s.rss == 0:
                continue  # still importing, or exiting: not the stub it is in flight
            self.first.setdefault(child.pid, s)
            self.last[child.pid] = s


@dataclass
class Row:
    mission: int
    name: str
    ok: bool
    reason: str
    vehicle_s: float
    wall_s: float
    ctl: ControllerSample
    stub_first: Sample | None
    stub_last: Sample | None


async def _watch(watch: StubWatch, me: psutil.Process, period: float) -> None:
    while True:
        watch.sample(me)
        await asyncio.sleep(period)


async def _one(path: Path, k: int, speed: float, root: Path, sample: float) -> Row:
    mission = load_mission(path)
    base_port = free_base_port(mission.vehicles.n)
    log_dir = root / f"mission{k}"
    opts = FlyOptions(log_dir=log_dir, sitl_speed=speed, base_port=base_port, live=False)
    me = psutil.Process()
    watch = StubWatch()
    sampler = asyncio.create_task(_watch(watch, me, sample))
    t0 = time.perf_counter()
    try:
        outcome = await fly(mission, path, opts)
    finally:
        sampler.cancel()
        await asyncio.gather(sampler, return_exceptions=True)
    wall = time.perf_counter() - t0
    vehicle_s = float(outcome.stub_report["sim_time"]) if outcome.stub_report else 0.0
    if outcome.result.ok:  # keep the disk flat (its files must be closed by now)
        shutil.rmtree(log_dir, ignore_errors=True)
    pid = next(iter(watch.first), None)
    return Row(
        k,
        mission.name,
        outcome.result.ok,
        outcome.result.reason,
        vehicle_s,
        wall,
        ControllerSample.now(me),
        watch.first.get(pid) if pid else None,
        watch.last.get(pid) if pid else None,
    )


def _print_row(row: Row, total: float) -> None:
    c = row.ctl
    stub = (
        f"{row.stub_first.rss:>7.1f} {row.stub_last.rss:>7.1f} "
        f"{row.stub_first.fds:>4} {row.stub_last.fds:>4}"
        if row.stub_first and row.stub_last
        else f"{'-':>7} {'-':>7} {'-':>4} {'-':>4}"
    )
    print(
        f"{row.mission:>3} {row.name[:16]:<16} {'ok' if row.ok else 'FAIL':<4} "
        f"{row.vehicle_s:>7.1f} {total:>7.0f} {row.wall_s:>6.1f} "
        f"{c.rss:>7.1f} {c.fds:>4} {c.threads:>3} {c.tasks:>3} {c.objects:>8} {stub}",
        flush=True,
    )
    if not row.ok:
        print(f"    {row.reason[:300]}", flush=True)


def _slope(values: np.ndarray) -> float:
    """Least-squares change per mission."""
    if len(values) < 2:
        return 0.0
    return float(np.polyfit(np.arange(len(values)), values, 1)[0])


#: the figures kept per mission, in one numpy table (so that keeping them adds no object
#: the garbage collector tracks, and the controller's object count measures only itself)
COLUMNS = ("ok", "rss", "fds", "threads", "tasks", "objects", "stub_rss0", "stub_rss1")
COLUMNS += ("stub_fds0", "stub_fds1")


def _record(table: np.ndarray, k: int, row: Row) -> np.ndarray:
    if k >= len(table):
        table = np.resize(table, (2 * len(table), len(COLUMNS)))
    c, first, last = row.ctl, row.stub_first, row.stub_last
    stub = (first.rss, last.rss, first.fds, last.fds) if first and last else (np.nan,) * 4
    table[k] = (row.ok, c.rss, c.fds, c.threads, c.tasks, c.objects, *stub)
    return table


def _summary(start: ControllerSample, table: np.ndarray) -> None:
    col = {name: table[:, i] for i, name in enumerate(COLUMNS)}
    print()
    print(f"controller before mission 1: {start.rss:.1f} MB, {start.fds} fds, "
          f"{start.threads} threads, {start.tasks} tasks, {start.objects} objects")  # fmt: skip
    print(f"{'figure':<22} {'after 1':>10} {'end':>10} {'change':>10} {'per mission':>12}")
    for name, unit in (("rss", "MB"), ("fds", ""), ("threads", ""), ("tasks", ""), ("objects", "")):
        values = col[name]
        a, b = values[0], values[-1]
        print(f"controller {name + (' ' + unit if unit else ''):<11} {a:>10.1f} {b:>10.1f} "
              f"{b - a:>+10.1f} {_slope(values):>+12.3f}")  # fmt: skip
    seen = np.isfinite(col["stub_rss0"])
    if seen.any():
        growth = (col["stub_rss1"] - col["stub_rss0"])[seen]
        fds = (col["stub_fds1"] - col["stub_fds0"])[seen]
        ends = col["stub_rss1"][seen]
        print(
            f"stub RSS within a mission: median {np.median(growth):+.1f} MB, max "
            f"{growth.max():+.1f} MB; at each mission's end {ends.min():.1f}..{ends.max():.1f} MB "
            f"(slope {_slope(ends):+.3f} MB per mission); fds within a mission "
            f"{fds.min():+.0f}..{fds.max():+.0f}"
        )


async def soak(paths: list[Path], hours: float, speed: float, sample: float) -> int:
    me = psutil.Process()
    start = ControllerSample.now(me)
    table = np.zeros((64, len(COLUMNS)))
    total = 0.0
    print(f"soak: {', '.join(p.name for p in paths)} at {speed:g}x until {hours:g} h of "
          f"vehicle time")  # fmt: skip
    print(
        f"{'#':>3} {'mission':<16} {'res':<4} {'veh s':>7} {'total':>7} {'wall':>6} "
        f"{'ctl MB':>7} {'fds':>4} {'thr':>3} {'tsk':>3} {'objects':>8} "
        f"{'stub MB':>7} {'→ MB':>7} {'fds':>4} {'→':>4}"
    )
    k = 0
    with tempfile.TemporaryDirectory(prefix="soak-") as tmp:
        print(f"flight logs of missions that are not ok: {tmp} (removed at the end)")
        while total < hours * 3600.0:
            path = paths[k % len(paths)]
            row = await _one(path, k + 1, speed, Path(tmp), sample)
            total += row.vehicle_s
            table = _record(table, k, row)
            _print_row(row, total)
            k += 1
            stopped = "signal" in row.reason  # Ctrl-C / SIGTERM: fly() landed the swarm
            del row
            if stopped:
                break
    _summary(start, table[:k])
    failed = int(k - table[:k, 0].sum())
    print(f"{k} missions, {total / 3600:.2f} h of vehicle time, {failed} not ok")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", type=Path, action="append", help="repeatable; flown in turn")
    ap.add_argument("--hours", type=float, default=1.0, help="vehicle time to fly")
    ap.add_argument("--speed", type=float, default=10.0, help="the stub's --sitl-speed")
    ap.add_argument("--sample", type=float, default=1.0, help="wall s between stub samples")
    args = ap.parse_args()
    paths = args.mission or [Path(__file__).resolve().parents[1] / "missions/line_formation.yaml"]
    return asyncio.run(soak(paths, args.hours, args.speed, args.sample))


if __name__ == "__main__":
    sys.exit(main())
