"""Command line: `python3 run.py [SCENE.toml] [--set section.key=value ...] [--out DIR] [--force] [--quiet]`.

Also `python3 run.py report DIR` (rebuild the report of a finished run). Console output comes from rank 0 only.
"""

from __future__ import annotations

import argparse
import logging
import resource
import signal
import sys
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from .output import (
    FieldWriter,
    OutputError,
    atomic_write_text,
    has_frames_after,
    prepare_run_dir,
    write_csv,
    write_json,
)
from .scene import SceneError, load_scene
from .simulation import CheckpointError

log = logging.getLogger("impact_fenicsx")


class _RankZero(logging.Filter):
    def filter(self, record):
        return MPI.COMM_WORLD.rank == 0


def setup_logging(quiet: bool) -> None:
    handler = logging.StreamHandler(sys.stdout)
    handler.addFilter(_RankZero())
    handler.setFormatter(logging.Formatter("%(message)s"))
    root = logging.getLogger("impact_fenicsx")
    root.handlers[:] = [handler]
    root.setLevel(logging.WARNING if quiet else logging.INFO)
    root.propagate = False


class Progress:
    """One line on rank 0 every `interval` seconds: simulated time, step rate and ETA."""

    def __init__(self, dt: float, expected_end: float, quiet: bool, interval: float = 5.0):
        self.dt, self.expected_end, self.quiet, self.interval = dt, expected_end, quiet, interval
        self.t0 = self.last = time.perf_counter()
        self.k0 = 0

    def update(self, step: int, t: float) -> None:
        now = time.perf_counter()
        if self.quiet or now - self.last < self.interval:
            return
        self.last = now
        rate = step / (now - self.t0)
        left = max(0.0, (self.expected_end - t) / self.dt)
        log.info("  t = %9.3f us  step %8d  %7.0f steps/s  ETA %6.0f s", t * 1e6, step, rate, left / rate)


def _describe(sim) -> None:
    """The time-step advice printed before stepping."""
    p, sc = sim.plan, sim.scene
    log.info("mesh: %d dofs, %d contact candidates out to r = %.3e m, refined to %.3e m within %.3e m%s",
             sim.ndofs, sim.cand.n, sim.cand.r[-1], sc.mesh.size_contact, p.refine_radius,
             " (generated)" if sim.mesh_generated else " (cached)")
    log.info("time step: dt = %.4e s = %.3g x the CFL step h/c_L = %.4e s (scheme %s)",
             p.dt, p.dt / p.cfl_step, p.cfl_step, sim.scheme.name)
    if p.hertz:
        log.info("Hertz: contact time %.4e s (%d steps of dt), peak force %.4e N, contact radius %.4e m",
                 p.hertz["contact_time"], round(p.hertz["contact_time"] / p.dt), p.hertz["max_contact_force"],
                 p.hertz["max_contact_radius"])
    for w in sim.warnings:
        log.warning("warning: %s", w)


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


def run_scene(scene, out: Path, comm: MPI.Comm = MPI.COMM_WORLD, force: bool = False,
              quiet: bool = False, resume: bool = False) -> dict:
    """Run one scene into the folder `out` and return its summary. Collective.

    With `resume`, continue from out/checkpoint. On SIGINT/SIGTERM the step is finished, a checkpoint is
    written, the XDMF file is closed and Interrupted is raised. On an instability or contact failure the
    partial history and error.txt are written, no summary.json, and the exception is raised again.
    """
    from .simulation import HISTORY_COLUMNS, ImpactSimulation

    t_start = time.perf_counter()
    out = Path(out)
    if resume:
        if not (out / "checkpoint" / "meta.json").exists():
            raise CheckpointError(f"no checkpoint in {out} (expected {out / 'checkpoint' / 'meta.json'})")
    else:
        out = prepare_run_dir(out, force, comm)
        if comm.rank == 0:
            atomic_write_text(out / "scene.toml", scene.to_toml())
    sim = None
    writer = None
    stop = StopControl(comm, scene.output.checkpoint_steps, scene.output.checkpoint_seconds)
    try:
        sim = ImpactSimulation(scene, comm)
        extra = {}
        if resume:
            extra = sim.load_checkpoint(out)  # rank 0's extras ({} elsewhere)
            log.info("resumed from %s at step %d (t = %.4e s)", out / "checkpoint", sim.state.k, sim.state.t)
        _describe(sim)
        t_out = 0.0
        if scene.output.xdmf:
            t0 = time.perf_counter()
            path = out / "fields.xdmf"
            if resume and has_frames_after(path, sim.state.t, comm):
                # the run died after its last checkpoint: continue in a new file rather than clash with
                # the frames written past it
                path = out / f"fields.resumed-{sim.state.k}.xdmf"
                msg = f"{out / 'fields.xdmf'} has frames after the checkpoint; the fields continue in {path.name}"
                log.warning("warning: %s", msg)
                sim.warnings.append(msg)
                resume_append = False
            else:
                resume_append = resume
            writer = FieldWriter(path, sim.msh, sim.V, append=resume_append)
            if not resume_append:
                writer.write(0.0, displacement=sim.scheme.u, velocity=sim.scheme.v)
            t_out += time.perf_counter() - t0
        monitor = None
        if scene.stress.enabled:
            from .stress import StressMonitor

            monitor = StressMonitor(sim, out)
            if resume:
                monitor.restore(extra.get("stress"))  # read on rank 0, broadcast inside
        expected = sim.plan.end or (sim.plan.hertz["contact_time"] + sim.plan.margin)
        progress = Progress(sim.plan.dt, expected, quiet)
        every = scene.output.every
        for rep in sim.steps():
            if writer is not None and rep.step % every == 0:
                t0 = time.perf_counter()
                writer.write(rep.time, displacement=sim.scheme.u, velocity=sim.scheme.v)
                t_out += time.perf_counter() - t0
            if monitor is not None:
                monitor.observe(rep)  # samples every stress.every steps and at the snapshot times
            progress.update(rep.step, rep.time)
            signum, due = stop.poll(rep.step)
            if signum or due:
                t0 = time.perf_counter()
                sim.save_checkpoint(out, extra={"stress": monitor.state()} if monitor is not None else None)
                t_out += time.perf_counter() - t0
            if signum:
                name = signal.Signals(signum).name
                msg = (f"{name} at step {rep.step} (t = {rep.time:.4e} s): checkpoint written to "
                       f"{out / 'checkpoint'}; continue with: python3 run.py --resume {out}")
                if comm.rank == 0:  # also on disk: mpirun may stop forwarding output once signalled
                    atomic_write_text(out / "interrupted.txt", msg + "\n")
                raise Interrupted(msg, signum)
        sim.timers["time_loop"] -= t_out
        t0 = time.perf_counter()
        if writer is not None:
            writer.close()
        summary = sim.summary()
        if monitor is not None:
            summary.update(monitor.finish())
            sim.timers["stress"] = monitor.wall_time
        if comm.rank == 0:
            write_csv(out / "history.csv", HISTORY_COLUMNS, sim.history)
        sim.timers["output"] = t_out + time.perf_counter() - t0
        summary["phase_wall_times"] = {k: sim.timers[k] for k in
                                       ("mesh", "assembly", "contact_setup", "time_loop", "output")}
        summary["lcp_wall_time"] = sim.timers["lcp"]
        summary["wall_time"] = time.perf_counter() - t_start
        # peak resident memory of the process, per rank (MB; the high-water mark since the process started)
        summary["peak_memory_mb"] = comm.allgather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
        summary["resumed"] = resume
        summary["scene"] = scene.to_dict()
        if comm.rank == 0:
            write_json(out / "summary.json", summary)
            (out / "interrupted.txt").unlink(missing_ok=True)
        if scene.output.report:
            from .report import build_report

            build_report(out, comm)
        _report_result(summary)
        return summary
    except Exception as exc:
        if writer is not None:
            writer.close()
        if comm.rank == 0:
            try:
                for stale in ("summary.json", "history.csv"):  # never leave an older run's valid-looking summary
                    (out / stale).unlink(missing_ok=True)
                write_csv(out / "history.partial.csv", HISTORY_COLUMNS, sim.history if sim is not None else [])
                if not isinstance(exc, Interrupted):
                    (out / "error.txt").write_text(f"{type(exc).__name__}: {exc}\n")
            except OSError:
                pass
        raise
    finally:
        stop.restore()
        if sim is not None:
            sim.destroy()


def _report_result(s: dict) -> None:
    h = s["hertz"] or {}

    def rel(key):
        return f"({(s[key] / h[key] - 1) * 100:+.2f} % vs Hertz)" if h.get(key) and s[key] else ""

    if s["contact_time"] is not None:
        log.info("contact time      %.5e s %s", s["contact_time"], rel("contact_time"))
    log.info("peak force        %.5e N %s", s["max_contact_force"], rel("max_contact_force"))
    log.info("contact radius    %.5e m %s", s["max_contact_radius"], rel("max_contact_radius"))
    if s["restitution"] is not None:
        log.info("restitution       %.6f (rebound %.5e m/s)", s["restitution"], s["rebound_speed"])
    log.info("energy: max rise %.2e of initial, penetration %.2e m, %d steps, wall %.2f s on %d rank(s)",
             s["energy_max_rel_increase"], s["max_penetration"], s["nsteps"], s["wall_time"], s["ranks"])


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="run.py", description=(
        "Simulate a ball striking a rigid floor (axisymmetric FEM + Signorini contact). "
        "Subcommand: 'report DIR' rebuilds a run's report."))
    p.add_argument("scene", nargs="?", help="scene TOML file (default: scenes/thesis.toml, the thesis run)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scene value, e.g. --set mesh.size_contact=80e-6 (repeatable)")
    p.add_argument("--out", type=Path, help="run folder (default: output.directory of the scene)")
    p.add_argument("--force", action="store_true", help="overwrite an existing run folder")
    p.add_argument("--quiet", "-q", action="store_true", help="only warnings and errors on the console")
    p.add_argument("--resume", type=Path, metavar="DIR",
                   help="continue the interrupted run in DIR from its checkpoint (same scene and rank count)")
    return p


def petsc_options(tokens: list[str]) -> None:
    """Put PETSc options given on the command line (-step_ksp_type cg, -contact_tao_monitor, ...) into the
    options database, where the step KSP (prefix step_), the contact TAO (contact_) and the stress solver
    (stress_) read them. Anything else that is not an option of run.py is an error."""
    from petsc4py import PETSc

    opts = PETSc.Options()
    i = 0
    while i < len(tokens):
        key = tokens[i]
        if not key.startswith("-") or key.startswith("--") or len(key) < 2:
            raise ValueError(f"unrecognized argument {key!r} (PETSc options look like -step_ksp_type cg)")
        value = None
        if i + 1 < len(tokens) and not (tokens[i + 1].startswith("-") and not _is_number(tokens[i + 1])):
            value = tokens[i + 1]
            i += 1
        opts.setValue(key[1:], value if value is not None else "")
        i += 1


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    comm = MPI.COMM_WORLD
    if argv and argv[0] == "report":
        from .report import main as report_main

        return report_main(argv[1:])
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    try:
        petsc_options(rest)
    except ValueError as exc:
        parser.error(str(exc))
    setup_logging(args.quiet)
    try:
        if args.resume is not None:
            scene = load_scene(args.resume / "scene.toml", args.overrides)
            if args.scene is not None and load_scene(args.scene).digest(["output"]) != scene.digest(["output"]):
                raise SceneError([f"{args.scene} is not the scene of the run in {args.resume}"], str(args.scene))
        else:
            scene = load_scene(args.scene, args.overrides)
    except (SceneError, OSError) as exc:
        if comm.rank == 0:
            print(f"error: {exc}", file=sys.stderr)
        return 2
    out = args.resume or args.out or Path(scene.output.directory)
    log.info("impact_fenicsx: scene %s (%s) -> %s", scene.name, scene.source, out)
    try:
        run_scene(scene, out, comm, args.force, args.quiet, resume=args.resume is not None)
    except Interrupted as exc:
        if comm.rank == 0:
            print(f"interrupted: {exc}", file=sys.stderr)
        return 128 + exc.signum
    except (OutputError, CheckpointError) as exc:
        if comm.rank == 0:
            print(f"error: {exc}", file=sys.stderr)
        return 3
    except Exception as exc:  # noqa: BLE001 -- a failed run must say why and exit non-zero
        if comm.rank == 0:
            print(f"error: the run failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    return 0
