"""The 3D operators and the distributed contact step: rigid-body modes (GAMG's near-nullspace), the 3D patch test,
the projected solve, and the Signorini conditions at every step of a 3D drop."""

from __future__ import annotations

import numpy as np
import pytest
from dolfinx import fem, mesh
from mpi4py import MPI
from petsc4py import PETSc

from impact_fenicsx.config.scene import load_scene
from impact_fenicsx.physics import forms as ops
from impact_fenicsx.run.simulation import ImpactSimulation
from impact_fenicsx.solve.active_set import rigid_body_modes

# collective throughout: also run under mpirun -n 2 (.ci/run)
pytestmark = pytest.mark.parallel

LMBDA, MU, RHO = 121e9, 80.8e9, 7850.0


@pytest.fixture(scope="module")
def box():
    msh = mesh.create_box(MPI.COMM_WORLD, [[-1e-3, -2e-3, -1.5e-3], [2e-3, 1e-3, 1e-3]], [4, 5, 3],
                          cell_type=mesh.CellType.tetrahedron)
    V = ops.vector_space(msh, 1)
    K = ops.assemble_matrix(ops.elastic_form(V, LMBDA, MU), [])
    return msh, V, K


def test_rigid_body_modes_are_the_kernel_of_K(box):
    """The six modes are orthonormal and K m = 0 to round-off (||K m|| <= 1e-12 ||K|| ||m||): translations
    and infinitesimal rotations strain nothing. The space is 3D."""
    msh, V, K = box
    assert V.dofmap.index_map_bs == 3
    ns = rigid_body_modes(V)
    modes = ns.getVecs()
    assert len(modes) == 6
    gram = np.array([[a.dot(b) for b in modes] for a in modes])
    assert np.abs(gram - np.eye(6)).max() < 1e-12
    y = modes[0].duplicate()
    knorm = K.norm(PETSc.NormType.FROBENIUS)
    for m in modes:
        K.mult(m, y)
        assert y.norm() <= 1e-12 * knorm
    # and a strained field is not in it: the modes span no more than the rigid motions
    u = fem.Function(V)
    u.interpolate(lambda x: np.vstack([x[0] ** 2, 0 * x[1], 0 * x[2]]))
    K.mult(u.x.petsc_vec, y)
    assert y.norm() > 1e-3 * knorm * u.x.petsc_vec.norm()
    ns.destroy()


@pytest.mark.parametrize("grad", [
    np.array([[1e-4, 0, 0], [0, 0, 0], [0, 0, 0]]),  # uniaxial
    np.array([[0, 2e-4, 0], [0, 0, 0], [0, 0, 0]]),  # shear
    np.array([[1e-4, 3e-5, -2e-5], [4e-5, -2e-4, 1e-5], [0, 5e-5, 3e-4]]),  # general
])
def test_patch_test_3d(box, grad):
    """A linear displacement u = G x is reproduced by P1 tetrahedra: K u vanishes at every interior node
    (equilibrium of a uniform stress) and 1/2 u^T K u is the exact strain energy 1/2 V sigma : eps."""
    msh, V, K = box
    u = fem.Function(V)
    u.interpolate(lambda x: grad @ x)
    f = u.x.petsc_vec.duplicate()
    K.mult(u.x.petsc_vec, f)
    msh.topology.create_connectivity(2, 3)
    msh.topology.create_connectivity(0, 3)
    boundary = mesh.exterior_facet_indices(msh.topology)
    bnodes = mesh.compute_incident_entities(msh.topology, boundary, 2, 0)
    bdofs = fem.locate_dofs_topological(V, 0, bnodes)
    n_owned = V.dofmap.index_map.size_local
    interior = np.setdiff1d(np.arange(n_owned), bdofs)
    fa = f.array_r.reshape(-1, 3)
    scale = K.norm(PETSc.NormType.INFINITY) * np.abs(grad).max() * 3e-3
    assert np.abs(fa[interior]).max(initial=0.0) <= 1e-11 * scale
    eps = 0.5 * (grad + grad.T)
    sigma = LMBDA * np.trace(eps) * np.eye(3) + 2 * MU * eps
    volume = 3e-3 * 3e-3 * 2.5e-3
    assert 0.5 * u.x.petsc_vec.dot(f) == pytest.approx(0.5 * volume * np.sum(sigma * eps), rel=1e-12)


def test_mass_of_the_3d_box(box):
    """e_z^T M e_z = rho V exactly for a polyhedral body (and the lumped mass sums to it)."""
    msh, V, _ = box
    M = ops.assemble_matrix(ops.mass_form(V, RHO), [])
    ez = ops.vertical_unit_field(V)
    y = ez.duplicate()
    M.mult(ez, y)
    exact = RHO * 3e-3 * 3e-3 * 2.5e-3
    assert ez.dot(y) == pytest.approx(exact, rel=1e-13)
    m = ops.lumped_mass(V, RHO, np.zeros(0, dtype=np.int32), [])
    assert m.sum() == pytest.approx(3 * exact, rel=1e-13)  # three components


@pytest.fixture(scope="module")
def drop3d():
    """The coarse drop on the quarter 3D ball, stepped to the end with every step's arrays kept."""
    scene = load_scene(None, ["mesh.size_contact=160e-6", "mesh.size_far=1e-3", 'contact.scheme="redistributed"',
                              "time.cfl=8.0", 'geometry.kinematics="3d"', "viscosity.lambda_v=0.0",
                              "viscosity.mu_v=0.0"])
    sim = ImpactSimulation(scene, MPI.COMM_WORLD)
    rows = []
    for rep in sim.steps():
        rows.append((rep.forces.copy(), rep.gaps.copy(), sim.solver.active.copy(), rep.contact_force))
    summary = sim.summary()
    yield sim, rows, summary
    sim.destroy()


def test_signorini_conditions_every_step(drop3d):
    """lambda >= 0, g >= 0 (to the solver's tolerance), lambda g = 0, and the forces only on the active set."""
    sim, rows, _ = drop3d
    h = sim.scene.mesh.size_contact
    worst_pen = worst_comp = 0.0
    for lam, g, active, _ in rows:
        assert (lam >= 0.0).all()
        assert not lam[~active].any()
        worst_pen = max(worst_pen, -g.min())
        worst_comp = max(worst_comp, np.abs(lam * g).max())
    assert worst_pen <= 1e-9 * h  # measured 0: the active gaps are set exactly, the CG leaves 1e-17 m
    peak = max(r[3] for r in rows)
    assert worst_comp <= 1e-9 * h * peak


def test_drop3d_contact_and_ledger(drop3d):
    """The 3D step stops the ball, releases it at e = 1 within the discretisation's loss (measured 1.3e-4 on
    this mesh: 0.99987), never adds energy, and its mesh is the quarter ball."""
    sim, rows, s = drop3d
    assert s["kinematics"] == "3d" and s["symmetry"] == "quarter"
    assert s["energy_max_rel_increase"] <= 1e-10
    assert s["restitution"] == pytest.approx(1.0, abs=5e-4)
    assert s["restitution"] <= 1.0
    # the whole ball's mass from the quarter (faceted sphere: below 4/3 pi R^3 rho by the chord sag, 0.35 %)
    exact = 4 / 3 * np.pi * 0.01**3 * 7850
    assert exact * 0.99 < s["mass"] < exact
    # the rebound velocity is vertical and the ball does not spin (symmetry)
    vx, vy, vz = s["velocity_final"]
    assert vz == pytest.approx(s["rebound_speed"], rel=1e-12)
    assert vx == 0.0 and vy == 0.0
    assert np.abs(s["angular_velocity_final"]).max() < 1e-9 * vz / 0.01
