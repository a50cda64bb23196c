"""``sitl-stub``: run N simulated PX4 vehicles until Ctrl-C / SIGTERM, then report.

The report (``--report``) is written on every way out: a signal, the simulated
``--duration``, an internal error, and the death of the process that started the stub
(``--parent-watch``: its stdin closing, and on Linux PR_SET_PDEATHSIG), so a stub
started by a controller never outlives it and never takes its ground truth with it.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import ctypes
import gc
import json
import os
import signal
import stat
import sys
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from . import telemetry
from .environment import EnvironmentSpec, Noise, Resets, Wind, parse_model
from .faults import FaultPlan, parse_ack_drop, parse_at, parse_charge
from .geo import parse_home
from .links import API_BASE_PORT, GCS_PORT, PX4_GCS_BIND_BASE_PORT, PX4_LAST_OWN_PORT_INSTANCE
from .mission_file import MissionError, load
from .server import Stub, StubConfig
from .signing import read_key_file, wall_timestamp


def _typed(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """An argparse type that shows the parser's own message, not "invalid value"."""

    def convert(text: str) -> Any:
        try:
            return parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = parse.__name__
    return convert


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sitl-stub",
        description="MAVLink point-mass vehicles that behave like PX4 SITL toward a GCS.",
    )
    parser.add_argument("--vehicles", type=int, default=None, help="number of vehicles")
    parser.add_argument(
        "--base-port",
        type=int,
        default=API_BASE_PORT,
        help="vehicle i's API link sends to this + i",
    )
    wiring = parser.add_mutually_exclusive_group()
    wiring.add_argument(
        "--shared-port",
        type=int,
        default=None,
        metavar="P",
        help="every vehicle's API link sends to this one port (a radio, a router "
        "endpoint): one GCS link for all, told apart by system id",
    )
    wiring.add_argument(
        "--px4-ports",
        action="store_true",
        help="PX4 SITL's own ports: vehicle i sends to base + i up to i = 9, and every "
        "vehicle past 9 to base + 9 (14549), as px4-rc.mavlink does",
    )
    parser.add_argument(
        "--bind-base-port",
        type=int,
        default=0,
        help="vehicle i's API link binds this + i (default: an ephemeral port each)",
    )
    parser.add_argument(
        "--gcs-port",
        type=int,
        default=GCS_PORT,
        help=f"every vehicle's ground-station link sends here (default {GCS_PORT}, "
        "where QGroundControl listens) until a ground station talks to it",
    )
    parser.add_argument(
        "--gcs-bind-base-port",
        type=int,
        default=0,
        help="vehicle i's ground-station link binds this + i (PX4 SITL: "
        f"{PX4_GCS_BIND_BASE_PORT}; default: an ephemeral port each)",
    )
    parser.add_argument(
        "--no-gcs-link",
        action="store_true",
        help="no ground-station link: the API link only",
    )
    parser.add_argument(
        "--speed", type=float, default=1.0, help="simulated seconds per wall second"
    )
    parser.add_argument(
        "--home", type=parse_home, default=None, help="LAT,LON,ALT of the home point"
    )
    parser.add_argument(
        "--mission", type=Path, default=None, help="mission YAML (starts, obstacles)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed for every random choice")
    parser.add_argument(
        "--rates",
        choices=sorted(telemetry.PROFILES),
        default="onboard",
        help="telemetry rate profile (light: both links)",
    )
    parser.add_argument(
        "--rate",
        action="append",
        default=[],
        metavar="MSG=HZ",
        help="override one stream's rate on the API link, e.g. LOCAL_POSITION_NED=50",
    )
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a PX4 parameter on every vehicle",
    )
    parser.add_argument(
        "--drop", type=float, default=0.0, help="datagram loss probability, each way"
    )
    parser.add_argument(
        "--latency", type=float, default=0.0, help="added delay each way, simulated s"
    )
    parser.add_argument(
        "--kill",
        action="append",
        default=[],
        type=_typed(parse_at),
        metavar="ID@T",
        help="vehicle ID goes silent at simulated time T",
    )
    parser.add_argument(
        "--battery-fail",
        action="append",
        default=[],
        type=_typed(parse_at),
        metavar="ID@T",
        help="vehicle ID's battery fails at simulated time T",
    )
    parser.add_argument(
        "--battery-charge",
        action="append",
        default=[],
        type=parse_charge,
        metavar="ID=FRACTION",
        help="vehicle ID boots with its battery this full (0..1, default 1)",
    )
    parser.add_argument(
        "--drop-ack",
        action="append",
        default=[],
        type=_typed(parse_ack_drop),
        metavar="ID[:COMMAND]@T",
        help="from simulated time T vehicle ID carries out its commands (COMMAND only, a "
        "MAV_CMD name or number) but their COMMAND_ACKs are lost",
    )
    env = parser.add_argument_group(
        "environment",
        "estimator noise, estimator resets and wind (all off by default, "
        "seeded by --seed); KEY=VALUE,... with the keys named, the first may be a bare number",
    )
    env.add_argument(
        "--noise",
        type=_typed(lambda text: parse_model(Noise, text)),
        default=None,
        metavar="pos=M,vel=M/S,tau=S,vel_tau=S",
        help=f"GNSS+EKF-like position/velocity error, Gauss-Markov (default {_keys(Noise())})",
    )
    env.add_argument(
        "--ekf-resets",
        type=_typed(lambda text: parse_model(Resets, text)),
        default=None,
        metavar="every=S,size=M",
        help=f"estimator resets: position jumps at random times (default {_keys(Resets())})",
    )
    env.add_argument(
        "--wind",
        type=_typed(lambda text: parse_model(Wind, text)),
        default=None,
        metavar="speed=M/S,toward=DEG,gust=M/S,gust_tau=S,drag=1/S",
        help="steady wind toward DEG (CCW from east) plus gusts, as drag on the mass "
        f"(default {_keys(Wind())})",
    )
    parser.add_argument(
        "--parent-watch",
        action="store_true",
        help="stop (and report) when the parent process dies: stdin closing, and on "
        "Linux PR_SET_PDEATHSIG",
    )
    parser.add_argument(
        "--tick",
        type=float,
        default=0.01,
        help="wall seconds per tick; no stream goes faster than one message per "
        "tick, so at --speed S a 100 Hz stream runs at 100/S Hz of sim time "
        "unless the tick is shortened",
    )
    parser.add_argument(
        "--signing-key-file",
        type=Path,
        default=None,
        metavar="FILE",
        help="start every vehicle with this MAVLink 2 signing key, as PX4 with a key file: "
        "64 hex digits, 32 raw bytes or PX4's 40-byte key file, mode 600",
    )
    parser.add_argument("--report", type=Path, default=None, help="write a JSON summary on exit")
    parser.add_argument(
        "--duration", type=float, default=None, help="stop after this many simulated seconds"
    )
    return parser


def _keys(model: Noise | Resets | Wind) -> str:
    """``pos=0.3,vel=0.1,...``: a model's values as the flag takes them."""
    return ",".join(f"{key}={value:g}" for key, value in vars(model).items()).replace("%", "%%")


def _pairs(items: list[str], what: str) -> list[tuple[str, float]]:
    out = []
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"sitl-stub: --{what} wants NAME=VALUE, got {item!r}")
        out.append((name.strip(), float(value)))
    return out


def config_from_args(args: argparse.Namespace) -> StubConfig:
    """Translate the command line into a StubConfig (errors exit with a message)."""
    mission = None
    if args.mission is not None:
        try:
            mission = load(args.mission)
        except MissionError as exc:
            raise SystemExit(f"sitl-stub: {exc}") from exc
    if not 0.0005 <= args.tick <= 1.0:
        raise SystemExit("sitl-stub: --tick must be between 0.0005 and 1 s")
    if args.speed <= 0:
        raise SystemExit("sitl-stub: --speed must be > 0")
    if args.shared_port is not None and not 0 < args.shared_port < 65536:
        raise SystemExit("sitl-stub: --shared-port must be a port number in 1..65535")
    if args.vehicles is None and mission is None:
        raise SystemExit("sitl-stub: give --vehicles N or --mission FILE")
    if not 0 < args.gcs_port < 65536:
        raise SystemExit(
            f"sitl-stub: --gcs-port must be a UDP port (1..65535), got {args.gcs_port}"
        )
    key, stamp = None, 0
    if args.signing_key_file is not None:
        try:
            key, stored = read_key_file(args.signing_key_file)
        except ValueError as exc:
            raise SystemExit(f"sitl-stub: --signing-key-file: {exc}") from exc
        stamp = max(stored, wall_timestamp())
    try:
        rates = {telemetry.stream_id(name): hz for name, hz in _pairs(args.rate, "rate")}
        faults = FaultPlan(
            args.drop,
            args.latency,
            list(args.kill),
            list(args.battery_fail),
            list(args.battery_charge),
            list(args.drop_ack),
        )
    except ValueError as exc:
        raise SystemExit(f"sitl-stub: {exc}") from exc
    config = StubConfig(
        vehicles=args.vehicles,
        base_port=args.base_port,
        shared_port=args.shared_port,
        px4_ports=args.px4_ports,
        bind_base_port=args.bind_base_port,
        gcs_port=None if args.no_gcs_link else args.gcs_port,
        gcs_bind_base_port=args.gcs_bind_base_port,
        speed=args.speed,
        home=args.home,
        mission=mission,
        seed=args.seed,
        rates=args.rates,
        rate_overrides=rates,
        params=dict(_pairs(args.param, "param")),
        faults=faults,
        tick=args.tick,
        signing_key=key,
        signing_timestamp=stamp,
        environment=EnvironmentSpec(args.noise, args.ekf_resets, args.wind),
    )
    try:
        faults.check(start.sysid for start in config.starts())
    except ValueError as exc:
        raise SystemExit(f"sitl-stub: {exc}") from exc
    return config


def _wiring(config: StubConfig, n: int) -> str:
    """Where the vehicles send, for the "up" line."""
    host = config.target_host
    if config.shared_port is not None:
        return f"{host}:{config.shared_port} (one port for all)"
    last = config.base_port + (
        min(n - 1, PX4_LAST_OWN_PORT_INSTANCE) if config.px4_ports else n - 1
    )
    scheme = " (PX4 SITL's ports)" if config.px4_ports else ""
    return f"{host}:{config.base_port}..{last}{scheme}"


async def run(
    config: StubConfig, report: Path | None, duration: float | None, parent_watch: bool = False
) -> int:
    """Run until a signal, the simulated duration, an internal error or (``parent_watch``)
    the parent's death; the summary is written on each of these ways out."""
    stop = asyncio.Event()
    why: list[str] = []
    loop = asyncio.get_running_loop()

    def stop_for(reason: str) -> None:
        if reason not in why:  # both parent watchdogs may fire
            why.append(reason)
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop_for, signal.Signals(sig).name)
    if parent_watch:
        _watch_parent(loop, lambda: stop_for("parent died"))
    stub = Stub(config)
    truth: dict[str, Any] | None = None
    try:
        async with stub:
            # PX4 has no garbage collector: keep the process's start-up heap (numpy, scipy,
            # pymavlink) out of the collector's full passes, which would stall every vehicle.
            gc.collect()
            gc.freeze()
            gcs = "no GCS link" if config.gcs_port is None else f"GCS link to :{config.gcs_port}"
            signed = ", signing" if config.signing_key is not None else ""
            _say(
                f"sitl-stub: {stub.n} vehicles up, sending to {_wiring(config, stub.n)}, "
                f"{gcs}, speed {config.speed:g}x{signed}"
            )
            while not stop.is_set() and stub.running:
                if duration is not None and stub.sim_time >= duration:
                    why.append("duration")
                    break
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), timeout=0.1)
            if stub.crashed:
                why.append("internal error: " + stub.crashed.strip().splitlines()[-1])
            truth = stub.truth()
    except BaseException as exc:
        if not isinstance(exc, asyncio.CancelledError | KeyboardInterrupt):
            why.append(f"error: {type(exc).__name__}: {exc}")
        raise
    finally:
        _write_report(report, stub, truth, why)
    collisions = truth["collisions"]
    _say(
        f"sitl-stub: stopped at t={truth['sim_time']:.1f}s ({', '.join(why) or 'stopped'}), "
        f"{len(collisions)} collisions, real-time factor {truth['realtime_factor']:.2f}"
    )
    return 1 if stub.crashed else 0


def _write_report(
    path: Path | None, stub: Stub, truth: dict[str, Any] | None, why: list[str]
) -> None:
    """The ground truth as of now, with why the stub stopped; never raises (it runs on
    the way out, where a second error would hide the first)."""
    if path is None:
        return
    try:
        data = truth if truth is not None else stub.truth()
        data = {**data, "exit": ", ".join(why) or "stopped"}
        path.write_text(json.dumps(data, indent=1))
    except Exception:  # e.g. the stub never bound its sockets
        traceback.print_exc(file=sys.stderr)


def _say(line: str) -> None:
    """A line on stdout, which may be a pipe whose reader is gone (a killed controller):
    that loses the line, never the report."""
    with contextlib.suppress(OSError, ValueError):
        print(line, flush=True)


_PR_SET_PDEATHSIG = 1


def _watch_parent(loop: asyncio.AbstractEventLoop, on_death: Any) -> None:
    """Call ``on_death`` when the parent process dies.

    Two watchdogs, either suffices: stdin (a pipe the parent holds open) reaching EOF,
    which works on any OS, and Linux's PR_SET_PDEATHSIG, which turns the parent's death
    into a SIGHUP (the stub has no terminal to hang up) even if stdin was inherited by
    someone else.
    """
    parent = os.getppid()
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGHUP)
        loop.add_signal_handler(signal.SIGHUP, on_death)
    if os.getppid() != parent or parent == 1:  # it died before the watch was set
        loop.call_soon(on_death)
    fd = sys.stdin.fileno() if sys.stdin is not None else -1
    if fd < 0 or not stat.S_ISFIFO(os.fstat(fd).st_mode):
        return  # only a pipe from the parent says anything by closing (never a terminal)

    def readable() -> None:
        try:
            data = os.read(fd, 4096)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            loop.remove_reader(fd)
            on_death()

    os.set_blocking(fd, False)
    loop.add_reader(fd, readable)


def main(argv: list[str] | None = None) -> int:
    """Console entry point."""
    args = _parser().parse_args(argv)
    config = config_from_args(args)
    try:
        return asyncio.run(run(config, args.report, args.duration, args.parent_watch))
    except OSError as exc:
        print(f"sitl-stub: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
