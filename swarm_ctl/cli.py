"""The ``swarm-ctl`` command line: validate, simulate and fly missions.

Every user-facing failure (a bad mission file, a vehicle that refuses) ends as one
line per problem on stderr and a non-zero exit; tracebacks are for bugs only. The exit
codes are :class:`swarm_ctl.flight.outcome.Exit` (README, "Exit codes").
"""

from __future__ import annotations

import asyncio
import sys
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from swarm_ctl.cli_options import (
    DEFAULT_DASHBOARD_HOST,
    LISTEN,
    REMOTE_DASHBOARD_PORT,
    Listen,
    read_token,
)
from swarm_ctl.flight.outcome import CHECK_NOT_READY, Exit
from swarm_ctl.flight.relay import EventRelay
from swarm_ctl.flight.signals import stop_on_signals
from swarm_ctl.mavlink.links import SITL_BASE_PORT
from swarm_ctl.mission import Mission, MissionError, load_mission

if TYPE_CHECKING:
    from swarm_ctl.flight.fly import FlyOptions
    from swarm_ctl.mavlink.signing import SigningKey
    from swarm_ctl.view.mqtt import BrokerUrl
    from swarm_ctl.view.serialize import Mode
    from swarm_ctl.view.viewer import Viewer

EXIT_BAD_INPUT = Exit.BAD_INPUT
#: ``check`` found a vehicle not ready (``fly`` refusing to start is Exit.NOT_STARTED)
EXIT_NOT_READY = CHECK_NOT_READY


def _announce_compile() -> None:
    """Say why a machine's first run pauses before it starts (numba compiling)."""
    from swarm_ctl.control.jit import is_cached

    if not is_cached():
        click.echo("compiling the control kernels (first run of this version, ~15 s)", err=True)


def _load_or_exit(path: str) -> Mission:
    try:
        return load_mission(path)
    except MissionError as exc:
        for line in exc.problems:
            click.echo(line, err=True)
        sys.exit(EXIT_BAD_INPUT)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="swarm-ctl")
def main() -> None:
    """Fly a swarm of PX4 multicopters in collinear formation."""


@main.command()
@click.argument("mission", type=click.Path(dir_okay=False))
def validate(mission: str) -> None:
    """Check MISSION; exit 0, or 2 with one line per problem."""
    loaded = _load_or_exit(mission)
    click.echo(f"{mission}: ok ({loaded.vehicles.n} vehicles, {len(loaded.obstacles)} obstacles)")


@main.command()
@click.argument("mission", type=click.Path(dir_okay=False))
@click.option(
    "--out",
    "out",
    type=click.Path(file_okay=False),
    default=None,
    help="Output directory (default: runs/simulate/<mission name>).",
)
@click.option("--no-progress", is_flag=True, help="Do not draw a progress bar.")
def simulate(mission: str, out: str | None, no_progress: bool) -> None:
    """Run MISSION in the fast in-process simulator; write CSV, metrics and plots."""
    from swarm_ctl.sim import run_simulation

    loaded = _load_or_exit(mission)
    followed = [k for k, leg in enumerate(loaded.route) if leg.follow is not None]
    if followed:
        where = "target" if loaded.legs is None else f"legs[{followed[0]}]"
        click.echo(
            f"{mission}: {where}.follow: simulate has no live target to follow (give it a "
            "track or a velocity to simulate; swarm-ctl fly follows it)",
            err=True,
        )
        sys.exit(EXIT_BAD_INPUT)
    _announce_compile()
    out_dir = Path(out) if out else Path("runs") / "simulate" / loaded.name
    metrics = run_simulation(loaded, out_dir, progress=not no_progress)
    click.echo(f"wrote {out_dir}/trajectory.csv, metrics.json and plots")
    for key in ("time_to_formation", "final_formation_error", "min_pairwise_distance"):
        if key in metrics:
            click.echo(f"  {key}: {metrics[key]}")


#: Options that several commands take, written once.
token_file_option = click.option(
    "--token-file",
    type=click.Path(dir_okay=False),
    default=None,
    help="File holding the dashboard's token (default: a new one, printed in the URL).",
)
mqtt_ca_option = click.option(
    "--mqtt-ca",
    type=click.Path(dir_okay=False),
    default=None,
    help="CA certificate file for mqtts:// brokers.",
)
no_live_option = click.option(
    "--no-live", is_flag=True, help="Plain progress lines instead of a live table."
)
signing_key_option = click.option(
    "--signing-key-file",
    type=click.Path(dir_okay=False),
    default=None,
    help="MAVLink 2 signing key (64 hex digits, 32 raw bytes or PX4's key file; mode 600): "
    "sign everything, hear only what is signed (default: the mission's "
    "security.signing_key_file, if any).",
)


def _signing_key(option: str | None, mission_path: str, mission: Mission) -> SigningKey | None:
    """The signing key ``--signing-key-file`` or the mission names, or None; a key file
    that cannot be used ends the command with one line naming it (never the key)."""
    from swarm_ctl.mavlink.signing import KeyFileError, read_key_file

    path = option or mission.security.signing_key_file
    if path is None:
        return None
    where = "--signing-key-file" if option else f"{mission_path}: security.signing_key_file"
    try:
        return read_key_file(path)
    except KeyFileError as exc:
        click.echo(f"{where}: {exc}", err=True)
        sys.exit(EXIT_BAD_INPUT)


def dashboard_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """``--dashboard [HOST:]PORT`` and ``--token-file``, as fly, watch and replay take them."""
    f = token_file_option(f)
    return click.option(
        "--dashboard",
        "dashboard_at",
        type=LISTEN,
        default=None,
        help=f"Serve the live dashboard on [HOST:]PORT (host {DEFAULT_DASHBOARD_HOST}).",
    )(f)


def mqtt_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """``--mqtt URL`` and ``--mqtt-ca FILE``: publish the swarm's state to a broker."""
    f = mqtt_ca_option(f)
    return click.option(
        "--mqtt",
        "mqtt_url",
        default=None,
        metavar="URL",
        help="Publish to mqtt[s]://[user:pass@]host[:port][/prefix] (default: the mission's "
        "telemetry.mqtt, if any).",
    )(f)


def _broker(url: str | None, ca_file: str | None) -> BrokerUrl | None:
    """The broker to publish to, or None; a bad URL ends the command with one line."""
    if url is None:
        return None
    from swarm_ctl.view.mqtt import BrokerUrlError, parse_broker_url

    try:
        return parse_broker_url(url, ca_file)
    except BrokerUrlError as exc:
        click.echo(f"--mqtt: {exc}", err=True)
        sys.exit(EXIT_BAD_INPUT)


def _publisher(
    broker: BrokerUrl | None, mission: Mission, mode: Mode, relay: EventRelay
) -> list[Viewer]:
    if broker is None:
        return []
    from swarm_ctl.view.mqtt import MqttPublisher

    click.echo(f"mqtt: publishing to {broker.redacted}", err=True)
    rate = mission.telemetry.mqtt_rate
    return [MqttPublisher(broker, mission, mode=mode, rate=rate, on_connection=relay.emit)]


def _dashboard(
    at: Listen | None,
    token_file: str | None,
    scene: dict[str, Any],
    on_action: Callable[[str], Awaitable[str]] | None = None,
    replay: Any = None,
) -> list[Viewer]:
    """The dashboard viewer, if asked for, with its URL told to the operator."""
    if at is None:
        return []
    from swarm_ctl.view.dashboard import Dashboard

    board = Dashboard(
        scene, at.host, at.port, read_token(token_file), on_action=on_action, replay=replay
    )
    click.echo(f"dashboard: {board.url}", err=True)
    return [board]


def vehicle_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """Where the vehicles are when the mission names no links: the bundled stub (its
    speed, ports and fault injection) or PX4 SITL; fly and check take them alike."""
    for option in reversed(
        (
            click.option(
                "--sitl-speed",
                type=click.FloatRange(min=0.1, max=100.0),
                default=None,
                help="Run the bundled stub (or PX4 SITL) this many times faster than real "
                "time [default: 1]. With the mission's links: the clock rate the vehicles "
                "must show (default: whatever rate they agree on).",
            ),
            click.option(
                "--base-port",
                type=click.IntRange(1024, 65000),
                default=SITL_BASE_PORT,
                show_default=True,
            ),
            click.option(
                "--sitl-arg",
                "stub_args",
                multiple=True,
                help="Extra argument for the bundled stub, e.g. --sitl-arg=--kill=3@40 "
                "(repeatable).",
            ),
            click.option(
                "--sitl",
                type=click.Choice(["stub", "px4"]),
                default=None,
                help="What flies the mission: the bundled stub or real PX4 SITL (SIH). "
                "Default: the stub unless the mission names links (then real vehicles); "
                "'stub' with links serves them (udpin on this machine: vehicles.link shared "
                "by all, base+i or PX4's ports).",
            ),
            click.option(
                "--px4-bundle",
                type=click.Path(file_okay=False),
                default=None,
                help="PX4 SITL bundle folder holding px4_sitl_sih.tar.gz (default: "
                "$SWARM_CTL_PX4_BUNDLE).",
            ),
        )
    ):
        f = option(f)
    return f


def _log_option(command: str, what: str) -> Callable[..., Any]:
    return click.option(
        "--log",
        "log_dir",
        type=click.Path(file_okay=False),
        default=None,
        help=f"{what} directory (default: runs/{command}/<mission name>-<time>).",
    )


def _log_dir(given: str | None, command: str, mission: Mission) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path(given) if given else Path("runs") / command / f"{mission.name}-{stamp}"


def _fly_options(
    out: Path,
    sitl_speed: float | None,
    base_port: int,
    stub_args: tuple[str, ...],
    sitl: str | None,
    px4_bundle: str | None,
    **rest: Any,
) -> FlyOptions:
    """The vehicle options as ``fly`` and ``check`` both hand them on."""
    from swarm_ctl.flight.fly import FlyOptions

    return FlyOptions(
        log_dir=out,
        sitl_speed=sitl_speed,
        base_port=base_port,
        stub_args=list(stub_args),
        sitl="px4" if sitl == "px4" else "stub" if sitl == "stub" else None,
        px4_bundle=Path(px4_bundle) if px4_bundle else None,
        **rest,
    )


@main.command()
@click.argument("mission", type=click.Path(dir_okay=False))
@_log_option("check", "Check log (tlog, check.json, the stub's files)")
@vehicle_options
@signing_key_option
def check(
    mission: str,
    log_dir: str | None,
    sitl_speed: float | None,
    base_port: int,
    stub_args: tuple[str, ...],
    sitl: str | None,
    px4_bundle: str | None,
    signing_key_file: str | None,
) -> None:
    """Check MISSION's vehicles before a flight, arming nothing: exit 0 when every one is
    ready, 3 with the reasons when not (1: the stub or PX4 did not start)."""
    from swarm_ctl.flight.embedded_stub import StubError
    from swarm_ctl.flight.fly import check as check_mission
    from swarm_ctl.flight.px4_sitl import Px4Error
    from swarm_ctl.flight.signals import Stopped

    loaded = _load_or_exit(mission)
    key = _signing_key(signing_key_file, mission, loaded)
    out = _log_dir(log_dir, "check", loaded)
    opts = _fly_options(
        out, sitl_speed, base_port, stub_args, sitl, px4_bundle, live=False, signing_key=key
    )
    try:
        outcome = asyncio.run(check_mission(loaded, Path(mission), opts))
    except (StubError, Px4Error, OSError, Stopped) as exc:
        click.echo(f"{mission}: {exc}", err=True)
        sys.exit(1)
    report = outcome.report
    click.echo(report.table())
    if report.ready:
        click.echo(f"mission {loaded.name}: READY, {report.summary()} (log in {out})")
        return
    click.echo(f"mission {loaded.name}: NOT READY, {report.summary()} (log in {out})", err=True)
    sys.exit(EXIT_NOT_READY)


@main.command()
@click.argument("mission", type=click.Path(dir_okay=False))
@_log_option("fly", "Flight log")
@vehicle_options
@signing_key_option
@no_live_option
@dashboard_options
@mqtt_options
def fly(
    mission: str,
    log_dir: str | None,
    sitl_speed: float | None,
    base_port: int,
    stub_args: tuple[str, ...],
    sitl: str | None,
    px4_bundle: str | None,
    signing_key_file: str | None,
    no_live: bool,
    dashboard_at: Listen | None,
    token_file: str | None,
    mqtt_url: str | None,
    mqtt_ca: str | None,
) -> None:
    """Fly MISSION over MAVLink: the bundled stub unless the mission names links (or
    --sitl says otherwise). The pre-flight check runs first.

    Exit 0 only when every vehicle that took off landed and disarmed, nothing collided
    and the formation was reached; otherwise the last line says why and the code says
    which (3 not formed, 4 collision, 5 still armed, 6 vehicle lost, 7 aborted,
    8 simulator died, 9 nothing took off: too few vehicles passed the pre-flight check,
    ports in use)."""
    from swarm_ctl.flight.embedded_stub import StubError
    from swarm_ctl.flight.fly import fly as fly_mission
    from swarm_ctl.flight.operator import OperatorChannel
    from swarm_ctl.flight.port_probe import PortsInUse
    from swarm_ctl.flight.px4_sitl import Px4Error
    from swarm_ctl.view import serialize

    loaded = _load_or_exit(mission)
    broker = _broker(mqtt_url or loaded.telemetry.mqtt, mqtt_ca)
    key = _signing_key(signing_key_file, mission, loaded)
    _announce_compile()
    out = _log_dir(log_dir, "fly", loaded)
    operator, relay = OperatorChannel(), EventRelay()
    scene = serialize.scene(loaded, "fly", commands_allowed=True)
    opts = _fly_options(
        out,
        sitl_speed,
        base_port,
        stub_args,
        sitl,
        px4_bundle,
        live=not no_live,
        viewers=_dashboard(dashboard_at, token_file, scene, operator.command)
        + _publisher(broker, loaded, "fly", relay),
        operator=operator,
        relay=relay,
        signing_key=key,
    )
    try:
        outcome = asyncio.run(fly_mission(loaded, Path(mission), opts))
    except (StubError, Px4Error, PortsInUse, OSError) as exc:
        click.echo(f"{mission}: {exc}", err=True)
        sys.exit(Exit.NOT_STARTED)
    checked = outcome.result.preflight
    if checked is not None and not checked.ready:  # refused, or flown without some
        click.echo(checked.table(), err=True)
    verdict = outcome.verdict
    click.echo(verdict.line(loaded.name, out), err=not verdict.ok)
    sys.exit(verdict.code)


@main.command()
@click.argument("mission", type=click.Path(dir_okay=False))
@click.option(
    "--link",
    "links",
    multiple=True,
    help="Link URL of the next vehicle, in mission order (repeatable; default: the mission's).",
)
@click.option("--silent", is_flag=True, help="Send nothing at all, not even a GCS heartbeat.")
@click.option("--allow-commands", is_flag=True, help="Let the dashboard command hold/land/RTL all.")
@click.option(
    "--log",
    "log_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="Keep a log (tlog, events, trajectory) in this directory.",
)
@click.option(
    "--duration", type=click.FloatRange(min=0.0, min_open=True), default=None, help="Seconds."
)
@signing_key_option
@no_live_option
@dashboard_options
@mqtt_options
def watch(
    mission: str,
    links: tuple[str, ...],
    silent: bool,
    allow_commands: bool,
    log_dir: str | None,
    duration: float | None,
    signing_key_file: str | None,
    no_live: bool,
    dashboard_at: Listen | None,
    token_file: str | None,
    mqtt_url: str | None,
    mqtt_ca: str | None,
) -> None:
    """Watch MISSION's vehicles that somebody else flies: never arms or streams setpoints,
    and sends commands only with --allow-commands (the dashboard's hold/land/RTL all)."""
    from swarm_ctl.flight.operator import OperatorChannel
    from swarm_ctl.flight.watch import WatchOptions, watch_links
    from swarm_ctl.flight.watch import watch as watch_mission
    from swarm_ctl.mavlink.links import LinkError
    from swarm_ctl.view import serialize
    from swarm_ctl.view.terminal import TerminalView

    loaded = _load_or_exit(mission)
    broker = _broker(mqtt_url or loaded.telemetry.mqtt, mqtt_ca)
    key = _signing_key(signing_key_file, mission, loaded)
    try:
        vehicle_links = watch_links(loaded, links)
    except LinkError as exc:
        click.echo(f"{mission}: --link: {exc}", err=True)
        sys.exit(EXIT_BAD_INPUT)
    _announce_compile()
    operator = OperatorChannel() if allow_commands else None
    scene = serialize.scene(loaded, "watch", commands_allowed=allow_commands)
    viewers: list[Viewer] = [] if no_live else [TerminalView()]
    viewers += _dashboard(
        dashboard_at, token_file, scene, operator.command if operator is not None else None
    )
    viewers += _publisher(broker, loaded, "watch", EventRelay())
    opts = WatchOptions(
        viewers=viewers,
        silent=silent,
        duration=duration,
        signals=True,
        log_dir=Path(log_dir) if log_dir else None,
        mission_path=Path(mission),
        operator=operator,
        signing_key=key,
    )
    try:
        outcome = asyncio.run(watch_mission(loaded, vehicle_links, opts))
    except OSError as exc:
        click.echo(f"{mission}: {exc}", err=True)
        sys.exit(1)
    click.echo(
        f"watched {loaded.name} for {outcome.t_end:.0f} s: heard {len(outcome.heard)} of "
        f"{loaded.vehicles.n} vehicles"
    )


@main.command()
@click.argument("log_dir", metavar="LOGDIR", type=click.Path(file_okay=False))
@click.option(
    "--speed",
    type=click.FloatRange(min=0.0, min_open=True, max=1000.0),
    default=1.0,
    show_default=True,
    help="Log seconds per wall second.",
)
@no_live_option
@dashboard_options
def replay(
    log_dir: str, speed: float, no_live: bool, dashboard_at: Listen | None, token_file: str | None
) -> None:
    """Play a flight log (LOGDIR of fly or watch) back: in the dashboard, with seek and pause."""
    from swarm_ctl.view import serialize
    from swarm_ctl.view.replay import Replay, ReplayError
    from swarm_ctl.view.terminal import TerminalView

    try:
        player = Replay.open(log_dir)
    except ReplayError as exc:
        click.echo(str(exc), err=True)
        sys.exit(EXIT_BAD_INPUT)
    scene = serialize.scene(player.log.mission, "replay")
    viewers: list[Viewer] = [] if no_live else [TerminalView()]
    viewers += _dashboard(dashboard_at, token_file, scene, replay=player)
    held = dashboard_at is not None  # with a page to seek in, stay at the end until Ctrl-C

    async def play() -> None:
        stop = asyncio.Event()
        with stop_on_signals(stop):
            task = asyncio.create_task(player.run(viewers, speed=speed, hold_at_end=held))
            stopper = asyncio.create_task(stop.wait())
            await asyncio.wait({task, stopper}, return_when=asyncio.FIRST_COMPLETED)
            if not task.done():
                player.stop()
            stopper.cancel()
            await task

    try:
        asyncio.run(play())
    except OSError as exc:
        click.echo(f"{log_dir}: {exc}", err=True)
        sys.exit(1)
    click.echo(f"replayed {log_dir} ({player.duration:.0f} s of flight)")


@main.command("dashboard")
@click.option("--mqtt", "mqtt_url", required=True, metavar="URL", help="The broker to read.")
@mqtt_ca_option
@click.option(
    "--mission", "mission_name", default=None, help="Only this mission (default: the latest)."
)
@click.option(
    "--listen",
    type=LISTEN,
    default=f"{DEFAULT_DASHBOARD_HOST}:{REMOTE_DASHBOARD_PORT}",
    show_default=True,
    help="Serve the page on [HOST:]PORT.",
)
@token_file_option
def dashboard_command(
    mqtt_url: str,
    mqtt_ca: str | None,
    mission_name: str | None,
    listen: Listen,
    token_file: str | None,
) -> None:
    """Serve the dashboard of a flight that another process (or machine) flies, from MQTT."""
    from swarm_ctl.view.dashboard import Dashboard
    from swarm_ctl.view.mqtt.remote import remote_dashboard

    broker = _broker(mqtt_url, mqtt_ca)
    assert broker is not None
    token = read_token(token_file)

    def make(scene: dict[str, Any]) -> Dashboard:
        click.echo(f"mqtt: flight {scene.get('mission')!r}", err=True)
        return Dashboard(scene, listen.host, listen.port, token)

    def told(board: Dashboard) -> None:
        click.echo(f"dashboard: {board.url}", err=True)

    async def serve() -> None:
        stop = asyncio.Event()
        with stop_on_signals(stop):
            await remote_dashboard(broker, make, mission_name, on_dashboard=told, stop=stop)

    click.echo(f"mqtt: reading {broker.redacted}", err=True)
    try:
        asyncio.run(serve())
    except OSError as exc:
        click.echo(f"dashboard: {exc}", err=True)
        sys.exit(1)


if __name__ == "__main__":  # pragma: no cover
    main()
