"""What keeps the swarm safe whatever the control law asks: pure rules, no I/O.

``envelope`` holds every setpoint inside the limits, the geofence and the altitude band;
``supervisor`` decides which vehicles leave the formation; ``preflight`` which may take
off (telemetry snapshot in, verdicts out). May import ``mavlink``'s pure
modules (fleet, px4_modes) and numpy; never the flight or any I/O.
"""
