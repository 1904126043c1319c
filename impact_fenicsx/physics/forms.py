"""Finite element forms of a body and their one-time assembly into PETSc matrices (thesis ch. 2-3).

M (mass, eq. 3.1), K (stiffness, the thesis's A, eq. 3.2 with 2.30), D (Kelvin-Voigt viscosity, eqs. 1.25 and
4.3; Lysmer-Kuhlemeyer dashpots on an absorbing boundary), the lumped masses (row sum for P1, diagonal scaling
for P2, and the redistributed one with massless contact nodes of Khenous, Laborde and Renard 2008), the
gravity load and the boundary weights of the contact operator B (eq. 3.3). Every volume form carries the
kinematics' weight (2 pi r on the meridian plane, 1 in 3D: geometry/kinematics.py), so the matrices are those
of the 3-D body either way. The axis condition u_r = 0 (eq. 2.27) and the 3D symmetry planes are applied by
zeroing their rows and columns (diagonal 0 in M, K, D; a system matrix gets a unit diagonal there).
"""

from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from petsc4py import PETSc

from ..geometry.kinematics import TWO_PI, kinematics_for, quadrature_degree, radial_coordinate, stress, volume_measure


def vector_space(msh, degree: int) -> fem.FunctionSpace:
    """Continuous Lagrange space of (u_r, u_z) on the meridian plane or (u_x, u_y, u_z) in 3D, degree 1 (the
    thesis's P1) or 2."""
    return fem.functionspace(msh, ("Lagrange", degree, (kinematics_for(msh).block_size,)))


def symmetry_condition(V: fem.FunctionSpace, facets: np.ndarray, component: int) -> fem.DirichletBC:
    """u . n = 0 on a symmetry plane of the 3D model: u_y = 0 on y = 0 (component 1), u_x = 0 on x = 0 (0)."""
    dofs = fem.locate_dofs_topological(V.sub(component), V.mesh.topology.dim - 1, facets)
    return fem.dirichletbc(PETSc.ScalarType(0.0), dofs, V.sub(component))


def axis_condition(V: fem.FunctionSpace, axis_facets: np.ndarray) -> fem.DirichletBC:
    """u_r = 0 on the symmetry axis r = 0 (thesis eq. 2.27)."""
    dofs = fem.locate_dofs_topological(V.sub(0), V.mesh.topology.dim - 1, axis_facets)
    return fem.dirichletbc(PETSc.ScalarType(0.0), dofs, V.sub(0))


def clamp_condition(V: fem.FunctionSpace, facets: np.ndarray) -> fem.DirichletBC:
    """u = 0 on the given facets (a floor clamped at its bottom face)."""
    dofs = fem.locate_dofs_topological(V, V.mesh.topology.dim - 1, facets)
    return fem.dirichletbc(np.zeros(V.dofmap.index_map_bs, dtype=PETSc.ScalarType), dofs, V)


def element_degree(V) -> int:
    return V.element.basix_element.degree


def measure(V):
    """The volume measure of the linear forms: exact for the mass, degree 2p + 1."""
    return volume_measure(V.mesh, quadrature_degree(element_degree(V)))


def _c(V, value: float) -> fem.Constant:
    """A coefficient as a fem.Constant, not a literal: the compiled form is then reused for any value (a new
    time step or material would otherwise cost a new JIT compilation, about 0.3 s a form)."""
    return fem.Constant(V.mesh, PETSc.ScalarType(value))


def mass_form(V, density: float) -> fem.Form:
    """Consistent mass M_ij = 2 pi int rho phi_i . phi_j r dr dz (thesis eq. 3.1; int rho phi_i . phi_j dV in
    3D)."""
    u, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    kin = kinematics_for(V.mesh)
    return fem.form(kin.weight * _c(V, density) * ufl.dot(u, w) * measure(V))


def elastic_form(V, lmbda: float, mu: float) -> fem.Form:
    """Bilinear form 2 pi int sigma(u) : eps(w) r dr dz: stiffness K (eqs. 3.2, 2.30) or, with the viscosity
    parameters lambda_v, mu_v in place of the Lame parameters, the Kelvin-Voigt damping D (eq. 1.25)."""
    u, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    kin = kinematics_for(V.mesh)
    sigma = stress(kin.strain(u), _c(V, lmbda), _c(V, mu))
    return fem.form(kin.weight * ufl.inner(sigma, kin.strain(w)) * measure(V))


def combined_form(V, density: float, mass_factor: float, lmbda: float, mu: float) -> fem.Form:
    """a M + K(lambda, mu) as one form: 2 pi int (a rho u . w + sigma_{lambda,mu}(u) : eps(w)) r dr dz.

    Linear combinations of M, K and D are forms of this kind, because K and D differ only in their two
    coefficients: c1 K + c2 D = K(c1 lambda + c2 lambda_v, c1 mu + c2 mu_v). Assembling a combination
    directly gives a fresh matrix (and PETSc's copies of BAIJ matrices multiply about 2x slower here).
    """
    u, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    kin = kinematics_for(V.mesh)
    integrand = ufl.inner(stress(kin.strain(u), _c(V, lmbda), _c(V, mu)), kin.strain(w))
    if mass_factor != 0.0:
        integrand = integrand + _c(V, mass_factor * density) * ufl.dot(u, w)
    return fem.form(kin.weight * integrand * measure(V))


def dashpot_form(V, facet_tags, tags, density: float, p_speed: float, s_speed: float) -> fem.Form:
    """Lysmer-Kuhlemeyer absorbing boundary (1969): tractions -rho c_P (v . n) n - rho c_S (v - (v . n) n) on
    the given boundary facets, as the damping matrix 2 pi int_Gamma (rho c_P (u.n)(w.n) + rho c_S u_t . w_t) r ds.
    A plane wave hitting the boundary at normal incidence leaves without reflection."""
    u, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    n = ufl.FacetNormal(V.mesh)
    weight = kinematics_for(V.mesh).weight
    ds = ufl.Measure("ds", domain=V.mesh, subdomain_data=facet_tags,
                     metadata={"quadrature_degree": quadrature_degree(element_degree(V))})
    un, wn = ufl.dot(u, n), ufl.dot(w, n)
    ut, wt = u - un * n, w - wn * n
    integrand = _c(V, density * p_speed) * un * wn + _c(V, density * s_speed) * ufl.dot(ut, wt)
    return fem.form(weight * integrand * sum((ds(int(t)) for t in tags[1:]), ds(int(tags[0]))))


def assemble_matrix(form: fem.Form, bcs, diagonal: float = 0.0) -> PETSc.Mat:
    """Assemble a bilinear form with the Dirichlet rows and columns zeroed (their diagonal set to `diagonal`).

    Returned in PETSc's block format (BAIJ, blocks of the node's dofs): its products and LU solves are two to
    five times faster than AIJ's here (measured on the thesis mesh, see benchmarks/).
    """
    A = fem_petsc.assemble_matrix(form, bcs=bcs, diagonal=diagonal)
    A.assemble()
    B = A.convert("baij", PETSc.Mat())
    A.destroy()
    return B


def assemble_vector(form: fem.Form) -> PETSc.Vec:
    """Assemble a linear form, ghost contributions added to their owners."""
    b = fem_petsc.assemble_vector(form)
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    return b


def lumped_mass(V, density: float, massless_dofs: np.ndarray, bcs) -> PETSc.Vec:
    """Lumped mass vector with the mass of the contact nodes moved onto the other nodes of their cells.

    P1: row-sum lumping; P2: diagonal scaling (HRZ: Hinton, Rock and Zienkiewicz 1976), whose nodal masses are
    all positive where the row sums of P2 triangles are zero or negative at the vertices. After Khenous,
    Laborde and Renard (2008, Eur. J. Mech. A/Solids 27): massless contact nodes make the semi-discrete
    contact problem well posed and remove the spurious impact losses and force oscillations. In each cell T
    the lumped share m_i^T of its contact nodes goes to its other nodes in proportion to their shares, so the
    total mass and every cell's mass are kept exactly: m_j = (1 - chi_j) sum_T m_j^T m_T / (m_T - sum_{c in T}
    m_c^T), chi = 1 on contact nodes. With no massless dofs this is the plain lumped mass.

    Args:
        massless_dofs: owned local (unrolled) dof indices whose node loses its mass, both components.
    Returns a vector with the lumped nodal mass (kg) at both dofs of each node, 0 at the axis u_r dofs.
    """
    degree = element_degree(V)
    if degree == 1:
        return _redistributed_row_sum(V, density, massless_dofs, bcs)
    return _redistributed_hrz(V, density, massless_dofs, bcs)


def _redistributed_row_sum(V, density, massless_dofs, bcs) -> PETSc.Vec:
    msh = V.mesh
    dx = measure(V)
    kin = kinematics_for(msh)
    bs = kin.block_size
    Q = fem.functionspace(msh, ("Lagrange", 1))
    chi = fem.Function(Q)
    nodes = np.unique(np.asarray(massless_dofs, dtype=np.int64) // bs)
    chi.x.array[nodes.astype(np.int32)] = 1.0  # owned nodes only; ghosts follow
    chi.x.scatter_forward()

    DG0 = fem.functionspace(msh, ("DG", 0))
    q = ufl.TestFunction(DG0)
    cell_mass = assemble_vector(fem.form(kin.weight * density * q * dx))
    kept_mass = assemble_vector(fem.form(kin.weight * density * (1.0 - chi) * q * dx))
    ratio = fem.Function(DG0)
    n = DG0.dofmap.index_map.size_local
    with cell_mass.localForm() as cm, kept_mass.localForm() as km:
        if np.any(km.array[:n] <= 1e-12 * cm.array[:n]):
            raise RuntimeError("a cell has only contact nodes: its mass cannot be redistributed (refine the mesh)")
        ratio.x.array[:n] = cm.array[:n] / km.array[:n]
    ratio.x.scatter_forward()
    cell_mass.destroy()
    kept_mass.destroy()

    w = ufl.TestFunction(V)
    ones = ufl.as_vector((1.0,) * bs)
    m = assemble_vector(fem.form(kin.weight * density * ratio * ufl.dot(ones, w) * dx))
    keep = 1.0 - np.repeat(chi.x.array[: V.dofmap.index_map.size_local], bs)
    m.array[:] *= keep
    fem_petsc.set_bc(m, bcs)  # the axis u_r dofs carry no mass (they do not move)
    return m


def _redistributed_hrz(V, density, massless_dofs, bcs) -> PETSc.Vec:
    """HRZ lumping cell by cell (numpy over cells), then the Khenous redistribution of the contact nodes."""
    import basix

    msh = V.mesh
    tdim = msh.topology.dim
    n_cells = msh.topology.index_map(tdim).size_local
    cells = np.arange(n_cells, dtype=np.int32)
    degree = element_degree(V)
    qdeg = quadrature_degree(degree)
    pts, wts = basix.make_quadrature(basix.CellType.triangle, qdeg)
    Q = fem.functionspace(msh, ("Lagrange", degree))
    phi = Q.element.basix_element.tabulate(0, pts)[0, :, :, 0]  # (n_points, n_dofs_cell), the dofmap's order
    x = ufl.SpatialCoordinate(msh)
    geo = fem.Expression(ufl.as_vector([x[0], abs(ufl.JacobianDeterminant(msh))]), pts)
    g = geo.eval(msh, cells).reshape(n_cells, len(wts), 2)
    wq = TWO_PI * density * g[..., 0] * g[..., 1] * wts  # (cells, points): rho 2 pi r |J| w
    diag = wq @ (phi**2)  # (cells, dofs): m_ii^T
    m_cell = wq.sum(axis=1)  # cell mass
    share = diag * (m_cell / diag.sum(axis=1))[:, None]  # HRZ: positive, sums to the cell mass
    # massless contact nodes: their shares go to the cell's other nodes, in proportion
    dofmap = V.dofmap.list[:n_cells]  # node (block) indices, local
    chi = fem.Function(Q)
    nodes = np.unique(np.asarray(massless_dofs, dtype=np.int64) // V.dofmap.index_map_bs).astype(np.int32)
    chi.x.array[nodes] = 1.0
    chi.x.scatter_forward()
    c = chi.x.array[Q.dofmap.list[:n_cells]]  # (cells, dofs), V and Q number the nodes alike
    kept = (share * (1.0 - c)).sum(axis=1)
    if np.any(kept <= 1e-12 * m_cell):
        raise RuntimeError("a cell has only contact nodes: its mass cannot be redistributed (refine the mesh)")
    share = share * (1.0 - c) * (m_cell / kept)[:, None]
    imap = V.dofmap.index_map
    nodal = np.zeros(imap.size_local + imap.num_ghosts)
    np.add.at(nodal, dofmap.ravel(), share.ravel())
    from dolfinx import la

    vec = la.vector(imap, 1)
    vec.array[:] = nodal
    vec.scatter_reverse(la.InsertMode.add)
    holder = fem.Function(V)  # kept alive while its vector is copied
    m = holder.x.petsc_vec.copy()
    m.array[:] = np.repeat(vec.array[: imap.size_local], V.dofmap.index_map_bs)
    fem_petsc.set_bc(m, bcs)
    return m


def vertical_unit_field(V) -> PETSc.Vec:
    """The nodal vector e_z (1 for the u_z dofs, 0 for the others): rigid vertical translation by 1 m."""
    kin = kinematics_for(V.mesh)
    e = fem.Function(V)
    e.x.array[kin.vertical::kin.block_size] = 1.0
    vec = e.x.petsc_vec.copy()
    return vec


def boundary_weights(V, facet_tags, tag: int) -> PETSc.Vec:
    """Lumped contact-surface weights w_i = 2 pi int_Gc phi_i r ds at the u_z dofs (m^2).

    These turn a nodal contact force (N) into a mean pressure (Pa): p_i = lambda_i / w_i.
    """
    ds = ufl.Measure("ds", domain=V.mesh, subdomain_data=facet_tags,
                     metadata={"quadrature_degree": quadrature_degree(element_degree(V))})
    w = ufl.TestFunction(V)
    kin = kinematics_for(V.mesh)
    return assemble_vector(fem.form(kin.weight * w[kin.vertical] * ds(int(tag))))


def consistent_contact_rows(V, facet_tags, tag: int, cand, bcs) -> np.ndarray:
    """The consistent contact operator of thesis eq. 3.3, one row per candidate node j (owned dofs):
    b_j(w) = 2 pi int_Gc phi_j (-nu) . w r ds, the nodal forces of a unit pressure with the hat function
    phi_j acting along the ball's inward normal -nu, zero on the axis u_r dofs (eq. 2.27). Collective."""
    msh = V.mesh
    Q = fem.functionspace(msh, ("Lagrange", element_degree(V)))
    phi = fem.Function(Q)
    nu = ufl.FacetNormal(msh)
    r = radial_coordinate(msh)
    w = ufl.TestFunction(V)
    ds = ufl.Measure("ds", domain=msh, subdomain_data=facet_tags,
                     metadata={"quadrature_degree": quadrature_degree(element_degree(V)) + 1})
    form = fem.form(-TWO_PI * phi * ufl.dot(nu, w) * r * ds(int(tag)))
    n_owned = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
    rows = np.zeros((cand.n, n_owned))
    node_of_slot = dict(zip(cand.slots.tolist(), (cand.local_dofs // 2).tolist(), strict=True))
    for j in range(cand.n):
        phi.x.array[:] = 0.0
        if j in node_of_slot:  # V and Q number the nodes alike (same mesh, same degree)
            phi.x.array[node_of_slot[j]] = 1.0
        phi.x.scatter_forward()
        b = assemble_vector(form)
        fem_petsc.set_bc(b, bcs)  # the axis u_r dofs take no force
        rows[j] = b.array
        b.destroy()
    return rows
