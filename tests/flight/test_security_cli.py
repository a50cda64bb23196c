"""The signing key on the command line and in a mission: where it is looked for, and the
one-line refusals of a key file that cannot be used (before anything starts)."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from swarm_ctl.flight.outcome import Exit
from swarm_ctl.mission import MissionError, load_mission

ROOT = Path(__file__).resolve().parents[2]
SECRET = hashlib.sha256(b"cli test key").digest()


def _mission(tmp_path: Path, **security: str) -> Path:
    data = yaml.safe_load((ROOT / "missions" / "line_formation.yaml").read_text())
    if security:
        data["security"] = security
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _key(tmp_path: Path, mode: int) -> Path:
    path = tmp_path / "swarm.key"
    path.write_text(SECRET.hex() + "\n")
    path.chmod(mode)
    return path


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarm_ctl.cli", *args],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )  # fmt: skip


def test_a_mission_names_its_key_file_relative_to_itself(tmp_path: Path) -> None:
    path = _mission(tmp_path, signing_key_file="swarm.key")
    assert load_mission(path).security.signing_key_file == str(tmp_path / "swarm.key")
    absolute = _mission(tmp_path, signing_key_file="/etc/swarm/swarm.key")
    assert load_mission(absolute).security.signing_key_file == "/etc/swarm/swarm.key"
    empty = _mission(tmp_path, signing_key_file="")
    with pytest.raises(MissionError) as exc:
        load_mission(empty)
    assert exc.value.problems == [
        f"{empty}: security.signing_key_file: String should have at least 1 character"
    ]


def test_a_world_readable_key_in_the_mission_is_refused_in_one_line(tmp_path: Path) -> None:
    """Exit 2, one line naming the mission, the field and the key file, nothing started."""
    key = _key(tmp_path, 0o644)
    path = _mission(tmp_path, signing_key_file=key.name)
    out = _run("fly", str(path), "--no-live", "--log", str(tmp_path / "log"))
    assert out.returncode == Exit.BAD_INPUT and "Traceback" not in out.stderr
    assert out.stderr.strip().splitlines() == [
        f"{path}: security.signing_key_file: {key}: permissions 0644 are too open, the "
        f"signing key must be private to its owner (chmod 600 {key})"
    ]
    assert not (tmp_path / "log").exists() and SECRET.hex() not in out.stderr + out.stdout


def test_the_option_overrides_the_mission_and_says_what_is_wrong(tmp_path: Path) -> None:
    path = _mission(tmp_path, signing_key_file="elsewhere.key")
    missing = tmp_path / "missing.key"
    for command in ("fly", "watch", "check"):
        live = [] if command == "check" else ["--no-live"]
        out = _run(command, str(path), *live, "--signing-key-file", str(missing))
        assert out.returncode == Exit.BAD_INPUT and "Traceback" not in out.stderr
        assert out.stderr.strip().splitlines() == [f"--signing-key-file: {missing}: no such file"]


def test_px4_sitl_with_a_key_is_refused_before_anything_starts(tmp_path: Path) -> None:
    key = _key(tmp_path, 0o600)
    out = _run(
        "fly", str(_mission(tmp_path)), "--no-live", "--sitl", "px4", "--px4-bundle",
        str(tmp_path), "--signing-key-file", str(key), "--log", str(tmp_path / "log"),
    )  # fmt: skip
    assert out.returncode == Exit.NOT_STARTED and "Traceback" not in out.stderr
    assert "--sitl px4 does not install a signing key in PX4 SITL" in out.stderr.splitlines()[-1]
    assert not (tmp_path / "log").exists()
