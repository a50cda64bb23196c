"""Faults for tests: packet loss and latency on every link, a vehicle going silent, a failing
battery, a battery not fully charged at boot, lost COMMAND_ACKs. The same plan comes from
the command line (``--drop``, ``--latency``, ``--kill ID@T``, ``--battery-fail ID@T``,
``--battery-charge ID=FRACTION``, ``--drop-ack ID[:COMMAND]@T``) or from Python, and can
be changed at run time. Every time is simulated (vehicle) time, so a plan means the same
flight at any ``--speed``; the vehicle ids are checked against the stub's vehicles before
anything starts (:meth:`FaultPlan.check`).
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2


def parse_at(text: str) -> tuple[int, float]:
    """``ID@T``: system id and simulated time in seconds."""
    try:
        sysid, t = text.split("@")
        at = int(sysid), float(t)
    except ValueError as exc:
        raise ValueError(f"expected SYSID@SECONDS, got {text!r}") from exc
    if not (math.isfinite(at[1]) and at[1] >= 0):
        raise ValueError(f"{text!r}: the time must be a number of seconds >= 0")
    return at


def parse_command(text: str) -> int:
    """A MAV_CMD by number or pymavlink name, with or without ``MAV_CMD_`` (``400``,
    ``COMPONENT_ARM_DISARM``, ``MAV_CMD_DO_SET_MODE``)."""
    if text.isdigit():
        return int(text)
    name = text.upper()
    value = getattr(mavlink2, name if name.startswith("MAV_CMD_") else f"MAV_CMD_{name}", None)
    if not isinstance(value, int):
        raise ValueError(f"{text!r} is not a MAV_CMD name or number (e.g. COMPONENT_ARM_DISARM)")
    return value


#: one lost-ACK fault: system id, the command whose ACKs are lost (None: every one), from t
AckDrop = tuple[int, int | None, float]


def parse_ack_drop(text: str) -> AckDrop:
    """``ID[:COMMAND]@T``: from simulated time T on, vehicle ID carries out the commands
    it is sent but its COMMAND_ACKs (of COMMAND only, if given) are lost."""
    who, sep, when = text.partition("@")
    sysid, _, command = who.partition(":")
    if not sep or not sysid.strip().isdigit():
        raise ValueError(f"expected SYSID[:COMMAND]@SECONDS, got {text!r}")
    _, t = parse_at(f"{sysid}@{when}")
    return int(sysid), parse_command(command.strip()) if command else None, t


def parse_charge(text: str) -> tuple[int, float]:
    """``ID=FRACTION``: system id and the battery's charge at boot (0..1)."""
    try:
        sysid, charge = text.split("=")
        return int(sysid), float(charge)
    except ValueError as exc:
        raise ValueError(f"expected SYSID=FRACTION, got {text!r}") from exc


@dataclass
class FaultPlan:
    """drop: probability a datagram is lost, each way; latency: simulated seconds added
    each way; kills / battery_fails: (system id, simulated time); charges: (system id,
    charge 0..1 at boot) for batteries not full when the vehicle starts; ack_drops: lost
    COMMAND_ACKs (:data:`AckDrop`)."""

    drop: float = 0.0
    latency: float = 0.0
    kills: list[tuple[int, float]] = field(default_factory=list)
    battery_fails: list[tuple[int, float]] = field(default_factory=list)
    charges: list[tuple[int, float]] = field(default_factory=list)
    ack_drops: list[AckDrop] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not 0.0 <= self.drop <= 1.0:
            raise ValueError("drop must be a probability in [0, 1]")
        if not (math.isfinite(self.latency) and self.latency >= 0):
            raise ValueError("latency must be a number of seconds >= 0")
        for sysid, charge in self.charges:
            if not 0.0 <= charge <= 1.0:
                raise ValueError(f"battery charge of {sysid} must be in [0, 1], got {charge:g}")

    def check(self, sysids: Iterable[int]) -> None:
        """Every fault must name one of the stub's vehicles: a fault for a vehicle that
        is not there is a mistake in the test, caught before anything starts."""
        known = set(sysids)
        faults = [
            *((f"--kill={sysid}@{t:g}", sysid) for sysid, t in self.kills),
            *((f"--battery-fail={sysid}@{t:g}", sysid) for sysid, t in self.battery_fails),
            *((f"--drop-ack={sysid}@{t:g}", sysid) for sysid, _, t in self.ack_drops),
            *((f"--battery-charge={sysid}={c:g}", sysid) for sysid, c in self.charges),
        ]
        for fault, sysid in faults:
            if sysid not in known:
                raise ValueError(
                    f"{fault}: no vehicle has system id {sysid} "
                    f"(the stub's are {_ranges(sorted(known))})"
                )


def _ranges(ids: list[int]) -> str:
    """``1..5`` for consecutive ids, else the list."""
    if ids and ids == list(range(ids[0], ids[-1] + 1)):
        return f"{ids[0]}..{ids[-1]}" if len(ids) > 1 else str(ids[0])
    return ", ".join(str(i) for i in ids)


class LinkFaults:
    """Which datagrams are lost: the plan's loss on every link, each vehicle's extra loss per
    direction, and links cut for good; seeded, so a run repeats."""

    def __init__(self, plan: FaultPlan, seed: int, vehicles: int = 0) -> None:
        self.plan = plan
        self.rng = random.Random(seed)
        self.dropped = 0
        self.acks_dropped = 0  # COMMAND_ACKs lost to the plan's ack_drops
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
        self._ack_drops = sorted(plan.ack_drops, key=lambda drop: drop[2])

    def due(self, now: float) -> tuple[list[int], list[int]]:
        """System ids whose link dies, and whose battery fails, by ``now``."""
        return _pop_due(self._kills, now), _pop_due(self._battery_fails, now)

    def ack_lost(self, sysid: int, command: int, now: float) -> bool:
        """True if vehicle ``sysid``'s COMMAND_ACK for ``command`` is lost at ``now``."""
        return any(
            who == sysid and (which is None or which == command) and now >= t
            for who, which, t in self._ack_drops
        )


def _pop_due(pending: list[tuple[float, int]], now: float) -> list[int]:
    due = []
    while pending and pending[0][0] <= now:
        due.append(pending.pop(0)[1])
    return due
