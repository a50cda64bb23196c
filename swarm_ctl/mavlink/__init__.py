"""MAVLink to PX4: what a ground station sends and hears, and how it keeps what it hears.

Pure: ``links`` (URLs), ``gcs`` (this ground station's identity), ``px4_modes`` (PX4's
mode encoding), ``geo`` (PX4's projection), ``fleet`` (the telemetry reducer, arrays in
the mission frame), ``mailbox`` (reply routing), ``signing`` (the key file, MAVLink 2
signing set up on pymavlink's framer). I/O: ``transport`` (bytes),
``connection`` (framing), ``commands`` (COMMAND_LONG/ACK), ``param_protocol`` (PARAM_*),
``swarm`` (every vehicle's link). May import the standard library, numpy and pymavlink;
nothing of the flight above it.
"""
