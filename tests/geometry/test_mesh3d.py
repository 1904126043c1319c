"""The 3D ball's meshes (full, half, quarter): volume, tagged areas, sides, grading, cache, estimates, refusal,
quality, the distribution over ranks, and the half and full balls as mirror images of the quarter (issue 17,
meshes)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from mpi4py import MPI

from impact_fenicsx.geometry.mesh3d import (Mesh3DParameters, MeshError, Symmetry, Tag3D, estimate_cells,
                                            estimate_memory, load_mesh3d, mesh_path, mesh_quality, tetra_quality)

# collective throughout: also run under mpirun -n 2 (.ci/run)
pytestmark = pytest.mark.parallel

R = 5e-3
CAP = 1.2e-3  # contact_cap_radius: three size_contact
SYMMETRIES = ["none", "half", "quarter"]
FRACTION = {"none": 1.0, "half": 0.5, "quarter": 0.25}


def coarse(symmetry: str, **changes) -> Mesh3DParameters:
    """The coarse test ball: size 0.4 mm at the pole (out to 0.8 mm), 2 mm far away (hundreds of tetrahedra)."""
    return dataclasses.replace(Mesh3DParameters(R, 4e-4, 2e-3, 8e-4, CAP, symmetry), **changes)


@pytest.fixture
def cache(shared_tmp_path):
    return shared_tmp_path / "meshes"


def _sum(comm, value):
    return comm.allreduce(value, op=MPI.SUM)


def _owned_facets(msh, facets, tag):
    """(n, 3, 3) vertex coordinates of the owned facets tagged `tag` (P1 geometry)."""
    tdim = msh.topology.dim
    msh.topology.create_connectivity(tdim - 1, 0)
    msh.topology.create_connectivity(tdim, 0)
    ids = facets.find(int(tag))
    ids = ids[ids < msh.topology.index_map(tdim - 1).size_local]
    f2v = msh.topology.connectivity(tdim - 1, 0)
    c2v = msh.topology.connectivity(tdim, 0)
    # vertex -> geometry node through the cells (for P1 they are different numberings of the same points)
    nverts = msh.topology.index_map(0).size_local + msh.topology.index_map(0).num_ghosts
    node = np.empty(nverts, dtype=np.int64)
    ncells = msh.topology.index_map(tdim).size_local + msh.topology.index_map(tdim).num_ghosts
    cells = np.array([c2v.links(c) for c in range(ncells)]).reshape(-1, 4)
    node[cells.ravel()] = msh.geometry.dofmap[:ncells, :4].ravel()
    verts = np.array([f2v.links(f) for f in ids], dtype=np.int64).reshape(-1, 3)
    return msh.geometry.x[node[verts]]


def _triangles(x):
    """Areas, circumradii and longest edges of triangles x (n, 3, 3)."""
    e = [x[:, 1] - x[:, 0], x[:, 2] - x[:, 1], x[:, 0] - x[:, 2]]
    lengths = np.stack([np.linalg.norm(v, axis=1) for v in e], axis=1)
    area = 0.5 * np.linalg.norm(np.cross(e[0], -e[2]), axis=1)
    circumradius = lengths.prod(axis=1) / (4.0 * area)
    return area, circumradius, lengths.max(axis=1)


@pytest.mark.parametrize("symmetry", SYMMETRIES)
def test_volume_areas_and_tags(symmetry, cache):
    p = coarse(symmetry)
    msh, cells, facets, generated = load_mesh3d(p, MPI.COMM_WORLD, cache)
    comm = msh.comm
    assert generated
    f = FRACTION[symmetry]
    c = p.contact_cap_radius
    cap_z = -math.sqrt(R * R - c * c)
    tri = {tag: _owned_facets(msh, facets, tag) for tag in (Tag3D.CONTACT, Tag3D.SURFACE, Tag3D.SYM_Y, Tag3D.SYM_X)}
    stats = {tag: _triangles(x) for tag, x in tri.items()}
    area = {tag: _sum(comm, float(s[0].sum())) for tag, s in stats.items()}
    longest = {tag: comm.allreduce(float(s[2].max()) if len(s[2]) else 0.0, op=MPI.MAX) for tag, s in stats.items()}

    # volume: the inscribed polyhedron. Between a curved boundary triangle and the sphere lies at most the
    # triangle's area times the height R - sqrt(R^2 - rho^2) of the spherical cap over its circumcircle (the
    # triangle lies in that circle's disk); 2 % for the cone from the centre widening outwards
    volume = mesh_quality(msh)["volume"]
    deficit = 4 / 3 * math.pi * R**3 * f - volume
    bound = 1.02 * _sum(comm, sum(float(np.sum(s[0] * (R - np.sqrt(R * R - s[1] ** 2))))
                                  for tag, s in stats.items() if tag in (Tag3D.CONTACT, Tag3D.SURFACE)))
    assert 0.0 < deficit <= bound, (deficit, bound)
    assert deficit > 0.3 * bound  # the deficit is a fair share of the bound (measured 0.73)

    # the cap: the rim polygon's chords (length <= l) cut segments of about l^3 / (12 c) off the circle of
    # radius c, together l^2 / (6 c^2) of the cap's area; flat triangles lose about rho^2 / (2 R^2) more
    exact_cap = 2 * math.pi * R * (R + cap_z) * f
    rel = 1.0 - area[Tag3D.CONTACT] / exact_cap
    bound = 1.1 * (longest[Tag3D.CONTACT] ** 2 / (6 * c * c) + longest[Tag3D.CONTACT] ** 2 / (6 * R * R))
    assert 0.0 < rel <= bound, (rel, bound)
    # the whole curved surface: flat triangles of circumradius rho lose at most rho^2 / (2 R^2) of the area
    sphere = area[Tag3D.CONTACT] + area[Tag3D.SURFACE]
    rel = 1.0 - sphere / (4 * math.pi * R * R * f)
    rho = comm.allreduce(max(float(s[1].max()) if len(s[1]) else 0.0 for tag, s in stats.items()
                             if tag in (Tag3D.CONTACT, Tag3D.SURFACE)), op=MPI.MAX)
    assert 0.0 < rel <= rho**2 / (2 * R * R), (rel, rho)
    # symmetry planes: half disks (quarter), a disk (half); the rim polygon loses l^2 / (6 R^2)
    planes = {"none": {}, "half": {Tag3D.SYM_Y: math.pi * R * R},
              "quarter": {Tag3D.SYM_Y: math.pi * R * R / 2, Tag3D.SYM_X: math.pi * R * R / 2}}[symmetry]
    for tag in (Tag3D.SYM_Y, Tag3D.SYM_X):
        if tag not in planes:
            assert _sum(comm, len(tri[tag])) == 0, tag
            continue
        rel = 1.0 - area[tag] / planes[tag]
        assert 0.0 < rel <= 1.1 * longest[tag] ** 2 / (6 * R * R), (tag, rel)

    # the facets are where their tags say (1e-9 R: gmsh's node placement on the sphere)
    eps = 1e-9 * R
    bad = 0
    for tag, x in tri.items():
        x = x.reshape(-1, 3)
        if tag in (Tag3D.CONTACT, Tag3D.SURFACE):
            bad += int(np.any(np.abs(np.linalg.norm(x, axis=1) - R) > eps))
        if tag == Tag3D.CONTACT:
            bad += int(np.any(np.hypot(x[:, 0], x[:, 1]) > c + eps) or np.any(x[:, 2] > cap_z + eps))
        if tag == Tag3D.SURFACE:  # outside the cap: no facet entirely below the rim
            bad += int(np.any(tri[tag][:, :, 2].max(axis=1) < cap_z - eps))
        if tag == Tag3D.SYM_Y:
            bad += int(np.any(np.abs(x[:, 1]) > eps))
        if tag == Tag3D.SYM_X:
            bad += int(np.any(np.abs(x[:, 0]) > eps))
    assert comm.allreduce(bad) == 0
    # every vertex on the model's side of its symmetry planes
    x = msh.geometry.x
    if symmetry in ("half", "quarter"):
        assert comm.allreduce(float(x[:, 1].min()), op=MPI.MIN) >= -eps
    if symmetry == "quarter":
        assert comm.allreduce(float(x[:, 0].min()), op=MPI.MIN) >= -eps
    # all tetrahedra in DOMAIN
    local = msh.topology.index_map(3).size_local
    assert _sum(comm, int(np.sum(cells.values[cells.indices < local] == Tag3D.DOMAIN))) == \
        msh.topology.index_map(3).size_global


def _edges_near_pole(msh, within):
    """The edge lengths of the owned cells whose centroid lies within `within` of the south pole, gathered."""
    local = msh.topology.index_map(3).size_local
    x = msh.geometry.x[msh.geometry.dofmap[:local, :4]]
    near = np.linalg.norm(x.mean(axis=1) - [0.0, 0.0, -R], axis=1) < within
    pairs = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    lengths = np.concatenate([np.linalg.norm(x[near, i] - x[near, j], axis=1) for i, j in pairs])
    return np.concatenate(msh.comm.allgather(lengths))


@pytest.mark.parametrize("symmetry", SYMMETRIES)
def test_size_at_the_pole(symmetry, cache):
    """Edges of the cells within 2 size_contact of the pole: median within 30 % of size_contact (gmsh's size
    is a target; the refined zone reaches 2 size_contact from the pole)."""
    p = coarse(symmetry)
    msh, *_ = load_mesh3d(p, MPI.COMM_WORLD, cache)
    edges = _edges_near_pole(msh, 2 * p.size_contact)
    assert len(edges) >= 6 * 4  # a handful of cells at least
    assert np.median(edges) == pytest.approx(p.size_contact, rel=0.3)


def test_size_at_the_pole_thesis_ball(cache):
    """The quarter thesis ball at 80 um (size_far 1 mm): the same 30 % on the cells within 2 size_contact."""
    p = Mesh3DParameters(R, 8e-5, 1e-3, 5e-4, 6e-4, "quarter")
    msh, *_ = load_mesh3d(p, MPI.COMM_WORLD, cache)
    edges = _edges_near_pole(msh, 2 * p.size_contact)
    assert np.median(edges) == pytest.approx(p.size_contact, rel=0.3)


def test_cache_and_key(cache):
    p = coarse("quarter")
    _, _, _, first = load_mesh3d(p, MPI.COMM_WORLD, cache)
    msh, _, _, again = load_mesh3d(p, MPI.COMM_WORLD, cache)
    assert first and not again
    assert mesh_path(p, cache).exists() and mesh_path(p, cache).name.startswith("ball3d-quarter-")
    assert dataclasses.replace(p).key() == p.key()
    assert Mesh3DParameters(R, 4e-4, 2e-3, 8e-4, CAP, Symmetry.QUARTER).key() == p.key()
    for field in ("radius", "size_contact", "size_far", "refine_radius", "contact_cap_radius"):
        assert dataclasses.replace(p, **{field: getattr(p, field) * 0.99}).key() != p.key(), field
    keys = {dataclasses.replace(p, symmetry=s).key() for s in SYMMETRIES} | {dataclasses.replace(p, degree=2).key()}
    assert len(keys) == 4
    assert not any(path.name.count(".tmp") for path in cache.iterdir())


@pytest.mark.parametrize("p", [coarse("none"), coarse("half"), coarse("quarter"),
                               Mesh3DParameters(R, 8e-5, 1e-3, 5e-4, 6e-4, "quarter"),
                               Mesh3DParameters(R, 4e-5, 1e-3, 5e-4, 6e-4, "quarter")],
                         ids=["coarse-none", "coarse-half", "coarse-quarter", "thesis-80um", "thesis-40um"])
def test_estimate_cells(p, cache):
    msh, *_ = load_mesh3d(p, MPI.COMM_WORLD, cache)
    cells = msh.topology.index_map(3).size_global
    assert 1 / 1.5 < cells / estimate_cells(p) < 1.5, (cells, estimate_cells(p))


@pytest.mark.parametrize("hxt", [False, True], ids=["delaunay", "hxt"])
def test_generation_is_deterministic(hxt, cache, monkeypatch):
    """Two generations write the same file (one gmsh thread), with Delaunay and with HXT (large meshes)."""
    from impact_fenicsx.geometry import mesh3d

    if hxt:
        monkeypatch.setattr(mesh3d, "HXT_ABOVE_CELLS", 0)
    p = coarse("quarter")
    files = []
    for name in ("a", "b"):
        load_mesh3d(p, MPI.COMM_WORLD, cache / name)
        files.append(mesh_path(p, cache / name).read_bytes())
    assert files[0] == files[1]
    msh, *_ = load_mesh3d(p, MPI.COMM_WORLD, cache / "a")
    q = mesh_quality(msh)
    assert q["radius_ratio_min"] > 0.2  # measured 0.31 (Delaunay), 0.35 (HXT)
    assert 1 / 1.5 < q["cells"] / estimate_cells(p) < 1.5


def test_refused_before_meshing(cache):
    p = coarse("quarter")
    with pytest.raises(MeshError, match=f"about {estimate_cells(p):,} tetrahedra.*max_cells = 100"):
        load_mesh3d(p, MPI.COMM_WORLD, cache, max_cells=100)
    assert not mesh_path(p, cache).exists()
    # a micrometre mesh: far more memory than any machine of ours (the cell limit lifted)
    tiny = coarse("quarter", size_contact=1e-6, size_far=1e-6)
    need = estimate_memory(tiny, ranks=MPI.COMM_WORLD.size)
    assert need > 1e14
    with pytest.raises(MeshError, match=rf"needs about {need / 1e9:.1f} GB"):
        load_mesh3d(tiny, MPI.COMM_WORLD, cache, max_cells=10**15)
    assert not mesh_path(tiny, cache).exists()


def test_estimate_memory_grows_with_the_mesh_and_the_degree():
    p = Mesh3DParameters(R, 4e-5, 1e-3, 5e-4, 6e-4, "quarter")
    finer = dataclasses.replace(p, size_contact=1e-5)
    assert estimate_memory(finer) > estimate_memory(p)
    assert estimate_memory(p, degree=2) > estimate_memory(p, degree=1)


@pytest.mark.parametrize("changes, key", [({"symmetry": "eighth"}, "symmetry"),
                                          ({"contact_cap_radius": R}, "contact_cap_radius"),
                                          ({"size_contact": 3e-3}, "size_contact"), ({"degree": 3}, "degree"),
                                          ({"radius": -1.0}, "radius")])
def test_bad_parameters_name_the_key(changes, key):
    with pytest.raises(ValueError, match=rf"{key} = .*must be"):
        dataclasses.replace(coarse("quarter"), **changes)


def test_tetra_quality_of_known_tetrahedra():
    regular = np.array([[[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]], dtype=float)
    ratio, dihedral, volume = tetra_quality(regular)
    assert ratio[0] == pytest.approx(1.0, rel=1e-12)
    assert dihedral[0] == pytest.approx(math.acos(1 / 3), rel=1e-12)  # 70.53 degrees
    assert volume[0] == pytest.approx(8 / 3, rel=1e-12)  # the cube's 8 minus four corners of 4/3
    right = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]], dtype=float)
    ratio, dihedral, volume = tetra_quality(right)
    # r_in = 1 / (3 + sqrt 3), r_out = sqrt 3 / 2
    assert ratio[0] == pytest.approx(3 / (3 + math.sqrt(3)) / (math.sqrt(3) / 2), rel=1e-12)
    assert dihedral[0] == pytest.approx(math.acos(1 / math.sqrt(3)), rel=1e-12)  # at the slanted edges: 54.7 deg
    flat = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]], dtype=float)
    assert tetra_quality(flat)[0][0] == 0.0


def test_mesh_quality_of_the_coarse_ball(cache):
    """Measured on this mesh: radius ratio min 0.31, median 0.78; smallest dihedral 14.6 degrees."""
    msh, *_ = load_mesh3d(coarse("quarter"), MPI.COMM_WORLD, cache)
    q = mesh_quality(msh)
    assert q["cells"] == msh.topology.index_map(3).size_global
    assert q["vertices"] == msh.topology.index_map(0).size_global
    assert q["radius_ratio_min"] > 0.2 and q["dihedral_min_deg"] > 10.0
    assert 0.7 < q["radius_ratio_median"] < 0.9


def test_distributed_like_the_file(cache):
    """The distributed mesh has the file's tetrahedra (count and volume), and with several ranks none holds
    them all."""
    import gmsh

    comm = MPI.COMM_WORLD
    p = coarse("half")
    msh, *_ = load_mesh3d(p, comm, cache)
    q = mesh_quality(msh)
    reference = None
    if comm.rank == 0:
        gmsh.initialize(interruptible=False)
        try:
            gmsh.option.setNumber("General.Terminal", 0)
            gmsh.open(str(mesh_path(p, cache)))
            _, tags, nodes = gmsh.model.mesh.getElements(3)
            node_tags, coords, _ = gmsh.model.mesh.getNodes()
            xyz = np.empty((int(node_tags.max()) + 1, 3))
            xyz[node_tags] = coords.reshape(-1, 3)
            tets = xyz[nodes[0].reshape(-1, 4)]
            reference = (len(tags[0]), float(tetra_quality(tets)[2].sum()))
        finally:
            gmsh.finalize()
    count, volume = comm.bcast(reference, root=0)
    assert q["cells"] == count
    assert q["volume"] == pytest.approx(volume, rel=1e-12)  # the same tetrahedra summed in another order
    local = msh.topology.index_map(3).size_local
    if comm.size > 1:
        assert comm.allreduce(local, op=MPI.MAX) < count


def test_p2_geometry_is_closer_to_the_sphere(cache):
    """Curved 10-node tetrahedra: the volume deficit falls from O(h^2 / R^2) (3.2 % here) to 0.016 %
    (measured); a P2 mesh whose mid-edge nodes missed the sphere would keep the P1 deficit."""
    import ufl
    from dolfinx import fem

    comm = MPI.COMM_WORLD
    deficits = []
    for degree in (1, 2):
        msh, *_ = load_mesh3d(coarse("quarter", degree=degree), comm, cache)
        one = fem.Constant(msh, 1.0)
        volume = comm.allreduce(fem.assemble_scalar(fem.form(one * ufl.dx(domain=msh))), op=MPI.SUM)
        deficits.append(1.0 - volume / (math.pi * R**3 / 3))
    assert 0.0 < deficits[0] < 0.05
    assert abs(deficits[1]) < 0.02 * deficits[0], deficits


def _gathered_nodes(msh):
    """The geometry nodes owned by each rank, gathered on every rank ((n, 3))."""
    local = msh.geometry.index_map().size_local
    return np.concatenate(msh.comm.allgather(msh.geometry.x[:local]))


def _mirrored(x, axis):
    """The nodes x and their mirror images in x[axis] -> -x[axis], those on the plane (within 1e-12 R) once,
    at exactly 0."""
    x = x.copy()
    on = np.abs(x[:, axis]) <= 1e-12 * R
    x[on, axis] = 0.0
    image = x[~on]
    image[:, axis] *= -1.0
    return np.vstack([x, image])


def _sorted_rows(x):
    return x[np.lexsort(x.T[::-1])]


@pytest.mark.parametrize("degree", [1, 2])
@pytest.mark.parametrize("symmetry", ["half", "none"])
def test_half_and_full_are_mirror_images_of_the_quarter(symmetry, degree, cache):
    """The half ball is the quarter plus its mirror image in x = 0, the full ball the half plus its image in
    y = 0: the same nodes (reflected), twice (four times) the cells, the volume and the tagged areas.

    Tolerances: the nodes are the quarter's coordinates negated (exact; the plane's nodes, 5e-19 m off x = 0
    in gmsh's quarter, set to 0), checked to 1e-15 R; volumes and areas are the same numbers summed in another
    order over ranks and cells (under 10^4 terms): 1e-12 relative (measured 2e-16)."""
    from scipy.spatial import cKDTree

    import ufl
    from dolfinx import fem

    comm = MPI.COMM_WORLD
    factor = {"half": 2, "none": 4}[symmetry]
    meshes = {s: load_mesh3d(coarse(s, degree=degree), comm, cache) for s in ("quarter", symmetry)}
    (quarter, _, quarter_facets, _), (msh, _, facets, generated) = meshes["quarter"], meshes[symmetry]
    assert generated

    # the node set: the quarter's, mirrored once (half) or twice (full); no two nodes at one point
    expected = _mirrored(_gathered_nodes(quarter), 0)
    if symmetry == "none":
        expected = _mirrored(expected, 1)
    nodes = _gathered_nodes(msh)
    assert nodes.shape == expected.shape
    assert np.abs(_sorted_rows(nodes) - _sorted_rows(expected)).max() <= 1e-15 * R
    assert not cKDTree(nodes).query_pairs(1e-9 * R)  # gmsh's nodes are > 1e-5 m apart
    assert msh.geometry.index_map().size_global == len(expected)

    # cells and volume (the curved P2 geometry through the quadrature: a misplaced mid-edge node changes it)
    assert msh.topology.index_map(3).size_global == factor * quarter.topology.index_map(3).size_global
    q, r = mesh_quality(quarter), mesh_quality(msh)
    assert r["volume"] == pytest.approx(factor * q["volume"], rel=1e-12)
    volume = {name: comm.allreduce(fem.assemble_scalar(fem.form(fem.Constant(m, 1.0) * ufl.dx(domain=m))),
                                   op=MPI.SUM) for name, m in (("quarter", quarter), (symmetry, msh))}
    assert volume[symmetry] == pytest.approx(factor * volume["quarter"], rel=1e-12)
    # every tetrahedron positively oriented (corners in the file's order, kept by DOLFINx for simplices)
    local = msh.topology.index_map(3).size_local
    x = msh.geometry.x[msh.geometry.dofmap[:local, :4]]
    signed = np.einsum("ij,ij->i", x[:, 1] - x[:, 0], np.cross(x[:, 2] - x[:, 0], x[:, 3] - x[:, 0])) / 6.0
    assert comm.allreduce(float(signed.min()) if local else np.inf, op=MPI.MIN) > 0.0

    # the tagged areas: twice (four times) the quarter's; the mirror planes interior (untagged)
    def areas(m, f):
        return {tag: _sum(comm, float(_triangles(_owned_facets(m, f, tag))[0].sum()))
                for tag in (Tag3D.CONTACT, Tag3D.SURFACE, Tag3D.SYM_Y, Tag3D.SYM_X)}

    a, b = areas(quarter, quarter_facets), areas(msh, facets)
    for tag in (Tag3D.CONTACT, Tag3D.SURFACE):
        assert b[tag] == pytest.approx(factor * a[tag], rel=1e-12), tag
    assert b[Tag3D.SYM_X] == 0.0
    assert b[Tag3D.SYM_Y] == (pytest.approx(2 * a[Tag3D.SYM_Y], rel=1e-12) if symmetry == "half" else 0.0)


def test_the_quarter_file_is_meshed_once_and_reflected(cache):
    """A half ball generates the quarter's file first (cached), and its key carries REFLECTED_VERSION, which
    leaves the quarter's key alone."""
    from impact_fenicsx.geometry import mesh3d

    half = coarse("half")
    load_mesh3d(half, MPI.COMM_WORLD, cache)
    quarter = coarse("quarter")
    assert mesh_path(quarter, cache).exists()
    assert not load_mesh3d(quarter, MPI.COMM_WORLD, cache)[3]
    keys = (half.key(), quarter.key(), coarse("none").key())
    mesh3d.REFLECTED_VERSION += 1
    try:
        assert half.key() != keys[0] and coarse("none").key() != keys[2]
        assert quarter.key() == keys[1]
    finally:
        mesh3d.REFLECTED_VERSION -= 1
