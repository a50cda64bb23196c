"""Which vehicles stay in the formation: pure rules over the fleet's telemetry.

A vehicle that is silent, out of OFFBOARD, in failsafe, disarmed or on a critical
battery leaves the formation for good (the rules and their reasons are at
:func:`check`). The control core rebuilds the rest of the swarm without it (active
mask) and re-elects a lost leader; below ``min_vehicles`` the mission aborts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.mavlink import px4_modes
from swarm_ctl.mavlink.fleet import BoolArray, FleetState

OFFBOARD_MAIN_MODE, _ = px4_modes.encode("OFFBOARD")
#: below this height above home (m) a vehicle PX4 reports on the ground never left it
GROUND_ALT = 1.0
#: when every vehicle falls silent at once, this many link timeouts pass before any is
#: dropped (see :func:`silent`)
COMMON_SILENCE_FACTOR = 3.0


@dataclass(frozen=True)
class Drop:
    """Vehicle row ``index`` (mission id ``vehicle_id``) left the formation at vehicle
    time ``t`` for ``reason``."""

    index: int
    vehicle_id: int
    t: float
    reason: str
    action: str = ""  # what the ground station must command ("land"), or nothing


def check(
    fleet: FleetState,
    active: BoolArray,
    now: float,
    link_timeout: float,
    vehicle_ids: Sequence[int],
) -> tuple[Drop, ...]:
    """Drops among the ``active`` vehicles at time ``now`` (vectorised, no I/O);
    ``vehicle_ids`` are the mission's ids of the rows, for naming the drops."""
    main_mode = px4_modes.main_mode(fleet.custom_mode)
    on_ground = (fleet.landed == mavlink2.MAV_LANDED_STATE_ON_GROUND) & (fleet.alt < GROUND_ALT)
    reasons = (
        # nothing heard for the mission's link timeout (vehicle time)
        ("silent", silent(fleet, active, now, link_timeout)),
        # CRITICAL/EMERGENCY system status
        ("failsafe", fleet.failsafe()),
        # disarmed before it left the ground: PX4's COM_DISARM_PRFLT as the climb
        # begins (it stays on the ground, nothing fell)
        ("disarmed on the ground", ~fleet.armed & on_ground),
        # disarmed in the air, or disarmed under us
        ("disarmed", ~fleet.armed),
        # out of OFFBOARD after we put it there: a pilot took over, or PX4's own
        # failsafe switched mode; we must not fight either
        ("not offboard", main_mode != OFFBOARD_MAIN_MODE),
        # CRITICAL or worse while PX4 keeps it in OFFBOARD (COM_LOW_BAT_ACT = 0, PX4's
        # default, only warns): we land it ourselves. When PX4's battery failsafe has
        # switched mode, "not offboard" comes first and the vehicle is PX4's.
        ("battery critical", fleet.battery_critical()),
    )
    left = active.copy()
    drops = []
    for reason, bad in reasons:
        for i in np.flatnonzero(left & bad):
            detail = reason
            if reason == "not offboard":
                detail = f"not offboard (now {fleet.mode(int(i))})"
            action = "land" if reason == "battery critical" else ""
            drops.append(Drop(int(i), int(vehicle_ids[int(i)]), now, detail, action))
        left &= ~bad
    return tuple(drops)


def silent(fleet: FleetState, active: BoolArray, now: float, link_timeout: float) -> BoolArray:
    """Vehicles not heard for ``link_timeout`` while another vehicle was heard since, or
    for COMMON_SILENCE_FACTOR link timeouts when nobody was.

    One vehicle going quiet while the others talk is that vehicle. Every vehicle going
    quiet at the same moment has a common cause: a simulator the host stopped for a
    moment (its vehicles' clocks stopped too, so none of them missed anything), the
    controller's own link, one radio for the whole swarm. Dropping them all at once
    would abort the mission over a stall; and if the link is really gone, PX4's own
    offboard-loss failsafe (COM_OF_LOSS_T) has them, whatever we decide.
    """
    heard = fleet.heard
    newest = float(np.max(heard[active])) if active.any() else -np.inf
    quiet = (newest - heard) > link_timeout
    if now - newest > COMMON_SILENCE_FACTOR * link_timeout:
        quiet = np.ones_like(quiet)
    return np.asarray(quiet & ~fleet.link_ok(now, link_timeout))
