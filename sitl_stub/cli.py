"""``sitl-stub``: run N simulated PX4 vehicles until Ctrl-C / SIGTERM, then report."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import gc
import json
import signal
import sys
from pathlib import Path

from . import telemetry
from .faults import FaultPlan, parse_at
from .geo import parse_home
from .links import PX4_LAST_OWN_PORT_INSTANCE
from .mission_file import MissionError, load
from .server import Stub, StubConfig
from .signing import read_key_file, wall_timestamp


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sitl-stub",
        description="MAVLink point-mass vehicles that behave like PX4 SITL toward a GCS.",
    )
    parser.add_argument("--vehicles", type=int, default=None, help="number of vehicles")
    parser.add_argument("--base-port", type=int, default=14540, help="vehicle i sends to this + i")
    wiring = parser.add_mutually_exclusive_group()
    wiring.add_argument(
        "--shared-port",
        type=int,
        default=None,
        metavar="P",
        help="every vehicle sends to this one port (a radio, a router endpoint): "
        "one GCS link for all, told apart by system id",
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
        help="vehicle i binds this + i (default: an ephemeral port each)",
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
        help="telemetry rate profile",
    )
    parser.add_argument(
        "--rate",
        action="append",
        default=[],
        metavar="MSG=HZ",
        help="override one stream's rate, e.g. LOCAL_POSITION_NED=50",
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
    parser.add_argument("--latency", type=float, default=0.0, help="added delay each way, wall s")
    parser.add_argument(
        "--kill",
        action="append",
        default=[],
        type=parse_at,
        metavar="ID@T",
        help="vehicle ID goes silent at simulated time T",
    )
    parser.add_argument(
        "--battery-fail",
        action="append",
        default=[],
        type=parse_at,
        metavar="ID@T",
        help="vehicle ID's battery fails at simulated time T",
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
    key, stamp = None, 0
    if args.signing_key_file is not None:
        try:
            key, stored = read_key_file(args.signing_key_file)
        except ValueError as exc:
            raise SystemExit(f"sitl-stub: --signing-key-file: {exc}") from exc
        stamp = max(stored, wall_timestamp())
    try:
        rates = {telemetry.stream_id(name): hz for name, hz in _pairs(args.rate, "rate")}
        faults = FaultPlan(args.drop, args.latency, list(args.kill), list(args.battery_fail))
    except ValueError as exc:
        raise SystemExit(f"sitl-stub: {exc}") from exc
    return StubConfig(
        vehicles=args.vehicles,
        base_port=args.base_port,
        shared_port=args.shared_port,
        px4_ports=args.px4_ports,
        bind_base_port=args.bind_base_port,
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
    )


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


async def run(config: StubConfig, report: Path | None, duration: float | None) -> int:
    """Run until a signal (or the simulated duration), then print and write the summary."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    async with Stub(config) as stub:
        # PX4 has no garbage collector: keep the process's start-up heap (numpy, scipy,
        # pymavlink) out of the collector's full passes, which would stall every vehicle.
        gc.collect()
        gc.freeze()
        signed = ", signing" if config.signing_key is not None else ""
        print(
            f"sitl-stub: {stub.n} vehicles up, sending to {_wiring(config, stub.n)}, "
            f"speed {config.speed:g}x{signed}",
            flush=True,
        )
        while not stop.is_set() and stub.running:
            if duration is not None and stub.sim_time >= duration:
                break
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), timeout=0.1)
        truth = stub.truth()
    collisions = truth["collisions"]
    print(
        f"sitl-stub: stopped at t={truth['sim_time']:.1f}s, {len(collisions)} collisions, "
        f"real-time factor {truth['realtime_factor']:.2f}",
        flush=True,
    )
    if report is not None:
        report.write_text(json.dumps(truth, indent=1))
    return 1 if stub.crashed else 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point."""
    args = _parser().parse_args(argv)
    config = config_from_args(args)
    try:
        return asyncio.run(run(config, args.report, args.duration))
    except OSError as exc:
        print(f"sitl-stub: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
