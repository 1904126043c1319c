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


def run_python(args: list[str], ranks: int = 1, timeout: float = 600, cwd: Path = REPO,
               env: dict | None = None) -> subprocess.CompletedProcess:
    """Run `python3 ARGS` (under `mpirun -n RANKS` when ranks > 1) and return the finished process."""
    cmd = [sys.executable, *args]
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

