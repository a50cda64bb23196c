"""The fast simulator: the control core flying point masses, and its outputs.

- :func:`simulate` — core + double integrator (optional first-order lag) → :class:`SimResult`
- :func:`run_simulation` — a mission file's run written to a directory (CSV, metrics, plots)
"""

from swarm_ctl.sim.engine import SimResult, simulate

__all__ = ["SimResult", "simulate"]
