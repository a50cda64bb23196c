"""How often a command or a parameter exchange is tried before the vehicle counts as mute.

One home for the policy of :mod:`~swarm_ctl.mavlink.commands` and
:mod:`~swarm_ctl.mavlink.param_protocol`. A try fails when the request or its answer is
lost: with 20 % loss each way that is 1 − 0.8² = 36 % of tries, so three tries (MAVSDK's
default) fail 4.7 % of exchanges, and a nine-vehicle bring-up of ~30 exchanges then
almost always leaves a vehicle on the ground.

Parameters and stream rates are set before anything arms, so they can afford many tries
(eight fail 1 in 3,500). The mode change and ARM cannot: while one vehicle's ARM is
retried the others stand armed on the ground, and PX4 disarms a vehicle that has not
taken off within COM_DISARM_PRFLT (10 s). Four tries of 0.5 s (1.7 % lost at 20 %
loss) keep a whole bring-up, with the read-back of an unacknowledged ARM, inside that.
"""

from __future__ import annotations

#: tries of one parameter exchange (the first and the repeats)
PARAM_TRIES = 8
#: tries of one COMMAND_LONG (MAVLink's ``confirmation`` counts the repeats)
COMMAND_TRIES = 4
#: tries of a COMMAND_LONG sent before anything arms (SET_MESSAGE_INTERVAL for each
#: stream): nothing is counting down yet, so as many as a parameter exchange; at four,
#: the 30 stream requests of a five-vehicle bring-up at 20 % loss left one vehicle on
#: the ground in about one flight of three
SETUP_COMMAND_TRIES = PARAM_TRIES
#: wall seconds to wait for the answer to one try: above a radio's round trip (PX4
#: answers within a few ms; 150 ms each way is a slow telemetry radio)
ANSWER_TIMEOUT = 0.5
