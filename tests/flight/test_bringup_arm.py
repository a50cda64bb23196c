"""No half-done ARM: a vehicle that armed but whose ACK and state never reached us is
disarmed again, and the caller is told whether that could be confirmed.

Against the bundled stub in this process (real UDP on loopback): its downlink is cut
the moment it receives the ARM -- the vehicle arms, the ground station hears nothing,
neither the ACK nor the HEARTBEAT that would show it armed.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl_stub import Stub, StubConfig
from swarm_ctl.clock import VehicleClock
from swarm_ctl.flight import bringup
from swarm_ctl.mavlink import retry
from swarm_ctl.mavlink.links import default_link
from swarm_ctl.mavlink.swarm import Swarm
from tests.mavlink.conftest import HOME
from tests.ports import free_base_port

SPEED = 2.0
ARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM


@pytest.fixture
async def stub_and_swarm() -> AsyncIterator[tuple[Stub, Swarm]]:
    base = free_base_port(1)
    async with Stub(StubConfig(vehicles=1, base_port=base, speed=SPEED)) as stub:
        swarm = Swarm([7], [1], [default_link(0, base)], HOME, VehicleClock(SPEED), 20.0)
        await swarm.open()
        try:
            await bringup.connect(swarm, 0, timeout=10.0)
            await bringup.request_state(swarm, 0)
            ready = lambda: bool(swarm.fleet.located[0] and swarm.fleet.prearm_ok[0])  # noqa: E731
            assert await bringup.until(swarm, ready, 10.0)
            yield stub, swarm
        finally:
            await swarm.close()


def cut_downlink_on_arm(stub: Stub, restore_on_disarm: bool) -> list[str]:
    """From the ARM on, nothing the vehicle sends arrives; with ``restore_on_disarm``
    the link comes back with the DISARM. Returns the commands the vehicle received."""
    vehicle = stub.vehicles[0]
    handle = vehicle.handle
    seen: list[str] = []

    def watched(msg: Any, *args: Any) -> Any:
        if msg.get_type() == "COMMAND_LONG" and msg.command == ARM:
            arming = msg.param1 >= 0.5
            seen.append("arm" if arming else "disarm")
            if arming:
                stub.set_link_drop(1, down=1.0)
            elif restore_on_disarm:
                stub.set_link_drop(1, down=0.0)
        return handle(msg, *args)

    vehicle.handle = watched  # type: ignore[method-assign]
    return seen


async def test_an_arm_never_confirmed_is_undone_and_seen_undone(
    stub_and_swarm: tuple[Stub, Swarm],
) -> None:
    stub, swarm = stub_and_swarm
    seen = cut_downlink_on_arm(stub, restore_on_disarm=True)
    notes: list[str] = []
    with pytest.raises(
        bringup.BringUpError, match=f"no COMMAND_ACK after {retry.COMMAND_TRIES} tries"
    ) as info:
        await bringup.offboard_and_arm(swarm, 0, notes.append)
    assert info.value.armed is False  # disarmed, and the controller saw it
    tries = retry.COMMAND_TRIES
    assert seen == ["arm"] * tries + ["disarm"]  # every try of ARM, one DISARM answered
    assert not stub.vehicles[0].armed
    log = [entry.event for entry in stub.vehicles[0].log]
    assert any(e.startswith("armed") for e in log) and "disarmed (external command)" in log
    assert notes == [
        "vehicle 7: disarmed again on the ground: its ARM was not acknowledged",
    ]
    assert not swarm.streaming[0]  # and no setpoints go to a vehicle that will not fly


async def test_an_undo_that_cannot_be_confirmed_says_the_vehicle_may_be_armed(
    stub_and_swarm: tuple[Stub, Swarm],
) -> None:
    """The downlink never comes back: the DISARM reaches the vehicle (its uplink works)
    but nothing confirms it, so the controller must not claim it is safe."""
    stub, swarm = stub_and_swarm
    seen = cut_downlink_on_arm(stub, restore_on_disarm=False)
    notes: list[str] = []
    with pytest.raises(bringup.BringUpError) as info:
        await bringup.offboard_and_arm(swarm, 0, notes.append)
    assert info.value.armed is True
    tries = retry.COMMAND_TRIES
    assert seen == ["arm"] * tries + ["disarm"] * 2 * tries  # two DISARMs, every try
    assert not stub.vehicles[0].armed  # the ground truth: it did disarm
    assert notes == [
        "vehicle 7: may still be armed on the ground (its ARM was not acknowledged); "
        "disarm it by hand"
    ]
