"""Free UDP port blocks on loopback for tests that bind real sockets."""

from __future__ import annotations

import random
import socket


def free_base_port(count: int, host: str = "0.0.0.0") -> int:
    """A base port such that base .. base+count-1 can all be bound right now.

    Drawn below the ephemeral range (32768+), where the stub's and the kernel's own
    ephemeral sockets live, so a block found free stays free in practice.
    """
    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(10000, 32000 - count)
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
