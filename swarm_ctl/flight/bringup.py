"""Bring-up of one vehicle: link and identity, what it reports, parameters, offboard, arming.

Each step has a deadline in vehicle time and says in one sentence why it failed, so
``swarm-ctl fly`` can tell the operator "vehicle 3 refused arming: Arming denied:
no offboard signal" rather than hang. Whether a vehicle may take off at all is the
pre-flight check's (:mod:`swarm_ctl.flight.check`), which asks through these steps.
The order is PX4's: stream setpoints first (offboard proof of life), then switch to
OFFBOARD, then arm.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.mavlink import commands as cmd
from swarm_ctl.mavlink import param_protocol, px4_modes, retry
from swarm_ctl.mavlink.fleet import BoolArray
from swarm_ctl.mavlink.swarm import Swarm

POLL = 0.05  # vehicle seconds between looks at the telemetry
FOREIGN_WAIT = 3.0  # vehicle seconds of hearing only another system id before giving up
#: vehicle seconds to wait for a HEARTBEAT (PX4 sends 1 Hz) newer than an unanswered
#: command, the only source of the armed state and the mode
STATE_WAIT = 2.5
OFFBOARD = px4_modes.custom_mode("OFFBOARD")
#: where bring-up tells what it did about a command it could not confirm
Note = Callable[[str], None]


class BringUpError(Exception):
    """A vehicle that cannot join the flight; the message says why."""

    def __init__(self, vehicle_id: int, reason: str, armed: bool = False) -> None:
        super().__init__(f"vehicle {vehicle_id}: {reason}")
        self.vehicle_id = vehicle_id
        self.reason = reason
        self.armed = armed  # it may still be armed: we could not see it disarm


async def until(swarm: Swarm, condition: Callable[[], bool], timeout: float) -> bool:
    """Poll ``condition()`` on telemetry until true or ``timeout`` vehicle seconds pass."""
    deadline = swarm.clock.now() + timeout
    while not condition():
        if swarm.clock.now() > deadline:
            return False
        await swarm.clock.sleep(POLL)
    return True


async def connect(swarm: Swarm, i: int, timeout: float) -> None:
    """Wait for the expected system id's HEARTBEAT on link ``i``."""
    fleet, vehicle_id, system_id = swarm.fleet, swarm.vehicle_ids[i], swarm.system_ids[i]
    link = swarm.conns[i].link
    start = swarm.clock.now()

    def settled() -> bool:
        # another id answering for a while and ours never: a wiring error, say so now
        wrong = bool(fleet.foreign[i]) and swarm.clock.now() - start > FOREIGN_WAIT
        return bool(fleet.heard_system_id[i] == system_id) or wrong

    await until(swarm, settled, timeout)
    if fleet.heard_system_id[i] == system_id:
        if fleet.autopilot[i] != mavlink2.MAV_AUTOPILOT_PX4:
            raise BringUpError(
                vehicle_id,
                f"link {link}: system {system_id} is not PX4 (HEARTBEAT autopilot "
                f"{int(fleet.autopilot[i])}, PX4 is {mavlink2.MAV_AUTOPILOT_PX4}); "
                "swarm-ctl speaks PX4's modes only",
            )
        return
    if fleet.foreign[i]:
        seen = ", ".join(str(other) for other in sorted(fleet.foreign[i]))
        raise BringUpError(
            vehicle_id, f"link {link} answers with system id {seen}, expected {system_id}"
        )
    if swarm.conns[i].endpoint.shared:
        strangers = sorted(s.system_id for s in swarm.strangers(i))
        heard = f"; it hears unknown system id(s) {strangers}" if strangers else ""
        raise BringUpError(
            vehicle_id,
            f"no heartbeat from system {system_id} on shared link {link} within {timeout:g} s"
            + heard,
        )
    raise BringUpError(vehicle_id, f"no heartbeat on link {link} within {timeout:g} s")


def check_identities(swarm: Swarm) -> list[str]:
    """Problems with system ids across links: wrong ones and duplicates."""
    fleet = swarm.fleet
    problems = []
    owner = {
        system_id: i
        for i, system_id in enumerate(swarm.system_ids)
        if fleet.heard_system_id[i] == system_id
    }
    heard_elsewhere = [
        (i, system_id) for i, seen in enumerate(fleet.foreign) for system_id in sorted(seen)
    ]
    for endpoint in swarm.endpoints:  # a shared link's unknown ids, once per link
        row = endpoint.rows[0]
        heard_elsewhere += [(row, s) for s in sorted(endpoint.strangers)]
    for i, system_id in heard_elsewhere:
        if system_id in owner:
            problems.append(
                f"system id {system_id} is heard on link {swarm.conns[i].link} and on "
                f"link {swarm.conns[owner[system_id]].link}: duplicate system id"
            )
    return problems


async def request_rates(swarm: Swarm, i: int, rates: dict[str, float]) -> None:
    """SET_MESSAGE_INTERVAL for each stream (0 Hz → -1 µs: off); raise on refusal."""
    for name, hz in rates.items():
        msgid = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")
        interval = 1e6 / hz if hz > 0 else -1.0
        try:
            await cmd.command_long(
                swarm.conns[i],
                swarm.fleet,
                swarm.acks,
                swarm.clock,
                mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                (float(msgid), interval),
                retries=retry.SETUP_COMMAND_TRIES - 1,  # nothing armed yet: no hurry
            )
        except cmd.CommandError as exc:
            raise BringUpError(
                swarm.vehicle_ids[i], f"cannot set {name} to {hz:g} Hz: {exc}"
            ) from None


async def apply_params(swarm: Swarm, i: int, params: dict[str, float]) -> None:
    """Set the mission's PX4 parameters on vehicle ``i`` (refused while armed by PX4)."""
    for name, value in params.items():
        try:
            await param_protocol.set_param(
                swarm.conns[i], swarm.params, swarm.system_ids[i], name, value
            )
        except param_protocol.ParamError as exc:
            raise BringUpError(swarm.vehicle_ids[i], exc.detail) from None


async def request_state(swarm: Swarm, i: int) -> None:
    """Ask vehicle ``i`` once for what places it and its GPS, not waiting for the streams.

    PX4 streams HOME_POSITION slowly (0.5 Hz) and GPS_GLOBAL_ORIGIN only when the origin
    is set; ask for both now, as MAVSDK does for home (the origin places the local frame
    directly, see FleetState). GPS_RAW_INT too, which the stub streams only on request.
    Refusals are expected and harmless: older firmware refuses the origin (then the
    periodic HOME_POSITION will do), and PX4 denies GPS_RAW_INT while streaming it anyway.
    """
    for message_id in (
        mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
        mavlink2.MAVLINK_MSG_ID_HOME_POSITION,
        mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT,
    ):
        with contextlib.suppress(cmd.CommandError):
            await cmd.command_long(
                swarm.conns[i],
                swarm.fleet,
                swarm.acks,
                swarm.clock,
                mavlink2.MAV_CMD_REQUEST_MESSAGE,
                (message_id,),
            )


async def read_params(swarm: Swarm, i: int, names: Sequence[str]) -> dict[str, float | str]:
    """Each parameter's value on vehicle ``i``, or why it could not be read."""
    out: dict[str, float | str] = {}
    for name in names:
        try:
            out[name], _ = await param_protocol.read_param(
                swarm.conns[i], swarm.params, swarm.system_ids[i], name
            )
        except param_protocol.ParamError as exc:
            out[name] = exc.detail
    return out


async def offboard_and_arm(swarm: Swarm, i: int, note: Note | None = None) -> None:
    """:func:`enter_offboard`, then :func:`arm`: one vehicle's whole bring-up."""
    await enter_offboard(swarm, i, note)
    await arm(swarm, i, note)


async def enter_offboard(swarm: Swarm, i: int, note: Note | None = None) -> None:
    """Stream zero-velocity setpoints and switch to OFFBOARD; raise on refusal.

    The setpoints keep streaming after it returns (PX4 leaves OFFBOARD within
    COM_OF_LOSS_T without them), until :func:`arm` fails or the flight stops them. A
    mode change whose COMMAND_ACK never came is judged by the vehicle's next HEARTBEAT
    (``note`` says so).
    """
    row = _row(swarm, i)
    swarm.start_streaming(row)
    sent = swarm.setpoints_sent
    # two setpoint periods of proof of life before the switch (PX4 needs one)
    await until(swarm, lambda: swarm.setpoints_sent >= sent + 2, 2.0)
    try:
        await _confirmed(
            swarm, i, mavlink2.MAV_CMD_DO_SET_MODE, cmd.set_mode_params("OFFBOARD"), _tell(note)
        )
    except cmd.CommandError as exc:
        swarm.stop_streaming(row)
        raise BringUpError(swarm.vehicle_ids[i], exc.detail) from None


async def arm(swarm: Swarm, i: int, note: Note | None = None) -> None:
    """Arm a vehicle in OFFBOARD (after :func:`enter_offboard`); raise on refusal.

    Never leaves a half-done ARM behind: one whose COMMAND_ACK never came is judged by
    the next HEARTBEAT; armed but not usable, the vehicle is disarmed again, and one
    whose state cannot be read is sent a DISARM to be sure. The raised
    :class:`BringUpError` says (``armed``) if it may still be armed.
    """
    fleet, vehicle_id, row, tell = swarm.fleet, swarm.vehicle_ids[i], _row(swarm, i), _tell(note)
    try:
        await _confirmed(swarm, i, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), tell)
    except cmd.CommandError as exc:
        swarm.stop_streaming(row)
        still = exc.result == NO_ANSWER and not await undo_arm(
            swarm, i, tell, "its ARM was not acknowledged"
        )
        raise BringUpError(vehicle_id, exc.detail, armed=still) from None
    if not await until(swarm, lambda: bool(fleet.armed[i]), 3.0):
        swarm.stop_streaming(row)
        still = not await undo_arm(swarm, i, tell, "it accepted arming but never reported armed")
        reason = "arming was accepted but the vehicle does not report armed"
        raise BringUpError(vehicle_id, reason, armed=still)


def _row(swarm: Swarm, i: int) -> BoolArray:
    row = np.zeros(swarm.fleet.n, bool)
    row[i] = True
    return row


def _tell(note: Note | None) -> Note:
    return note or (lambda _message: None)


NO_ANSWER = "no answer"  # CommandError.result when no COMMAND_ACK came


def _usable(swarm: Swarm, i: int, command: int) -> bool:
    """Whether the state shows ``command`` of :func:`offboard_and_arm` done as asked."""
    fleet = swarm.fleet
    if command == mavlink2.MAV_CMD_DO_SET_MODE:
        return bool(fleet.custom_mode[i] == OFFBOARD)
    return bool(fleet.armed[i] and fleet.custom_mode[i] == OFFBOARD)


async def _fresh_state(swarm: Swarm, i: int) -> bool:
    """Until a HEARTBEAT newer than now arrives (True), or STATE_WAIT passes (False)."""
    since = swarm.clock.now()
    return await until(swarm, lambda: bool(swarm.fleet.heartbeat_at[i] > since), STATE_WAIT)


async def _confirmed(
    swarm: Swarm, i: int, command: int, params: tuple[float, ...], note: Note
) -> None:
    """``command`` acknowledged, or, when no ACK came, seen done in the vehicle's state."""
    try:
        await cmd.command_long(
            swarm.conns[i], swarm.fleet, swarm.acks, swarm.clock, command, params
        )
    except cmd.CommandError as exc:
        if exc.result != NO_ANSWER or not await _fresh_state(swarm, i):
            raise
        if not _usable(swarm, i, command):
            raise
        what = cmd.NAMES.get(command, f"command {command}")
        note(
            f"vehicle {swarm.vehicle_ids[i]}: {what} not acknowledged, but it reports "
            f"{swarm.fleet.mode(i)}{', armed' if swarm.fleet.armed[i] else ''}: going on"
        )


async def undo_arm(swarm: Swarm, i: int, note: Note, why: str) -> bool:
    """Disarm vehicle ``i``, still on the ground, that will not fly (``why``); True once a
    fresh HEARTBEAT shows it disarmed. Never forced: PX4 refuses to disarm in the air."""
    fleet, vehicle_id = swarm.fleet, swarm.vehicle_ids[i]
    if await _fresh_state(swarm, i) and not fleet.armed[i]:
        return True  # nothing was done: nothing to undo
    for _ in range(2):
        with contextlib.suppress(cmd.CommandError):  # its ACK may be lost as well
            await cmd.command_long(
                swarm.conns[i],
                fleet,
                swarm.acks,
                swarm.clock,
                mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
                (0.0,),
            )
        if await _fresh_state(swarm, i) and not fleet.armed[i]:
            note(f"vehicle {vehicle_id}: disarmed again on the ground: {why}")
            return True
    note(f"vehicle {vehicle_id}: may still be armed on the ground ({why}); disarm it by hand")
    return False
