"""SYS_STATUS's PREARM_CHECK bit says "armable" exactly when the vehicle would arm.

PX4 derives the bit (``src/modules/mavlink/streams/SYS_STATUS.hpp``: the commander's
can-arm flag for the current mode) from the same checks that refuse arming
(``src/modules/commander/HealthAndArmingChecks/``), so a client that waits for it and arms
at once, as MAVSDK users write it (``is_armable``), is never refused. Here: every state the
stub can refuse arming in, through the encoder and the command handler, and the GCS
connection over real UDP on both links. MAVSDK itself: ``test_mavsdk.py``.
"""

from __future__ import annotations

import itertools
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_stub import Stub, StubConfig
from sitl_stub.actions import Out
from sitl_stub.inputs import CENTRED_STICKS
from sitl_stub.modes import Mode
from sitl_stub.telemetry import SYS_STATUS
from sitl_stub.wire import parse_datagram
from tests.stub.conftest import (
    ACCEPTED,
    ARM,
    GCS_COMPID,
    GCS_SYSID,
    TEMP_REJECTED,
    Gcs,
    open_gcs,
    until,
)

PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
NOW = 30.0  # simulated s: long after boot, so "stale" and "never" differ
#: remaining charge, or None for a failed battery; PX4's thresholds BAT_LOW_THR 0.15,
#: BAT_CRIT_THR 0.07, BAT_EMERGEN_THR 0.05
BATTERY = {"full": 1.0, "low": 0.12, "critical": 0.06, "emergency": 0.04, "failed": None}
GCS_HEARD = {"recent": NOW - 1.0, "stale": NOW - 11.0, "never": None}  # COM_DL_LOSS_T 10 s
#: the mode, and whether its input stream (setpoints, sticks) is alive
MODES = [
    (Mode.LOITER, False),
    (Mode.TAKEOFF, False),
    (Mode.LAND, False),
    (Mode.RTL, False),
    (Mode.MISSION, False),
    (Mode.OFFBOARD, True),
    (Mode.OFFBOARD, False),
    (Mode.POSCTL, True),
    (Mode.POSCTL, False),
    (Mode.MANUAL, True),
    (Mode.MANUAL, False),
]


def arranged(battery: str, gcs: str, mode: tuple[Mode, bool], nav_dll_act: int) -> Stub:
    """A stub (never started: no sockets) whose vehicle is in the given state at NOW."""
    stub = Stub(StubConfig(vehicles=1, params={"NAV_DLL_ACT": nav_dll_act}))
    commander = stub.vehicles[0].commander
    inputs = commander.inputs
    charge = BATTERY[battery]
    if charge is None:
        commander.battery.fail()
    else:
        commander.battery.charge = charge
    heard = GCS_HEARD[gcs]
    if heard is not None:
        inputs.gcs_heartbeat(heard)
    kind, live = mode
    if live:
        inputs.last_setpoint = NOW - 0.1
        inputs.manual_control(NOW - 0.1, CENTRED_STICKS)
    commander.set_mode(kind, NOW)
    return stub


def prearm_bit(stub: Stub) -> bool:
    """The PREARM_CHECK health bit of the SYS_STATUS the vehicle would send at NOW."""
    frame = stub.encoder.build(0, SYS_STATUS, stub.fleet.snapshot(NOW))
    status = next(parse_datagram(frame)).msg
    assert not status.onboard_control_sensors_present & PREARM  # PX4 sets it in health only
    return bool(status.onboard_control_sensors_health & PREARM)


def arm_result(stub: Stub) -> tuple[int, list[str]]:
    """What the vehicle answers MAV_CMD_COMPONENT_ARM_DISARM(1) with at NOW, and its texts."""
    arm = mavlink.MAVLink_command_long_message(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
    actions = stub.vehicles[0].handle(arm, (GCS_SYSID, GCS_COMPID), NOW, stub.snapshot.kin(0))
    out = [a for a in actions if isinstance(a, Out)]
    ack = next(a for a in out if a.name == "COMMAND_ACK")
    return ack.fields["result"], [a.fields["text"] for a in out if a.name == "STATUSTEXT"]


STATES = list(itertools.product(BATTERY, GCS_HEARD, MODES, (0, 2)))


@pytest.mark.parametrize(
    ("battery", "gcs", "mode", "nav_dll_act"),
    STATES,
    ids=[f"{b}-{g}-{m.name}{'+live' if live else ''}-dll{d}" for b, g, (m, live), d in STATES],
)
def test_the_bit_says_armable_exactly_when_arming_is_accepted(
    battery: str, gcs: str, mode: tuple[Mode, bool], nav_dll_act: int
) -> None:
    stub = arranged(battery, gcs, mode, nav_dll_act)
    armable = prearm_bit(stub)
    result, texts = arm_result(stub)
    assert armable == (result == ACCEPTED), texts
    if not armable:
        assert result == TEMP_REJECTED and texts and texts[0].startswith("Arming denied")


@pytest.mark.parametrize(
    ("battery", "gcs", "mode", "nav_dll_act", "armable"),
    [
        ("full", "recent", (Mode.LOITER, False), 2, True),
        ("low", "recent", (Mode.LOITER, False), 2, True),  # batteryCheck.cpp: a warning only
        ("critical", "recent", (Mode.LOITER, False), 2, False),  # critical or worse refuses
        ("emergency", "recent", (Mode.LOITER, False), 2, False),
        ("failed", "recent", (Mode.LOITER, False), 2, False),
        ("full", "never", (Mode.LOITER, False), 2, False),  # rcAndDataLinkCheck.cpp
        ("full", "stale", (Mode.LOITER, False), 2, False),
        ("full", "never", (Mode.LOITER, False), 0, True),  # PX4's default: no GCS needed
        ("full", "recent", (Mode.OFFBOARD, False), 2, False),  # offboardCheck.cpp
        ("full", "recent", (Mode.OFFBOARD, True), 2, True),
        ("full", "recent", (Mode.POSCTL, False), 2, False),  # no manual control input
    ],
)
def test_the_verdicts_are_px4s(
    battery: str, gcs: str, mode: tuple[Mode, bool], nav_dll_act: int, armable: bool
) -> None:
    """The refusals PX4 gives in these states (its check named beside each)."""
    assert prearm_bit(arranged(battery, gcs, mode, nav_dll_act)) is armable


# -- the GCS connection, over UDP on both links -------------------------------------------


def sys_status_prearm(msg: Any) -> bool:
    return bool(msg.onboard_control_sensors_health & PREARM)


async def heard(stub: Stub, send: Any) -> None:
    """Send something to the stub and wait until it has read it."""
    before = stub.links.traffic.datagrams_in
    send()
    await until(lambda: stub.links.traffic.datagrams_in > before, timeout=5)


async def fresh_status(g: Gcs) -> Any:
    """A SYS_STATUS built after now: the second from now (the first may have been on its
    way already)."""
    first = await g.wait_type("SYS_STATUS", since=g.mark())
    return await g.wait_type("SYS_STATUS", since=g.messages.index(first) + 1)


@pytest.mark.parametrize("link", ["api", "gcs"])
async def test_prearm_is_false_until_a_gcs_heartbeat_on_either_link(
    link: str, link_ports: tuple[int, int]
) -> None:
    """NAV_DLL_ACT > 0: PX4's commander starts with the GCS connection lost (Commander.cpp)
    and rcAndDataLinkCheck.cpp refuses arming until a GCS heartbeat arrives on any
    instance; SYS_STATUS's PREARM_CHECK bit says so (health only, never present or
    enabled: SYS_STATUS.hpp). An onboard controller's heartbeat is no GCS. Measured on
    PX4 SITL with NAV_DLL_ACT 2: bit clear, arming refused, then set within 0.5 s of the
    first GCS heartbeat, on both links, and arming accepted."""
    base, gcs_port = link_ports
    cfg = StubConfig(vehicles=1, base_port=base, gcs_port=gcs_port, speed=4.0)
    async with Stub(cfg) as stub:
        api, gcs = await open_gcs(base), await open_gcs(gcs_port)
        talker = api if link == "api" else gcs
        for g in (api, gcs):
            status = await fresh_status(g)
            assert not sys_status_prearm(status)
            assert not (status.onboard_control_sensors_present & PREARM)
            assert not (status.onboard_control_sensors_enabled & PREARM)
        mark = talker.mark()
        assert (await talker.command(ARM, 1)).result == TEMP_REJECTED
        text = await talker.wait_type("STATUSTEXT", since=mark)
        # PX4's words for any failed arming check, in its 50-character STATUSTEXT chunks
        assert text.text.startswith("Arming denied: Resolve system health failures")
        companion = mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        await heard(
            stub, lambda: talker.send(mavlink.MAVLink_heartbeat_message(companion, 8, 0, 0, 0, 3))
        )
        for g in (api, gcs):
            assert not sys_status_prearm(await fresh_status(g))
        await heard(stub, talker.heartbeat)
        for g in (api, gcs):
            assert sys_status_prearm(await fresh_status(g))
        assert (await talker.command(ARM, 1)).result == ACCEPTED
        assert stub.vehicles[0].armed
        for g in (api, gcs):
            g.close()


async def test_prearm_drops_once_the_gcs_has_been_quiet_for_com_dl_loss_t(
    link_ports: tuple[int, int],
) -> None:
    base, gcs_port = link_ports
    cfg = StubConfig(
        vehicles=1, base_port=base, gcs_port=gcs_port, speed=4.0, params={"COM_DL_LOSS_T": 3}
    )
    async with Stub(cfg) as stub:
        gcs = await open_gcs(gcs_port)
        t0 = stub.sim_time
        await heard(stub, gcs.heartbeat)
        heartbeat_at = stub.vehicles[0].commander.inputs.last_gcs
        assert t0 <= heartbeat_at and sys_status_prearm(await fresh_status(gcs))
        mark = gcs.mark()
        await gcs.wait_for(
            lambda m: m.get_type() == "SYS_STATUS" and not sys_status_prearm(m),
            timeout=5,
            since=mark,
        )
        quiet = stub.sim_time - heartbeat_at
        assert 3.0 <= quiet <= 3.0 + 1.5, quiet  # COM_DL_LOSS_T, then the next 1 Hz SYS_STATUS
        assert (await gcs.command(ARM, 1)).result == TEMP_REJECTED
        gcs.close()


async def test_without_nav_dll_act_it_arms_with_no_gcs_at_all(
    link_ports: tuple[int, int],
) -> None:
    """NAV_DLL_ACT 0 (PX4's default, and PX4 SITL SIH's): no GCS needed. Measured on PX4
    SITL SIH: the bit set with nothing ever sent to it, and arming accepted."""
    base, gcs_port = link_ports
    cfg = StubConfig(
        vehicles=1, base_port=base, gcs_port=gcs_port, speed=4.0, params={"NAV_DLL_ACT": 0}
    )
    async with Stub(cfg) as stub:
        gcs = await open_gcs(gcs_port)
        assert sys_status_prearm(await fresh_status(gcs))
        assert (await gcs.command(ARM, 1)).result == ACCEPTED
        assert stub.vehicles[0].commander.inputs.last_gcs == float("-inf")
        gcs.close()
