"""The PX4 SITL backend's choices that need no PX4: bundle lookup, refusals, homes."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarm_ctl.flight.fly import FlyOptions, _px4
from swarm_ctl.flight.px4_sitl import (
    BUNDLE_ENV,
    TARBALL,
    Px4Error,
    check_mission,
    find_bundle,
    instance_homes,
)
from swarm_ctl.mavlink.geo import MapProjection
from swarm_ctl.mission import load_mission
from tests.fly.conftest import ROOT, variant

DEFAULT = ROOT / "missions" / "line_formation.yaml"


def test_bundle_from_option_or_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / TARBALL).write_bytes(b"")
    monkeypatch.delenv(BUNDLE_ENV, raising=False)
    assert find_bundle(tmp_path) == tmp_path
    with pytest.raises(Px4Error, match=f"--px4-bundle DIR or set {BUNDLE_ENV}"):
        find_bundle(None)
    monkeypatch.setenv(BUNDLE_ENV, str(tmp_path))
    assert find_bundle(None) == tmp_path
    with pytest.raises(Px4Error, match=f"{tmp_path / 'x' / TARBALL} not found"):
        find_bundle(tmp_path / "x")


def test_more_than_ten_vehicles_refused(tmp_path: Path) -> None:
    path = variant(DEFAULT, tmp_path / "m.yaml", vehicles={"count": 11})
    with pytest.raises(Px4Error, match=r"at most 10 vehicles.*14549.*has 11"):
        check_mission(load_mission(path))


def test_px4_runs_at_the_sitl_speed_on_its_own_ports(tmp_path: Path) -> None:
    mission = load_mission(DEFAULT)
    (tmp_path / TARBALL).write_bytes(b"")

    def px4(speed: float | None = None, port: int = 14540) -> FlyOptions:
        return FlyOptions(tmp_path, speed, port, sitl="px4", px4_bundle=tmp_path)

    real_time = _px4(mission, px4())
    assert real_time is not None and real_time.speed == 1.0
    assert _px4(mission, FlyOptions(log_dir=tmp_path)) is None  # the stub
    fast = _px4(mission, px4(speed=2.0))  # PX4_SIM_SPEED_FACTOR, which SIH honours
    assert fast is not None and fast.speed == 2.0
    with pytest.raises(Px4Error, match="--base-port must be 14540"):
        _px4(mission, px4(port=15000))


def test_each_home_is_the_vehicles_start() -> None:
    """Projected back around the mission's home, PX4's home is the start (x east, y north)."""
    mission = load_mission(DEFAULT)
    proj = MapProjection(mission.home.lat, mission.home.lon)
    for (lat, lon, alt), (x, y) in zip(
        instance_homes(mission), mission.start_positions(), strict=True
    ):
        north, east = proj.project(lat, lon)
        assert (east, north) == pytest.approx((x, y), abs=1e-6)
        assert alt == mission.home.alt
