"""How many PX4 SITL (SIH) instances this machine runs at once in real time (on demand).

For each count N this starts N headless PX4 instances from the PX4 SITL bundle (on the
instance indices whose fixed ports are free here), waits for their startup scripts,
listens on each one's API link (udpin 14540 + i) and measures over a window:

- each instance's real-time factor: the growth of its ``time_boot_ms`` (ATTITUDE) per
  wall second (SIH steps PX4's clock; a PX4 that cannot keep up falls behind wall time);
- its HEARTBEAT and LOCAL_POSITION_NED rates (PX4: 1 Hz, 30 Hz);
- the CPU of all PX4 processes together (1.0 = one core) and their resident memory.

N counts as sustained when every instance keeps a real-time factor ≥ 0.97 and its
LOCAL_POSITION_NED rate ≥ 27 Hz. The bundle: ``--px4-bundle``, else
``$SWARM_CTL_PX4_BUNDLE``. Other work on the machine shows in the figures: run it on an
idle machine, and briefly (each N costs about 30 s).

    .venv/bin/python benchmarks/bench_px4.py --counts 1 5 10
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import psutil
from pymavlink.dialects.v20 import common as mavlink2

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from swarm_ctl.flight import px4_sitl  # noqa: E402
from swarm_ctl.mavlink.links import SITL_BASE_PORT  # noqa: E402

HOME = (47.397742, 8.545594, 488.0)
SETTLE = 5.0  # s after the startup scripts before measuring (EKF, streams up)
WINDOW = 10.0  # s of measurement


@dataclass
class Listener(asyncio.DatagramProtocol):
    """One instance's API link: counts and the vehicle's clock."""

    mav: object = field(default_factory=lambda: mavlink2.MAVLink(None))
    counts: dict[str, int] = field(default_factory=dict)
    boot_ms: list[tuple[float, int]] = field(default_factory=list)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        now = time.monotonic()
        for msg in self.mav.parse_buffer(data) or ():  # type: ignore[attr-defined]
            kind = msg.get_type()
            self.counts[kind] = self.counts.get(kind, 0) + 1
            if kind == "ATTITUDE":
                self.boot_ms.append((now, msg.time_boot_ms))

    def reset(self) -> None:
        self.counts.clear()
        self.boot_ms.clear()


def realtime_factor(samples: list[tuple[float, int]]) -> float:
    if len(samples) < 2:
        return 0.0
    (w0, b0), (w1, b1) = samples[0], samples[-1]
    return (b1 - b0) / 1000.0 / (w1 - w0)


async def measure(n: int, bundle: Path, workdir: Path) -> dict[str, float]:
    indices = [i for i in range(px4_sitl.MAX_VEHICLES) if px4_sitl.instance_ports_free(i)][:n]
    if len(indices) < n:
        raise SystemExit(f"bench_px4: only {len(indices)} PX4 instances' ports are free here")
    loop = asyncio.get_running_loop()
    listeners, transports = [], []
    for i in indices:
        transport, proto = await loop.create_datagram_endpoint(
            Listener, local_addr=("127.0.0.1", SITL_BASE_PORT + i)
        )
        listeners.append(proto)
        transports.append(transport)
    dist = px4_sitl.unpack(bundle, workdir)
    procs = []
    try:
        for k, i in enumerate(indices):
            home = (HOME[0], HOME[1] + k * 1e-4, HOME[2])
            procs.append(await px4_sitl.spawn(dist, workdir / f"instance_{i}", i, home))
        await px4_sitl.wait_ready(
            [(workdir / f"instance_{i}", p) for i, p in zip(indices, procs, strict=True)], 60.0
        )
        await asyncio.sleep(SETTLE)  # the instances settle: not a wait for an event
        ps = [psutil.Process(p.pid) for p in procs]
        for p in ps:
            p.cpu_percent()
        for listener in listeners:
            listener.reset()
        await asyncio.sleep(WINDOW)  # the measurement window
        cpu = sum(p.cpu_percent() for p in ps) / 100.0
        rss = sum(p.memory_info().rss for p in ps) / 2**20
    finally:
        await px4_sitl.stop(procs)
        for transport in transports:
            transport.close()
    rtf = [realtime_factor(lst.boot_ms) for lst in listeners]
    lpn = [lst.counts.get("LOCAL_POSITION_NED", 0) / WINDOW for lst in listeners]
    hb = [lst.counts.get("HEARTBEAT", 0) / WINDOW for lst in listeners]
    return {
        "n": n,
        "rtf_min": min(rtf),
        "rtf_mean": sum(rtf) / n,
        "lpn_min": min(lpn),
        "hb_min": min(hb),
        "cpu": cpu,
        "rss_mb": rss,
        "load1": os.getloadavg()[0],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", type=int, nargs="+", default=[1, 5, 10])
    parser.add_argument("--px4-bundle", type=Path, default=None)
    args = parser.parse_args()
    try:
        bundle = px4_sitl.find_bundle(args.px4_bundle)
    except px4_sitl.Px4Error as exc:
        print(f"bench_px4: skipped: {exc}")  # `make bench` runs it where there is a bundle
        return 0
    print("   N  RTF min  RTF mean  LPN min Hz  HB min Hz  CPU (cores)  RSS MB  load  sustained")
    for n in args.counts:
        with tempfile.TemporaryDirectory(prefix="bench-px4-") as tmp:
            r = asyncio.run(measure(n, bundle, Path(tmp)))
        ok = r["rtf_min"] >= 0.97 and r["lpn_min"] >= 27.0
        print(
            f"{n:4d}  {r['rtf_min']:7.3f}  {r['rtf_mean']:8.3f}  {r['lpn_min']:10.1f}  "
            f"{r['hb_min']:9.2f}  {r['cpu']:11.2f}  {r['rss_mb']:6.0f}  {r['load1']:4.1f}  "
            f"{'yes' if ok else 'NO'}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
