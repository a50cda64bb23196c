"""How often a command or a parameter exchange is tried before the vehicle counts as mute.

One home for the policy of :mod:`~swarm_ctl.mavlink.commands` and
:mod:`~swarm_ctl.mavlink.param_protocol`. A try fails when the request or its answer is
lost: with 20 % loss each way that is 1 − 0.8² = 36 % of tries, so three tries (MAVSDK's
default) fail 4.7 % of exchanges, one in twenty, and a nine-vehicle bring-up of ~30
exchanges then almost always leaves a vehicle on the ground. Eight tries fail 1 in 3,500.
"""

from __future__ import annotations

#: tries of one exchange (the first and the repeats)
TRIES = 8
#: wall seconds to wait for the answer to one try: above a radio's round trip (PX4
#: answers within a few ms; 150 ms each way is a slow telemetry radio)
ANSWER_TIMEOUT = 0.5
