"""The Python API: one run or one sweep from a notebook or a script, on one rank or under mpirun.

    import impact_fenicsx
    result = impact_fenicsx.simulate("scenes/coarse.toml", ball__speed=3.0)
    result.summary["contact_time"], result.history["contact_force"], result.out
    table = impact_fenicsx.sweep("scenes/coarse.toml", {"ball.speed": [1.0, 2.0, 3.0]})
    table.rows[0]["restitution"], table.column("contact_time")

The command line's pieces, not a copy of them: config/scene.py reads the scene and its overrides (the `--set`
strings), run/runner.py runs it (`run_scene`), sweep/ builds and runs the cases (`build_cases`, `run_sweep`).
Errors are the project's exceptions, raised alike on every rank: SceneError (every problem of the scene and
the overrides, each naming the key, the value and the allowed range), SweepError, OutputError, CheckpointError,
the run's ImpactError subclasses (errors.py) and runner.Interrupted (SIGINT/SIGTERM: a checkpoint was
written). Collective on `comm` (default MPI.COMM_WORLD); console lines come from rank 0 only.
"""

from __future__ import annotations

import logging
import math
import os
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from mpi4py import MPI

from .config.scene import Scene, SceneError, load_scene, scene_from_dict
from .config.schema import parse_override, toml_value
from .errors import OutputError
from .files import atomic_write_text, read_csv

__all__ = ["Result", "SweepResult", "resolve_scene", "simulate", "sweep"]

log = logging.getLogger("impact_fenicsx")

SceneLike = str | os.PathLike | Mapping[str, Any] | Scene


# ------------------------------------------------------------------------------------------------ results


@dataclass(frozen=True)
class Result:
    """A finished run.

    Attributes:
        summary: summary.json of the run folder, as a dict (the same on every rank).
        history: history.csv as {column: float array}, one entry per column, one value per row.
        out: the run folder.
        scene: the resolved scene that ran.
    """

    summary: dict[str, Any]
    history: dict[str, npt.NDArray[np.float64]] = field(repr=False)
    out: Path
    scene: Scene = field(repr=False)

    def __repr__(self) -> str:
        rows = len(next(iter(self.history.values()), ()))
        return f"Result(scene {self.scene.name!r}, {rows} history rows, out={str(self.out)!r})"


@dataclass(frozen=True)
class SweepResult:
    """A finished sweep.

    Attributes:
        rows: sweep.csv as a list of dicts, one per case in the order of the product (the first varied key
            slowest): each varied key with its value, `case` (the folder under `out`), `status` (done,
            failed), `wall_time`, every scalar of the case's summary.json, `error` (a failed case's).
        out: the sweep folder (a run folder per case, sweep.csv, sweep.md, the plots).
        plots: the PNG files drawn.
        exit_code: the command line's: 0 every case done, 1 some case failed.
    """

    rows: list[dict[str, Any]]
    out: Path
    plots: list[Path] = field(default_factory=list)
    exit_code: int = 0

    def column(self, name: str) -> npt.NDArray[Any]:
        """One column over the cases, as an array (floats where every value is a number, None as nan)."""
        values = [row.get(name) for row in self.rows]
        if all(v is None or (isinstance(v, int | float) and not isinstance(v, bool)) for v in values):
            return np.array([math.nan if v is None else float(v) for v in values])
        return np.array(values, dtype=object)


# ------------------------------------------------------------------------------------------------ overrides


def _dotted(name: str) -> str:
    """`ball__speed` -> `ball.speed` (keyword spelling); dotted names pass as they are."""
    return name.replace("__", ".")


def _python(value: Any) -> Any:
    """numpy scalars and arrays, tuples to plain Python (TOML knows none of them)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray | tuple):
        return [_python(v) for v in list(value)]
    if isinstance(value, list):
        return [_python(v) for v in value]
    return value


def _text(value: Any) -> str:
    """A Python value as the text of `--set key=TEXT` or of one `--vary` value: TOML (a string bare when it
    reads back as itself and holds no comma, bracket or quote, as one writes `--vary ball.model=elastic,j2`)."""
    value = _python(value)
    if isinstance(value, str) and value and not set(value) & set(",[]\"'") \
            and parse_override(f"k={value}")[1] == value:
        return value
    return toml_value(value)


def _override_texts(overrides: Mapping[str, Any]) -> list[str]:
    """{"ball.speed": 3.0} or {"ball__speed": 3.0} as the CLI's ["ball.speed=3.0"].

    Raises:
        SceneError: a key given in both spellings, or a None value (TOML has no null).
    """
    texts, seen, errors = [], {}, []
    for name, value in overrides.items():
        key = _dotted(name)
        if key in seen:
            errors.append(f"override {key} is given twice ({seen[key]!r} and {name!r}): give it once")
            continue
        seen[key] = name
        if value is None:
            errors.append(f"override {key} = None: give a value (a scene key left out takes its default)")
            continue
        texts.append(f"{key}={_text(value)}")
    if errors:
        raise SceneError(errors, "overrides")
    return texts


def _api_words(exc: SceneError) -> SceneError:
    """The schema's messages with "override ..." where they say "--set ..." (the API has no --set)."""
    errors = [f"override {e[len('--set '):]}" if e.startswith("--set ") else e for e in exc.errors]
    return SceneError(errors, exc.source)


def resolve_scene(scene: SceneLike, **overrides: Any) -> Scene:
    """The validated Scene of a TOML file path, a dict (sections as in the TOML) or a Scene, with `overrides`
    (scene keys, `ball.speed` or `ball__speed`) applied as `--set` would.

    Raises:
        SceneError: every problem found, each naming the key, the value and the allowed range.
        TypeError: `scene` is none of the three.
    """
    texts = _override_texts(overrides)
    try:
        if isinstance(scene, Scene):
            return scene.with_overrides(texts) if texts else scene
        if isinstance(scene, Mapping):
            return scene_from_dict(dict(scene), overrides=texts)
        if isinstance(scene, str | os.PathLike):
            return load_scene(Path(scene).expanduser(), texts)
    except SceneError as exc:
        raise _api_words(exc) from None
    raise TypeError(f"scene: expected a TOML file path, a dict or a Scene, got {type(scene).__name__}")


# ------------------------------------------------------------------------------------------------ folders


def _folder(out: str | os.PathLike | None, comm: MPI.Comm, prefix: str) -> Path:
    """`out`, or a new temporary folder made on rank 0 (kept: it holds the results). Collective."""
    if out is not None:
        return Path(out).expanduser()
    path, error = None, None
    if comm.rank == 0:
        try:
            path = tempfile.mkdtemp(prefix=f"impact_fenicsx-{prefix}-")
        except OSError as exc:
            error = f"cannot create a temporary folder in {tempfile.gettempdir()}: {exc.strerror or exc}"
    path, error = comm.bcast((path, error), root=0)
    if error:
        raise OutputError(error)
    return Path(path)


@contextmanager
def _console(quiet: bool) -> Iterator[None]:
    """Rank-0 console lines for the call (cli.setup_logging's handler), unless the application configured
    logging itself; the level is the call's (INFO, or WARNING when quiet) and is restored after."""
    from .cli import setup_logging

    if not log.hasHandlers():
        setup_logging(quiet)
    saved = log.level
    log.setLevel(logging.WARNING if quiet else logging.INFO)
    try:
        yield
    finally:
        log.setLevel(saved)


def _read_run(out: Path, comm: MPI.Comm) -> tuple[dict, dict]:
    """summary.json and history.csv of a finished run folder, read on rank 0 and sent to all. Collective."""
    import json

    data, error = None, None
    if comm.rank == 0:
        try:
            data = (json.loads((out / "summary.json").read_text()), read_csv(out / "history.csv"))
        except (OSError, ValueError) as exc:
            error = f"cannot read the results in {out}: {exc}"
    data, error = comm.bcast((data, error), root=0)
    if error:
        raise OutputError(error)
    return data


# ------------------------------------------------------------------------------------------------ the calls


def simulate(scene: SceneLike, out: str | os.PathLike | None = None, comm: MPI.Comm | None = None, *,
             force: bool = False, quiet: bool = True, **overrides: Any) -> Result:
    """Run one scene, as `python3 run.py SCENE --set KEY=VALUE ... --out OUT` does, and return its results.

    Args:
        scene: a TOML scene file, a dict (sections as in the TOML: {"ball": {"speed": 2.0}, ...}) or a Scene.
        out: the run folder; None: a new temporary folder (tempfile.mkdtemp, on rank 0), which is kept, since
            it holds the results (fields.xdmf for ParaView when the scene writes it): `Result.out` names it;
            delete it when done. Under mpirun every rank must see it (one node, or pass a shared `out`).
        comm: the communicator the run is spread over (default MPI.COMM_WORLD; MPI.COMM_SELF runs one
            serial run per rank, each in its own folder when out is None).
        force: overwrite a run folder that holds a run (else OutputError).
        quiet: only warnings and errors on the console (else the run's progress and result lines).
        **overrides: scene keys and values, `ball__speed=3.0` or `**{"ball.speed": 3.0}` (as `--set`).

    Returns:
        Result: summary (summary.json), history (history.csv columns as arrays), out, scene.

    Raises:
        SceneError: a bad scene or override (every problem, naming key, value and allowed range).
        OutputError, CheckpointError, ImpactError (errors.py), runner.Interrupted: as the run ends.

    Collective on comm.
    """
    from .run.runner import run_scene

    comm = MPI.COMM_WORLD if comm is None else comm
    resolved = resolve_scene(scene, **overrides)
    folder = _folder(out, comm, resolved.name)
    with _console(quiet):
        run_scene(resolved, folder, comm, force=force, quiet=quiet)
    summary, history = _read_run(folder, comm)
    return Result(summary, history, folder, resolved)


def _raw_toml(data: Mapping[str, Any]) -> str:
    """A scene's input (a nested dict as tomllib reads it; None values left out) as TOML text."""
    top = [f"{k} = {toml_value(_python(v))}" for k, v in data.items()
           if v is not None and not isinstance(v, Mapping)]
    lines = list(top)
    for sec, table in data.items():
        if isinstance(table, Mapping):
            lines += ["", f"[{sec}]", *(f"{k} = {toml_value(_python(v))}" for k, v in table.items() if v is not None)]
    return "\n".join(lines) + "\n"


def _vary_texts(vary: Mapping[str, Sequence[Any]]) -> list[str]:
    """{"ball.speed": [1, 2]} (or "ball__speed") as the CLI's ["ball.speed=1,2"].

    Raises:
        SweepError: not a mapping, a key given twice, values that are not a list of values.
    """
    from .sweep import SweepError

    if not isinstance(vary, Mapping) or not vary:
        raise SweepError([f"vary: expected a dict {{'section.key': [value, ...]}}, got {vary!r}"])
    texts, seen, errors = [], set(), []
    for name, values in vary.items():
        key = _dotted(name)
        if key in seen:
            errors.append(f"vary {key} is given twice: put all its values into one list")
            continue
        seen.add(key)
        values = _python(values)
        if isinstance(values, str) or not isinstance(values, list) or not values:
            errors.append(f"vary {key} = {values!r}: expected a non-empty list of values")
            continue
        texts.append(f"{key}={','.join(_text(v) for v in values)}")
    if errors:
        raise SweepError(errors)
    return texts


def sweep(scene: SceneLike, vary: Mapping[str, Sequence[Any]], out: str | os.PathLike | None = None,
          comm: MPI.Comm | None = None, ranks_per_case: int = 1, *, force: bool = False,
          retry_failed: bool = False, quiet: bool = True, plots: bool = True, **overrides: Any) -> SweepResult:
    """Run a scene for every combination of the `vary` values (their Cartesian product, the first key varying
    slowest), as `python3 run.py sweep SCENE --vary KEY=V1,V2 --set ... --out OUT` does (sweep/engine.py).

    Args:
        scene: a TOML scene file, a dict or a Scene (see `simulate`).
        vary: {"ball.speed": [1.0, 2.0, 3.0], ...} (keys also as "ball__speed").
        out: the sweep folder; None: a new temporary folder, kept (see `simulate`). Calling again with the same
            `out` skips the finished cases and resumes the interrupted ones.
        comm: the communicator (default MPI.COMM_WORLD); its ranks take the cases in groups of `ranks_per_case`.
        force, retry_failed, quiet: as --force, --retry-failed, --quiet; plots: draw sweep.png and the others.
        **overrides: scene keys set in every case (as `simulate`'s).

    Returns:
        SweepResult: rows (sweep.csv as dicts, the varied values as given here), out, plots, exit_code. A failed
        case is a row with status "failed" and its error; the others still ran.

    Raises:
        SceneError (a bad scene), SweepError (bad vary values or cases, each case and key named), OutputError,
        runner.Interrupted (SIGINT/SIGTERM: the interrupted cases wrote checkpoints; call again to resume).

    Collective on comm.
    """
    from .run.runner import Interrupted
    from .sweep import SweepError, build_cases, parse_vary
    from .sweep.engine import run_sweep
    from .sweep.table import collect_rows

    comm = MPI.COMM_WORLD if comm is None else comm
    sets = _override_texts(overrides)
    vary_texts = _vary_texts(vary)
    varies, errors = [], []
    for text in vary_texts:
        try:
            varies.append(parse_vary(text))
        except SweepError as exc:
            errors += [e.replace("--vary ", "vary ", 1) for e in exc.errors]
    if errors:
        raise SweepError(errors)
    if isinstance(scene, str | os.PathLike):
        path = Path(scene).expanduser()
        folder = _folder(out, comm, path.stem + "-sweep")
    else:
        # a dict or a Scene: its input goes into the sweep folder as scene.toml, which the cases are built from
        # as the command line builds them from a file (derived defaults derived again for each case), and
        # which the resume line names
        base = resolve_scene(scene)
        folder = _folder(out, comm, base.name + "-sweep")
        path = folder / "scene.toml"
        raw = {"name": base.name, **base._raw}

        def write() -> None:
            folder.mkdir(parents=True, exist_ok=True)
            atomic_write_text(path, _raw_toml(raw))

        from .parallel import on_rank0

        on_rank0(comm, write)
    argv = [str(path), *(a for t in vary_texts for a in ("--vary", t)), *(a for s in sets for a in ("--set", s)),
            "--out", str(folder)]
    if ranks_per_case != 1:
        argv += ["--ranks-per-case", str(ranks_per_case)]
    try:
        cases = build_cases(path, varies, sets)
    except SweepError as exc:
        words = [e.replace("the scene with --set: ", "the scene with the overrides: ") for e in exc.errors]
        raise SweepError([e.replace("--set ", "override ") for e in words]) from None
    with _console(quiet):
        outcome = run_sweep(cases, varies, folder, comm, ranks_per_case, force, quiet, retry_failed, argv, plots)
    if outcome.signum and outcome.message:
        raise Interrupted(f"{outcome.message} (or call sweep() again with out={str(folder)!r})", outcome.signum)
    rows = None
    if comm.rank == 0:
        rows = collect_rows(cases, varies, folder)[1]
        given = {v.key: dict(zip(v.texts, v.values, strict=True)) for v in varies}
        for row in rows:
            for key, values in given.items():
                row[key] = values[row[key]]
    rows = comm.bcast(rows, root=0)
    return SweepResult(rows, folder, [Path(p) for p in outcome.plots], outcome.exit_code)
