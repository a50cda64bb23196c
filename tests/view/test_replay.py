"""Replay of a real flight log: the default mission flown once on the stub, played back.

Play runs on a simulated clock (time moves only when the player waits), so every
snapshot time is exact and no test sleeps; control calls come from a viewer at chosen
snapshots, as the dashboard's would come between them.
"""

from __future__ import annotations

import asyncio
import json
import math
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from swarm_ctl.record.trajectory import read_trajectory
from swarm_ctl.view.observe import FormationObserver
from swarm_ctl.view.replay import Checkpoints, LogFold, Replay, ReplayError
from swarm_ctl.view.replay_log import control_ticks, read_log
from swarm_ctl.view.snapshot import SwarmSnapshot
from tests.default_flight import SPEED as SITL_SPEED
from tests.default_flight import DefaultFlight
from tests.fly.conftest import LEAN_RATES, Recorder


@pytest.fixture(scope="module")
def log_dir(default_flight: DefaultFlight) -> Path:
    """A real flight log: the session's default flight on the stub (~15 s)."""
    assert default_flight.outcome.result.ok, default_flight.outcome.result.reason
    return default_flight.log_dir


class SimClock:
    """Wall time that passes only when the player waits: play at any speed, exactly."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    async def wait(self, seconds: float, wake: asyncio.Event) -> None:
        if math.isinf(seconds):
            await wake.wait()
            return
        if not wake.is_set():
            self.t += max(0.0, seconds)
        await asyncio.sleep(0)


class Script(Recorder):
    """A recording viewer that also notes the clock and calls ``on_snapshot``."""

    def __init__(self, clock: SimClock) -> None:
        super().__init__()
        self.clock = clock
        self.walls: list[float] = []
        self.on_snapshot: Callable[[SwarmSnapshot], None] = lambda snap: None

    def snapshot(self, snapshot: SwarmSnapshot) -> None:
        super().snapshot(snapshot)
        self.walls.append(self.clock.t)
        self.on_snapshot(snapshot)


def replay(log_dir: Path, clock: SimClock, **options: float) -> Replay:
    return Replay.open(log_dir, FormationObserver, clock=clock, **options)


def logged_events(log_dir: Path) -> list[tuple[str, float, dict[str, object]]]:
    lines = (log_dir / "events.jsonl").read_text().splitlines()
    records = [json.loads(line) for line in lines]
    return [
        (r["kind"], r["t"], {k: v for k, v in r.items() if k not in ("t", "wall", "kind")})
        for r in records
    ]


def positions(snap: SwarmSnapshot, ids: list[int]) -> np.ndarray:
    by_id = {v.vehicle_id: (v.x, v.y) for v in snap.vehicles}
    return np.array([by_id[i] for i in ids])


# -- 1. the whole flight, played back --------------------------------------------------


def test_replay_plays_the_flight_back(log_dir: Path) -> None:
    """Positions as the flight recorded them, every event once and in order, the law's
    nodes and leader in formation, and the log's leader election."""
    clock = SimClock()
    player = replay(log_dir, clock)
    clock.t = 1000.0  # play starts at the log's start whenever run is called
    viewer = Script(clock)
    asyncio.run(player.run([viewer], speed=4.0))
    assert viewer.started and viewer.stopped
    snaps = viewer.snapshots
    times = np.array([s.t for s in snaps])
    assert times[0] == 0.0 and times[-1] == pytest.approx(player.duration)
    assert np.allclose(np.diff(times)[:-1], 1 / 15)  # 15 Hz of log time, none skipped
    assert np.allclose(np.diff(viewer.walls)[:-1], 1 / 15 / 4.0)  # played at speed 4

    assert viewer.events == logged_events(log_dir)

    # the final rows of the trajectory: each row is the fleet as a control tick read it,
    # stamped with the tick's scheduled time (a late tick reads later telemetry), so the
    # replay is compared where that tick's setpoints went out
    traj = read_trajectory(log_dir / "trajectory.csv")
    ids = [int(i) for i in traj.ids]
    ticks = player.log.t[player.fold.steps]
    # (the last one, if the clock fit stamps it a hair before the row)
    tick = float(ticks[min(int(np.searchsorted(ticks, traj.t[-1])), len(ticks) - 1)])
    nearest = snaps[int(np.argmin(np.abs(times - tick)))]
    assert np.abs(positions(nearest, ids) - traj.pos[-1]).max() < 0.05
    player.seek(tick)
    assert np.abs(positions(player.snapshot(), ids) - traj.pos[-1]).max() < 0.03

    # the law on the recorded telemetry: nodes and the logged leader while it steered
    ((_, t_elected, fields),) = [e for e in viewer.events if e[0] == "leader_change"]
    dt = 1 / player.log.mission.flight.control_rate  # its batch goes out just after it
    steering = [s for s in snaps if s.phase in ("formation", "hold") and s.t > t_elected + dt]
    assert len(steering) > 15 * 30 and all(len(s.nodes) == len(ids) for s in steering)
    assert {s.leader_vehicle_id for s in steering} == {fields["new"]}
    assert all(s.leader_vehicle_id is None and not s.nodes for s in snaps if s.t < t_elected)
    assert all(not s.nodes for s in snaps if s.phase not in ("formation", "hold"))


def test_time_base_is_the_vehicles_clock(log_dir: Path) -> None:
    """The tlog's wall stamps are mapped onto the vehicle clock by our TIMESYNC
    requests; the events' wall stamps land on their own ``t`` by the same rule."""
    log = read_log(log_dir)
    fit = log.clock
    assert fit.source == "timesync" and fit.anchors > 10
    # residual in vehicle seconds: the wall stamps jitter with the machine's load (times the
    # stub's speed); what matters is that a packet lands within half a control period
    assert fit.speed == pytest.approx(SITL_SPEED, rel=1e-4) and fit.residual < 0.025
    walls = np.array([e.wall for e in log.events])
    ts = np.array([e.t for e in log.events])
    assert np.abs(fit.vehicle(walls) - ts).max() < 1e-3 * SITL_SPEED + 0.01  # ms stamps
    assert np.all(np.diff(log.t) >= 0) and log.t[0] >= 0.0


def test_time_base_without_timesync_falls_back_to_the_events(log_dir: Path, tmp_path: Path) -> None:
    """A tlog without our TIMESYNC requests is put on the vehicle clock by the events'
    (wall, t) pairs: the same rule, to their millisecond stamps."""
    whole = read_log(log_dir)
    tlog, data = whole.tlog, (log_dir / "flight.tlog").read_bytes()
    keep = np.flatnonzero(~((tlog.system == 255) & (tlog.msgid == 111)))
    bare = copy_log(log_dir, tmp_path / "bare")
    records = (data[int(tlog.start[k]) - 8 : int(tlog.start[k] + tlog.size[k])] for k in keep)
    (bare / "flight.tlog").write_bytes(b"".join(records))
    fit = read_log(bare).clock
    assert fit.source == "events" and fit.anchors == len(whole.events)
    assert fit.speed == pytest.approx(whole.clock.speed, rel=1e-3)  # the TIMESYNC fit's
    assert np.abs(fit.vehicle(tlog.wall) - whole.clock.vehicle(tlog.wall)).max() < 0.02


def test_resent_batches_are_not_control_ticks() -> None:
    """The streamer's re-send of the last batch (same setpoints, new stamp) is no tick."""
    stamps = np.array([10, 10, 60, 60, 110, 110, 160])
    rows = np.array([0, 1, 0, 1, 0, 1, 0])
    v = np.array(
        [[1.0, 0, 0], [2, 0, 0], [1.5, 0, 0], [2, 0, 0], [1.5, 0, 0], [2, 0, 0], [3, 0, 0]]
    )
    assert control_ticks(stamps, rows, v).tolist() == [0, 2, 6]


# -- 2. control: seek, pause, resume, speed --------------------------------------------


def test_seek_without_playing(log_dir: Path) -> None:
    """Seeks land exactly, clamp to the log, and a backwards seek from a checkpoint
    folds to the very state a straight fold reaches, at a checkpoint interval's cost."""
    player = replay(log_dir, SimClock(), checkpoint_every=5.0)
    phases = {e.fields["phase"]: e.t for e in player.log.events if e.kind == "phase"}
    middle = round((phases["formation"] + phases["hold"]) / 2, 1)  # flying the formation
    player.seek(middle)
    assert player.state() == {
        "t_s": middle,
        "duration_s": player.duration,
        "speed": 1.0,
        "paused": False,
    }
    there = player.snapshot()
    assert there.t == middle and there.phase == "formation" and there.nodes
    player.seek(1e9)
    assert player.state()["t_s"] == player.duration
    before = player.fold.packets_folded
    player.seek(23.0)
    back = player.fold.packets_folded - before
    straight = LogFold(read_log(log_dir), FormationObserver, Checkpoints(1e9))
    straight.move(23.0)
    assert back <= np.count_nonzero((player.log.t > 20.0) & (player.log.t <= 23.0))
    assert back < straight.packets_folded / 5
    assert player.snapshot() == straight.snapshot()
    player.seek(middle)
    assert player.snapshot() == there
    player.seek(-5.0)
    assert player.state()["t_s"] == 0.0
    before = player.fold.packets_folded
    player.seek(62.0)  # far ahead, past checkpoints already made: from the one at 60 s
    assert player.fold.packets_folded - before <= np.count_nonzero(
        (player.log.t > 60.0) & (player.log.t <= 62.0)
    )
    with pytest.raises(ValueError):
        player.set_speed(0.0)
    with pytest.raises(ValueError):
        player.seek(math.nan)


def test_control_while_playing(log_dir: Path) -> None:
    """A seek back and a seek forward land on their time with the seek event and the
    backlog; pause emits nothing; speed changes the pace; play then ends the log."""
    clock = SimClock()
    player = replay(log_dir, clock)
    viewer = Script(clock)
    paused = asyncio.Event()

    def script(snap: SwarmSnapshot) -> None:
        if snap.t >= 20.0 and not marks:
            marks.append(len(viewer.snapshots))
            player.seek(5.0)
        elif snap.t >= 10.0 and len(marks) == 1:
            marks.append(len(viewer.snapshots))
            player.seek(60.0)
        elif snap.t >= 62.0 and len(marks) == 2:
            marks.append(len(viewer.snapshots))
            player.pause()
            paused.set()

    marks: list[int] = []
    viewer.on_snapshot = script

    async def main() -> None:
        play = asyncio.create_task(player.run([viewer], speed=2.0))
        await paused.wait()
        for _ in range(50):  # the player gets the loop many times over: nothing comes
            await asyncio.sleep(0)
        assert len(viewer.snapshots) == marks[2]
        assert player.state()["paused"] and player.state()["t_s"] == viewer.snapshots[-1].t
        player.set_speed(8.0)
        assert player.state()["speed"] == 8.0
        player.resume()
        await play

    asyncio.run(main())
    snaps, t = viewer.snapshots, [s.t for s in viewer.snapshots]
    assert t[marks[0]] == 5.0 and t[marks[1]] == 60.0  # the very next snapshot
    events = viewer.events
    seeks = [i for i, e in enumerate(events) if e[0] == "seek"]
    assert [events[i][1] for i in seeks] == [5.0, 60.0]
    assert events[seeks[0]][2]["from"] >= 20.0 and events[seeks[1]][2]["from"] >= 10.0
    # after the last seek: its backlog, then the rest: the whole log, once, in order
    assert events[seeks[1] + 1 :] == logged_events(log_dir)
    after = slice(marks[2] - 1, None)  # from the last snapshot before the pause
    pace = np.diff(t[after])[:-1] / np.diff(viewer.walls[after])[:-1]
    assert t[marks[2]] > t[marks[2] - 1] and np.allclose(pace, 8.0)
    assert snaps[-1].t == pytest.approx(player.duration) and player.state()["paused"] is False


def test_hold_at_end_waits_for_a_seek_until_stopped(log_dir: Path) -> None:
    """With ``hold_at_end`` play pauses at the end, plays again after a seek back, and
    ends when told to."""
    clock = SimClock()
    player = replay(log_dir, clock)
    viewer = Script(clock)
    at_end = asyncio.Event()
    viewer.on_snapshot = lambda snap: at_end.set() if snap.t >= player.duration else None

    async def held() -> None:
        await at_end.wait()
        at_end.clear()
        count = len(viewer.snapshots)
        for _ in range(50):
            await asyncio.sleep(0)
        assert len(viewer.snapshots) == count and player.state()["paused"]

    async def main() -> None:
        play = asyncio.create_task(player.run([viewer], speed=10.0, hold_at_end=True))
        await held()
        player.seek(player.duration - 1.0)
        player.resume()
        await held()
        assert not play.done()
        player.stop()
        await play

    asyncio.run(main())
    assert viewer.stopped and viewer.snapshots[-1].t == pytest.approx(player.duration)
    assert [s.t for s in viewer.snapshots].count(player.duration) == 2


# -- 3. bad input ------------------------------------------------------------------------


def copy_log(log_dir: Path, dst: Path) -> Path:
    dst.mkdir()
    for name in ("mission.yaml", "events.jsonl", "flight.tlog", "trajectory.csv"):
        shutil.copyfile(log_dir / name, dst / name)
    return dst


def test_truncated_tlog_replays_up_to_the_cut(log_dir: Path, tmp_path: Path) -> None:
    """A tlog cut inside a packet (and an event line cut short): everything before the
    cut replays, identical to the whole log there."""
    cut = copy_log(log_dir, tmp_path / "cut")
    data = (log_dir / "flight.tlog").read_bytes()
    whole = read_log(log_dir)
    k = len(whole.tlog) // 2
    end = int(whole.tlog.start[k]) + 5  # 5 bytes into packet k
    (cut / "flight.tlog").write_bytes(data[:end])
    events = (log_dir / "events.jsonl").read_text()
    (cut / "events.jsonl").write_text(events[: len(events) - 20])
    log = read_log(cut)
    assert len(log.tlog) == k and log.tlog.cut == 8 + 5
    assert len(log.events) == len(logged_events(log_dir)) - 1
    # the same packets up to the cut
    last = float(log.t[-1]) - 0.1
    full, part = (replay(d, SimClock()) for d in (log_dir, cut))
    full.seek(last)
    part.seek(last)
    ids = full.fold.vehicle_ids
    # the two clock fits differ a little, so a position sample right at the seek time may
    # fall on either side of it: the replays agree to within one sample's travel
    sample = whole.mission.limits.max_speed / LEAN_RATES["LOCAL_POSITION_NED"]
    gap = np.abs(positions(part.snapshot(), ids) - positions(full.snapshot(), ids)).max()
    assert gap <= sample + 0.01
    assert part.snapshot().leader_vehicle_id == full.snapshot().leader_vehicle_id is not None
    viewer = Recorder()
    asyncio.run(part.run([viewer], speed=50.0))
    assert viewer.snapshots[-1].t == pytest.approx(part.duration)


@pytest.mark.parametrize("missing", ["flight.tlog", "mission.yaml", "events.jsonl"])
def test_missing_file_is_one_line_naming_it(log_dir: Path, tmp_path: Path, missing: str) -> None:
    broken = copy_log(log_dir, tmp_path / "broken")
    (broken / missing).unlink()
    with pytest.raises(ReplayError) as info:
        Replay.open(broken, FormationObserver)
    message = str(info.value)
    assert str(broken / missing) in message and "\n" not in message


def test_empty_tlog_and_no_directory(log_dir: Path, tmp_path: Path) -> None:
    broken = copy_log(log_dir, tmp_path / "empty")
    (broken / "flight.tlog").write_bytes(b"\x00" * 11)
    with pytest.raises(ReplayError, match=r"flight\.tlog: no complete MAVLink packet"):
        read_log(broken)
    with pytest.raises(ReplayError, match="no such log directory"):
        read_log(tmp_path / "nowhere")
