"""The stub behaves as PX4 SITL does toward a ground station: the same scripted checks,
run against both, observe the same things, except where the allow-list explains why not.

A regression on either side shows here: a stub change that breaks an imitated behaviour,
and a PX4 bundle that behaves differently from the one the stub was fitted to.
"""

from __future__ import annotations

import pytest

from tests.conformance.checks import CHECKS
from tests.conformance.conftest import TARGETS
from tests.conformance.differences import EXPLAINED
from tests.conformance.suite import TargetRun, compare

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]
MIN_REALTIME = 0.95  # PX4 SIH keeps 0.98 on this machine when it is not overloaded


@pytest.mark.parametrize("target", TARGETS)
def test_every_check_ran(runs: dict[str, TargetRun], target: str) -> None:
    """Each target went through every check and came back to rest after each."""
    run = runs[target]
    assert run.errors == {}
    assert set(run.observations) == {c.name for c in CHECKS}


@pytest.mark.parametrize("target", TARGETS)
def test_target_kept_real_time(runs: dict[str, TargetRun], target: str) -> None:
    """The vehicle's clock kept up with the wall's: the timings it showed are its own,
    not the machine's load (a failure here explains the timing differences)."""
    assert runs[target].realtime_factor >= MIN_REALTIME


@pytest.mark.parametrize("check", [c.name for c in CHECKS])
def test_stub_observes_as_px4(runs: dict[str, TargetRun], check: str) -> None:
    """Every observation of the check matches between the stub and PX4, unless the
    allow-list explains the difference; an explained one that matches again must leave
    the list (the stub or PX4 changed: the explanation is stale)."""
    rows = [r for r in compare(runs["stub"], runs["px4"]) if r.check == check]
    assert rows, f"{check}: nothing observed"
    unexplained = [
        f"{r.key}: stub {r.stub} | PX4 {r.px4}" for r in rows if not r.match and not r.explained
    ]
    stale = [r.key for r in rows if r.match and r.explained]
    assert not unexplained, "\n".join(unexplained)
    assert not stale, f"explained as different but matching now: {stale}"


def test_every_explanation_names_an_observation(runs: dict[str, TargetRun]) -> None:
    """The allow-list holds no entry for an observation no check makes."""
    keys = {(r.check, r.key) for r in compare(runs["stub"], runs["px4"])}
    assert set(EXPLAINED) <= keys, set(EXPLAINED) - keys
