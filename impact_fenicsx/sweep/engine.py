"""The sweep engine: the cases spread over groups of K ranks with MPI, biggest first, each an ordinary run.

    outcome = run_sweep(cases, varies, out, MPI.COMM_WORLD, ranks_per_case=1)

Design (issue 12):

* Groups. The world communicator is split (`comm.Split`) into N/K groups of K consecutive ranks; rank 0 of
  each group is its leader. A case is `run_scene(scene, DIR/<case>, group_comm)`, a normal run on the group's
  communicator, so everything a run does (checkpoints, error settlement, summary.json) holds per case.
* Distribution. The cases to run are sorted by their estimated cost, biggest first. A shared counter in an
  MPI window on world rank 0 (`Board`, MPI-3 one-sided: `Fetch_and_op` in a passive-target epoch) hands out
  the next case to whichever leader asks: a group that finishes early takes the next one, whatever the
  others do. World rank 0 is a worker like the others; passive-target atomics need nothing from it (Open MPI's
  osc/sm on one node, hardware atomics over osc/ucx), so no rank waits for another to reach a call.
* Table. Every leader, after its case's files are written, rewrites DIR/sweep.csv and DIR/sweep.md from all
  case folders on disk, holding a mutex that is a compare-and-swap cell of the same window. Each rewrite
  reads everything from disk and replaces the files atomically (temporary file + rename), and the mutex
  orders the rewrites, so the last one holds every case that finished before it started: without it, two
  leaders could read the disk in one order and rename in the other, and the table would lack a finished
  case until the next rewrite. Nothing collective happens inside the mutex, so it cannot deadlock. World
  rank 0 writes the first table (before any case) and the last one (after all ranks met), and the plots.
* State. The window also holds each case's live status (pending, running, done, failed, interrupted), which
  the table shows for the running cases and the progress line on world rank 0 counts: a thread there reads
  the window's memory (local to rank 0, no MPI call) every half second and prints a line when it changes.
* Rerun. Before any work, world rank 0 reads every case folder: finished with the same resolved scene
  (scene.toml's digest, cases.DIGEST_EXCLUDES aside): skipped; interrupted (a checkpoint, no summary):
  resumed with `run_scene(resume=True)` when its checkpoint was written by K ranks, run again otherwise;
  failed: skipped unless --retry-failed (or its scene changed); a folder holding the results of another scene
  is an error unless --force (which runs every case again).
* Signals. SIGINT/SIGTERM (mpirun and srun pass them to every rank) stop a running case through the run's
  own handler (a checkpoint, then `Interrupted`); the engine's handler, installed for the whole sweep, catches
  them between cases. A group that was stopped sets a stop flag in the window, which no group takes a case
  past; the sweep ends with the resume line (also in DIR/interrupted.txt: mpirun may drop the ranks' last
  console lines).

Collective on the communicator given.
"""

from __future__ import annotations

import logging
import shlex
import signal
import threading
import time
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mpi4py import MPI

from ..files import atomic_write_text
from .cases import Case, SweepError, Vary, folder_digest
from .table import read_case, write_case_record, write_tables

__all__ = ["Action", "Board", "SweepOutcome", "plan_actions", "resume_command", "run_sweep"]

log = logging.getLogger("impact_fenicsx.sweep")

# live status of a case in the window (SKIPPED: not run by this invocation, its folder tells)
TODO, RUNNING, DONE, FAILED, INTERRUPTED, SKIPPED = range(6)
LIVE_NAMES = {TODO: "pending", RUNNING: "running"}


# ------------------------------------------------------------------------------------------------ planning


@dataclass(frozen=True)
class Action:
    """What this invocation does with a case: "skip", "run" (a fresh start, the folder's run files replaced)
    or "resume" (from its checkpoint); `note` says why, for the log."""

    case: Case
    kind: str
    note: str = ""


def _scene_difference(folder: Path, case: Case) -> str:
    """' (differs in a.b: x here, y there)' between the folder's scene.toml and the case, or ''."""
    from ..config.scene import SceneError, load_scene

    try:
        there = load_scene(folder / "scene.toml").to_dict()
    except (SceneError, OSError):
        return ""
    here = case.scene.to_dict()
    diffs = []
    for sec in sorted(set(here) | set(there)):
        a, b = here.get(sec), there.get(sec)
        if isinstance(a, dict) or isinstance(b, dict):
            a, b = a or {}, b or {}
            diffs += [f"{sec}.{k}: {a.get(k)!r} here, {b.get(k)!r} there" for k in sorted(set(a) | set(b))
                      if a.get(k) != b.get(k) and f"{sec}.{k}" not in ("output.checkpoint_every", "output.directory")]
        elif a != b:
            diffs.append(f"{sec}: {a!r} here, {b!r} there")
    return f" (differs in {'; '.join(diffs[:3])}{'; ...' if len(diffs) > 3 else ''})" if diffs else ""


def _checkpoint_ranks(folder: Path) -> int | None:
    import json

    try:
        return int(json.loads((folder / "checkpoint" / "meta.json").read_text())["ranks"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def plan_actions(cases: Sequence[Case], out: Path, ranks_per_case: int, force: bool = False,
                 retry_failed: bool = False) -> list[Action]:
    """What to do with each case, from its folder under `out` (see the module docstring). Reads files only.

    Raises:
        SweepError: folders holding the results of another scene (without `force`), every one listed.
    """
    actions, errors = [], []
    for case in cases:
        folder = Path(out) / case.name
        if force:
            actions.append(Action(case, "run", "--force"))
            continue
        state = read_case(folder)["status"]
        same = folder_digest(folder) == case.digest
        if state == "done":
            if same:
                actions.append(Action(case, "skip", "finished"))
            else:
                errors.append(f"{folder} holds a finished run of another scene{_scene_difference(folder, case)}: "
                              "pass --force to run this sweep's scene there, or choose another --out")
        elif state == "failed":
            if same and not retry_failed:
                actions.append(Action(case, "skip", "failed before (--retry-failed runs it again)"))
            else:
                actions.append(Action(case, "run", "retrying the failed run" if same else
                                      "the failed run was of another scene"))
        elif state == "interrupted":
            if not same:
                errors.append(f"{folder} holds an interrupted run of another scene"
                              f"{_scene_difference(folder, case)}: pass --force to run this sweep's scene there, "
                              "or choose another --out")
                continue
            ranks = _checkpoint_ranks(folder)
            if ranks == ranks_per_case:
                actions.append(Action(case, "resume", "resuming from its checkpoint"))
            else:
                actions.append(Action(case, "run", f"its checkpoint was written by {ranks} rank(s), the cases "
                                      f"run on {ranks_per_case}: starting it again"))
        else:
            actions.append(Action(case, "run", ""))
    if errors:
        raise SweepError(errors)
    return actions


def resume_command(argv: Sequence[str], out: Path, nranks: int) -> str:
    """The command that continues a sweep: the same arguments without --force (which would start every case
    again), with --out, under mpirun -n N when N > 1."""
    args = [a for a in argv if a != "--force"]
    if "--out" not in args and not any(a.startswith("--out=") for a in args):
        args += ["--out", str(out)]
    prefix = f"mpirun -n {nranks} " if nranks > 1 else ""
    return f"{prefix}python3 run.py sweep {shlex.join(args)}"


# ------------------------------------------------------------------------------------------------ the board


class Board:
    """Shared counters of the sweep in an MPI window on world rank 0 (MPI-3 one-sided, passive target).

    int64 cells: [next case, stop signal, table mutex, status of case 0, 1, ...]. Every access is one atomic
    (`Fetch_and_op`, `Compare_and_swap`) or a `Get` in its own shared-lock epoch, so no rank waits for
    another to reach a call. Collective to create and free.
    """

    NEXT, STOP, MUTEX, SLOTS = 0, 1, 2, 3

    def __init__(self, comm: MPI.Comm, ncases: int, initial: Sequence[int]):
        self.comm, self.ncases = comm, ncases
        n = self.SLOTS + ncases
        self.win = MPI.Win.Allocate(n * 8 if comm.rank == 0 else 0, 8, comm=comm)
        self._one = np.ones(1, dtype=np.int64)
        self._res = np.zeros(1, dtype=np.int64)
        if comm.rank == 0:
            self.win.Lock(0, MPI.LOCK_EXCLUSIVE)
            view = self.local()
            view[:] = 0
            view[self.SLOTS:] = initial
            self.win.Unlock(0)
        comm.Barrier()

    def local(self) -> np.ndarray:
        """The window's memory on world rank 0 (a view; read-only use outside the constructor)."""
        return np.frombuffer(self.win.tomemory(), dtype=np.int64)

    def _atomic(self, value: int, disp: int, op: MPI.Op) -> int:
        origin = np.array([value], dtype=np.int64)
        self.win.Lock(0, MPI.LOCK_SHARED)
        self.win.Fetch_and_op(origin, self._res, 0, disp, op)
        self.win.Unlock(0)
        return int(self._res[0])

    def take(self) -> int:
        """The position of the next case to run (fetch and increment)."""
        return self._atomic(1, self.NEXT, MPI.SUM)

    def request_stop(self, signum: int) -> None:
        self._atomic(signum, self.STOP, MPI.MAX)

    def stop_signal(self) -> int:
        """The signal that stopped the sweep, or 0."""
        return self._atomic(0, self.STOP, MPI.NO_OP)

    def set_status(self, index: int, code: int) -> None:
        self._atomic(code, self.SLOTS + index, MPI.REPLACE)

    def statuses(self) -> np.ndarray:
        buf = np.zeros(self.ncases, dtype=np.int64)
        if self.ncases:
            self.win.Lock(0, MPI.LOCK_SHARED)
            self.win.Get(buf, 0, target=(self.SLOTS, self.ncases, MPI.INT64_T))
            self.win.Unlock(0)
        return buf

    @contextmanager
    def mutex(self):
        """Mutual exclusion across the world: a compare-and-swap of the mutex cell from 0 to 1, polled."""
        zero = np.zeros(1, dtype=np.int64)
        while True:
            self.win.Lock(0, MPI.LOCK_SHARED)
            self.win.Compare_and_swap(self._one, zero, self._res, 0, self.MUTEX)
            self.win.Unlock(0)
            if self._res[0] == 0:
                break
            time.sleep(0.005)
        try:
            yield
        finally:
            self._atomic(0, self.MUTEX, MPI.REPLACE)

    def free(self) -> None:
        self.win.Free()


# ------------------------------------------------------------------------------------------------ progress


class ProgressLine(threading.Thread):
    """World rank 0: every half second, the live statuses from the window's memory; a line when they change.

    'sweep: 5/8 done (2 earlier), 2 running, 1 failed, ETA 40 s', and a line for each case that ends. The ETA
    is the estimated cost left (half of it for the running cases) over the cost done per second so far.
    """

    def __init__(self, board: Board, cases: Sequence[Case], todo: set[int], out: Path, quiet: bool):
        super().__init__(daemon=True, name="sweep-progress")
        self.board, self.cases, self.todo, self.out, self.quiet = board, cases, todo, out, quiet
        self.t0 = time.perf_counter()
        self.stop_event = threading.Event()
        self.seen = np.full(len(cases), -1, dtype=np.int64)
        self.earlier_done = sum(read_case(out / c.name)["status"] == "done" for c in cases if c.index not in todo)
        self.earlier_failed = len(cases) - len(todo) - self.earlier_done

    def run(self) -> None:
        while not self.stop_event.wait(0.5):
            self.poll()

    def poll(self) -> str | None:
        codes = self.board.local()[Board.SLOTS:].copy()
        if np.array_equal(codes, self.seen):
            return None
        for c in self.cases:
            code = int(codes[c.index])
            if code == self.seen[c.index]:
                continue
            if code == FAILED:  # a warning: shown with --quiet too
                log.warning("  failed      %s: %s", c.name, read_case(self.out / c.name)["error"])
            elif code in (DONE, INTERRUPTED) and not self.quiet:
                log.info("  %-11s %s", "done" if code == DONE else "interrupted", c.name)
        self.seen = codes
        line = self.line(codes)
        if not self.quiet:
            log.info("%s", line)
        return line

    def line(self, codes: np.ndarray) -> str:
        costs = {c.index: c.cost for c in self.cases}
        mine = [i for i in self.todo]
        done = sum(codes[i] == DONE for i in mine) + self.earlier_done
        failed = sum(codes[i] == FAILED for i in mine) + self.earlier_failed
        running = sum(codes[i] == RUNNING for i in mine)
        processed = sum(costs[i] for i in mine if codes[i] in (DONE, FAILED, INTERRUPTED))
        left = sum(costs[i] for i in mine if codes[i] == TODO) + 0.5 * sum(costs[i] for i in mine
                                                                          if codes[i] == RUNNING)
        elapsed = time.perf_counter() - self.t0
        eta = f"ETA {left * elapsed / processed:.0f} s" if processed > 0 else "ETA ?" if left else "ETA 0 s"
        earlier = f" ({self.earlier_done} earlier)" if self.earlier_done else ""
        return (f"sweep: {done}/{len(self.cases)} done{earlier}, {running} running, {failed} failed, {eta} "
                f"({elapsed:.0f} s)")

    def finish(self) -> None:
        self.stop_event.set()
        self.join()
        self.poll()


# ------------------------------------------------------------------------------------------------ running


@dataclass
class SweepOutcome:
    """How a sweep ended: counts by status, the stop signal (0 when not stopped) and the exit code."""

    counts: dict[str, int] = field(default_factory=dict)
    signum: int = 0
    exit_code: int = 0
    plots: list[str] = field(default_factory=list)
    message: str = ""  # the resume line of a stopped sweep


class _Signals:
    """SIGINT/SIGTERM between cases for the whole sweep (a run installs its own while it steps)."""

    def __init__(self) -> None:
        self.signum = 0
        self._previous = {s: signal.signal(s, self._handler) for s in (signal.SIGINT, signal.SIGTERM)}

    def _handler(self, signum, frame):
        self.signum = signum

    def restore(self) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)


def _run_case(action: Action, out: Path, group: MPI.Comm, board: Board, cases: Sequence[Case],
              varies: Sequence[Vary], title: str, command: str) -> int:
    """One case on the group's communicator; the leader records it and rewrites the table. Returns the
    signal that interrupted it, or 0. Collective on `group`."""
    from ..run.runner import Interrupted, run_scene

    case = action.case
    folder = out / case.name
    if group.rank == 0:
        board.set_status(case.index, RUNNING)
    t0 = time.perf_counter()
    code, error, signum = DONE, None, 0
    try:
        resume = action.kind == "resume"
        run_scene(case.scene, folder, group, force=not resume, quiet=True, resume=resume)
    except Interrupted as exc:
        code, signum = INTERRUPTED, exc.signum
    except Exception as exc:  # noqa: BLE001 -- a failed case is a result of the sweep; the others go on
        code, error = FAILED, f"{type(exc).__name__}: {exc}"
    wall = time.perf_counter() - t0
    if group.rank == 0:
        if signum:  # first of all: mpirun ends the ranks a fraction of a second after passing a signal on
            board.request_stop(signum)
            _note_stop(out, signum, command)
        try:
            if code == FAILED and not (folder / "error.txt").exists():  # failed before the run folder was set up
                folder.mkdir(parents=True, exist_ok=True)
                atomic_write_text(folder / "error.txt", error + "\n")
            write_case_record(folder, {DONE: "done", FAILED: "failed", INTERRUPTED: "interrupted"}[code], wall,
                              group.size, error)
        except Exception as exc:  # noqa: BLE001 -- OSError, OutputError: say so and go on with the others
            log.error("error: cannot record case %s: %s", case.name, exc)
        board.set_status(case.index, code)
        _rewrite_table(board, out, cases, varies, title, command)
    return signum


def _note_stop(out: Path, signum: int, command: str) -> None:
    """DIR/interrupted.txt with the resume line, as soon as a stop is seen (world rank 0 rewrites it with the
    counts at the end, if mpirun lets it). Never raises."""
    try:
        atomic_write_text(out / "interrupted.txt", f"{signal.Signals(signum).name}: the sweep was stopped; "
                          f"interrupted cases wrote a checkpoint; continue with: {command}\n")
    except Exception:  # noqa: BLE001 -- the console line is the other copy
        pass


def _live(board: Board, cases: Sequence[Case]) -> dict[int, str]:
    codes = board.statuses()
    return {c.index: LIVE_NAMES[int(codes[c.index])] for c in cases if int(codes[c.index]) in LIVE_NAMES}


def _rewrite_table(board: Board, out: Path, cases, varies, title: str, command: str) -> None:
    """Rebuild the tables from disk under the board's mutex (any rank). Never raises."""
    try:
        with board.mutex():
            write_tables(out, cases, varies, _live(board, cases), title, command)
    except Exception as exc:  # noqa: BLE001 -- a table that cannot be written must not stop the cases
        log.error("error: cannot write the sweep table in %s: %s", out, exc)


def _wait_for_all(comm: MPI.Comm) -> None:
    """A barrier that sleeps instead of spinning (a finished rank leaves its core to the others)."""
    req = comm.Ibarrier()
    while not req.Test():
        time.sleep(0.02)


def run_sweep(cases: Sequence[Case], varies: Sequence[Vary], out: Path, comm: MPI.Comm = MPI.COMM_WORLD,
              ranks_per_case: int = 1, force: bool = False, quiet: bool = False, retry_failed: bool = False,
              argv: Sequence[str] = (), plots: bool = True) -> SweepOutcome:
    """Run every case of a sweep into out/<case>/ (see the module docstring). Collective on `comm`.

    Args:
        cases, varies: from cases.build_cases / parse_vary.
        out: the sweep folder (created).
        ranks_per_case: K, the size of the group each case runs on; comm.size must be a multiple of it.
        force: run every case again (their folders' run files are replaced).
        quiet: no progress lines (warnings and errors only).
        retry_failed: run the cases that failed before again.
        argv: the sweep's command line arguments (after `sweep`), for the resume line.
        plots: draw the plots at the end.

    Returns:
        SweepOutcome; exit_code 0 when every case is done, 1 when some failed, 128 + N when stopped by
        signal N.

    Raises:
        SweepError: before any work (bad K, folders of another scene); on every rank.
    """
    out = Path(out)
    K = int(ranks_per_case)
    if K < 1:
        raise SweepError([f"--ranks-per-case {K}: must be >= 1 (the MPI ranks of each case)"])
    if comm.size % K:
        raise SweepError([f"--ranks-per-case {K} does not divide the {comm.size} rank(s) of the job: run "
                          f"mpirun -n N with N a multiple of {K}"])
    title = cases[0].scene.name if cases else ""
    command = resume_command(argv, out, comm.size)
    # -- what to do with each case (rank 0 reads the folders), and the first table
    plan, error = None, None
    if comm.rank == 0:
        try:
            plan = [(a.case.index, a.kind, a.note) for a in plan_actions(cases, out, K, force, retry_failed)]
            out.mkdir(parents=True, exist_ok=True)
            todo_idx = {i for i, kind, _ in plan if kind != "skip"}
            write_tables(out, cases, varies, {i: "pending" for i in todo_idx}, title, command)
            (out / "interrupted.txt").unlink(missing_ok=True)
        except SweepError as exc:
            error = ("sweep", exc.errors)
        except Exception as exc:  # noqa: BLE001 -- OSError, OutputError: reported on every rank
            error = ("output", [f"cannot write the sweep folder {out}: {exc}"])
    plan, error = comm.bcast((plan, error), root=0)
    if error is not None:
        kind, errors = error
        if kind == "sweep":
            raise SweepError(errors)
        from ..errors import OutputError

        raise OutputError(errors[0])
    by_index = {c.index: c for c in cases}
    actions = [Action(by_index[i], kind, note) for i, kind, note in plan]
    todo = sorted((a for a in actions if a.kind != "skip"), key=lambda a: (-a.case.cost, a.case.index))
    skipped = [a for a in actions if a.kind == "skip"]
    if comm.rank == 0:
        groups = comm.size // K
        log.info("sweep %s: %d case(s) into %s, %d to run on %d group(s) of %d rank(s), %d skipped", title,
                 len(cases), out, len(todo), groups, K, len(skipped))
        for a in actions:  # why a case is resumed, run again or left failed (not the plain skips)
            if a.note and a.note not in ("--force", "finished"):
                log.info("  %-11s %s: %s", a.kind, a.case.name, a.note)

    # -- the run: groups take cases off the board until none are left or the sweep is stopped
    root = logging.getLogger("impact_fenicsx")
    saved_levels = root.level, log.level
    root.setLevel(logging.ERROR)  # the runs' own lines (their warnings are in summary.json and sweep.md)
    log.setLevel(logging.WARNING if quiet else logging.INFO)
    todo_set = {a.case.index for a in todo}
    board = Board(comm, len(cases), [TODO if c.index in todo_set else SKIPPED for c in cases])
    group = comm.Split(comm.rank // K, comm.rank)
    signals = _Signals()
    progress = None
    t0 = time.perf_counter()
    try:
        if comm.rank == 0:
            progress = ProgressLine(board, cases, todo_set, out, quiet)
            progress.start()
        while True:
            local = group.allreduce(signals.signum, op=MPI.MAX)
            pos = -1
            if group.rank == 0:
                if local:
                    board.request_stop(local)
                    _note_stop(out, local, command)
                if not board.stop_signal():
                    pos = board.take()
            pos = group.bcast(pos, root=0)
            if pos < 0 or pos >= len(todo):
                break
            _run_case(todo[pos], out, group, board, cases, varies, title, command)
        if plots:
            _preload_matplotlib()  # while the other groups finish their last cases
        _wait_for_all(comm)
        signum = comm.allreduce(max(signals.signum, board.stop_signal() if comm.rank == 0 else 0), op=MPI.MAX)
        if progress is not None:
            progress.finish()  # the last line, from the window
            progress = None
        group.Free()
        board.free()  # collective: only where every rank got through (else cli.py's safety net ends the job)
    finally:
        if progress is not None:
            progress.stop_event.set()
        signals.restore()
        root.setLevel(saved_levels[0])

    # -- the last table (world rank 0), the plots (each rank draws its share), the result lines (rank 0)
    rows = None
    if comm.rank == 0:
        try:
            rows = write_tables(out, cases, varies, None, title, command)
        except Exception as exc:  # noqa: BLE001 -- reported; the cases' folders hold the results
            log.error("error: cannot write the sweep table in %s: %s", out, exc)
            rows = []
    rows = comm.bcast(rows, root=0)
    drawn, problem = [], None
    if plots and rows:
        try:
            from .plots import figure_names, plot_sweep

            share = figure_names(varies, rows)[comm.rank::comm.size]
            drawn = [str(p) for p in plot_sweep(out, cases, varies, rows, only=share)] if share else []
        except Exception as exc:  # noqa: BLE001 -- a plot that fails must not hide the results
            problem = f"{type(exc).__name__}: {exc}"
    drawn_all = comm.gather((drawn, problem), root=0)
    outcome = None
    if comm.rank == 0:
        outcome = _finish(out, rows, drawn_all, len(cases), title, command, signum, time.perf_counter() - t0)
    log.setLevel(saved_levels[1])
    return comm.bcast(outcome, root=0)


def _preload_matplotlib() -> None:
    """Import matplotlib (half a second) on a rank that has no case left, before the plots need it."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot  # noqa: F401
    except ImportError:
        pass


def _finish(out: Path, rows: list[dict], drawn_all: list, ncases: int, title: str, command: str, signum: int,
            wall: float) -> SweepOutcome:
    """World rank 0 after every rank is through: the outcome, the result and resume lines."""
    counts = {s: sum(r["status"] == s for r in rows) for s in ("done", "failed", "interrupted", "pending")}
    outcome = SweepOutcome(counts, signum)
    for drawn, problem in drawn_all:
        outcome.plots += drawn
        if problem:
            log.warning("warning: the sweep plots failed: %s", problem)
    outcome.plots.sort(key=lambda p: (Path(p).name != "sweep.png", p))
    stopped = signum and (counts["interrupted"] or counts["pending"])
    done = ", ".join(f"{n} {s}" for s, n in counts.items() if n)
    log.info("sweep %s: %s of %d case(s) in %.1f s; table %s%s", title, done, ncases, wall,
             out / "sweep.csv", f", plots {', '.join(Path(p).name for p in outcome.plots)}" if outcome.plots else "")
    if counts["failed"]:
        log.warning("warning: %d case(s) failed (errors in sweep.csv and their error.txt); run them again with: "
                    "%s --retry-failed", counts["failed"], command)
    if stopped:
        name = signal.Signals(signum).name
        msg = (f"{name}: the sweep stopped ({done}); interrupted cases wrote a checkpoint; continue with: "
               f"{command}")
        try:
            atomic_write_text(out / "interrupted.txt", msg + "\n")
        except Exception:  # noqa: BLE001 -- the console line (cli.py) is the other copy
            pass
        outcome.exit_code = 128 + signum
        outcome.message = msg
    else:
        try:  # a signal that came when every case was through stopped nothing
            (out / "interrupted.txt").unlink(missing_ok=True)
        except OSError:
            pass
        if counts["failed"]:
            outcome.exit_code = 1
    return outcome
