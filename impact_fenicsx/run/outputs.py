"""What a run writes: the run folder and the XDMF fields (plain files: impact_fenicsx/files.py).

Plain files are written by rank 0 only, through impact_fenicsx/parallel.py's on_rank0 so that a failure there ends every
rank; XDMF/HDF5 writes are collective, preceded by a collective check of the free space (`ensure_space`: a
parallel HDF5 write that runs out of space fails on some ranks only and leaves an unclosable file); any other
failure of one on some ranks only ends the job through the run's safety net (`checked_write`). Every write
failure names the path and the space left on its file system.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
from collections.abc import Callable
from pathlib import Path

from mpi4py import MPI

from ..errors import OutputError
from ..parallel import on_rank0

# What a run writes into its folder, so that --force can remove an earlier run's files without touching
# anything else a user keeps there.
RUN_FILES = ("summary.json", "history.csv", "history.partial.csv", "error.txt", "interrupted.txt", "scene.toml",
             "fields*.xdmf", "fields*.h5", "floor*.xdmf", "floor*.h5", "stress*", "plastic_snapshots.npz",
             "contact_patch.npz", "report.md", "report.html", "fig_*.png", "checkpoint", "checkpoint.tmp",
             "checkpoint.old", ".*.tmp*")


def outside_host_dirs(path: Path) -> str | None:
    """Why `path` would be written inside the Debian 13 root of scripts/in-env rather than on this machine
    (where the caller would never find it), or None when it is on this machine. On Debian 12 scripts/in-env
    mounts only some folders of the machine into the root and lists them in IMPACT_FENICSX_HOST_DIRS (unset:
    not in such a root, every path is the machine's)."""
    listed = os.environ.get("IMPACT_FENICSX_HOST_DIRS")
    if not listed:
        return None
    dirs = [Path(d) for d in listed.split(":") if d]
    real = Path(os.path.realpath(path))
    if any(real == d or d in real.parents for d in dirs):
        return None
    root = os.environ.get("IMPACT_FENICSX_ROOT_DIR", "")
    return (f"{path} is not on this machine but inside the Debian 13 root of scripts/in-env ({root}{real}), where "
            f"you would not find it: only {', '.join(map(str, dirs))} are mounted there; choose a folder under "
            "one of them")


def prepare_run_dir(path: Path, force: bool, comm: MPI.Comm) -> Path:
    """Create the run folder; refuse an existing non-empty one unless `force`, and one that scripts/in-env's
    root would swallow (`outside_host_dirs`). Collective."""
    error = None
    if comm.rank == 0:
        try:
            error = outside_host_dirs(path)
            if error is None and path.exists() and any(path.iterdir()) and not force:
                error = (f"run folder {path} already holds a run; choose another --out, or pass --force to "
                         "overwrite it")
            elif error is None:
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


def has_frames_after(path: Path, t: float, comm: MPI.Comm) -> bool:
    """Whether the XDMF time series at `path` holds a frame later than t (s): after a crash past the last
    checkpoint a resumed run must not append frames of the same times. Collective."""

    def late() -> bool:
        if not path.exists():
            return False
        try:
            times = [float(v) for v in re.findall(r'<Time Value="([^"]+)"', path.read_text())]
        except (ValueError, UnicodeDecodeError) as exc:
            raise OutputError(f"cannot read the frame times of {path} (corrupt?): {exc}") from exc
        return any(v > t * (1 + 1e-12) for v in times)

    return comm.bcast(on_rank0(comm, late), root=0)


def _free_space(path: Path) -> str:
    """' (N kB free on its file system)', or '' when that cannot be told."""
    try:
        return f" ({shutil.disk_usage(path.parent).free / 1024:.0f} kB free on its file system)"
    except OSError:
        return ""


#: Bytes one dataset takes beyond its data: HDF5 object header and the XDMF entry (measured on the coarse
#: drop: 0.4 kB in the .h5 and 0.45 kB in the .xdmf a dataset; a generous 4 kB, as the check must not miss).
DATASET_OVERHEAD = 4096


def ensure_space(comm: MPI.Comm, path: Path, nbytes: int, what: str) -> None:
    """Raise OutputError on every rank when the file system of `path` has less than `nbytes` free.

    Checked before each collective HDF5 write: a parallel HDF5 write that runs out of space fails on some
    ranks only and leaves its file unclosable, so a full disk is caught here, collectively, instead.
    Collective (rank 0 looks, one broadcast).
    """

    def check():
        free = shutil.disk_usage(path.parent).free
        if free < nbytes:
            raise OSError(errno.ENOSPC, f"No space left on device ({free / 1024:.0f} kB free; {what}: about "
                                        f"{nbytes / 1024:.0f} kB)", str(path))

    on_rank0(comm, check)


def checked_write(path: Path, fn: Callable, *args) -> None:
    """fn(*args), a collective XDMF/HDF5 call writing `path`; its RuntimeError raised as OutputError naming
    the file and the space left on its file system.

    No agreement here: HDF5 fails on the ranks whose part did not fit while the others go on into the next
    collective write inside the same call, where no Python code can reach them. A failure on some ranks only
    is therefore left to the run's safety net (parallel.py's ErrorSettlement ends the job within seconds);
    a failure on every rank (an unwritable folder) ends the run in order.
    """
    try:
        fn(*args)
    except RuntimeError as exc:
        raise OutputError(f"cannot write {path}: {exc}{_free_space(path)}") from exc


class FieldWriter:
    """XDMF time series of the displacement and velocity (and what else was asked), for ParaView.

    XDMF stores fields at the mesh's (P1) nodes: P2 fields are interpolated to them for output (the mid-edge
    values are not written). The file is opened at the first frame (a new file with the mesh, or, with
    `append`, the frames of an earlier run continued), so that a writer that exists is one its owner can
    close whatever failed: constructing it does no file work. Collective. Close it (or use it as a context
    manager) so the HDF5 file is complete.
    """

    def __init__(self, path: Path, msh, V, names=("displacement", "velocity"), append: bool = False,
                 cell_names: tuple[str, ...] = ()):
        from dolfinx import fem

        self.path = path
        self.h5 = path.with_suffix(".h5")
        self.msh = msh
        self.append = append
        self.file = None
        self.functions = {}
        self.outputs = {}
        degree = V.element.basix_element.degree
        W = V if degree == msh.geometry.cmap.degree else fem.functionspace(msh, ("Lagrange", 1, (2,)))
        for name in names:
            self.functions[name] = fem.Function(V, name=name)
            self.outputs[name] = self.functions[name] if W is V else fem.Function(W, name=name)
        # cell fields (DG0: one value a cell, e.g. the equivalent plastic strain of a plastic body)
        self.cells = {}
        if cell_names:
            Q0 = fem.functionspace(msh, ("DG", 0))
            self._cell_dofs = Q0.dofmap.list[: msh.topology.index_map(msh.topology.dim).size_local, 0]
            for name in cell_names:
                self.cells[name] = fem.Function(Q0, name=name)
                self.outputs[name] = self.cells[name]
        # what a frame and the mesh take on disk (float64; XDMF pads 2-D vectors to 3 components; int64 cells)
        self.frame_bytes = sum(8 * 3 * f.function_space.dofmap.index_map.size_global + DATASET_OVERHEAD
                               for f in self.outputs.values())
        tdim = msh.topology.dim
        cells = msh.topology.index_map(tdim).size_global * msh.geometry.dofmap.shape[1]
        self.mesh_bytes = 8 * (3 * msh.geometry.index_map().size_global + cells) + 2 * DATASET_OVERHEAD

    def _open(self) -> None:
        from dolfinx import io

        if not self.append:
            ensure_space(self.msh.comm, self.h5, self.mesh_bytes + self.frame_bytes, "the mesh and a frame")
        try:
            self.file = io.XDMFFile(self.msh.comm, str(self.path), "a" if self.append else "w")
        except RuntimeError as exc:
            raise OutputError(f"cannot open {self.path} for writing: {exc}{_free_space(self.path)}") from exc
        if not self.append:
            checked_write(self.h5, self.file.write_mesh, self.msh)
        self.append = True  # a writer closed and written to again continues its file

    def write(self, t: float, cells: dict | None = None, **vectors) -> None:
        """Write the named PETSc vectors (owned values) and cell fields ({name: a value per owned cell}) at
        time t (s). Collective."""
        if self.file is None:
            self._open()
        else:
            ensure_space(self.msh.comm, self.h5, self.frame_bytes, "a frame")
        for name, vec in vectors.items():
            fn = self.functions[name]
            n = vec.getLocalSize()
            fn.x.array[:n] = vec.array_r
            fn.x.scatter_forward()
            out = self.outputs[name]
            if out is not fn:
                out.interpolate(fn)
            checked_write(self.h5, self.file.write_function, out, t)
        for name, values in (cells or {}).items():
            fn = self.cells[name]
            fn.x.array[self._cell_dofs] = values
            fn.x.scatter_forward()
            checked_write(self.h5, self.file.write_function, fn, t)

    def close(self, check: bool = True) -> None:
        """Close the file (idempotent). Collective. With `check`, a failure (the last data did not fit)
        raises OutputError; without, it is ignored (closing after another error)."""
        if self.file is None:
            return
        file, self.file = self.file, None
        if check:
            checked_write(self.h5, file.close)
        else:
            try:
                file.close()
            except RuntimeError:
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close(check=exc[0] is None)
