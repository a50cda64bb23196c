"""Faults for tests: packet loss and latency on every link, a vehicle going silent, a failing
battery. The same plan comes from the command line (``--drop``, ``--latency``,
``--kill ID@T``, ``--battery-fail ID@T``) or from Python, and can be changed at run time.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field


def parse_at(text: str) -> tuple[int, float]:
    """``ID@T``: system id and simulated time in seconds."""
    try:
        sysid, t = text.split("@")
        return int(sysid), float(t)
    except ValueError as exc:
        raise ValueError(f"expected SYSID@SECONDS, got {text!r}") from exc


@dataclass
class FaultPlan:
    """drop: probability a datagram is lost, each way; latency: wall seconds added each way;
    kills / battery_fails: (system id, simulated time)."""

    drop: float = 0.0
    latency: float = 0.0
    kills: list[tuple[int, float]] = field(default_factory=list)
    battery_fails: list[tuple[int, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not 0.0 <= self.drop <= 1.0:
            raise ValueError("drop must be a probability in [0, 1]")
        if self.latency < 0:
            raise ValueError("latency must be >= 0")


class LinkFaults:
    """Seeded decisions about individual datagrams."""

    def __init__(self, plan: FaultPlan, seed: int) -> None:
        self.plan = plan
        self.rng = random.Random(seed)
        self.dropped = 0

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
