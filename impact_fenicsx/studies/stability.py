"""The stability suite (issue 6): the dt ladder of each contact scheme, stiff and extreme cases, gravity. The
command line is benchmarks/stability.py:

    scripts/in-env python3 benchmarks/stability.py              # every case, about a minute on one core
    scripts/in-env python3 benchmarks/stability.py --quick      # the cases tests/test_stability.py runs
    scripts/in-env python3 benchmarks/stability.py --only ladder-thesis gravity_rest

Each case is a bundled scene of scenes/stability/ with a few overrides, run serially through
`cli.run_scene` into benchmarks/out/stability/<case>/, and checked:

* every case: no NaN/Inf in the summary and the history; the energy rise within the scheme's bound (the
  thesis and redistributed schemes are dissipative, contact work -lambda^{k+1}.g^k <= 0, so their bound is
  the round-off of the step solve, ENERGY_ROUND_OFF; redistributed_newmark may gain energy at release and is
  bounded by contact.energy_tolerance, beyond which the run must stop with InstabilityError); the
  penetration within PENETRATION_BOUND; every plan warning in summary.json;
* a case that is expected to fail (TAO with one iteration, Newmark at 100 h/c_L) must stop with the named
  error, write error.txt and no summary.json;
* the case's own checks (Hertz contact time, locking or strain warning, static Hertz limit, ...).

The table (scene, what is extreme, scheme, dt, steps, energy change, max penetration, worst LCP and KSP
residuals, verdict) is printed and written to benchmarks/out/stability.md and stability.csv; docs/stability.md
holds a copy with the discussion.
"""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mpi4py import MPI

from ..analysis.hertz import static_contact
from ..config.scene import load_scene
from ..run.runner import run_scene

REPO = Path(__file__).resolve().parents[2]

SCENES = REPO / "scenes" / "stability"
DEFAULT_OUT = REPO / "benchmarks" / "out"
SCHEMES = ("thesis", "redistributed", "redistributed_newmark")
LADDER = (0.25, 0.4, 1.0, 4.0, 20.0, 100.0)  # dt in units of h/c_L
# Energy identity of the dissipative schemes: E^{k+1} - E^k = -lambda^{k+1}.g^k - viscous <= 0 exactly; what
# is left is the step solve's round-off (CG rtol = 1e-10 of each step's increment; measured rises <= 5e-11).
ENERGY_ROUND_OFF = 1e-8
# The LCP is solved to contact.tol = 1e-10 of the largest free gap (<= 0.1 mm here): a penetration above a
# millionth of the contact element means the LCP answer was not a solution.
PENETRATION_BOUND = 1e-6  # times mesh.size_contact
HERTZ_TIME = 0.05  # issue 6: the contact time within 5 % of Hertz on a resolved mesh


# ---------------------------------------------------------------------------------------------- cases


@dataclass
class Outcome:
    """What one run produced: its summary (None when it stopped) or the error, and its history."""

    summary: dict | None
    error: str | None  # "ContactError: ..." when the run stopped
    history: dict[str, np.ndarray]
    folder: Path
    wall: float  # s
    scene: object  # the Scene that was run


Check = Callable[[Outcome], list[tuple[bool, str]]]


@dataclass(frozen=True)
class Case:
    """One row of the table: a suite scene, overrides, what it stresses and what must come out."""

    name: str
    scene: str  # stem of a file in scenes/stability
    overrides: tuple[str, ...] = ()
    extreme: str = ""
    expect: str = "ok"  # "ok", or the exception class the run must stop with
    expect_text: str = ""  # a fragment the error message must contain
    checks: tuple[Check, ...] = ()
    quick: bool = True  # part of the fast set tests/test_stability.py runs
    setup_error: bool = False  # expected to stop before the time loop (run_scene writes no error.txt then)
    tags: tuple[str, ...] = field(default=())

    def load(self):
        return load_scene(SCENES / f"{self.scene}.toml", list(self.overrides))


def _rel(value: float | None, ref: float | None) -> float:
    if value is None or not ref:
        return math.nan
    return value / ref - 1.0


def hertz_time(limit: float = HERTZ_TIME) -> Check:
    """The contact time within `limit` of Hertz (quasi-static theory, Johnson 11.4)."""

    def check(o: Outcome):
        err = _rel(o.summary["contact_time"], o.summary["hertz"]["contact_time"])
        return [(abs(err) <= limit, f"t_c {err * 100:+.1f} % vs Hertz (limit {limit * 100:g} %)")]

    return check


def hertz_time_off(limit: float) -> Check:
    """The contact time at least `limit` off Hertz: the defect the warning is about is really there."""

    def check(o: Outcome):
        err = _rel(o.summary["contact_time"], o.summary["hertz"]["contact_time"])
        return [(abs(err) >= limit, f"t_c {err * 100:+.1f} % vs Hertz (a defect >= {limit * 100:g} %)")]

    return check


def warns(fragment: str, label: str) -> Check:
    """summary.json has a warning containing `fragment`."""

    def check(o: Outcome):
        return [(any(fragment in w for w in o.summary["warnings"]), f"{label} warning")]

    return check


def no_warning(fragment: str, label: str) -> Check:
    def check(o: Outcome):
        return [(not any(fragment in w for w in o.summary["warnings"]), f"no {label} warning")]

    return check


def dissipates(o: Outcome):
    """Heavy viscosity: the energy falls, and the ledger E + dissipated - contact work = E0 still closes."""
    s = o.summary
    ledger = np.abs(o.history["ledger_residual"]).max()
    return [(s["energy_final"] < 0.9 * s["energy_initial"],
             f"E_final/E0 = {s['energy_final'] / s['energy_initial']:.3f}, COR {s['restitution']:.3f}"),
            (ledger < 1e-6, f"ledger residual {ledger:.1e}")]


def ledger_closes(tol: float = 1e-8) -> Check:
    """The energy ledger (with the plastic work, the floor, the relaunch work) closes at every history row to
    the Newton tolerance, and the plastic work is not negative."""

    def check(o: Outcome):
        ledger = np.abs(o.history["ledger_residual"]).max()
        plastic = o.summary.get("energy_plastic", 0.0)
        rows = [(ledger < tol, f"ledger residual {ledger:.1e}"), (plastic >= 0.0, f"plastic work {plastic:.3g} J")]
        floor = o.summary.get("floor_plastic_dissipation")
        if floor is not None:  # a j2 floor's
            rows.append((floor >= 0.0, f"floor plastic work {floor:.3g} J"))
        return rows

    return check


def restitution_between(lo: float, hi: float) -> Check:
    def check(o: Outcome):
        e = o.summary["restitution"]
        return [(e is not None and lo < e < hi, f"COR {e:.4f}" if e is not None else "no rebound")]

    return check


def relative_restitution_between(lo: float, hi: float) -> Check:
    """Newton's restitution of the relative speeds (a floor that moves: summary restitution_relative)."""

    def check(o: Outcome):
        e = o.summary.get("restitution_relative")
        return [(e is not None and lo < e <= hi, f"relative COR {e:.5f}" if e is not None else "no rebound")]

    return check


def shakes_down(o: Outcome):
    """Ten impacts on the same spot: the dent grows by less each time, the rebound does not get worse. The
    dent is read to within its vibration spread (`permanent_dent_vibration`, 0.1 um on 160 um): the late
    increments (0.01-0.02 um) are below it, so an increment may exceed the one before by that much."""
    imp = o.summary["impacts"]
    dents = [i["permanent_dent"] for i in imp]
    steps = np.diff(dents)
    spread = o.summary["permanent_dent_vibration"]
    e = [i["restitution"] for i in imp]
    return [(len(imp) == 10, f"{len(imp)} impacts"),
            (bool(np.all(steps[1:] <= steps[:-1] + spread)), f"dent {dents[0] * 1e6:.2f} -> "
             f"{dents[-1] * 1e6:.2f} um (increments {steps[0] * 1e6:.2f} -> {steps[-1] * 1e6:.3f} um)"),
            (e[-1] >= e[0], f"COR {e[0]:.4f} -> {e[-1]:.4f}")]


def rebounds(o: Outcome):
    """Gravity drop: rebound speed against the impact speed (elastic, only the waves keep energy)."""
    s = o.summary
    return [(s["restitution"] is not None and s["restitution"] > 0.99, f"COR {s['restitution']:.4f}")]


def static_hertz(o: Outcome):
    """Resting ball: over the last quarter of the run F = m g, the indentation is Hertz's delta and does not
    drift, nothing sinks through the floor."""
    s, h = o.summary, o.history
    scene = load_scene(SCENES / "gravity_rest.toml")
    b = scene.ball
    weight = s["mass"] * scene.gravity  # the discrete ball's weight
    a, delta, _ = static_contact(weight, b.radius, b.youngs_modulus / (1 - b.poisson_ratio**2))
    last = h["time"] >= 0.75 * h["time"][-1]
    force = h["contact_force"][last]
    indent = h["indentation"][last]
    f_err = np.abs(force / weight - 1.0).max()
    d_err = indent[-1] / delta - 1.0
    drift = abs(indent[-1] - indent[0]) / delta
    radius = h["contact_radius"][last][-1]
    return [(f_err < 1e-3, f"F/mg - 1 <= {f_err:.1e}"),
            (abs(d_err) < 0.05, f"delta {d_err * 100:+.1f} % vs Hertz {delta:.3e} m"),
            (drift < 1e-3, f"drift {drift:.0e} delta"),
            (abs(radius / a - 1.0) < 0.25, f"a {(radius / a - 1) * 100:+.0f} % vs Hertz {a:.2e} m (nodes)"),
            (h["min_gap"].min() > -PENETRATION_BOUND * scene.mesh.size_contact, "no sinking")]


def lcp_exact(o: Outcome):
    """Hard LCP: Mc really is ill-conditioned (set up once more to look at it), and it was solved exactly."""
    from impact_fenicsx.run.simulation import ImpactSimulation

    sim = ImpactSimulation(o.scene, MPI.COMM_WORLD)
    try:
        cond, cond_scaled = np.linalg.cond(sim.A), np.linalg.cond(sim.solver.lcp.As)
    finally:
        sim.destroy()
    s = o.summary
    return [(cond > 1e3, f"cond(Mc) {cond:.1e} ({cond_scaled:.1e} Jacobi-scaled)"),
            (s["worst_lcp_residual"] < PENETRATION_BOUND * o.scene.mesh.size_contact,
             f"{s['ncandidates']} candidates, {s['lcp_iterations']} LCP its in {s['lcp_solves']} solves")]


def _ladder() -> list[Case]:
    cases = []
    for scheme in SCHEMES:
        for cfl in LADDER:
            expect = "ok"
            checks: tuple[Check, ...] = (hertz_time(),)
            text = ""
            if scheme == "redistributed_newmark" and cfl >= 100:
                expect, text, checks = "InstabilityError", "energy grew", ()
            overrides = (f"contact.scheme={scheme}", f"time.cfl={cfl}")
            cases.append(Case(f"ladder-{scheme}-{cfl:g}", "drop", overrides, f"dt = {cfl:g} h/c_L", expect, text,
                              checks, quick=cfl >= 1.0, tags=("ladder", f"ladder-{scheme}")))
    return cases


ELASTIC_FLOOR = ("floor.model=elastic",)
CASES: list[Case] = [
    *_ladder(),
    Case("drop_40um", "drop_40um", (), "thesis scheme, 40 um, 4 h/c_L", checks=(hertz_time(),), quick=False),
    Case("tungsten_carbide", "tungsten_carbide", (), "stiff, E = 600 GPa", checks=(hertz_time(),)),
    Case("tungsten_carbide-thesis", "tungsten_carbide", ("contact.scheme=thesis",), "stiff, E = 600 GPa",
         checks=(hertz_time(),), quick=False),
    Case("rigid_like", "rigid_like", (), "rigid-like, E = 5000 GPa",
         checks=(hertz_time(), warns("under-resolved", "under-resolved"))),
    Case("rubber_nu049", "rubber_nu049", (), "soft, nu = 0.49, P1",
         checks=(warns("lock", "locking"),), quick=False),
    Case("rubber_nu049_p2", "rubber_nu049_p2", (), "soft, nu = 0.49, P2 (fix)",
         checks=(hertz_time(), no_warning("lock", "locking")), quick=False),
    Case("rubber_nu0499", "rubber_nu0499", (), "soft, nu = 0.499, P1",
         checks=(warns("lock", "locking"), hertz_time_off(0.10))),
    Case("rubber_nu0499_p2", "rubber_nu0499_p2", (), "soft, nu = 0.499, P2 (fix)",
         checks=(hertz_time(), no_warning("lock", "locking"))),
    Case("rubber_nu0499-p2-redistributed", "rubber_nu0499", ("mesh.degree=2",),
         "soft, nu = 0.499, P2 with the redistributed (HRZ-lumped) mass", checks=(hertz_time(), no_warning("lock",
                                                                                                   "locking"))),
    Case("fast_50", "fast_50", (), "fast, 50 m/s", checks=(warns("peak strain", "strain"),), quick=False),
    Case("fast_200", "fast_200", (), "fast, 200 m/s", checks=(warns("peak strain", "strain"),)),
    Case("slow", "slow", (), "slow, 1 mm/s (10 um, 100 h/c_L)",
         checks=(hertz_time(), no_warning("under-resolved", "under-resolved"))),
    Case("slow-160um", "slow", ("mesh.size_contact=160e-6", "time.cfl=20"), "slow, 1 mm/s on 160 um",
         checks=(warns("under-resolved", "under-resolved"), hertz_time_off(0.2)), quick=False),
    Case("ball_1mm", "ball_1mm", (), "small ball, R = 1 mm", checks=(hertz_time(),)),
    Case("ball_10cm", "ball_10cm", (), "large ball, R = 10 cm", checks=(hertz_time(),), quick=False),
    Case("mesh_tiny", "mesh_tiny", (), "tiny mesh, 20 um", checks=(hertz_time(),), quick=False),
    Case("mesh_coarse", "mesh_coarse", (), "coarse mesh, 1 mm",
         checks=(hertz_time(0.10), warns("under-resolved", "under-resolved"))),
    Case("viscosity_none", "drop", (), "no viscosity (default dt)", checks=(hertz_time(),)),
    Case("viscosity_heavy", "viscosity_heavy", (), "heavy viscosity, 100x thesis", checks=(dissipates,)),
    Case("lcp_hard", "lcp_hard", (), "116 candidates, cond(Mc) ~ 3e3", checks=(lcp_exact,)),
    Case("lcp_hard-pgs", "lcp_hard", ("contact.solver=pgs",), "same, projected Gauss-Seidel",
         checks=(lcp_exact,), quick=False),
    Case("lcp_hard-active_set", "lcp_hard", ("contact.solver=active_set",), "same, active-set solver",
         checks=(lcp_exact,), quick=False),
    Case("lcp_max_it", "lcp_max_it", (), "TAO max_it = 1", "ContactError", "DIVERGED_MAXITS"),
    Case("lcp_max_it-pgs", "lcp_max_it", ("contact.solver=pgs",), "PGS max_it = 1", "ContactError",
         "did not converge in 1 sweeps"),
    Case("lcp_max_it-active_set", "lcp_max_it", ("contact.solver=active_set",), "active set max_it = 1",
         "ContactError", "did not converge", quick=False),
    Case("gravity_drop", "gravity_drop", (), "dropped from 0.2 m, gravity",
         checks=(hertz_time(), rebounds)),
    Case("gravity_drop-thesis", "gravity_drop", ("contact.scheme=thesis",), "dropped from 0.2 m, gravity",
         checks=(hertz_time(), rebounds), quick=False),
    Case("gravity_rest", "gravity_rest", (), "resting under gravity, 20 periods", checks=(static_hertz,)),
    # plasticity (issue 11): the j2 ball at its extremes
    Case("plastic", "plastic", (), "j2 ball, 2 m/s (ten times its yield speed)",
         checks=(ledger_closes(), restitution_between(0.6, 0.95))),
    Case("plastic-10ms", "plastic", ("ball.speed=10",), "j2 ball, 10 m/s, perfectly plastic",
         checks=(ledger_closes(), restitution_between(0.4, 0.9), warns("plastic strain", "large-strain")),
         quick=False),
    Case("plastic-lead", "lead", (), "lead-like ball, Y = 10 MPa, 2 m/s",
         checks=(ledger_closes(), warns("plastic strain", "large-strain")), quick=False),
    Case("plastic-hardening-E100", "plastic", ("ball.hardening_modulus=2.1e9",), "hardening H = E/100",
         checks=(ledger_closes(), restitution_between(0.6, 0.97)), quick=False),
    Case("plastic-hardening-E10", "plastic", ("ball.hardening_modulus=21e9",), "hardening H = E/10",
         checks=(ledger_closes(), restitution_between(0.7, 0.99)), quick=False),
    Case("plastic-perzyna-1e2", "plastic", ("ball.viscoplastic_viscosity=1e2",), "Perzyna mu = 1e2 Pa s",
         checks=(ledger_closes(), restitution_between(0.6, 0.95)), quick=False),
    Case("plastic-perzyna-1e7", "plastic", ("ball.viscoplastic_viscosity=1e7",), "Perzyna mu = 1e7 Pa s",
         checks=(ledger_closes(), restitution_between(0.9, 1.0))),
    Case("plastic-dt100", "plastic", ("time.cfl=100",), "j2 ball at 100 h/c_L (17 steps a contact)",
         checks=(ledger_closes(), restitution_between(0.5, 0.95)), quick=False),
    Case("plastic-ten-impacts", "plastic", ("ball.impacts=10",), "ten impacts on the same spot",
         checks=(ledger_closes(), shakes_down), quick=False),
    Case("plastic-newton-max_it", "plastic", ("newton.max_it=1",), "Newton max_it = 1", "SolverError",
         "did not converge"),
    # deformable floors (issue 13) at their extremes
    Case("floor-stiff", "drop", (*ELASTIC_FLOOR, "floor.youngs_modulus=210e12", "floor.poisson_ratio=0.3"),
         "floor 1000 times stiffer than the ball", checks=(hertz_time(), ledger_closes())),
    Case("floor-soft", "drop", (*ELASTIC_FLOOR, "floor.youngs_modulus=1e9", "floor.poisson_ratio=0.45",
                                "floor.density=1200"), "soft floor, E = 1 GPa, nu = 0.45 (polymer-like)",
         checks=(ledger_closes(),), quick=False),
    Case("floor-free-light", "drop", (*ELASTIC_FLOOR, "floor.support=free", "floor.thickness=0.01",
                                      "floor.radius=0.01"), "free block lighter than the ball",
         checks=(hertz_time(), ledger_closes(), relative_restitution_between(0.999, 1.0))),
    Case("floor-two-balls", "drop", (*ELASTIC_FLOOR, "floor.shape=sphere", "floor.support=free",
                                     "floor.radius=0.01", "ball.speed=4"), "two equal balls head-on, 4 m/s",
         checks=(hertz_time(), ledger_closes(), relative_restitution_between(0.999, 1.0))),
    Case("floor-absorbing", "drop", (*ELASTIC_FLOOR, "floor.support=absorbing", "floor.thickness=0.05",
                                     "floor.radius=0.05"), "absorbing 5 cm block (half-space)",
         checks=(hertz_time(), ledger_closes()), quick=False),
    Case("floor-j2-soft", "drop", ("floor.model=j2", "floor.youngs_modulus=70e9", "floor.poisson_ratio=0.33",
                                   "floor.density=2700", "floor.yield_strength=300e6"),
         "aluminium-like j2 floor, Y = 300 MPa", checks=(ledger_closes(),), quick=False),
]


# ---------------------------------------------------------------------------------------------- running


def _read_history(path: Path) -> dict[str, np.ndarray]:
    if not path.exists():
        return {}
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if len(rows) < 2:
        return {name: np.zeros(0) for name in rows[0]} if rows else {}
    data = np.array(rows[1:], dtype=float)
    return {name: data[:, i] for i, name in enumerate(rows[0])}


def run_case(case: Case, root: Path, comm: MPI.Comm = MPI.COMM_WORLD) -> Outcome:
    """Run one case into root/<name> (emptied first, so no summary of an earlier run survives). Collective."""
    folder = root / case.name
    if comm.rank == 0:
        shutil.rmtree(folder, ignore_errors=True)
    comm.Barrier()
    t0 = time.perf_counter()
    summary, error, scene = None, None, None
    try:
        scene = case.load()  # a scene the validation refuses is a result too
        summary = run_scene(scene, folder, comm, force=True, quiet=True)
    except Exception as exc:  # noqa: BLE001 -- a stopped run is a result of the suite
        error = f"{type(exc).__name__}: {exc}"
    wall = time.perf_counter() - t0
    comm.Barrier()  # rank 0 has written summary.json and the history
    history = _read_history(folder / ("history.csv" if error is None else "history.partial.csv"))
    return Outcome(summary, error, history, folder, wall, scene)


def _finite(obj) -> bool:
    if isinstance(obj, dict):
        return all(_finite(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return all(_finite(v) for v in obj)
    if isinstance(obj, float):
        return math.isfinite(obj)
    return True


GENERIC_CHECKS = 4  # finite, energy, penetration, warnings: the checks every finished run gets


def judge(case: Case, o: Outcome) -> tuple[str, list[tuple[bool, str]]]:
    """The verdict ("pass", "detected" for an expected stop, "FAIL") and the checks behind it."""
    checks: list[tuple[bool, str]] = []
    if case.expect != "ok":
        stopped = o.error is not None and o.error.startswith(case.expect + ":")
        checks.append((stopped, f"stopped with {case.expect}" if stopped else f"expected {case.expect}, got "
                       + (o.error.split(':')[0] if o.error else "a finished run")))
        if stopped:
            checks.append((case.expect_text in o.error, f"message names '{case.expect_text}'"))
            checks.append((not (o.folder / "summary.json").exists(), "no summary.json"))
            if not case.setup_error:
                checks.append(((o.folder / "error.txt").exists(), "error.txt"))
        return ("detected" if all(ok for ok, _ in checks) else "FAIL"), checks
    if o.error is not None:
        return "FAIL", [(False, o.error)]
    s, scene = o.summary, o.scene
    finite = _finite(s) and all(np.isfinite(col).all() for col in o.history.values())
    checks.append((finite, "finite" if finite else "NaN/Inf"))
    bound = ENERGY_ROUND_OFF if s["scheme"] != "redistributed_newmark" else scene.contact.energy_tolerance
    checks.append((s["energy_max_rel_increase"] <= bound, f"energy rise <= {bound:g}"))
    pen_ok = s["max_penetration"] <= PENETRATION_BOUND * scene.mesh.size_contact
    checks.append((pen_ok, f"penetration <= {PENETRATION_BOUND:g} size_contact"))
    on_disk = json.loads((o.folder / "summary.json").read_text())
    checks.append((on_disk["warnings"] == s["warnings"], "warnings in summary.json"))
    assert len(checks) == GENERIC_CHECKS
    for check in case.checks:
        checks.extend(check(o))
    return ("pass" if all(ok for ok, _ in checks) else "FAIL"), checks


# ---------------------------------------------------------------------------------------------- table

COLUMNS = ("scene", "extreme", "scheme", "dt (s)", "dt/(h/c_L)", "steps", "energy change", "max energy rise",
           "max penetration (m)", "worst LCP residual (m)", "worst KSP residual", "verdict", "notes")


def row(case: Case, o: Outcome, verdict: str, checks: list[tuple[bool, str]]) -> dict[str, str]:
    scene = o.scene
    notes = "; ".join(text for ok, text in checks if not ok) if verdict == "FAIL" else ""
    if scene is None:  # refused by the scene validation, before any work
        base = {"scene": case.name, "extreme": case.extreme, "scheme": "", "dt (s)": "", "dt/(h/c_L)": "",
                "verdict": verdict}
    else:
        cfl = scene.time_step * scene.wave_speed / scene.mesh.size_contact
        base = {"scene": case.name, "extreme": case.extreme, "scheme": scene.contact.scheme,
                "dt (s)": f"{scene.time_step:.2e}", "dt/(h/c_L)": f"{cfl:.3g}", "verdict": verdict}
    if o.summary is None:
        reason = (o.error or "").split(":", 1)
        step = re.search(r"step (\d+)", o.error or "")
        times = o.history.get("time")
        t_last = times[-1] if times is not None and times.size else None
        base.update({"steps": f"stopped at {step.group(1)}" if step else
                     (f"stopped (last step t = {t_last:.2e} s)" if t_last is not None else "stopped"),
                     "energy change": "", "max energy rise": _energy_rise_from_error(o.error),
                     "max penetration (m)": "", "worst LCP residual (m)": "", "worst KSP residual": "",
                     "notes": notes or f"{reason[0]}: {_short(reason[1])}"})
        return base
    s = o.summary
    e0 = s["energy_initial"]
    ksp = "direct" if s["ksp"].startswith("preonly") else f"{s['worst_ksp_residual']:.1e}"
    info = []
    h = s["hertz"]
    if h and s["contact_time"] is not None:
        info.append(f"t_c {_rel(s['contact_time'], h['contact_time']) * 100:+.1f} %, F_max "
                    f"{_rel(s['max_contact_force'], h['max_contact_force']) * 100:+.1f} % vs Hertz")
    info += [text for ok, text in checks[GENERIC_CHECKS:] if not text.startswith("t_c ")]
    if s["warnings"] and not any("warning" in text for text in info):
        info.append("warns: " + " / ".join(_short(w, 60) for w in s["warnings"]))
    strain = next((w.split()[3] for w in s["warnings"] if w.startswith("peak strain about")), None)
    if strain:
        info.append(f"peak strain {strain}")
    base.update({"steps": str(s["nsteps"]),
                 "energy change": f"{(s['energy_final'] - e0) / e0:+.2e}" if e0 > 0 else
                 f"{s['energy_final']:+.2e} J (E0 = 0)",
                 "max energy rise": f"{s['energy_max_rel_increase']:.1e}",
                 "max penetration (m)": f"{s['max_penetration']:.1e}",
                 "worst LCP residual (m)": f"{s['worst_lcp_residual']:.1e}",
                 "worst KSP residual": ksp,
                 "notes": notes or "; ".join(info)})
    return base


def _energy_rise_from_error(error: str | None) -> str:
    m = re.search(r"energy grew by ([0-9.e+-]+)", error or "")
    return m.group(1) if m else ""


def _short(text: str, n: int = 110) -> str:
    text = " ".join(text.split())
    return text if len(text) <= n else text[: n - 3] + "..."


def markdown(rows: Sequence[dict[str, str]]) -> str:
    def cell(v: str) -> str:
        return v.replace("|", "\\|")

    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(cell(r[c]) for c in COLUMNS) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def select(names: Sequence[str] | None, quick: bool) -> list[Case]:
    """Cases by name or tag (all when `names` is empty), the quick ones only with `quick`."""
    out = [c for c in CASES if not names or c.name in names or any(t in names for t in c.tags)]
    if names and not out:
        raise SystemExit(f"no case named {', '.join(names)}; cases: {', '.join(c.name for c in CASES)}")
    return [c for c in out if c.quick or not quick]
