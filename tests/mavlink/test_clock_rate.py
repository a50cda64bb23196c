"""The clock-rate estimator on synthetic stamps: seeded latency jitter, loss, stalls,
reboots, reordering; every vehicle of a fleet at once."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_ctl.mavlink.clock_rate import GAP, MAX_AGE, SAMPLES, StampLog, estimate

STREAM = 30.0  # Hz of vehicle time: PX4's LOCAL_POSITION_NED on the onboard link


def feed(
    log: StampLog,
    i: int,
    rate: float,
    t0: float,
    t1: float,
    rng: np.random.Generator,
    loss: float = 0.0,
    jitter: float = 0.002,
    stall: tuple[float, float] | None = None,
    boot0: float = 100.0,
) -> None:
    """Vehicle ``i``, its clock at ``rate`` × wall, streams at STREAM Hz of its time
    from wall t0 to t1: each datagram is stamped on sending (ms resolution, like
    time_boot_ms), lost with probability ``loss``, and arrives after an exponential
    latency of mean ``jitter``; during a ``stall`` (wall from, to) of the receiver
    nothing is read, and everything sent meanwhile arrives at its end, in order."""
    sends = np.arange(t0, t1, 1.0 / (STREAM * rate))
    arrivals = sends + 0.001 + rng.exponential(jitter, len(sends))
    if stall is not None:
        held = (arrivals >= stall[0]) & (arrivals < stall[1])
        arrivals[held] = stall[1] + 1e-5 * np.arange(held.sum())
    keep = rng.random(len(sends)) >= loss
    stamps = np.floor((boot0 + (sends - t0) * rate) * 1000.0) / 1000.0
    for wall, stamp in sorted(zip(arrivals[keep], stamps[keep], strict=True)):
        log.add(i, float(wall), float(stamp))


def test_every_vehicle_is_timed_at_once_through_jitter_and_loss() -> None:
    rng = np.random.default_rng(7)
    rates = [1.0, 0.988, 2.5, 4.75, 5.0]
    log = StampLog(len(rates))
    for i, rate in enumerate(rates):
        feed(log, i, rate, 0.0, 2.0, rng, loss=0.2, jitter=0.003)
    out = log.rates(2.01)
    assert out.usable(1.5, 16).all()
    assert out.rate == pytest.approx(rates, rel=5e-4)
    err = np.abs(out.rate - rates)
    assert np.all(err <= 4 * out.sigma), (err, out.sigma)  # the standard error is honest
    assert np.all(out.sigma < 1e-3 * np.array(rates))  # and small


def test_a_loaded_host_that_reads_late_and_in_bursts_still_times_well() -> None:
    """Two loaded cores: every datagram waits 0-30 ms, one in three 30-120 ms more (the
    receiver busy). Over 2 s the stamps still give the rate to 0.5 %, within 4 σ."""
    rng = np.random.default_rng(21)
    rates = [1.0, 3.0, 5.0]
    log = StampLog(len(rates))
    for i, rate in enumerate(rates):
        sends = np.arange(0.0, 2.0, 1.0 / (STREAM * rate))
        delay = rng.uniform(0.0, 0.03, len(sends))
        delay += np.where(rng.random(len(sends)) < 1 / 3, rng.uniform(0.03, 0.12, len(sends)), 0)
        stamps = np.floor((50.0 + sends * rate) * 1000.0) / 1000.0
        for wall, stamp in sorted(zip(sends + delay, stamps, strict=True)):
            log.add(i, float(wall), float(stamp))
    out = log.rates(2.2)
    assert out.rate == pytest.approx(rates, rel=5e-3)
    assert np.all(np.abs(out.rate - rates) <= 4 * out.sigma), (out.rate, out.sigma)


def test_receiver_stalls_do_not_bend_the_rate() -> None:
    """Stalls of ours (GC pauses, a slow tick: 200 and 150 ms) deliver what arrived
    meanwhile in bursts, the samples of a burst late by up to the whole stall: the rate
    stays within 3e-4."""
    rng = np.random.default_rng(3)
    log = StampLog(1)
    feed(log, 0, 5.0, 0.0, 1.0, rng, stall=(0.35, 0.55))
    feed(log, 0, 5.0, 1.0, 2.0, rng, stall=(1.1, 1.25), boot0=100.0 + 5.0)
    out = estimate(*log.window(2.01))
    assert out.rate[0] == pytest.approx(5.0, rel=3e-4)


def test_a_reboot_starts_the_vehicle_over_and_a_reordered_stamp_is_ignored() -> None:
    rng = np.random.default_rng(11)
    log = StampLog(1)
    feed(log, 0, 1.0, 0.0, 2.0, rng, boot0=500.0)
    log.add(0, 2.001, 501.5)  # an old datagram overtaken by newer ones: skipped
    assert log.last_stamp[0] == pytest.approx(502.0, abs=0.05)
    feed(log, 0, 3.0, 2.1, 4.1, rng, boot0=0.2)  # rebooted, and now at 3×
    out = log.rates(4.11)
    assert out.rate[0] == pytest.approx(3.0, rel=2e-3)  # nothing of the old clock is left
    assert log.stamp[0][log.window(4.11)[2][0]].min() >= 0.2


def test_a_slow_clock_is_timed_too() -> None:
    """A vehicle at half speed streams 15 datagrams a wall second: still 30 samples in 2 s."""
    rng = np.random.default_rng(9)
    log = StampLog(1)
    feed(log, 0, 0.5, 0.0, 2.0, rng)
    out = log.rates(2.01)
    assert out.usable(1.5, 16)[0] and out.rate[0] == pytest.approx(0.5, rel=1e-3)


def test_a_fast_stream_is_thinned_and_old_samples_expire() -> None:
    rng = np.random.default_rng(5)
    log = StampLog(2)
    feed(log, 0, 10.0, 0.0, 2.0, rng)  # 300 datagrams a wall second
    feed(log, 1, 1.0, 0.0, 2.0, rng)
    assert log.count[0] <= 2.0 / GAP + 1
    assert log.count[0] <= SAMPLES
    out = log.rates(2.0 + MAX_AGE + 0.1)  # then silence
    assert not out.usable(0.0, 1).any()
    assert np.isnan(out.rate).all() and (out.samples == 0).all()


def test_too_little_to_time_says_so() -> None:
    log = StampLog(3)
    log.add(0, 0.0, 1.0)
    log.add(1, 0.0, 1.0)
    log.add(1, 0.1, 1.1)
    out = log.rates(0.2)
    assert np.isnan(out.rate[0]) and out.samples[0] == 1  # one sample: no rate
    assert out.rate[1] == pytest.approx(1.0) and out.samples[1] == 2  # two: a rate, no more
    assert not out.usable(0.0, 2)[1]  # without its standard error
    assert np.isnan(out.rate[2]) and out.span[2] == 0.0  # never heard
