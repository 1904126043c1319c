"""The floor's rectangle mesh: geometry, tags, grading, the cache, and the ball's keys kept (issue 13)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import asdict

import numpy as np
import pytest
from mpi4py import MPI

from impact_fenicsx.geometry.mesh import (
    FloorMeshParameters,
    FloorTag,
    MeshParameters,
    floor_size,
    load_floor_mesh,
    mesh_path,
)

R_BALL = 0.01
# a 30 x 20 mm block under the thesis ball: 0.1 mm at the contact, 1 mm out of the contact zone, 3 mm far away
BASE = FloorMeshParameters(radius=0.03, thickness=0.02, size_contact=1e-4, size_far=1e-3, refine_radius=8e-4,
                           size_max=3e-3, top=-R_BALL)


@pytest.fixture
def cache(shared_tmp_path):
    return shared_tmp_path / "meshes"


def _cells(msh):
    """Centroids, areas and longest edges of the owned cells."""
    local = msh.topology.index_map(2).size_local
    tri = msh.geometry.x[msh.geometry.dofmap[:local], :2]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    return tri.mean(axis=1), area, edges


def _facet_points(msh, facets):
    """The two end points (r, z) of each facet, shape (n, 2, 2)."""
    from dolfinx.mesh import entities_to_geometry

    if len(facets) == 0:  # entities_to_geometry crashes on an empty list (a rank without this side)
        return np.zeros((0, 2, 2))
    nodes = entities_to_geometry(msh, 1, np.asarray(facets, dtype=np.int32))
    return msh.geometry.x[nodes.reshape(-1), :2].reshape(-1, 2, 2)


def test_rectangle_tags_and_area(cache):
    msh, cell_tags, facets, generated = load_floor_mesh(BASE, MPI.COMM_WORLD, cache)
    assert generated
    comm = msh.comm
    _, area, _ = _cells(msh)
    # a rectangle is meshed exactly by straight-edged triangles: the area is radius * thickness up to rounding
    # (1e-12 relative: ~3000 areas of about 1e-7 m^2 summed in double precision)
    assert comm.allreduce(area.sum()) == pytest.approx(BASE.radius * BASE.thickness, rel=1e-12)
    assert comm.allreduce(len(cell_tags.find(FloorTag.DOMAIN))) == msh.topology.index_map(2).size_global
    top, bottom = BASE.top, BASE.top - BASE.thickness
    where = {FloorTag.AXIS: (0, 0.0), FloorTag.OUTER: (0, BASE.radius), FloorTag.TOP: (1, top),
             FloorTag.BOTTOM: (1, bottom)}
    side_length = {FloorTag.AXIS: BASE.thickness, FloorTag.OUTER: BASE.thickness, FloorTag.TOP: BASE.radius,
                   FloorTag.BOTTOM: BASE.radius}
    n_owned_facets = msh.topology.index_map(1).size_local
    tagged = 0
    for tag, (coord, value) in where.items():
        ids = facets.find(tag)
        ids = ids[ids < n_owned_facets]
        pts = _facet_points(msh, ids)
        off = comm.allreduce(float(np.abs(pts[..., coord] - value).max(initial=0.0)), op=MPI.MAX)
        assert off < 1e-15, tag  # gmsh writes the corner coordinates it was given: exact up to rounding
        length = comm.allreduce(float(np.linalg.norm(pts[:, 1] - pts[:, 0], axis=1).sum()))
        assert length == pytest.approx(side_length[tag], rel=1e-12), tag  # the facets cover the whole side
        tagged += comm.allreduce(len(ids))
    # every exterior facet is on one of the four sides: the tagged ones are exactly the boundary
    from dolfinx.mesh import exterior_facet_indices

    exterior = np.count_nonzero(exterior_facet_indices(msh.topology) < n_owned_facets)
    assert tagged == comm.allreduce(exterior)


def test_size_field_closed_form():
    """floor_size by hand: size_contact to refine_radius, slope 0.2 to size_far (reached 5 (1 - 0.1) mm = 4.5 mm
    later), then at the same slope on to size_max (reached 5 (3 - 1) mm = 10 mm later); a plateau with
    far_radius."""
    d = np.array([0.0, 8e-4, 8e-4 + 2.5e-3, 5.3e-3, 5.3e-3 + 5e-3, 15.3e-3, 0.1])
    expect = np.array([1e-4, 1e-4, 6e-4, 1e-3, 2e-3, 3e-3, 3e-3])
    assert floor_size(BASE, d) == pytest.approx(expect, rel=1e-12)
    plateau = dataclasses.replace(BASE, far_radius=0.01)  # size_far out to 10 mm, then the ramp
    d_plateau = np.array([0.0, 8e-4, 3.3e-3, 5.3e-3, 1e-2, 1.5e-2, 2e-2, 0.1])
    expect_plateau = np.array([1e-4, 1e-4, 6e-4, 1e-3, 1e-3, 2e-3, 3e-3, 3e-3])
    assert floor_size(plateau, d_plateau) == pytest.approx(expect_plateau, rel=1e-12)
    ball_like = dataclasses.replace(BASE, size_max=BASE.size_far)  # size_max = size_far: the ball's field
    assert floor_size(ball_like, d) == pytest.approx(np.minimum(expect, 1e-3), rel=1e-12)
    with pytest.raises(ValueError, match="size_contact <= size_far <= size_max"):
        FloorMeshParameters(0.03, 0.02, 1e-4, 1e-3, 8e-4, 5e-4, -R_BALL)


def test_refined_under_the_contact_and_graded_beyond(cache):
    msh, _, _, _ = load_floor_mesh(BASE, MPI.COMM_WORLD, cache)
    comm = msh.comm
    centre, _, edges = _cells(msh)
    d = np.hypot(centre[:, 0], centre[:, 1] - BASE.top)
    near = np.concatenate(comm.allgather(edges[d < 0.8 * BASE.refine_radius]))
    # size_contact under the contact: 20 % and 60 % slack for gmsh's size field, which is a target, not a bound
    # (the ball's mesh test takes the same)
    assert near.max() < 1.6 * BASE.size_contact
    assert np.median(near) == pytest.approx(BASE.size_contact, rel=0.2)
    # everywhere, the longest edge follows the closed-form target at the centroid: median within 15 %, all
    # within a factor 0.5 .. 1.6 (a triangle's longest edge spans a size range of about 0.2 of itself)
    ratio = np.concatenate(comm.allgather(edges / floor_size(BASE, d)))
    assert np.median(ratio) == pytest.approx(1.0, rel=0.15)
    assert 0.5 < ratio.min() and ratio.max() < 1.6
    far = np.concatenate(comm.allgather(edges[d > 0.02]))
    assert np.median(far) == pytest.approx(BASE.size_max, rel=0.2)


def test_a_large_block_stays_small(cache):
    """A 20 x 20 cm steel block at 40 um under the contact (the issue's benchmark resolution): graded to 1 cm far
    away, it has a few thousand triangles, where size_far (1 mm) throughout would need
    0.04 m^2 / (sqrt(3)/4 (1 mm)^2) = 92 000 equilateral ones."""
    block = FloorMeshParameters(radius=0.2, thickness=0.2, size_contact=40e-6, size_far=1e-3, refine_radius=1e-3,
                                size_max=1e-2, top=-R_BALL)
    msh, _, _, _ = load_floor_mesh(block, MPI.COMM_WORLD, cache)
    n_cells = msh.topology.index_map(2).size_global
    # the refined half disk alone: pi/2 (1 mm)^2 / (sqrt(3)/4 (40 um)^2) = 2270 triangles; measured 3054 in all
    assert 2270 < n_cells < 10_000
    _, _, edges = _cells(msh)
    assert msh.comm.allreduce(edges.max(), op=MPI.MAX) < 1.6 * block.size_max


def test_cache_reuses_and_keys_differ(cache):
    _, _, _, first = load_floor_mesh(BASE, MPI.COMM_WORLD, cache)
    _, _, _, again = load_floor_mesh(BASE, MPI.COMM_WORLD, cache)
    assert first and not again
    path = mesh_path(BASE, cache)
    assert path.name.startswith("floor-") and path.exists()
    for field in (f.name for f in dataclasses.fields(BASE)):
        value = getattr(BASE, field)
        changed = dataclasses.replace(BASE, **{field: value * 1.01 if value else 1e-3})
        assert changed.key() != BASE.key(), field
        assert mesh_path(changed, cache) != path
    assert dataclasses.replace(BASE).key() == BASE.key()
    with pytest.raises(TypeError, match="FloorMeshParameters"):
        load_floor_mesh(MeshParameters(R_BALL, 1e-4, 1e-3, 8e-4, 1.2e-3), MPI.COMM_WORLD, cache)


def test_the_ball_keeps_its_cache_keys():
    """The refactor shares the digest with the floor: the ball's key is still the one of the original code
    (sha256 of the fields as float hex, the generator version 1 and gmsh's version), so no cached ball mesh is
    regenerated."""
    import gmsh

    p = MeshParameters(R_BALL, 1e-4, 1e-3, 8e-4, 1.2e-3)
    data = {k: float(v).hex() for k, v in asdict(p).items()}
    data["generator"] = 1
    data["gmsh"] = gmsh.__version__
    expect = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:20]
    assert p.key() == expect
    assert mesh_path(p).name == f"ball-{expect}.msh"


def test_a_spherical_floor_is_the_ball_mirrored_node_for_node(cache):
    """floor.shape = "sphere": the ball's half disk (the same parameters) mirrored about z = top, so that the
    two meshes of equal balls are mirror images (x, -2R - z) to round-off; the contact arc is the floor's top
    face, the rest of the circle its free surface; the area is that of the ball's mesh; facet normals stay
    outward (divergence theorem: int (x - c) . n ds = 2 A)."""
    import ufl
    from dolfinx import fem

    from impact_fenicsx.geometry.mesh import FloorSphereMeshParameters, Tag, load_mesh

    comm = MPI.COMM_WORLD
    sphere = FloorSphereMeshParameters(R_BALL, 1.6e-4, 1e-3, 1.3e-3, 1.7e-3, -R_BALL)
    ball_msh, _, ball_tags, _ = load_mesh(sphere.ball, comm, cache)
    msh, _, tags, _ = load_floor_mesh(sphere, comm, cache)
    assert mesh_path(sphere, cache).name.startswith("floorsphere-")

    def nodes(m, mirror):
        x = np.concatenate(comm.allgather(m.geometry.x[: m.geometry.index_map().size_local, :2]))
        if mirror:
            x = np.c_[x[:, 0], -2.0 * R_BALL - x[:, 1]]
        return x[np.lexsort((np.round(x[:, 1], 12), np.round(x[:, 0], 12)))]

    assert np.abs(nodes(msh, False) - nodes(ball_msh, True)).max() < 1e-15 * R_BALL
    count = {t: comm.allreduce(len(tags.find(int(t)))) for t in FloorTag}
    ball_count = {t: comm.allreduce(len(ball_tags.find(int(t)))) for t in Tag}
    assert (count[FloorTag.TOP], count[FloorTag.SURFACE], count[FloorTag.AXIS]) == (
        ball_count[Tag.CONTACT], ball_count[Tag.SURFACE], ball_count[Tag.AXIS])
    assert count[FloorTag.BOTTOM] == count[FloorTag.OUTER] == 0

    def area(m):
        return comm.allreduce(fem.assemble_scalar(fem.form(1.0 * ufl.dx(domain=m))))

    a = area(msh)
    assert a == pytest.approx(area(ball_msh), rel=1e-13) and 0.995 * np.pi * R_BALL**2 / 2 < a < np.pi * R_BALL**2 / 2
    x, n = ufl.SpatialCoordinate(msh), ufl.FacetNormal(msh)
    centre = ufl.as_vector((0.0, -2.0 * R_BALL))
    flux = comm.allreduce(fem.assemble_scalar(fem.form(ufl.dot(x - centre, n) * ufl.ds(domain=msh))))
    assert flux == pytest.approx(2.0 * a, rel=1e-12)
