"""Shared test fixtures: repo paths, an MPI-safe temporary folder, a subprocess runner."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _mpi_rank() -> tuple[int, int]:
    """(rank, size) of this process when started by mpirun (Open MPI or MPICH), (0, 1) otherwise; read from
    the launcher's environment, without initialising MPI."""
    for rank, size in (("OMPI_COMM_WORLD_RANK", "OMPI_COMM_WORLD_SIZE"), ("PMI_RANK", "PMI_SIZE")):
        if rank in os.environ:
            return int(os.environ[rank]), int(os.environ.get(size, "1"))
    return 0, 1


class _FailuresOnly:
    """The report of a rank other than 0 under `mpirun -n N python3 -m pytest`: its failures, on stderr,
    named by rank (every rank runs the same tests; rank 0 reports them all)."""

    def __init__(self, rank: int):
        self.rank = rank

    def pytest_runtest_logreport(self, report):
        if report.failed:
            print(f"\n[rank {self.rank}] FAILED {report.nodeid} ({report.when})\n{report.longreprtext}",
                  file=sys.stderr, flush=True)


@pytest.hookimpl(trylast=True)  # after the terminal plugin registered its reporter
def pytest_configure(config):
    config.addinivalue_line("markers", "xdmf_default: runs at the declared output.xdmf default (see _fields_xdmf)")
    rank, size = _mpi_rank()
    terminal = config.pluginmanager.get_plugin("terminalreporter")
    if size > 1 and rank > 0 and terminal is not None and hasattr(terminal, "_tw"):
        from _pytest._io import TerminalWriter

        # pytest needs its reporter (failure reports are formatted through it): keep it, writing nowhere
        terminal._tw = TerminalWriter(open(os.devnull, "w"))  # noqa: SIM115 -- lives as long as the session
        config.pluginmanager.register(_FailuresOnly(rank), "failures-only")


@pytest.fixture(autouse=True)
def _collect_and_sync():
    """Free PETSc objects collectively and keep ranks in step between tests."""
    yield
    gc.collect()
    try:
        from mpi4py import MPI

        MPI.COMM_WORLD.Barrier()
    except ImportError:
        pass


def _xdmf_spec():
    """The declaration of output.xdmf (config/schema.py's Spec), or None if it is not found."""
    import dataclasses

    from impact_fenicsx.config.scene import OutputConfig

    spec = next((f.metadata.get("spec") for f in dataclasses.fields(OutputConfig) if f.name == "xdmf"), None)
    return spec if hasattr(spec, "default") else None


@pytest.fixture(autouse=True, scope="session")
def _fields_xdmf_off():
    """Runs in the suite write fields.xdmf only when a test sets output.xdmf = true. The default (true) takes
    a coarse drop from 0.08 s to 0.55 s (file-system waits: dolfinx rewrites the whole .xdmf at every frame)
    and spends 7.8 s writing the 1435 frames of the stability suite's resting ball; the fast tests of
    tests/test_stability.py and test_study.py took 70 s with it, 19 s without (measured 2026-12-20, load 3).
    Tests of the default itself: marker xdmf_default, and tests/config (the declared defaults and their
    documentation). run.py subprocesses: run_python (`xdmf_off`)."""
    spec = _xdmf_spec()
    if spec is None:
        yield
        return
    declared = spec.default
    object.__setattr__(spec, "default", False)
    yield declared
    object.__setattr__(spec, "default", declared)


@pytest.fixture(autouse=True)
def _fields_xdmf(request, _fields_xdmf_off):
    """The declared output.xdmf default back for tests marked xdmf_default and those in tests/config."""
    spec = _xdmf_spec()
    if spec is None or not (request.node.get_closest_marker("xdmf_default") or request.path.parent.name == "config"):
        yield
        return
    object.__setattr__(spec, "default", _fields_xdmf_off)
    yield
    object.__setattr__(spec, "default", False)


def clean_env() -> dict[str, str]:
    """The environment for a child `mpirun`: os.environ without PMIx variables. This process's MPI (imported
    with dolfinx) started as a singleton and set PMIX_* in the C environment, which children inherit unless
    given an explicit environment; a nested mpirun that sees them can hang."""
    return {k: v for k, v in os.environ.items() if not k.startswith("PMIX_")}


@pytest.fixture
def shared_tmp_path(tmp_path):
    """tmp_path of rank 0 on every rank (pytest gives each rank its own), for collective file work."""
    from mpi4py import MPI

    return type(tmp_path)(MPI.COMM_WORLD.bcast(str(tmp_path), root=0))


def xdmf_off(args: list[str]) -> list[str]:
    """The arguments of a run of run.py (python3 ARGS) with output.xdmf=false unless they set it: see
    `_fields_xdmf_off` (a resume keeps its scene's; report and sweep are left as they are: the sweep tests
    compare with sweeps they start themselves)."""
    if (args and str(args[0]).endswith("run.py") and str(args[1:2]) not in ("['report']", "['sweep']")
            and "--resume" not in args and not any("output.xdmf" in str(a) for a in args)):
        return [*args, "--set", "output.xdmf=false"]
    return list(args)


def run_python(args: list[str], ranks: int = 1, timeout: float = 600, cwd: Path = REPO,
               env: dict | None = None) -> subprocess.CompletedProcess:
    """Run `python3 ARGS` (under `mpirun -n RANKS` when ranks > 1) and return the finished process.

    A run or sweep of run.py that does not set output.xdmf gets output.xdmf=false (`xdmf_off`)."""
    cmd = [sys.executable, *xdmf_off(args)]
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), *cmd]
    full_env = clean_env()
    full_env.update(env or {})
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=full_env)


def summary_differences(a: dict, b: dict, rel: float, ignored=frozenset()) -> list[str]:
    """The keys (nested dicts included) where two summaries differ: floats beyond `rel` relative, anything
    else at all; keys in `ignored` (wall times and the like) are skipped. [] when they agree."""
    bad = []
    for key, va in a.items():
        if key in ignored:
            continue
        vb = b[key]
        if isinstance(va, float) and isinstance(vb, float):
            if abs(va - vb) > rel * max(abs(va), abs(vb)):
                bad.append(f"{key}: {va!r} != {vb!r}")
        elif isinstance(va, dict):
            bad += summary_differences(va, vb, rel, ignored)
        elif va != vb:
            bad.append(f"{key}: {va!r} != {vb!r}")
    return bad


def resumed_summary(scene, folder: Path, at_step: int) -> dict:
    """The summary of `scene` stopped at step `at_step`, checkpointed into `folder` and finished by a new
    simulation resumed from there (run/checkpoint.py), in this process. Collective."""
    from mpi4py import MPI

    from impact_fenicsx.run.checkpoint import load_checkpoint, save_checkpoint
    from impact_fenicsx.run.simulation import ImpactSimulation

    sim = ImpactSimulation(scene, MPI.COMM_WORLD)
    try:
        for rep in sim.steps():
            if rep.step == at_step:
                save_checkpoint(sim, folder)
                break
    finally:
        sim.destroy()
    sim = ImpactSimulation(scene, MPI.COMM_WORLD)
    try:
        load_checkpoint(sim, folder)
        for _ in sim.steps():
            pass
        return sim.summary()
    finally:
        sim.destroy()

