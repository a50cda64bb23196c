"""The two vehicles the conformance checks run against: the bundled stub and real PX4.

Both run as child processes that send their API link to a UDP port the suite's
:class:`~tests.conformance.client.Client` listens on, so the checks see them exactly
alike. PX4 is one headless SIH instance from the PX4 SITL bundle (instance index chosen
among those whose fixed ports are free on this machine, so another PX4 running here is
left alone); the stub is ``python -m sitl_stub`` with one vehicle, in real time.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import sys
from dataclasses import dataclass, field
from pathlib import Path

from swarm_ctl.flight import px4_sitl
from swarm_ctl.mavlink.links import SITL_BASE_PORT
from tests.ports import free_base_port

ROOT = Path(__file__).resolve().parents[2]
#: PX4's default SITL home (``PX4_HOME_*`` unset), the stub's default home too
HOME = (47.397742, 8.545594, 488.0)
STUB_STOP_GRACE = 5.0  # s between SIGTERM and SIGKILL for the stub


def px4_bundle() -> Path | None:
    """The PX4 SITL bundle: ``$SWARM_CTL_PX4_BUNDLE``, else ``<repo>/../shared/px4-sitl``."""
    env = os.environ.get(px4_sitl.BUNDLE_ENV)
    folder = Path(env) if env else ROOT.parent / "shared" / "px4-sitl"
    return folder if (folder / px4_sitl.TARBALL).is_file() else None


class TargetError(Exception):
    """A target that could not be started."""


@dataclass
class StubTarget:
    """``sitl-stub`` with one vehicle in real time, sending to a free port."""

    workdir: Path
    name: str = "stub"
    port: int = 0
    proc: asyncio.subprocess.Process | None = None

    def reserve(self) -> int:
        self.port = free_base_port(1, host="127.0.0.1")
        return self.port

    async def start(self) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        with open(self.workdir / "stub.log", "wb") as log:
            self.proc = await asyncio.create_subprocess_exec(
                sys.executable,
                "-m",
                "sitl_stub",
                "--vehicles",
                "1",
                "--base-port",
                str(self.port),
                cwd=ROOT,
                env={**os.environ, "PYTHONPATH": str(ROOT)},
                stdin=asyncio.subprocess.DEVNULL,
                stdout=log,
                stderr=asyncio.subprocess.STDOUT,
            )

    async def stop(self) -> None:
        proc = self.proc
        if proc is None or proc.returncode is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGTERM)
        try:
            await asyncio.wait_for(proc.wait(), STUB_STOP_GRACE)
        except TimeoutError:
            proc.kill()
            await proc.wait()


@dataclass
class Px4Target:
    """One PX4 SIH instance from the bundle, on the first instance index that is free."""

    workdir: Path
    bundle: Path
    name: str = "px4"
    port: int = 0
    index: int = -1
    procs: list[asyncio.subprocess.Process] = field(default_factory=list)

    def reserve(self) -> int:
        """Pick an instance whose ports are free; the client then binds 14540+index."""
        for index in range(px4_sitl.MAX_VEHICLES):
            if px4_sitl.instance_ports_free(index):
                self.index = index
                self.port = SITL_BASE_PORT + index
                return self.port
        raise TargetError("every PX4 SITL instance's ports are in use on this machine")

    async def start(self) -> None:
        dist = px4_sitl.unpack(self.bundle, self.workdir)
        folder = self.workdir / f"instance_{self.index}"
        self.procs.append(await px4_sitl.spawn(dist, folder, self.index, HOME))
        try:
            await px4_sitl.wait_ready([(folder, self.procs[0])])
        except px4_sitl.Px4Error as exc:
            raise TargetError(str(exc)) from exc

    async def stop(self) -> None:
        await px4_sitl.stop(self.procs)


Target = StubTarget | Px4Target
