"""Replies routed to the coroutine waiting for them, by (vehicle row, key).

COMMAND_ACK answers a command and PARAM_VALUE answers a parameter request; both arrive
on the receive path, which must not block or know who asked. A :class:`Mailbox` holds
one queue per outstanding request; a reply nobody waits for is dropped, and
:meth:`Mailbox.deliver` says so, unless it is a late answer to a request just done (a
retry's second ACK), so the caller can tell a reply to somebody else's request.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Hashable
from typing import Any

#: Wall seconds after a request is done during which a reply to it is still its own.
LATE_REPLY_WINDOW = 5.0


class Mailbox:
    """Queues of replies keyed by (vehicle row, ``key(msg)``)."""

    def __init__(self, key: Callable[[Any], Hashable]) -> None:
        self._key = key
        self._waiting: dict[tuple[int, Hashable], asyncio.Queue[Any]] = {}
        self._done: dict[tuple[int, Hashable], float] = {}  # monotonic s of done()

    def deliver(self, index: int, msg: Any) -> bool:
        """Called from the receive path with every reply of this kind; False if nobody
        asked for it (nobody waits, and no such request was done in the last
        :data:`LATE_REPLY_WINDOW` seconds)."""
        slot = (index, self._key(msg))
        q = self._waiting.get(slot)
        if q is not None:
            q.put_nowait(msg)
            return True
        done = self._done.get(slot)
        return done is not None and time.monotonic() - done < LATE_REPLY_WINDOW

    def expect(self, index: int, key: Hashable) -> asyncio.Queue[Any]:
        """Open the queue for a request (before sending it, so no reply is missed)."""
        q: asyncio.Queue[Any] = asyncio.Queue()
        self._waiting[(index, key)] = q
        return q

    def done(self, index: int, key: Hashable) -> None:
        """Close the request's queue."""
        self._waiting.pop((index, key), None)
        self._done[(index, key)] = time.monotonic()
