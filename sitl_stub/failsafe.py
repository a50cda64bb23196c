"""Failsafes as PX4's failsafe framework decides them (``src/modules/commander/failsafe/``).

Which action each cause asks for (COM_OBL_RC_ACT, NAV_DLL_ACT, COM_LOW_BAT_ACT), which of
two active failsafes wins (the more severe action), and when to act. A cause the pilot
may take over only after a warning (GCS loss, battery: ``UserTakeoverAllowed::Auto``)
holds for COM_FAIL_ACT_T first; a mode fallback (offboard loss) acts at once. The
commander applies the decisions.
"""

from __future__ import annotations

from dataclasses import dataclass

from .battery import BatteryWarning
from .modes import Mode

DISARM = "disarm"
FailsafeAction = Mode | str  # a Mode to switch to, or DISARM

#: PX4's failsafe Action order (``failsafe/framework.h``); disarm outranks them all
_SEVERITY = {
    Mode.POSCTL: 2, Mode.ALTCTL: 3, Mode.STABILIZED: 4, Mode.LOITER: 5, Mode.RTL: 6, Mode.LAND: 7,
}  # fmt: skip
_DISARM_SEVERITY = 9


def severity(action: FailsafeAction) -> int:
    """How severe an action is: the most severe active failsafe wins."""
    if isinstance(action, Mode):
        return _SEVERITY.get(action, _DISARM_SEVERITY)
    return _DISARM_SEVERITY


def offboard_loss_action(com_obl_rc_act: int, manual_alive: bool) -> FailsafeAction:
    """COM_OBL_RC_ACT. Position, altitude and stabilized need RC: without it PX4's
    fallback chain (``failsafe.cpp``, ``checkModeFallback``: position → altitude →
    stabilized, then "the intended mode cannot run") ends in Return."""
    manual = {0: Mode.POSCTL, 1: Mode.ALTCTL, 2: Mode.STABILIZED}
    if com_obl_rc_act in manual:
        return manual[com_obl_rc_act] if manual_alive else Mode.RTL
    return {3: Mode.RTL, 4: Mode.LAND, 5: Mode.LOITER}.get(com_obl_rc_act, DISARM)


def gcs_loss_action(nav_dll_act: int) -> FailsafeAction:
    """NAV_DLL_ACT (1 and up; 0 disables the GCS-loss failsafe)."""
    return {1: Mode.LOITER, 2: Mode.RTL, 3: Mode.LAND}.get(nav_dll_act, DISARM)


def battery_action(com_low_bat_act: int, level: BatteryWarning) -> Mode | None:
    """COM_LOW_BAT_ACT at a new warning level: None warns only."""
    if com_low_bat_act == 0 or level < BatteryWarning.CRITICAL:
        return None
    if com_low_bat_act == 2 or level >= BatteryWarning.EMERGENCY:
        return Mode.LAND
    return Mode.RTL


@dataclass
class Failsafe:
    """An active failsafe: what caused it, when, and the action after the hold delay."""

    cause: str
    since: float
    action: FailsafeAction
    delay: float  # hold before acting: COM_FAIL_ACT_T, or 0.0 (mode fallback, no second hold)
    holds: bool = False  # Hold while the delay runs
    acted: bool = False
    sticky: bool = False  # cleared only by a mode change or disarm once acted


class Failsafes:
    """The one active failsafe, if any."""

    def __init__(self) -> None:
        self.active: Failsafe | None = None

    def start(
        self,
        now: float,
        cause: str,
        action: FailsafeAction,
        hold_time: float,
        *,
        sticky: bool = False,
        delayed: bool = True,
    ) -> Failsafe | None:
        """Enter a failsafe, replacing an active one only if ``action`` is more severe.

        ``delayed``: hold for ``hold_time`` (COM_FAIL_ACT_T) before acting, unless a
        failsafe had already acted (PX4 does not hold twice). Returns the new failsafe,
        or None if the active one stays."""
        old = self.active
        if old is not None and severity(action) <= severity(old.action):
            return None
        holds = delayed and not (old is not None and old.acted)
        delay = hold_time if holds else 0.0
        self.active = Failsafe(cause, now, action, delay, holds=holds, sticky=sticky)
        return self.active

    def due(self, now: float) -> Failsafe | None:
        """The active failsafe if its action is due now (it is then marked acted)."""
        active = self.active
        if active is None or active.acted or now - active.since < active.delay:
            return None
        active.acted = True
        return active

    def clear(self) -> Failsafe | None:
        """End the active failsafe because its cause went away (not a sticky one that
        acted); returns what ended."""
        active = self.active
        if active is None or (active.sticky and active.acted):
            return None
        self.active = None
        return active
