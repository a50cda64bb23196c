"""Where the stub and PX4 are known to differ, and why: the conformance suite's
allow-list. An observation listed here may differ; every other one must match, and a
listed one that matches again fails the test until it is taken off the list.

Keys are (check name, observation), as in ``docs/px4-conformance.md``. Reasons that start
with "Pending" are differences the stub is being fixed for elsewhere (the GCS link and
the prearm bit); the rest are deliberate.
"""

from __future__ import annotations

PREARM = "prearm and GCS heartbeat"

_NAV_DLL_ACT = (
    "Pending (the stub's GCS-link work): PX4-Autopilot main no longer sets NAV_DLL_ACT in "
    "SITL's rcS, so it is 0 and a vehicle with no GCS yet is armable (rcAndDataLinkCheck.cpp "
    "requires a data link only with NAV_DLL_ACT > 0 or when RC is the only way in, and only "
    "once a GCS was seen). The stub keeps NAV_DLL_ACT 2, whose behaviour (not armable until "
    "the first GCS heartbeat) matches PX4's with NAV_DLL_ACT 2: see the rows below."
)
_NO_GCS_TEXT = (
    "Pending (the stub's GCS-link work): PX4 sends STATUSTEXT on a link only while a GCS "
    "or onboard-controller heartbeat arrives on it (streams/STATUSTEXT.hpp: "
    "is_gcs_connected()); the stub sends its texts to whoever it talks to."
)

EXPLAINED: dict[tuple[str, str], str] = {
    (PREARM, "prearm bit, no GCS heartbeat yet, default NAV_DLL_ACT"): _NAV_DLL_ACT,
    ("parameter defaults", "NAV_DLL_ACT"): _NAV_DLL_ACT,
    (PREARM, "refused DO_SET_MODE, no GCS heartbeat yet"): _NO_GCS_TEXT,
    (PREARM, "arm, no GCS heartbeat yet, NAV_DLL_ACT 2"): _NO_GCS_TEXT,
    ("stream rates", "other messages sent"): (
        "Deliberate: the stub sends the streams a ground station flies with (those above) and "
        "answers requests for them; PX4's other onboard-profile streams (IMU, odometry, "
        "estimator, Open Drone ID, servo outputs, ...) describe hardware the point mass "
        "does not have."
    ),
}
