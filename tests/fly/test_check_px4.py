"""``check`` against real PX4 SITL (SIH): PX4's own pre-arm bit, GPS and parameters, and
PX4's word (its heartbeats in the tlog) that nothing was armed and no mode changed."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from pymavlink import mavutil

from swarm_ctl.flight.fly import FlyOptions, check
from swarm_ctl.mission import load_mission
from tests.fly.conftest import assert_only_questions, variant
from tests.fly.test_fly_px4 import BUNDLE, DEFAULT, PX4_TUNING

pytestmark = pytest.mark.skipif(
    not (BUNDLE / "px4_sitl_sih.tar.gz").is_file(), reason=f"no PX4 SITL bundle at {BUNDLE}"
)


def test_px4_swarm_is_ready_and_untouched(tmp_path: Path) -> None:
    """Three PX4 instances, just booted: the check waits for PX4's pre-arm bit (its EKF
    takes a few seconds), finds all three ready at their starts, reports the velocity
    gain fly would set (PX4's default 1.8), and PX4 never armed or left its mode."""
    log = tmp_path / "log"
    log.mkdir()
    data = variant(
        DEFAULT, tmp_path / "m.yaml", flight={"px4_params": PX4_TUNING}, vehicles={"count": 3}
    )
    opts = FlyOptions(log_dir=log, sitl="px4", px4_bundle=BUNDLE, live=False)
    outcome = asyncio.run(check(load_mission(data), data, opts))
    report = outcome.report
    assert report.ready, report.table()
    for v in report.verdicts:
        assert v.cells["system"] == f"{v.vehicle_id}/1 PX4" and v.cells["health"] == "ok"
        assert float(v.cells["position"].split(" m")[0]) < 1.0  # PX4's home is the start
        assert v.notes == ("MPC_XY_VEL_P_ACC will be set: now 1.8 → 4",)
    assert_only_questions(log / "flight.tlog")
    modes: dict[int, set[tuple[int, bool]]] = {}
    mlog = mavutil.mavlink_connection(str(log / "flight.tlog"))
    while (msg := mlog.recv_match(type="HEARTBEAT")) is not None:
        if msg.get_srcSystem() in (1, 2, 3) and msg.get_srcComponent() == 1:
            armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            modes.setdefault(msg.get_srcSystem(), set()).add((msg.custom_mode, armed))
    assert sorted(modes) == [1, 2, 3]
    assert all(len(seen) == 1 and not next(iter(seen))[1] for seen in modes.values()), modes
