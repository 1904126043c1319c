#!/usr/bin/env python3
"""Benchmarks of the 3D model (issue 17, "Performance" and the 1/2/3/4-rank agreement of "Validation").

    scripts/in-env python3 benchmarks/bench_3d.py --part target  [--repeat 3]
    scripts/in-env python3 benchmarks/bench_3d.py --part scaling [--repeat 1] [--size 20e-6] [--steps 30]
    scripts/in-env python3 benchmarks/bench_3d.py --part ranks
    scripts/in-env python3 benchmarks/bench_3d.py --part all

Parts (each case a subprocess `mpirun -n RANKS python3 run.py ...`; 3 and 4 ranks with --oversubscribe):

* target:  the quarter ball (geometry.kinematics = "3d") of scenes/fast.toml at 40 um on 2 ranks, end to end
           (the wall clock of the whole mpirun process, median of --repeat runs) against the issue's 60 s, and its
           contact time against the axisymmetric run at 40 um (scenes/fast.toml as is, 2 ranks) within 1 %; the
           split (phase_wall_times, the "lcp" timer = the active-set part of the loop), CG iterations per solve,
           solves per step.
* scaling: strong scaling of the 3D time loop on 1 and 2 ranks at a large mesh (the quarter ball at --size near
           the contact, --steps steps from first contact), with PETSc's -log_view: KSPSolve, PCApply, MatMult,
           PCSetUp, the reductions and messages; CG iterations per step, the GAMG set-up, memory per rank; and a
           projection to 16 and 64 ranks from the two logs (`projection`).
* ranks:   scenes/coarse.toml in 3D on 1, 2, 3 and 4 ranks: the summaries against the 1-rank one (relative
           differences) and the cells each rank owned.

The machine has 2 cores and is shared: before every timed run the benchmark waits (up to --wait s) until the
1-minute load is below --max-load and the CPU time used by other processes over a 3 s sample is below
--max-others cores; it records the load at the start and the cores other processes used during the run
("others" = the machine's busy CPU time minus this benchmark's children's, over the wall time) and repeats a
run whose "others" exceeded --max-others (up to --retries times). Medians are over the accepted runs.
Output: benchmarks/out/bench_3d/{target,scaling,ranks}.{md,json} and one run folder per case.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "benchmarks" / "out" / "bench_3d"
PHASES = ("mesh", "assembly", "contact_setup", "time_loop", "output")
THREE_D = ['geometry.kinematics="3d"', "output.xdmf=false"]
#: the summary keys compared across rank counts
AGREE_KEYS = ("contact_time", "max_contact_force", "restitution", "max_indentation", "max_contact_radius",
              "energy_initial", "energy_final", "energy_max_rel_increase", "energy_contact_work")
#: keys that are round-off measures themselves (a relative energy increase of 1e-14): compared as |a - b|
ABSOLUTE_KEYS = ("energy_max_rel_increase",)
#: the -log_view events the scaling part reads
EVENTS = ("KSPSolve", "PCApply", "MatMult", "MatSolve", "PCSetUp", "PCSetUp_GAMG+", "VecTDot", "VecNorm", "VecDot",
          "VecScatterEnd", "MatMultAdd", "MatMultTranspose", "MatResidual")
TARGET_WALL = 60.0  # s, the end-to-end target on 2 ranks
TARGET_CONTACT_TIME = 0.01  # relative, the quarter model's contact time against the axisymmetric run's

# -- the child: run.py, recording the partition ----------------------------------------------------------------


def child(argv: list[str]) -> int:
    """Run `run.py ARGV` in this process and write OUT/partition.json: the cells, dofs and contact candidates
    each rank owned (ImpactSimulation.build wrapped here; no package code changed). Collective."""
    sys.path.insert(0, str(REPO))
    from mpi4py import MPI

    from impact_fenicsx.cli import main
    from impact_fenicsx.run import simulation

    comm = MPI.COMM_WORLD
    seen: dict = {}
    build = simulation.ImpactSimulation.build

    def recording_build(self):
        build(self)
        tdim = self.msh.topology.dim
        cells = self.msh.topology.index_map(tdim)
        dofs = self.V.dofmap.index_map
        seen.update(
            cells_owned=comm.allgather(int(cells.size_local)),
            cells_ghost=comm.allgather(int(cells.num_ghosts)),
            dofs_owned=comm.allgather(int(dofs.size_local * self.V.dofmap.index_map_bs)),
            candidates_owned=comm.allgather(int(len(self.cand.local_dofs))),
        )

    simulation.ImpactSimulation.build = recording_build
    code = main(argv)
    out = Path(argv[argv.index("--out") + 1])
    if comm.rank == 0 and seen and out.exists():
        (out / "partition.json").write_text(json.dumps(seen))
    return code


# -- the machine's load ---------------------------------------------------------------------------------------


def _busy_seconds() -> float:
    """The machine's busy CPU seconds since boot (all cores: /proc/stat minus idle and iowait)."""
    fields = [float(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    hz = os.sysconf("SC_CLK_TCK")
    return (sum(fields[:8]) - fields[3] - fields[4]) / hz


def _children_seconds() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def busy_cores(seconds: float = 3.0) -> float:
    """Cores in use by other processes, sampled over `seconds` (this process sleeps meanwhile)."""
    b0, c0 = _busy_seconds(), _children_seconds()
    time.sleep(seconds)
    return max(0.0, (_busy_seconds() - b0) - (_children_seconds() - c0)) / seconds


def wait_quiet(max_load: float, max_others: float, wait: float) -> tuple[float, float]:
    """Wait up to `wait` s for a quiet machine (1-minute load < max_load and other processes using less than
    max_others cores); returns (load, others) at the start, quiet or not."""
    t0 = time.monotonic()
    while True:
        others = busy_cores()
        load = os.getloadavg()[0]
        if (load < max_load and others < max_others) or time.monotonic() - t0 > wait:
            return load, others
        time.sleep(5.0)


# -- one case --------------------------------------------------------------------------------------------------


def command(scene: str, sets: list[str], ranks: int, folder: Path, wrapped: bool) -> list[str]:
    """The command line of one case (the child wrapper when `wrapped`, else run.py itself)."""
    exe = [sys.executable, str(Path(__file__).resolve()), "--child", "--"] if wrapped else \
        [sys.executable, str(REPO / "run.py")]
    args = [scene, *[a for s in sets for a in ("--set", s)], "--out", str(folder), "--force", "--quiet"]
    mpi = ["mpirun", "-n", str(ranks)] + (["--oversubscribe"] if ranks > (os.cpu_count() or 1) else [])
    return [*mpi, *exe, *args]


def shown(scene: str, sets: list[str], ranks: int, folder: Path, petsc_log: Path | None = None) -> str:
    """The command that reproduces a case, as a user types it."""
    env = f'PETSC_OPTIONS="-log_view :{_rel(petsc_log)}" ' if petsc_log else ""
    over = " --oversubscribe" if ranks > (os.cpu_count() or 1) else ""
    sets_ = " ".join(f"--set '{s}'" if '"' in s else f"--set {s}" for s in sets)
    return f"{env}scripts/in-env mpirun -n {ranks}{over} python3 run.py {scene} {sets_} --out {_rel(folder)} " \
           "--force --quiet"


def _rel(p: Path) -> str:
    try:
        return str(Path(p).resolve().relative_to(REPO))
    except ValueError:
        return str(p)


def run_case(label: str, scene: str, sets: list[str], ranks: int, folder: Path, args, petsc_log: bool = False,
             wrapped: bool = False, timed: bool = True) -> dict:
    """One run in a subprocess: wall clock, load, the summary's numbers, the partition and the parsed log."""
    log_path = folder.with_suffix(".log_view.txt") if petsc_log else None
    env = {k: v for k, v in os.environ.items() if not k.startswith("PMIX_")}
    if log_path is not None:
        env["PETSC_OPTIONS"] = (env.get("PETSC_OPTIONS", "") + f" -log_view :{log_path}").strip()
    for attempt in range(1 + (args.retries if timed else 0)):
        load, others0 = wait_quiet(args.max_load, args.max_others, args.wait) if timed else (os.getloadavg()[0], 0)
        b0, c0 = _busy_seconds(), _children_seconds()
        t0 = time.perf_counter()
        proc = subprocess.run(command(scene, sets, ranks, folder, wrapped), cwd=REPO, capture_output=True,
                              text=True, env=env)
        wall = time.perf_counter() - t0
        mine = _children_seconds() - c0
        others = max(0.0, (_busy_seconds() - b0) - mine) / wall
        if not timed or others <= args.max_others or proc.returncode != 0:
            break
        print(f"  {label}: other processes used {others:.2f} cores during the run: again", flush=True)
    row = {"label": label, "ranks": ranks, "wall": wall, "load": load, "others_before": others0, "others": others,
           "cpu": mine, "attempts": attempt + 1, "returncode": proc.returncode,
           "command": shown(scene, sets, ranks, folder, log_path)}
    if proc.returncode != 0 or not (folder / "summary.json").exists():
        row["error"] = " ".join((proc.stderr or proc.stdout).strip().splitlines()[-3:])[:300]
        return row
    s = json.loads((folder / "summary.json").read_text())
    row["summary"] = {k: s.get(k) for k in (
        *AGREE_KEYS, "dofs", "ndofs", "ncandidates", "nsteps", "linear_solves", "ksp_iterations",
        "ksp_iterations_per_solve", "pc_setup_wall_time", "phase_wall_times", "lcp_wall_time", "wall_time",
        "peak_memory_mb", "end_reason", "kinematics", "symmetry", "lcp_iterations", "lcp_solves", "step_solver",
        "worst_ksp_residual", "worst_lcp_residual")}
    if (folder / "partition.json").exists():
        row["partition"] = json.loads((folder / "partition.json").read_text())
    if log_path is not None and log_path.exists():
        row["log"] = parse_log_view(log_path.read_text())
    return row


# -- PETSc's -log_view -----------------------------------------------------------------------------------------

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def parse_log_view(text: str) -> dict:
    """The totals and the events of the main stage of a PETSc -log_view text (PETSc 3.22 layout).

    Returns {"totals": {time, flops, messages, message_bytes, reductions}, "latency": {barrier, send},
    "events": {name: {count, count_ratio, time, time_ratio, flops, flops_ratio, messages, avg_length,
    reductions}}}: time is the maximum over ranks (s), flops the maximum over ranks, messages the total over
    ranks with their average length (bytes), reductions the count."""
    totals, latency, events = {}, {}, {}
    head = {"Time (sec):": "time", "Flops:": "flops", "MPI Msg Count:": "messages",
            "MPI Messages:": "messages", "MPI Msg Len (bytes):": "message_bytes",
            "MPI Message Lengths:": "message_bytes", "MPI Reductions:": "reductions"}
    for line in text.splitlines():
        for key, name in head.items():
            if line.startswith(key):
                nums = re.findall(_NUM, line[len(key):])
                # Max, Max/Min, Avg, Total: the total where given (messages, lengths), else the max
                totals[name] = float(nums[3]) if len(nums) >= 4 and name in ("messages", "message_bytes") \
                    else float(nums[0])
        m = re.match(r"Average time for (MPI_Barrier|zero size MPI_Send)\(\):\s*(" + _NUM + ")", line)
        if m:
            latency["barrier" if "Barrier" in m.group(1) else "send"] = float(m.group(2))
        tokens = line.split()
        if len(tokens) >= 21 and all(re.fullmatch(_NUM, t) for t in tokens[-20:]) \
                and not re.fullmatch(_NUM, tokens[0]):
            name = " ".join(tokens[:-20])
            v = [float(t) for t in tokens[-20:]]
            if name not in events:  # the main stage comes first
                events[name] = {"count": v[0], "count_ratio": v[1], "time": v[2], "time_ratio": v[3],
                                "flops": v[4], "flops_ratio": v[5], "messages": v[6], "avg_length": v[7],
                                "reductions": v[8]}
    return {"totals": totals, "latency": latency, "events": events}


def event(log: dict, name: str, key: str = "time") -> float:
    """One number of one event of a parsed log (0 when the event is absent)."""
    return float(log["events"].get(name, {}).get(key, 0.0))


# -- tables ----------------------------------------------------------------------------------------------------


def markdown_table(headers: list[str], rows: list[list]) -> str:
    """A Markdown table; floats as given (format them before), None as an empty cell."""
    def cell(x):
        return "" if x is None else str(x)

    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(cell(x) for x in r) + " |" for r in rows]
    return "\n".join(lines)


def rel_diff(a: float | None, b: float | None) -> float | None:
    """|a - b| / max(|a|, |b|) (0 for two zeros, None if either is missing)."""
    if a is None or b is None:
        return None
    scale = max(abs(a), abs(b))
    return 0.0 if scale == 0.0 else abs(a - b) / scale


def median_row(rows: list[dict]) -> dict:
    """The run with the median wall time of repeated runs (the upper median of an even count)."""
    ok = sorted((r for r in rows if "error" not in r), key=lambda r: r["wall"])
    return ok[len(ok) // 2] if ok else rows[0]


def _f(x, fmt):
    return "" if x is None else format(x, fmt)


def _mem(r):
    return "/".join(f"{m:.0f}" for m in r["summary"]["peak_memory_mb"])


def split_table(rows: list[dict]) -> str:
    """Wall, phases, the active-set part, CG iterations, solves per step, memory of each case."""
    headers = ["case", "ranks", "dofs", "wall s (median)", "walls s", "run s", *[f"{p} s" for p in PHASES],
               "lcp s", "steps", "CG its/solve", "solves/step", "GAMG set-up s", "t_c us", "F kN", "COR",
               "peak MB/rank", "load", "others"]
    out = []
    for label, ranks in dict.fromkeys((r["label"], r["ranks"]) for r in rows):
        group = [r for r in rows if r["label"] == label and r["ranks"] == ranks]
        r = median_row(group)
        if "error" in r:
            out.append([label, r["ranks"], f"failed: {r['error']}"] + [None] * (len(headers) - 3))
            continue
        s = r["summary"]
        ph = s["phase_wall_times"]
        out.append([label, r["ranks"], s["dofs"], f"{r['wall']:.2f}",
                    ", ".join(f"{g['wall']:.1f}" for g in group if "error" not in g), f"{s['wall_time']:.2f}",
                    *[f"{ph[p]:.2f}" for p in PHASES], _f(s["lcp_wall_time"], ".2f"), s["nsteps"],
                    _f(s["ksp_iterations_per_solve"], ".1f"),
                    _f(s["linear_solves"] / s["nsteps"] if s["linear_solves"] else None, ".2f"),
                    _f(s["pc_setup_wall_time"], ".2f"),
                    _f(s["contact_time"] * 1e6 if s["contact_time"] else None, ".4f"),
                    _f(s["max_contact_force"] * 1e-3, ".4f"), _f(s["restitution"], ".5f"), _mem(r),
                    f"{r['load']:.2f}", f"{r['others']:.2f}"])
    return markdown_table(headers, out)


# -- part 1: the target ----------------------------------------------------------------------------------------


def part_target(args) -> str:
    folder = args.out / "target"
    rows = []
    for i in range(args.repeat):
        rows.append(run_case("quarter 3D, 40 um", "scenes/fast.toml", THREE_D, 2, folder / f"q40-{i}", args))
        print(f"  quarter 40 um run {i + 1}: {rows[-1]['wall']:.1f} s (load {rows[-1]['load']:.2f}, others "
              f"{rows[-1]['others']:.2f})", flush=True)
    ax = run_case("axisymmetric, 40 um", "scenes/fast.toml", ["output.xdmf=false"], 2, folder / "ax40", args)
    rows.append(ax)
    text = target_text(rows)
    _write(args.out, "target", text, rows)
    return text


def target_text(rows: list[dict]) -> str:
    q = median_row([r for r in rows if r["label"].startswith("quarter")])
    ax = next(r for r in rows if r["label"].startswith("axisymmetric"))
    lines = ["## Target: the quarter ball at 40 um on 2 ranks", "", split_table(rows), ""]
    if "error" not in q and "error" not in ax:
        tq, ta = q["summary"]["contact_time"], ax["summary"]["contact_time"]
        dt = (tq / ta - 1.0) if tq and ta else None
        df = q["summary"]["max_contact_force"] / ax["summary"]["max_contact_force"] - 1.0
        loop = q["summary"]["phase_wall_times"]["time_loop"]
        lines += [
            f"End to end (median of {sum(1 for r in rows if r['label'] == q['label'])}): {q['wall']:.1f} s "
            f"against the target {TARGET_WALL:g} s ({'met' if q['wall'] <= TARGET_WALL else 'NOT met'}).",
            f"Contact time {tq * 1e6:.4f} us against the axisymmetric {ta * 1e6:.4f} us: {dt * 100:+.3f} % "
            f"(target within {TARGET_CONTACT_TIME * 100:g} %: {'met' if abs(dt) <= TARGET_CONTACT_TIME else 'NOT met'}); "
            f"peak force {df * 100:+.3f} %.",
            f"Time loop {loop:.2f} s, of which the active set (lcp timer) {q['summary']['lcp_wall_time']:.2f} s "
            f"({q['summary']['lcp_wall_time'] / loop * 100:.0f} %); start-up and the rest "
            f"{q['wall'] - q['summary']['wall_time']:.2f} s outside run_scene.",
        ]
    lines += ["", "Commands:", "", *sorted({f"    {r['command']}" for r in rows})]
    return "\n".join(lines)


# -- part 2: strong scaling ------------------------------------------------------------------------------------


def scaling_sets(size: float, steps: int, symmetry: str) -> list[str]:
    """The scene overrides of the scaling run: `steps` steps from first contact at `size` near the contact."""
    return [*THREE_D, f'geometry.symmetry="{symmetry}"', f"mesh.size_contact={size:g}", f"time.max_steps={steps}"]


def part_scaling(args) -> str:
    folder = args.out / "scaling"
    sets = scaling_sets(args.size, args.steps, args.symmetry)
    rows = []
    for ranks in (1, 2):
        for i in range(args.repeat):
            rows.append(run_case(f"scaling {args.symmetry} {args.size * 1e6:g} um", "scenes/fast.toml", sets,
                                 ranks, folder / f"n{ranks}-{i}", args, petsc_log=True, wrapped=True))
            print(f"  scaling n={ranks} run {i + 1}: {rows[-1]['wall']:.1f} s (load {rows[-1]['load']:.2f}, "
                  f"others {rows[-1]['others']:.2f}) {rows[-1].get('error', '')}", flush=True)
    text = scaling_text(rows)
    _write(args.out, "scaling", text, rows)
    return text


def log_table(by: dict[int, dict]) -> str:
    """The -log_view events of the 1- and 2-rank runs side by side (times are the maximum over ranks)."""
    headers = ["event", *[f"{p} rank(s): count / s / Gflop / msgs / reductions" for p in by], "speed-up"]
    rows = []
    for name in EVENTS:
        cells = []
        for p, r in by.items():
            e = r["log"]["events"].get(name)
            cells.append("" if e is None else f"{e['count']:.0f} / {e['time']:.3f} / {e['flops'] * 1e-9:.2f} / "
                                              f"{e['messages']:.3g} / {e['reductions']:.3g}")
        ps = sorted(by)
        t1, t2 = (event(by[p]["log"], name) for p in ps[:2]) if len(ps) >= 2 else (0, 0)
        rows.append([name, *cells, _f(t1 / t2 if t2 else None, ".2f")])
    return markdown_table(headers, rows)


def scaling_text(rows: list[dict]) -> str:
    by = {}
    for ranks in (1, 2):
        group = [r for r in rows if r["ranks"] == ranks]
        if group:
            by[ranks] = median_row(group)
    lines = ["## Strong scaling of the 3D time loop", "", split_table(rows), ""]
    good = {p: r for p, r in by.items() if "error" not in r and "log" in r}
    if len(good) == 2:
        r1, r2 = good[1], good[2]
        s1, s2 = r1["summary"], r2["summary"]
        k1, k2 = event(r1["log"], "KSPSolve"), event(r2["log"], "KSPSolve")
        l1, l2 = s1["phase_wall_times"]["time_loop"], s2["phase_wall_times"]["time_loop"]
        lines += [
            f"Speed-up 1 -> 2 ranks: time loop {l1 / l2:.2f} ({l1:.2f} -> {l2:.2f} s), KSPSolve {k1 / k2:.2f} "
            f"({k1:.2f} -> {k2:.2f} s), whole process {r1['wall'] / r2['wall']:.2f}; the issue asks >= 1.7 for the "
            "step solve.",
            f"CG iterations per step {s1['ksp_iterations'] / s1['nsteps']:.1f} (1 rank) and "
            f"{s2['ksp_iterations'] / s2['nsteps']:.1f} (2 ranks); per solve {s1['ksp_iterations_per_solve']:.1f} "
            f"and {s2['ksp_iterations_per_solve']:.1f}; GAMG set-up (PCSetUp) {event(r1['log'], 'PCSetUp'):.2f} s "
            f"and {event(r2['log'], 'PCSetUp'):.2f} s; peak memory per rank {_mem(r1)} MB and {_mem(r2)} MB.",
        ]
        if "partition" in r2:
            lines.append(f"Cells owned per rank on 2 ranks: {r2['partition']['cells_owned']} (ghosts "
                         f"{r2['partition']['cells_ghost']}); contact candidates owned "
                         f"{r2['partition']['candidates_owned']} of {s2['ncandidates']}.")
        lines += ["", "PETSc -log_view (main stage; time = the maximum over ranks):", "", log_table(good), "",
                  *projection_text(r1, r2)]
    lines += ["", "Commands:", "", *sorted({f"    {r['command']}" for r in rows})]
    return "\n".join(lines)


#: the neighbours of one part of a 3D mesh partition (graph partitioners give 6 to 14 on 16 to 64 parts): an
#: assumption of the projection, not a measurement
NEIGHBOURS = {1: 0, 2: 1, 16: 6, 64: 10}
#: seconds per message and per stage of a tree Allreduce (an assumption: 2 us, an InfiniBand-class network; the
#: 2-rank log's zero-size MPI_Send on this shared VM is printed beside it)
LATENCY = 2.0e-6
#: bytes per second of one link (an assumption: 10 GB/s, a shared-memory node or a 100 Gb/s network)
BANDWIDTH = 1.0e10


def projection(r1: dict, r2: dict, ranks: tuple[int, ...] = (1, 2, 16, 64), latency: float | None = None) -> list[dict]:
    """The time loop at p ranks from the 1- and 2-rank -log_view of the same problem (a model, see below).

    Per CG iteration: the work w = (KSPSolve_1 - MatSolve_1) / its_1 spread over p ranks (MatMult flops
    scale as 1/p at a fixed problem), plus the GAMG coarse solve c = MatSolve_1 / its_1 (the coarsest grid is
    solved on one rank, redundantly: it does not shrink), plus r reductions (measured per iteration at 2 ranks)
    of latency lat * log2(p) each (a tree Allreduce), plus the halo messages m (per rank per iteration at
    2 ranks) times the neighbours of a part, plus their bytes over BANDWIDTH (the cut surface per rank shrinks
    as (2/p)^(2/3)). Per solve: the contact's replicated candidate values, 2 Allreduce of n_c doubles and one
    norm. The rest of the loop (right-hand sides, state updates: time_loop - KSPSolve at 1 rank) scales as 1/p.
    lat defaults to LATENCY."""
    l1, l2 = r1["log"], r2["log"]
    s1, s2 = r1["summary"], r2["summary"]
    its1, its2 = s1["ksp_iterations"], s2["ksp_iterations"]
    solves = s1["linear_solves"]
    lat = LATENCY if latency is None else latency
    coarse = event(l1, "MatSolve") / its1
    work = (event(l1, "KSPSolve") - event(l1, "MatSolve")) / its1
    red = event(l2, "KSPSolve", "reductions") / its2
    msgs = event(l2, "KSPSolve", "messages") / its2 / 2.0  # per rank per iteration
    bytes_ = msgs * event(l2, "KSPSolve", "avg_length")
    rest = s1["phase_wall_times"]["time_loop"] - event(l1, "KSPSolve")
    n_c = s1["ncandidates"] or 0
    out = []
    for p in ranks:
        hops = math.log2(p) if p > 1 else 0.0
        nb = NEIGHBOURS.get(p, min(p - 1, 10))
        t_work = work / p
        t_red = red * lat * hops
        t_halo = (msgs * nb * lat + bytes_ * nb * (2.0 / p) ** (2.0 / 3.0) / BANDWIDTH) if p > 1 else 0.0
        per_it = t_work + coarse + t_red + t_halo
        contact = (3 * lat * hops + 2 * 8 * n_c * hops / BANDWIDTH) if p > 1 else 0.0
        loop = its1 * per_it + solves * contact + rest / p
        out.append({"ranks": p, "work_ms": t_work * 1e3, "coarse_ms": coarse * 1e3, "reductions_ms": t_red * 1e3,
                    "halo_ms": t_halo * 1e3, "per_iteration_ms": per_it * 1e3, "contact_per_solve_ms": contact * 1e3,
                    "time_loop": loop, "dofs_per_rank": s1["dofs"] / p,
                    "speedup": None, "efficiency": None, "reductions_per_iteration": red,
                    "messages_per_iteration": msgs, "latency": lat})
    base = out[0]["time_loop"]
    for row in out:
        row["speedup"] = base / row["time_loop"]
        row["efficiency"] = row["speedup"] / row["ranks"]
    return out


def projection_text(r1: dict, r2: dict) -> list[str]:
    rows = projection(r1, r2)
    measured2 = r2["summary"]["phase_wall_times"]["time_loop"]
    table = markdown_table(
        ["ranks", "dofs/rank", "work ms/it", "coarse ms/it", "reductions ms/it", "halo ms/it", "ms/it",
         "contact ms/solve", "time loop s", "speed-up", "efficiency"],
        [[p["ranks"], f"{p['dofs_per_rank']:.0f}", f"{p['work_ms']:.3f}", f"{p['coarse_ms']:.3f}",
          f"{p['reductions_ms']:.3f}", f"{p['halo_ms']:.3f}", f"{p['per_iteration_ms']:.3f}",
          f"{p['contact_per_solve_ms']:.3f}", f"{p['time_loop']:.2f}", f"{p['speedup']:.1f}",
          f"{p['efficiency']:.2f}"] for p in rows])
    r = rows[0]
    two = next(p for p in rows if p["ranks"] == 2)
    return [
        "Projection (benchmarks/bench_3d.py `projection`: the 1-rank log's work per CG iteration over p, the coarse "
        f"solve constant, {r['reductions_per_iteration']:.2f} reductions per CG iteration (2-rank log) at "
        f"{r['latency'] * 1e6:.2f} us (assumed; the 2-rank log's zero-size MPI_Send on this machine: "
        f"{r2['log']['latency'].get('send', float('nan')) * 1e6:.2f} us) x log2 p, {r['messages_per_iteration']:.1f} halo messages per rank per "
        f"iteration times the neighbours {NEIGHBOURS} (assumed), {BANDWIDTH / 1e9:g} GB/s (assumed)):",
        "", table, "",
        f"The model's 2-rank time loop {two['time_loop']:.2f} s against the measured {measured2:.2f} s.",
    ]


# -- part 3: the rank counts agree -----------------------------------------------------------------------------


def part_ranks(args) -> str:
    folder = args.out / "ranks"
    rows = []
    for ranks in args.rank_counts:
        rows.append(run_case("coarse 3D", "scenes/coarse.toml", THREE_D, ranks, folder / f"n{ranks}", args,
                             wrapped=True, timed=False))
        print(f"  coarse 3D on {ranks} rank(s): {rows[-1]['wall']:.1f} s {rows[-1].get('error', '')}", flush=True)
    text = ranks_text(rows)
    _write(args.out, "ranks", text, rows)
    return text


def agreement(rows: list[dict], keys=AGREE_KEYS) -> list[list]:
    """Per rank count: each key's relative difference to the first row's summary (the 1-rank run)."""
    base = rows[0]["summary"]
    out = []
    for r in rows:
        if "error" in r:
            out.append([r["ranks"], f"failed: {r['error']}"] + [None] * len(keys))
            continue
        diffs = [abs(r["summary"][k] - base[k]) if k in ABSOLUTE_KEYS and r["summary"].get(k) is not None
                 and base.get(k) is not None else rel_diff(r["summary"].get(k), base.get(k)) for k in keys]
        out.append([r["ranks"], *[_f(d, ".1e") for d in diffs]])
    return out


def ranks_text(rows: list[dict]) -> str:
    ok = [r for r in rows if "error" not in r]
    base = rows[0]
    lines = ["## 1, 2, 3 and 4 ranks (3 and 4 oversubscribed on 2 cores)", "",
             "Relative differences to the 1-rank summary (" + ", ".join(ABSOLUTE_KEYS) + ": the absolute "
             "difference, the key being a relative round-off measure itself):", "",
             markdown_table(["ranks", *AGREE_KEYS], agreement(rows)), ""]
    if "error" not in base:
        s = base["summary"]
        lines += [f"1-rank values: " + ", ".join(f"{k} = {s[k]:.9g}" for k in AGREE_KEYS if s.get(k) is not None),
                  ""]
    part = [[r["ranks"], "/".join(map(str, r["partition"]["cells_owned"])),
             "/".join(map(str, r["partition"]["cells_ghost"])), "/".join(map(str, r["partition"]["dofs_owned"])),
             "/".join(map(str, r["partition"]["candidates_owned"])), r["summary"]["nsteps"],
             r["summary"]["linear_solves"], r["summary"]["ksp_iterations"], f"{r['wall']:.1f}"]
            for r in ok if "partition" in r]
    lines += ["The partition (cells, ghost cells, dofs and contact candidates owned by each rank) and the work:", "",
              markdown_table(["ranks", "cells owned", "ghost cells", "dofs owned", "candidates owned", "steps",
                              "solves", "CG its", "wall s"], part),
              "", "Commands:", "", *sorted({f"    {r['command']}" for r in rows})]
    return "\n".join(lines)


# -- main ------------------------------------------------------------------------------------------------------


def _write(out: Path, name: str, text: str, rows: list[dict]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    (out / f"{name}.md").write_text(f"<!-- benchmarks/bench_3d.py --part {name}, {stamp} -->\n{text}\n")
    (out / f"{name}.json").write_text(json.dumps(rows, indent=1, default=str))


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--child"]:
        return child(argv[2:] if argv[1:2] == ["--"] else argv[1:])
    p = argparse.ArgumentParser(description="Benchmarks of the 3D model (see the module docstring).")
    p.add_argument("--part", choices=("target", "scaling", "ranks", "all"), default="all")
    p.add_argument("--repeat", type=int, default=3, help="timed runs per case (median); scaling: default 1")
    p.add_argument("--size", type=float, default=20e-6, help="scaling: mesh.size_contact (m)")
    p.add_argument("--steps", type=int, default=30, help="scaling: time.max_steps")
    p.add_argument("--symmetry", default="quarter", choices=("quarter", "half", "none"), help="scaling: model")
    p.add_argument("--rank-counts", default="1,2,3,4", help="ranks: comma list of rank counts")
    p.add_argument("--max-load", type=float, default=1.2, help="wait for a 1-minute load below this")
    p.add_argument("--max-others", type=float, default=0.3, help="cores other processes may use during a run")
    p.add_argument("--wait", type=float, default=600.0, help="longest wait for a quiet machine (s)")
    p.add_argument("--retries", type=int, default=2, help="re-runs of a run disturbed by other processes")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args(argv)
    args.rank_counts = [int(x) for x in args.rank_counts.split(",")]
    args.out.mkdir(parents=True, exist_ok=True)
    parts = ("target", "scaling", "ranks") if args.part == "all" else (args.part,)
    texts = []
    for part in parts:
        if part == "scaling" and "--repeat" not in " ".join(argv):
            args.repeat = 1
        texts.append({"target": part_target, "scaling": part_scaling, "ranks": part_ranks}[part](args))
        print(texts[-1], flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
