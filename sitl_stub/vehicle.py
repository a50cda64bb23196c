"""One simulated PX4 vehicle as the server sees it: messages and time in, actions out.

No sockets, no clocks: the server feeds ``handle`` decoded MAVLink messages with the
simulated time and a snapshot of the point mass, calls ``update`` on a fixed period, and
carries out the returned ``actions``; ``guidance`` is what the dynamics track. Behind
this facade, ``receiver`` routes the messages and ``commander`` holds the state
machines. Where the stub departs from PX4, ``docs/px4-behaviour.md`` says why.
"""

from __future__ import annotations

from typing import Any

from .actions import Action
from .battery import Battery
from .commander import Commander
from .dynamics import Guidance, Kin, Vec3
from .failsafe import Failsafe
from .flight_log import FlightLog, FlightLogEntry
from .modes import Mode
from .params import ParamStore
from .receiver import Receiver
from .vehicle_config import VehicleConfig

__all__ = ["Vehicle", "VehicleConfig"]


class Vehicle:
    """One vehicle: its configuration, parameters, flight log and state machines."""

    def __init__(self, cfg: VehicleConfig, params: ParamStore | None = None) -> None:
        self.cfg = cfg
        self.params = ParamStore() if params is None else params
        self.params.set("MAV_SYS_ID", cfg.sysid)
        self.flight_log = FlightLog()
        self.commander = Commander(self.params, self.flight_log)
        self.commander.navigator.origin_alt = cfg.origin_alt
        self.receiver = Receiver(cfg, self.commander)
        self.flight_log.add(0.0, f"boot {self.commander.mode.label}")

    def handle(self, msg: Any, sender: tuple[int, int], now: float, kin: Kin) -> list[Action]:
        """React to one message from (system, component) ``sender``."""
        return self.receiver.handle(msg, sender, now, kin)

    def update(self, now: float, kin: Kin, dt: float) -> list[Action]:
        """Advance the timers by ``dt`` to ``now``."""
        return self.commander.update(now, kin, dt)

    def record(self, t: float, event: str) -> None:
        """Add an outside event (a fault) to the flight log."""
        self.flight_log.add(t, event)

    def set_charge(self, charge: float) -> None:
        """Fault injection: the battery holds ``charge`` (0..1), as a pack put in half full."""
        self.commander.battery.charge = charge

    def fail_battery(self) -> None:
        """Fault injection: the battery reports failure and collapses to empty."""
        self.commander.battery.fail()

    # ------------------------------------------------- what the server reads
    @property
    def log(self) -> list[FlightLogEntry]:
        return self.flight_log.entries

    @property
    def mode(self) -> Mode:
        return self.commander.mode

    @property
    def armed(self) -> bool:
        return self.commander.armed

    @property
    def in_air(self) -> bool:
        return self.commander.in_air

    @property
    def home(self) -> Vec3:
        return self.commander.home

    @property
    def failsafe(self) -> Failsafe | None:
        return self.commander.failsafe

    @property
    def guidance(self) -> Guidance:
        return self.commander.guidance

    def take_guidance_change(self) -> bool:
        """True once after each change of ``guidance``."""
        changed = self.commander.guidance_dirty
        self.commander.guidance_dirty = False
        return changed

    @property
    def landed_state(self) -> int:
        return self.commander.landed_state

    @property
    def system_status(self) -> int:
        return self.commander.system_status

    def health_ok(self) -> bool:
        return self.commander.health_ok()

    def arming_refusal(self, now: float) -> str | None:
        return self.commander.arming_refusal(now)

    @property
    def setpoint_seen(self) -> bool:
        """A valid offboard setpoint has arrived since boot (PX4's OFFBOARD control flags
        keep the last one's: OFFBOARD controls the attitude from then on)."""
        return self.commander.inputs.setpoint is not None

    def offboard_signal(self, now: float) -> bool:
        return self.commander.inputs.offboard_signal(now)

    @property
    def last_setpoint(self) -> float:
        return self.commander.inputs.last_setpoint

    @property
    def setpoints_dropped(self) -> int:
        return self.commander.inputs.setpoints_dropped

    @property
    def setpoints_accepted(self) -> int:
        return self.commander.inputs.setpoints_accepted

    @property
    def battery(self) -> Battery:
        return self.commander.battery

    @property
    def battery_failed(self) -> bool:
        return self.commander.battery.failed
