"""Finite element operators of the axisymmetric ball, assembled once into PETSc matrices (thesis ch. 2-3).

M (mass, eq. 3.1), K (stiffness, the thesis's A, eq. 3.2 with 2.30), D (Kelvin-Voigt viscosity, eqs. 1.25 and
4.3), the lumped mass with the contact nodes' mass redistributed (Khenous, Laborde and Renard 2008), the
gravity load and the boundary weights of the contact operator B (eq. 3.3). Every volume form carries the
2 pi r weight, so the matrices are those of the 3-D ball. The axis condition u_r = 0 (eq. 2.27) is applied by
zeroing its rows and columns (diagonal 0 in M, K, D; the system matrix gets a unit diagonal there).
"""

from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from petsc4py import PETSc

from .axisymmetric import TWO_PI, quadrature_degree, radial_coordinate, strain, stress, volume_measure
from .mesh import Tag


def vector_space(msh, degree: int) -> fem.FunctionSpace:
    """Continuous Lagrange space of (u_r, u_z), degree 1 (the thesis's P1) or 2."""
    return fem.functionspace(msh, ("Lagrange", degree, (2,)))


def axis_condition(V: fem.FunctionSpace, facet_tags) -> fem.DirichletBC:
    """u_r = 0 on the symmetry axis r = 0 (thesis eq. 2.27)."""
    facets = facet_tags.find(Tag.AXIS)
    dofs = fem.locate_dofs_topological(V.sub(0), V.mesh.topology.dim - 1, facets)
    return fem.dirichletbc(PETSc.ScalarType(0.0), dofs, V.sub(0))


def _measure(V):
    return volume_measure(V.mesh, quadrature_degree(V.element.basix_element.degree))


def _c(V, value: float) -> fem.Constant:
    """A coefficient as a fem.Constant, not a literal: the compiled form is then reused for any value (a new
    time step or material would otherwise cost a new JIT compilation, about 0.3 s a form)."""
    return fem.Constant(V.mesh, PETSc.ScalarType(value))


def mass_form(V, density: float) -> fem.Form:
    """Consistent mass M_ij = 2 pi int rho phi_i . phi_j r dr dz (thesis eq. 3.1)."""
    u, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    r = radial_coordinate(V.mesh)
    return fem.form(TWO_PI * _c(V, density) * ufl.dot(u, w) * r * _measure(V))


def elastic_form(V, lmbda: float, mu: float) -> fem.Form:
    """Bilinear form 2 pi int sigma(u) : eps(w) r dr dz: stiffness K (eqs. 3.2, 2.30) or, with the viscosity
    parameters lambda_v, mu_v in place of the Lame parameters, the Kelvin-Voigt damping D (eq. 1.25)."""
    u, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    r = radial_coordinate(V.mesh)
    sigma = stress(strain(u, r), _c(V, lmbda), _c(V, mu))
    return fem.form(TWO_PI * ufl.inner(sigma, strain(w, r)) * r * _measure(V))


def combined_form(V, density: float, mass_factor: float, lmbda: float, mu: float) -> fem.Form:
    """a M + K(lambda, mu) as one form: 2 pi int (a rho u . w + sigma_{lambda,mu}(u) : eps(w)) r dr dz.

    Linear combinations of M, K and D are forms of this kind, because K and D differ only in their two
    coefficients: c1 K + c2 D = K(c1 lambda + c2 lambda_v, c1 mu + c2 mu_v). Assembling a combination
    directly gives a fresh matrix (and PETSc's copies of BAIJ matrices multiply about 2x slower here).
    """
    u, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    r = radial_coordinate(V.mesh)
    integrand = ufl.inner(stress(strain(u, r), _c(V, lmbda), _c(V, mu)), strain(w, r))
    if mass_factor != 0.0:
        integrand = integrand + _c(V, mass_factor * density) * ufl.dot(u, w)
    return fem.form(TWO_PI * integrand * r * _measure(V))


def assemble_matrix(form: fem.Form, bcs, diagonal: float = 0.0) -> PETSc.Mat:
    """Assemble a bilinear form with the axis rows and columns zeroed (their diagonal set to `diagonal`).

    Returned in PETSc's block format (BAIJ, 2x2 blocks of (u_r, u_z)): its products and LU solves are two to
    five times faster than AIJ's here (measured on the thesis mesh, see benchmarks/).
    """
    A = fem_petsc.assemble_matrix(form, bcs=bcs, diagonal=diagonal)
    A.assemble()
    B = A.convert("baij", PETSc.Mat())
    A.destroy()
    return B


def _assemble_vector(form: fem.Form) -> PETSc.Vec:
    b = fem_petsc.assemble_vector(form)
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    return b


def redistributed_lumped_mass(V, density: float, massless_dofs: np.ndarray, bcs) -> PETSc.Vec:
    """Row-sum lumped mass with the mass of the contact nodes moved onto the other nodes of their cells.

    After Khenous, Laborde and Renard (2008, Eur. J. Mech. A/Solids 27): massless contact nodes make the
    semi-discrete contact problem well posed and remove the spurious impact losses and force oscillations.
    In each cell T the lumped share m_i^T = 2 pi int_T rho phi_i r of its contact nodes goes to its other
    nodes in proportion to their shares, so the total mass and every cell's mass are kept exactly:
    m_j = (1 - chi_j) sum_T m_j^T * m_T / (m_T - sum_{c in T} m_c^T), chi = 1 on contact nodes.
    With no massless dofs this is the plain row-sum lumped mass. P1 only (row sums of P2 are not positive).

    Args:
        massless_dofs: owned local (unrolled) dof indices whose node loses its mass, both components.
    Returns a vector with the lumped nodal mass (kg) at both dofs of each node, 0 at the axis u_r dofs.
    """
    msh = V.mesh
    if V.element.basix_element.degree != 1:
        raise ValueError("the redistributed lumped mass needs P1 elements (mesh.degree = 1)")
    dx = _measure(V)
    r = radial_coordinate(msh)
    Q = fem.functionspace(msh, ("Lagrange", 1))
    chi = fem.Function(Q)
    nodes = np.unique(np.asarray(massless_dofs, dtype=np.int64) // 2)
    chi.x.array[nodes.astype(np.int32)] = 1.0  # owned nodes only; ghosts follow
    chi.x.scatter_forward()

    DG0 = fem.functionspace(msh, ("DG", 0))
    q = ufl.TestFunction(DG0)
    cell_mass = _assemble_vector(fem.form(TWO_PI * density * r * q * dx))
    kept_mass = _assemble_vector(fem.form(TWO_PI * density * (1.0 - chi) * r * q * dx))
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
    ones = ufl.as_vector((1.0, 1.0))
    m = _assemble_vector(fem.form(TWO_PI * density * ratio * ufl.dot(ones, w) * r * dx))
    keep = 1.0 - np.repeat(chi.x.array[: V.dofmap.index_map.size_local], 2)
    m.array[:] *= keep
    fem_petsc.set_bc(m, bcs)  # the axis u_r dofs carry no mass (they do not move)
    return m


def vertical_unit_field(V) -> PETSc.Vec:
    """The nodal vector e_z (0 for u_r dofs, 1 for u_z dofs): rigid vertical translation by 1 m."""
    e = fem.Function(V)
    e.x.array[1::2] = 1.0
    vec = e.x.petsc_vec.copy()
    return vec


def boundary_weights(V, facet_tags) -> PETSc.Vec:
    """Lumped contact-surface weights w_i = 2 pi int_Gc phi_i r ds at the u_z dofs (m^2).

    These turn a nodal contact force (N) into a mean pressure (Pa): p_i = lambda_i / w_i.
    """
    ds = ufl.Measure("ds", domain=V.mesh, subdomain_data=facet_tags,
                     metadata={"quadrature_degree": quadrature_degree(V.element.basix_element.degree)})
    w = ufl.TestFunction(V)
    r = radial_coordinate(V.mesh)
    return _assemble_vector(fem.form(TWO_PI * w[1] * r * ds(int(Tag.CONTACT))))


def consistent_contact_rows(V, facet_tags, cand, bcs) -> np.ndarray:
    """The consistent contact operator of thesis eq. 3.3, one row per candidate node j (owned dofs):
    b_j(w) = 2 pi int_Gc phi_j (-nu) . w r ds, the nodal forces of a unit pressure with the hat function
    phi_j acting along the ball's inward normal -nu, zero on the axis u_r dofs (eq. 2.27). Collective."""
    msh = V.mesh
    Q = fem.functionspace(msh, ("Lagrange", V.element.basix_element.degree))
    phi = fem.Function(Q)
    nu = ufl.FacetNormal(msh)
    r = radial_coordinate(msh)
    w = ufl.TestFunction(V)
    ds = ufl.Measure("ds", domain=msh, subdomain_data=facet_tags,
                     metadata={"quadrature_degree": quadrature_degree(V.element.basix_element.degree) + 1})
    form = fem.form(-TWO_PI * phi * ufl.dot(nu, w) * r * ds(int(Tag.CONTACT)))
    n_owned = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
    rows = np.zeros((cand.n, n_owned))
    node_of_slot = dict(zip(cand.slots.tolist(), (cand.local_dofs // 2).tolist(), strict=True))
    for j in range(cand.n):
        phi.x.array[:] = 0.0
        if j in node_of_slot:  # V and Q number the nodes alike (same mesh, same degree)
            phi.x.array[node_of_slot[j]] = 1.0
        phi.x.scatter_forward()
        b = _assemble_vector(form)
        fem_petsc.set_bc(b, bcs)  # the axis u_r dofs take no force
        rows[j] = b.array
        b.destroy()
    return rows
