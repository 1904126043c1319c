"""The 3D ball (full, half or quarter), meshed with gmsh in tetrahedra and cached in meshes/.

SI units (metres). The ball's centre is at the origin, its radius R; the rigid floor is the plane z = -R, so
the south pole (0, 0, -R) touches it first. The half model keeps y >= 0 (symmetry plane y = 0), the quarter
x >= 0 and y >= 0 (planes y = 0 and x = 0), the full model the whole ball. The boundary is tagged per `Tag3D`:
the spherical cap about the south pole whose points lie within `contact_cap_radius` of the z axis (CONTACT),
the rest of the sphere (SURFACE) and the symmetry planes (SYM_Y, SYM_X).

The quarter is the meridian section {x >= 0, y = 0, x^2 + z^2 <= R^2} revolved about the z axis by pi/2,
with the section's arc split at the cap's edge, so that the cap is its own surface and no surface meets
another at a shallow angle. The half is the quarter plus its mirror image in x -> -x, the full ball the half
plus its mirror image in y -> -y (`_reflect`: the same nodes reflected, the same cells, the nodes of the
mirror plane shared), so that a symmetric load gives the same solution on all three to solver tolerance.
Element size: `size_contact` within `refine_radius` of the south pole, then growing linearly with the distance
at slope 1 / GRADING_FACTOR up to `size_far` (mesh.py's Threshold field). gmsh's 3D Delaunay (HXT for large
meshes: HXT_ABOVE_CELLS) on one thread, deterministic (the same file on every run), then its tetrahedral
optimiser. The half and full balls are written from the quarter's file (generated first, or taken from the
cache) in binary msh 4.1, the coordinates bit for bit.

Cached by a digest of the parameters, generated on rank 0 under a temporary name and renamed, and distributed
with mesh.py's deterministic partitioner from rank 0 (mesh.py's `ensure_mesh_file` does the caching).
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from enum import Enum, IntEnum
from pathlib import Path

import numpy as np
import numpy.typing as npt
from mpi4py import MPI

from impact_fenicsx.geometry import mesh as _mesh2d
from impact_fenicsx.geometry.mesh import (GRADING_FACTOR, MESH_DIR, _digest, _threshold, deterministic_partitioner,
                                          ensure_mesh_file, mesh_path)

GENERATOR3D_VERSION = 2  # bump when the geometry, the tags or the size field below change: part of the cache key
REFLECTED_VERSION = 1  # of the half and full balls made by `_reflect` (bump when it changes): in their cache key
DEFAULT_MAX_CELLS = 20_000_000  # refused above this many estimated tetrahedra (load_mesh3d's max_cells)
# gmsh's 3D algorithm: Delaunay (1) up to this many estimated tetrahedra, HXT (10) above. Both deterministic on
# one thread; on the quarter thesis ball at 10 um (340 000 tetrahedra) Delaunay took 23-29 s, HXT 1.7-1.9 s
# for 291 000 tetrahedra of slightly lower quality (gmsh's gamma min 0.24 against 0.27, median 0.80 against 0.83)
HXT_ABOVE_CELLS = 200_000

# estimate_cells: gmsh's Delaunay + optimiser makes this share of the tetrahedra that regular tetrahedra of
# the target size would need (measured 0.53 to 0.78 from 600 to 590 000 cells, the larger meshes lower)
CELLS_PER_IDEAL_TET = 0.60
# estimate_memory, measured on quarter balls of 58 000 to 590 000 cells (P1) and 76 000 cells (P2):
VERTICES_PER_CELL = 1.0 / 5.0  # 5.2 to 5.7 cells per vertex (fewer near boundaries)
NNZ_PER_ROW = {1: 45.0, 2: 85.0}  # nonzeros per row of the vector stiffness matrix: 42 to 44 (P1), 82 (P2)
GAMG_MATRICES = {1: 1.0, 2: 4.0}  # GAMG's hierarchy in matrices of the fine level: 0.95 (P1), 4.2 (P2)


class MeshError(ValueError):
    """A 3D mesh refused before meshing (too many cells, too little memory); the message gives the estimate."""


class Symmetry(str, Enum):
    """Which part of the ball is meshed: the whole, y >= 0, or x >= 0 and y >= 0."""

    NONE = "none"
    HALF = "half"
    QUARTER = "quarter"

    @property
    def fraction(self) -> float:
        """The meshed part's share of the ball's volume."""
        return {"none": 1.0, "half": 0.5, "quarter": 0.25}[self.value]


class Tag3D(IntEnum):
    """gmsh physical tags of the 3D ball (DOMAIN the tetrahedra, the rest boundary facets)."""

    DOMAIN = 1
    SURFACE = 12  # the sphere outside the contact cap
    CONTACT = 13  # the cap about the south pole: sqrt(x^2 + y^2) <= contact_cap_radius, z < 0
    SYM_Y = 14  # the plane y = 0 (half and quarter)
    SYM_X = 15  # the plane x = 0 (quarter)


@dataclass(frozen=True)
class _Lengths:
    """The lengths of a Mesh3DParameters, for mesh.py's digest (which takes float fields only)."""

    radius: float
    size_contact: float
    size_far: float
    refine_radius: float
    contact_cap_radius: float


@dataclass(frozen=True)
class Mesh3DParameters:
    """What determines the 3D ball's mesh, and so its cache key (all lengths in metres).

    `symmetry` is "none", "half" or "quarter" (or a `Symmetry`); `degree` the geometric order of the
    tetrahedra (1, or 2 for curved 10-node tetrahedra)."""

    radius: float
    size_contact: float
    size_far: float
    refine_radius: float
    contact_cap_radius: float
    symmetry: Symmetry | str
    degree: int = 1

    def __post_init__(self):
        try:
            object.__setattr__(self, "symmetry", Symmetry(self.symmetry))
        except ValueError:
            raise ValueError(f"3D mesh: symmetry = {self.symmetry!r}: must be one of "
                             f"{[s.value for s in Symmetry]}") from None
        checks = [("radius", self.radius > 0, "> 0"),
                  ("size_contact", 0 < self.size_contact <= self.size_far, f"in (0, size_far = {self.size_far}]"),
                  ("size_far", self.size_far > 0, "> 0"),
                  ("refine_radius", self.refine_radius >= 0, ">= 0"),
                  ("contact_cap_radius", 0 < self.contact_cap_radius < self.radius,
                   f"in (0, radius = {self.radius})"),
                  ("degree", self.degree in (1, 2), "1 or 2")]
        for name, ok, allowed in checks:
            if not ok:
                raise ValueError(f"3D mesh: {name} = {getattr(self, name)!r}: must be {allowed}")

    @property
    def prefix(self) -> str:
        """Of the cached file's name: meshes/ball3d-<symmetry>-<key>.msh."""
        return f"ball3d-{self.symmetry.value}"

    def key(self) -> str:
        """Cache key: a digest of the parameters, the 3D generator's version and the gmsh version."""
        lengths = _Lengths(self.radius, self.size_contact, self.size_far, self.refine_radius,
                           self.contact_cap_radius)
        reflected = {} if self.symmetry is Symmetry.QUARTER else {"reflected": REFLECTED_VERSION}
        return _digest(lengths, GENERATOR3D_VERSION, body="ball3d", symmetry=self.symmetry.value,
                       degree=int(self.degree), **reflected)


def mesh_size(p: Mesh3DParameters, d: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """The target element size (m) at distance d (m) from the south pole: size_contact for d <= refine_radius,
    then size_contact + (d - refine_radius) / GRADING_FACTOR up to size_far (the Threshold field)."""
    d = np.asarray(d, dtype=float)
    return np.clip(p.size_contact + (d - p.refine_radius) / GRADING_FACTOR, p.size_contact, p.size_far)


def estimate_cells(p: Mesh3DParameters) -> int:
    """The number of tetrahedra gmsh will make, from the size field h(d) (d: distance from the south pole).

    N = kappa * f * int_0^2R A(d) / (h(d)^3 / (6 sqrt 2)) dd, with h^3 / (6 sqrt 2) the volume of the regular
    tetrahedron of edge h, A(d) = 2 pi d^2 (1 - d / 2R) the area of the sphere of radius d about the pole inside
    the ball (it integrates to 4/3 pi R^3), f the symmetry's share of the ball and kappa = CELLS_PER_IDEAL_TET
    measured on real meshes (a factor 1.5 in the tests)."""
    R = p.radius
    # h is piecewise linear in d: a fine uniform rule resolves it (error < 1e-6 relative)
    d = np.linspace(0.0, 2.0 * R, 20001)
    h = mesh_size(p, d)
    integrand = 2.0 * np.pi * d**2 * (1.0 - d / (2.0 * R)) * 6.0 * math.sqrt(2.0) / h**3
    ideal = float(np.sum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(d)))
    return int(round(CELLS_PER_IDEAL_TET * p.symmetry.fraction * ideal))


def estimate_memory(p: Mesh3DParameters, degree: int = 1, ranks: int = 1) -> float:
    """Bytes a 3D run on this mesh needs (all ranks together), from the estimated cells C.

    Vertices V = C * VERTICES_PER_CELL, edges E = V + C (Euler, with about 2 C faces); vector dofs
    n = 3 V (P1) or 3 (V + E) (P2). The run holds 3 stiffness-like matrices (mass, stiffness, the step
    matrix) of n * NNZ_PER_ROW nonzeros at 12 bytes (value and column index) and GAMG's hierarchy
    (GAMG_MATRICES more); 40 vectors of n doubles; the mesh with its connectivities at 400 bytes a cell;
    250 MB a rank for Python, PETSc and DOLFINx. Against the peak RSS of a process that loads the quarter
    ball, assembles K, M and K + M and sets GAMG up (CG, rigid-body near-nullspace): 1.15 GB measured, 1.5 GB
    estimated at 590 000 cells (P1); 1.65 GB and 1.8 GB at 76 000 cells (P2). Loose (within a factor 1.5):
    it is meant to refuse what cannot fit.
    """
    if degree not in (1, 2):
        raise ValueError(f"estimate_memory: degree = {degree!r}: must be 1 or 2")
    cells = float(estimate_cells(p))
    vertices = cells * VERTICES_PER_CELL
    nodes = vertices if degree == 1 else 2.0 * vertices + cells
    dofs = 3.0 * nodes
    matrices = (3.0 + GAMG_MATRICES[degree]) * dofs * NNZ_PER_ROW[degree] * 12.0
    return matrices + 40.0 * 8.0 * dofs + 400.0 * cells + 250e6 * ranks


def available_memory() -> float:
    """MemAvailable from /proc/meminfo (bytes); infinity where there is no /proc/meminfo."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    return math.inf


def check_size(p: Mesh3DParameters, comm: MPI.Comm, max_cells: int = DEFAULT_MAX_CELLS, degree: int = 1) -> None:
    """Refuse (MeshError, on every rank) a mesh estimated above max_cells tetrahedra or a run estimated above
    the machine's available memory (rank 0's /proc/meminfo). Collective on comm."""
    cells = estimate_cells(p)
    if cells > max_cells:
        raise MeshError(f"3D mesh refused before meshing: about {cells:,} tetrahedra estimated (size_contact = "
                        f"{p.size_contact} m, size_far = {p.size_far} m, {p.symmetry.value}), above max_cells = "
                        f"{max_cells:,}; coarsen mesh.size_contact or mesh.size_far")
    need = estimate_memory(p, degree, comm.size)
    avail = comm.bcast(available_memory() if comm.rank == 0 else None, root=0)
    if need > avail:
        raise MeshError(f"3D mesh refused before meshing: the run needs about {need / 1e9:.1f} GB "
                        f"(about {cells:,} tetrahedra, P{degree}), the machine has {avail / 1e9:.1f} GB available; "
                        f"coarsen mesh.size_contact or mesh.size_far")


def _section(occ, R: float, cap_x: float, cap_z: float) -> int:
    """The meridian half disk x >= 0 in the plane y = 0, its arc split at the cap's edge (cap_x, 0, cap_z)."""
    centre = occ.addPoint(0.0, 0.0, 0.0)
    south = occ.addPoint(0.0, 0.0, -R)
    cap_end = occ.addPoint(cap_x, 0.0, cap_z)
    north = occ.addPoint(0.0, 0.0, R)
    cap = occ.addCircleArc(south, centre, cap_end)
    rest = occ.addCircleArc(cap_end, centre, north)
    axis = occ.addLine(north, south)
    return occ.addPlaneSurface([occ.addCurveLoop([cap, rest, axis])])


def _generate_quarter(p: Mesh3DParameters, path: Path) -> None:
    """Mesh the quarter ball with gmsh and write it to `path` (gmsh 4.1). Serial, rank 0 only."""
    import gmsh

    R, c = p.radius, p.contact_cap_radius
    cap_z = -math.sqrt(R * R - c * c)
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)  # deterministic
        gmsh.model.add("ball3d")
        occ = gmsh.model.occ
        occ.revolve([(2, _section(occ, R, c, cap_z))], 0, 0, 0, 0, 0, 1, math.pi / 2)
        occ.synchronize()

        model = gmsh.model
        volumes = [t for _, t in model.getEntities(3)]
        model.addPhysicalGroup(3, volumes, Tag3D.DOMAIN)
        groups: dict[Tag3D, list[int]] = {tag: [] for tag in Tag3D if tag != Tag3D.DOMAIN}
        tol = 1e-6 * R
        for _, s in model.getBoundary([(3, v) for v in volumes], combined=True, oriented=False):
            cx, cy, cz = gmsh.model.occ.getCenterOfMass(2, s)  # OCC's bounding boxes are loose
            if model.getType(2, s) == "Plane":
                tag = Tag3D.SYM_Y if abs(cy) < tol else Tag3D.SYM_X
                if tag is Tag3D.SYM_X and abs(cx) >= tol:
                    raise RuntimeError(f"3D mesh: plane face {s} off x = 0 and y = 0 (centre {cx, cy, cz})")
            else:  # the cap lies below z = cap_z, so its centre of mass too; the rest's is about z = 0
                tag = Tag3D.CONTACT if cz < cap_z else Tag3D.SURFACE
            groups[tag].append(s)
        for tag, surfaces in groups.items():
            if surfaces:
                model.addPhysicalGroup(2, surfaces, tag)

        south = [t for _, t in model.getEntities(0)
                 if np.allclose(model.getValue(0, t, []), [0.0, 0.0, -R], atol=tol)]
        field = model.mesh.field
        dist = field.add("Distance")
        field.setNumbers(dist, "PointsList", south)
        field.setAsBackgroundMesh(_threshold(field, dist, p.size_contact, p.size_far, p.refine_radius))
        for name, value in {"Mesh.MeshSizeExtendFromBoundary": 0, "Mesh.MeshSizeFromPoints": 0,
                            "Mesh.MeshSizeFromCurvature": 0, "Mesh.Algorithm": 6,  # Frontal-Delaunay faces
                            "Mesh.Algorithm3D": 10 if estimate_cells(p) > HXT_ABOVE_CELLS else 1,
                            "Mesh.Optimize": 1, "Mesh.MshFileVersion": 4.1}.items():
            gmsh.option.setNumber(name, value)
        model.mesh.generate(3)
        if p.degree == 2:
            model.mesh.setOrder(2)  # mid-edge nodes on the sphere
        gmsh.write(str(path))
    finally:
        gmsh.finalize()


# a cell's (gmsh's) node order with local vertices 1 and 2 swapped, mid-edge nodes following their edges (gmsh:
# tetrahedron edges 01 12 02 03 23 13 (P2 nodes 4-9), triangle edges 01 12 02 (nodes 3-5)): the mirror image
# of a positively oriented cell is then positively oriented again
_FLIP = {4: [0, 2, 1, 3], 11: [0, 2, 1, 3, 6, 5, 4, 7, 9, 8], 2: [0, 2, 1], 9: [0, 2, 1, 5, 4, 3]}
_TYPES = {1: (4, 2), 2: (11, 9)}  # degree: gmsh's (tetrahedron, triangle) element types


def _reflect(x: npt.NDArray[np.float64], cells: npt.NDArray[np.int64], facets: dict[Tag3D, npt.NDArray[np.int64]],
             axis: int, plane: Tag3D, degree: int):
    """The mesh (x: nodes (n, 3); cells and tagged facets: node indices) plus its mirror image in
    x[axis] -> -x[axis], sharing the nodes of the facets tagged `plane`, which lie on x[axis] = 0 (to round-off;
    set to exactly 0 here) and become interior: their tag is dropped. Mirrored cells and facets follow the
    originals, their node order flipped (`_FLIP`); mirrored nodes follow the originals in their order."""
    on = np.unique(facets[plane])
    near = np.flatnonzero(np.abs(x[:, axis]) <= 1e-12 * np.abs(x).max())
    if not np.array_equal(on, near):
        raise RuntimeError(f"3D mesh: the nodes of the {plane.name} facets ({len(on)}) are not the nodes on "
                           f"x[{axis}] = 0 ({len(near)})")
    x = x.copy()
    x[on, axis] = 0.0
    rest = np.setdiff1d(np.arange(len(x)), on)
    image = np.empty(len(x), dtype=np.int64)  # node -> its mirror image
    image[on] = on
    image[rest] = len(x) + np.arange(len(rest))
    mirrored = x[rest]
    mirrored[:, axis] *= -1.0
    cell_type, facet_type = _TYPES[degree]
    cells = np.vstack([cells, image[cells][:, _FLIP[cell_type]]])
    facets = {tag: np.vstack([f, image[f][:, _FLIP[facet_type]]]) for tag, f in facets.items() if tag != plane}
    return np.vstack([x, mirrored]), cells, facets


def _generate_reflected(p: Mesh3DParameters, path: Path) -> None:
    """The half or full ball from the quarter's cached file (generated first if absent): reflected in x = 0,
    then (full) in y = 0 (`_reflect`), written to `path` in binary msh 4.1. Serial, rank 0 only."""
    import gmsh

    quarter = dataclasses.replace(p, symmetry=Symmetry.QUARTER)
    source = mesh_path(quarter, path.parent)
    if not source.exists():  # as mesh.py's ensure_mesh_file: a temporary name, renamed when complete
        tmp = source.with_name(f"{source.stem}.tmp{os.getpid()}.msh")
        _generate_quarter(quarter, tmp)
        os.replace(tmp, source)
    cell_type, facet_type = _TYPES[p.degree]
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(source))
        model = gmsh.model
        tags, coords, _ = model.mesh.getNodes()
        xyz = np.empty((int(tags.max()) + 1, 3))
        xyz[tags] = coords.reshape(-1, 3)
        nodes = {}  # physical tag -> (elements, nodes per element) gmsh node tags
        for dim, tag in model.getPhysicalGroups():
            blocks = []
            for entity in model.getEntitiesForPhysicalGroup(dim, tag):
                types, _, entity_nodes = model.mesh.getElements(dim, entity)
                if list(types) != [cell_type if dim == 3 else facet_type]:
                    raise RuntimeError(f"3D mesh: {source.name}: element types {list(types)} in group {tag}")
                blocks.append(entity_nodes[0].reshape(-1, len(_FLIP[types[0]])))
            nodes[Tag3D(tag)] = np.vstack(blocks)
        used, index = np.unique(nodes[Tag3D.DOMAIN], return_inverse=True)  # the cells' nodes, in gmsh's order
        number = np.full(len(xyz), -1, dtype=np.int64)
        number[used] = np.arange(len(used))
        x, cells = xyz[used], index.reshape(nodes[Tag3D.DOMAIN].shape)
        facets = {tag: number[f] for tag, f in nodes.items() if tag != Tag3D.DOMAIN}
        x, cells, facets = _reflect(x, cells, facets, 0, Tag3D.SYM_X, p.degree)
        if p.symmetry is Symmetry.NONE:
            x, cells, facets = _reflect(x, cells, facets, 1, Tag3D.SYM_Y, p.degree)

        gmsh.clear()
        model.add("ball3d")
        model.addDiscreteEntity(3, 1)
        model.mesh.addNodes(3, 1, np.arange(1, len(x) + 1), x.ravel())
        model.mesh.addElementsByType(1, cell_type, [], cells.ravel() + 1)
        model.addPhysicalGroup(3, [1], Tag3D.DOMAIN)
        for entity, (tag, f) in enumerate(sorted(facets.items()), start=1):
            model.addDiscreteEntity(2, entity)
            model.mesh.addElementsByType(entity, facet_type, [], f.ravel() + 1)
            model.addPhysicalGroup(2, [entity], tag)
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        gmsh.option.setNumber("Mesh.Binary", 1)  # the coordinates bit for bit
        gmsh.write(str(path))
    finally:
        gmsh.finalize()


def _generate_ball3d(p: Mesh3DParameters, path: Path) -> None:
    """The quarter meshed by gmsh, the half and full ball reflected from it. Serial, rank 0 only."""
    (_generate_quarter if p.symmetry is Symmetry.QUARTER else _generate_reflected)(p, path)


_mesh2d._GENERATORS[Mesh3DParameters] = _generate_ball3d  # mesh.py's cache generates it on rank 0


def ensure_mesh3d_file(p: Mesh3DParameters, comm: MPI.Comm, directory: Path = MESH_DIR,
                       max_cells: int = DEFAULT_MAX_CELLS) -> tuple[Path, bool]:
    """The cached mesh file of `p`, generated on rank 0 (under a temporary name, renamed when complete) if
    absent, after `check_size` (MeshError when too large). Collective on comm. Returns (path, generated)."""
    check_size(p, comm, max_cells, p.degree)
    return ensure_mesh_file(p, comm, directory)


def load_mesh3d(p: Mesh3DParameters, comm: MPI.Comm = MPI.COMM_WORLD, directory: Path = MESH_DIR,
                max_cells: int = DEFAULT_MAX_CELLS):
    """Build (or reuse) the 3D mesh of `p`, read it on rank 0 and distribute it with the deterministic
    partitioner (no rank keeps the whole mesh). Collective on comm.

    Returns (msh, cell_tags, facet_tags, generated), tags `Tag3D`; facet-to-cell connectivity is created.
    """
    import gmsh
    from dolfinx.io import gmshio

    path, generated = ensure_mesh3d_file(p, comm, directory, max_cells)
    if comm.rank == 0:
        gmsh.initialize(interruptible=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
    try:
        msh, cell_tags, facet_tags = gmshio.model_to_mesh(gmsh.model, comm, 0, gdim=3,
                                                          partitioner=deterministic_partitioner())
    finally:
        if comm.rank == 0:
            gmsh.finalize()
    msh.topology.create_connectivity(msh.topology.dim - 1, msh.topology.dim)
    return msh, cell_tags, facet_tags, generated


def tetra_quality(x: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64],
                                                        npt.NDArray[np.float64]]:
    """Per tetrahedron (x: (n, 4, 3) vertex coordinates): the radius ratio 3 r_in / r_out (1 for the regular
    tetrahedron, 0 for a flat one), the smallest dihedral angle (rad) and the volume (m^3).

    r_in = 3 V / S (S the faces' total area); r_out = |a^2 (b x c) + b^2 (c x a) + c^2 (a x b)| / (2 |a . (b x c)|)
    with a, b, c the edges from vertex 0; the dihedral angle at an edge is pi minus the angle between the
    outward normals of the two faces that meet there."""
    a, b, c = x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], x[:, 3] - x[:, 0]
    triple = np.einsum("ij,ij->i", a, np.cross(b, c))
    volume = np.abs(triple) / 6.0
    faces = [(1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2)]  # face k is opposite vertex k
    normals = []
    area = np.zeros(len(x))
    for k, (i, j, m) in enumerate(faces):
        n = np.cross(x[:, j] - x[:, i], x[:, m] - x[:, i])
        norm = np.linalg.norm(n, axis=1)
        area += 0.5 * norm
        outward = np.sign(np.einsum("ij,ij->i", n, x[:, i] - x[:, k]))
        normals.append(n * (outward / np.where(norm > 0, norm, 1.0))[:, None])
    r_in = 3.0 * volume / area
    centre = ((a * a).sum(1)[:, None] * np.cross(b, c) + (b * b).sum(1)[:, None] * np.cross(c, a)
              + (c * c).sum(1)[:, None] * np.cross(a, b))
    with np.errstate(divide="ignore", invalid="ignore"):
        r_out = np.linalg.norm(centre, axis=1) / (2.0 * np.abs(triple))
        ratio = np.where(np.abs(triple) > 0, 3.0 * r_in / r_out, 0.0)
    dihedral = np.full(len(x), np.pi)
    for i in range(4):
        for j in range(i + 1, 4):
            cosine = np.clip(np.einsum("ij,ij->i", normals[i], normals[j]), -1.0, 1.0)
            dihedral = np.minimum(dihedral, np.pi - np.arccos(cosine))
    return ratio, dihedral, volume


def mesh_quality(msh) -> dict:
    """Cells, vertices, volume and tetrahedron quality of a (distributed) P1 or P2 tetrahedral mesh, reduced
    over ranks (the same dict on every rank). Collective on msh.comm.

    radius_ratio_min / _median: 3 r_in / r_out (`tetra_quality`; the median from a 10^4-bin histogram, to
    1e-4); dihedral_min_deg: the smallest dihedral angle (degrees). Corner nodes only for P2 (straight-sided)."""
    comm = msh.comm
    tdim = msh.topology.dim
    local = msh.topology.index_map(tdim).size_local
    x = msh.geometry.x[msh.geometry.dofmap[:local, :4]]
    ratio, dihedral, volume = tetra_quality(x)
    bins = 10_000
    hist = np.histogram(np.clip(ratio, 0.0, 1.0), bins=bins, range=(0.0, 1.0))[0]
    hist = comm.allreduce(hist, op=MPI.SUM)
    cells = int(hist.sum())
    median_bin = int(np.searchsorted(np.cumsum(hist), 0.5 * cells))
    return {"cells": cells,
            "vertices": int(msh.topology.index_map(0).size_global),
            "volume": float(comm.allreduce(float(volume.sum()), op=MPI.SUM)),
            "radius_ratio_min": float(comm.allreduce(float(ratio.min()) if local else 1.0, op=MPI.MIN)),
            "radius_ratio_median": (median_bin + 0.5) / bins,
            "dihedral_min_deg": float(np.degrees(comm.allreduce(float(dihedral.min()) if local else np.pi,
                                                                op=MPI.MIN)))}


__all__ = ["DEFAULT_MAX_CELLS", "GRADING_FACTOR", "MESH_DIR", "Mesh3DParameters", "MeshError", "Symmetry", "Tag3D",
           "check_size", "ensure_mesh3d_file", "estimate_cells", "estimate_memory", "load_mesh3d", "mesh_path",
           "mesh_quality", "mesh_size", "tetra_quality"]
