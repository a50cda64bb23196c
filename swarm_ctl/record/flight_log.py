"""The flight log: everything needed to understand a flight afterwards, written as it flies.

One directory per flight (``flight.tlog``, ``events.jsonl``, ``trajectory.csv``,
``mission.yaml``), written incrementally so that a killed controller leaves a readable
log up to its last flush: packets are buffered and flushed at least every
``flush_interval``, events are written through. Layout, durability and the tlog format:
``docs/flight-log.md``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import struct
import time
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO, Literal

import numpy as np
from numpy.typing import NDArray

from swarm_ctl.record.trajectory import TrajectoryWriter

FloatArray = NDArray[np.float64]

TLOG = "flight.tlog"
EVENTS = "events.jsonl"
TRAJECTORY = "trajectory.csv"
MISSION = "mission.yaml"

#: The event kinds the flight writes; others are accepted (a log must never refuse a
#: line mid-flight), this is for type checking call sites and for readers.
EventKind = Literal[
    "phase",
    "leader_change",
    "drop",
    "refusal",
    "envelope",
    "abort",
    "error",
    "info",
    "formation",
    "preflight",
    "outcome",
]
RESERVED_FIELDS = frozenset({"t", "wall", "kind"})

_TIMESTAMP = struct.Struct(">Q")  # each tlog record: µs since the epoch, then the packet
_MAX_BUFFER = 1 << 20  # flush early past 1 MiB of packets, whatever the clock says


def _open_new(path: Path) -> BinaryIO:
    """Unbuffered, exclusive-create: a write reaches the OS at once, nothing is clobbered."""
    return open(path, "xb", buffering=0)


def _close(f: BinaryIO) -> None:
    if not f.closed:
        os.fsync(f.fileno())
        f.close()


def _jsonable(value: Any) -> Any:
    """Plain JSON: numpy scalars/arrays to Python, non-finite floats to null.

    ``json`` would write ``NaN``, which is not JSON and breaks strict readers (jq).
    """
    if isinstance(value, np.generic | np.ndarray):
        value = value.tolist()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [_jsonable(v) for v in value]
    if isinstance(value, str | int | bool) or value is None:
        return value
    return str(value)  # enums, paths, exceptions: readable beats a crash


def new_log_dir(root: str | Path, name: str, now: datetime | None = None) -> Path:
    """``root/<name>-YYYYmmdd-HHMMSS`` (a ``-2``, ``-3`` suffix if taken), not created."""
    stamp = (now or datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = Path(root) / f"{name}-{stamp}"
    path, k = base, 1
    while path.exists():
        k += 1
        path = base.with_name(f"{base.name}-{k}")
    return path


class FlightLog:
    """The flight log of one flight in ``directory`` (see ``docs/flight-log.md``).

    ``clock`` gives wall time in seconds since the epoch (tlog stamps, ``wall``),
    ``monotonic`` paces the flushes; both are injectable so tests need no sleeps.
    """

    def __init__(
        self,
        directory: str | Path,
        mission_file: str | Path | None = None,
        *,
        flush_interval: float = 0.5,
        clock: Callable[[], float] = time.time,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        if (self.directory / TLOG).exists():
            raise FileExistsError(
                f"{self.directory} already holds a flight log ({TLOG}); "
                "choose another log directory"
            )
        self.flush_interval = flush_interval
        self._clock = clock
        self._monotonic = monotonic
        if mission_file is not None:
            shutil.copyfile(mission_file, self.directory / MISSION)
        self._tlog = _open_new(self.directory / TLOG)
        self._events = _open_new(self.directory / EVENTS)
        self._trajectory: TrajectoryWriter | None = None
        self._vehicle_ids: list[int] = []
        self._packets = bytearray()
        self._last_flush = monotonic()
        self.packets = 0  # counted, for the end-of-flight summary
        self.closed = False

    # -- writing ------------------------------------------------------------------------

    def mavlink(self, raw: bytes, t_us: int | None = None) -> None:
        """Record one raw MAVLink packet (in or out), stamped ``t_us`` or now.

        Cheap by design: two appends to a bytearray; the disk write happens in
        :meth:`flush` (or here, if the periodic flush is overdue). A packet that
        arrives after :meth:`close` (a socket still draining) is not recorded.
        """
        if self.closed:
            return
        if t_us is None:
            t_us = int(self._clock() * 1e6)
        self._packets += _TIMESTAMP.pack(t_us)
        self._packets += raw
        self.packets += 1
        if len(self._packets) >= _MAX_BUFFER or self._due():
            self.flush()

    def event(self, kind: EventKind | str, t: float, **fields: Any) -> None:
        """Write one event line now: ``{"t", "wall", "kind", **fields}``.

        ``t`` is vehicle time in seconds; ``wall`` the UTC wall clock (ISO 8601).
        """
        clash = RESERVED_FIELDS & fields.keys()
        if clash:
            raise ValueError(f"event fields {sorted(clash)} are reserved")
        wall = datetime.fromtimestamp(self._clock(), UTC).isoformat(timespec="milliseconds")
        record = {"t": t, "wall": wall, "kind": kind, **fields}
        line = json.dumps(_jsonable(record), ensure_ascii=False, separators=(",", ":"))
        self._events.write(line.encode() + b"\n")

    def states(
        self,
        t: float,
        vehicle_ids: Sequence[int],
        pos: FloatArray,
        vel: FloatArray,
        leader_vehicle_id: int | None,
    ) -> None:
        """Record the swarm's horizontal state at ``t`` (seconds since the start).

        ``vehicle_ids`` (the mission's) must be the same vehicles in the same order at
        every call (the CSV is one row per vehicle per sample, in that order).
        """
        vehicle_ids = [int(i) for i in vehicle_ids]
        if self._trajectory is None:
            self._trajectory = TrajectoryWriter(self.directory / TRAJECTORY, vehicle_ids)
            self._vehicle_ids = vehicle_ids
        elif vehicle_ids != self._vehicle_ids:
            raise ValueError(f"trajectory ids changed from {self._vehicle_ids} to {vehicle_ids}")
        row = vehicle_ids.index(leader_vehicle_id) if leader_vehicle_id in vehicle_ids else -1
        self._trajectory.write(t, np.asarray(pos, dtype=float), np.asarray(vel, dtype=float), row)
        if self._due():
            self.flush()

    # -- flushing -----------------------------------------------------------------------

    def _due(self) -> bool:
        return self._monotonic() - self._last_flush >= self.flush_interval

    def flush(self) -> None:
        """Hand every buffered packet to the OS in one write."""
        if self._packets:
            self._tlog.write(bytes(self._packets))
            self._packets.clear()
        self._last_flush = self._monotonic()

    def close(self) -> None:
        """Flush, fsync and close every file; safe to call twice."""
        if self.closed:
            return
        self.flush()
        if self._trajectory is None:  # no sample at all: still a readable, empty CSV
            self._trajectory = TrajectoryWriter(self.directory / TRAJECTORY, [])
        self._trajectory.close()
        _close(self._tlog)
        _close(self._events)
        self.closed = True

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
