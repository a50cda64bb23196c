"""The fuzz corpus: cases of datagrams kept as hex text in ``tests/fuzz/corpus/*.hex``.

A case is a sequence of datagrams replayed in order on fresh targets, each datagram
followed by a tick and the invariant checks (:func:`replay`), so a finding that needs
state (armed, signing on, an origin known) replays as it was found. Format::

    # case: NAME target=stub|controller|both
    # any further comment lines (what the case is, which fix it guards)
    HEX OF ONE DATAGRAM
    HEX OF THE NEXT DATAGRAM   (an empty datagram is written as "-")

Files: ``seed.hex`` (one case per generator kind and mutation, written by
``benchmarks/fuzz_mavlink.py --write-seed``), ``regressions.hex`` (every datagram that
once broke a target, with the fix it guards), ``found.hex`` (the datagrams a long run
found interesting, i.e. that moved a target into a state it had not been in, in order).
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from tests.fuzz.targets import ControllerTarget, StubTarget

CORPUS = Path(__file__).parent / "corpus"
TARGETS = ("controller", "stub")


@dataclass
class Case:
    """Datagrams replayed in order on a fresh target (``both``: on each)."""

    name: str
    target: str
    datagrams: list[bytes]
    comments: list[str] = field(default_factory=list)

    def targets(self) -> tuple[str, ...]:
        return TARGETS if self.target == "both" else (self.target,)


def parse(text: str, source: str = "") -> list[Case]:
    """The cases of one corpus file; ValueError naming the line for anything else."""
    cases: list[Case] = []
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("# case:"):
            words = line.removeprefix("# case:").split()
            target = "both"
            for word in words[1:]:
                key, _, value = word.partition("=")
                if key == "target" and value in (*TARGETS, "both"):
                    target = value
                else:
                    raise ValueError(f"{source}:{number}: unknown case option {word!r}")
            cases.append(Case(words[0] if words else f"case{len(cases)}", target, []))
            continue
        if line.startswith("#"):
            if cases:  # before the first case: the file's own header
                cases[-1].comments.append(line.removeprefix("#").strip())
            continue
        if not cases:
            raise ValueError(f"{source}:{number}: datagram before any '# case:' line")
        try:
            cases[-1].datagrams.append(b"" if line == "-" else bytes.fromhex(line))
        except ValueError:
            raise ValueError(f"{source}:{number}: not hex: {line[:40]!r}") from None
    return cases


def load(directory: Path = CORPUS) -> list[Case]:
    """Every case of every ``*.hex`` file, each named ``file:case``."""
    out = []
    for path in sorted(directory.glob("*.hex")):
        for case in parse(path.read_text(encoding="ascii"), str(path)):
            case.name = f"{path.stem}:{case.name}"
            out.append(case)
    return out


def format_case(case: Case) -> str:
    lines = [f"# case: {case.name} target={case.target}"]
    lines += [f"# {c.encode('ascii', 'backslashreplace').decode()}" for c in case.comments]
    lines += [d.hex() if d else "-" for d in case.datagrams]
    return "\n".join(lines) + "\n\n"


def write(path: Path, cases: Iterable[Case], header: str = "") -> None:
    """Write ``cases`` to ``path``, after ``header`` as comment lines."""
    text = "".join(f"# {line}\n" for line in header.splitlines())
    text += "\n" if header else ""
    path.write_text(text + "".join(format_case(c) for c in cases), encoding="ascii")


def make_target(name: str, log_dir: Path | None = None) -> ControllerTarget | StubTarget:
    return ControllerTarget(log_dir) if name == "controller" else StubTarget()


def replay(case: Case, log_root: Path | None = None) -> None:
    """Replay ``case`` on fresh targets: every datagram, a tick, the invariants. Raises
    what the first failing step raises (an escaped exception or an InvariantError)."""
    for name in case.targets():
        with tempfile.TemporaryDirectory() as tmp:
            target = make_target(name, Path(tmp) if name == "controller" else None)
            try:
                for k, datagram in enumerate(case.datagrams):
                    target.feed(datagram, k)
                    target.tick()
                    target.check()
            finally:
                target.close()
