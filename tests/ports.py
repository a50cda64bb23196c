"""Free UDP port blocks on loopback for tests that bind real sockets."""

from __future__ import annotations

import random
import socket

#: PX4 SITL's API (14540+i), ground-station (14550, 18570+i) and simulator (19410+i,
#: 4560+i) ports, with room for many instances.
MAVLINK_PORTS = ((14500, 14700), (18500, 18800), (19400, 19700))


def free_base_port(count: int, host: str = "0.0.0.0") -> int:
    """A base port such that base .. base+count-1 can all be bound right now.

    Drawn below the ephemeral range (32768+), where the stub's and the kernel's own
    ephemeral sockets live, so a block found free stays free in practice; and clear of
    the ports PX4 SITL and ground stations use (:data:`MAVLINK_PORTS`), where a PX4
    instance or a stub's ground-station link of another test may be sending.
    """
    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(10000, 32000 - count)
        if any(lo < base + count and base < hi for lo, hi in MAVLINK_PORTS):
            continue
        socks = []
        try:
            for p in range(base, base + count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port range")
