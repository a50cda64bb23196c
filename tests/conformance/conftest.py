"""The conformance run shared by the tests of this folder: every check, once, on the stub
and on one PX4 SITL instance at once (about four minutes; PX4 runs in real time)."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from swarm_ctl.flight.px4_sitl import BUNDLE_ENV, TARBALL
from tests.conformance.suite import TargetRun, run_both
from tests.conformance.targets import px4_bundle

TARGETS = ("stub", "px4")


def bundle_or_skip() -> Path:
    bundle = px4_bundle()
    if bundle is None:
        pytest.skip(
            f"no PX4 SITL bundle: set {BUNDLE_ENV} to a folder with {TARBALL} "
            "(px4-sitl's build.sh builds it from PX4-Autopilot)"
        )
    return bundle


@pytest.fixture(scope="session")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, TargetRun]:
    """Each target's observations, by target name."""
    bundle = bundle_or_skip()
    workdir = tmp_path_factory.mktemp("conformance")
    stub, px4 = asyncio.run(run_both(workdir, bundle))
    return {stub.name: stub, px4.name: px4}
