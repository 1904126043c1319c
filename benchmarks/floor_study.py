#!/usr/bin/env python3
"""The deformable floor study (issue 13): block, half-space, plates, stiff floor, plastic bodies.

    scripts/in-env python3 benchmarks/floor_study.py              # every part, about 15 minutes on 2 cores
    scripts/in-env python3 benchmarks/floor_study.py --only block plate
    scripts/in-env python3 benchmarks/floor_study.py --report     # the tables again from the runs on disk

Each part is a sweep (`run.py sweep`, under `mpirun -n RANKS`) of the thesis ball at 2 m/s on a floor, into
benchmarks/out/floor_study/<part>/:

* stiff:      a floor 1000 times stiffer than the ball (E = 210 TPa) against the rigid plane (scenes/fast.toml);
* halfspace:  a 10 cm deep block of radius 3 to 20 cm, clamped or with absorbing (Lysmer-Kuhlemeyer) bottom and
              outer faces: the energy radiated into the floor against Hunter (1957), as the block grows;
* block:      scenes/block.toml (a 3 cm steel block of the same steel, clamped) at 160, 80, 40 and 20 um: the
              Hertz error with the combined modulus (60.2 us, 4.02 kN, 0.639 mm) under mesh refinement;
* size:       blocks of 1, 2, 3, 5 and 10 cm (thickness = radius) at 40 um: where the block stops mattering;
* plate:      steel plates of 5, 10 and 20 mm under the ball (free, radius 10 cm, P2 elements for bending)
              against Zener's (1941) infinite-plate theory (thinner plates hold the ball for 0.6 to 5 ms, while
              their bending waves reach the 10 cm edge and come back: no longer an infinite plate);
* plastic:    a j2 ball on the steel block, and an elastic ball denting an aluminium-like j2 floor (E 70 GPa,
              nu 0.33, Y 300 MPa): the ledger, the dents.

Tables to benchmarks/out/floor_study/study.md (docs/floor.md quotes them).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from impact_fenicsx.analysis.hertz import HertzImpact, equal_spheres_head_on  # noqa: E402
from impact_fenicsx.analysis.hunter import HunterImpact  # noqa: E402
from impact_fenicsx.analysis.zener import ZenerImpact  # noqa: E402
from impact_fenicsx.sweep.table import read_numbers  # noqa: E402

OUT = REPO / "benchmarks" / "out" / "floor_study"
BLOCK = REPO / "scenes" / "block.toml"
FAST = REPO / "scenes" / "fast.toml"
ALUMINIUM = ["floor.youngs_modulus=70e9", "floor.poisson_ratio=0.33", "floor.density=2700",
             "floor.yield_strength=300e6"]
# part -> (scene, sweep arguments)
PARTS = {
    "rigid": (FAST, ["--vary", "ball.speed=2"]),
    "stiff": (FAST, ["--vary", "floor.youngs_modulus=210e12", "--vary", "floor.poisson_ratio=0.3",
                     "--set", "floor.model=elastic"]),
    "block": (BLOCK, ["--vary", "mesh.size_contact=160e-6,80e-6,40e-6,20e-6"]),
    "size": (BLOCK, ["--vary", "floor.thickness=0.01,0.02,0.03,0.05,0.1", "--set", "floor.radius=0.05"]),
    "halfspace": (BLOCK, ["--vary", "floor.support=fixed,absorbing", "--vary", "floor.radius=0.03,0.05,0.1,0.2",
                          "--set", "floor.thickness=0.1"]),
    "plate": (BLOCK, ["--vary", "floor.thickness=0.02,0.01,0.005", "--set", "floor.radius=0.1",
                      "--set", "floor.support=free", "--set", "mesh.degree=2", "--set", "mesh.size_contact=80e-6"]),
    "plastic_ball": (BLOCK, ["--vary", "ball.model=j2"]),
    "aluminium": (BLOCK, ["--vary", "floor.yield_strength=300e6", "--set", "floor.model=j2",
                          *(a for s in ALUMINIUM[:-1] for a in ("--set", s))]),
}
GROUPS = {"stiff": ("rigid", "stiff"), "block": ("block",), "size": ("size",), "halfspace": ("halfspace",),
          "plate": ("plate",), "plastic": ("plastic_ball", "aluminium")}
STEEL = {"radius": 0.01, "density": 7850.0, "lame_lambda": 121e9, "lame_mu": 80.8e9}
E_STEEL = 80.8e9 * (3 * 121e9 + 2 * 80.8e9) / (121e9 + 80.8e9)
NU_STEEL = 121e9 / (2 * (121e9 + 80.8e9))


def run_part(name: str, ranks: int, force: bool = False) -> float:
    scene, extra = PARTS[name]
    env = {k: v for k, v in os.environ.items() if not k.startswith("PMIX_")}
    cmd = [sys.executable, "run.py", "sweep", str(scene), *extra, "--out", str(OUT / name), "--quiet"]
    cmd += ["--force"] if force else []
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), *cmd]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        print(f"{name}: exit {proc.returncode}\n{proc.stderr[-2000:]}", file=sys.stderr)
    return time.perf_counter() - t0


def read(name: str) -> list[dict]:
    """The finished cases of a part's sweep.csv, numbers as floats."""
    return [r for r in read_numbers(OUT / name / "sweep.csv") if r.get("status") == "done"]


def pct(x, ref) -> str:
    return "n/a" if x in (None, "") or not ref else f"{(x / ref - 1) * 100:+.2f} %"


def summary(name: str, case: str) -> dict:
    return json.loads((OUT / name / case / "summary.json").read_text())


def report() -> str:
    hz = HertzImpact(0.01, 7850.0, E_STEEL, NU_STEEL, 2.0, floor_youngs_modulus=E_STEEL,
                     floor_poisson_ratio=NU_STEEL)
    lines = ["# The deformable floor study", "", "`scripts/in-env python3 benchmarks/floor_study.py`", "",
             f"Hertz with the combined modulus (the ball on a half-space of the same steel, 2 m/s): contact time "
             f"{hz.contact_time * 1e6:.2f} us, peak force {hz.max_contact_force / 1e3:.3f} kN, contact radius "
             f"{hz.max_contact_radius * 1e3:.4f} mm.", ""]
    rows = read("rigid") + read("stiff")
    if len(rows) == 2:
        rig, st = rows
        lines += ["## A floor 1000 times stiffer than the ball", "", "| quantity | rigid plane | stiff floor | "
                  "difference |", "| --- | --- | --- | --- |"]
        for k in ("contact_time", "max_contact_force", "max_contact_radius", "restitution"):
            lines.append(f"| {k} | {rig[k]:.6g} | {st[k]:.6g} | {pct(st[k], rig[k])} |")
        lines.append("")
    rows = read("block")
    if rows:
        lines += ["## The 3 cm steel block under mesh refinement, beside Hertz (combined modulus)", "",
                  "| mesh (um) | contact time | peak force | contact radius | restitution | floor energy left / E0 "
                  "| dofs (ball + floor) | wall (s) |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in sorted(rows, key=lambda r: -r["mesh.size_contact"]):
            lines.append(f"| {r['mesh.size_contact'] * 1e6:.0f} | {r['contact_time'] * 1e6:.2f} us "
                         f"({pct(r['contact_time'], hz.contact_time)}) | {r['max_contact_force'] / 1e3:.3f} kN "
                         f"({pct(r['max_contact_force'], hz.max_contact_force)}) | {r['max_contact_radius'] * 1e3:.4f}"
                         f" mm ({pct(r['max_contact_radius'], hz.max_contact_radius)}) | {r['restitution']:.5f} | "
                         f"{r['floor_energy_final'] / r['energy_initial']:.2e} | {r['ndofs']:.0f} | "
                         f"{r['wall_time']:.1f} |")
        lines.append("")
    rows = read("size")
    if rows:
        lines += ["## Block thickness (radius 5 cm), 40 um", "", "| thickness (cm) | contact time | peak force | "
                  "restitution | floor energy left / E0 |", "| --- | --- | --- | --- | --- |"]
        for r in sorted(rows, key=lambda r: r["floor.thickness"]):
            lines.append(f"| {r['floor.thickness'] * 100:g} | {r['contact_time'] * 1e6:.2f} us "
                         f"({pct(r['contact_time'], hz.contact_time)}) | {r['max_contact_force'] / 1e3:.3f} kN "
                         f"({pct(r['max_contact_force'], hz.max_contact_force)}) | {r['restitution']:.5f} | "
                         f"{r['floor_energy_final'] / r['energy_initial']:.2e} |")
        lines.append("")
    rows = read("halfspace")
    if rows:
        hunter = HunterImpact(0.01, 7850.0, E_STEEL, NU_STEEL, 2.0, E_STEEL, NU_STEEL, 7850.0)
        lines += ["## The half-space: absorbing bottom and outer faces, 10 cm deep, beside Hunter (1957)", "",
                  f"Hunter: radiated energy {hunter.energy_fraction:.3e} of the impact energy, restitution "
                  f"{hunter.restitution:.5f}.", "",
                  "| support | block radius (cm) | restitution | 1 - e^2 | energy absorbed / E0 | floor energy left / "
                  "E0 | ball vibration / E0 |", "| --- | --- | --- | --- | --- | --- | --- |"]
        for r in sorted(rows, key=lambda r: (r["floor.support"], r["floor.radius"])):
            e0 = r["energy_initial"]
            vib = (r["energy_final"] - 0.5 * r["mass"] * r["rebound_speed"] ** 2) / e0
            absorbed = r.get("floor_energy_absorbed")
            absorbed = absorbed / e0 if isinstance(absorbed, float) else 0.0
            lines.append(f"| {r['floor.support']} | {r['floor.radius'] * 100:g} | {r['restitution']:.5f} | "
                         f"{1 - r['restitution'] ** 2:.3e} | "
                         f"{absorbed:.3e} | {r['floor_energy_final'] / e0:.3e} | {vib:.3e} |")
        lines.append("")
    rows = read("plate")
    if rows:
        lines += ["## Steel plates (free, radius 10 cm, P2 at 80 um), beside Zener (1941)", "",
                  "| thickness (mm) | e (FE) | e (Zener) | contact time FE | contact time Zener | Zener's lambda | "
                  "h / (c_S t_c) | a_max / h | plate radius flexural waves reach (m) |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in sorted(rows, key=lambda r: -r["floor.thickness"]):
            z = ZenerImpact.thesis_ball_on_plate(r["floor.thickness"])
            v = z.validity()
            e_fe = r.get("restitution")
            e_fe = f"{e_fe:.4f}" if isinstance(e_fe, float) else "n/a"
            t_fe = r.get("contact_time")
            t_fe = f"{t_fe * 1e6:.1f} us" if isinstance(t_fe, float) else "n/a"
            lines.append(f"| {r['floor.thickness'] * 1e3:g} | {e_fe} | {z.restitution:.4f} | {t_fe} | "
                         f"{z.contact_time * 1e6:.1f} us | {z.inelasticity:.3g} | {v['thickness_transit']:.3g} | "
                         f"{v['contact_radius']:.3g} | {v['flexural_reach']:.3g} |")
        lines.append("")
    for part, label in (("plastic_ball", "A j2 ball (Y = 2 GPa) on the steel block"),
                        ("aluminium", "An elastic ball denting an aluminium-like j2 floor (Y = 300 MPa)")):
        rows = read(part)
        if rows:
            r = rows[0]
            s = summary(part, r["case"])
            lines += [f"## {label}", "", f"restitution {r['restitution']:.4f}, contact time "
                      f"{r['contact_time'] * 1e6:.2f} us, peak force {r['max_contact_force'] / 1e3:.3f} kN; "
                      + (f"ball dent {s['permanent_dent'] * 1e6:.2f} um, ball plastic work "
                         f"{s['plastic_dissipation']:.4g} J; " if s.get("permanent_dent") is not None
                         and s.get("model") == "j2" else "")
                      + (f"floor dent {s['floor_permanent_dent'] * 1e6:.2f} um, floor plastic work "
                         f"{s['floor_plastic_dissipation']:.4g} J; " if s.get("floor_permanent_dent") is not None
                         else "")
                      + f"energy rise {s['energy_max_rel_increase']:.1e}, floor energy left "
                      f"{s['floor_energy_final'] / s['energy_initial']:.2e} of E0.", ""]
    two = equal_spheres_head_on(0.01, 7850.0, E_STEEL, NU_STEEL, 2.0)
    one = HertzImpact(0.01, 7850.0, E_STEEL, NU_STEEL, 2.0)
    lines += ["## Two equal balls head-on", "", "By symmetry the mid-plane between two equal balls meeting at 2 m/s "
              "each stays flat and carries no shear: it is a rigid frictionless plane, and each ball is a ball on "
              f"the rigid floor. Hertz: two balls (R/2, m/2, E*/2, 4 m/s): {two.contact_time * 1e6:.3f} us, "
              f"{two.max_contact_force / 1e3:.4f} kN; one ball on the rigid plane: {one.contact_time * 1e6:.3f} us, "
              f"{one.max_contact_force / 1e3:.4f} kN.", ""]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", nargs="*", choices=sorted(GROUPS), help="parts to run (default: all)")
    p.add_argument("--ranks", type=int, default=2)
    p.add_argument("--report", action="store_true")
    p.add_argument("--force", action="store_true", help="run every case again (the sweeps' --force)")
    args = p.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    if not args.report:
        for group in args.only or list(GROUPS):
            for part in GROUPS[group]:
                print(f"{part}: {run_part(part, args.ranks, args.force):.0f} s", flush=True)
    text = report()
    (OUT / "study.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
