"""``python -m tests.fuzz``: run the fuzzer from the command line (see the package docstring)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tests.fuzz.runner import run
from tests.fuzz.targets import DEFAULT_TARGETS, TARGETS


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.fuzz", description=__doc__)
    ap.add_argument("--cases", type=int, default=1000, help="number of cases (spread over the targets)")
    ap.add_argument("--seed", type=int, default=0, help="master seed (cases are reproducible from it)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds before a case counts as a hang")
    ap.add_argument("--mem-limit-mb", type=int, default=1536, help="address space a case may add")
    ap.add_argument(
        "--targets", default=",".join(DEFAULT_TARGETS), help=f"comma list of {', '.join(TARGETS)}"
    )
    ap.add_argument("--out", type=Path, default=None, help="directory for the failing inputs")
    ap.add_argument("--json", type=Path, default=None, help="write the full report here")
    args = ap.parse_args()
    targets = [t for t in args.targets.split(",") if t]
    unknown = [t for t in targets if t not in TARGETS]
    if unknown:
        ap.error(f"unknown targets {unknown}; known: {', '.join(TARGETS)}")
    report = run(
        args.cases, seed=args.seed, jobs=args.jobs, timeout=args.timeout, targets=targets,
        out_dir=args.out, mem_limit_mb=args.mem_limit_mb, progress=True,
    )  # fmt: skip
    print(report.summary())
    if args.json is not None:
        args.json.write_text(json.dumps(report.as_dict(), indent=1))
    return 1 if report.n_failures else 0


if __name__ == "__main__":
    sys.exit(main())
