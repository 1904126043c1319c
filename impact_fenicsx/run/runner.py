"""One run from start to end: the run folder, the simulation, its monitors and outputs, checkpoints, the
summary, and every way a run can end (finished, interrupted, failed on one rank or on all).

    summary = run_scene(scene, out, comm)

On SIGINT/SIGTERM the step is finished, a checkpoint is written, the XDMF files are closed and Interrupted is
raised (all ranks agree on it in one Allreduce a step). On any error the partial history and error.txt are
written, no summary.json, and the exception is raised again on every rank; an error on some ranks only ends
the whole job (impact_fenicsx/parallel.py). PETSc objects are destroyed, files closed and the PETSc options set for the
run removed on every exit path, set-up included. Collective.
"""

from __future__ import annotations

import logging
import os
import resource
import signal
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from ..errors import CheckpointError
from ..files import atomic_write_text, write_csv, write_json
from ..parallel import ErrorSettlement, on_rank0
from .checkpoint import load_checkpoint, save_checkpoint
from .outputs import RUN_FILES, FieldWriter, has_frames_after, prepare_run_dir
from .timing import PHASES, Timers

log = logging.getLogger("impact_fenicsx")


class Interrupted(RuntimeError):
    """The run was stopped by SIGINT/SIGTERM after writing a checkpoint."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = signum


class StopControl:
    """SIGINT/SIGTERM on any rank and periodic checkpoints, agreed by all ranks with one Allreduce a step."""

    def __init__(self, comm: MPI.Comm, every_steps: int | None, every_seconds: float | None):
        self.comm = comm
        self.every_steps, self.every_seconds = every_steps, every_seconds
        self.signum = 0
        self.last = time.perf_counter()
        self._flags = np.zeros(2, dtype=np.int64)
        self._out = np.zeros(2, dtype=np.int64)
        self._previous = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handler)

    def _handler(self, signum, frame):
        self.signum = signum

    def poll(self, step: int) -> tuple[int, bool]:
        """(signal number or 0, checkpoint due). Collective."""
        due = self.every_steps is not None and step % self.every_steps == 0
        if self.every_seconds is not None and time.perf_counter() - self.last >= self.every_seconds:
            due = True
        self._flags[:] = (self.signum, int(due))
        self.comm.Allreduce(self._flags, self._out, op=MPI.MAX)
        if self._out[1]:
            self.last = time.perf_counter()
        return int(self._out[0]), bool(self._out[1])

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def describe(sim) -> None:
    """The set-up and the time-step advice, printed before stepping (rank 0)."""
    p, sc = sim.plan, sim.scene
    log.info("model: %s%s (%s)", sim.kinematics,
             f", {sim.symmetry} ball" if sim.symmetry else "", sc.kinematics_reason)
    if sim.kinematics == "3d":
        log.info("step solver: %s", sim.solver.describe())
    log.info("mesh: %d dofs, %d contact candidates out to r = %.3e m, refined to %.3e m within %.3e m%s",
             sim.ndofs, sim.pair.n, sim.cand.r[-1], sc.mesh.size_contact, p.refine_radius,
             " (generated)" if sim.mesh_generated else " (cached)")
    log.info("time step: dt = %.4e s = %.3g x the CFL step h/c_L = %.4e s (scheme %s)",
             p.dt, p.dt / p.cfl_step, p.cfl_step, sim.scheme.name)
    if p.hertz:
        log.info("Hertz: contact time %.4e s (%d steps of dt), peak force %.4e N, contact radius %.4e m",
                 p.hertz["contact_time"], round(p.hertz["contact_time"] / p.dt), p.hertz["max_contact_force"],
                 p.hertz["max_contact_radius"])
    for w in sim.warnings:
        log.warning("warning: %s", w)


def run_contribution(timers: Timers, t_start: float, comm: MPI.Comm, resume: bool, scene) -> dict:
    """The run's own part of summary.json: wall times, memory, the resolved scene."""
    return {
        "phase_wall_times": {k: timers[k] for k in PHASES},
        "lcp_wall_time": timers["lcp"],
        "wall_time": time.perf_counter() - t_start,
        # peak resident memory of the process, per rank (MB; the high-water mark since the process started)
        "peak_memory_mb": comm.allgather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0),
        "resumed": resume,
        "scene": scene.to_dict(),
    }


def build_summary(*parts: dict) -> dict:
    """summary.json from the components' contributions (simulation, monitors, run), in that order; a key
    given twice is a bug."""
    out: dict = {}
    for part in parts:
        clash = set(out) & set(part)
        if clash:
            raise AssertionError(f"summary keys given twice: {sorted(clash)}")
        out.update(part)
    return out


#: The XDMF file of each body, and the cell fields of a plastic body (cell means of its quadrature points).
FIELD_FILES = {"ball": "fields", "floor": "floor"}
PLASTIC_CELL_FIELDS = ("equivalent_plastic_strain", "von_mises")


def _field_writer(sim, body, out: Path, resume: bool) -> FieldWriter:
    """The writer of a body's XDMF file (fields.xdmf for the ball, floor.xdmf for the floor; no file opened
    yet: the first frame opens it). Collective."""
    stem = FIELD_FILES[body.name]
    path = out / f"{stem}.xdmf"
    resume_append = resume
    if resume and has_frames_after(path, sim.state.t, sim.comm):
        # the run died after its last checkpoint: continue in a new file rather than clash with the frames
        # written past it
        path = out / f"{stem}.resumed-{sim.state.k}.xdmf"
        msg = f"{out / (stem + '.xdmf')} has frames after the checkpoint; the fields continue in {path.name}"
        log.warning("warning: %s", msg)
        sim.warnings.append(msg)
        resume_append = False
    cells = PLASTIC_CELL_FIELDS if body.plastic is not None else ()
    return FieldWriter(path, body.msh, body.V, append=resume_append, cell_names=cells)


def _write_frame(writers, t: float) -> None:
    """One frame of every body: displacement, velocity, and the plastic cell fields. Collective."""
    for body, writer in writers:
        cells = None
        if body.plastic is not None:
            field = body.plastic
            cells = {"equivalent_plastic_strain": field.cell_average(field.alpha),
                     "von_mises": field.cell_average(field.von_mises())}
        writer.write(t, cells=cells, displacement=body.scheme.u, velocity=body.scheme.v)


def _record_failure(out: Path, comm: MPI.Comm, history_columns, history, exc: BaseException) -> None:
    """Best effort on rank 0 after a failure every rank shares: no stale summary, the partial history and
    error.txt. Never raises (the disk may be what failed: the run's own error is the one to report), and
    communicates with no other rank."""
    if comm.rank != 0:
        return
    for stale in ("summary.json", "history.csv"):  # never leave an older run's valid-looking summary
        try:
            (out / stale).unlink(missing_ok=True)
        except OSError:
            pass
    try:  # write_csv raises OutputError
        write_csv(out / "history.partial.csv", history_columns, history)
    except Exception:  # noqa: BLE001 -- best effort, see above
        pass
    if not isinstance(exc, Interrupted):
        try:
            (out / "error.txt").write_text(f"{type(exc).__name__}: {exc}\n")
        except OSError:
            pass


def run_scene(scene, out: Path, comm: MPI.Comm = MPI.COMM_WORLD, force: bool = False,
              quiet: bool = False, resume: bool = False) -> dict:
    """Run one scene into the folder `out` and return its summary. Collective.

    With `resume`, continue from out/checkpoint.
    """
    from .monitors import ContactPatchMonitor, PlasticityMonitor, Progress, StressMonitor
    from .simulation import HISTORY_COLUMNS, ImpactSimulation

    t_start = time.perf_counter()
    out = Path(out)
    timers = Timers()
    settlement = ErrorSettlement(comm)
    sim = None
    writers: list = []  # (body, FieldWriter)
    monitors: dict = {}  # name -> monitor (observe, state, restore, finish, destroy)
    stop = StopControl(comm, scene.output.checkpoint_steps, scene.output.checkpoint_seconds)
    prepared = False
    try:
        if resume:
            if not (out / "checkpoint" / "meta.json").exists():
                raise CheckpointError(f"no checkpoint in {out} (expected {out / 'checkpoint' / 'meta.json'})")
        else:
            out = prepare_run_dir(out, force, comm)
            on_rank0(comm, atomic_write_text, out / "scene.toml", scene.to_toml())
        prepared = True
        sim = ImpactSimulation(scene, comm, timers, build=False)
        sim.build()
        extra = {}
        if resume:
            extra = load_checkpoint(sim, out)  # the monitors' states, every file checked
            log.info("resumed from %s at step %d (t = %.4e s)", out / "checkpoint", sim.state.k, sim.state.t)
        describe(sim)
        if scene.output.xdmf:
            with timers.phase("output"):
                for body in sim.bodies:  # held before any file work: closed on every path
                    writers.append((body, _field_writer(sim, body, out, resume)))
                if not writers[0][1].append:  # a new file starts with the initial state
                    _write_frame(writers, 0.0)
        if scene.stress.enabled:
            monitors["stress"] = StressMonitor(sim, out)
        if sim.ball.plastic is not None:
            monitors["plasticity"] = PlasticityMonitor(sim, out)
        if sim.kinematics == "3d":  # the pressure map of the report (the axisymmetric one is the stress monitor's)
            monitors["contact_patch"] = ContactPatchMonitor(sim, out)
        if resume:
            for name, monitor in monitors.items():
                monitor.restore(extra.get(name))  # rank 0's taken, broadcast inside
        progress = Progress(sim.plan.dt, sim.plan.expected_end, quiet)
        every = sim.plan.frame_every
        for rep in sim.steps():
            if writers and rep.step % every == 0:
                with timers.phase("output"):
                    _write_frame(writers, rep.time)
            for monitor in monitors.values():
                monitor.observe(rep)  # the stress monitor samples every stress.every steps and at its times
            progress.observe(rep)
            signum, due = stop.poll(rep.step)
            if signum or due:
                with timers.phase("output"):
                    # the XDMF files closed, so that on disk they are complete up to the checkpoint (the next
                    # frame appends to them)
                    for _, writer in writers:
                        writer.close()
                    for monitor in monitors.values():
                        monitor.close_files()
                    save_checkpoint(sim, out, extra={name: m.state() for name, m in monitors.items()} or None)
            if signum:
                name = signal.Signals(signum).name
                msg = (f"{name} at step {rep.step} (t = {rep.time:.4e} s): checkpoint written to "
                       f"{out / 'checkpoint'}; continue with: python3 run.py --resume {out}")
                # also on disk: mpirun may stop forwarding output once signalled
                on_rank0(comm, atomic_write_text, out / "interrupted.txt", msg + "\n")
                raise Interrupted(msg, signum)
        with timers.phase("output"):
            for _, writer in writers:
                writer.close()
            writers = []
            parts = [sim.summary()]
            for monitor in monitors.values():
                parts.append(monitor.finish())
            on_rank0(comm, write_csv, out / "history.csv", sim.history_columns, sim.history)
        summary = build_summary(*parts, run_contribution(timers, t_start, comm, resume, scene))

        def finish():
            write_json(out / "summary.json", summary)
            (out / "interrupted.txt").unlink(missing_ok=True)

        on_rank0(comm, finish)
        if scene.output.report:
            from ..analysis.report import build_report

            on_rank0(comm, build_report, out)
        report_result(summary)
        if not quiet and comm.rank == 0:
            report_files(out, scene.output.report)
        return summary
    except BaseException as exc:
        settlement.settle(exc)  # returns only when every rank failed alike (else the job is aborted)
        for _, writer in writers:
            writer.close(check=False)  # every rank is here: collective; its own failure is not the news
        writers = []
        if prepared:
            _record_failure(out, comm, getattr(sim, "history_columns", HISTORY_COLUMNS),
                            sim.history if sim is not None else [], exc)
        raise
    finally:
        stop.restore()
        for monitor in monitors.values():
            monitor.destroy()
        if sim is not None:
            sim.destroy()
        settlement.free()


def report_result(s: dict) -> None:
    """The result lines on the console (rank 0)."""
    h = s["hertz"] or {}

    def rel(key):
        return f"({(s[key] / h[key] - 1) * 100:+.2f} % vs Hertz)" if h.get(key) and s[key] else ""

    if s["contact_time"] is not None:
        log.info("contact time      %.5e s %s", s["contact_time"], rel("contact_time"))
    log.info("peak force        %.5e N %s", s["max_contact_force"], rel("max_contact_force"))
    log.info("contact radius    %.5e m %s", s["max_contact_radius"], rel("max_contact_radius"))
    if s["restitution"] is not None:
        log.info("restitution       %.6f (rebound %.5e m/s)", s["restitution"], s["rebound_speed"])
    if s.get("restitution_relative") is not None:
        log.info("  relative        %.6f (floor %.5e m/s; (v_ball' - v_floor') / v0)", s["restitution_relative"],
                 s["floor_velocity"])
    log.info("energy: max rise %.2e of initial, penetration %.2e m, %d steps, wall %.2f s on %d rank(s)",
             s["energy_max_rel_increase"], s["max_penetration"], s["nsteps"], s["wall_time"], s["ranks"])


#: What each file of a run folder holds, for the end-of-run list (patterns as outputs.RUN_FILES).
FILE_NOTES = (
    ("summary.json", "the results (contact time, peak force, restitution, energy, ...)"),
    ("history.csv", "time series: forces, energies, contact radius"),
    ("scene.toml", "the scene as run (the input of --resume)"),
    ("fields*.xdmf", "the ball's displacement and velocity, for ParaView"),
    ("floor*.xdmf", "the floor's fields, for ParaView"),
    ("stress*.xdmf", "the stress fields, for ParaView"),
    ("*.h5", "the data of the .xdmf beside it"),
    ("stress_history.csv", "stress maxima, yield volume, Perzyna rate"),
    ("stress_recovery_comparison.csv", "the stress recoveries compared"),
    ("stress_snapshots.npz", "stress fields at fixed times (for the report)"),
    ("plastic_snapshots.npz", "the plastic zone at fixed times (for the report)"),
    ("contact_patch.npz", "the 3D contact forces over the contact (the report's pressure map)"),
    ("report.md", "the report"),
    ("report.html", "the report, with its figures"),
    ("fig_*.png", "a figure of the report"),
    ("checkpoint", "the last checkpoint (for --resume)"),
)


def _size(path: Path) -> str:
    n = sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else path.stat().st_size
    for unit, scale in (("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} B"


def _shown(path: Path) -> str:
    """A path as the user should type it: relative to the working directory when inside it."""
    path = Path(os.path.abspath(path))
    try:
        return str(path.relative_to(Path.cwd())) or "."
    except ValueError:
        return str(path)


def report_files(out: Path, report: bool) -> None:
    """The end of a run on the console (rank 0): every file it wrote, and the next commands (ParaView on
    fields.xdmf, `run.py report`)."""
    from fnmatch import fnmatch

    ours = [p for p in RUN_FILES if not p.startswith(".") and p not in ("checkpoint.tmp", "checkpoint.old")]
    names = [p.name for p in out.iterdir() if any(fnmatch(p.name, pattern) for pattern in ours)]

    def kind(name: str) -> int:
        return next((i for i, (pattern, _) in enumerate(FILE_NOTES) if fnmatch(name, pattern)), len(FILE_NOTES))

    names.sort(key=lambda n: (kind(n.removesuffix(".h5") + ".xdmf") if n.endswith(".h5") else kind(n),
                              Path(n).stem, n.endswith(".h5")))
    figures = [n for n in names if fnmatch(n, "fig_*.png")]
    shown = _shown(out)
    log.info("wrote %s/:", shown)
    for name in names:
        if name in figures[1:]:
            continue
        note = FILE_NOTES[kind(name)][1] if kind(name) < len(FILE_NOTES) else ""
        if name in figures:
            name, note = "fig_*.png", f"{len(figures)} figures of the report"
        log.info("  %-32s %9s  %s", name + ("/" if (out / name).is_dir() else ""),
                 _size(out / name) if "*" not in name else "", note)
    repo = Path(__file__).resolve().parents[2]
    in_env, run_py = _shown(repo / "scripts" / "in-env"), _shown(repo / "run.py")
    log.info("next:")
    xdmf = [n for n in names if fnmatch(n, "fields*.xdmf")]
    if xdmf:
        path = f"{shown}/{xdmf[0]}"
        log.info("  paraview %s   # reader: Xdmf3 Reader (S); Apply; colour by displacement; "
                 "filter Warp By Vector on displacement, scale factor 100 or more", path)
        log.info("  pvpython   # >>> from paraview.simple import *; r = Xdmf3ReaderS(FileName=[%r]); "
                 "print(r.PointData.keys(), r.TimestepValues[-1])", path)
    else:
        log.info("  (no fields.xdmf: output.xdmf = false; --set output.xdmf=true writes it for ParaView)")
    if report:
        log.info("  open %s/report.html   # the report (rebuild: %s python3 %s report %s)", shown, in_env, run_py,
                 shown)
    else:
        log.info("  %s python3 %s report %s   # figures and report.md, report.html", in_env, run_py, shown)
