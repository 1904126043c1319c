"""The meridian sections of the two bodies, meshed with gmsh and cached in meshes/.

The ball (`MeshParameters`, `Tag`): a half disk r >= 0, SI units (metres), centre at the origin, radius R; the
rigid floor is the plane z = -R, so the ball touches it first at the south pole (0, -R). The boundary has three
physical groups: the symmetry axis r = 0, the contact candidate arc (from the south pole out to
`contact_arc_radius`) and the rest of the outer surface. Element size is `size_contact` within `refine_radius`
of the south pole and grows linearly to `size_far`.

The deformable floor (`FloorMeshParameters`, `FloorTag`): the rectangle r in [0, radius], z in [top - thickness,
top], the meridian section of a cylinder under the ball, whose top face z = top (= -R) the south pole touches at
t = 0. The same refinement at (0, top), then the far field is graded on to `size_max`, so that a large block
stays small (thousands, not millions, of triangles).

Both meshes are cached by a digest of their parameters (rank 0 generates, under a temporary name renamed when
complete) and distributed with the same deterministic partitioner. This is the only module that touches gmsh.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from enum import IntEnum
from pathlib import Path
from typing import ClassVar

import numpy as np
from mpi4py import MPI

MESH_DIR = Path(__file__).resolve().parents[2] / "meshes"
GENERATOR_VERSION = 1  # bump when the ball's geometry or size field below changes: it is part of the cache key
FLOOR_GENERATOR_VERSION = 1  # the same for the floor's
GRADING_FACTOR = 5.0  # m of distance per m of element size: the size grows by 0.2 of the distance (about 20 %
#                       from one element layer to the next)


class Tag(IntEnum):
    """gmsh physical tags of the ball's half-disk mesh."""

    DOMAIN = 1
    AXIS = 11
    SURFACE = 12
    CONTACT = 13


class FloorTag(IntEnum):
    """gmsh physical tags of the floor's rectangle, or of a spherical floor's half disk (numbers distinct from
    the ball's `Tag`)."""

    DOMAIN = 2
    AXIS = 21  # r = 0
    TOP = 22  # the contact face: z = top (rectangle), the arc about the north pole (sphere)
    BOTTOM = 23  # z = top - thickness (rectangle)
    OUTER = 24  # r = radius (rectangle)
    SURFACE = 25  # the rest of a spherical floor's surface (free)


def _digest(p, version: int, **extra) -> str:
    """A digest of the dataclass `p`'s fields (exact: as float hex), the generator version and gmsh's version."""
    import gmsh

    data = {k: float(np.float64(v)).hex() for k, v in asdict(p).items()}
    data["generator"] = version
    data["gmsh"] = gmsh.__version__
    data.update(extra)
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:20]


@dataclass(frozen=True)
class MeshParameters:
    """What determines the ball's mesh, and so its cache key (all lengths in metres)."""

    radius: float
    size_contact: float
    size_far: float
    refine_radius: float
    contact_arc_radius: float

    prefix: ClassVar[str] = "ball"  # of the cached file's name

    def key(self) -> str:
        """Cache key: a digest of the parameters, the generator version and the gmsh version."""
        return _digest(self, GENERATOR_VERSION)


@dataclass(frozen=True)
class FloorMeshParameters:
    """What determines the floor's mesh, and so its cache key (all lengths in metres).

    The rectangle r in [0, radius], z in [top - thickness, top]. Element size, with d the distance to the
    contact point (0, top): `size_contact` for d <= refine_radius, growing as the ball's (slope 0.2) to
    `size_far`, kept at size_far out to d = far_radius (0: not at all), then growing at the same slope to
    `size_max`. size_max = size_far gives the ball's size field.
    """

    radius: float
    thickness: float
    size_contact: float
    size_far: float
    refine_radius: float
    size_max: float
    top: float
    far_radius: float = 0.0

    prefix: ClassVar[str] = "floor"

    def __post_init__(self):
        if not (self.radius > 0 and self.thickness > 0 and self.refine_radius >= 0 and self.far_radius >= 0):
            raise ValueError(f"floor mesh: radius, thickness must be > 0, refine_radius, far_radius >= 0: {self}")
        if not 0 < self.size_contact <= self.size_far <= self.size_max:
            raise ValueError(f"floor mesh: need 0 < size_contact <= size_far <= size_max: {self}")

    def key(self) -> str:
        """Cache key: a digest of the parameters, the floor generator's version and the gmsh version."""
        return _digest(self, FLOOR_GENERATOR_VERSION, body="floor")


def grading_length(p: MeshParameters | FloorMeshParameters) -> float:
    """Distance over which the size grows from size_contact to size_far (slope <= 0.2: about 20 % a layer)."""
    return GRADING_FACTOR * (p.size_far - p.size_contact)


def _threshold(field, dist: int, size_min: float, size_max: float, dist_min: float) -> int:
    """A gmsh Threshold field: size_min up to dist_min from the distance field, then growing at slope 0.2."""
    thr = field.add("Threshold")
    field.setNumber(thr, "InField", dist)
    field.setNumber(thr, "SizeMin", size_min)
    field.setNumber(thr, "SizeMax", size_max)
    field.setNumber(thr, "DistMin", dist_min)
    field.setNumber(thr, "DistMax", dist_min + GRADING_FACTOR * (size_max - size_min))
    return thr


def _mesh_and_write(field, background: int, path: Path) -> None:
    """Frontal-Delaunay triangles sized by the background field only; write gmsh 4.1 to `path`."""
    import gmsh

    field.setAsBackgroundMesh(background)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.Algorithm", 6)  # Frontal-Delaunay: well-shaped triangles
    gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
    gmsh.model.mesh.generate(2)
    gmsh.write(str(path))


def _generate_ball(p: MeshParameters, path: Path) -> None:
    """Mesh the half disk with gmsh and write it to `path` (gmsh 4.1 format). Serial, rank 0 only."""
    import gmsh

    R = p.radius
    arc_r = min(p.contact_arc_radius, 0.999 * R)
    theta = np.arcsin(arc_r / R)  # polar angle of the arc end, measured from the south pole
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("ball")
        geo = gmsh.model.geo
        centre = geo.addPoint(0.0, 0.0, 0.0)
        south = geo.addPoint(0.0, -R, 0.0)
        arc_end = geo.addPoint(R * np.sin(theta), -R * np.cos(theta), 0.0)
        equator = geo.addPoint(R, 0.0, 0.0)
        north = geo.addPoint(0.0, R, 0.0)
        contact_arc = geo.addCircleArc(south, centre, arc_end)
        lower = geo.addCircleArc(arc_end, centre, equator)
        upper = geo.addCircleArc(equator, centre, north)
        axis = geo.addLine(north, south)
        loop = geo.addCurveLoop([contact_arc, lower, upper, axis])
        surface = geo.addPlaneSurface([loop])
        geo.synchronize()
        gmsh.model.addPhysicalGroup(2, [surface], Tag.DOMAIN)
        gmsh.model.addPhysicalGroup(1, [axis], Tag.AXIS)
        gmsh.model.addPhysicalGroup(1, [lower, upper], Tag.SURFACE)
        gmsh.model.addPhysicalGroup(1, [contact_arc], Tag.CONTACT)

        field = gmsh.model.mesh.field
        dist = field.add("Distance")
        field.setNumbers(dist, "PointsList", [south])
        thr = _threshold(field, dist, p.size_contact, p.size_far, p.refine_radius)
        _mesh_and_write(field, thr, path)
    finally:
        gmsh.finalize()


def floor_size(p: FloorMeshParameters, d: np.ndarray) -> np.ndarray:
    """The target element size (m) at distance d (m) from the contact point (0, top): the closed form of the
    background field of `_generate_floor`, min(A, B) with A the ramp size_contact -> size_max from
    refine_radius and B the ramp size_far -> size_max from the end of the near grading (or far_radius)."""
    d = np.asarray(d, dtype=float)
    a = np.clip(p.size_contact + (d - p.refine_radius) / GRADING_FACTOR, p.size_contact, p.size_max)
    b = np.clip(p.size_far + (d - _plateau_end(p)) / GRADING_FACTOR, p.size_far, p.size_max)
    return np.minimum(a, b)


def _plateau_end(p: FloorMeshParameters) -> float:
    """Distance from (0, top) out to which the floor's size stays at size_far (m)."""
    return max(p.refine_radius + grading_length(p), p.far_radius)


def _generate_floor(p: FloorMeshParameters, path: Path) -> None:
    """Mesh the floor's rectangle with gmsh and write it to `path` (gmsh 4.1 format). Serial, rank 0 only.

    Size field min(A, B) of two Threshold fields of the distance d to (0, top): A grows at slope 0.2 from
    size_contact (d <= refine_radius) to size_max, B from size_far (d <= the plateau's end) to size_max; A is
    the smaller near the contact, B beyond (where A has passed size_far), so the size is continuous.
    """
    import gmsh

    top, bottom, R = p.top, p.top - p.thickness, p.radius
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("floor")
        geo = gmsh.model.geo
        axis_bottom = geo.addPoint(0.0, bottom, 0.0)
        outer_bottom = geo.addPoint(R, bottom, 0.0)
        outer_top = geo.addPoint(R, top, 0.0)
        contact = geo.addPoint(0.0, top, 0.0)
        bottom_line = geo.addLine(axis_bottom, outer_bottom)
        outer_line = geo.addLine(outer_bottom, outer_top)
        top_line = geo.addLine(outer_top, contact)
        axis_line = geo.addLine(contact, axis_bottom)
        loop = geo.addCurveLoop([bottom_line, outer_line, top_line, axis_line])
        surface = geo.addPlaneSurface([loop])
        geo.synchronize()
        gmsh.model.addPhysicalGroup(2, [surface], FloorTag.DOMAIN)
        gmsh.model.addPhysicalGroup(1, [axis_line], FloorTag.AXIS)
        gmsh.model.addPhysicalGroup(1, [top_line], FloorTag.TOP)
        gmsh.model.addPhysicalGroup(1, [bottom_line], FloorTag.BOTTOM)
        gmsh.model.addPhysicalGroup(1, [outer_line], FloorTag.OUTER)

        field = gmsh.model.mesh.field
        dist = field.add("Distance")
        field.setNumbers(dist, "PointsList", [contact])
        near = _threshold(field, dist, p.size_contact, p.size_max, p.refine_radius)
        far = _threshold(field, dist, p.size_far, p.size_max, _plateau_end(p))
        both = field.add("Min")
        field.setNumbers(both, "FieldsList", [near, far])
        _mesh_and_write(field, both, path)
    finally:
        gmsh.finalize()


@dataclass(frozen=True)
class FloorSphereMeshParameters:
    """A spherical floor (a second ball under the first, floor.shape = "sphere"): the ball's half disk of radius
    `radius` (its parameters as in `MeshParameters`) mirrored about z = top, so that its north pole is at
    (0, top), where the ball's south pole touches it at t = 0, and its centre at (0, top - radius). For equal
    spheres the two meshes are mirror images node for node: the discrete problem has the symmetry of the
    continuous one (docs/floor.md, two balls head-on)."""

    radius: float
    size_contact: float
    size_far: float
    refine_radius: float
    contact_arc_radius: float
    top: float

    prefix: ClassVar[str] = "floorsphere"

    def key(self) -> str:
        return _digest(self, GENERATOR_VERSION, body="floorsphere")

    @property
    def ball(self) -> MeshParameters:
        return MeshParameters(self.radius, self.size_contact, self.size_far, self.refine_radius,
                              self.contact_arc_radius)


def _generate_floor_sphere(p: FloorSphereMeshParameters, path: Path) -> None:
    """The ball's mesh of p.ball, mirrored (z -> top - radius - z) and tagged as a floor: CONTACT -> TOP,
    SURFACE -> SURFACE, AXIS -> AXIS. Serial, rank 0 only. The mirror reverses the triangles' orientation,
    which the forms do not see (FFCx integrates with |det J|, and J^-T keeps the facet normals outward)."""
    import gmsh

    _generate_ball(p.ball, path)
    renamed = {Tag.DOMAIN: FloorTag.DOMAIN, Tag.AXIS: FloorTag.AXIS, Tag.CONTACT: FloorTag.TOP,
               Tag.SURFACE: FloorTag.SURFACE}
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
        gmsh.model.mesh.affineTransform([1, 0, 0, 0, 0, -1, 0, p.top - p.radius, 0, 0, 1, 0])
        groups = {tag: (dim, list(gmsh.model.getEntitiesForPhysicalGroup(dim, tag)))
                  for dim, tag in gmsh.model.getPhysicalGroups()}
        gmsh.model.removePhysicalGroups()
        for old, new in renamed.items():
            dim, entities = groups[int(old)]
            gmsh.model.addPhysicalGroup(dim, entities, int(new))
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        gmsh.write(str(path))
    finally:
        gmsh.finalize()


_GENERATORS: dict[type, Callable[..., None]] = {MeshParameters: _generate_ball, FloorMeshParameters: _generate_floor,
                                                FloorSphereMeshParameters: _generate_floor_sphere}


def mesh_path(p: MeshParameters | FloorMeshParameters, directory: Path = MESH_DIR) -> Path:
    """The cache file of `p`: meshes/ball-<key>.msh or meshes/floor-<key>.msh."""
    return directory / f"{p.prefix}-{p.key()}.msh"


def ensure_mesh_file(p: MeshParameters | FloorMeshParameters, comm: MPI.Comm,
                     directory: Path = MESH_DIR) -> tuple[Path, bool]:
    """Return the cached mesh file for `p` (the ball's or the floor's), generating it on rank 0 if absent.
    Collective on comm.

    The file is written under a temporary name and renamed, so an interrupted generation is never reused.
    Returns (path, generated).
    """
    path = mesh_path(p, directory)
    generated = False
    error = None
    if comm.rank == 0 and not path.exists():
        try:
            directory.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f"{path.stem}.tmp{os.getpid()}.msh")
            _GENERATORS[type(p)](p, tmp)
            os.replace(tmp, path)
            generated = True
        except Exception as exc:  # reported on every rank below
            error = f"mesh generation failed for {p}: {exc}"
    error = comm.bcast(error, root=0)
    if error:
        raise RuntimeError(error)
    generated = comm.bcast(generated, root=0)
    return path, generated


def deterministic_partitioner():
    """A cell partitioner that gives the same partition on every run (SCOTCH's did not, here).

    All cells start on rank 0 (model_to_mesh); they are numbered breadth first through the dual graph from
    cell 0 and cut into `nparts` contiguous, equal chunks: connected, compact parts for the few ranks this
    application uses, and identical from run to run, so that a resumed run adds in the same order as the
    uninterrupted one (checkpoints are compared to 1e-12). Falls back to the default partitioner when the
    cells are not all on one rank.
    """
    from dolfinx import graph
    from dolfinx import mesh as dmesh

    default = graph.partitioner()

    def partition(comm, nparts, g, ghosting):
        counts = comm.allgather(g.num_nodes)
        if sum(c > 0 for c in counts) > 1:
            return default(comm, nparts, g, ghosting)
        n = g.num_nodes
        dest = np.zeros(n, dtype=np.int32)
        if n:
            offsets, links = g.offsets, g.array
            seen = np.zeros(n, dtype=bool)
            order = np.empty(n, dtype=np.int64)
            head = tail = 0
            for start in range(n):  # every component
                if seen[start]:
                    continue
                seen[start] = True
                order[tail] = start
                tail += 1
                while head < tail:
                    c = order[head]
                    head += 1
                    nbrs = links[offsets[c]:offsets[c + 1]]
                    new = nbrs[~seen[nbrs]]
                    seen[new] = True
                    order[tail:tail + len(new)] = new
                    tail += len(new)
            dest[order] = (np.arange(n) * nparts // n).astype(np.int32)
        return graph.adjacencylist(dest.reshape(-1, 1))

    return dmesh.create_cell_partitioner(partition)


def load_mesh(p: MeshParameters | FloorMeshParameters, comm: MPI.Comm = MPI.COMM_WORLD,
              directory: Path = MESH_DIR):
    """Build (or reuse) the mesh of `p` (the ball's or the floor's) and distribute it with the deterministic
    partitioner. Collective on comm.

    Returns (msh, cell_tags, facet_tags, generated); the facet-to-cell connectivity is created.
    """
    import gmsh
    from dolfinx.io import gmshio

    path, generated = ensure_mesh_file(p, comm, directory)
    if comm.rank == 0:
        gmsh.initialize(interruptible=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
    try:
        msh, cell_tags, facet_tags = gmshio.model_to_mesh(gmsh.model, comm, 0, gdim=2,
                                                          partitioner=deterministic_partitioner())
    finally:
        if comm.rank == 0:
            gmsh.finalize()
    msh.topology.create_connectivity(msh.topology.dim - 1, msh.topology.dim)
    return msh, cell_tags, facet_tags, generated


def load_floor_mesh(p: FloorMeshParameters | FloorSphereMeshParameters, comm: MPI.Comm = MPI.COMM_WORLD,
                    directory: Path = MESH_DIR):
    """The floor's mesh (cached, distributed): (msh, cell_tags, facet_tags, generated), tags `FloorTag`.
    Collective on comm."""
    if not isinstance(p, (FloorMeshParameters, FloorSphereMeshParameters)):
        raise TypeError(f"load_floor_mesh needs FloorMeshParameters, not {type(p).__name__}")
    return load_mesh(p, comm, directory)
