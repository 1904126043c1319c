"""report.md and report.html of a run folder: the figures made, the tables, the notes."""

from __future__ import annotations

import html
import math
import logging
import time
from pathlib import Path

from ...files import atomic_write_text
from .figures import (
    fig_contours,
    fig_energy,
    fig_energy_partition,
    fig_force,
    fig_hysteresis,
    fig_max_shear,
    fig_perzyna,
    fig_plastic_zone,
    fig_pressure,
    fig_pressure_rt,
    fig_residual_stress,
)
from .friction import (
    FRICTION_HEADER,
    FRICTION_NOTE,
    fig_friction,
    fig_stick_radius,
    fig_stick_slip,
    friction_coefficient,
    friction_rows,
)
from .run_data import FIGURES, RunData
from .tables import (
    PERZYNA_HEADER,
    PLASTIC_HEADER,
    RECOVERY_HEADER,
    comparison_rows,
    perzyna_rows,
    plasticity_rows,
    recovery_rows,
)
from .view3d import fig_contact_patch, fig_stress_3d
from .wave_view import fig_wave

log = logging.getLogger(__name__)


def build(folder: Path) -> Path:
    """Make the figures and report.md / report.html of a run folder (serial). Returns report.md's path."""
    t0 = time.perf_counter()
    run = RunData(folder)
    made: dict[str, str] = {}
    notes: list[str] = []
    jobs = [("energy", fig_energy), ("energy_partition", fig_energy_partition), ("force", fig_force),
            ("hysteresis", fig_hysteresis)]
    if run.plastic is not None:
        jobs += [("plastic_zone", fig_plastic_zone), ("residual", fig_residual_stress)]
    elif run.is_plastic:
        notes.append("No plastic_snapshots.npz (only a j2 ball writes it): plastic-zone figures left out.")
    if run.is_3d:  # the axisymmetric stress figures have no 3D data: the patch and the 3D view instead
        jobs += [("patch", fig_contact_patch), ("stress_3d", fig_stress_3d)]
        notes.append("3D run: the contact pressure map (contact_patch.npz) and the von Mises stress of the "
                     "fields.xdmf frame nearest the peak force (constant in each P1 tetrahedron) replace the "
                     "axisymmetric stress figures.")
    elif run.stress is not None and run.snapshots is not None:
        jobs += [("wave", fig_wave), ("pressure", fig_pressure), ("pressure_rt", fig_pressure_rt),
                 ("max_shear", fig_max_shear), ("contours", fig_contours), ("perzyna", fig_perzyna)]
    else:
        notes.append("No stresses in this run (stress.enabled = false): stress figures left out.")
    if "tangential_force" in run.history:  # Coulomb friction (issue 18)
        jobs.append(("friction", fig_friction))
        if run.patch is not None and "stick" in run.patch:
            jobs.append(("stick_slip", fig_stick_slip))
        elif "stick_radius" in run.history:  # the axisymmetric run: its stick zone is a disk of radius c
            jobs.append(("stick_radius", fig_stick_radius))
        elif run.is_3d:
            notes.append("contact_patch.npz holds no per-node stick flags: the stick/slip map is left out (the "
                         "stick fraction of history.csv is drawn in fig_friction.png).")
    for key, fn in jobs:
        name, _ = FIGURES[key]
        try:
            tool = fn(run, run.folder / name)
            made[key] = name
            if key == "wave":
                notes.append(f"Stress wave figure drawn with {tool}.")
            if key == "stress_3d":
                notes.append(f"3D stress view drawn with {tool}.")
        except Exception as exc:  # noqa: BLE001 -- one failed figure must not lose the others
            log.warning("report: figure %s failed: %s: %s", name, type(exc).__name__, exc)
            notes.append(f"Figure {name} not made: {type(exc).__name__}: {exc}")
    rows = comparison_rows(run)
    tables = _extra_tables(run)
    md = _markdown(run, rows, made, notes, tables)
    atomic_write_text(run.folder / "report.md", md)
    atomic_write_text(run.folder / "report.html", _html(run, rows, made, notes, tables))
    log.info("report: %s (%d figures, %.1f s)", run.folder / "report.md", len(made), time.perf_counter() - t0)
    return run.folder / "report.md"


def _extra_tables(run: RunData) -> list[tuple[str, tuple[str, ...], list[tuple[str, ...]], list[str]]]:
    """(title, header, rows, paragraphs after it) of the tables beyond "Numbers": plasticity, Perzyna."""
    out = []
    frow = friction_rows(run)
    if frow:
        out.append(("Friction and oblique impact", FRICTION_HEADER, frow, [FRICTION_NOTE]))
    prow = plasticity_rows(run)
    if prow:
        out.append(("Plasticity: against Thornton 1997", PLASTIC_HEADER, prow, [
            "Thornton 1997 (J. Appl. Mech. 64:383): Hertz up to the limiting pressure p_y = 1.6 Y, then a "
            "straight line, unloading Hertzian with the enlarged radius (thornton.py); all its loss is plastic. "
            "Johnson (sec. 6.2): first yield of the Hertz field, von Mises on the axis. The run's first yield "
            "is the first history row with plastic work, its dent the approach left after separation "
            "(vibration averaged out, +- its spread). Finite element results for elastic-perfectly plastic "
            "spheres are known to lie above Thornton's restitution."]))
    perz, sentence = perzyna_rows(run)
    if perz:
        out.append(("Plastic work against the thesis's Perzyna estimate", PERZYNA_HEADER, perz, [sentence]))
    return out


def _header(run: RunData) -> tuple[str, list[str]]:
    s, sc = run.summary, run.scene
    mesh = sc.get("mesh", {})
    title = f"Impact report: {sc.get('name', run.folder.name)}"
    lines = [
        f"Scene: {sc.get('description', '')}",
        f"Mesh {mesh.get('size_contact', float('nan')) * 1e6:.0f} um at the contact (degree "
        f"{mesh.get('degree', 1)}), {s.get('ndofs')} dofs; scheme {s.get('scheme')}, "
        f"dt = {s.get('dt', 0):.4g} s "
        f"({s.get('dt_over_cfl', 0):.3g} h/c_L); {s.get('nsteps')} steps on {s.get('ranks')} rank(s), wall "
        f"{s.get('wall_time', 0):.1f} s.",
    ]
    if run.is_3d:
        sym = s.get("symmetry")
        lines.append(f"Model: kinematics 3d, {sym or 'whole'} ball ({s.get('kinematics_reason', '')}), "
                     f"{s.get('dofs')} dofs, {s.get('ncandidates')} contact candidates; solver {s.get('ksp')}.")
    ball = sc.get("ball", {})
    mu = friction_coefficient(run)
    angle, spin = float(ball.get("angle") or 0.0), ball.get("spin") or [0.0, 0.0, 0.0]
    if mu > 0 or angle != 0 or any(float(w) != 0 for w in spin):
        v_t = float(ball.get("speed", 0.0)) * math.sin(math.radians(angle))
        lines.append(f"Incidence: {angle:g} deg from the normal, V_n = {run.speed:.4g} m/s, V_t = {v_t:.4g} m/s, "
                     f"spin [{', '.join(f'{float(w):g}' for w in spin)}] rad/s; Coulomb friction mu = {mu:g}.")
    if run.model == "j2":
        lines.append(f"Ball: j2 (von Mises, small strains), Y = {run.yield_strength / 1e9:g} GPa, hardening "
                     f"{float(ball.get('hardening_modulus') or 0.0) / 1e9:g} GPa, Perzyna viscosity mu = "
                     f"{run.viscosity:g} Pa s.")
    if run.floor is not None:
        fl = run.floor
        shape = (f"sphere, radius {float(fl.get('radius', 0)) * 1e3:g} mm" if fl.get("shape") == "sphere" else
                 f"cylinder, {float(fl.get('thickness', 0)) * 1e3:g} mm thick, radius "
                 f"{float(fl.get('radius', 0)) * 1e3:g} mm")
        lines.append(f"Floor: {fl.get('model')} {shape}, support {fl.get('support')}, E = "
                     f"{run.floor_youngs / 1e9:.4g} GPa, nu = {run.floor_nu:.4g}; Hertz and Thornton with the "
                     f"combined modulus E* = {run.e_star / 1e9:.4g} GPa.")
    if run.stress is not None:
        lines.append(f"Stress recovery: {s.get('stress_recovery')}, {s.get('stress_samples')} samples; yield "
                     f"strength {run.yield_strength / 1e9:g} GPa, criterion von Mises (Tresca beside it).")
        spread = s.get("wave_speed_spread")
        if spread:
            lines.append("Wave front: spreading-corrected level d|sigma| at 0.3 of the far-field P amplitude "
                         f"of the mean Hertz loading rate, line fit over the snapshots; speed over levels "
                         f"0.1-1.0: {spread[0]:.0f}-{spread[1]:.0f} m/s.")
    return title, lines


def _markdown(run, rows, made, notes, tables=()) -> str:
    title, lines = _header(run)
    out = [f"# {title}", "", *[f"{ln}  " for ln in lines], "", "## Numbers", "",
           "| quantity | simulation | Hertz | thesis (Dill 2016) |", "| --- | --- | --- | --- |"]
    out += [f"| {q} | {a} | {b} | {c} |" for q, a, b, c in rows]
    out += ["", "Hertz: the quasi-static impact (Johnson 11.4); field values at its maximum compression "
            "unless stated. Thesis values as printed (sec. 4.2-4.3).", ""]
    for title, header, trows, paras in tables:
        out += [f"## {title}", "", "| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
        out += ["| " + " | ".join(r) + " |" for r in trows]
        out += ["", *[f"{p}\n" for p in paras]]
    rec = recovery_rows(run)
    if rec:
        out += ["## Stress recovery methods at the same instants", "",
                "| " + " | ".join(RECOVERY_HEADER) + " |", "|" + " --- |" * len(RECOVERY_HEADER)]
        out += ["| " + " | ".join(r) + " |" for r in rec]
        out += ["", f"The summary uses `{run.summary.get('stress_recovery')}`.", ""]
    if notes:
        out += ["## Notes", "", *[f"- {n}" for n in notes], ""]
    out += ["## Figures", ""]
    for key, name in made.items():
        out += [f"### {FIGURES[key][1]}", "", f"![{FIGURES[key][1]}]({name})", ""]
    return "\n".join(out)


def _html(run, rows, made, notes, tables=()) -> str:
    title, lines = _header(run)
    e = html.escape
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{e(title)}</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}"
             "td,th{border:1px solid #bbb;padding:3px 8px}img{max-width:100%}</style></head><body>",
             f"<h1>{e(title)}</h1>", *[f"<p>{e(ln)}</p>" for ln in lines], "<h2>Numbers</h2><table>",
             "<tr><th>quantity</th><th>simulation</th><th>Hertz</th><th>thesis (Dill 2016)</th></tr>"]
    parts += [f"<tr><td>{e(q)}</td><td>{e(a)}</td><td>{e(b)}</td><td>{e(c)}</td></tr>" for q, a, b, c in rows]
    parts.append("</table>")
    for title, header, trows, paras in tables:
        parts += [f"<h2>{e(title)}</h2><table>", "<tr>" + "".join(f"<th>{e(h)}</th>" for h in header) + "</tr>"]
        parts += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in trows]
        parts += ["</table>", *[f"<p>{e(p)}</p>" for p in paras]]
    rec = recovery_rows(run)
    if rec:
        parts += ["<h2>Stress recovery methods at the same instants</h2><table>",
                  "<tr>" + "".join(f"<th>{e(h)}</th>" for h in RECOVERY_HEADER) + "</tr>"]
        parts += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in rec]
        parts.append("</table>")
    if notes:
        parts += ["<h2>Notes</h2><ul>", *[f"<li>{e(n)}</li>" for n in notes], "</ul>"]
    parts.append("<h2>Figures</h2>")
    for key, name in made.items():
        parts += [f"<h3>{e(FIGURES[key][1])}</h3>", f"<img src='{e(name)}' alt='{e(FIGURES[key][1])}'>"]
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def build_report(out: Path) -> Path:
    """Build the report of the run folder `out` (rank 0's work: the caller runs it there). Returns its path."""
    return build(Path(out))
