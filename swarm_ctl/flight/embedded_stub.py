"""The bundled SITL stub as a child process, for missions that name no links (or, with
``fly --sitl stub``, links the stub can serve: :func:`wiring_for`).

``swarm-ctl fly`` writes the mission's resolved start positions to a small YAML file
(the stub reads only ``home``, ``vehicles``, ``obstacles`` and ``safety_radius``) and
passes the mission's ``simulation`` noise, estimator resets and wind as flags,
starts ``python -m sitl_stub`` with it, waits for the stub's "up" line on stdout and
stops it with SIGTERM at the end, so the stub writes its ground-truth report.

The stub never outlives us: it runs with ``--parent-watch`` and its stdin is a pipe we
hold, so even a SIGKILLed controller takes it down (and it still writes its report).
A stub that dies while the vehicles fly is told to :meth:`EmbeddedStub.watch`'s caller.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import signal
import sys
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from swarm_ctl.mavlink.links import SITL_BASE_PORT, Link, px4_sitl_link
from swarm_ctl.mission import Mission

READY_TIMEOUT = 30.0  # wall seconds for the stub to bind its sockets


class StubError(Exception):
    """The bundled stub did not start, died, or cannot serve the mission's links."""


@dataclass
class StubOptions:
    """How to run the bundled stub."""

    speed: float = 1.0
    base_port: int = SITL_BASE_PORT
    seed: int = 0
    extra_args: list[str] = field(default_factory=list)  # fault injection, rates
    shared_port: int | None = None  # every vehicle sends to this port (one shared link)
    px4_ports: bool = False  # PX4 SITL's ports: base + i, every vehicle past 9 to base + 9
    #: the stub's vehicles start with this signing key (the file, never the key, is
    #: passed: the stub reads it itself)
    signing_key_file: Path | None = None

    def wiring_args(self) -> list[str]:
        """The stub's arguments for where its vehicles send."""
        if self.shared_port is not None:
            return ["--shared-port", str(self.shared_port)]
        return ["--base-port", str(self.base_port)] + (["--px4-ports"] if self.px4_ports else [])


#: Where the stub's vehicles send: 127.0.0.1, so it serves udpin links of this machine.
_STUB_SERVES_HOSTS = ("0.0.0.0", "127.0.0.1", "localhost")


def wiring_for(links: list[Link], options: StubOptions) -> StubOptions:
    """``options`` wired so the stub's vehicle i sends to ``links[i]``: one port for
    all (``--shared-port``), PX4 SITL's ports or base + i. The links must be udpin on
    this machine; StubError says why the stub cannot serve them otherwise."""
    for link in links:
        if link.kind != "udpin" or link.host not in _STUB_SERVES_HOSTS:
            raise StubError(
                f"the bundled stub serves udpin links on this machine only (its vehicles "
                f"send to 127.0.0.1), not {link}"
            )
    ports = [link.port for link in links]
    base = ports[0]
    if len(set(ports)) == 1 and len(ports) > 1:
        return replace(options, shared_port=base, px4_ports=False)
    if ports == [base + i for i in range(len(ports))]:
        return replace(options, base_port=base, shared_port=None, px4_ports=False)
    if ports == [px4_sitl_link(i, base).port for i in range(len(ports))]:
        return replace(options, base_port=base, shared_port=None, px4_ports=True)
    raise StubError(
        "the bundled stub wires its vehicles to one port for all, to base + i, or as PX4 "
        f"SITL (base + i, then base + 9): the mission's ports {ports} are none of these"
    )


def resolved_mission(mission: Mission) -> dict[str, Any]:
    """The keys the stub reads, with start positions made explicit."""
    starts = mission.start_positions()
    obstacles: list[dict[str, Any]] = []
    for o in mission.obstacles:
        if o.circle is not None:
            obstacles.append(
                {"circle": {"center": list(o.circle.center), "radius": o.circle.radius}}
            )
        elif o.polyline is not None:
            obstacles.append({"polyline": {"points": [list(p) for p in o.polyline.points]}})
    return {
        "name": mission.name,
        "home": mission.home.model_dump(),
        "vehicles": {
            "list": [
                {"id": system_id, "start": [float(x), float(y)]}  # the stub's id: system id
                for system_id, (x, y) in zip(mission.system_ids(), starts, strict=True)
            ]
        },
        "obstacles": obstacles,
        "safety_radius": mission.safety_radius,
    }


class EmbeddedStub:
    """Async context manager running ``sitl_stub`` for a mission."""

    def __init__(self, mission: Mission, workdir: Path, options: StubOptions) -> None:
        self.mission = mission
        self.workdir = workdir
        self.options = options
        self.report_path = workdir / "stub_report.json"
        self.proc: asyncio.subprocess.Process | None = None
        self.ready_line = ""
        self._stopping = False
        self._watcher: asyncio.Task[None] | None = None

    def command(self) -> list[str]:
        path = self.workdir / "stub_mission.yaml"
        path.write_text(yaml.safe_dump(resolved_mission(self.mission), sort_keys=False))
        o = self.options
        return [
            sys.executable,
            "-m",
            "sitl_stub",
            "--mission",
            str(path),
            *o.wiring_args(),
            "--speed",
            str(o.speed),
            "--seed",
            str(o.seed),
            "--report",
            str(self.report_path),
            # the stub steps (and caps every stream) once per tick: keep the tick at
            # 10 ms of *vehicle* time so its physics and rates do not depend on speed
            "--tick",
            f"{max(0.0005, 0.01 / max(o.speed, 1.0)):.6f}",
            *(["--signing-key-file", str(o.signing_key_file)] if o.signing_key_file else []),
            "--parent-watch",
            # the mission's noise, estimator resets and wind (before extra_args, which
            # may override them: the stub takes the last of a flag)
            *self.mission.simulation.stub_args(),
            *o.extra_args,
        ]

    async def __aenter__(self) -> EmbeddedStub:
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.proc = await asyncio.create_subprocess_exec(
            *self.command(),
            stdin=asyncio.subprocess.PIPE,  # held open: its EOF tells the stub we died
            stdout=asyncio.subprocess.PIPE,
            stderr=open(self.workdir / "stub_stderr.log", "wb"),  # noqa: SIM115
            start_new_session=True,  # our Ctrl-C is ours to handle; we stop it after landing
        )
        (self.workdir / "stub.pid").write_text(f"{self.proc.pid}\n")
        assert self.proc.stdout is not None
        try:
            line = await asyncio.wait_for(self.proc.stdout.readline(), READY_TIMEOUT)
        except TimeoutError:
            await self.stop()
            raise StubError(f"sitl stub did not come up within {READY_TIMEOUT:g} s") from None
        if not line:
            await self.stop()
            raise StubError(f"sitl stub exited at start: {self.last_error()}")
        self.ready_line = line.decode(errors="replace").strip()
        return self

    def last_error(self) -> str:
        """The last line the stub wrote to its stderr, or "no output"."""
        try:
            err = (self.workdir / "stub_stderr.log").read_text(errors="replace").strip()
        except OSError:
            return "no output"
        return err.splitlines()[-1] if err else "no output"

    def watch(self, on_death: Callable[[str, bool], None]) -> None:
        """Call ``on_death(reason, True)`` if the stub exits before :meth:`stop` asks it
        to: every vehicle went with it, the flight must end."""
        proc = self.proc
        assert proc is not None, "watch a started stub"

        async def wait() -> None:
            code = await proc.wait()
            if not self._stopping:
                on_death(f"sitl stub died mid-flight (exit {code}): {self.last_error()}", True)

        self._watcher = asyncio.create_task(wait(), name="stub-watch")

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    async def stop(self) -> None:
        """SIGTERM, then wait (the stub writes its report); SIGKILL if it hangs."""
        self._stopping = True
        if self._watcher is not None:
            self._watcher.cancel()
        proc = self.proc
        if proc is None or proc.returncode is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGTERM)
        try:
            await asyncio.wait_for(proc.wait(), 10.0)
        except TimeoutError:
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            await proc.wait()

    def report(self) -> dict[str, Any] | None:
        """The stub's ground-truth report, once it has stopped."""
        try:
            data: dict[str, Any] = json.loads(self.report_path.read_text())
        except (OSError, ValueError):
            return None
        return data
