"""The pre-flight check over MAVLink: hear every vehicle out, read its parameters, judge.

Shared by ``swarm-ctl check`` (on a read-only swarm: ``Swarm.open(passive=True,
reads=True)``, so nothing else can leave) and ``fly`` (on its own swarm, before it arms
anything). What goes out is what changes nothing on a vehicle: the GCS heartbeat (PX4
sets its pre-arm bit only with a ground station in contact when NAV_DLL_ACT > 0, so the
check must be one and wait for the bit rather than read it once), MAV_CMD_REQUEST_MESSAGE
for home, origin and GPS, and PARAM_REQUEST_READ. The rules themselves are pure
(:mod:`swarm_ctl.safety.preflight`).

Per vehicle, concurrently: the link (:func:`bringup.connect`, ``flight.connect_timeout``),
then the questions, then a wait of up to ``connect_timeout`` more for everything that
comes by itself after boot (healthy sensors, pre-arm bit, home, position, a 3D GPS fix,
the battery level); the verdict is taken on what is known then.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from swarm_ctl.flight import actions, bringup
from swarm_ctl.mavlink.swarm import Swarm
from swarm_ctl.mission import Mission
from swarm_ctl.safety import preflight
from swarm_ctl.safety.preflight import Rules, VehicleState, Verdict


@dataclass
class CheckReport:
    """Every vehicle's verdict, and the problems of the swarm as a whole (system ids
    heard on two links), which no single row owns."""

    verdicts: list[Verdict]
    problems: list[str] = field(default_factory=list)
    #: links answering with another system id than the mission's (also in their rows):
    #: a wiring error, which stops ``fly`` whatever ``min_vehicles`` says
    wiring: list[str] = field(default_factory=list)

    @property
    def ready(self) -> bool:
        """Every vehicle ready and nothing wrong with the swarm."""
        return not self.problems and all(v.ready for v in self.verdicts)

    def table(self) -> str:
        """The table the operator reads, then the swarm's problems."""
        lines = [preflight.table(self.verdicts)]
        lines += [f"  {problem}" for problem in self.problems]
        return "\n".join(lines)

    def summary(self) -> str:
        return preflight.summary(self.verdicts, self.problems)

    def events(self) -> list[dict[str, Any]]:
        """The fields of each vehicle's ``preflight`` event in ``events.jsonl``."""
        return [
            {
                "vehicle": v.vehicle_id,
                "ready": v.ready,
                "problems": list(v.problems),
                "notes": list(v.notes),
            }
            for v in self.verdicts
        ]

    def as_json(self) -> dict[str, Any]:
        """What ``check.json`` holds: a machine's reading of the same table."""
        return {
            "ready": self.ready,
            "problems": self.problems,
            "vehicles": [
                {
                    "vehicle": v.vehicle_id,
                    "ready": v.ready,
                    "problems": list(v.problems),
                    "notes": list(v.notes),
                    "cells": v.cells,
                }
                for v in self.verdicts
            ],
        }


async def run(swarm: Swarm, mission: Mission) -> CheckReport:
    """Check every vehicle of ``swarm`` against ``mission``; never arms, commands a
    mode, streams a setpoint or sets a parameter."""
    rules = Rules.from_mission(mission)
    timeout = mission.flight.connect_timeout
    since = swarm.clock.now()
    params: dict[int, dict[str, float | str]] = {}

    async def one(i: int) -> None:
        await bringup.connect(swarm, i, timeout)
        await bringup.request_state(swarm, i)
        params[i] = await bringup.read_params(swarm, i, rules.params)
        await bringup.until(swarm, lambda: _settled(swarm, i), timeout)

    failures = await actions.gather_rows(range(swarm.fleet.n), one)
    for exc in failures.values():
        if not isinstance(exc, bringup.BringUpError):
            raise exc  # a bug, not a vehicle's answer
    states = [
        _state(swarm, i, failures.get(i), params.get(i, {}), since) for i in range(swarm.fleet.n)
    ]
    wiring = [
        str(exc)
        for exc in failures.values()
        if isinstance(exc, bringup.BringUpError) and "system id" in exc.reason
    ]
    verdicts = preflight.judge(rules, states)
    return CheckReport(verdicts, bringup.check_identities(swarm), wiring)


def _settled(swarm: Swarm, i: int) -> bool:
    """Everything that comes by itself after boot has come (all can still be bad)."""
    f = swarm.fleet
    return bool(
        f.sensors_ok[i]
        and f.prearm_ok[i]
        and f.located[i]
        and f.gps_fix[i] >= preflight.MIN_FIX_TYPE
        and f.gps_satellites[i] >= preflight.MIN_SATELLITES
        and math.isfinite(f.battery[i])
    )


def _state(
    swarm: Swarm,
    i: int,
    failure: BaseException | None,
    params: dict[str, float | str],
    since: float,
) -> VehicleState:
    """Row ``i`` of the fleet's telemetry as the pure rules read it."""
    f = swarm.fleet
    link = str(swarm.conns[i].link)
    heard = int(f.heard_system_id[i])
    common: dict[str, Any] = {
        "vehicle_id": swarm.vehicle_ids[i],
        "link": link,
        "system_id": heard,
        "foreign": tuple(sorted(f.foreign[i])),
        "autopilot": int(f.autopilot[i]),
    }
    if isinstance(failure, bringup.BringUpError):
        return VehicleState(link_error=failure.reason, **common)
    x, y = f.pos[i]
    return VehicleState(
        armed=bool(f.armed[i]),
        mode=f.mode(i),
        sys_status=bool(f.sys_status_heard[i]),
        sensor_faults=int(f.sensor_faults[i]),
        prearm=bool(f.prearm_ok[i]),
        home=bool(math.isfinite(f.origin_en[i, 0])),
        gps_fix=int(f.gps_fix[i]),
        satellites=int(f.gps_satellites[i]),
        battery=float(f.battery[i]),
        position=(float(x), float(y)),
        texts=tuple(text for t, _, text in f.texts[i] if t >= since),
        params=params,
        **common,
    )
