"""COMMAND_LONG with PX4's acknowledgement rules: wait for the ACK, retry, explain refusals.

PX4 answers every COMMAND_LONG addressed to it with a COMMAND_ACK naming the command;
IN_PROGRESS means "wait longer", anything but ACCEPTED is a refusal, and the reason is
usually in a STATUSTEXT sent just before the ACK. Retries resend with an incremented
``confirmation`` as MAVLink specifies (MAVSDK: 0.5 s timeout, 3 retries; the policy here:
:mod:`~swarm_ctl.mavlink.retry`).
"""

from __future__ import annotations

import asyncio
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.clock import VehicleClock
from swarm_ctl.mavlink import gcs, px4_modes, retry
from swarm_ctl.mavlink.connection import MavConnection
from swarm_ctl.mavlink.fleet import FleetState
from swarm_ctl.mavlink.mailbox import Mailbox

#: common.xml's MAV_RESULT_CANCELLED, which pymavlink's dialect (2.4.50) does not name.
MAV_RESULT_CANCELLED = 6

#: The commands swarm-ctl sends, as refusal messages name them.
NAMES = {
    mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: "arm/disarm",
    mavlink2.MAV_CMD_DO_SET_MODE: "set mode",
    mavlink2.MAV_CMD_NAV_LAND: "land",
    mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH: "return to launch",
    mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL: "set message interval",
    mavlink2.MAV_CMD_REQUEST_MESSAGE: "request message",
}


def result_name(result: int) -> str:
    """MAV_RESULT's name without its prefix, e.g. 2 → ``DENIED`` ("?" if unknown)."""
    if result == MAV_RESULT_CANCELLED:
        return "CANCELLED"
    entry = mavlink2.enums["MAV_RESULT"].get(result)
    if entry is None or entry.name.endswith("_ENUM_END"):
        return "?"
    return str(entry.name).removeprefix("MAV_RESULT_")


class CommandError(Exception):
    """A command the vehicle refused or never acknowledged."""

    def __init__(self, system_id: int, command: int, result: str, text: str = "") -> None:
        self.system_id = system_id
        self.command = command
        self.result = result
        self.text = text
        what = NAMES.get(command, f"command {command}")
        why = f": {text}" if text else ""
        self.detail = f"refused {what} ({result}){why}"  # the message without the vehicle
        super().__init__(f"vehicle {system_id} {self.detail}")


def ack_mailbox() -> Mailbox:
    """COMMAND_ACKs routed by (vehicle row, command)."""
    return Mailbox(lambda msg: msg.command)


def ack_is_ours(ack: Any) -> bool:
    """A COMMAND_ACK addressed to this ground station (or to 0, anyone).

    Another ground station on the same link gets the ACKs of its own commands; taking
    one of those as ours would confirm a command the vehicle never had from us."""
    return gcs.addressed_to_us(ack.target_system, ack.target_component)


async def command_long(
    conn: MavConnection,
    fleet: FleetState,
    acks: Mailbox,
    clock: VehicleClock,
    command: int,
    params: tuple[float, ...],
    timeout: float = retry.ANSWER_TIMEOUT,
    retries: int = retry.COMMAND_TRIES - 1,
    in_progress_timeout: float = 10.0,
) -> None:
    """Send a command to vehicle ``conn.index`` and wait for ACCEPTED.

    ``timeout`` is wall seconds per try (a network property, not a vehicle one).
    Raises :class:`CommandError` on a refusal or when no ACK comes after all retries.
    """
    i = conn.index
    system_id = int(fleet.expected_system_ids[i])
    p = (tuple(params) + (0.0,) * 7)[:7]
    queue = acks.expect(i, command)
    since = clock.now()
    try:
        for confirmation in range(retries + 1):
            conn.send(
                mavlink2.MAVLink_command_long_message(
                    system_id, mavlink2.MAV_COMP_ID_AUTOPILOT1, command, confirmation, *p
                )
            )
            wait = timeout
            while True:
                try:
                    ack = await asyncio.wait_for(queue.get(), wait)
                except TimeoutError:
                    break
                if ack.result == mavlink2.MAV_RESULT_IN_PROGRESS:
                    wait = in_progress_timeout
                    continue
                if ack.result == mavlink2.MAV_RESULT_ACCEPTED:
                    return
                # PX4 sends the reason as STATUSTEXT before the ACK; the receive path
                # handles datagrams in order, so it is already in the fleet state
                text = fleet.recent_text(i, since)
                raise CommandError(system_id, command, result_name(ack.result), text)
        tries = f"no COMMAND_ACK after {retries + 1} tries"
        raise CommandError(system_id, command, "no answer", tries)
    finally:
        acks.done(i, command)


def set_mode_params(mode: str) -> tuple[float, ...]:
    """DO_SET_MODE params for a PX4 mode name."""
    main, sub = px4_modes.encode(mode)
    return (float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub))
