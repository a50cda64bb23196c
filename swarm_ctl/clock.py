"""The vehicles' time, as the controller keeps it.

Against real aircraft the vehicles' clock runs at wall speed. Against a simulator run
``S`` times faster than real time (the bundled stub at ``--speed S``, PX4 SITL with
``PX4_SIM_SPEED_FACTOR``), every timeout, control period and hold time must shrink by
``S`` too, or results would depend on ``S``. All flight code therefore reads and sleeps
on a :class:`VehicleClock`, never on ``time`` or ``asyncio.sleep`` directly. Its speed
is what the vehicles' own timestamps say (``fly`` measures it before arming and follows
it in flight, :mod:`swarm_ctl.flight.timebase`), so it can change: :meth:`VehicleClock.set_speed`
keeps the time continuous and changes only its rate from then on.
"""

from __future__ import annotations

import asyncio
import time


async def sleep_after_poll(wall_seconds: float) -> None:
    """Sleep, and never resume before the event loop has polled its sockets once.

    ``asyncio.sleep(0)`` puts the task straight back on the ready queue, ahead of the
    next poll: after a stall (a GC pause, a slow tick) a late tick would then judge
    silence and compute setpoints on telemetry that has arrived but is not read yet. A
    timer that is already due runs only after the loop's next poll, and every socket
    reader drains its socket (:mod:`swarm_ctl.mavlink.transport`), so the task resumes on state
    as fresh as the wire.
    """
    loop = asyncio.get_running_loop()
    done = loop.create_future()
    loop.call_at(loop.time() + wall_seconds, _resolve, done)
    await done


def _positive(speed: float) -> float:
    if not speed > 0:  # NaN too
        raise ValueError("clock speed must be positive")
    return float(speed)


def _resolve(future: asyncio.Future[None]) -> None:
    if not future.done():  # cancelled meanwhile
        future.set_result(None)


class VehicleClock:
    """Monotonic vehicle time in seconds since the clock was made, ``speed`` × wall."""

    def __init__(self, speed: float = 1.0) -> None:
        self.speed = _positive(speed)
        self._t0 = time.monotonic()
        self._base = 0.0  # vehicle seconds at wall time _t0

    def now(self) -> float:
        """Vehicle seconds since start."""
        return self._base + (time.monotonic() - self._t0) * self.speed

    def set_speed(self, speed: float) -> float:
        """Run at ``speed`` from now on; returns the vehicle time of the change.

        Time stays continuous (no jump) and monotonic. A sleep already under way keeps
        the wall length it was given; everything scheduled later uses the new rate.
        """
        wall = time.monotonic()
        self._base += (wall - self._t0) * self.speed
        self._t0 = wall
        self.speed = _positive(speed)
        return self._base

    def wall(self, vehicle_seconds: float) -> float:
        """Wall seconds that ``vehicle_seconds`` take."""
        return vehicle_seconds / self.speed

    async def sleep(self, vehicle_seconds: float) -> None:
        """Sleep for a span of vehicle time; even a span of 0 lets the loop read first."""
        await sleep_after_poll(max(0.0, vehicle_seconds) / self.speed)

    async def sleep_until(self, t: float) -> None:
        """Sleep until vehicle time ``t`` (returns at once if it has passed)."""
        await self.sleep(t - self.now())


class Ticker:
    """Fixed-rate ticks on an absolute schedule, so a slow tick never drifts the rate.

    A tick that falls more than one period behind skips ahead instead of bursting:
    a late setpoint is useless, a burst of stale ones is harmful.
    """

    def __init__(self, clock: VehicleClock, period: float) -> None:
        self.clock = clock
        self.period = period
        self.next = clock.now()
        self.late = 0
        self.worst_lag = 0.0  # vehicle s: the longest the loop kept a tick waiting

    async def wait(self) -> float:
        """Wait for the next tick; returns its scheduled vehicle time."""
        self.next += self.period
        now = self.clock.now()
        if now > self.next + self.period:
            self.late += 1
            self.worst_lag = max(self.worst_lag, now - self.next)
            self.next = now
        await self.clock.sleep_until(self.next)
        self.worst_lag = max(self.worst_lag, self.clock.now() - self.next)
        return self.next
