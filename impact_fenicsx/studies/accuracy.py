"""Error against run time: mesh and time-step ladders per contact scheme and solver (issue 5). The command
line is benchmarks/study.py:

    scripts/in-env python3 benchmarks/study.py                       # the full study, about 5 minutes
    scripts/in-env python3 benchmarks/study.py --parts time --time-sizes 160e-6 --reuse
    scripts/in-env python3 benchmarks/study.py --quick               # 160 um only, about 15 s
    scripts/in-env python3 benchmarks/study.py --parts block --out runs/study_block   # the block alone
    scripts/in-env python3 benchmarks/study.py --parts plastic --out runs/study_plastic   # the j2 ball alone

The base is the thesis ball (scenes/thesis.toml) with the viscosity switched OFF: the thesis's Kelvin-Voigt
numerical viscosity is physics (it damps the ball, COR 0.988 instead of 0.9999), and its effect grows as the
mesh is refined (D scales like K), so with it the ladders would not converge to one elastic solution.

Three studies, kept separate because the errors have different orders (node-by-node contact makes the spatial
error O(h), the trapezoidal rule's temporal error is O(dt^2)):

* time: fixed mesh, dt = cfl * h / c_L halved down a ladder (far above the CFL step too); the reference of a
  ladder is the Richardson extrapolation dt -> 0 of its three smallest steps (observed order printed);
* space: fixed small cfl, mesh.size_contact halved; reference h -> 0 by Richardson of the three finest meshes;
* solvers: KSP (CG + Jacobi / GAMG / block Jacobi, LU, Cholesky) and LCP (TAO types, projected Gauss-Seidel)
  variants of one scheme on one mesh, compared with the same scheme's temporal reference;
* pareto: single runs of the best scheme at large steps on the finer meshes, judged by their total error;
* block: the same ball on a 3 cm block of the same steel (elastic, clamped: scenes/block.toml), a mesh ladder
  at fixed cfl against Hertz with the combined modulus of both bodies and against its own h -> 0 limit;
* plastic: the elastoplastic ball of scenes/plastic.toml (j2, Y = 2 GPa, perfectly plastic, 2 m/s, P1): a mesh
  ladder at the default step and a step ladder on 40 um; restitution, permanent dent, plastic work and peak
  plastic strain against each ladder's own limit (Richardson) and beside Thornton 1997 (a model, not a limit).

Every run's total error is also taken against the h -> 0 limit of the space ladder (space and time together),
the measure for choosing a mesh and a step. (CalculiX, run side by side on the same machine: benchmarks/calculix.py.)

Every run also gets its errors against Hertz (quasi-static theory: not the exact answer of the dynamic
problem, about 2 % off in contact time because of the waves in the ball). Output in --out (default
benchmarks/out/study): runs/<id>/ (summary.json, history.csv, row.json), study.csv, study.md (tables, orders,
chosen defaults), study.json and the log-log plots time_<h>um.png, total.png, block.png and plastic.png (error
against wall time).

Wall times include set-up (mesh read from the cache, assembly, Delassus columns) but not the Python start-up;
forms carry dt as a literal, so a new dt costs a JIT compilation (about 0.3 s) on first use: the study warms
the FFCx cache for each run first with a 3-step run of the same scheme and dt on the coarsest mesh
(--no-warmup to skip). Peak memory is the resident-set high-water mark of each run (reset before it through
/proc/self/clear_refs), the largest over ranks. Runs are serial unless the study itself runs under mpirun.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import re
import time
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

from mpi4py import MPI

from ..analysis.convergence import fitted_order, pairwise_orders, richardson
from ..config.scene import DEFAULT_STEPS_PER_CONTACT, load_scene

REPO = Path(__file__).resolve().parents[2]

log = logging.getLogger("impact_fenicsx.study")

BASE_SCENE = REPO / "scenes" / "thesis.toml"
NO_VISCOSITY = ("viscosity.lambda_v=0", "viscosity.mu_v=0")
# The floor of the "block" study: a 3 cm steel block of the ball's steel (material keys left out take the
# ball's), clamped at the bottom; what scenes/block.toml and the "block" target of bench_default.py run.
BLOCK_FLOOR = ("floor.model=elastic", "floor.thickness=0.03", "floor.radius=0.03", "floor.support=fixed")
FLOOR_STUDIES = ("block",)  # studies whose runs have a floor: their own run folders and references
# The "plastic" part: the j2 ball of scenes/plastic.toml, its own scene (viscosity 0 there by default), in two
# ladders, a mesh ladder at one step and a step ladder on one mesh. Its contact is solved inside the Newton loop
# of the step (semismooth Newton, solve/newton.py): there is no LCP solver to choose, PLASTIC_LCP is a label.
PLASTIC_SCENE = REPO / "scenes" / "plastic.toml"
PLASTIC_STUDIES = ("plastic_mesh", "plastic_step")
PLASTIC_SCHEME = "redistributed"  # the scene's (j2 refuses redistributed_newmark)
PLASTIC_LCP = "semismooth"
PLASTIC_DEFAULT_STEPS = DEFAULT_STEPS_PER_CONTACT[PLASTIC_SCHEME]  # the scheme's default: 214 per t_H
DEFAULT_OUT = REPO / "benchmarks" / "out" / "study"
TARGET = 0.005  # relative accuracy the defaults are chosen for (issue 5: 0.5 %)

# The linear solver of the step (the [solver] section) and the contact LCP solver ([contact]).
KSP = {
    "lu": ("solver.ksp_type=preonly", "solver.pc_type=lu"),
    "cholesky": ("solver.ksp_type=preonly", "solver.pc_type=cholesky"),
    "cg+jacobi": ("solver.ksp_type=cg", "solver.pc_type=jacobi"),
    "cg+gamg": ("solver.ksp_type=cg", "solver.pc_type=gamg"),
    "cg+bjacobi": ("solver.ksp_type=cg", "solver.pc_type=bjacobi"),
}
LCP = {
    **{t: ("contact.solver=tao", f"contact.tao_type={t}") for t in ("tron", "gpcg", "bnls", "blmvm", "bncg")},
    "pgs": ("contact.solver=pgs",),
}
# Theoretical orders: trapezoidal rule in time; node-by-node contact (and the contact radius read off the
# node spacing) in space. The plastic step ladder's is 1, not 2: the contact impulse acts at the end of the step
# (first order in the contact time, tests/test_study.py), and the smaller order extrapolates further.
ORDER = {"time": 2.0, "space": 1.0, "block": 1.0, "plastic_mesh": 1.0, "plastic_step": 1.0}
# Summary quantities compared with the references: (summary key, label, unit, scale to that unit).
QUANTITIES = (
    ("contact_time", "contact time", "us", 1e6),
    ("max_contact_force", "peak force", "kN", 1e-3),
    ("max_contact_radius", "contact radius", "mm", 1e3),
    ("restitution", "restitution", "1", 1.0),
)
ACCURACY_KEYS = ("contact_time", "max_contact_force")  # the 0.5 % criterion of the defaults
# The quantities of the plastic part (same layout), and those Thornton's model predicts.
PLASTIC_QUANTITIES = (
    ("restitution", "restitution", "1", 1.0),
    ("permanent_dent", "dent", "um", 1e6),
    ("plastic_dissipation", "plastic work", "mJ", 1e3),
    ("max_plastic_strain", "max plastic strain", "1", 1.0),
)
THORNTON_KEYS = ("restitution", "permanent_dent", "plastic_dissipation")


# ------------------------------------------------------------------------------------------------ cases


@dataclass(frozen=True)
class Case:
    """One run of the study: the thesis ball, inviscid, with this scheme, solvers, mesh and step (on the
    steel block of BLOCK_FLOOR in the "block" study, on the rigid plane otherwise; the j2 ball of
    scenes/plastic.toml in the plastic studies, its step given in steps per Hertz contact time)."""

    study: str  # "time", "space", "solvers", "pareto", "block", "plastic_mesh" or "plastic_step"
    scheme: str  # contact.scheme
    ksp: str  # key of KSP
    lcp: str  # key of LCP (PLASTIC_LCP for the j2 ball)
    size: float  # mesh.size_contact, m
    cfl: float | None  # dt / (size / c_L); None when `steps` gives the step
    steps: float | None = None  # steps per Hertz contact time, dt = t_H / steps (the plastic studies)

    @property
    def method(self) -> str:
        """Scheme and solvers: one line of the plots."""
        return f"{self.scheme} {self.ksp} {self.lcp}"

    @property
    def id(self) -> str:
        if self.study in PLASTIC_STUDIES:
            return f"{self.study}-{self.scheme}-{self.ksp}-h{self.size * 1e6:g}um-n{self.steps:g}"
        return f"{self.study}-{self.scheme}-{self.ksp}-{self.lcp}-h{self.size * 1e6:g}um-cfl{self.cfl:g}"

    @property
    def scene_file(self) -> Path:
        return PLASTIC_SCENE if self.study in PLASTIC_STUDIES else BASE_SCENE

    def overrides(self) -> list[str]:
        if self.study in PLASTIC_STUDIES:
            return [
                f"contact.scheme={self.scheme}",
                f"mesh.size_contact={self.size!r}",
                f"time.dt={plastic_time_step(self.steps)!r}",
                *KSP[self.ksp],
            ]
        return [
            *NO_VISCOSITY,
            f"contact.scheme={self.scheme}",
            f"mesh.size_contact={self.size!r}",
            f"time.cfl={self.cfl!r}",
            *KSP[self.ksp],
            *LCP[self.lcp],
            *(BLOCK_FLOOR if self.study in FLOOR_STUDIES else ()),
        ]


@lru_cache(maxsize=1)
def _plastic_contact_time() -> float:
    """The Hertz contact time of the plastic scene's ball on the rigid floor, s (the run plan's prediction)."""
    from ..run.plan import plan_run

    return plan_run(load_scene(PLASTIC_SCENE)).hertz["contact_time"]


def plastic_time_step(steps: float) -> float:
    """dt = t_H / steps in s, t_H the Hertz contact time of scenes/plastic.toml (as benchmarks/plastic_study.py).

    With the scheme's default number (PLASTIC_DEFAULT_STEPS) this is the scene's own default step, bit for bit.
    """
    return _plastic_contact_time() / steps


@dataclass(frozen=True)
class Plan:
    """The ladders of one study invocation (see `build_cases`)."""

    time_sizes: tuple[float, ...] = (160e-6, 80e-6, 40e-6)
    time_cfl: tuple[float, ...] = (0.25, 0.5, 1, 2, 4, 8, 16, 32, 64, 128, 256)
    thesis_cfl: tuple[float, ...] = (0.125, 0.25, 0.5, 1, 2, 4, 8, 16, 32, 64, 128, 256)
    schemes: tuple[str, ...] = ("thesis", "redistributed", "redistributed_newmark")
    # mesh ladders (scheme, cfl, sizes); the first is the h -> 0 reference of the total errors. Newmark at
    # cfl 4 has about the temporal error of the redistributed scheme at cfl 1 (0.01 %), at a quarter of the
    # cost
    space: tuple[tuple[str, float, tuple[float, ...]], ...] = (
        ("redistributed_newmark", 4.0, (160e-6, 80e-6, 40e-6, 20e-6, 10e-6)),
        ("redistributed", 1.0, (160e-6, 80e-6, 40e-6, 20e-6)),
        ("thesis", 0.25, (160e-6, 80e-6, 40e-6)),
    )
    solver_size: float = 40e-6
    solver_scheme: str = "redistributed"
    solver_cfl: tuple[float, ...] = (1, 8, 64)
    lcp_sizes: tuple[float, ...] = (160e-6, 40e-6)
    lcp_cfl: tuple[float, ...] = (1, 8, 64)
    # single runs of the best scheme on finer meshes at large steps (total error only): (scheme, size, cfl)
    pareto: tuple[tuple[str, float, float], ...] = (
        ("redistributed_newmark", 20e-6, 128),
        ("redistributed_newmark", 20e-6, 256),
        ("redistributed_newmark", 10e-6, 256),
        ("redistributed_newmark", 10e-6, 512),
    )
    # the mesh ladder on the steel block (scheme, cfl, sizes). The point is the spatial error, so the step is
    # the redistributed space ladder's cfl 1, not the scheme's default (214 steps per Hertz contact time, one
    # dt on every mesh): on the block at 160 um the default step is +0.39 % in contact time from the dt -> 0
    # limit of cfl 2 ... 0.25, cfl 1 +0.03 % (peak force -0.12 % and -0.03 %), so the default step's
    # temporal error would be as large as the spatial error of the finer meshes and would stay in the
    # h -> 0 limit. At a fixed cfl dt shrinks with h, and the ladder's limit is h and dt -> 0 together.
    block: tuple[str, float, tuple[float, ...]] = ("redistributed", 1.0, (160e-6, 80e-6, 40e-6, 20e-6))
    # the elastoplastic ball (scenes/plastic.toml, P1): a mesh ladder at the scheme's default step (214 steps per
    # Hertz contact time, one dt on every mesh) and a step ladder on one mesh (dt = t_H / steps). Unlike the
    # block's, the mesh ladder keeps the default step: for j2 the step ladder of benchmarks/plastic_study.py
    # measured the default step within 0.005 % of the small-step restitution (docs/plasticity.md), so the
    # spatial error dominates and the mesh ladder's limit is that of h -> 0 (the step ladder here checks it; the
    # dent and the plastic work move by 0.1 to 0.2 % with the step at 40 um, docs/study.md).
    plastic_sizes: tuple[float, ...] = (160e-6, 80e-6, 40e-6, 20e-6)
    plastic_steps: tuple[float, ...] = (107, 214, 428, 856)
    plastic_step_size: float = 40e-6
    ksp: str = "lu"  # solvers of the time and space ladders (and of the j2 ball's Newton steps)
    lcp: str = "tron"  # gpcg, the scene default, fails at some steps (see the solver study)
    parts: tuple[str, ...] = ("time", "space", "solvers", "pareto", "block", "plastic")

    @classmethod
    def quick(cls) -> Plan:
        """160 um only: the ladders of the test (seconds each); the j2 ball at 160 and 80 um, no step ladder."""
        return cls(
            time_sizes=(160e-6,),
            time_cfl=(1, 2, 4, 8, 16, 32),
            thesis_cfl=(0.0625, 0.125, 0.25),
            space=(("redistributed_newmark", 4.0, (160e-6, 80e-6, 40e-6)),),
            solver_size=160e-6,
            solver_cfl=(8,),
            lcp_sizes=(160e-6,),
            lcp_cfl=(8,),
            pareto=(("redistributed_newmark", 80e-6, 64),),
            block=("redistributed", 1.0, (160e-6, 80e-6)),
            plastic_sizes=(160e-6, 80e-6),
            plastic_steps=(),
        )


def build_cases(plan: Plan) -> list[Case]:
    """All runs of `plan`, cheapest ladders first."""
    cases: list[Case] = []
    if "time" in plan.parts:
        for size in sorted(plan.time_sizes, reverse=True):
            for scheme in plan.schemes:
                ladder = plan.thesis_cfl if scheme == "thesis" else plan.time_cfl
                cases += [
                    Case("time", scheme, plan.ksp, plan.lcp, size, c) for c in sorted(ladder, reverse=True)
                ]
    if "space" in plan.parts:
        for scheme, cfl, sizes in plan.space:
            if scheme in plan.schemes:
                cases += [
                    Case("space", scheme, plan.ksp, plan.lcp, s, cfl) for s in sorted(sizes, reverse=True)
                ]
    if "solvers" in plan.parts:
        for cfl in plan.solver_cfl:
            cases += [Case("solvers", plan.solver_scheme, k, plan.lcp, plan.solver_size, cfl) for k in KSP]
        for size in plan.lcp_sizes:
            for cfl in plan.lcp_cfl:
                cases += [Case("solvers", plan.solver_scheme, plan.ksp, name, size, cfl) for name in LCP]
    if "pareto" in plan.parts:
        cases += [Case("pareto", scheme, plan.ksp, plan.lcp, size, cfl) for scheme, size, cfl in plan.pareto]
    if "block" in plan.parts:
        scheme, cfl, sizes = plan.block
        cases += [Case("block", scheme, plan.ksp, plan.lcp, s, cfl) for s in sorted(sizes, reverse=True)]
    if "plastic" in plan.parts:
        cases += [
            Case("plastic_mesh", PLASTIC_SCHEME, plan.ksp, PLASTIC_LCP, s, None, PLASTIC_DEFAULT_STEPS)
            for s in sorted(plan.plastic_sizes, reverse=True)
        ]
        cases += [
            Case("plastic_step", PLASTIC_SCHEME, plan.ksp, PLASTIC_LCP, plan.plastic_step_size, None, n)
            for n in sorted(plan.plastic_steps)
        ]
    # a case in two studies is run once: later copies reuse the first run (same id apart from the study)
    return cases


# ------------------------------------------------------------------------------------------------ running


def _peak_rss_kib() -> int:
    """Resident-set high-water mark of this process in KiB (VmHWM), or ru_maxrss where /proc is missing."""
    try:
        return int(re.search(r"VmHWM:\s+(\d+)", Path("/proc/self/status").read_text()).group(1))
    except (OSError, AttributeError):
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _reset_peak_rss() -> bool:
    """Reset VmHWM to the current resident set (Linux >= 4.0); False if not possible."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def _run_key(case: Case) -> str:
    """Run folder name: the id without the study, so the same run in two studies is done once (the id with
    it for the runs on a floor, which are other scenes; "plastic-" instead of it for the j2 ball's, so that the
    run its two ladders share is done once too)."""
    if case.study in PLASTIC_STUDIES:
        return "plastic-" + case.id.split("-", 1)[1]
    return case.id if case.study in FLOOR_STUDIES else case.id.split("-", 1)[1]


def _time_step(case: Case) -> float:
    """The case's dt in s, exactly as its scene resolves it (forms carry dt as a literal: the warm-up's must match)."""
    if case.steps is not None:
        return plastic_time_step(case.steps)
    return case.cfl * case.size / load_scene(BASE_SCENE).wave_speed


def _warm_up(case: Case, warm_size: float, out: Path, comm: MPI.Comm) -> None:
    """Compile this case's dt-dependent forms on the coarsest mesh (3 steps), so its timing has no JIT."""
    from ..run.runner import run_scene

    dt = _time_step(case)
    overrides = [o for o in case.overrides() if not o.startswith(("time.cfl=", "time.dt=", "mesh.size_contact="))]
    overrides += [f"mesh.size_contact={warm_size!r}", f"time.dt={dt!r}", f"time.end={3 * dt!r}"]
    try:
        run_scene(load_scene(case.scene_file, overrides), out, comm, force=True, quiet=True)
    except Exception as exc:  # noqa: BLE001 -- a warm-up failure is only a missed cache entry
        log.debug("warm-up of %s failed: %s", case.id, exc)


def run_case(
    case: Case,
    out: Path,
    comm: MPI.Comm = MPI.COMM_WORLD,
    reuse: bool = False,
    warm_size: float | None = None,
) -> dict:
    """Run one case into out/runs/<key>/ and return its row (inputs, results, timings). Collective.

    A failed run (instability, LCP or KSP failure) gives a row with `status` "failed: ..." and no results.
    With `reuse`, a finished run of the same scene in that folder is read back instead of run again.
    """
    from ..run.plan import plan_run
    from ..run.runner import run_scene

    scene = load_scene(case.scene_file, case.overrides())
    folder = out / "runs" / _run_key(case)
    row_file = folder / "row.json"
    if reuse and row_file.exists():
        old = json.loads(row_file.read_text())
        if old.get("scene") == scene.to_dict() and old.get("ranks") == comm.size:
            old.update(asdict(case), method=case.method, id=case.id)
            if old["status"] == "ok" and "contact_time_linear" not in old:
                old["contact_time_linear"] = _release_time_linear(folder / "history.csv", old["dt"])
            return old
    if warm_size is not None:
        _warm_up(case, warm_size, out / "runs" / "warm-up", comm)
    row = dict(
        asdict(case),
        method=case.method,
        id=case.id,
        ranks=comm.size,
        dt=scene.time_step,
        scene=scene.to_dict(),
        hertz=plan_run(scene).hertz,
        load_average=os.getloadavg()[0],
    )
    reset = _reset_peak_rss()
    t0 = time.perf_counter()
    try:
        summary = run_scene(scene, folder, comm, force=True, quiet=True)
        row["status"] = "ok"
    except Exception as exc:  # noqa: BLE001 -- a failed run is a result of the study (stability, solver)
        summary = None
        row["status"] = f"failed: {type(exc).__name__}: {str(exc).splitlines()[0]}"
    row["run_wall_time"] = time.perf_counter() - t0
    peak = comm.allreduce(_peak_rss_kib(), op=MPI.MAX)
    row["peak_memory_mb"] = peak / 1024.0 if reset else None
    row["process_peak_memory_mb"] = comm.allreduce(_max_rss_kib(), op=MPI.MAX) / 1024.0
    if summary is not None:
        row.update(_results(summary))
        t_lin = _release_time_linear(folder / "history.csv", row["dt"]) if comm.rank == 0 else None
        row["contact_time_linear"] = comm.bcast(t_lin, root=0)
    if comm.rank == 0:
        folder.mkdir(parents=True, exist_ok=True)
        row_file.write_text(json.dumps(row, indent=1, default=float))
    comm.Barrier()
    return row


def _release_time_linear(history: Path, dt: float) -> float | None:
    """Contact time with the last force interval extrapolated to zero linearly in F (not in F^(2/3)).

    At release only one or two nodes carry the force, and a node's force goes to zero linearly in time, so
    the Hertz rule F^(2/3) ~ delta overshoots (and is then capped at one step). None when the history does
    not hold the last two steps with force (it is thinned to about 2000 rows).
    """
    with open(history, newline="") as fh:
        pts = [(float(r["time"]), float(r["contact_force"])) for r in csv.DictReader(fh)]
    last = max((i for i, (_, f) in enumerate(pts) if f > 0.0), default=None)
    if last is None or last == 0:
        return None
    (t0, f0), (t1, f1) = pts[last - 1], pts[last]
    if abs(t1 - t0 - dt) > 1e-6 * dt or f0 <= f1:
        return None
    return t1 + f1 * dt / (f0 - f1)


def _max_rss_kib() -> int:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _results(s: dict) -> dict:
    """The numbers of one summary the study uses."""
    e0 = s["energy_initial"]
    phases = s["phase_wall_times"]
    # a floor keeps part of the energy (summary: energy_final is the ball's, floor_energy_final the floor's), a
    # j2 ball dissipates part of it (energy_plastic)
    floor_e = s.get("floor_energy_final")
    e_end = s["energy_final"] + (floor_e or 0.0) + (s.get("floor_energy_absorbed") or 0.0)
    e_end += s.get("energy_plastic") or 0.0
    return {
        **{key: s[key] for key, *_ in QUANTITIES},
        "rebound_speed": s["rebound_speed"],
        "energy_initial": e0,
        "energy_drift": (e_end - e0) / e0 if e0 else None,
        "floor_ndofs": s.get("floor_ndofs"),
        "floor_energy_fraction": floor_e / e0 if floor_e is not None and e0 else None,
        "energy_max_rel_increase": s["energy_max_rel_increase"],
        "hertz": s["hertz"],
        "nsteps": s["nsteps"],
        "ndofs": s["ndofs"],
        "ncandidates": s["ncandidates"],
        "wall_time": s["wall_time"],
        "time_loop": phases["time_loop"],
        "setup_time": phases["mesh"] + phases["assembly"] + phases["contact_setup"],
        "phase_wall_times": phases,
        "per_step_ms": 1e3 * phases["time_loop"] / max(s["nsteps"], 1),
        "ksp_iterations": s["ksp_iterations"],
        "ksp_per_step": s["ksp_iterations"] / max(s["nsteps"], 1),
        "lcp_wall_time": s["lcp_wall_time"],
        "lcp_iterations": s.get("lcp_iterations"),  # None for the Newton step of the j2 ball (no LCP)
        "lcp_solves": s.get("lcp_solves"),
        "ksp_name": s["ksp"],
        "contact_solver": s["contact_solver"],
        "warnings": s["warnings"],
        # the j2 ball (None for the elastic one)
        "model": s.get("model"),
        "newton_per_step": s.get("newton_iterations_per_step"),
        "permanent_dent": s.get("permanent_dent"),
        "plastic_dissipation": s.get("plastic_dissipation"),
        "max_plastic_strain": s.get("max_plastic_strain"),
    }


def run_cases(
    cases: Sequence[Case],
    out: Path,
    comm: MPI.Comm = MPI.COMM_WORLD,
    reuse: bool = False,
    warm_up: bool = True,
) -> list[dict]:
    """Run every case (a run shared by two studies once) and return the rows in case order. Collective."""
    warm_size = max(c.size for c in cases) if warm_up and cases else None
    done: dict[str, dict] = {}
    rows = []
    t_start = time.perf_counter()
    for i, case in enumerate(cases, 1):
        key = _run_key(case)
        if key in done:
            row = dict(done[key], **asdict(case), method=case.method, id=case.id)
        else:
            row = run_case(case, out, comm, reuse, warm_size)
            done[key] = row
        rows.append(row)
        if comm.rank == 0:
            status = (
                row["status"]
                if row["status"] != "ok"
                else (
                    f"t_c {row['contact_time'] * 1e6 if row['contact_time'] else float('nan'):.4f} us  "
                    f"F {row['max_contact_force']:.2f} N  {row['nsteps']} steps  {row['wall_time']:.2f} s"
                )
            )
            print(
                f"[{i:3d}/{len(cases)} {time.perf_counter() - t_start:6.0f} s] {case.id}: {status}",
                flush=True,
            )
    return rows


# ------------------------------------------------------------------------------------------------ analysis


def _ladder_key(row: dict) -> tuple | None:
    """(study, method, fixed level) of the ladder a row of the time, space, block or plastic studies belongs to:
    the mesh of a time or plastic step ladder, the cfl of a mesh ladder (the steps per t_H for the j2 ball's)."""
    fixed = {"time": "size", "plastic_step": "size", "space": "cfl", "block": "cfl", "plastic_mesh": "steps"}
    name = fixed.get(row["study"])
    return None if name is None else (row["study"], row["method"], row[name])


def _ladders(rows: Iterable[dict]) -> dict[tuple, list[dict]]:
    """Rows of the time, space, block and plastic studies grouped into ladders: (study, method, fixed) -> rows."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for row in rows:
        key = _ladder_key(row)
        if key is not None:
            groups[key].append(row)
    return groups


def analyse(rows: list[dict], plan: Plan) -> dict:
    """References, errors (added to the rows), observed orders, chosen defaults and the time-step advice.

    Each row gets `errors` (against its ladder's reference: the dt -> 0 limit of its scheme on its mesh for
    the time and solver studies, the h -> 0 limit for the space and block studies, the limit of its own ladder
    for the plastic studies), `total_errors` (against the h -> 0 limit of the first space ladder on the rigid
    plane: discretisation in space and time together; None for the block and the j2 ball) and `hertz_errors`
    (against Hertz with the combined modulus for the block). The j2 ball's rows also get `thornton_errors`
    (against Thornton 1997's model, `thornton_reference`; a model, not a limit).
    """
    ladders = {}
    for (study, method, fixed), group in _ladders(rows).items():
        ok = [r for r in group if r["status"] == "ok"]
        level = (lambda r: r["dt"]) if study in ("time", "plastic_step") else (lambda r: r["size"])
        entry = {"study": study, "method": method, "fixed": fixed, "quantities": {}}
        keys = PLASTIC_QUANTITIES if study in PLASTIC_STUDIES else (*QUANTITIES, ("rebound_speed",))
        for key, *_ in keys:
            rich = richardson([level(r) for r in ok], [r.get(key) for r in ok], ORDER[study])
            errors = [_rel(r.get(key), rich["reference"]) for r in ok]
            rich["pairwise_orders"] = pairwise_orders([level(r) for r in ok], errors)
            rich["fitted_order"] = fitted_order([level(r) for r in ok], errors)
            entry["quantities"][key] = rich
        ladders[(study, method, fixed)] = entry
    space_ref = ladders.get(_space_reference_key(plan))
    thornton = thornton_reference() if any(r["study"] in PLASTIC_STUDIES for r in rows) else None
    for r in rows:
        if r["study"] in ("space", "block", *PLASTIC_STUDIES):
            entry = ladders[_ladder_key(r)]
        else:  # time, solvers and pareto: the dt -> 0 limit of the scheme on this mesh, where there is one
            entry = ladders.get(("time", f"{r['scheme']} {plan.ksp} {plan.lcp}", r["size"]))
        if r["study"] in PLASTIC_STUDIES:
            r["errors"] = _errors(r, entry, PLASTIC_QUANTITIES)
            r["thornton_errors"] = {key: _rel(r.get(key), thornton[key]) for key in THORNTON_KEYS}
        else:
            r["errors"] = _errors(r, entry)
        r["total_errors"] = _errors(r, None if r["study"] in (*FLOOR_STUDIES, *PLASTIC_STUDIES) else space_ref)
        h = r.get("hertz") or {}
        r["hertz_errors"] = {key: _rel(r.get(key), h.get(key)) for key, *_ in QUANTITIES if key in h}
        r["steps_per_contact"] = (h["contact_time"] / r["dt"]) if h.get("contact_time") else None
    return {
        "ladders": list(ladders.values()),
        "defaults": _defaults(rows, plan),
        "advice": _advice(rows),
        "solver_choice": _solver_choice(rows, plan),
        "thornton": thornton,
    }


def thornton_reference(scene_file: Path = PLASTIC_SCENE) -> dict:
    """Thornton 1997 for the ball of `scene_file` on the rigid floor, p_y = 1.6 Y (analysis/thornton.py).

    Returns restitution (1), permanent_dent (his residual approach delta_r, m) and plastic_dissipation (the
    impact energy his elastic unloading does not return, (1 - e^2) m v^2 / 2, J: the model has no vibration).
    A model of the contact (Hertz pressure capped at p_y), not a limit of the finite element runs.
    """
    from ..analysis.thornton import ThorntonImpact

    sc = load_scene(scene_file)
    b = sc.ball
    th = ThorntonImpact.from_ball(
        b.radius, b.density, b.youngs_modulus, b.poisson_ratio, sc.impact_speed, b.yield_strength
    )
    return {
        "restitution": th.restitution,
        "permanent_dent": th.residual_approach,
        "plastic_dissipation": th.kinetic_energy - th.rebound_energy,
    }


def _space_reference_key(plan: Plan) -> tuple:
    """Ladder key of the h -> 0 reference: the first mesh ladder of the plan."""
    scheme, cfl, _ = plan.space[0]
    return ("space", f"{scheme} {plan.ksp} {plan.lcp}", cfl)


def _errors(row: dict, entry: dict | None, quantities: Sequence[tuple] = QUANTITIES) -> dict:
    """Relative errors of a row's quantities against a ladder's references (None where there is none)."""
    refs = entry["quantities"] if entry else {}
    out = {key: _rel(row.get(key), refs.get(key, {}).get("reference")) for key, *_ in quantities}
    out["contact_time_linear"] = _rel(
        row.get("contact_time_linear"), refs.get("contact_time", {}).get("reference")
    )
    return out


def _advice(rows: list[dict]) -> dict:
    """Per scheme, over the time ladders of all meshes: the fewest steps per Hertz contact time N above
    which every run kept contact time and peak force within TARGET, and the smallest cfl that went unstable.

    min_steps is the smallest passing N such that every run with at least N steps passed; with no failure
    in the tested range it is the smallest N tested (flagged by `bounded` = False).
    """
    out = {}
    for scheme in sorted({r["scheme"] for r in rows if r["study"] == "time"}):
        group = [
            r for r in rows if r["study"] == "time" and r["scheme"] == scheme and r.get("steps_per_contact")
        ]
        unstable = [r["cfl"] for r in group if "InstabilityError" in r["status"]]
        failing = [r["steps_per_contact"] for r in group if not _accurate(r)]
        passing = sorted(r["steps_per_contact"] for r in group if _accurate(r))
        worst_fail = max(failing, default=0.0)
        above = [n for n in passing if n > worst_fail]
        out[scheme] = {
            "min_steps": above[0] if above else None,
            "bounded": bool(failing),
            "most_steps_failing": worst_fail or None,
            "tested_steps": [
                min(r["steps_per_contact"] for r in group),
                max(r["steps_per_contact"] for r in group),
            ],
            "unstable_cfl": min(unstable, default=None),
            "stable_cfl": max(
                (
                    r["cfl"]
                    for r in group
                    if r["status"] == "ok" and r["cfl"] < min(unstable, default=math.inf)
                ),
                default=None,
            ),
        }
    return out


def _rel(value, reference):
    if value is None or reference is None or reference == 0:
        return None
    return value / reference - 1.0


def _accurate(row: dict, target: float = TARGET) -> bool:
    errs = row.get("errors") or {}
    return row["status"] == "ok" and all(
        errs.get(k) is not None and abs(errs[k]) <= target for k in ACCURACY_KEYS
    )


def _defaults(rows: list[dict], plan: Plan) -> dict:
    """Per scheme and time-ladder mesh: the largest cfl with contact time and peak force within TARGET of
    the ladder's reference at that cfl and at every smaller one, and what it costs."""
    out = {}
    for row_group in _ladders(rows).items():
        (study, method, size), group = row_group
        if study != "time":
            continue
        group = sorted(group, key=lambda r: r["cfl"])
        best = None
        for r in group:
            if not _accurate(r):
                break
            best = r
        first_fail = next((r for r in group if not _accurate(r)), None)
        out[f"{method} @ {size * 1e6:g} um"] = {
            "scheme": group[0]["scheme"],
            "size": size,
            "cfl": best["cfl"] if best else None,
            "dt": best["dt"] if best else None,
            "steps_per_contact": (best["hertz"]["contact_time"] / best["dt"]) if best else None,
            "wall_time": best["wall_time"] if best else None,
            "errors": best["errors"] if best else None,
            "first_failing_cfl": first_fail["cfl"] if first_fail else None,
            "first_failing_steps_per_contact": (first_fail["hertz"]["contact_time"] / first_fail["dt"])
            if first_fail and first_fail.get("hertz")
            else None,
        }
    return out


def _solver_choice(rows: list[dict], plan: Plan) -> dict:
    """Fastest KSP per cfl (total wall time) and fastest LCP solver per cfl (LCP wall time) among the solver
    variants; a failed variant is listed with its failure."""
    solver_rows = [r for r in rows if r["study"] == "solvers"]
    ksp_rows: dict[tuple, list[dict]] = defaultdict(list)
    lcp_rows: dict[tuple, list[dict]] = defaultdict(list)
    for r in solver_rows:
        if r["lcp"] == plan.lcp:
            ksp_rows[(r["size"], r["cfl"])].append(r)
        if r["ksp"] == plan.ksp:
            lcp_rows[(r["size"], r["cfl"])].append(r)
    out: dict[str, dict] = {"ksp": {}, "lcp": {}}
    for kind, groups, cost in (("ksp", ksp_rows, "wall_time"), ("lcp", lcp_rows, "lcp_wall_time")):
        for (size, cfl), group in sorted(groups.items()):
            good = [r for r in group if r["status"] == "ok"]
            if len({r[kind] for r in group}) < 2 or not good:
                continue
            best = min(good, key=lambda r: r[cost])
            out[kind][f"h {size * 1e6:g} um, cfl {cfl:g}"] = {
                kind: best[kind],
                cost: best[cost],
                "all": {r[kind]: (r[cost] if r["status"] == "ok" else r["status"]) for r in group},
            }
    return out


# ------------------------------------------------------------------------------------------------ output

CSV_COLUMNS = (
    "study",
    "scheme",
    "ksp",
    "lcp",
    "size",
    "cfl",
    "steps",
    "dt",
    "steps_per_contact",
    "status",
    "ndofs",
    "ncandidates",
    "nsteps",
    "contact_time",
    "max_contact_force",
    "max_contact_radius",
    "restitution",
    "rebound_speed",
    "err_contact_time",
    "err_max_contact_force",
    "err_max_contact_radius",
    "err_restitution",
    "contact_time_linear",
    "err_contact_time_linear",
    "total_err_contact_time",
    "total_err_max_contact_force",
    "total_err_max_contact_radius",
    "total_err_restitution",
    "hertz_err_contact_time",
    "hertz_err_max_contact_force",
    "hertz_err_max_contact_radius",
    "energy_drift",
    "energy_max_rel_increase",
    "wall_time",
    "setup_time",
    "time_loop",
    "per_step_ms",
    "ksp_iterations",
    "ksp_per_step",
    "lcp_wall_time",
    "lcp_iterations",
    "peak_memory_mb",
    "load_average",
    "floor_ndofs",
    "floor_energy_fraction",
    "newton_per_step",
    "permanent_dent",
    "plastic_dissipation",
    "max_plastic_strain",
    "err_permanent_dent",
    "err_plastic_dissipation",
    "err_max_plastic_strain",
    "thornton_err_restitution",
    "thornton_err_permanent_dent",
    "thornton_err_plastic_dissipation",
)


def write_csv(rows: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in rows:
            flat = dict(r)
            for key, v in (r.get("errors") or {}).items():
                flat[f"err_{key}"] = v
            for key, v in (r.get("hertz_errors") or {}).items():
                flat[f"hertz_err_{key}"] = v
            for key, v in (r.get("total_errors") or {}).items():
                flat[f"total_err_{key}"] = v
            for key, v in (r.get("thornton_errors") or {}).items():
                flat[f"thornton_err_{key}"] = v
            w.writerow([_csv_value(flat.get(c)) for c in CSV_COLUMNS])


def _csv_value(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.10g}"
    return v


def _pct(v, digits: int = 3) -> str:
    return "" if v is None else f"{100 * v:+.{digits}f}"


def _num(v, fmt: str) -> str:
    return "" if v is None else format(v, fmt)


def _scaled(v, scale: float, fmt: str) -> str:
    return "" if v is None else format(v * scale, fmt)


def markdown_table(rows: list[dict]) -> str:
    """One line per run: the settings, the results with their errors, and the cost."""
    head = (
        "| study | scheme | KSP | LCP | h um | cfl | steps/t_H | t_c us | err % | F kN | err % | a mm "
        "| err % | COR | err ppm | E drift | t_c lin. err % | vs Hertz t_c % / F % | wall s | ms/step "
        "| KSP it/step "
        "| LCP s | MB |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        if r["status"] != "ok":
            lines.append(
                f"| {r['study']} | {r['scheme']} | {r['ksp']} | {r['lcp']} | {r['size'] * 1e6:g} | "
                f"{r['cfl']:g} | | {r['status'][:90]} |" + " |" * 16
            )
            continue
        e, he = r["errors"], r["hertz_errors"]
        ct = r["contact_time"]
        cor_err = None if e.get("restitution") is None else 1e6 * e["restitution"]
        lines.append(
            f"| {r['study']} | {r['scheme']} | {r['ksp']} | {r['lcp']} | {r['size'] * 1e6:g} | {r['cfl']:g} "
            f"| {_num(r['steps_per_contact'], '.0f')} | {_num(ct and ct * 1e6, '.4f')} "
            f"| {_pct(e['contact_time'])} "
            f"| {r['max_contact_force'] * 1e-3:.4f} | {_pct(e['max_contact_force'])} "
            f"| {r['max_contact_radius'] * 1e3:.4f} | {_pct(e['max_contact_radius'], 2)} "
            f"| {_num(r['restitution'], '.6f')} | {_num(cor_err, '+.1f')} | {r['energy_drift']:+.1e} "
            f"| {_pct(e.get('contact_time_linear'))} "
            f"| {_pct(he.get('contact_time'), 2)} / {_pct(he.get('max_contact_force'), 2)} "
            f"| {r['wall_time']:.2f} | {r['per_step_ms']:.3f} | {r['ksp_per_step']:.1f} "
            f"| {r['lcp_wall_time']:.2f} "
            f"| {_num(r['peak_memory_mb'], '.0f')} |"
        )
    return "\n".join(lines)


def block_table(rows: list[dict], analysis: dict) -> str:
    """The block ladder: each mesh's results with their errors against Hertz (combined modulus E*, Johnson
    sec. 11.4: the block is clamped, so its mass does not enter) and against the ladder's h -> 0 limit (last
    line, with the order used); empty when the plan has no block runs."""
    block = [r for r in rows if r["study"] == "block"]
    if not block:
        return ""
    hz = next((r["hertz"] for r in block if r.get("hertz")), {})
    entries = [e for e in analysis["ladders"] if e["study"] == "block"]
    lines = [
        f"Hertz with the combined modulus: contact time {_scaled(hz.get('contact_time'), 1e6, '.2f')} us, peak "
        f"force {_scaled(hz.get('max_contact_force'), 1e-3, '.4f')} kN, contact radius "
        f"{_scaled(hz.get('max_contact_radius'), 1e3, '.4f')} mm, restitution 1 "
        "(quasi-static, elastic). Errors in %: against Hertz / against the h -> 0 limit of the ladder (Richardson, "
        "last line); COR error in ppm against the limit; floor E: the energy left in the block at the end / E_0.",
        "",
    ]
    head = (
        "| h um | cfl | steps | dofs ball + block | t_c us | err % H / lim | F kN | err % H / lim | a mm "
        "| err % H / lim | COR | err ppm lim | floor E | E drift | wall s | ms/step | MB |"
    )
    lines += [head, "|" + "---|" * (head.count("|") - 1)]
    for r in sorted(block, key=lambda r: (r["method"], -r["size"])):
        if r["status"] != "ok":
            lines.append(f"| {r['size'] * 1e6:g} | {r['cfl']:g} | | {r['status'][:90]} |" + " |" * 13)
            continue
        e, he = r["errors"], r["hertz_errors"]
        nf = r.get("floor_ndofs") or 0
        cor = None if e.get("restitution") is None else 1e6 * e["restitution"]
        lines.append(
            f"| {r['size'] * 1e6:g} | {r['cfl']:g} | {r['nsteps']} | {r['ndofs'] - nf} + {nf} "
            f"| {r['contact_time'] * 1e6:.4f} | {_pct(he.get('contact_time'), 2)} / {_pct(e['contact_time'])} "
            f"| {r['max_contact_force'] * 1e-3:.4f} | {_pct(he.get('max_contact_force'), 2)} / "
            f"{_pct(e['max_contact_force'])} "
            f"| {r['max_contact_radius'] * 1e3:.4f} | {_pct(he.get('max_contact_radius'), 2)} / "
            f"{_pct(e['max_contact_radius'], 2)} "
            f"| {r['restitution']:.6f} | {_num(cor, '+.1f')} | {_num(r.get('floor_energy_fraction'), '.2e')} "
            f"| {r['energy_drift']:+.1e} | {r['wall_time']:.2f} | {r['per_step_ms']:.3f} "
            f"| {_num(r['peak_memory_mb'], '.0f')} |"
        )
    keys = [key for key, *_ in QUANTITIES]
    for entry in entries:
        q = entry["quantities"]
        ref = {k: q[k]["reference"] for k in keys}
        herr = {k: _rel(ref[k], hz.get(k)) for k in ref}
        orders = ", ".join(f"{k} {_num(q[k]['order_used'], '.2f')}" for k in keys)
        lines.append(
            f"| limit h -> 0 | {entry['fixed']:g} | | | {_scaled(ref['contact_time'], 1e6, '.4f')} "
            f"| {_pct(herr['contact_time'], 2)} / | {_scaled(ref['max_contact_force'], 1e-3, '.4f')} "
            f"| {_pct(herr['max_contact_force'], 2)} / | {_scaled(ref['max_contact_radius'], 1e3, '.4f')} "
            f"| {_pct(herr['max_contact_radius'], 2)} / | {_num(ref['restitution'], '.6f')} | | | | | | |"
        )
        lines.append("")
        notes = sorted({q[k]["note"] for k in keys if q[k]["note"]})
        lines.append(f"Limit of {entry['method']} at cfl {entry['fixed']:g}, orders used: {orders}"
                     + (f" ({'; '.join(notes)})" if notes else ""))
    return "\n".join(lines)


def plastic_table(rows: list[dict], analysis: dict) -> str:
    """The j2 ball's two ladders: each run's restitution, dent, plastic work and peak plastic strain with their
    errors against the limit of its own ladder (`richardson`; the limit lines, orders below) and against
    Thornton 1997 (`thornton_reference`: a model, not a limit); empty when the plan has no plastic runs."""
    plastic = [r for r in rows if r["study"] in PLASTIC_STUDIES]
    if not plastic:
        return ""
    th = analysis.get("thornton") or {}
    lines = [
        "The thesis ball at 2 m/s, j2 perfectly plastic (Y = 2 GPa), P1, redistributed scheme with Newton steps "
        f"(contact by semismooth Newton). Mesh ladder at the default step ({PLASTIC_DEFAULT_STEPS:g} steps per "
        "Hertz contact time, one dt on every mesh), step ladder on one mesh. Errors in %: against the limit of "
        "the run's own ladder (Richardson of its three finest levels, with the observed order where it lies in "
        "[0.5, 4], else order 1: the limit lines) / against Thornton 1997's model with p_y = 1.6 Y (restitution "
        f"{_num(th.get('restitution'), '.4f')}, dent {_scaled(th.get('permanent_dent'), 1e6, '.2f')} um, plastic "
        f"work {_scaled(th.get('plastic_dissipation'), 1e3, '.2f')} mJ = (1 - e^2) m v^2 / 2): a model of the contact, "
        "not a limit of these runs. Newton: iterations per step; E drift: (E_end + plastic work) / E_0 - 1.",
        "",
    ]
    head = (
        "| ladder | h um | steps/t_H | dt ns | steps | Newton | COR | err % lim / Th. | dent um | err % lim / Th. "
        "| W_p mJ | err % lim / Th. | max eps_p | err % lim | E drift | wall s | ms/step |"
    )
    lines += [head, "|" + "---|" * (head.count("|") - 1)]
    order = {study: i for i, study in enumerate(PLASTIC_STUDIES)}
    for r in sorted(plastic, key=lambda r: (order[r["study"]], -r["size"], r["steps"])):
        ladder = "h" if r["study"] == "plastic_mesh" else "dt"
        if r["status"] != "ok":
            lines.append(
                f"| {ladder} | {r['size'] * 1e6:g} | {r['steps']:g} | | | {r['status'][:90]} |" + " |" * 11
            )
            continue
        e, te = r["errors"], r["thornton_errors"]
        lines.append(
            f"| {ladder} | {r['size'] * 1e6:g} | {r['steps']:g} | {r['dt'] * 1e9:.2f} | {r['nsteps']} "
            f"| {_num(r.get('newton_per_step'), '.2f')} "
            f"| {r['restitution']:.5f} | {_pct(e['restitution'])} / {_pct(te['restitution'], 1)} "
            f"| {r['permanent_dent'] * 1e6:.3f} | {_pct(e['permanent_dent'], 2)} / {_pct(te['permanent_dent'], 1)} "
            f"| {r['plastic_dissipation'] * 1e3:.3f} | {_pct(e['plastic_dissipation'], 2)} / "
            f"{_pct(te['plastic_dissipation'], 1)} "
            f"| {r['max_plastic_strain']:.4f} | {_pct(e['max_plastic_strain'], 2)} "
            f"| {r['energy_drift']:+.1e} | {r['wall_time']:.2f} | {r['per_step_ms']:.2f} |"
        )
    notes = []
    for entry in (e for e in analysis["ladders"] if e["study"] in PLASTIC_STUDIES):
        q = entry["quantities"]
        ref = {k: q[k]["reference"] for k, *_ in PLASTIC_QUANTITIES}
        terr = {k: _rel(ref[k], th.get(k)) for k in THORNTON_KEYS}
        if entry["study"] == "plastic_mesh":
            label, h, n = "limit h -> 0", "", f"{entry['fixed']:g}"
        else:
            label, h, n = "limit dt -> 0", f"{entry['fixed'] * 1e6:g}", ""
        lines.append(
            f"| {label} | {h} | {n} | | | | {_num(ref['restitution'], '.5f')} | / {_pct(terr['restitution'], 1)} "
            f"| {_scaled(ref['permanent_dent'], 1e6, '.3f')} | / {_pct(terr['permanent_dent'], 1)} "
            f"| {_scaled(ref['plastic_dissipation'], 1e3, '.3f')} | / {_pct(terr['plastic_dissipation'], 1)} "
            f"| {_num(ref['max_plastic_strain'], '.4f')} | | | | |"
        )
        orders = ", ".join(
            f"{k} {_num(q[k]['order_used'], '.2f')}" + (f" ({q[k]['note']})" if q[k]["note"] else "")
            for k, *_ in PLASTIC_QUANTITIES
        )
        notes.append(f"{label} ({'mesh' if h == '' else 'step'} ladder), orders used: {orders}.")
    lines.append(
        f"| Thornton 1997 (model, not a limit) | | | | | | {_num(th.get('restitution'), '.5f')} | "
        f"| {_scaled(th.get('permanent_dent'), 1e6, '.3f')} | | {_scaled(th.get('plastic_dissipation'), 1e3, '.3f')} "
        "| | | | | | |"
    )
    return "\n".join([*lines, "", *notes])


def orders_text(analysis: dict) -> str:
    """The references and observed orders of every ladder, one line per quantity."""
    lines = []
    for entry in analysis["ladders"]:
        if entry["study"] in ("time", "plastic_step"):
            fixed = f"h = {entry['fixed'] * 1e6:g} um"
        elif entry["study"] == "plastic_mesh":
            fixed = f"{entry['fixed']:g} steps per Hertz contact time"
        else:
            fixed = f"cfl = {entry['fixed']:g}"
        lines.append(f"{entry['study']} ladder, {entry['method']}, {fixed}:")
        for key, rich in entry["quantities"].items():
            p = rich["observed_order"]
            pw = ", ".join("-" if v is None else f"{v:.2f}" for v in rich["pairwise_orders"])
            ref = rich["reference"]
            lines.append(
                f"  {key:20s} reference {'' if ref is None else f'{ref:.8g}':>14s} "
                f"(+- {_num(rich['uncertainty'], '.2g')})  observed order "
                f"{'n/a' if p is None else f'{p:.2f}'}  used {_num(rich['order_used'], '.2f')}  "
                f"fitted {_num(rich['fitted_order'], '.2f')}  pairwise (fine -> coarse) [{pw}] "
                f"{rich['note']}"
            )
    return "\n".join(lines)


def defaults_text(analysis: dict) -> str:
    lines = [
        f"Largest cfl with contact time and peak force within {100 * TARGET:g} % of the ladder's dt -> 0 "
        "reference (and every smaller cfl too):"
    ]
    for name, d in analysis["defaults"].items():
        if d["cfl"] is None:
            lines.append(f"  {name}: none of the ladder")
            continue
        e = d["errors"]
        lines.append(
            f"  {name}: cfl {d['cfl']:g} (dt {d['dt'] * 1e9:.2f} ns, {d['steps_per_contact']:.0f} steps "
            f"per Hertz contact time), wall {d['wall_time']:.2f} s, errors t_c "
            f"{_pct(e['contact_time'])} %, F {_pct(e['max_contact_force'])} %; next cfl "
            f"{_num(d['first_failing_cfl'], 'g')} "
            f"({_num(d['first_failing_steps_per_contact'], '.0f')} steps/t_H) fails"
        )
    lines.append(
        "Time-step advice (impact_fenicsx/advice.py), over the time ladders of all meshes: fewest steps per "
        "Hertz contact time above which every run was within the target, and the stability limit:"
    )
    for scheme, a in analysis["advice"].items():
        lo, hi = a["tested_steps"]
        lines.append(
            f"  {scheme}: min_steps {_num(a['min_steps'], '.0f')} "
            + (f"(bounded by a failure at {a['most_steps_failing']:.0f}" if a["bounded"] else "(no failure")
            + f" in the tested {lo:.0f}..{hi:.0f}); unstable from cfl {_num(a['unstable_cfl'], 'g')}, "
            f"stable up to cfl {_num(a['stable_cfl'], 'g')}"
        )
    ch = analysis["solver_choice"]
    for cfl, c in ch["ksp"].items():
        alls = ", ".join(
            f"{k} {v:.2f} s" if isinstance(v, float) else f"{k} {v[:60]}" for k, v in c["all"].items()
        )
        lines.append(f"  fastest KSP at {cfl}: {c['ksp']} ({alls})")
    for cfl, c in ch["lcp"].items():
        alls = ", ".join(
            f"{k} {v:.3f} s" if isinstance(v, float) else f"{k} {v[:60]}" for k, v in c["all"].items()
        )
        lines.append(f"  fastest LCP at {cfl} (LCP wall time): {c['lcp']} ({alls})")
    return "\n".join(lines)


def plot(rows: list[dict], analysis: dict, out: Path, shown: dict[str, list[dict]] | None = None) -> list[Path]:
    """Log-log error against wall time, one line per method: time_<h>um.png per time-ladder mesh (temporal
    error against the scheme's dt -> 0 limit on that mesh) and total.png (every run against the h -> 0
    limit). Labels on the points: cfl (time) or h in um (space). If `shown` is a dict, it receives what each
    figure shows (sweep.plots.figure_data: labels, scales, line data), by file name."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (
        ("contact_time", "contact time"),
        ("max_contact_force", "peak force"),
        ("restitution", "restitution (rebound speed)"),
        ("energy_drift", "energy drift |E_end/E_0 - 1|"),
    )
    figures = [
        (f"time_{size * 1e6:g}um", "errors", size)
        for size in sorted({r["size"] for r in rows if r["study"] == "time"})
    ]
    if any(r["study"] == "space" for r in rows):
        figures.append(("total", "total_errors", None))
    paths = []
    for name, field, size in figures:
        if size is None:  # the thesis scheme's time ladders are left out here (its mesh ladder is shown)
            sel = [
                r
                for r in rows
                if r["status"] == "ok"
                and (r["study"] in ("space", "pareto") or (r["study"] == "time" and r["scheme"] != "thesis"))
            ]
        else:
            sel = [r for r in rows if r["status"] == "ok" and r["size"] == size and r["study"] == "time"]
        fig, axes = plt.subplots(2, 2, figsize=(12, 9))
        for ax, (key, title) in zip(axes.flat, panels, strict=True):
            lines = defaultdict(list)
            for r in sel:
                e = abs(r["energy_drift"]) if key == "energy_drift" else r[field].get(key)
                if e is None:
                    continue
                if r["study"] == "space":
                    label, tag = f"{r['method']}, cfl {r['cfl']:g}, h ladder", r["size"] * 1e6
                elif r["study"] == "solvers":
                    label, tag = f"{r['method']} (solver variant)", r["cfl"]
                elif r["study"] == "pareto":
                    label, tag = (
                        f"{r['method']}, large steps on fine meshes",
                        f"{r['size'] * 1e6:g}um/{r['cfl']:g}",
                    )
                else:
                    label, tag = r["method"] + (f", {r['size'] * 1e6:g} um" if size is None else ""), r["cfl"]
                lines[(r["study"], label)].append((r["wall_time"], max(abs(e), 1e-8), tag))
            for (st, label), pts in sorted(lines.items()):
                pts.sort()
                xs, ys, tags = zip(*pts, strict=True)
                ax.loglog(
                    xs,
                    ys,
                    {"solvers": "x:", "space": "s-", "pareto": "D"}.get(st, "o-"),
                    ms=4,
                    lw=1,
                    label=label,
                )
                if st != "solvers":
                    for x, y, t in zip(xs, ys, tags, strict=True):
                        ax.annotate(
                            t if isinstance(t, str) else f"{t:g}",
                            (x, y),
                            fontsize=6,
                            xytext=(2, 2),
                            textcoords="offset points",
                        )
            if key in ACCURACY_KEYS:
                ax.axhline(TARGET, color="grey", lw=0.8, ls="--")
            ax.set_title(title, fontsize=10)
            ax.set_xlabel("wall time per run (s), 1 rank, set-up included")
            ax.set_ylabel("|relative error|" if key != "energy_drift" else "|energy drift|")
            ax.grid(True, which="both", lw=0.3)
        handles, labels = axes.flat[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=7)
        what = (
            f"temporal error at h = {size * 1e6:g} um against each scheme's dt -> 0 limit (labels: cfl)"
            if size is not None
            else "total error against the h -> 0 limit (labels: cfl, or h in um)"
        )
        fig.suptitle(f"Thesis ball (R 1 cm, 2 m/s, inviscid): {what}; dashed: 0.5 %", fontsize=10)
        fig.tight_layout(rect=(0, 0.03 + 0.018 * math.ceil(len(labels) / 3), 1, 1))
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        _record(shown, path, fig)
        plt.close(fig)
        paths.append(path)
    if any(r["study"] == "solvers" for r in rows):
        paths.append(_plot_solvers(rows, out, plt))
    if any(r["study"] == "block" and r["status"] == "ok" for r in rows):
        paths.append(_plot_block(rows, out, plt, shown))
    if any(r["study"] in PLASTIC_STUDIES and r["status"] == "ok" for r in rows):
        paths.append(_plot_plastic(rows, out, plt, shown))
    return paths


def _record(shown: dict | None, path: Path, fig) -> None:
    if shown is not None:
        from ..sweep.plots import figure_data

        shown[path.name] = figure_data(fig)


def _plot_block(rows: list[dict], out: Path, plt, shown: dict | None = None) -> Path:
    """block.png: |error| against wall time of the block ladder, against Hertz (combined modulus; restitution
    against Hertz's 1) and against the ladder's h -> 0 limit. Labels: h in um."""
    panels = (
        ("contact_time", "contact time"),
        ("max_contact_force", "peak force"),
        ("max_contact_radius", "contact radius"),
        ("restitution", "restitution (against Hertz: 1 - e)"),
    )
    sel = sorted((r for r in rows if r["study"] == "block" and r["status"] == "ok"), key=lambda r: r["wall_time"])
    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    for ax, (key, title) in zip(axes.flat, panels, strict=True):
        for field, style, what in (("hertz_errors", "o-", "against Hertz (E*)"), ("errors", "s--", "against h -> 0")):
            for method in sorted({r["method"] for r in sel}):
                pts = []
                for r in sel:
                    if r["method"] != method:
                        continue
                    e = r["restitution"] - 1.0 if (key, field) == ("restitution", "hertz_errors") else r[field].get(key)
                    if e is not None:
                        pts.append((r["wall_time"], max(abs(e), 1e-8), r["size"] * 1e6, r["cfl"]))
                if not pts:
                    continue
                xs, ys, hs, cfls = zip(*pts, strict=True)
                ax.loglog(xs, ys, style, ms=4, lw=1, label=f"{method}, cfl {cfls[0]:g}, {what}")
                for x, y, h in zip(xs, ys, hs, strict=True):
                    ax.annotate(f"{h:g}", (x, y), fontsize=6, xytext=(2, 2), textcoords="offset points")
        if key in ACCURACY_KEYS:
            ax.axhline(TARGET, color="grey", lw=0.8, ls="--")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("wall time per run (s), 1 rank, set-up included")
        ax.set_ylabel("|relative error|")
        ax.grid(True, which="both", lw=0.3)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=7)
    fig.suptitle(
        "Thesis ball (R 1 cm, 2 m/s, inviscid) on a 3 cm steel block (clamped): error against Hertz with the "
        "combined modulus\nand against the ladder's h -> 0 limit (labels: h in um); dashed: 0.5 %",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.03 + 0.018 * math.ceil(len(labels) / 2), 1, 1))
    path = out / "block.png"
    fig.savefig(path, dpi=110)
    _record(shown, path, fig)
    plt.close(fig)
    return path


def _plot_plastic(rows: list[dict], out: Path, plt, shown: dict | None = None) -> Path:
    """plastic.png: |error| against wall time of the j2 ball's restitution, dent and plastic work: the mesh
    ladder (labels: h in um) and the step ladder (labels: steps per t_H) against their own limits, and the mesh
    ladder against Thornton 1997 (dotted: a model, not a limit)."""
    panels = [(key, title) for key, title, *_ in PLASTIC_QUANTITIES if key in THORNTON_KEYS]
    series = (
        ("plastic_mesh", "errors", "s-", "mesh ladder at {n:g} steps/t_H, against its h -> 0 limit"),
        ("plastic_step", "errors", "o-", "step ladder on {h:g} um, against its dt -> 0 limit"),
        ("plastic_mesh", "thornton_errors", "x:", "mesh ladder against Thornton 1997 (p_y = 1.6 Y: a model)"),
    )
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.2))
    for ax, (key, title) in zip(axes.flat, panels, strict=True):
        for study, field, style, label in series:
            sel = sorted((r for r in rows if r["study"] == study and r["status"] == "ok"), key=lambda r: r["wall_time"])
            pts = [(r["wall_time"], max(abs(r[field][key]), 1e-8), r) for r in sel if r[field].get(key) is not None]
            if not pts:
                continue
            xs, ys, rs = zip(*pts, strict=True)
            ax.loglog(xs, ys, style, ms=4, lw=1, label=label.format(n=rs[0]["steps"], h=rs[0]["size"] * 1e6))
            for x, y, r in pts:
                tag = f"{r['size'] * 1e6:g}" if study == "plastic_mesh" else f"{r['steps']:g}"
                ax.annotate(tag, (x, y), fontsize=6, xytext=(2, 2), textcoords="offset points")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("wall time per run (s), 1 rank, set-up included")
        ax.set_ylabel("|relative error|")
        ax.grid(True, which="both", lw=0.3)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=7)
    fig.suptitle(
        "Elastoplastic thesis ball (scenes/plastic.toml: j2, Y = 2 GPa, 2 m/s, P1): error against wall time "
        "(labels: h in um, or steps per Hertz contact time)",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    path = out / "plastic.png"
    fig.savefig(path, dpi=110)
    _record(shown, path, fig)
    plt.close(fig)
    return path


def _plot_solvers(rows: list[dict], out: Path, plt) -> Path:
    """solvers.png: wall time per run against cfl per KSP, and LCP time against cfl per LCP solver."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    for ax, kind, cost, title in (
        (axes[0], "ksp", "wall_time", "step solver (LCP: tron): wall time per run"),
        (axes[1], "lcp", "lcp_wall_time", "LCP solver (step: LU): LCP wall time per run"),
    ):
        other = "lcp" if kind == "ksp" else "ksp"
        fixed = "tron" if kind == "ksp" else "lu"
        lines = defaultdict(list)
        for r in rows:
            if r["study"] == "solvers" and r[other] == fixed:
                lines[(r["size"], r[kind])].append((r["cfl"], r.get(cost) if r["status"] == "ok" else None))
        for (size, name), pts in sorted(lines.items()):
            pts.sort()
            good = [(c, t) for c, t in pts if t is not None]
            if good:
                (line,) = ax.loglog(
                    *zip(*good, strict=True),
                    "o-" if size == max(k[0] for k in lines) else "s--",
                    ms=4,
                    label=f"{name}, {size * 1e6:g} um",
                )
                bad = [c for c, t in pts if t is None]
                if bad:
                    ax.plot(bad, [min(t for _, t in good)] * len(bad), "X", ms=9, color=line.get_color())
        ax.set_xlabel("cfl = dt c_L / h")
        ax.set_ylabel("s")
        ax.set_title(title + " (X: failed)", fontsize=10)
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / "solvers.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(rows: list[dict], analysis: dict, out: Path, command: str) -> dict[str, Path]:
    """study.csv, study.md, study.json and the plots (rank 0 only)."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "study.csv")
    sections = [
        f"# Error against run time\n\nReproduce: `{command}`",
        "## Runs\n\n" + markdown_table([r for r in rows if r["study"] not in PLASTIC_STUDIES]),
        "## References and observed orders\n\n```\n" + orders_text(analysis) + "\n```",
        "## Chosen settings\n\n```\n" + defaults_text(analysis) + "\n```",
    ]
    block = block_table(rows, analysis)
    if block:
        sections.append("## The thesis ball on a 3 cm steel block: Hertz error under refinement\n\n" + block)
    plastic = plastic_table(rows, analysis)
    if plastic:
        sections.append(
            "## The elastoplastic ball (scenes/plastic.toml): restitution, dent and plastic work under refinement"
            "\n\n" + plastic
        )
    text = "\n\n".join(sections)
    (out / "study.md").write_text(text + "\n")
    slim = [{k: v for k, v in r.items() if k != "scene"} for r in rows]
    (out / "study.json").write_text(
        json.dumps({"command": command, "rows": slim, "analysis": analysis}, indent=1, default=_json_default)
    )
    paths = {"csv": out / "study.csv", "md": out / "study.md", "json": out / "study.json"}
    for p in plot(rows, analysis, out):
        paths[p.stem] = p
    return paths


def _json_default(obj):
    if isinstance(obj, tuple):
        return list(obj)
    return float(obj)


# ------------------------------------------------------------------------------------------------ entry


def run_study(
    plan: Plan = Plan(),
    out: Path = DEFAULT_OUT,
    comm: MPI.Comm = MPI.COMM_WORLD,
    reuse: bool = False,
    warm_up: bool = True,
    command: str = "",
) -> tuple[list[dict], dict]:
    """Run the ladders of `plan`, analyse them and write the outputs into `out`. Collective.

    Returns (rows, analysis): one dict per run (with `errors` against its ladder's reference) and the
    references, orders, chosen defaults and solver choices.
    """
    from ..cli import setup_logging

    setup_logging(quiet=True)
    out = Path(out)
    rows = run_cases(build_cases(plan), out, comm, reuse, warm_up)
    analysis = analyse(rows, plan)
    if comm.rank == 0:
        write_outputs(rows, analysis, out, command)
    return rows, analysis
