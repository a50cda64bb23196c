"""Run the conformance checks on the stub and on PX4 SITL and write docs/px4-conformance.md.

    python tools/conformance.py [--px4-bundle DIR] [--out docs/px4-conformance.md]
                                [--json FILE] [--only CHECK]...

The PX4 bundle is ``--px4-bundle``, else ``$SWARM_CTL_PX4_BUNDLE``, else
``../shared/px4-sitl`` beside the repository. Both targets run at once, in real time
(about four minutes). Exit status 1 if an observation differs that the allow-list
(``tests/conformance/differences.py``) does not explain, or a check failed to run.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.conformance import report  # noqa: E402
from tests.conformance.checks import CHECKS  # noqa: E402
from tests.conformance.suite import compare, run_both  # noqa: E402
from tests.conformance.targets import px4_bundle  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--px4-bundle", type=Path, default=None)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "px4-conformance.md")
    parser.add_argument("--json", type=Path, default=None, help="also write the raw rows")
    parser.add_argument("--only", action="append", default=[], help="run only this check")
    parser.add_argument("--keep", type=Path, default=None, help="keep the targets' logs here")
    args = parser.parse_args(argv)
    bundle = args.px4_bundle or px4_bundle()
    if bundle is None:
        print("conformance: no PX4 bundle (give --px4-bundle DIR)", file=sys.stderr)
        return 2
    checks = [c for c in CHECKS if not args.only or c.name in args.only]
    unknown = set(args.only) - {c.name for c in CHECKS}
    if unknown:
        print(f"conformance: no such check: {', '.join(sorted(unknown))}", file=sys.stderr)
        return 2
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=True)
        stub, px4 = asyncio.run(run_both(args.keep, bundle, checks))
    else:
        with tempfile.TemporaryDirectory(prefix="conformance-") as tmp:
            stub, px4 = asyncio.run(run_both(Path(tmp), bundle, checks))
    rows = compare(stub, px4, checks)
    args.out.write_text(report.markdown(rows, stub, px4, checks))
    if args.json is not None:
        args.json.write_text(json.dumps([r.__dict__ for r in rows], indent=1))
    bad = [r for r in rows if not r.match and not r.explained]
    for run in (stub, px4):
        for name, error in run.errors.items():
            print(f"conformance: {run.name}: {name}: {error}", file=sys.stderr)
    for r in bad:
        print(f"conformance: differs: {r.check} / {r.key}: stub {r.stub} | PX4 {r.px4}")
    print(f"conformance: {len(rows)} observations, {len(bad)} unexplained differences")
    return 1 if bad or stub.errors or px4.errors else 0


if __name__ == "__main__":
    sys.exit(main())
