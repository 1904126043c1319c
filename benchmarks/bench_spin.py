#!/usr/bin/env python3
"""Chung and Ooi 2011 (Granular Matter 13:643), test 6, spin only (issue 18): the rebound of the aluminium alloy
sphere of scenes/friction/chung-ooi-spin.toml (R 0.1 m, V_n 0.2 m/s, mu 0.4) against the rigid-body limits, from
a sweep over the spin w0 about +y (docs/friction.md, "Chung and Ooi test 6: spin only"):

    scripts/in-env python3 run.py sweep scenes/friction/chung-ooi-spin.toml \\
        --vary 'ball.spin=[0,0.5,0],[0,2,0],[0,4,0],[0,5,0],[0,6,0],[0,8,0],[0,12,0],[0,21,0]' --out runs/chung-ooi-6
    scripts/in-env python3 benchmarks/bench_spin.py runs/chung-ooi-6

The rigid-body rebound is analysis/report/friction.py's `rigid_body_rebound` (the run's own e = summary
restitution and k = summary inertia_ratio). With V_t = 0 the contact point moves at v_c = -R w0, the friction
pushes the ball along +x and P = mu (1 + e) V_n:

    gross sliding (x > 1 + 1/k):  v_x' = P,  w' = w0 - P / (k R),  v_c' = -R w0 + (1 + 1/k) P;
    rolling off (x <= 1 + 1/k):   v_x' = k R w0 / (1 + k),  w' = v_x' / R,  v_c' = 0,

with x = R w0 / (mu (1 + e) V_n) (`normalised_spin`; the boundary x = 1 + 1/k is `rolling_limit`). The
contact point's restitution e_c = v_c' / v_c is 1 - (1 + 1/k) / x in gross sliding and 0 in rolling.

The initial state spins the ball about the origin (the sphere's centre), not about the mesh's lumped centre of
mass c (c_z = -1.3e-5 m at 0.5 mm, the graded mesh puts more lumped mass near the pole): the centre of mass
starts with v_x0 = w0 c_z. The table gives it (v_x0 = v_x' - J_t / m, J_t the summary's tangential impulse) and
the impulse per mass J_t / m against P, which is what the impulse relation is about.

Output: the table on stdout and benchmarks/out/bench_spin/{report.md,results.json}.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from impact_fenicsx.analysis.report.friction import MAW_NU, maw_psi2, rigid_body_rebound  # noqa: E402
from impact_fenicsx.analysis.report.run_data import RunData  # noqa: E402

OUT = REPO / "benchmarks" / "out" / "bench_spin"


def normalised_spin(R: float, w0: float, mu: float, e: float, V_n: float) -> float:
    """x = R w0 / (mu (1 + e) V_n): the contact point's initial speed over the tangential velocity change that
    gross sliding gives the centre of mass."""
    return R * w0 / (mu * (1.0 + e) * V_n)


def rolling_limit(k: float) -> float:
    """The x above which a rigid ball slides through the whole contact: mu (1 + e) V_n (1 + 1/k) < R w0."""
    return 1.0 + 1.0 / k


def maw_reference(psi1: float) -> float | None:
    """Maw, Barber and Fawcett's psi2 for nu = 0.3 (analysis/report/friction.py's table, mirrored: here psi1 < 0,
    the contact point moving along -x), an indication only for this nu = 0.33 sphere (chi 1.396 against 1.441)."""
    ref = maw_psi2(-psi1, MAW_NU)
    return None if ref is None else -ref


def case_row(folder: Path) -> dict:
    """The simulated rebound of one run folder beside the rigid-body limits (SI units)."""
    run = RunData(folder)
    s = run.summary
    ref = rigid_body_rebound(run)
    R, V_n, mu = run.radius, run.speed, float(run.scene["contact"]["friction"])
    w0 = float(run.scene["ball"]["spin"][1])
    e, k, m = s["restitution"], s["inertia_ratio"], s["mass"]
    v_x, w = s["velocity_final"][0], s["angular_velocity_final"][1]
    P = mu * (1.0 + e) * V_n
    impulse_v = s["tangential_impulse"] / m  # J_t / m: the centre of mass's velocity change
    theta = 0.5 * abs(w0 + w) * s["final_time"]  # the mean spin over the run
    return {
        "case": folder.name, "w0": w0, "x": normalised_spin(R, w0, mu, e, V_n), "x_roll": rolling_limit(k),
        "regime": ref["regime"], "e": e, "k": k,
        "v_x": v_x, "v_x_rigid": ref["velocity_x"], "v_x0": v_x - impulse_v,
        "impulse_v": impulse_v, "impulse_rel": impulse_v / ref["velocity_x"] - 1.0,
        "w": w, "w_rigid": ref["angular_velocity_y"],
        "spin_change_rel": (w - w0) / (ref["angular_velocity_y"] - w0) - 1.0,
        "e_c": (v_x - R * w) / (-R * w0), "e_c_rigid": (ref["velocity_x"] - R * ref["angular_velocity_y"]) / (-R * w0),
        "psi1": s["psi1"], "psi2": s["psi2"], "psi2_rigid": ref["psi2"],
        "psi2_maw_nu03": maw_reference(s["psi1"]),
        "friction_dissipation": s["friction_dissipation"], "friction_dissipation_rigid": ref["friction_dissipation"],
        "rotation_shape": 0.5 * R * theta**2 / s["max_indentation"],  # small-strain R theta^2 / 2 over delta
        "uzawa_steps": s.get("friction_uzawa_steps"), "nsteps": s["nsteps"], "dofs": s["dofs"],
        "energy_max_rel_increase": s["energy_max_rel_increase"], "wall": s["wall_time"], "ranks": s["ranks"],
    }


HEAD = ("| w0 (rad/s) | x | rigid regime | e | v_x' (m/s) | rigid | J_t/m over rigid - 1 | v_x0 = w0 c_z (m/s) "
        "| w' (rad/s) | rigid | spin change rel | e_c = v_c'/v_c | rigid | psi1 | psi2 | rigid | Maw nu 0.3 "
        "| friction loss (J) | rigid "
        "| R theta^2/(2 delta) | Tresca steps | wall (s) |")


def _opt(v: float | None) -> str:
    return "" if v is None else f"{v:.3f}"


def md_row(r: dict) -> str:
    return (f"| {r['w0']:g} | {r['x']:.3f} | {r['regime']} | {r['e']:.5f} | {r['v_x']:.6f} | {r['v_x_rigid']:.6f} "
            f"| {r['impulse_rel']:+.2e} | {r['v_x0']:+.2e} | {r['w']:.5f} | {r['w_rigid']:.5f} "
            f"| {r['spin_change_rel']:+.2e} | {r['e_c']:+.4f} | {r['e_c_rigid']:+.4f} | {r['psi1']:.3f} "
            f"| {r['psi2']:.3f} | {r['psi2_rigid']:.3f} | {_opt(r['psi2_maw_nu03'])} "
            f"| {r['friction_dissipation']:.4g} | {r['friction_dissipation_rigid']:.4g} "
            f"| {r['rotation_shape']:.3f} | {r['uzawa_steps']} | {r['wall']:.0f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sweep", type=Path, help="the sweep folder (its case folders hold summary.json)")
    args = ap.parse_args()
    rows = sorted((case_row(d) for d in args.sweep.iterdir() if (d / "summary.json").exists()),
                  key=lambda r: r["w0"])
    if not rows:
        raise SystemExit(f"{args.sweep}: no finished case folders")
    sep = "|" + "---|" * HEAD.count(" | ") + "---|"
    text = "\n".join([HEAD, sep, *map(md_row, rows)]) + "\n"
    text += f"\nrolling limit x = 1 + 1/k = {rows[0]['x_roll']:.4f} (k = {rows[0]['k']:.4f})\n"
    print(text)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "report.md").write_text(text)
    (OUT / "results.json").write_text(json.dumps(rows, indent=1))
    if any(not math.isfinite(r["v_x"]) for r in rows):
        raise SystemExit("a case has no finite rebound")


if __name__ == "__main__":
    main()
