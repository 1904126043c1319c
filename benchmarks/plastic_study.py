#!/usr/bin/env python3
"""The elastoplastic impact study (issue 11): convergence, Thornton, Perzyna, and the thesis's estimate.

    scripts/in-env python3 benchmarks/plastic_study.py             # every part, about 15 minutes on 2 cores
    scripts/in-env python3 benchmarks/plastic_study.py --only speed perzyna
    scripts/in-env python3 benchmarks/plastic_study.py --report    # the tables again from the runs on disk

Each part is a sweep of the product (`run.py sweep`, under `mpirun -n RANKS`: the cases spread over the ranks)
of scenes/plastic.toml (the thesis ball at 2 m/s, j2, perfectly plastic, Y = 2 GPa, P1 at 40 um, the default
step), into benchmarks/out/plastic_study/<part>/:

* mesh:    P1 at 160, 80, 40, 20 um and P2 at 160, 80, 40 um (P1 locking under plastic flow, measured);
* step:    107, 214 (the default), 428 and 856 steps per Hertz contact time, P1 at 40 um;
* speed:   0.25 to 10 m/s beside Thornton 1997 (restitution and dent), with the mean contact pressure at the
           peak force, F / (pi a^2), the quantity Thornton's limiting pressure 1.6 Y stands for;
* perzyna: mu = 1e2 to 1e7 Pa s (the coupled viscoplastic ball) beside the thesis's a-posteriori estimate
           E_p = (int mu dE_p/dt dt) / mu from the elastic run's stresses (stress.enabled, eq. 4.8).

The limits and observed orders come from the finest three members of each ladder (Richardson). Tables go to
benchmarks/out/plastic_study/study.md (docs/plasticity.md quotes them) and study.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from impact_fenicsx.analysis import thornton  # noqa: E402
from impact_fenicsx.analysis.hertz import HertzImpact, effective_modulus  # noqa: E402
from impact_fenicsx.config.scene import load_scene  # noqa: E402
from impact_fenicsx.sweep.table import read_numbers  # noqa: E402

SCENE = REPO / "scenes" / "plastic.toml"
OUT = REPO / "benchmarks" / "out" / "plastic_study"
T_HERTZ = HertzImpact.from_lame(0.01, 7850.0, 121e9, 80.8e9, 2.0).contact_time
PARTS = {
    "mesh_p1": ["--vary", "mesh.size_contact=160e-6,80e-6,40e-6,20e-6", "--set", "mesh.degree=1"],
    "mesh_p2": ["--vary", "mesh.size_contact=160e-6,80e-6,40e-6", "--set", "mesh.degree=2"],
    "step": ["--vary", "time.dt=" + ",".join(f"{T_HERTZ / n:.6e}" for n in (107, 214, 428, 856))],
    "speed": ["--vary", "ball.speed=0.25,0.5,1,2,5,10"],
    "perzyna": ["--vary", "ball.viscoplastic_viscosity=0,1e2,1e4,1e5,1e6,1e7,1e8"],
    "elastic_stress": ["--vary", "ball.model=elastic", "--set", "stress.enabled=true", "--set", "stress.every=2"],
}
GROUPS = {"mesh": ("mesh_p1", "mesh_p2"), "step": ("step",), "speed": ("speed",),
          "perzyna": ("perzyna", "elastic_stress")}


def run_part(name: str, ranks: int, force: bool = False) -> float:
    """One sweep under mpirun; returns its wall time (s)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PMIX_")}
    cmd = [sys.executable, "run.py", "sweep", str(SCENE), *PARTS[name], "--out", str(OUT / name), "--quiet"]
    cmd += ["--force"] if force else []
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), *cmd]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        print(f"{name}: exit {proc.returncode}\n{proc.stderr[-2000:]}", file=sys.stderr)
    return wall


def read(name: str) -> list[dict]:
    """sweep.csv of a part as dicts of floats (where they parse)."""
    return read_numbers(OUT / name / "sweep.csv")


def richardson(h: list[float], q: list[float]) -> tuple[float, float]:
    """Limit and observed order from the three finest (h, q) pairs with a constant refinement ratio."""
    (h1, q1), (h2, q2), (h3, q3) = sorted(zip(h, q, strict=True))[:3]
    r = h2 / h1
    d1, d2 = q2 - q1, q3 - q2
    if d1 == 0.0 or d2 / d1 <= 0.0:
        return q1, math.nan
    p = math.log(d2 / d1) / math.log(r)
    return q1 - d1 / (r**p - 1.0), p


def fmt(x, digits=4) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}g}"


def report() -> str:
    """study.md from the sweeps on disk."""
    lines = ["# The elastoplastic impact study", "",
             f"`scripts/in-env python3 benchmarks/plastic_study.py` (scene {SCENE.relative_to(REPO)}).", ""]
    keys = ("restitution", "permanent_dent", "plastic_dissipation")
    results: dict = {}
    for part, key, label, scale_h in (("mesh_p1", "mesh.size_contact", "P1, element size (um)", 1e6),
                                      ("mesh_p2", "mesh.size_contact", "P2, element size (um)", 1e6),
                                      ("step", "time.dt", "step (ns)", 1e9)):
        rows = [r for r in read(part) if r.get("status") == "done"]
        if not rows:
            continue
        lines += [f"## {label}", "", "| " + label + " | restitution | dent (um) | plastic work (J) | wall (s) |",
                  "| --- | --- | --- | --- | --- |"]
        for r in sorted(rows, key=lambda r: -r[key]):
            lines.append(f"| {r[key] * scale_h:.4g} | {r['restitution']:.5f} | {r['permanent_dent'] * 1e6:.3f} | "
                         f"{r['plastic_dissipation']:.5f} | {r['wall_time']:.1f} |")
        if len(rows) >= 3:
            lim = {k: richardson([r[key] for r in rows], [r[k] for r in rows]) for k in keys}
            results[part] = lim
            lines += ["", "Limit (Richardson, finest three) and observed order: " + "; ".join(
                f"{k} {fmt(v[0], 5)} (order {fmt(v[1], 2)})" for k, v in lim.items()), ""]
    speed = [r for r in read("speed") if r.get("status") == "done"]
    if speed:
        sc = load_scene(SCENE)
        b = sc.ball
        e_star = effective_modulus(b.youngs_modulus, b.poisson_ratio)
        lines += ["## Restitution and dent against speed, beside Thornton 1997 (p_y = 1.6 Y)", "",
                  "| speed (m/s) | e (FE) | e (Thornton) | dent FE (um) | dent Thornton (um) | mean pressure at peak "
                  "/ Y | max plastic strain |", "| --- | --- | --- | --- | --- | --- | --- |"]
        for r in sorted(speed, key=lambda r: r["ball.speed"]):
            th = thornton.ThorntonImpact.from_ball(b.radius, b.density, b.youngs_modulus, b.poisson_ratio,
                                                   r["ball.speed"], b.yield_strength)
            pm = r["max_contact_force"] / (math.pi * r["max_contact_radius"] ** 2) / b.yield_strength
            lines.append(f"| {r['ball.speed']:g} | {r['restitution']:.4f} | {th.restitution:.4f} | "
                         f"{r['permanent_dent'] * 1e6:.2f} | {th.residual_approach * 1e6:.2f} | {pm:.2f} | "
                         f"{r['max_plastic_strain']:.4f} |")
        lines += ["", f"(E* = {e_star:.4g} Pa; the contact radius is the outermost loaded node plus half a spacing)",
                  ""]
    perz = [r for r in read("perzyna") if r.get("status") == "done"]
    est = [r for r in read("elastic_stress") if r.get("status") == "done"]
    if perz:
        integral = est[0].get("plastic_energy_rate_integral") if est else None
        lines += ["## Perzyna: the coupled viscoplastic ball beside the thesis's estimate", "",
                  "| mu (Pa s) | e | plastic work (J) | max plastic strain | thesis estimate -int/mu (J) | "
                  "coupled / estimate |", "| --- | --- | --- | --- | --- | --- |"]
        for r in sorted(perz, key=lambda r: r["ball.viscoplastic_viscosity"]):
            mu = r["ball.viscoplastic_viscosity"]
            e_est = (-integral / mu) if (integral is not None and mu > 0) else None
            ratio = r["plastic_dissipation"] / e_est if e_est else None
            lines.append(f"| {mu:g} | {r['restitution']:.4f} | {r['plastic_dissipation']:.5f} | "
                         f"{r['max_plastic_strain']:.4f} | {fmt(e_est)} | {fmt(ratio, 3)} |")
        if integral is not None:
            lines += ["", f"Elastic run's Perzyna integral int mu dE_p/dt dt = {integral:.4g} J Pa s.", ""]
    (OUT / "study.json").write_text(json.dumps(results, indent=1))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", nargs="*", choices=sorted(GROUPS), help="parts to run (default: all)")
    p.add_argument("--ranks", type=int, default=2, help="mpirun -n for each sweep (default 2)")
    p.add_argument("--report", action="store_true", help="only rebuild the tables from the runs on disk")
    p.add_argument("--force", action="store_true", help="run every case again (the sweeps' --force)")
    args = p.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    if not args.report:
        for group in args.only or list(GROUPS):
            for part in GROUPS[group]:
                wall = run_part(part, args.ranks, args.force)
                print(f"{part}: {wall:.0f} s", flush=True)
    text = report()
    (OUT / "study.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
