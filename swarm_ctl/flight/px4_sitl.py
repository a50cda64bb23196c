"""Real PX4 SITL (PX4's own SIH quadrotor, headless) as child processes, one per vehicle.

The backend beside :mod:`swarm_ctl.flight.embedded_stub` for ``fly --sitl px4``: it unpacks
a PX4 SITL bundle (``px4_sitl_sih.tar.gz``: PX4 built for SITL, ``bin/px4`` and ``etc/``) once
into ``<log>/px4/dist``, runs instance i in ``<log>/px4/instance_i`` with its home at the
vehicle's mission start position and ``PX4_SIM_SPEED_FACTOR`` the flight's ``--sitl-speed``
(SIH honours it, in lockstep), and stops every instance at the end (SIGTERM, then
SIGKILL), so their ULogs stay in the flight log (``<log>/px4/instance_i/log/``).
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import os
import signal
import tarfile
import time
from collections.abc import Callable
from pathlib import Path

from swarm_ctl.mavlink.geo import MapProjection
from swarm_ctl.mavlink.links import SITL_BASE_PORT, Link, px4_sitl_link
from swarm_ctl.mission import Mission

TARBALL = "px4_sitl_sih.tar.gz"
BUNDLE_ENV = "SWARM_CTL_PX4_BUNDLE"
#: Instances 9 and above share 14549 (px4-rc.mavlink), which the controller serves; more
#: than ten have not been flown against real PX4 here
MAX_VEHICLES = 10
READY_TIMEOUT = 30.0  # wall s for every instance's startup script
STOP_GRACE = 10.0  # wall s between SIGTERM and SIGKILL
_READY_LINE = b"Startup script returned successfully"
_PR_SET_PDEATHSIG = 1


class Px4Error(Exception):
    """No bundle, too many vehicles, or an instance that did not start."""


def find_bundle(given: Path | None) -> Path:
    """The bundle folder: ``given``, else ``$SWARM_CTL_PX4_BUNDLE``; it must hold the tarball."""
    env = os.environ.get(BUNDLE_ENV)
    folder = given if given is not None else (Path(env) if env else None)
    if folder is None:
        raise Px4Error(
            f"no PX4 bundle: give --px4-bundle DIR or set {BUNDLE_ENV} (a folder with {TARBALL})"
        )
    if not (folder / TARBALL).is_file():
        raise Px4Error(f"no PX4 bundle: {folder / TARBALL} not found")
    return folder


def instance_homes(mission: Mission) -> list[tuple[float, float, float]]:
    """Each vehicle's PX4 home: its start (x east, y north) reprojected around the
    mission's home by the controller's own projection (PX4's), at the home's altitude."""
    home = mission.home
    proj = MapProjection(home.lat, home.lon)
    return [(*proj.reproject(float(y), float(x)), home.alt) for x, y in mission.start_positions()]


def px4_links(mission: Mission) -> list[Link]:
    """PX4 SITL's API links: instance i sends to 127.0.0.1:14540+i (14549 past 9)."""
    return [px4_sitl_link(i, SITL_BASE_PORT) for i in range(mission.vehicles.n)]


def check_mission(mission: Mission) -> None:
    """Refuse what PX4 SITL cannot be: more than ten vehicles, or other system ids."""
    n = mission.vehicles.n
    if n > MAX_VEHICLES:
        raise Px4Error(
            f"PX4 SITL flies at most {MAX_VEHICLES} vehicles here (more, which share PX4's "
            f"port 14549, have not been flown against real PX4 yet); the mission has {n}"
        )
    if list(mission.system_ids()) != list(range(1, n + 1)):
        raise Px4Error("PX4 SITL instance i has system id i+1: the mission's ids must be 1..n")


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM it if the controller dies (even by SIGKILL)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


class Px4Sitl:
    """Async context manager running one PX4 SIH instance per mission vehicle."""

    def __init__(self, mission: Mission, log_dir: Path, bundle: Path, speed: float = 1.0) -> None:
        check_mission(mission)
        self.mission = mission
        self.bundle = bundle
        #: PX4_SIM_SPEED_FACTOR: SIH's lockstep loop runs PX4's clock this many times
        #: faster than the wall (simulator_sih/sih.cpp; it reaches a little less)
        self.speed = speed
        self.workdir = log_dir / "px4"
        self.procs: list[asyncio.subprocess.Process] = []
        self._stopping = False
        self._watcher: asyncio.Task[None] | None = None

    def instance_dir(self, index: int) -> Path:
        return self.workdir / f"instance_{index}"

    def _unpack(self) -> Path:
        """The bundle's tarball unpacked once into this work folder (as up.sh does)."""
        dist = self.workdir / "dist"
        if not (dist / "bin" / "px4").is_file():
            dist.mkdir(parents=True, exist_ok=True)
            with tarfile.open(self.bundle / TARBALL) as tar:
                tar.extractall(dist, filter="tar")
        return dist

    async def _spawn(self, dist: Path, index: int, home: tuple[float, float, float]) -> None:
        d = self.instance_dir(index)
        d.mkdir(parents=True, exist_ok=True)
        env = {
            **os.environ,
            "PX4_SYS_AUTOSTART": "10040",
            "PX4_SIMULATOR": "sihsim",
            "PX4_SIM_MODEL": "sihsim_quadx",
            "PX4_HOME_LAT": f"{home[0]:.9f}",
            "PX4_HOME_LON": f"{home[1]:.9f}",
            "PX4_HOME_ALT": f"{home[2]:.3f}",
            "PX4_SIM_SPEED_FACTOR": f"{self.speed:g}",
        }
        with open(d / "out.log", "wb") as out, open(d / "err.log", "wb") as err:
            proc = await asyncio.create_subprocess_exec(
                str(dist / "bin" / "px4"),
                "-d",
                "-i",
                str(index),
                str(dist / "etc"),
                cwd=d,
                env=env,
                stdin=asyncio.subprocess.DEVNULL,
                stdout=out,
                stderr=err,
                start_new_session=True,  # our Ctrl-C is ours; we stop them after landing
                preexec_fn=_die_with_parent,
            )
        self.procs.append(proc)
        (d / "px4.pid").write_text(f"{proc.pid}\n")

    async def _wait_ready(self) -> None:
        """Until every instance's startup script has finished (or one has died)."""
        deadline = time.monotonic() + READY_TIMEOUT
        pending = set(range(len(self.procs)))
        while pending:
            for i in list(pending):
                if _READY_LINE in (self.instance_dir(i) / "out.log").read_bytes():
                    pending.discard(i)
                elif self.procs[i].returncode is not None:
                    raise Px4Error(f"PX4 instance {i} exited at start: {self._last_line(i)}")
            if pending and time.monotonic() > deadline:
                raise Px4Error(f"PX4 instances {sorted(pending)} not up in {READY_TIMEOUT:g} s")
            if pending:
                await asyncio.sleep(0.1)  # polling the log files, bounded by the deadline

    def _last_line(self, index: int) -> str:
        for name in ("err.log", "out.log"):
            lines = (self.instance_dir(index) / name).read_text(errors="replace").splitlines()
            if lines:
                return lines[-1].strip()
        return "no output"

    async def __aenter__(self) -> Px4Sitl:
        try:
            dist = self._unpack()
            for i, home in enumerate(instance_homes(self.mission)):
                await self._spawn(dist, i, home)
            await self._wait_ready()
        except BaseException:
            await self.stop()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    def watch(self, on_death: Callable[[str, bool], None]) -> None:
        """Call ``on_death(reason, False)`` for each instance that exits before :meth:`stop`
        asks it to: one instance is one vehicle, the flight goes on without it."""
        procs = list(self.procs)

        async def wait() -> None:
            waits = {asyncio.ensure_future(p.wait()): i for i, p in enumerate(procs)}
            pending = set(waits)
            try:
                while pending and not self._stopping:
                    done, pending = await asyncio.wait(pending, return_when=asyncio.FIRST_COMPLETED)
                    for i in sorted(waits[w] for w in done):
                        if not self._stopping:
                            on_death(self._death(i, procs[i].returncode), False)
            finally:
                for w in waits:
                    w.cancel()

        self._watcher = asyncio.create_task(wait(), name="px4-watch")

    def _death(self, i: int, code: int | None) -> str:
        vehicle = self.mission.vehicle_ids()[i]
        return (
            f"PX4 instance {i} (vehicle {vehicle}) died mid-flight (exit {code}): "
            f"{self._last_line(i)}"
        )

    async def stop(self) -> None:
        """SIGTERM every instance (PX4 closes its ULog), SIGKILL what outlives the grace."""
        self._stopping = True
        if self._watcher is not None:
            self._watcher.cancel()
        alive = [p for p in self.procs if p.returncode is None]  # their groups still exist
        for proc in alive:
            _signal_group(proc, signal.SIGTERM)
        waits = [asyncio.wait_for(p.wait(), STOP_GRACE) for p in alive]
        results = await asyncio.gather(*waits, return_exceptions=True)
        for proc, res in zip(alive, results, strict=True):
            if isinstance(res, BaseException):
                _signal_group(proc, signal.SIGKILL)
                await proc.wait()


def _signal_group(proc: asyncio.subprocess.Process, sig: signal.Signals) -> None:
    """Signal the instance's whole process group (it leads its own session), so that
    nothing its startup script started outlives it; only while the leader is unreaped."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, sig)
