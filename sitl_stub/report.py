"""Ground truth for tests and the ``--report`` JSON file; never sent to a ground station.

Schema (distances in metres, times in simulated seconds)::

    sim_time, speed, realtime_factor      float
    home {lat, lon, alt}                  the mission home (frame anchor)
    safety_radius                         collision threshold
    vehicles[]:
      sysid, index, target_port (where it sends until it has a partner),
      partner [host, port] (where it sends now), local_port (bound), start [x, y]
      gcs_target_port, gcs_local_port     the ground-station link (null without it)
      position [east, north, up]          mission frame, from home
      local_ned [n, e, d], velocity_ned   vehicle frame (origin = its start)
      armed, mode ("OFFBOARD", "AUTO.LOITER", ...), killed, battery (0..1)
      setpoints_dropped                   setpoints that failed PX4's rules
      setpoints_accepted                  valid setpoints (each a proof of life)
      signing                             true while a signing key is installed
      handled_from {"SYS/COMP": {MSG: n}} messages it acted on, by sender (signature
                                          checks passed)
      refused_from {"SYS/COMP": n}        messages its signature check refused
      log [{t, event}]                    modes, arming, failsafes, faults
    collisions[]: {kind "vehicle"|"obstacle", a sysid, b sysid|obstacle index,
                   t_start, t_end (null while in contact), min_distance}
    closest_pair {a, b, t, distance}      the closest two vehicles came while both were
                                          airborne (3-D; null: never two in the air)
    datagrams {in, out, messages_out, dropped_by_fault, acks_dropped_by_fault,
               handler_errors, rejected_unsigned_or_bad_signature, last_error}   both links together
    environment                           null, or {noise, ekf_resets, wind}: the models'
                                          settings (null: off) and resets[] {t,
                                          index, sysid, delta_ned [dN, dE]}; position
                                          and velocity above are the truth, telemetry
                                          carries the estimate
    exit                                  why the stub stopped (the CLI's report only)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .faults import LinkFaults
    from .links import Traffic
    from .server import Stub


def truth(stub: Stub) -> dict[str, Any]:
    """The whole report, as of now."""
    home = stub.roster.home
    return {
        "sim_time": round(stub.sim_time, 3),
        "speed": stub.config.speed,
        "realtime_factor": round(stub.realtime_factor, 3),
        "home": {"lat": home.lat, "lon": home.lon, "alt": home.alt},
        "safety_radius": stub.collisions.radius,
        "vehicles": vehicles(stub),
        "collisions": [contact.as_dict() for contact in stub.collisions.contacts],
        "closest_pair": stub.collisions.closest_dict(),
        "datagrams": datagrams(stub.links.traffic, stub.link_faults),
        "environment": environment(stub),
    }


def environment(stub: Stub) -> dict[str, Any] | None:
    """The environment's models and resets, each reset with its vehicle's system id."""
    if stub.environment is None:
        return None
    data = stub.environment.report()
    for reset in data["resets"]:
        reset["sysid"] = stub.roster.sysids[reset["index"]]
    return data


def vehicles(stub: Stub) -> list[dict[str, Any]]:
    """One entry per vehicle, in index order."""
    world = stub.collisions.world(stub.fleet.pos)
    local_ports = stub.local_ports
    gcs_ports = stub.gcs_local_ports
    entries = []
    for i, vehicle in enumerate(stub.vehicles):
        start = stub.roster.starts[i]
        entries.append(
            {
                "sysid": vehicle.cfg.sysid,
                "index": i,
                "target_port": stub.links.targets[i],
                "partner": list(stub.links.partners[i]),
                "local_port": local_ports[i] if local_ports else None,
                "gcs_target_port": stub.config.gcs_port,
                "gcs_local_port": gcs_ports[i] if gcs_ports else None,
                "start": [start.x, start.y],
                "position": _rounded(world[i]),
                "local_ned": _rounded(stub.fleet.pos[i]),
                "velocity_ned": _rounded(stub.fleet.vel[i]),
                "armed": vehicle.armed,
                "mode": vehicle.mode.label,
                "killed": bool(stub.link_faults.killed[i]),
                "battery": round(vehicle.battery.charge, 4),
                "setpoints_dropped": vehicle.setpoints_dropped,
                "setpoints_accepted": vehicle.setpoints_accepted,
                "signing": stub.encoder.signing[i] is not None,
                "handled_from": {
                    f"{sys}/{comp}": dict(counts)
                    for (sys, comp), counts in sorted(stub.handled_from[i].items())
                },
                "refused_from": {
                    f"{sys}/{comp}": n for (sys, comp), n in sorted(stub.refused_from[i].items())
                },
                "log": [{"t": entry.t, "event": entry.event} for entry in vehicle.log],
            }
        )
    return entries


def datagrams(traffic: Traffic, faults: LinkFaults) -> dict[str, Any]:
    return {
        "in": traffic.datagrams_in,
        "out": traffic.datagrams_out,
        "messages_out": traffic.messages_out,
        "dropped_by_fault": faults.dropped,
        "acks_dropped_by_fault": faults.acks_dropped,
        "handler_errors": traffic.handler_errors,
        "rejected_unsigned_or_bad_signature": traffic.unsigned_dropped,
        "last_error": traffic.last_error,
    }


def _rounded(values: Any) -> list[float]:
    return [round(float(value), 3) for value in values]
