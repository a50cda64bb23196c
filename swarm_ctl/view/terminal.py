"""Live progress of ``swarm-ctl fly`` in the terminal, drawn from :class:`SwarmSnapshot`.

:func:`render` is pure (snapshot in, ``rich`` renderable out), so what the operator
sees is tested without a terminal; :class:`TerminalView` decides how often it is drawn.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.table import Table
from rich.text import Text

from swarm_ctl.view.snapshot import SwarmSnapshot, VehicleView

#: Up to this many vehicles the table has one row each; above, rows are unreadable and
#: the view becomes a summary plus the vehicles that need attention.
TABLE_MAX = 20
#: How many vehicles the large-swarm "attention" table shows at most.
ATTENTION_ROWS = 8

_DASH = "–"
_COLUMNS = ("id", "role", "mode", "armed", "link", "x", "y", "alt", "speed", "battery", "loss",
            "rtt", "drop reason")  # fmt: skip
_NUMERIC = frozenset({"id", "x", "y", "alt", "speed", "battery", "loss", "rtt"})


def _num(value: float, fmt: str = ".1f", unit: str = "") -> str:
    return _DASH if not math.isfinite(value) else f"{value:{fmt}}{unit}"


def _pct(fraction: float | None) -> str:
    return _DASH if fraction is None or not math.isfinite(fraction) else f"{fraction:.0%}"


def _loss(fraction: float) -> str:
    return f"{100 * fraction:.1f}%" if math.isfinite(fraction) else _DASH


def _speed(v: VehicleView) -> float:
    return math.hypot(v.vx, v.vy)


def header(snap: SwarmSnapshot) -> Text:
    """The status line: phase, time, leader, formation error, the leg (of several),
    target, α, last message."""
    leader = _DASH if snap.leader_vehicle_id is None else str(snap.leader_vehicle_id)
    text = Text()
    text.append(f" {snap.phase.upper()} ", style="bold reverse")
    text.append(f"  t {snap.t:.1f} s  leader {leader}")
    text.append(f"  formation error {_num(snap.formation_error, '.2f', ' m')}")
    if snap.legs > 1:
        text.append(f"  leg {snap.leg + 1}/{snap.legs}")
    text.append(f"  to target {_num(snap.distance_to_target, '.1f', ' m')}")
    text.append(f"  α {_num(math.degrees(snap.alpha), '.1f', '°')}")
    if snap.message:
        text.append(f"  │ {snap.message}", style="italic")
    return text


def _vehicle_table(vehicles: Iterable[VehicleView], title: str | None = None) -> Table:
    table = Table(title=title, title_justify="left")
    for name in _COLUMNS:
        table.add_column(name, justify="right" if name in _NUMERIC else "left")
    for v in vehicles:
        style = "dim" if v.role == "dropped" else ("bold" if v.role == "leader" else None)
        table.add_row(
            str(v.vehicle_id),
            v.role,
            v.mode,
            "yes" if v.armed else "no",
            Text("ok", style="green") if v.link_ok else Text("LOST", style="bold red"),
            f"{v.x:.1f}",
            f"{v.y:.1f}",
            f"{v.alt:.1f}",
            f"{_speed(v):.1f}",
            _pct(v.battery),
            _loss(v.loss),
            _num(v.rtt * 1e3, ".0f", " ms"),
            v.drop_reason,
            style=style,
        )
    return table


def _counts(values: Iterable[str]) -> str:
    return ", ".join(f"{k} {n}" for k, n in sorted(Counter(values).items()))


def _summary(vehicles: tuple[VehicleView, ...]) -> Table:
    """Per-role/mode/link counts and the worst values, for a swarm too large for rows."""
    grid = Table.grid(padding=(0, 2))
    grid.add_column(style="bold")
    grid.add_column()
    lost = [v for v in vehicles if not v.link_ok]
    armed = sum(v.armed for v in vehicles)
    grid.add_row("vehicles", f"{len(vehicles)}: {_counts(v.role for v in vehicles)}")
    grid.add_row("modes", _counts(v.mode for v in vehicles))
    grid.add_row("armed", f"{armed}/{len(vehicles)}")
    link = f"ok {len(vehicles) - len(lost)}, lost {len(lost)}"
    if lost:
        link += (
            f" ({', '.join(str(v.vehicle_id) for v in lost[:10])}{' …' if len(lost) > 10 else ''})"
        )
    grid.add_row("link", link)
    worst = max(vehicles, key=lambda v: v.loss)
    grid.add_row("worst loss", f"{_loss(worst.loss)} (vehicle {worst.vehicle_id})")
    known = [v for v in vehicles if v.battery is not None]
    if known:
        low = min(known, key=lambda v: v.battery or 0.0)
        grid.add_row("lowest battery", f"{_pct(low.battery)} (vehicle {low.vehicle_id})")
    reasons = [v.drop_reason for v in vehicles if v.role == "dropped"]
    if reasons:
        grid.add_row("dropped", _counts(r or "unknown" for r in reasons))
    return grid


def attention(vehicles: tuple[VehicleView, ...], limit: int = ATTENTION_ROWS) -> list[VehicleView]:
    """The vehicles an operator of a large swarm should see: leader, lost, dropped, lossy."""

    def urgency(v: VehicleView) -> tuple[int, float]:
        rank = 0 if v.role == "leader" else 1 if not v.link_ok else 2 if v.role == "dropped" else 3
        return rank, -v.loss

    ranked = sorted(vehicles, key=urgency)
    return [v for v in ranked if urgency(v)[0] < 3 or v.loss > 0][:limit]


def render(snap: SwarmSnapshot) -> RenderableType:
    """The whole view of one snapshot: header plus per-vehicle table or summary."""
    if not snap.vehicles:
        return Group(header(snap), Text("no vehicles yet", style="dim"))
    if len(snap.vehicles) <= TABLE_MAX:
        return Group(header(snap), _vehicle_table(snap.vehicles))
    parts: list[RenderableType] = [header(snap), _summary(snap.vehicles)]
    shown = attention(snap.vehicles)
    if shown:
        parts.append(_vehicle_table(shown, title="needs attention"))
    return Group(*parts)


def plain_line(snap: SwarmSnapshot) -> str:
    """One self-contained ASCII line per snapshot, for logs and pipes."""
    ok = sum(v.link_ok for v in snap.vehicles)
    dropped = sum(v.role == "dropped" for v in snap.vehicles)
    leader = "-" if snap.leader_vehicle_id is None else str(snap.leader_vehicle_id)
    line = (
        f"t={snap.t:.1f}s phase={snap.phase} leader={leader} "
        f"err={_num(snap.formation_error, '.2f', 'm')} "
        + (f"leg={snap.leg + 1}/{snap.legs} " if snap.legs > 1 else "")
        + f"dist={_num(snap.distance_to_target, '.1f', 'm')} "
        f"alpha={_num(math.degrees(snap.alpha), '.1f', 'deg')} "
        f"link={ok}/{len(snap.vehicles)} dropped={dropped}"
    )
    line = line.replace(_DASH, "-")
    return f"{line} | {snap.message}" if snap.message else line


class TerminalView:
    """Shows snapshots as they come, never faster than a person can read them.

    On a terminal one ``rich.live.Live`` region is redrawn in place, at most
    ``max_rate`` times a second. Elsewhere (CI, a pipe, ``| tee``) a redrawn table would
    be thousands of lines of noise, so one plain line is printed per ``plain_interval``
    seconds, plus one at every phase change. ``update`` only stores a throttled
    snapshot, so the flight loop may call it at every display tick.
    """

    def __init__(
        self,
        console: Console | None = None,
        *,
        max_rate: float = 4.0,
        plain_interval: float = 1.0,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        self.console = console or Console()
        self._min_period = 1.0 / max_rate
        self._plain_interval = plain_interval
        self._monotonic = monotonic
        self._live: Live | None = None
        self._last_draw = -math.inf
        self._last_phase: str | None = None
        self._pending: SwarmSnapshot | None = None

    @property
    def interactive(self) -> bool:
        """True when drawing in place on a terminal, False for the plain line mode."""
        return self.console.is_terminal

    def update(self, snap: SwarmSnapshot) -> None:
        """Show ``snap`` now if it is time (or the phase changed), else keep it for later."""
        now = self._monotonic()
        period = self._min_period if self.interactive else self._plain_interval
        phase_changed = snap.phase != self._last_phase
        self._pending = snap
        if phase_changed or now - self._last_draw >= period:
            self._draw(snap)
            self._last_draw, self._last_phase = now, snap.phase

    def _draw(self, snap: SwarmSnapshot) -> None:
        self._pending = None
        if not self.interactive:
            self.console.print(plain_line(snap), markup=False, highlight=False, soft_wrap=True)
            return
        if self._live is None:
            self._live = Live(render(snap), console=self.console, auto_refresh=False)
            self._live.start(refresh=True)
        else:
            self._live.update(render(snap), refresh=True)

    async def start(self) -> None:
        """Nothing to open: the terminal is there (the :class:`Viewer` lifecycle)."""

    def snapshot(self, snapshot: SwarmSnapshot) -> None:
        """:meth:`update`, as a :class:`Viewer`."""
        self.update(snapshot)

    def event(self, kind: str, t: float, fields: Mapping[str, Any]) -> None:
        """Events reach the terminal through the snapshot's message line."""

    async def stop(self) -> None:
        """:meth:`close`, as a :class:`Viewer`."""
        self.close()

    def close(self) -> None:
        """Draw what was held back, and give the terminal back."""
        if self._pending is not None:
            self._draw(self._pending)
        if self._live is not None:
            self._live.stop()
            self._live = None
