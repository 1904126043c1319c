#!/usr/bin/env python3
"""Error against run time: mesh and time-step ladders per contact scheme and solver (issue 5).

    scripts/in-env python3 benchmarks/study.py                       # the full study, about 5 minutes
    scripts/in-env python3 benchmarks/study.py --parts time --time-sizes 160e-6 --reuse
    scripts/in-env python3 benchmarks/study.py --quick               # 160 um only, about 15 s
    scripts/in-env python3 benchmarks/study.py --parts block --out runs/study_block   # the block alone
    scripts/in-env python3 benchmarks/study.py --parts plastic --out runs/study_plastic   # the j2 ball alone

The study (its ladders, analysis, tables and plots) is impact_fenicsx/studies/accuracy.py, whose docstring
describes it; this script is its command line.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from mpi4py import MPI  # noqa: E402

from impact_fenicsx.studies.accuracy import (  # noqa: E402
    DEFAULT_OUT,
    Plan,
    defaults_text,
    orders_text,
    run_study,
)


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(",") if x.strip())


def _ladder(text: str) -> tuple[str, float, tuple[float, ...]]:
    """SCHEME:CFL:H1,H2,... -> (scheme, cfl, sizes)."""
    scheme, cfl, sizes = text.split(":")
    return scheme, float(cfl), _floats(sizes)


def build_parser() -> argparse.ArgumentParser:
    d = Plan()
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] + " See the module docstring.")
    p.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help="output folder (default benchmarks/out/study)"
    )
    p.add_argument(
        "--parts", default=",".join(d.parts), help=f"studies to run, comma-separated (default {','.join(d.parts)})"
    )
    p.add_argument("--quick", action="store_true", help="160 um ladders only (the test's size)")
    p.add_argument(
        "--schemes", default=",".join(d.schemes), help="contact schemes of the time and space studies"
    )
    p.add_argument(
        "--time-sizes", type=_floats, help=f"meshes of the time ladders, m (default {d.time_sizes})"
    )
    p.add_argument(
        "--time-levels", type=_floats, help=f"cfl ladder of the stable schemes (default {d.time_cfl})"
    )
    p.add_argument(
        "--thesis-levels", type=_floats, help=f"cfl ladder of the thesis scheme (default {d.thesis_cfl})"
    )
    p.add_argument(
        "--space",
        action="append",
        metavar="SCHEME:CFL:H1,H2,...",
        help="a mesh ladder (repeatable; the first is the h -> 0 reference), e.g. "
        "redistributed_newmark:4:160e-6,80e-6,40e-6,20e-6,10e-6 (default: "
        + "; ".join(f"{s}:{c:g}:{','.join(f'{h:g}' for h in hs)}" for s, c, hs in d.space)
        + ")",
    )
    p.add_argument(
        "--block",
        metavar="SCHEME:CFL:H1,H2,...",
        help="the mesh ladder on the 3 cm steel block (default "
        f"{d.block[0]}:{d.block[1]:g}:{','.join(f'{h:g}' for h in d.block[2])})",
    )
    p.add_argument(
        "--plastic-sizes",
        type=_floats,
        help="mesh ladder of the j2 ball at the default step, m (default "
        f"{','.join(f'{h:g}' for h in d.plastic_sizes)})",
    )
    p.add_argument(
        "--plastic-steps",
        type=_floats,
        help="step ladder of the j2 ball on --plastic-step-size, steps per Hertz contact time (default "
        f"{','.join(f'{n:g}' for n in d.plastic_steps)})",
    )
    p.add_argument(
        "--plastic-step-size",
        type=float,
        help=f"mesh of the j2 ball's step ladder, m (default {d.plastic_step_size:g})",
    )
    p.add_argument(
        "--solver-cfl", type=_floats, help=f"cfl values of the KSP variants (default {d.solver_cfl})"
    )
    p.add_argument(
        "--reuse", action="store_true", help="read back finished runs of the same scene from --out"
    )
    p.add_argument("--no-warmup", action="store_true", help="do not pre-compile each run's forms")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    plan = Plan.quick() if args.quick else Plan()
    changes = {"parts": tuple(args.parts.split(",")), "schemes": tuple(args.schemes.split(","))}
    for name, field_name in (
        ("time_sizes", "time_sizes"),
        ("time_levels", "time_cfl"),
        ("thesis_levels", "thesis_cfl"),
        ("solver_cfl", "solver_cfl"),
        ("plastic_sizes", "plastic_sizes"),
        ("plastic_steps", "plastic_steps"),
        ("plastic_step_size", "plastic_step_size"),
    ):
        if getattr(args, name) is not None:
            changes[field_name] = getattr(args, name)
    if args.space:
        changes["space"] = tuple(_ladder(t) for t in args.space)
    if args.block:
        changes["block"] = _ladder(args.block)
    plan = Plan(**{**asdict(plan), **changes})
    command = "scripts/in-env python3 benchmarks/study.py " + " ".join(
        argv if argv is not None else sys.argv[1:]
    )
    rows, analysis = run_study(
        plan, args.out, MPI.COMM_WORLD, args.reuse, not args.no_warmup, command.strip()
    )
    if MPI.COMM_WORLD.rank == 0:
        print(orders_text(analysis))
        print(defaults_text(analysis))
        print(f"wrote {args.out}/study.csv, study.md, study.json and the plots")
    return 0


if __name__ == "__main__":
    sys.exit(main())
