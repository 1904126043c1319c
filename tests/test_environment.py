"""The Debian 13 stack the project runs on (issue: reproducible environment)."""

from __future__ import annotations

import re
import textwrap

import numpy as np
import pytest
from conftest import run_python


def test_dolfinx_version_and_real_float64_petsc():
    import dolfinx
    from petsc4py import PETSc

    assert dolfinx.__version__.startswith("0.9.")
    assert np.dtype(PETSc.ScalarType) == np.float64
    assert np.dtype(PETSc.RealType) == np.float64


def test_gmsh_meshes_a_disk():
    import gmsh

    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("disk")
        gmsh.model.occ.addDisk(0, 0, 0, 1.0, 1.0)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.1)
        gmsh.model.mesh.generate(2)
        _, _, nodes = gmsh.model.mesh.getElements(2)
        ntri = len(nodes[0]) // 3
        area = 0.0
        tags, coords, _ = gmsh.model.mesh.getNodes()
        xyz = coords.reshape(-1, 3)
        index = {t: i for i, t in enumerate(tags)}
        tri = np.array([index[t] for t in nodes[0]]).reshape(-1, 3)
        p = xyz[tri]
        e1, e2 = p[:, 1, :2] - p[:, 0, :2], p[:, 2, :2] - p[:, 0, :2]
        area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
    finally:
        gmsh.finalize()
    assert ntri > 100
    # Inscribed polygon of a unit disk with edges ~0.1: area deficit ~ pi h^2/12 per unit perimeter, < 1 %.
    assert area == pytest.approx(np.pi, rel=1e-2)


def test_pyvista_renders_off_screen(tmp_path):
    script = tmp_path / "render.py"
    png = tmp_path / "sphere.png"
    script.write_text(textwrap.dedent(f"""
        import pyvista as pv
        pv.OFF_SCREEN = True
        pl = pv.Plotter(off_screen=True, window_size=(200, 200))
        pl.add_mesh(pv.Sphere(), color="red")
        pl.screenshot({str(png)!r})
    """))
    import subprocess
    import sys

    proc = subprocess.run(["xvfb-run", "-a", sys.executable, str(script)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    import matplotlib.image as mpimg

    img = mpimg.imread(png)
    # Not blank: the red sphere must cover part of the picture and differ from the background.
    assert img.std() > 0.05
    red = (img[..., 0] > 0.5) & (img[..., 1] < 0.3) & (img[..., 2] < 0.3)
    assert 0.05 < red.mean() < 0.9


@pytest.mark.mpi
def test_dolfinx_assembles_under_mpirun(tmp_path):
    script = tmp_path / "assemble.py"
    script.write_text(textwrap.dedent("""
        from mpi4py import MPI
        import ufl
        from dolfinx import fem, mesh
        import dolfinx.fem.petsc
        msh = mesh.create_unit_square(MPI.COMM_WORLD, 16, 16)
        V = fem.functionspace(msh, ("Lagrange", 1))
        u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
        A = dolfinx.fem.petsc.assemble_matrix(fem.form(u * v * ufl.dx))
        A.assemble()
        ones = A.createVecRight(); ones.set(1.0)
        y = A.createVecLeft(); A.mult(ones, y)
        total = ones.dot(y)  # 1^T M 1 = area of the unit square
        print(f"rank {MPI.COMM_WORLD.rank} of {MPI.COMM_WORLD.size}: rows {A.getOwnershipRange()} "
              f"area {total:.12f}", flush=True)
    """))
    proc = run_python([str(script)], ranks=2, timeout=300)
    assert proc.returncode == 0, proc.stderr
    # mpirun merges the ranks' output streams, so two reports may share a line: find them anywhere
    reports = re.findall(r"rank (\d) of 2: rows \((\d+), (\d+)\) area (\d\.\d{12})", proc.stdout)
    assert sorted(r[0] for r in reports) == ["0", "1"], proc.stdout + proc.stderr
    for _, _, _, area in reports:
        assert float(area) == pytest.approx(1.0, abs=1e-12)
