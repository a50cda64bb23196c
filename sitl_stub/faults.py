"""Faults for tests: packet loss and latency on every link, a vehicle going silent, a failing
battery, a battery not fully charged at boot. The same plan comes from the command line
(``--drop``, ``--latency``, ``--kill ID@T``, ``--battery-fail ID@T``,
``--battery-charge ID=FRACTION``) or from Python, and can be changed at run time.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

import numpy as np


def parse_at(text: str) -> tuple[int, float]:
    """``ID@T``: system id and simulated time in seconds."""
    try:
        sysid, t = text.split("@")
        return int(sysid), float(t)
    except ValueError as exc:
        raise ValueError(f"expected SYSID@SECONDS, got {text!r}") from exc


def parse_charge(text: str) -> tuple[int, float]:
    """``ID=FRACTION``: system id and the battery's charge at boot (0..1)."""
    try:
        sysid, charge = text.split("=")
        return int(sysid), float(charge)
    except ValueError as exc:
        raise ValueError(f"expected SYSID=FRACTION, got {text!r}") from exc


@dataclass
class FaultPlan:
    """drop: probability a datagram is lost, each way; latency: wall seconds added each way;
    kills / battery_fails: (system id, simulated time); charges: (system id, charge 0..1
    at boot) for batteries not full when the vehicle starts."""

    drop: float = 0.0
    latency: float = 0.0
    kills: list[tuple[int, float]] = field(default_factory=list)
    battery_fails: list[tuple[int, float]] = field(default_factory=list)
    charges: list[tuple[int, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not 0.0 <= self.drop <= 1.0:
            raise ValueError("drop must be a probability in [0, 1]")
        if self.latency < 0:
            raise ValueError("latency must be >= 0")
        for sysid, charge in self.charges:
            if not 0.0 <= charge <= 1.0:
                raise ValueError(f"battery charge of {sysid} must be in [0, 1], got {charge:g}")


class LinkFaults:
    """Which datagrams are lost: the plan's loss on every link, each vehicle's extra loss per
    direction, and links cut for good; seeded, so a run repeats."""

    def __init__(self, plan: FaultPlan, seed: int, vehicles: int = 0) -> None:
        self.plan = plan
        self.rng = random.Random(seed)
        self.dropped = 0
        self.killed = np.zeros(vehicles, dtype=bool)
        self.extra_up = [0.0] * vehicles  # GCS → vehicle
        self.extra_down = [0.0] * vehicles  # vehicle → GCS
        self.per_link = False  # any extra loss was ever set

    def drop(self) -> bool:
        """True if this datagram is lost."""
        if self.plan.drop <= 0.0:
            return False
        lost = self.rng.random() < self.plan.drop
        self.dropped += lost
        return lost

    def drop_with(self, probability: float) -> bool:
        """True if a datagram on a link with this extra loss probability is lost."""
        if probability <= 0.0:
            return False
        lost = probability >= 1.0 or self.rng.random() < probability
        self.dropped += lost
        return lost

    def lose_uplink(self, i: int) -> bool:
        """True if a datagram to vehicle i is lost (killed links included)."""
        return bool(self.killed[i]) or self.drop() or self.drop_with(self.extra_up[i])

    def lose_downlink(self, i: int) -> bool:
        """True if a datagram from vehicle i is lost (killed links are checked on sending)."""
        return self.drop() or self.drop_with(self.extra_down[i])

    def set_link_drop(self, i: int, up: float | None, down: float | None) -> None:
        self.per_link = True
        if up is not None:
            self.extra_up[i] = up
        if down is not None:
            self.extra_down[i] = down

    def kill(self, i: int) -> bool:
        """Cut vehicle i's link both ways; False if it already was."""
        if self.killed[i]:
            return False
        self.killed[i] = True
        return True

    def clean(self) -> bool:
        """No loss and no latency anywhere: datagrams need no decision."""
        plan = self.plan
        return plan.drop <= 0.0 and plan.latency <= 0.0 and not self.per_link


class FaultSchedule:
    """The plan's timed faults still to come, in time order."""

    def __init__(self, plan: FaultPlan) -> None:
        self._kills = sorted((t, sysid) for sysid, t in plan.kills)
        self._battery_fails = sorted((t, sysid) for sysid, t in plan.battery_fails)

    def due(self, now: float) -> tuple[list[int], list[int]]:
        """System ids whose link dies, and whose battery fails, by ``now``."""
        return _pop_due(self._kills, now), _pop_due(self._battery_fails, now)


def _pop_due(pending: list[tuple[float, int]], now: float) -> list[int]:
    due = []
    while pending and pending[0][0] <= now:
        due.append(pending.pop(0)[1])
    return due
