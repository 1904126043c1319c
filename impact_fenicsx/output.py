"""What a run writes: the run folder, XDMF fields, history.csv and summary.json (atomically).

Plain files are written by rank 0 only, through a temporary file and a rename, so a reader never sees a half
written summary; XDMF/HDF5 writes are collective. Every write failure names the path.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import shutil
from pathlib import Path

import numpy as np
from mpi4py import MPI

# What a run writes into its folder, so that --force can remove an earlier run's files without touching
# anything else a user keeps there.
RUN_FILES = ("summary.json", "history.csv", "history.partial.csv", "error.txt", "interrupted.txt", "scene.toml",
             "fields*.xdmf", "fields*.h5", "stress*", "report.md", "report.html", "fig_*.png", "checkpoint",
             "checkpoint.tmp", "checkpoint.old", ".*.tmp*")


class OutputError(RuntimeError):
    """A run folder or output file could not be created or written."""


def prepare_run_dir(path: Path, force: bool, comm: MPI.Comm) -> Path:
    """Create the run folder; refuse an existing non-empty one unless `force`. Collective."""
    error = None
    if comm.rank == 0:
        try:
            if path.exists() and any(path.iterdir()) and not force:
                error = (f"run folder {path} already holds a run; choose another --out, or pass --force to "
                         "overwrite it")
            else:
                if path.exists():  # --force: remove what an earlier run wrote (and only that)
                    for pattern in RUN_FILES:
                        for old in path.glob(pattern):
                            shutil.rmtree(old) if old.is_dir() else old.unlink()
                path.mkdir(parents=True, exist_ok=True)
                probe = path / ".write-test"
                probe.write_text("")
                probe.unlink()
        except OSError as exc:
            error = f"cannot create or write the run folder {path}: {exc.strerror or exc}"
    error = comm.bcast(error, root=0)
    if error:
        raise OutputError(error)
    return path


def atomic_write_text(path: Path, text: str) -> None:
    """Write `text` to `path` through a temporary file in the same folder and a rename."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from exc


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json(path: Path, data: dict) -> None:
    atomic_write_text(path, json.dumps(_json_safe(data), indent=2, sort_keys=False) + "\n")


def write_csv(path: Path, columns: tuple[str, ...], rows) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([repr(float(x)) if isinstance(x, float) else x for x in row])
    atomic_write_text(path, buf.getvalue())


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """history.csv as a dict of float arrays, one per column."""
    with open(path, encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    data = np.array(body, dtype=float).reshape(len(body), len(header))
    return {name: data[:, i] for i, name in enumerate(header)}


def has_frames_after(path: Path, t: float, comm: MPI.Comm) -> bool:
    """Whether the XDMF time series at `path` holds a frame later than t (s): after a crash past the last
    checkpoint a resumed run must not append frames of the same times. Collective."""
    late = False
    if comm.rank == 0 and path.exists():
        times = [float(v) for v in re.findall(r'<Time Value="([^"]+)"', path.read_text())]
        late = any(v > t * (1 + 1e-12) for v in times)
    return comm.bcast(late, root=0)


class FieldWriter:
    """XDMF time series of the displacement and velocity (and what else was asked), for ParaView.

    XDMF stores fields at the mesh's (P1) nodes: P2 fields are interpolated to them for output (the mid-edge
    values are not written). Collective. Close it (or use it as a context manager) so the HDF5 file is
    complete.
    """

    def __init__(self, path: Path, msh, V, names=("displacement", "velocity"), append: bool = False):
        from dolfinx import fem, io

        self.path = path
        try:
            self.file = io.XDMFFile(msh.comm, str(path), "a" if append else "w")
        except RuntimeError as exc:
            raise OutputError(f"cannot open {path} for writing: {exc}") from exc
        if not append:
            self.file.write_mesh(msh)
        self.functions = {}
        self.outputs = {}
        degree = V.element.basix_element.degree
        W = V if degree == msh.geometry.cmap.degree else fem.functionspace(msh, ("Lagrange", 1, (2,)))
        for name in names:
            self.functions[name] = fem.Function(V, name=name)
            self.outputs[name] = self.functions[name] if W is V else fem.Function(W, name=name)

    def write(self, t: float, **vectors) -> None:
        """Write the named PETSc vectors (owned values) at time t (s)."""
        for name, vec in vectors.items():
            fn = self.functions[name]
            n = vec.getLocalSize()
            fn.x.array[:n] = vec.array_r
            fn.x.scatter_forward()
            out = self.outputs[name]
            if out is not fn:
                out.interpolate(fn)
            self.file.write_function(out, t)

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
