"""Terminal view: what the operator reads, and how often it is drawn."""

from __future__ import annotations

import io
import math

from rich.console import Console

from swarm_ctl.view.snapshot import SwarmSnapshot, VehicleView
from swarm_ctl.view.terminal import TABLE_MAX, TerminalView, attention, plain_line, render


def vehicle(i: int, **kw: object) -> VehicleView:
    base: dict[str, object] = dict(
        vehicle_id=i, mode="OFFBOARD", armed=True, link_ok=True, x=10.0 * i, y=-2.5, alt=10.0,
        vx=3.0, vy=4.0, battery=0.87, role="follower", loss=0.0,
    )  # fmt: skip
    base.update(kw)
    return VehicleView(**base)  # type: ignore[arg-type]


def snapshot(vehicles: tuple[VehicleView, ...], **kw: object) -> SwarmSnapshot:
    base: dict[str, object] = dict(
        t=42.25, phase="formation", leader_vehicle_id=1, formation_error=1.234,
        distance_to_target=312.44, alpha=math.radians(12.5), vehicles=vehicles,
        message="leader 2 → 1 (trapped)",
    )  # fmt: skip
    base.update(kw)
    return SwarmSnapshot(**base)  # type: ignore[arg-type]


def text_of(renderable: object, width: int = 120) -> str:
    console = Console(file=io.StringIO(), width=width)
    console.print(renderable)
    out = console.file.getvalue()  # type: ignore[attr-defined]
    assert isinstance(out, str)
    return out


SMALL = (
    vehicle(1, role="leader"),
    vehicle(2, link_ok=False, loss=0.125, battery=None),
    vehicle(3, role="dropped", mode="AUTO.LAND", armed=False, drop_reason="link lost", vx=0.0,
            vy=0.0),
)  # fmt: skip


def test_header_shows_the_flight_state() -> None:
    out = text_of(render(snapshot(SMALL)))
    first = out.splitlines()[0]
    for part in (
        "FORMATION",
        "t 42.2 s",
        "leader 1",
        "formation error 1.23 m",
        "to target 312.4 m",
        "α 12.5°",
        "leader 2 → 1 (trapped)",
    ):
        assert part in first, part


def test_header_copes_with_no_leader_and_unknown_values() -> None:
    out = text_of(
        render(snapshot(SMALL, leader_vehicle_id=None, formation_error=math.nan, message=""))
    )
    first = out.splitlines()[0]
    assert "leader –" in first and "formation error –" in first and "│" not in first


def test_one_row_per_vehicle_with_every_column() -> None:
    out = text_of(render(snapshot(SMALL)))
    for col in ("id", "role", "mode", "armed", "link", "x", "y", "alt", "speed", "battery",
                "loss", "drop reason"):  # fmt: skip
        assert col in out.splitlines()[2], col
    lines = out.splitlines()
    leader = next(ln for ln in lines if " leader " in ln and "OFFBOARD" in ln)
    assert all(
        s in leader.split() for s in ("1", "yes", "ok", "10.0", "-2.5", "5.0", "87%", "0.0%")
    )
    lossy = next(ln for ln in lines if "LOST" in ln)
    assert all(s in lossy.split() for s in ("2", "follower", "20.0", "–", "12.5%"))
    dropped = next(ln for ln in lines if "AUTO.LAND" in ln)
    assert "dropped" in dropped and "no" in dropped.split() and "link lost" in dropped
    assert len([ln for ln in lines if "OFFBOARD" in ln or "AUTO.LAND" in ln]) == 3


def test_no_vehicles_yet() -> None:
    out = text_of(render(snapshot((), phase="connect")))
    assert "CONNECT" in out and "no vehicles yet" in out


def big_swarm(n: int = 1000) -> tuple[VehicleView, ...]:
    out = []
    for i in range(1, n + 1):
        if i == 7:
            out.append(vehicle(i, role="leader"))
        elif i in (100, 200):
            out.append(vehicle(i, link_ok=False, loss=0.5))
        elif i in (300, 301, 302):
            out.append(vehicle(i, role="dropped", mode="AUTO.LAND", drop_reason="battery"))
        elif i == 500:
            out.append(vehicle(i, loss=0.031, battery=0.21))
        else:
            out.append(vehicle(i))
    return tuple(out)


def test_large_swarm_is_summarised_not_listed() -> None:
    out = text_of(render(snapshot(big_swarm())))
    lines = out.splitlines()
    assert len(lines) < 30  # not 1,000 rows
    flat = " ".join(out.split())
    for part in (
        "vehicles 1000: dropped 3, follower 996, leader 1",
        "modes AUTO.LAND 3, OFFBOARD 997",
        "armed 1000/1000",
        "link ok 998, lost 2 (100, 200)",
        "worst loss 50.0% (vehicle 100)",
        "lowest battery 21% (vehicle 500)",
        "dropped battery 3",
        "needs attention",
    ):
        assert part in flat, part
    attention_rows = [ln for ln in lines if ln.startswith("│")]
    ids = [int(ln.strip("│ ").split()[0]) for ln in attention_rows]
    assert ids == [7, 100, 200, 300, 301, 302, 500]


def test_attention_order_and_limit() -> None:
    got = [v.vehicle_id for v in attention(big_swarm(), limit=3)]
    assert got == [7, 100, 200]


def test_twenty_vehicles_still_get_rows() -> None:
    out = text_of(render(snapshot(tuple(vehicle(i) for i in range(1, TABLE_MAX + 1)))))
    assert len([ln for ln in out.splitlines() if "OFFBOARD" in ln]) == TABLE_MAX


def test_plain_line_is_one_ascii_line() -> None:
    line = plain_line(snapshot(SMALL, formation_error=math.nan))
    assert line == (
        "t=42.2s phase=formation leader=1 err=- dist=312.4m alpha=12.5deg link=2/3 "
        "dropped=1 | leader 2 → 1 (trapped)"
    )
    assert "\n" not in line


def test_a_mission_of_several_legs_shows_the_leg_flown() -> None:
    several = snapshot(SMALL, leg=1, legs=3, message="")
    assert "leg 2/3  to target 312.4 m" in text_of(render(several)).splitlines()[0]
    assert "err=1.23m leg=2/3 dist=312.4m" in plain_line(several)
    one = snapshot(SMALL, message="")  # one leg: nothing to say
    assert "leg" not in text_of(render(one)).splitlines()[0] and "leg" not in plain_line(one)


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_non_terminal_prints_at_most_one_line_per_second_plus_phase_changes() -> None:
    out = io.StringIO()
    clock = Clock()
    view = TerminalView(Console(file=out, width=120), monotonic=clock)
    assert not view.interactive
    for k in range(100):  # 10 s of snapshots at 10 Hz
        clock.now = k * 0.1
        phase = "climb" if k < 35 else "formation"
        view.update(snapshot(SMALL, t=clock.now, phase=phase))
    view.close()
    lines = out.getvalue().splitlines()
    assert "\x1b" not in out.getvalue()  # no escape codes into pipes
    assert 10 <= len(lines) <= 12
    assert lines[0].startswith("t=0.0s phase=climb")
    assert any(ln.startswith("t=3.5s phase=formation") for ln in lines)  # at once
    assert lines[-1].startswith("t=9.9s")  # close shows the last state


def test_terminal_redraws_in_place_throttled() -> None:
    out = io.StringIO()
    clock = Clock()
    console = Console(file=out, width=120, force_terminal=True, color_system=None)
    view = TerminalView(console, max_rate=4.0, monotonic=clock)
    assert view.interactive
    for k in range(20):  # 1 s at 20 Hz → 4 draws
        clock.now = k * 0.05
        view.update(snapshot(SMALL, t=100.0 + k))
    view.close()
    text = out.getvalue()
    drawn = [t for t in range(100, 120) if f"t {t}.0 s" in text]
    assert drawn == [100, 105, 110, 115, 119]  # every 0.25 s, and the last one on close
    assert "\x1b[?25l" in text  # cursor hidden while live, i.e. drawn by rich.live


def test_close_without_updates_is_harmless() -> None:
    out = io.StringIO()
    TerminalView(Console(file=out)).close()
    assert out.getvalue() == ""
