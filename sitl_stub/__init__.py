"""sitl_stub: MAVLink point-mass vehicles that behave like PX4 SITL toward a ground station.

In-process use::

    async with Stub(StubConfig(vehicles=2, base_port=port, speed=5)) as stub:
        stub.kill(2); stub.fail_battery(1); stub.set_drop(0.1)
        stub.truth()   # ground truth (positions, modes, collisions)
"""

from .faults import FaultPlan
from .geo import GeoPoint
from .mission_file import MissionInfo
from .mission_file import load as load_mission
from .server import Stub, StubConfig

__all__ = ["FaultPlan", "GeoPoint", "MissionInfo", "Stub", "StubConfig", "load_mission"]
