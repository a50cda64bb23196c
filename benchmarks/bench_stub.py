"""How many vehicles one sitl-stub process keeps in real time (run on demand).

For each swarm size and rate profile this starts ``python -m sitl_stub`` as its own
process, gives every vehicle a listening UDP port (like a ground controller's ``udpin``),
reads a few of them fully, and measures over a window:

- requested telemetry rate (vehicles × sum of the profile's rates) — the baseline — against
  the rate the stub actually sent (its report) and the rate one sampled vehicle delivered;
- the real-time factor (simulated seconds per wall second, from the report);
- CPU of the stub process (1.0 = one core) and its resident memory.

A configuration counts as sustained when the real-time factor is ≥ 0.97, the achieved
message rate is ≥ 95 % of the requested one, and the stub uses < 95 % of one core.
With ``--gcs-load`` a load generator also sends every vehicle a GCS heartbeat (1 Hz) and a
velocity setpoint stream (20 Hz, MAVSDK's rate), as a swarm controller would. Every vehicle
also streams its ground-station link (PX4 SITL's second MAVLink instance) to one drained
port, and the requested rate counts both links; ``--no-gcs-link`` runs the API link alone.

    .venv/bin/python benchmarks/bench_stub.py            # full sweep (~2 min)
    .venv/bin/python benchmarks/bench_stub.py --quick    # two sizes per profile
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import psutil
from pymavlink.dialects.v20 import common as mavlink

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sitl_stub import telemetry  # noqa: E402
from sitl_stub.wire import parse_datagram  # noqa: E402
from tests.ports import free_base_port  # noqa: E402

SAMPLED = 3  # vehicles whose telemetry the benchmark reads and counts


@dataclass
class Result:
    profile: str
    vehicles: int
    gcs_load: bool
    gcs_link: bool
    requested: float
    sent: float
    sampled_lpn_hz: float
    lpn_hz_wanted: float
    rtf: float
    cpu: float
    rss_mb: float

    @property
    def sustained(self) -> bool:
        return self.rtf >= 0.97 and self.sent >= 0.95 * self.requested and self.cpu < 0.95

    def row(self) -> str:
        ok = "yes" if self.sustained else "no"
        return (
            f"{self.profile:8} {self.vehicles:6} {'yes' if self.gcs_load else 'no':>4} "
            f"{'yes' if self.gcs_link else 'no':>4} "
            f"{self.requested:10.0f} {self.sent:10.0f} {self.sent / self.requested:6.1%} "
            f"{self.sampled_lpn_hz:6.1f}/{self.lpn_hz_wanted:<5.0f} {self.rtf:5.2f} "
            f"{self.cpu:5.2f} {self.rss_mb:7.1f}  {ok}"
        )


HEADER = (
    "profile  vehicles  gcs link  requested/s    sent/s   ratio  LPN Hz/want   rtf   cpu  RSS MB"
    "  sustained"
)


class Sinks:
    """Listening sockets for every vehicle; a few are read and counted, the rest only
    absorb datagrams (the kernel drops what overflows, as it would for a slow reader)."""

    def __init__(self, base: int, n: int) -> None:
        self.socks = []
        for i in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20 if i < SAMPLED else 4096)
            s.bind(("127.0.0.1", base + i))
            self.socks.append(s)
        self.counts = [0] * SAMPLED
        self.counting = False
        self.stop = False
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        sampled = self.socks[:SAMPLED]
        while not self.stop:
            ready, _, _ = select.select(sampled, [], [], 0.05)
            for s in ready:
                data = s.recv(65536)
                if self.counting:
                    self.counts[sampled.index(s)] += sum(
                        inc.msg.get_type() == "LOCAL_POSITION_NED" for inc in parse_datagram(data)
                    )

    def close(self) -> None:
        self.stop = True
        self.thread.join(timeout=2)
        for s in self.socks:
            s.close()


class GcsLoad:
    """Heartbeat at 1 Hz and velocity setpoints at 20 Hz to every vehicle."""

    def __init__(self, socks: list[socket.socket], stub_base: int) -> None:
        self.socks = socks
        self.stub_base = stub_base
        self.stop = False
        mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav)
        self.sp = [
            mavlink.MAVLink_set_position_target_local_ned_message(
                0, i % 255 + 1, 1, 1, 0x9C7, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0
            ).pack(mav)
            for i in range(len(socks))
        ]
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        k = 0
        next_t = time.monotonic()
        while not self.stop:
            for i, s in enumerate(self.socks):
                addr = ("127.0.0.1", self.stub_base + i)
                try:
                    s.sendto(self.sp[i], addr)
                    if k % 20 == 0:
                        s.sendto(self.hb, addr)
                except OSError:
                    pass
            k += 1
            next_t += 0.05
            time.sleep(max(0.0, next_t - time.monotonic()))

    def close(self) -> None:
        self.stop = True
        self.thread.join(timeout=2)


def requested_rate(profile: str, n: int, gcs_link: bool) -> float:
    per_vehicle = sum(telemetry.PROFILES[profile].values())
    if gcs_link:
        per_vehicle += sum(telemetry.GCS_PROFILES[profile].values())
    return n * per_vehicle


def gcs_sink(port: int) -> socket.socket:
    """The ground-station port every vehicle's GCS link sends to, drained and discarded."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.setblocking(False)

    def drain() -> None:
        while s.fileno() >= 0:
            select.select([s], [], [], 0.05)
            try:
                while True:
                    s.recv(65536)
            except (BlockingIOError, OSError):
                continue

    threading.Thread(target=drain, daemon=True).start()
    return s


def run_one(profile: str, n: int, window: float, gcs_load: bool, gcs_link: bool) -> Result:
    base = free_base_port(
        2 * n + 1, "127.0.0.1"
    )  # n listening ports for the "GCS", then n for the stub, then the GCS-link port
    stub_base = base + n
    sinks = Sinks(base, n)
    gcs_port = base + 2 * n
    gcs = gcs_sink(gcs_port) if gcs_link else None
    report = Path(tempfile.mkstemp(suffix=".json")[1])
    cmd = [
        sys.executable, "-m", "sitl_stub", "--vehicles", str(n), "--rates", profile,
        "--base-port", str(base), "--bind-base-port", str(stub_base), "--report", str(report),
        "--param", "NAV_DLL_ACT=0",
        *(["--gcs-port", str(gcs_port)] if gcs_link else ["--no-gcs-link"]),
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, cwd=REPO, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})  # fmt: skip
    load = None
    try:
        assert proc.stdout is not None
        ready = proc.stdout.readline()
        assert "vehicles up" in ready, ready
        if gcs_load:
            load = GcsLoad(sinks.socks, stub_base)
        ps = psutil.Process(proc.pid)
        time.sleep(1.0)  # warm-up
        c0, t0 = ps.cpu_times(), time.monotonic()
        sinks.counting = True
        time.sleep(window)
        sinks.counting = False
        c1, t1 = ps.cpu_times(), time.monotonic()
        rss = ps.memory_info().rss / 2**20
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=30)
    finally:
        if load is not None:
            load.close()
        if proc.poll() is None:
            proc.kill()
        sinks.close()
        if gcs is not None:
            gcs.close()
    data = json.loads(report.read_text())
    report.unlink()
    cpu = (c1.user + c1.system - c0.user - c0.system) / (t1 - t0)
    sent = data["datagrams"]["messages_out"] / max(data["sim_time"], 1e-9) * data["realtime_factor"]
    lpn_wanted = telemetry.PROFILES[profile][telemetry.LOCAL_POSITION_NED]
    return Result(
        profile, n, gcs_load, gcs_link, requested_rate(profile, n, gcs_link), sent,
        sum(sinks.counts) / SAMPLED / (t1 - t0), lpn_wanted, data["realtime_factor"], cpu, rss,
    )  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer sizes")
    ap.add_argument("--window", type=float, default=4.0, help="measuring window, s")
    ap.add_argument("--gcs-load", action="store_true", help="also stream setpoints to all")
    ap.add_argument("--no-gcs-link", action="store_true", help="the API link only")
    ap.add_argument("--sizes", type=str, default=None, help="only these sizes, e.g. 50,100")
    args = ap.parse_args()
    sweeps = {
        "onboard": [50, 100, 150, 200, 250] if not args.quick else [100, 200],
        "light": [500, 1000, 1500, 2000] if not args.quick else [1000, 1500],
    }
    print(f"sitl-stub benchmark on {os.cpu_count()} cores, window {args.window:g} s")
    if args.sizes:
        only = {int(size) for size in args.sizes.split(",")}
        sweeps = {profile: sorted(only) for profile in sweeps}
    gcs_link = not args.no_gcs_link
    print(f"rates per vehicle: onboard {sum(telemetry.ONBOARD_RATES.values()):.0f} msg/s, "
          f"light {sum(telemetry.LIGHT_RATES.values()):.0f} msg/s, ground-station link "
          f"{sum(telemetry.GCS_RATES.values()) if gcs_link else 0:.0f} msg/s")  # fmt: skip
    print(HEADER)
    results: list[Result] = []
    for profile, sizes in sweeps.items():
        for n in sizes:
            loads = [False, True] if args.gcs_load else [False]
            for load in loads:
                r = run_one(profile, n, args.window, load, gcs_link)
                results.append(r)
                print(r.row(), flush=True)
    print()
    for profile in sweeps:
        for load in sorted({r.gcs_load for r in results}):
            ok = [r.vehicles for r in results if r.profile == profile and r.gcs_load == load
                  and r.sustained]  # fmt: skip
            best = max(ok) if ok else 0
            print(f"{profile:8} gcs-load={'yes' if load else 'no ':3}: sustained up to "
                  f"{best} vehicles in real time (of {sweeps[profile]})")  # fmt: skip
    thousand = [r for r in results if r.vehicles == 1000]
    if thousand:
        print(f"RSS at 1000 vehicles: {max(r.rss_mb for r in thousand):.0f} MB")


if __name__ == "__main__":
    main()
