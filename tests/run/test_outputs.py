"""What a run writes (run/outputs.py): the run folder, --force, the XDMF fields read back with h5py, the
free-space check before each HDF5 write."""

from __future__ import annotations

import collections
import logging
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO
from mpi4py import MPI

from impact_fenicsx.errors import OutputError
from impact_fenicsx.run import outputs

COMM = MPI.COMM_WORLD


@pytest.mark.parallel
def test_a_new_or_empty_folder_is_taken(shared_tmp_path):
    new = shared_tmp_path / "a" / "b"
    assert outputs.prepare_run_dir(new, False, COMM) == new
    assert new.is_dir() and list(new.iterdir()) == []  # the write probe is gone
    assert outputs.prepare_run_dir(new, False, COMM) == new  # empty: taken again without --force


@pytest.mark.parallel
def test_a_folder_holding_a_run_is_refused_without_force(shared_tmp_path):
    folder = shared_tmp_path / "run"
    if COMM.rank == 0:
        folder.mkdir()
        (folder / "summary.json").write_text("{}\n")
    COMM.Barrier()
    with pytest.raises(OutputError, match="--force"):
        outputs.prepare_run_dir(folder, False, COMM)
    assert (folder / "summary.json").read_text() == "{}\n"


#: One file of each kind a run writes (outputs.RUN_FILES), and what a user may keep beside them.
RUN_EXAMPLES = ["summary.json", "history.csv", "history.partial.csv", "error.txt", "interrupted.txt",
                "scene.toml", "fields.xdmf", "fields.h5", "fields.resumed-120.xdmf", "fields.resumed-120.h5",
                "stress.xdmf", "stress.h5", "stress_history.csv", "stress_snapshots.npz", "report.md",
                "report.html", "fig_force.png", ".summary.json.tmp123", "checkpoint/", "checkpoint.tmp/",
                "checkpoint.old/"]
USER_FILES = ["notes.txt", "my_fields.xdmf", "plot.png", "old/", "summary.json.bak", "checkpoint-copy/"]


@pytest.mark.parallel
def test_force_removes_the_run_files_and_only_them(shared_tmp_path):
    folder = shared_tmp_path / "run"
    if COMM.rank == 0:
        folder.mkdir()
        for name in RUN_EXAMPLES + USER_FILES:
            if name.endswith("/"):
                (folder / name).mkdir()
                (folder / name / "inside").write_text("x")
            else:
                (folder / name).write_text("x")
    COMM.Barrier()
    outputs.prepare_run_dir(folder, True, COMM)
    left = sorted(p.name + ("/" if p.is_dir() else "") for p in folder.iterdir())
    assert left == sorted(USER_FILES)


def _square(degree: int):
    from dolfinx import fem, mesh

    msh = mesh.create_rectangle(COMM, [np.array([0.0, -1e-3]), np.array([2e-3, 1e-3])], [3, 4],
                                mesh.CellType.triangle)
    return msh, fem.functionspace(msh, ("Lagrange", degree, (2,)))


def _field(t):
    """A quadratic field (exact at the vertices for P1 and P2 alike): u = (r^2 + t, r z - 2 t) in m."""
    return lambda x: np.vstack([x[0] ** 2 + t, x[0] * x[1] - 2 * t])


def _frame_time(key: str) -> float:
    """The time of an HDF5 frame: dolfinx names it by the time with "." written "_" ("9_99e-07")."""
    return float(key.replace("_", "."))


@pytest.mark.parallel
@pytest.mark.parametrize("degree", [1, 2])
def test_fields_round_trip_through_xdmf(shared_tmp_path, degree):
    """Two frames of a P1 and a P2 field read back from the .h5 with h5py: at every mesh node the stored
    value is the field there (P2 is written at the vertices, where it interpolates exactly), padded to three
    components as XDMF wants; the times are in the .xdmf."""
    import h5py
    from dolfinx import fem

    msh, V = _square(degree)
    path = shared_tmp_path / "fields.xdmf"
    times = (0.0, 1e-6)
    u = fem.Function(V)
    with outputs.FieldWriter(path, msh, V, names=("displacement",)) as writer:
        assert not path.exists()  # constructing does no file work: the first frame opens the file
        for t in times:
            u.interpolate(_field(t))
            writer.write(t, displacement=u.x.petsc_vec)
    COMM.Barrier()
    with h5py.File(path.with_suffix(".h5"), "r") as f:
        x = f["Mesh/mesh/geometry"][:]
        frames = f["Function/displacement"]
        assert len(frames) == len(times)
        for t, key in zip(times, sorted(frames, key=_frame_time), strict=True):
            assert _frame_time(key) == pytest.approx(t, rel=1e-15, abs=0.0)
            values = frames[key][:]
            assert values.shape == (x.shape[0], 3)
            expect = _field(t)(x.T[:2]).T
            np.testing.assert_allclose(values[:, :2], expect, rtol=1e-14, atol=1e-20)
            np.testing.assert_array_equal(values[:, 2], 0.0)
    assert path.read_text().count("<Time Value=") >= len(times)
    assert outputs.has_frames_after(path, 0.5e-6, COMM)
    assert not outputs.has_frames_after(path, 1e-6, COMM)


@pytest.mark.parallel
def test_appending_continues_the_frames(shared_tmp_path):
    import h5py
    from dolfinx import fem

    msh, V = _square(1)
    path = shared_tmp_path / "fields.xdmf"
    u = fem.Function(V)
    for t, append in ((0.0, False), (1e-6, True)):
        with outputs.FieldWriter(path, msh, V, names=("displacement",), append=append) as writer:
            u.interpolate(_field(t))
            writer.write(t, displacement=u.x.petsc_vec)
    COMM.Barrier()
    with h5py.File(path.with_suffix(".h5"), "r") as f:
        assert sorted(_frame_time(k) for k in f["Function/displacement"]) == pytest.approx([0.0, 1e-6], rel=1e-15)


@pytest.mark.parallel
def test_a_full_disk_is_caught_before_hdf5_writes(shared_tmp_path, monkeypatch):
    """With less free space than a frame, write() raises OutputError on every rank (collectively, before
    any HDF5 call) naming the file and the space; nothing is opened, so nothing needs closing."""
    from dolfinx import fem

    msh, V = _square(1)
    path = shared_tmp_path / "fields.xdmf"
    writer = outputs.FieldWriter(path, msh, V, names=("displacement",))
    # the mesh (3 x 8 bytes a node, 8 a vertex of each cell) and one padded frame, each with its overhead
    nodes, cells = 4 * 5, 2 * 3 * 4
    assert writer.mesh_bytes == 8 * (3 * nodes + 3 * cells) + 2 * outputs.DATASET_OVERHEAD
    assert writer.frame_bytes == 8 * 3 * nodes + outputs.DATASET_OVERHEAD
    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(outputs.shutil, "disk_usage", lambda p: usage(10**6, 10**6 - 1000, 1000))
    u = fem.Function(V)
    with pytest.raises(OutputError, match=r"fields\.h5: No space left on device \(1 kB free; the mesh and a frame"):
        writer.write(0.0, displacement=u.x.petsc_vec)
    assert writer.file is None and not path.with_suffix(".h5").exists()
    writer.close()  # nothing open: a no-op


def test_checked_write_names_the_file(tmp_path):
    def hdf5_failure():
        raise RuntimeError("Failed to write HDF5 local dataset into hyperslab.")

    with pytest.raises(OutputError, match=r"cannot write .*fields\.h5: Failed to write HDF5.* kB free"):
        outputs.checked_write(tmp_path / "fields.h5", hdf5_failure)


COARSE = REPO / "scenes" / "coarse.toml"


class _Lines(logging.Handler):
    def __init__(self):
        super().__init__(logging.INFO)
        self.lines: list[str] = []

    def emit(self, record):
        self.lines.append(record.getMessage())


def _run_logged(out, quiet: bool):
    """run_scene on the coarse drop at its defaults; (summary, the console lines of the run)."""
    from impact_fenicsx.config.scene import load_scene
    from impact_fenicsx.run.runner import run_scene

    logger, handler = logging.getLogger("impact_fenicsx"), _Lines()
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        scene = load_scene(COARSE)
        assert scene.output.xdmf is True  # nothing set: the default
        return run_scene(scene, out, COMM, force=True, quiet=quiet), handler.lines
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)


@pytest.mark.xdmf_default
@pytest.mark.parallel
def test_the_default_run_writes_fields_xdmf_that_opens(shared_tmp_path):
    """The coarse drop at its defaults writes fields.xdmf: the XDMF names the mesh and a time series of
    displacement and velocity in fields.h5, every dataset it names is there with the shape it says, the mesh
    reads back with dolfinx, and the frames come every round(t_c / (100 dt)) steps: about
    output.frames_per_contact (100) in the predicted contact time."""
    import xml.etree.ElementTree as ET

    import h5py
    from dolfinx import io

    out = shared_tmp_path / "run"
    s, lines = _run_logged(out, quiet=False)
    root = ET.parse(out / "fields.xdmf").getroot()
    grids = root.find("Domain").findall("Grid")
    mesh = next(g for g in grids if g.get("GridType") == "Uniform")
    series = {g.get("Name"): g for g in grids if g.get("CollectionType") == "Temporal"}
    assert set(series) == {"displacement", "velocity"}
    items = [mesh.find("Topology/DataItem"), mesh.find("Geometry/DataItem")]
    times = {}
    for name, grid in series.items():
        frames = grid.findall("Grid")
        times[name] = [float(f.find("Time").get("Value")) for f in frames]
        items += [f.find("Attribute/DataItem") for f in frames]
    with h5py.File(out / "fields.h5", "r") as h5:
        for item in items:
            file, dataset = item.text.strip().split(":")
            assert file == "fields.h5"
            shape = tuple(int(n) for n in item.get("Dimensions").split())
            assert h5[dataset].shape == shape, dataset
    nodes, cells = (int(items[i].get("Dimensions").split()[0]) for i in (1, 0))
    assert all(int(item.get("Dimensions").split()[0]) == nodes for item in items[2:])  # nodal, every frame
    with io.XDMFFile(COMM, str(out / "fields.xdmf"), "r") as xdmf:
        msh = xdmf.read_mesh(name="mesh")
    assert msh.geometry.index_map().size_global == nodes and msh.topology.index_map(2).size_global == cells
    # the cadence: frames every `every` steps from t = 0 (the plan's rounding of t_c / (100 dt))
    t_c, dt = s["hertz"]["contact_time"], s["dt"]
    every = max(1, round(t_c / dt / 100))
    assert times["displacement"] == times["velocity"]
    t = np.array(times["displacement"])
    assert t[0] == 0.0 and len(t) == s["nsteps"] // every + 1
    np.testing.assert_allclose(np.diff(t), every * dt, rtol=1e-9)  # accumulated t = k dt: rounding only
    # here t_c = 214.0 dt: every = 2, 107 frames per predicted contact time (100 but for the rounding of
    # every, |2 - 2.14| / 2 = 7 %)
    per_contact = t_c / (every * dt)
    assert per_contact == pytest.approx(100, rel=abs(every - t_c / dt / 100) / every + 1e-9)
    # the end of the run on the console (rank 0): every file written, then ParaView and run.py report
    if COMM.rank == 0:
        text = "\n".join(lines)
        start = next(i for i, line in enumerate(lines) if line.startswith("wrote "))
        listed = [line.split()[0] for line in lines[start + 1:] if line.startswith("  ") and "next" not in line]
        names = listed[: listed.index("paraview")] if "paraview" in listed else listed
        assert set(names) == {"summary.json", "history.csv", "scene.toml", "fields.xdmf", "fields.h5"}
        assert names[0] == "summary.json"
        assert f"  paraview {out}/fields.xdmf   # reader: Xdmf3 Reader (S)" in text and "Warp By Vector" in text
        assert f"Xdmf3ReaderS(FileName=['{out}/fields.xdmf'])" in text  # the pvpython line
        assert f"in-env python3 {'run.py' if Path.cwd() == REPO else REPO / 'run.py'} report {out}" in text
    _, quiet_lines = _run_logged(shared_tmp_path / "quiet", quiet=True)
    assert not [line for line in quiet_lines if line.startswith(("wrote ", "next:"))]  # --quiet: none of it
