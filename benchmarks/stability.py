#!/usr/bin/env python3
"""The stability suite (issue 6): the dt ladder of each contact scheme, stiff and extreme cases, gravity.

    scripts/in-env python3 benchmarks/stability.py              # every case, about a minute on one core
    scripts/in-env python3 benchmarks/stability.py --quick      # the cases tests/test_stability.py runs
    scripts/in-env python3 benchmarks/stability.py --only ladder-thesis gravity_rest

The cases, their checks and the table are impact_fenicsx/studies/stability.py, whose docstring describes them;
this script is its command line.
"""

from __future__ import annotations

import argparse
import csv
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from mpi4py import MPI  # noqa: E402

from impact_fenicsx.cli import setup_logging  # noqa: E402
from impact_fenicsx.studies.stability import COLUMNS, DEFAULT_OUT, judge, markdown, row, run_case, select  # noqa: E402


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--only", nargs="+", metavar="CASE",
                   help="case names or tags (ladder, ladder-thesis, ...)")
    p.add_argument("--quick", action="store_true", help="only the cases the test suite runs")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="folder of stability.md/.csv and the runs")
    args = p.parse_args(argv)
    setup_logging(quiet=True)
    logging.getLogger("impact_fenicsx").setLevel(logging.ERROR)  # the warnings are in the table
    comm = MPI.COMM_WORLD
    cases = select(args.only, args.quick)
    root = args.out / "stability"
    rows, failed = [], []
    t0 = time.perf_counter()
    for case in cases:
        o = run_case(case, root, comm)
        verdict, checks = judge(case, o)
        r = row(case, o, verdict, checks)
        rows.append(r)
        if verdict == "FAIL":
            failed.append(case.name)
        if comm.rank == 0:
            print(f"{case.name:28s} {verdict:8s} {o.wall:6.1f} s  {r['notes']}", flush=True)
    if comm.rank == 0:
        args.out.mkdir(parents=True, exist_ok=True)
        md = markdown(rows)
        (args.out / "stability.md").write_text(
            f"Stability suite: `scripts/in-env python3 benchmarks/stability.py`, {len(rows)} cases, "
            f"{comm.size} rank(s), {time.perf_counter() - t0:.0f} s.\n\n" + md)
        with open(args.out / "stability.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=COLUMNS)
            w.writeheader()
            w.writerows(rows)
        print()
        print(md)
        print(f"{len(rows) - len(failed)} of {len(rows)} cases as expected"
              + (f"; FAILED: {', '.join(failed)}" if failed else "")
              + f"; table in {args.out / 'stability.md'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
