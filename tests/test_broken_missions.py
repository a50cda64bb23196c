"""Every broken mission in tests/missions/broken/ is refused with one clear line.

Each file's first line is ``# expect: FRAGMENT``, the part of the error line that
names the field and the problem. ``swarm-ctl validate`` (and ``fly``, which validates
before it starts anything) must exit 2 with lines ``FILE: field: problem`` on stderr,
one of them holding the fragment, and never a traceback.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from swarm_ctl.cli import main
from swarm_ctl.flight.outcome import Exit

BROKEN = Path(__file__).resolve().parent / "missions" / "broken"
FILES = sorted(BROKEN.glob("*.yaml"))
KINDS = ("syntax", "type", "unknown", "geom", "mag", "ids", "links", "missing", "vehicles")


def expected(path: Path) -> str:
    first = path.read_text(encoding="utf-8").splitlines()[0]
    assert first.startswith("# expect: "), f"{path.name}: first line must be '# expect: ...'"
    return first.removeprefix("# expect: ")


def assert_refused(path: Path, code: int, stderr: str) -> None:
    """Exit 2, every line names the file, one names the field and problem expected."""
    assert code == Exit.BAD_INPUT, stderr
    assert "Traceback" not in stderr
    lines = stderr.strip().splitlines()
    assert lines, "no error line"
    assert all(line.startswith(f"{path}: ") for line in lines), lines
    fragment = expected(path)
    assert any(fragment in line for line in lines), (fragment, lines)


def test_the_collection_covers_every_kind_of_mistake() -> None:
    assert len(FILES) >= 40
    for kind in KINDS:
        assert any(p.name.startswith(f"{kind}_") for p in FILES), kind


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_validate_refuses_with_one_line_naming_file_and_field(path: Path) -> None:
    result = CliRunner().invoke(main, ["validate", str(path)])
    assert isinstance(result.exception, SystemExit), result.exception  # no other exception
    assert_refused(path, result.exit_code, result.stderr)
    assert result.stdout == ""


SAMPLE = ["syntax_duplicate_key", "mag_spacing", "geom_target_in_obstacle", "links_duplicate"]


@pytest.mark.parametrize("name", SAMPLE)
@pytest.mark.parametrize("command", ["validate", "fly"])
def test_the_real_command_refuses_before_starting_anything(
    tmp_path: Path, name: str, command: str
) -> None:
    """The installed entry point, in its own process: ``fly`` refuses the file before
    any stub, link or log exists."""
    path = BROKEN / f"{name}.yaml"
    log = tmp_path / "log"
    args = [sys.executable, "-m", "swarm_ctl.cli", command, str(path)]
    if command == "fly":
        args += ["--log", str(log), "--no-live"]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=60)
    assert_refused(path, proc.returncode, proc.stderr)
    assert not log.exists()


def test_simulate_refuses_a_followed_target_in_one_line(tmp_path: Path) -> None:
    """A live target has nothing to follow in the simulator: one line, exit 2."""
    path = tmp_path / "follow.yaml"
    text = (BROKEN / "geom_target_in_obstacle.yaml").read_text(encoding="utf-8")
    text = text.replace(
        "  position: [100, 50]\n", '  follow: {link: "udpin://127.0.0.1:15999", system_id: 42}\n'
    )
    text = text.replace("obstacles:\n- circle:\n    center: [100, 50]\n    radius: 10", "")
    path.write_text(text, encoding="utf-8")
    result = CliRunner().invoke(main, ["simulate", str(path), "--out", str(tmp_path / "o")])
    assert isinstance(result.exception, SystemExit), result.exception
    assert result.exit_code == Exit.BAD_INPUT
    assert result.stderr.strip() == (
        f"{path}: target.follow: simulate has no live target to follow (give it a track or a "
        "velocity to simulate; swarm-ctl fly follows it)"
    )
