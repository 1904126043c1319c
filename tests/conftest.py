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
