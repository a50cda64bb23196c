"""Real PX4 SITL (PX4's own SIH quadrotor, headless) as child processes, one per vehicle.

The backend beside :mod:`swarm_ctl.flight.embedded_stub` for ``fly --sitl px4``: it unpacks
a PX4 SITL bundle (``px4_sitl_sih.tar.gz``: PX4 built for SITL, ``bin/px4`` and ``etc/``) once
into ``<log>/px4/dist``, runs instance i in ``<log>/px4/instance_i`` with its home at the
vehicle's mission start position and ``PX4_SIM_SPEED_FACTOR`` the flight's ``--sitl-speed``
(SIH honours it, in lockstep), and stops every instance at the end (SIGTERM, then
SIGKILL), so their ULogs stay in the flight log (``<log>/px4/instance_i/log/``). The
single-instance steps (:func:`unpack`, :func:`spawn`, :func:`wait_ready`, :func:`stop`)
also serve the conformance suite and ``benchmarks/bench_px4.py``, which run one instance
on whichever index :func:`instance_ports_free` finds free.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import os
import signal
import socket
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
#: the UDP ports px4-rc.mavlink binds for instance i, each base + i: the API link (14580),
#: the GCS link (18570), the payload and gimbal links (14280, 13030), SIH's display (19450)
INSTANCE_BIND_BASES = (14580, 18570, 14280, 13030, 19450)
#: where each PX4 SITL instance's server listens (platforms/posix): one PX4 per instance
PX4_SOCKET_PREFIX = "/tmp/px4-sock-"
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


def unpack(bundle: Path, workdir: Path) -> Path:
    """The bundle's tarball unpacked once into ``workdir/dist`` (as up.sh does)."""
    dist = workdir / "dist"
    if not (dist / "bin" / "px4").is_file():
        dist.mkdir(parents=True, exist_ok=True)
        with tarfile.open(bundle / TARBALL) as tar:
            tar.extractall(dist, filter="tar")
    return dist


def _server_running(index: int) -> bool:
    """A PX4 already runs as instance ``index``: its server socket answers (PX4 refuses a
    second one, "PX4 server already running for instance i"; a stale file does not answer)."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.connect(f"{PX4_SOCKET_PREFIX}{index}")
        return True
    except OSError:
        return False
    finally:
        sock.close()


def instance_ports_free(index: int) -> bool:
    """Whether instance ``index`` could start here now: no PX4 runs as that instance, and
    the UDP ports PX4 binds for it (:data:`INSTANCE_BIND_BASES`) and its API link's
    ground-station port are all free."""
    if _server_running(index):
        return False
    ports = [base + index for base in (*INSTANCE_BIND_BASES, SITL_BASE_PORT)]
    socks: list[socket.socket] = []
    try:
        for port in ports:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(sock)
            sock.bind(("0.0.0.0", port))
        return True
    except OSError:
        return False
    finally:
        for sock in socks:
            sock.close()


async def spawn(
    dist: Path,
    folder: Path,
    index: int,
    home: tuple[float, float, float],
    speed: float = 1.0,
) -> asyncio.subprocess.Process:
    """PX4 instance ``index`` (system id index+1, API link to 14540+index) running SIH in
    ``folder``, homed at ``home``, its clock at ``speed`` × the wall
    (PX4_SIM_SPEED_FACTOR); its output goes to ``folder/out.log`` and ``err.log``."""
    folder.mkdir(parents=True, exist_ok=True)
    env = {
        **os.environ,
        "PX4_SYS_AUTOSTART": "10040",
        "PX4_SIMULATOR": "sihsim",
        "PX4_SIM_MODEL": "sihsim_quadx",
        "PX4_HOME_LAT": f"{home[0]:.9f}",
        "PX4_HOME_LON": f"{home[1]:.9f}",
        "PX4_HOME_ALT": f"{home[2]:.3f}",
        "PX4_SIM_SPEED_FACTOR": f"{speed:g}",
    }
    with open(folder / "out.log", "wb") as out, open(folder / "err.log", "wb") as err:
        proc = await asyncio.create_subprocess_exec(
            str(dist / "bin" / "px4"),
            "-d",
            "-i",
            str(index),
            str(dist / "etc"),
            cwd=folder,
            env=env,
            stdin=asyncio.subprocess.DEVNULL,
            stdout=out,
            stderr=err,
            start_new_session=True,  # our Ctrl-C is ours; we stop them after landing
            preexec_fn=_die_with_parent,
        )
    (folder / "px4.pid").write_text(f"{proc.pid}\n")
    return proc


async def wait_ready(
    instances: list[tuple[Path, asyncio.subprocess.Process]], timeout: float = READY_TIMEOUT
) -> None:
    """Until every instance's startup script has finished (or one has died)."""
    deadline = time.monotonic() + timeout
    pending = dict(enumerate(instances))
    while pending:
        for i, (folder, proc) in list(pending.items()):
            if _READY_LINE in (folder / "out.log").read_bytes():
                del pending[i]
            elif proc.returncode is not None:
                raise Px4Error(f"PX4 instance {i} exited at start: {_last_line(folder)}")
        if pending and time.monotonic() > deadline:
            raise Px4Error(f"PX4 instances {sorted(pending)} not up in {timeout:g} s")
        if pending:
            await asyncio.sleep(0.1)  # polling the log files, bounded by the deadline


def _last_line(folder: Path) -> str:
    for name in ("err.log", "out.log"):
        lines = (folder / name).read_text(errors="replace").splitlines()
        if lines:
            return lines[-1].strip()
    return "no output"


async def stop(procs: list[asyncio.subprocess.Process]) -> None:
    """SIGTERM every instance (PX4 closes its ULog), SIGKILL what outlives the grace."""
    alive = [p for p in procs if p.returncode is None]  # their groups still exist
    for proc in alive:
        _signal_group(proc, signal.SIGTERM)
    waits = [asyncio.wait_for(p.wait(), STOP_GRACE) for p in alive]
    results = await asyncio.gather(*waits, return_exceptions=True)
    for proc, res in zip(alive, results, strict=True):
        if isinstance(res, BaseException):
            _signal_group(proc, signal.SIGKILL)
            await proc.wait()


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

    def _last_line(self, index: int) -> str:
        return _last_line(self.instance_dir(index))

    async def __aenter__(self) -> Px4Sitl:
        try:
            dist = unpack(self.bundle, self.workdir)
            for i, home in enumerate(instance_homes(self.mission)):
                self.procs.append(await spawn(dist, self.instance_dir(i), i, home, self.speed))
            folders = [self.instance_dir(i) for i in range(len(self.procs))]
            await wait_ready(list(zip(folders, self.procs, strict=True)))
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
        await stop(self.procs)


def _signal_group(proc: asyncio.subprocess.Process, sig: signal.Signals) -> None:
    """Signal the instance's whole process group (it leads its own session), so that
    nothing its startup script started outlives it; only while the leader is unreaped."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, sig)
