"""sitl_stub: MAVLink point-mass vehicles that behave like PX4 SITL toward a ground station.

Modules, one idea each. The vehicle, pure state machines with no I/O:

- ``vehicle``        the facade the server talks to (messages + time in, actions out)
- ``receiver``       routes incoming messages by type
- ``commands``       COMMAND_LONG / COMMAND_INT and their ACKs
- ``param_protocol`` PARAM_REQUEST_LIST / READ / SET
- ``setpoints``      SET_POSITION_TARGET_LOCAL_NED target / frame / type_mask rules
- ``commander``      arming and mode state machine, auto-disarm, failsafe handling
- ``failsafe``       failsafe actions, severity and hold timing
- ``navigator``      guidance in the AUTO modes (takeoff, hold, land, return)
- ``guidance``       MPC limits, offboard and position-mode guidance
- ``inputs``         GCS, RC and offboard link liveness
- ``land_detector``  lift-off and touch-down, the auto-disarm timers
- ``battery``        charge and PX4's warning levels
- ``modes``          PX4 custom_mode / base_mode encoding
- ``params``         the PX4 parameters used, defaults, bytewise INT32 encoding
- ``actions``        what a vehicle returns; ``flight_log``, ``vehicle_config``

The simulation and its I/O:

- ``server``         ``Stub``: composes the parts below, one tick at a time
- ``clock``          simulated time and the ticking task
- ``links``          one link of every vehicle (API, ground station): UDP endpoints,
                     partner latching, bundling, loss and latency
- ``dynamics``       point masses for all vehicles at once (numpy)
- ``telemetry``      stream rates (PX4's onboard and ground-station links), schedulers,
                     message builders
- ``wire``           MAVLink 2 framing with a fast CRC (pymavlink supplies definitions)
- ``signing``        MAVLink 2 message signing
- ``geo``            local metres <-> lat/lon (PX4's spherical projection), mission frame
- ``mission_file``   the few mission keys the stub reads
- ``collisions``     ground-truth contacts between vehicles and with obstacles
- ``report``         the ground-truth report (``Stub.truth()``, ``--report``)
- ``faults``         loss, latency, kill, battery failure, lost COMMAND_ACKs
- ``cli``            ``sitl-stub`` / ``python -m sitl_stub``

In-process use (tests)::

    async with Stub(StubConfig(vehicles=2, base_port=port, speed=5)) as stub:
        stub.kill(2)                 # vehicle 2 goes silent (keeps flying its failsafes)
        stub.fail_battery(1)         # battery failure: warnings, COM_LOW_BAT_ACT
        stub.set_drop(0.1)           # 10 % loss each way, all links
        stub.set_link_drop(1, up=1)  # vehicle 1's uplink dies
        stub.set_latency(0.05)       # 50 ms (simulated) each way
        stub.truth()                 # ground truth, the --report schema
        stub.position_world(1)       # (east, north, up) in the mission frame
"""

from .faults import FaultPlan
from .geo import GeoPoint
from .mission_file import MissionInfo
from .mission_file import load as load_mission
from .server import Stub, StubConfig

__all__ = ["FaultPlan", "GeoPoint", "MissionInfo", "Stub", "StubConfig", "load_mission"]
