#!/usr/bin/env python3
"""Benchmark of an oblique frictional impact (issue 18, "Performance"): the Chung and Ooi 2011 aluminium oxide
sphere (scenes/friction/chung-ooi-alumina.toml: R 2.5 mm, 3.9 m/s, mu 0.092) at 45 degrees.

    scripts/in-env python3 benchmarks/bench_friction.py [--sizes 80e-6,40e-6,20e-6] [--ranks 2] [--repeat 3]

* converge: e_t, the spin and the contact point's rebound angle at each --sizes (1 rank each) and at half the
  default step on the second finest mesh; the finest run is the reference ("converged" to the differences
  printed beside it).
* target:   the coarsest mesh whose e_t is within 0.02 of the reference, end to end on --ranks ranks (the wall
  clock of the whole mpirun process, median of --repeat runs) against the issue's 3 minutes.

Each case is a subprocess `mpirun -n RANKS python3 run.py ...`; output benchmarks/out/bench_friction/{report.md,
results.json} and one run folder per case. The machine is shared: the 1-minute load at each start is recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SCENE = REPO / "scenes" / "friction" / "chung-ooi-alumina.toml"
OUT = REPO / "benchmarks" / "out" / "bench_friction"
KEYS = ("restitution", "restitution_tangential", "rebound_angle_contact", "psi2", "friction_dissipation")
TARGET_S = 180.0  # the end-to-end bound on 2 ranks
E_T_TOL = 0.02  # e_t within this of the converged value


def run(name: str, sets: list[str], ranks: int) -> dict:
    """One run.py process on `ranks` ranks: its summary, the wall clock of the whole process and the load."""
    out = OUT / name
    cmd = ["mpirun", "-n", str(ranks), sys.executable, str(REPO / "run.py"), str(SCENE), "--out", str(out),
           "--force", "--quiet"] + [a for s in sets for a in ("--set", s)]
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{name}: exit {proc.returncode}\n{proc.stderr[-2000:]}")
    summary = json.loads((out / "summary.json").read_text())
    return {"name": name, "sets": sets, "ranks": ranks, "wall": wall, "load": load, "summary": summary}


def row(r: dict, ref: dict | None) -> str:
    s = r["summary"]
    vals = [s[k] for k in KEYS] + [s["angular_velocity_final"][1]]
    cells = [f"{v:.6g}" for v in vals]
    if ref is not None:
        cells.append(f"{s['restitution_tangential'] - ref['summary']['restitution_tangential']:+.2e}")
    return (f"| {r['name']} | {s['dofs']} | {s['nsteps']} | " + " | ".join(cells)
            + f" | {r['wall']:.1f} | {r['load']:.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="80e-6,40e-6,20e-6", help="mesh.size_contact values, coarse to fine")
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    sizes = [float(v) for v in args.sizes.split(",")]
    conv = [run(f"size-{s * 1e6:g}um", [f"mesh.size_contact={s!r}"], 1) for s in sizes]
    second = conv[-2] if len(conv) > 1 else conv[-1]
    half = run(f"size-{sizes[-2 if len(sizes) > 1 else -1] * 1e6:g}um-dt-half",
               second["sets"] + [f"time.dt={second['summary']['dt'] / 2.0!r}"], 1)
    ref = conv[-1]
    ok = [r for r in conv if abs(r["summary"]["restitution_tangential"]
                                 - ref["summary"]["restitution_tangential"]) <= E_T_TOL]
    chosen = ok[0]
    timed = [run(f"target-{i}", chosen["sets"], args.ranks) for i in range(args.repeat)]
    walls = [t["wall"] for t in timed]
    loads = [t["load"] for t in timed]
    head = ("| case | dofs | steps | " + " | ".join(KEYS) + " | w_y' (rad/s) | e_t - finest | wall (s) | load |")
    lines = [
        "# Oblique frictional impact: Chung and Ooi 2011's Al2O3 sphere at 45 degrees",
        "",
        f"`scripts/in-env python3 benchmarks/bench_friction.py --sizes {args.sizes} --ranks {args.ranks} "
        f"--repeat {args.repeat}`",
        "",
        "Convergence (1 rank each; the finest mesh is the reference):",
        "",
        head,
        "|" + "---|" * (head.count("|") - 1),
        *[row(r, ref) for r in conv + [half]],
        "",
        f"Target: {chosen['name']} (the coarsest mesh with e_t within {E_T_TOL} of the finest) on {args.ranks} "
        f"ranks, end to end: median {statistics.median(walls):.1f} s of {len(walls)} "
        f"({', '.join(f'{w:.1f}' for w in walls)}; loads at start {', '.join(f'{x:.2f}' for x in loads)}), "
        f"against {TARGET_S:.0f} s: {'met' if statistics.median(walls) <= TARGET_S else 'NOT met'}.",
    ]
    (OUT / "report.md").write_text("\n".join(lines) + "\n")
    (OUT / "results.json").write_text(json.dumps({"convergence": conv + [half], "target": timed}, indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
