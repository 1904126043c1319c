"""The floor's side of the contact pair (issue 13): interpolation of the top face under the ball's candidates,
the unit forces, the Delassus block, the work identity, and 1 rank against 2.

Run as a script (`python3 test_surfaces.py OUT.json`, under mpirun) it writes the quantities that the test
`test_two_ranks_give_the_serial_gaps_and_forces` compares with a serial computation.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from impact_fenicsx.contact import ContactError
from impact_fenicsx.contact.surfaces import FloorSurface, RigidPlane
from impact_fenicsx.geometry.mesh import FloorMeshParameters, FloorTag, load_floor_mesh
from impact_fenicsx.physics import forms

R_BALL = 0.01
TOP = -R_BALL
# a 4 x 3 mm block: 0.1 mm under the contact, 0.5 mm further out, 1 mm far away (a few hundred triangles)
FLOOR = FloorMeshParameters(radius=4e-3, thickness=3e-3, size_contact=1e-4, size_far=5e-4, refine_radius=6e-4,
                            size_max=1e-3, top=TOP)


def _top_vertices(msh) -> np.ndarray:
    x = msh.geometry.x
    return np.unique(np.concatenate(msh.comm.allgather(x[np.abs(x[:, 1] - TOP) < 1e-15, 0])))


def _candidate_radii(msh) -> np.ndarray:
    """Candidate radii as the ball's are, up to 1.5 mm: 0 (the axis), a floor vertex of the top face (the
    shared end of two edges), the middle of every top edge (so that the edge the two ranks share in the
    parallel test holds one) and random radii; identical on all ranks (a fixed seed)."""
    verts = _top_vertices(msh)
    inner = verts[verts <= 1.5e-3]
    rng = np.random.default_rng(13)
    r = np.concatenate([[0.0, verts[3]], 0.5 * (inner[1:] + inner[:-1]), rng.uniform(0.0, 1.5e-3, 8)])
    return np.sort(r)


def _setup(comm, degree):
    msh, _, facet_tags, _ = load_floor_mesh(FLOOR, comm)
    V = forms.vector_space(msh, degree)
    r = _candidate_radii(msh)
    return msh, facet_tags, V, r, FloorSurface(V, facet_tags, r)


def _owned(V) -> int:
    return V.dofmap.index_map.size_local * V.dofmap.index_map_bs


def _field(V, uz):
    """The owned dof array of the field (0, uz(r, z))."""
    from dolfinx import fem

    u = fem.Function(V)
    u.interpolate(lambda x: np.vstack([np.zeros_like(x[0]), uz(x[0], x[1])]))
    return u.x.array[: _owned(V)].copy()


@pytest.mark.parametrize("degree", [1, 2])
def test_a_polynomial_of_the_element_degree_is_interpolated_exactly(degree):
    """u_z = a + b r (+ c r^2 for P2) is in the trace space of the top face: G u = -u_z(r_i) to rounding
    (1e-12 of the largest value: a few products of numbers of order 1e-6 m)."""
    msh, _, V, r, floor = _setup(MPI.COMM_WORLD, degree)
    a, b, c = 2e-6, 3e-3, 40.0 * (degree - 1)

    def uz(rr, zz):
        return a + b * rr + c * rr**2 + 0.0 * zz

    g = floor.gaps_from(_field(V, uz), np.zeros(floor.n))
    exact = -uz(r, 0.0)
    assert np.abs(g - exact).max() < 1e-12 * np.abs(exact).max()
    assert floor.top == TOP and floor.radius == FLOOR.radius


def test_p1_interpolates_a_parabola_by_its_chords():
    """P1 is linear on each top edge: for u_z = c r^2 the floor's value under candidate i is the chord's,
    c r^2 + c (r - r_a)(r_b - r) on the edge [r_a, r_b] that holds it (closed form from the mesh's vertices)."""
    msh, _, V, r, floor = _setup(MPI.COMM_WORLD, 1)
    c = 40.0
    g = floor.gaps_from(_field(V, lambda rr, zz: c * rr**2 + 0.0 * zz), np.zeros(floor.n))
    verts = _top_vertices(msh)
    k = np.clip(np.searchsorted(verts, r, side="right") - 1, 0, len(verts) - 2)
    r_a, r_b = verts[k], verts[k + 1]
    chord = c * r**2 + c * (r - r_a) * (r_b - r)
    assert np.abs(-g - chord).max() < 1e-12 * chord.max()
    assert np.abs(-g - c * r**2).max() > 1e-3 * chord.max()  # the chords' error is there: P1 is not exact


@pytest.mark.parametrize("degree", [1, 2])
def test_unit_forces_push_down_with_the_weights(degree):
    """sum_j of the unit forces: total vertical force -n, no radial force; the first moment of force j is
    -r_j (the weights reproduce linear functions); all on the top face, on the edge that holds the candidate."""
    msh, _, V, r, floor = _setup(MPI.COMM_WORLD, degree)
    comm = msh.comm
    n_own = _owned(V)
    xyz = V.tabulate_dof_coordinates()[: n_own // 2]
    rdof, zdof = np.repeat(xyz[:, 0], 2), np.repeat(xyz[:, 1], 2)
    verts = _top_vertices(msh)
    k = np.clip(np.searchsorted(verts, r, side="right") - 1, 0, len(verts) - 2)
    total = np.zeros(n_own)
    f = np.zeros(n_own)
    for j in range(floor.n):
        floor.unit_force(j, f)
        total += f
        moment = comm.allreduce(float(f @ rdof))
        assert moment == pytest.approx(-r[j], rel=1e-12, abs=1e-18), j  # rounding of 2-3 products of ~1e-3 m
        loaded = f != 0.0
        assert np.all(zdof[loaded] == TOP)
        assert np.all((rdof[loaded] >= verts[k[j]]) & (rdof[loaded] <= verts[k[j] + 1]))  # on r_j's edge
    assert comm.allreduce(float(total[1::2].sum())) == pytest.approx(-floor.n, rel=1e-13)
    assert comm.allreduce(float(np.abs(total[0::2]).max()), op=MPI.MAX) == 0.0
    assert floor.force_weights() == pytest.approx(-np.ones(floor.n), rel=1e-14)


def test_gather_columns_is_g_applied_column_by_column():
    """G Y for Y = [e_z field, u_z = r field, e_r field, random]: -1, -r_i, 0 and the gaps of the random
    column (the same entries through gaps_from)."""
    msh, _, V, r, floor = _setup(MPI.COMM_WORLD, 2)
    n_own = _owned(V)
    rng = np.random.default_rng(MPI.COMM_WORLD.rank)
    Y = np.zeros((n_own, 4))
    Y[1::2, 0] = 1.0
    Y[:, 1] = _field(V, lambda rr, zz: rr + 0.0 * zz)
    Y[0::2, 2] = 1.0
    Y[:, 3] = rng.normal(size=n_own)
    W = floor.gather_columns(Y)
    assert W[:, 0] == pytest.approx(-np.ones(floor.n), rel=1e-14)
    assert W[:, 1] == pytest.approx(-r, rel=1e-12, abs=1e-18)
    assert np.all(W[:, 2] == 0.0)
    assert W[:, 3] == pytest.approx(floor.gaps_from(Y[:, 3].copy(), np.zeros(floor.n)), rel=1e-14, abs=1e-14)


def _direct_ksp(S):
    from petsc4py import PETSc

    ksp = PETSc.KSP().create(S.getComm())
    ksp.setOperators(S)
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.setUp()
    return ksp


@pytest.mark.parametrize("degree", [1, 2])
def test_delassus_block_is_symmetric_positive_semidefinite(degree):
    """W_floor = G S^-1 G^T through solve/linear.py's delassus_responses, for S = the consistent mass matrix
    (SPD), against the dense product with G from the entries: equal to 1e-10 (LU's rounding on a matrix of
    condition ~1e3), symmetric to 1e-12, eigenvalues >= 0 (zero ones: G's rank deficit)."""
    from impact_fenicsx.solve.linear import delassus_responses

    if MPI.COMM_WORLD.size > 1:
        pytest.skip("dense comparison in serial; 2 ranks: test_two_ranks_give_the_serial_gaps_and_forces")
    msh, _, V, r, floor = _setup(MPI.COMM_SELF, degree)
    S = forms.assemble_matrix(forms.mass_form(V, 7850.0), [])
    ksp = _direct_ksp(S)
    Y, W, _ = delassus_responses(ksp, S, floor, MPI.COMM_SELF)
    Sd = S.convert("aij").convert("dense").getDenseArray()
    G = np.zeros((floor.n, Sd.shape[0]))
    np.add.at(G, (floor.rows, floor.global_dofs), -floor.weights)  # serial: global dofs are local ones
    W_dense = G @ np.linalg.solve(Sd, G.T)
    assert np.abs(W - W_dense).max() < 1e-10 * np.abs(W_dense).max()
    assert np.abs(W - W.T).max() < 1e-12 * np.abs(W).max()
    eig = np.linalg.eigvalsh(0.5 * (W + W.T))
    assert eig.min() > -1e-12 * eig.max()
    # positive semi-definite only: here more candidates than top nodes under them (several on one edge), so W's
    # rank is G's (the ball's own block, which is positive definite, makes the sum definite)
    assert np.count_nonzero(eig > 1e-10 * eig.max()) == np.linalg.matrix_rank(G)
    ksp.destroy()
    S.destroy()


@pytest.mark.parametrize("degree", [1, 2])
def test_work_identity(degree):
    """lambda . (G du) = (F^T lambda) . du with F^T lambda = sum_j lambda_j unit_force(j) = add_forces(lambda):
    the floor's contact work is the ball's with F = G (1e-13: sums of ~50 products)."""
    msh, _, V, r, floor = _setup(MPI.COMM_WORLD, degree)
    comm = msh.comm
    n_own = _owned(V)
    rng = np.random.default_rng(7 + comm.rank)
    du = rng.normal(size=n_own) * 1e-6
    lam = np.abs(np.random.default_rng(5).normal(size=floor.n))  # the same on all ranks
    lhs = float(lam @ floor.gaps_from(du, np.zeros(floor.n)))
    ft_lam = np.zeros(n_own)
    f = np.zeros(n_own)
    for j in range(floor.n):
        floor.unit_force(j, f)
        ft_lam += lam[j] * f
    added = np.zeros(n_own)
    floor.add_forces(lam, added)
    assert added == pytest.approx(ft_lam, rel=1e-14, abs=1e-18)
    rhs = comm.allreduce(float(ft_lam @ du))
    assert lhs == pytest.approx(rhs, rel=1e-13)
    assert abs(lhs) > 1e-7  # not a zero identity


def test_initial_gaps_and_the_massless_nodes():
    msh, _, V, r, floor = _setup(MPI.COMM_WORLD, 2)
    z = TOP + np.linspace(0.0, 1e-4, floor.n)
    assert floor.initial_gaps(r, z) == pytest.approx(RigidPlane(TOP).initial_gaps(r, z), abs=1e-18)
    dofs = floor.massless_dofs()
    n_own = _owned(V)
    assert np.all(dofs < n_own)
    xyz = V.tabulate_dof_coordinates()[: n_own // 2]
    nodes = np.unique(dofs // 2)
    assert np.array_equal(np.sort(dofs), np.sort(np.concatenate([2 * nodes, 2 * nodes + 1])))  # both components
    on_top = (np.abs(xyz[:, 1] - TOP) < 1e-15)
    # the top nodes up to the outer end of the edge of the outermost candidate, and no others
    verts = _top_vertices(msh)
    reach = verts[np.searchsorted(verts, r.max(), side="right")]
    assert floor.reach == reach
    expect = np.flatnonzero(on_top & (xyz[:, 0] <= reach))
    assert np.array_equal(nodes, expect)
    # P2: the vertices up to the reach and the midpoints of the edges between them
    assert msh.comm.allreduce(len(nodes)) == 2 * np.count_nonzero(verts <= reach) - 1


def test_candidates_beyond_the_floor_are_an_error():
    msh, facet_tags, V, r, _ = _setup(MPI.COMM_WORLD, 1)
    FloorSurface(V, facet_tags, np.append(r, FLOOR.radius))  # the outer end itself is on the floor
    message = rf"1 of the ball's {len(r) + 1} contact candidates lie beyond the floor's radius 0.004 m"
    with pytest.raises(ContactError, match=message):
        FloorSurface(V, facet_tags, np.append(r, 1.01 * FLOOR.radius))


def test_a_clamped_node_takes_no_force():
    """Clamp the outer face: a candidate at the outer corner r = radius then has no entry left (the corner does
    not move), the others keep theirs."""
    msh, facet_tags, V, r, _ = _setup(MPI.COMM_WORLD, 1)
    bcs = [forms.clamp_condition(V, facet_tags.find(FloorTag.OUTER))]
    rr = np.append(r, FLOOR.radius)
    floor = FloorSurface(V, facet_tags, rr, bcs=bcs)
    w = floor.force_weights()
    assert w[-1] == 0.0 and w[:-1] == pytest.approx(-np.ones(len(r)), rel=1e-14)
    g = floor.gaps_from(_field(V, lambda x, z: 1.0 + 0.0 * x), np.zeros(floor.n))
    assert g[-1] == 0.0 and g[:-1] == pytest.approx(-np.ones(len(r)), rel=1e-14)


# -- 1 rank against 2 --------------------------------------------------------------------------------------------
def parallel_quantities(comm, degree: int) -> dict:
    """What must not depend on the partition: the gaps of a smooth field, each candidate's unit force by its
    moments (sum f, sum f r, sum f r^2, sum f z over the owned dofs), W for a diagonal S (the lumped mass: S^-1
    exact), the massless nodes (count, sum of r), and how much of the work crossed ranks."""
    from petsc4py import PETSc

    from impact_fenicsx.solve.linear import delassus_responses

    msh, _, V, r, floor = _setup(comm, degree)
    n_own = _owned(V)
    u = _field(V, lambda rr, zz: 1e-6 * np.cos(900.0 * rr) * np.exp(200.0 * (zz - TOP)))
    gaps = floor.gaps_from(u, np.zeros(floor.n)).copy()
    xyz = V.tabulate_dof_coordinates()[: n_own // 2]
    rdof, zdof = np.repeat(xyz[:, 0], 2), np.repeat(xyz[:, 1], 2)
    f = np.zeros(n_own)
    moments = np.zeros((floor.n, 4))
    for j in range(floor.n):
        floor.unit_force(j, f)
        moments[j] = [f.sum(), f @ rdof, f @ rdof**2, f @ zdof]
    moments = comm.allreduce(moments)
    m = forms.lumped_mass(V, 7850.0, np.zeros(0, dtype=np.int32), [])
    S = PETSc.Mat().createAIJ(((n_own, None), (n_own, None)), nnz=1, comm=comm)
    S.setDiagonal(m)
    S.assemble()
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(S)
    ksp.setType("preonly")
    ksp.getPC().setType("jacobi")  # exact for a diagonal matrix
    _, W, _ = delassus_responses(ksp, S, floor, comm)
    nodes = np.unique(floor.massless_dofs() // 2)
    split = np.zeros(floor.n)  # candidates whose entries are on this rank
    split[np.unique(floor.owned_rows)] = 1.0
    out = {"gaps": gaps.tolist(), "moments": moments.tolist(), "W": W.tolist(),
           "massless": [comm.allreduce(len(nodes)), comm.allreduce(float(xyz[nodes, 0].sum()))],
           "crossing": int((comm.allreduce(split) > 1).sum()), "ranks": comm.size,
           "entries_on_rank": comm.allgather(len(floor.owned_rows))}
    for obj in (ksp, S, m):
        obj.destroy()
    return out


@pytest.mark.mpi
@pytest.mark.subprocess
@pytest.mark.parametrize("degree", [1, 2])
def test_two_ranks_give_the_serial_gaps_and_forces(tmp_path, degree):
    """The same gaps, forces and Delassus block on 2 ranks as on 1: only the order of the sums changes
    (1e-13 relative), and the top face is cut between the ranks under the candidates."""
    from conftest import run_python

    if MPI.COMM_WORLD.size > 1:
        pytest.skip("starts its own mpirun")
    serial = parallel_quantities(MPI.COMM_SELF, degree)
    out = tmp_path / "two.json"
    proc = run_python([str(Path(__file__)), str(out), str(degree)], ranks=2, timeout=300)
    assert proc.returncode == 0, proc.stderr
    two = json.loads(out.read_text())
    assert two["ranks"] == 2 and min(two["entries_on_rank"]) > 0
    assert two["crossing"] >= 1  # some candidate's edge nodes are owned by both ranks
    for key in ("gaps", "moments", "W"):
        a, b = np.array(serial[key]), np.array(two[key])
        assert np.abs(a - b).max() <= 1e-13 * np.abs(a).max(), key
    assert two["massless"][0] == serial["massless"][0]
    assert two["massless"][1] == pytest.approx(serial["massless"][1], rel=1e-14)


if __name__ == "__main__":
    result = parallel_quantities(MPI.COMM_WORLD, int(sys.argv[2]))
    if MPI.COMM_WORLD.rank == 0:
        Path(sys.argv[1]).write_text(json.dumps(result))


def test_a_spherical_floor_gives_the_gap_to_its_curved_top():
    """floor.shape = "sphere": phi0_i = z_i - (N z)_i, the top's height interpolated under candidate i. For the
    mirror image of the ball (equal spheres) the ball's contact nodes sit over the floor's: phi0 is twice the
    gap to the rigid plane z = -R, to round-off; between nodes the chord lies below the circle by its sag."""
    from impact_fenicsx.geometry.mesh import FloorSphereMeshParameters, Tag, load_mesh

    comm = MPI.COMM_WORLD
    sphere = FloorSphereMeshParameters(R_BALL, 1.6e-4, 1e-3, 1.3e-3, 1.7e-3, TOP)
    ball, _, ball_tags, _ = load_mesh(sphere.ball, comm)
    ball.topology.create_connectivity(1, 0)
    f2v = ball.topology.connectivity(1, 0)
    verts = np.unique(np.concatenate([f2v.links(f) for f in ball_tags.find(Tag.CONTACT)]))
    xz = np.concatenate(comm.allgather(ball.geometry.x[verts, :2]))
    xz = xz[np.unique(np.round(xz, 12), axis=0, return_index=True)[1]]  # each vertex once (shared ones twice)
    r, z = xz[:, 0].copy(), xz[:, 1].copy()
    msh, _, tags, _ = load_floor_mesh(sphere, comm)
    V = forms.vector_space(msh, 1)
    floor = FloorSurface(V, tags, r)
    assert not floor.flat and floor.top == pytest.approx(TOP, abs=1e-15)
    np.testing.assert_allclose(floor.initial_gaps(r, z), RigidPlane(TOP).initial_gaps(r, z) * 2.0, rtol=0,
                               atol=1e-15 * R_BALL)
    # between the nodes: the P1 chord, the mean of its ends' heights, under the circle z = TOP - R + sqrt(R^2 -
    # r^2) by its sag (about h^2 / (8 R), 0.27 um here: seen, not rounded away)
    mid = 0.5 * (r[1:] + r[:-1])
    between = FloorSurface(V, tags, mid)
    np.testing.assert_allclose(between.top_under, -2.0 * R_BALL - 0.5 * (z[1:] + z[:-1]), rtol=0,
                               atol=1e-13 * R_BALL)
    sag = TOP - R_BALL + np.sqrt(R_BALL**2 - mid**2) - between.top_under
    h = np.hypot(np.diff(r), np.diff(z))
    np.testing.assert_allclose(sag, h**2 / (8.0 * R_BALL), rtol=0.05)
