"""The replay's time base across changes of the controller's clock rate, on a written
tlog: TIMESYNC requests stamped on a piecewise clock, and the ``clock_rate`` events."""

from __future__ import annotations

import itertools
import struct
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.mavlink.gcs import GCS_COMPONENT_ID, GCS_SYSTEM_ID
from swarm_ctl.record.tlog import read_tlog
from swarm_ctl.view.replay_log import LogEvent, fit_clock

WALL0 = 1.8e9  # s since the epoch
#: the clock's stretches: (vehicle time it starts at, speed); 0 → 1×, at 1.5 → 5×, at 40 → 2.5×
STRETCHES = [(0.0, 1.0), (1.5, 5.0), (40.0, 2.5)]


def change_walls() -> list[float]:
    """Wall seconds since WALL0 at which each stretch begins."""
    walls = [0.0]
    for (start, speed), (end, _) in itertools.pairwise(STRETCHES):
        walls.append(walls[-1] + (end - start) / speed)
    return walls


def vehicle_time(wall: np.ndarray) -> np.ndarray:
    """The piecewise clock: vehicle seconds at wall seconds since WALL0."""
    begins = np.array(change_walls())
    k = np.searchsorted(begins, wall, side="right") - 1
    starts, speeds = np.array(STRETCHES).T
    return starts[k] + (wall - begins[k]) * speeds[k]


def write_tlog(path: Path, walls: np.ndarray, copies: int = 3) -> None:
    """Our TIMESYNC requests at these wall times, each sent on ``copies`` links."""
    mav = mavlink2.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
    records = []
    for w, t in zip(walls, vehicle_time(walls), strict=True):
        packet = mavlink2.MAVLink_timesync_message(0, int(t * 1e9)).pack(mav)
        for c in range(copies):  # the later copies go out a little later
            stamp = round((WALL0 + w + 2e-5 * c) * 1e6)
            records.append(struct.pack(">Q", stamp) + packet)
    path.write_bytes(b"".join(records))


def changes() -> tuple[LogEvent, ...]:
    """The bring-up event (1 → 5) and a drift event (5 → 2.5), as the flight logs them."""
    return tuple(
        LogEvent(start, "clock_rate", {"speed": speed, "previous": previous}, WALL0 + wall)
        for (start, speed), (_, previous), wall in zip(
            STRETCHES[1:], STRETCHES[:-1], change_walls()[1:], strict=True
        )
    )


def test_each_stretch_gets_its_own_line(tmp_path: Path) -> None:
    """Pings every vehicle second (one before the first change, as at a bring-up that
    took 1.5 s): every wall stamp lands on the vehicle time it had, to a µs."""
    pings = np.arange(1.0, 30.0, 0.2)  # wall s: 1 Hz of vehicle time at 5x
    pings = np.concatenate([[1.0], pings[pings > 1.5]])
    write_tlog(tmp_path / "f.tlog", pings)
    fit = fit_clock(read_tlog(tmp_path / "f.tlog"), changes())
    assert fit.speeds == pytest.approx([1.0, 5.0, 2.5], rel=1e-6)
    walls = np.linspace(0.0, 29.0, 500)
    assert np.abs(fit.vehicle(WALL0 + walls) - vehicle_time(walls)).max() < 2e-5
    assert fit.anchors == len(pings)  # one per request, not one per link


def test_a_stretch_without_anchors_goes_on_from_its_neighbours(tmp_path: Path) -> None:
    """No request in the first stretch (a udpin link cannot send before the vehicle
    has), none in the last (the log was cut): their lines come from the events'
    speeds and meet the middle stretch where the rate changed."""
    pings = np.arange(2.0, 9.0, 0.2)  # vehicle time 4 .. 39: the middle stretch only
    write_tlog(tmp_path / "f.tlog", pings)
    fit = fit_clock(read_tlog(tmp_path / "f.tlog"), changes())
    assert fit.speeds == pytest.approx([1.0, 5.0, 2.5], rel=1e-6)
    walls = np.linspace(0.0, 20.0, 500)
    assert np.abs(fit.vehicle(WALL0 + walls) - vehicle_time(walls)).max() < 2e-5
