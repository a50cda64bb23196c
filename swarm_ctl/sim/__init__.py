"""The fast simulator: the control core flying point masses, and its outputs.

- :func:`simulate` — core + double integrator (optional first-order lag) → :class:`SimResult`
- :func:`simulate_mission` — the same, with a mission file's settings
- :func:`run_simulation` — a mission's run written to a directory (CSV, metrics, plots);
  this is what ``swarm-ctl simulate`` calls
"""

from swarm_ctl.sim.engine import SimResult, simulate
from swarm_ctl.sim.run import route_trace, run_simulation, simulate_mission, to_trajectory

__all__ = [
    "SimResult",
    "route_trace",
    "run_simulation",
    "simulate",
    "simulate_mission",
    "to_trajectory",
]
