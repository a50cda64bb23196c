"""Which of a mission's links the bundled stub can serve (``fly --sitl stub``), and the
one-line refusals for those it cannot, or for PX4 SITL with links."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from swarm_ctl.flight.embedded_stub import StubError, StubOptions, wiring_for
from swarm_ctl.flight.outcome import Exit
from swarm_ctl.mavlink.links import parse_link, px4_sitl_link

ROOT = Path(__file__).resolve().parents[2]


def links(*urls: str) -> list:
    return [parse_link(url) for url in urls]


def test_one_port_for_all_is_the_shared_port() -> None:
    o = wiring_for(links(*["udpin://0.0.0.0:14550"] * 4), StubOptions(base_port=14540))
    assert o.wiring_args() == ["--shared-port", "14550"]


def test_a_port_each_is_the_base_port() -> None:
    o = wiring_for(links("udpin://127.0.0.1:20000", "udpin://127.0.0.1:20001"), StubOptions())
    assert o.wiring_args() == ["--base-port", "20000"]


def test_px4_sitl_ports_are_the_px4_scheme() -> None:
    given = [px4_sitl_link(i, 21000) for i in range(12)]
    assert [link.port for link in given[8:]] == [21008, 21009, 21009, 21009]
    o = wiring_for(given, StubOptions())
    assert o.wiring_args() == ["--base-port", "21000", "--px4-ports"]


@pytest.mark.parametrize(
    ("urls", "why"),
    [
        (["udpout://10.0.0.2:14540", "udpout://10.0.0.2:14541"], "udpin links on this machine"),
        (["udpin://10.0.0.5:14550"] * 2, "not udpin://10.0.0.5:14550"),
        (["udpin://0.0.0.0:14540", "udpin://0.0.0.0:14545"], r"ports \[14540, 14545\]"),
    ],
)
def test_links_the_stub_cannot_serve_are_refused(urls: list[str], why: str) -> None:
    with pytest.raises(StubError, match=why):
        wiring_for(links(*urls), StubOptions())


def _fly(tmp_path: Path, vehicles: dict, *args: str) -> subprocess.CompletedProcess[str]:
    data = yaml.safe_load((ROOT / "missions" / "line_formation.yaml").read_text())
    data["vehicles"] = vehicles
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data))
    return subprocess.run(
        [sys.executable, "-m", "swarm_ctl.cli", "fly", str(path), "--no-live", *args,
         "--log", str(tmp_path / "log")],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )  # fmt: skip


def test_fly_refuses_a_stub_it_cannot_wire_and_px4_with_links(tmp_path: Path) -> None:
    """One line naming the problem, exit 9 (nothing took off), before anything starts (no
    log directory)."""
    region = {"x": [0, 30], "y": [0, 30], "seed": 7}
    radio = {"count": 5, "start_region": region, "link": "udpout://10.0.0.2:14550"}
    out = _fly(tmp_path, radio, "--sitl", "stub")
    assert out.returncode == Exit.NOT_STARTED and "Traceback" not in out.stderr
    assert (
        out.stderr.strip()
        .splitlines()[-1]
        .endswith(
            "the bundled stub serves udpin links on this machine only (its vehicles send to "
            "127.0.0.1), not udpout://10.0.0.2:14550"
        )
    )
    out = _fly(tmp_path, radio, "--sitl", "px4", "--px4-bundle", str(tmp_path))
    assert out.returncode == Exit.NOT_STARTED and "Traceback" not in out.stderr
    assert (
        out.stderr.strip()
        .splitlines()[-1]
        .endswith("--sitl px4 starts PX4 SITL for a mission that names no links")
    )
    assert not (tmp_path / "log").exists()
