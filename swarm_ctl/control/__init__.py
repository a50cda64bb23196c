"""The pure formation-control core: numpy in, numpy out; no I/O, no clocks.

docs/control-law.md maps the paper's equations to these modules and says how its
garbled parts are read.

- :mod:`.params`     :class:`ControlParams` and the obstacle types (the only input besides arrays)
- :mod:`.geometry`   formation heading, direction and nodes (eq. 2–6); closest obstacle points
- :mod:`.assignment` Algorithm 1: node ownership, predecessor rule, closest free node
- :mod:`.fields`     repulsion (eq. 7–9), target/orientation (eq. 10–15), obstacles (eq. 16–20)
- :mod:`.leader`     leader election, re-election (broken / trapped) and the trap detector
- :mod:`.law`        eq. 21, saturation, the velocity-setpoint rule, :class:`Controller`
- :mod:`.plane`      points as complex numbers, the kernels' currency
- :mod:`.jit`        how the per-vehicle loops are compiled (numba) and where they are cached
- :mod:`.reference`  the law as a plain Python loop: the tests' oracle, the benchmark's baseline
"""

from swarm_ctl.control.assignment import ADVANCE, BRANCH_NAMES, FREE, HOLD, INACTIVE, LEADER
from swarm_ctl.control.fields import approach_error, desired_leader_position
from swarm_ctl.control.geometry import (
    formation_direction,
    formation_heading,
    formation_nodes,
    leader_node_index,
)
from swarm_ctl.control.law import (
    FORMATION_DWELL,
    FORMATION_TOLERANCE,
    TERMS,
    Controller,
    ControllerMemory,
    Event,
    FormationLost,
    FormationReached,
    StepResult,
    saturate,
    step,
    velocity_setpoint,
)
from swarm_ctl.control.leader import LeaderChanged
from swarm_ctl.control.params import Circle, ControlParams, Obstacle, Polyline

__all__ = [
    "ADVANCE",
    "BRANCH_NAMES",
    "FORMATION_DWELL",
    "FORMATION_TOLERANCE",
    "FREE",
    "HOLD",
    "INACTIVE",
    "LEADER",
    "TERMS",
    "Circle",
    "ControlParams",
    "Controller",
    "ControllerMemory",
    "Event",
    "FormationLost",
    "FormationReached",
    "LeaderChanged",
    "Obstacle",
    "Polyline",
    "StepResult",
    "approach_error",
    "desired_leader_position",
    "formation_direction",
    "formation_heading",
    "formation_nodes",
    "leader_node_index",
    "saturate",
    "step",
    "velocity_setpoint",
]
