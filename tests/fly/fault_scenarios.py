"""The fault scenarios of docs/fault-table.md, in one place: the flags each flies with on
the bundled stub, and the exit code it is promised. ``benchmarks/fault_table.py`` flies
them and writes the table; the tests that fly a scenario take its flags and its promised
code from here, and ``test_fly_latency.py`` checks the table lists every scenario with
the code promised here, so the document, the promises and the tests cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from swarm_ctl.flight.outcome import Exit

ROOT = Path(__file__).resolve().parents[2]
MISSION = ROOT / "missions" / "line_formation.yaml"
TABLE = ROOT / "docs" / "fault-table.md"


@dataclass(frozen=True)
class Scenario:
    """One fault flight of the default mission with the lean telemetry rates."""

    name: str
    stub_args: tuple[str, ...]
    expected: Exit  # the exit code the flight is promised
    speed: float = 4.0  # --sitl-speed; faults and latency are vehicle seconds
    what: str = ""
    #: Set when the flight is known not to keep its promise (an xfail test says why);
    #: the table then shows what it measured, beside the promise.
    known_failure: str | None = None

    @property
    def flags(self) -> str:
        """The ``swarm-ctl fly`` options that fly it."""
        return " ".join(
            [f"--sitl-speed {self.speed:g}", *(f"--sitl-arg={a}" for a in self.stub_args)]
        )


LATENCY = "--latency=0.15"  # 150 ms each way, vehicle seconds
LOSS = "--drop=0.2"  # 20 % of datagrams lost, each way

SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("clean", (), Exit.OK, what="no fault: the baseline"),
        Scenario("loss-20", (LOSS,), Exit.OK, what="20 % datagram loss each way"),
        Scenario("latency-150ms", (LATENCY,), Exit.OK, what="150 ms added each way"),
        Scenario(
            "latency-150ms-loss-20",
            (LATENCY, LOSS),
            Exit.OK,
            what="150 ms each way and 20 % loss",
        ),
        Scenario(
            "follower-killed",
            ("--kill=4@30",),
            Exit.LOST,
            speed=5.0,
            what="follower 4's link cut at 30 s: re-formed by four; 4 is lost (exit 6)",
        ),
        Scenario(
            "follower-battery",
            ("--battery-fail=3@30",),
            Exit.OK,
            speed=5.0,
            what="follower 3's battery fails at 30 s (COM_LOW_BAT_ACT 0): dropped, landed",
        ),
        Scenario(
            "acks-lost",
            ("--drop-ack=3:DO_SET_MODE@0", "--drop-ack=3:COMPONENT_ARM_DISARM@0"),
            Exit.OK,
            speed=2.0,  # ACK timeouts are wall seconds: at 5x four outlast COM_DISARM_PRFLT
            what="every mode and ARM ACK of vehicle 3 lost: judged by its HEARTBEAT",
        ),
        Scenario(
            "leader-killed",
            ("--kill=1@30",),
            Exit.LOST,
            speed=5.0,
            what="the leader's link cut at 30 s at 6.4 m/s: re-election",
            known_failure=(
                "known collision (xfail in tests/fly/test_fly_faults.py): followers pass "
                "within the safety radius of the silent leader"
            ),
        ),
    )
}
