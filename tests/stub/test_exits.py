"""The stub's ways out: every one writes the report, and none outlives its parent."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tests.ports import free_base_port

REPO = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(REPO)}


def stub_args(report: Path, *extra: str) -> list[str]:
    base = free_base_port(2)
    return [
        sys.executable, "-m", "sitl_stub", "--vehicles", "2", "--base-port", str(base),
        "--speed", "4", "--report", str(report), *extra,
    ]  # fmt: skip


def gone(pid: int) -> bool:
    """The process has exited (a zombie waiting for its reaper counts as exited)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")


def wait_gone(pid: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not gone(pid):
        assert time.monotonic() < deadline, f"process {pid} still running"
        time.sleep(0.05)  # polling another process's state, bounded by the deadline


def started(args: list[str], **kwargs: object) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, **kwargs
    )
    assert proc.stdout is not None
    assert "vehicles up" in proc.stdout.readline()
    return proc


def report_of(path: Path) -> dict:
    data = json.loads(path.read_text())
    assert [v["sysid"] for v in data["vehicles"]] == [1, 2]
    return data


@pytest.mark.parametrize(("sig", "why"), [(signal.SIGTERM, "SIGTERM"), (signal.SIGINT, "SIGINT")])
def test_a_signal_writes_the_report_and_says_so(tmp_path: Path, sig: int, why: str) -> None:
    report = tmp_path / "r.json"
    proc = started(stub_args(report))
    proc.send_signal(sig)
    out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0
    assert report_of(report)["exit"] == why
    assert f"({why})" in out


def test_the_duration_writes_the_report(tmp_path: Path) -> None:
    report = tmp_path / "r.json"
    proc = subprocess.run(
        stub_args(report, "--duration", "1"), capture_output=True, text=True, env=ENV, timeout=30
    )
    assert proc.returncode == 0, proc.stderr
    data = report_of(report)
    assert data["exit"] == "duration" and data["sim_time"] >= 1.0


#: A parent that starts the stub as swarm-ctl does (stdin a pipe it holds, its own
#: session), prints the stub's pid, then waits to be killed.
PARENT = textwrap.dedent(
    """
    import subprocess, sys, time
    proc = subprocess.Popen(sys.argv[1:], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            start_new_session=True)
    proc.stdout.readline()
    print(proc.pid, flush=True)
    time.sleep(600)
    """
)


@pytest.mark.parametrize("stdin_watch", [True, False], ids=["both-watchdogs", "pdeathsig-only"])
def test_the_stub_dies_with_its_parent_and_still_reports(tmp_path: Path, stdin_watch: bool) -> None:
    """SIGKILL the parent: the stub stops within seconds and writes its report. Without
    the stdin pipe (inherited by someone else, say) PR_SET_PDEATHSIG alone suffices."""
    report = tmp_path / "r.json"
    code = PARENT if stdin_watch else PARENT.replace("stdin=subprocess.PIPE", "stdin=None")
    parent = subprocess.Popen(
        [sys.executable, "-c", code, *stub_args(report, "--parent-watch")],
        stdout=subprocess.PIPE,
        text=True,
        env=ENV,
        stdin=subprocess.DEVNULL,
    )
    assert parent.stdout is not None
    pid = int(parent.stdout.readline())
    try:
        parent.kill()
        parent.wait(10)
        wait_gone(pid, 10.0)
    finally:
        if not gone(pid):
            os.kill(pid, signal.SIGKILL)
    assert report_of(report)["exit"] == "parent died"


def test_an_internal_error_still_writes_the_report(tmp_path: Path) -> None:
    """A crash inside the simulation (here: a step that raises, injected into the stub's
    own process) stops the stub with exit 1, and the report says why."""
    report = tmp_path / "r.json"
    code = textwrap.dedent(
        f"""
        import sys
        from sitl_stub import cli, server
        def broken(self, advance):
            if self.sim_time > 0.5:
                raise RuntimeError("injected")
            original(self, advance)
        original, server.Stub.step = server.Stub.step, broken
        sys.exit(cli.main({stub_args(report)[3:]!r}))
        """
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=30
    )
    assert proc.returncode == 1
    assert "RuntimeError: injected" in proc.stderr
    assert report_of(report)["exit"] == "internal error: RuntimeError: injected"
