"""swarm-ctl: fly a swarm of PX4 multicopters in collinear formation over MAVLink.

The package is a thin facade over small modules:

- :mod:`swarm_ctl.mission`   validated mission files (pydantic), clear one-line errors
- :mod:`swarm_ctl.control`   the pure formation-control core (numpy in, numpy out)
- :mod:`swarm_ctl.sim`       the fast in-process simulator (double integrator)
- :mod:`swarm_ctl.cli`       the ``swarm-ctl`` command line
"""

__version__ = "0.1.0"
