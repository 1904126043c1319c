"""Command line (the only reader of sys.argv):

    python3 run.py [SCENE.toml] [--set section.key=value ...] [--out DIR] [--force] [--quiet] [-petsc_option ...]
    python3 run.py --resume DIR              # continue an interrupted run from its checkpoint
    python3 run.py report DIR                # rebuild the figures and report.md of a finished run
    python3 run.py sweep SCENE.toml --vary ball.speed=0.5,1,2 [--vary KEY=V1,V2,...] [--set ...]
        [--ranks-per-case K] [--out DIR] [--force] [--quiet] [--retry-failed]   # a parameter sweep, on MPI

Exit codes: 0 done, 1 the run failed, 2 bad input (scene, arguments), 3 output or checkpoint trouble,
128 + N stopped by signal N (a checkpoint was written). Console output comes from rank 0 only.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from mpi4py import MPI

from .config.scene import SceneError, load_scene
from .errors import CheckpointError, OutputError
from .parallel import ErrorSettlement, on_rank0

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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="run.py", description=(
        "Simulate a ball striking a floor (axisymmetric FEM + Signorini contact). "
        "Subcommands: 'report DIR' rebuilds a run's report; 'sweep SCENE.toml --vary KEY=V1,V2,...' runs a "
        "parameter sweep (run.py sweep --help)."))
    p.add_argument("scene", nargs="?", help="scene TOML file (default: scenes/thesis.toml, the thesis run)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scene value, e.g. --set mesh.size_contact=80e-6 (repeatable)")
    p.add_argument("--out", type=Path, help="run folder (default: output.directory of the scene)")
    p.add_argument("--force", action="store_true", help="overwrite an existing run folder")
    p.add_argument("--quiet", "-q", action="store_true", help="only warnings and errors on the console")
    p.add_argument("--resume", type=Path, metavar="DIR",
                   help="continue the interrupted run in DIR from its checkpoint (same scene and rank count)")
    return p


class CommandLineOptions:
    """PETSc options given on the command line (-step_ksp_type cg, -contact_tao_monitor, ...), put into the
    options database where the step KSP (prefix step_), the contact TAO (contact_), the Newton solver
    (newton_) and the stress solver (stress_) read them, and removed again by `clear()`."""

    def __init__(self) -> None:
        self.keys: list[str] = []

    def set(self, tokens: list[str]) -> None:
        """Anything that is not an option of run.py and not -name [value] is an error (ValueError)."""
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
            self.keys.append(key[1:])
            i += 1

    def clear(self) -> None:
        from petsc4py import PETSc

        opts = PETSc.Options()
        for key in self.keys:
            opts.delValue(key)
        self.keys.clear()


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def report_command(argv: list[str]) -> int:
    """`run.py report DIR`: rebuild the report of a finished run folder."""
    from .analysis.report import build_report

    p = argparse.ArgumentParser(prog="run.py report", description="Rebuild the report of a finished run folder.")
    p.add_argument("folder", type=Path, help="run folder (with summary.json and history.csv)")
    args = p.parse_args(argv)
    setup_logging(False)
    comm = MPI.COMM_WORLD
    try:
        on_rank0(comm, build_report, args.folder)  # any error on rank 0 is raised on every rank
    except OutputError as exc:
        if comm.rank == 0:
            print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def sweep_command(argv: list[str]) -> int:
    """`run.py sweep SCENE.toml --vary KEY=V1,V2,... ...`: the cases of a parameter sweep (impact_fenicsx/sweep).

    Exit codes as for a run: 0 every case done, 1 some case failed, 2 bad input, 3 output trouble, 128 + N
    stopped by signal N (the interrupted cases wrote checkpoints; the resume line says how to go on).
    """
    from .errors import OutputError
    from .run.outputs import outside_host_dirs
    from .sweep import SweepError, build_cases, parse_vary
    from .sweep.engine import run_sweep

    p = argparse.ArgumentParser(prog="run.py sweep", description=(
        "Run a scene for every combination of the --vary values (their Cartesian product), the cases spread "
        "over the MPI ranks in groups of --ranks-per-case; results in DIR/<case>/, DIR/sweep.csv, sweep.md and "
        "plots. Running it again skips finished cases and resumes interrupted ones."))
    p.add_argument("scene", help="scene TOML file")
    p.add_argument("--vary", action="append", default=[], required=True, metavar="SECTION.KEY=V1,V2,...",
                   help="a scene key and its values, e.g. --vary ball.speed=0.5,1,2 (repeatable: the product)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scene value in every case (repeatable)")
    p.add_argument("--ranks-per-case", type=int, default=1, metavar="K", help="MPI ranks of each case (default 1)")
    p.add_argument("--out", type=Path, metavar="DIR", help="sweep folder (default: runs/<scene name>-sweep)")
    p.add_argument("--force", action="store_true", help="run every case again, replacing their run files")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress lines, only warnings and errors")
    p.add_argument("--retry-failed", action="store_true", help="run the cases that failed before again")
    args, rest = p.parse_known_args(argv)
    petsc = CommandLineOptions()
    try:
        petsc.set(rest)
    except ValueError as exc:
        petsc.clear()
        p.error(str(exc))
    setup_logging(args.quiet)
    comm = MPI.COMM_WORLD
    try:
        errors, varies = [], []
        for text in args.vary:
            try:
                varies.append(parse_vary(text))
            except SweepError as exc:
                errors += exc.errors
        try:
            if errors:
                raise SweepError(errors)
            cases = build_cases(args.scene, varies, args.overrides)
            out = args.out or Path(f"runs/{cases[0].scene.name}-sweep")
            lost = outside_host_dirs(out)
            if lost is not None:
                raise OutputError(lost)
            outcome = run_sweep(cases, varies, out, comm, args.ranks_per_case, args.force, args.quiet,
                                args.retry_failed, argv)
        except SweepError as exc:
            if comm.rank == 0:
                print(f"error: {exc}", file=sys.stderr)
            return 2
        except OutputError as exc:
            if comm.rank == 0:
                print(f"error: {exc}", file=sys.stderr)
            return 3
        if outcome.message and comm.rank == 0:
            print(f"interrupted: {outcome.message}", file=sys.stderr)
        return outcome.exit_code
    finally:
        petsc.clear()


def run_command(argv: list[str]) -> int:
    """Run (or resume) one scene."""
    from .run.runner import Interrupted, run_scene

    comm = MPI.COMM_WORLD
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    petsc = CommandLineOptions()
    try:
        petsc.set(rest)
    except ValueError as exc:
        petsc.clear()
        parser.error(str(exc))
    setup_logging(args.quiet)
    try:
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
    finally:
        petsc.clear()


def main(argv: list[str] | None = None) -> int:
    """The entry point of run.py: `argv` defaults to sys.argv[1:]. Returns the exit code.

    An exception that escapes on some ranks only (a bug outside the run's own net, run/runner.py) would
    leave the other ranks waiting and this one in MPI_Finalize for ever: it ends the job instead
    (impact_fenicsx/parallel.py's ErrorSettlement). Collective.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    settlement = ErrorSettlement(MPI.COMM_WORLD)
    try:
        if argv and argv[0] == "report":
            return report_command(argv[1:])
        if argv and argv[0] == "sweep":
            return sweep_command(argv[1:])
        return run_command(argv)
    except BaseException as exc:
        settlement.settle(exc)  # returns when every rank raised (argparse's exit, an agreed error)
        raise
    finally:
        settlement.free()
