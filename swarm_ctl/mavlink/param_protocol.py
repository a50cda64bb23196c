"""PX4 parameters over MAVLink: read and set with verification (PARAM_* protocol).

PX4 answers PARAM_REQUEST_READ and PARAM_SET with PARAM_VALUE; a set is only done when
the echoed value equals the one asked for. INT32 parameters travel "bytewise" (the
int's four bytes in the float field), so a set first reads the parameter to learn its
type. Used at bring-up to apply a mission's ``flight.px4_params`` and to check that
the vehicles' own limits (MPC_XY_VEL_MAX, MPC_ACC_HOR_MAX) let them follow the
mission's speed and acceleration.
"""

from __future__ import annotations

import asyncio
import math
import struct
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.mavlink import retry
from swarm_ctl.mavlink.connection import MavConnection
from swarm_ctl.mavlink.mailbox import Mailbox

#: The MAV_PARAM_TYPEs whose values travel bytewise (PX4 uses INT32 only).
INT_TYPES = frozenset(
    (
        mavlink2.MAV_PARAM_TYPE_UINT8,
        mavlink2.MAV_PARAM_TYPE_INT8,
        mavlink2.MAV_PARAM_TYPE_UINT16,
        mavlink2.MAV_PARAM_TYPE_INT16,
        mavlink2.MAV_PARAM_TYPE_UINT32,
        mavlink2.MAV_PARAM_TYPE_INT32,
        mavlink2.MAV_PARAM_TYPE_UINT64,
        mavlink2.MAV_PARAM_TYPE_INT64,
    )
)


class ParamError(Exception):
    """A parameter that could not be read or set."""

    def __init__(self, system_id: int, detail: str) -> None:
        super().__init__(f"vehicle {system_id}: {detail}")
        self.system_id = system_id
        self.detail = detail  # the message without the vehicle


def param_mailbox() -> Mailbox:
    """PARAM_VALUEs routed by (vehicle row, parameter name)."""
    return Mailbox(lambda msg: _name(msg.param_id))


def _name(param_id: str | bytes) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", "replace")
    return param_id.rstrip("\x00")


def decode(msg: Any) -> float:
    """The parameter's value from PARAM_VALUE (bytewise ints decoded)."""
    if msg.param_type in INT_TYPES:
        return float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
    return float(msg.param_value)


def encode(value: float, param_type: int) -> float:
    """The float to send in PARAM_SET for a parameter of ``param_type``."""
    if param_type in INT_TYPES:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


async def _exchange(
    conn: MavConnection, router: Mailbox, system_id: int, name: str, msg: Any, tries: int
) -> Any:
    queue = router.expect(conn.index, name)
    try:
        for _ in range(tries):
            conn.send(msg)
            try:
                return await asyncio.wait_for(queue.get(), retry.ANSWER_TIMEOUT)
            except TimeoutError:
                continue
        raise ParamError(system_id, f"no PARAM_VALUE for {name} after {tries} tries")
    finally:
        router.done(conn.index, name)


async def read_param(
    conn: MavConnection, router: Mailbox, system_id: int, name: str, tries: int = retry.PARAM_TRIES
) -> tuple[float, int]:
    """(value, MAV_PARAM_TYPE) of parameter ``name``."""
    req = mavlink2.MAVLink_param_request_read_message(
        system_id,
        mavlink2.MAV_COMP_ID_AUTOPILOT1,
        name.encode(),
        -1,  # param_index -1: look the parameter up by name
    )
    msg = await _exchange(conn, router, system_id, name, req, tries)
    return decode(msg), int(msg.param_type)


async def set_param(
    conn: MavConnection,
    router: Mailbox,
    system_id: int,
    name: str,
    value: float,
    tries: int = retry.PARAM_TRIES,
) -> None:
    """Set ``name`` to ``value`` and check the vehicle's echo."""
    _, ptype = await read_param(conn, router, system_id, name, tries)
    wire = encode(value, ptype)
    msg = mavlink2.MAVLink_param_set_message(
        system_id, mavlink2.MAV_COMP_ID_AUTOPILOT1, name.encode(), wire, ptype
    )
    echo = await _exchange(conn, router, system_id, name, msg, tries)
    got = decode(echo)
    if not math.isclose(got, value, rel_tol=1e-6, abs_tol=1e-6):
        raise ParamError(system_id, f"{name} is {got:g} after setting it to {value:g}")
