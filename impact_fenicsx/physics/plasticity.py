"""J2 plasticity on a body: the quadrature-point state, the internal force and the consistent tangent forms.

The stress and the internal variables live at the quadrature points of the rule the linear forms use
(degree 2p + 1, geometry/kinematics.py), so that an elastic step of this material gives K u to round-off.
Every Newton iteration: the strain of the trial displacement at the points (one compiled fem.Expression),
the return map of physics/j2.py (numpy over the points), the stress and the tangent into quadrature
functions, and the assembly of

    f_int(w) = 2 pi int s . e(w) r dx,     K_t(du, w) = 2 pi int e(w) . C_alg e(du) r dx

(Mandel 4-vectors on the axisymmetric body; on a 3D body Mandel 6-vectors and no 2 pi r weight: the
kinematics of the mesh, geometry/kinematics.py, says which; thesis eq. 5.1: stress and plastic strain as unknowns with their own evolution). `commit()`
makes the last update the state of the step; the plastic work of the step is the trapezoidal
1/2 (s^k + s^{k+1}) . (eps_p^{k+1} - eps_p^k), which closes the energy ledger exactly with the time scheme's
averaged internal force (j2.plastic_work_increment). Collective on the mesh's communicator where it reduces.
"""

from __future__ import annotations

import basix
import basix.ufl
import numpy as np
import numpy.typing as npt
import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from mpi4py import MPI
from petsc4py import PETSc

from ..geometry.kinematics import TWO_PI, kinematics_for, quadrature_degree, stress
from . import j2


def state_quadrature_degree(V) -> int:
    """The quadrature degree of the stress and internal variables: the linear forms' 2p + 1 on the meridian
    plane (the 2 pi r weight makes the stiffness integrand a polynomial of degree 2p - 1); on tetrahedra
    2 (p - 1), at least 1, which integrates the stiffness exactly (constant strain in a P1 cell: one point per
    cell) with positive weights; basix's degree-3 tetrahedron rule has a negative weight, which would make a
    point's volume, and its plastic work, negative."""
    p = V.element.basix_element.degree
    return quadrature_degree(p) if V.mesh.topology.dim == 2 else max(2 * (p - 1), 1)


class QuadraturePoints:
    """The quadrature points of a body's owned cells: coordinates (N, d) in m (d = 2 on the meridian plane, 3
    for a 3D body) and volumes (N,) in m^3 (w_q |det J|, times 2 pi r_q on the meridian plane; their sum is the
    body's volume). Points are ordered cell by cell."""

    def __init__(self, V, degree: int):
        msh = V.mesh
        self.msh = msh
        self.degree = degree
        d = msh.topology.dim
        self.cells = np.arange(msh.topology.index_map(d).size_local, dtype=np.int32)
        cell = basix.CellType.tetrahedron if d == 3 else basix.CellType.triangle
        self.ref_points, self.ref_weights = basix.make_quadrature(cell, degree)
        self.per_cell = len(self.ref_weights)
        x = ufl.SpatialCoordinate(msh)
        geo = fem.Expression(ufl.as_vector([x[i] for i in range(d)] + [abs(ufl.JacobianDeterminant(msh))]),
                             self.ref_points)
        g = geo.eval(msh, self.cells).reshape(self.cells.size, self.per_cell, d + 1)
        self.coordinates = np.ascontiguousarray(g[..., :d].reshape(-1, d))
        weight = TWO_PI * g[..., 0] if d == 2 else 1.0  # the volume of revolution per meridian area
        self.volumes = (weight * g[..., d] * self.ref_weights).reshape(-1)
        self.n = self.volumes.size
        if not np.all(self.ref_weights > 0.0):
            raise ValueError(f"the quadrature rule of degree {degree} has a weight <= 0: points of negative volume")

    def space(self, shape: tuple[int, ...]) -> fem.FunctionSpace:
        """A quadrature space of values of `shape` at these points."""
        element = basix.ufl.quadrature_element(self.msh.basix_cell(), value_shape=shape, scheme="default",
                                               degree=self.degree)
        return fem.functionspace(self.msh, element)

    def measure(self) -> ufl.Measure:
        return ufl.Measure("dx", domain=self.msh, metadata={"quadrature_degree": self.degree,
                                                           "quadrature_rule": "default"})

    def dof_rows(self, Q: fem.FunctionSpace) -> np.ndarray:
        """The row of each point (cell by cell, as `coordinates`) in Q's dof array (blocks)."""
        return np.ascontiguousarray(Q.dofmap.list[self.cells].reshape(-1))


class J2Field:
    """J2 (von Mises) plasticity of one body at its quadrature points.

    Args:
        V: the body's displacement space; material: a physics.materials.PlasticMaterial; dt: the step (s,
        for the Perzyna law).
    """

    state_names = ("eps_p", "alpha", "stress")

    def __init__(self, V, material, dt: float):
        self.V = V
        self.comm = V.mesh.comm
        self.material = material
        self.law = material.j2
        self.dt = dt
        self.kin = kin = kinematics_for(V.mesh)
        self.m = m = len(kin.strain_components)  # Mandel components: 4 (axisymmetric) or 6 (3D)
        self.points = pts = QuadraturePoints(V, state_quadrature_degree(V))
        n = pts.n
        # committed state of step k
        self.eps_p = np.zeros((n, m))
        self.alpha = np.zeros(n)
        self.stress = np.zeros((n, m))
        self.trial: j2.J2Result | None = None
        self._tangent_buffer = np.zeros((n, m, m))
        # the displacement whose strain is evaluated, and the strain expression (compiled once)
        self.u = fem.Function(V)
        self._strain = fem.Expression(kin.strain_vector(self.u), pts.ref_points)
        self._eps = np.zeros((pts.cells.size, pts.per_cell * m))
        # quadrature functions: stress (m) and tangent (m x m)
        self.Q4 = pts.space((m,))
        self.Q44 = pts.space((m, m))
        self.sigma_q = fem.Function(self.Q4)
        self.tangent_q = fem.Function(self.Q44)
        self._rows4 = pts.dof_rows(self.Q4)
        self._rows44 = pts.dof_rows(self.Q44)
        dxq = pts.measure()
        w, du = ufl.TestFunction(V), ufl.TrialFunction(V)
        ew, edu = kin.strain_vector(w), kin.strain_vector(du)
        self.internal_force_form = fem.form(ufl.inner(self.sigma_q, ew) * kin.weight * dxq)
        self._tangent_integrand = ufl.inner(ufl.dot(self.tangent_q, edu), ew) * kin.weight * dxq
        self.f_int = fem_petsc.create_vector(self.internal_force_form)
        self.evaluations = 0

    # -- the update ----------------------------------------------------------------------------------------
    def strain_at_points(self, u_vec: PETSc.Vec) -> npt.NDArray[np.float64]:
        """The Mandel strain (N, m) of the displacement u_vec (owned values) at the points."""
        n = u_vec.getLocalSize()
        self.u.x.array[:n] = u_vec.array_r
        self.u.x.scatter_forward()
        self._strain.eval(self.V.mesh, self.points.cells, values=self._eps)
        return self._eps.reshape(-1, self.m)

    def update(self, u_vec: PETSc.Vec) -> j2.J2Result:
        """Return map from the committed state to the strain of u_vec; the stress goes into its quadrature
        function (the tangent only when `set_tangent` is called). Local (no communication)."""
        eps = self.strain_at_points(u_vec)
        res = j2.update(eps, self.eps_p, self.alpha, self.law, self.dt, tangent=False, energies=True)
        self.sigma_q.x.array.reshape(-1, self.m)[self._rows4] = res.stress
        self.trial = res
        self.evaluations += 1
        return res

    def set_tangent(self) -> None:
        """The consistent tangent of the last update into its quadrature function. Local."""
        tan = j2.consistent_tangent(self.trial, self.law, self._tangent_buffer)
        self.tangent_q.x.array.reshape(-1, self.m**2)[self._rows44] = tan.reshape(-1, self.m**2)

    # -- the tangent over the yielding cells -----------------------------------------------------------------
    def _cell_operator(self) -> None:
        """B (cells, points, m, dofs): the Mandel strain of each element basis function at the points (one
        compiled fem.Expression of the strain of a trial function), and each owned cell's local dofs
        (unrolled, node by node as the element's: 2 node + component), so that e_q = B_q u_cell."""
        pts = self.points
        du = ufl.TrialFunction(self.V)
        expr = fem.Expression(self.kin.strain_vector(du), pts.ref_points)
        bs = self.V.dofmap.index_map_bs
        nodes = self.V.dofmap.list[pts.cells]
        ndofs = nodes.shape[1] * bs
        self._B = expr.eval(self.V.mesh, pts.cells).reshape(pts.cells.size, pts.per_cell, self.m, ndofs)
        self._cell_dofs = (bs * nodes[:, :, None] + np.arange(bs)).reshape(pts.cells.size, ndofs).astype(
            PETSc.IntType)

    def tangent_correction(self, scale: float) -> tuple[npt.NDArray, npt.NDArray[np.float64]]:
        """The element matrices of scale (K_t - K) over the cells with a yielding point at the last update:
        scale sum_q V_q B_q^T (C_alg,q - C) B_q with C_alg - C = -2 mu [beta_t P_dev + (beta_n - beta_t) n n]
        (j2 module docstring; zero at the elastic points), V_q the point volumes w_q |det J| 2 pi r_q. K_t is
        the elastic stiffness (a constant matrix) plus these, added with the cells' local dofs (M, dofs):
        a sum over the yielding cells alone instead of an assembly over the mesh. Local."""
        if not hasattr(self, "_B"):
            self._cell_operator()
        res, pts = self.trial, self.points
        cells = np.flatnonzero(res.plastic.reshape(-1, pts.per_cell).any(axis=1))
        ndofs = self._cell_dofs.shape[1]
        if cells.size == 0:
            return self._cell_dofs[:0], np.zeros((0, ndofs, ndofs))
        q = (cells[:, None] * pts.per_cell + np.arange(pts.per_cell)).reshape(-1)
        # -(C_alg - C) = a P_dev + b n n with a = 2 mu beta_t >= 0 and b = 2 mu (beta_n - beta_t) >= 0
        # (beta_t = 2 mu dgamma / |s_tr| = 2 mu (|s_tr| - R) / (D |s_tr|) < 2 mu / D = beta_n): with P_dev
        # symmetric and idempotent, V_q B^T (a P_dev + b n n) B = W_q^T W_q for the m + 1 rows W_q = (sqrt(V a) P_dev B,
        # sqrt(V b) n^T B), and a cell's sum over its points is one product of its stacked rows
        w = (scale * 2.0 * self.law.lame_mu) * pts.volumes[q]
        sa = np.sqrt(w * res.beta_t[q])
        sb = np.sqrt(np.maximum(w * (res.beta_n[q] - res.beta_t[q]), 0.0))
        m = self.m
        B = self._B[cells].reshape(-1, m, ndofs)
        W = np.empty((q.size, m + 1, ndofs))
        np.matmul(j2.deviatoric_projector(m), B, out=W[:, :m])
        W[:, :m] *= sa[:, None, None]
        np.matmul((res.normal[q] * sb[:, None])[:, None, :], B, out=W[:, m:])
        W = W.reshape(cells.size, (m + 1) * pts.per_cell, ndofs)
        K = np.matmul(W.transpose(0, 2, 1), W)
        np.negative(K, out=K)
        return self._cell_dofs[cells], K

    def set_elastic_tangent(self) -> None:
        """C at every point into the tangent's quadrature function (the Jacobian form is then the elastic
        one; `tangent_correction` gives the difference at a yielding state). Local."""
        self.tangent_q.x.array.reshape(-1, self.m**2)[self._rows44] = j2.elastic_tangent(self.law, self.m).reshape(-1)

    def incremental_potential(self) -> float:
        """W = int omega dV (J) of the last update, this rank's points: the step's incremental potential of the
        material, whose gradient is f_int (j2.update). Local: sum over the ranks."""
        return float(np.dot(self.points.volumes, self.trial.omega))

    def internal_force(self) -> PETSc.Vec:
        """f_int of the last update (owned values; ghost contributions added). Collective."""
        with self.f_int.localForm() as loc:
            loc.set(0.0)
        fem_petsc.assemble_vector(self.f_int, self.internal_force_form)
        self.f_int.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        return self.f_int

    def jacobian_form(self, c_tangent: fem.Constant, density: float | None, c_mass: fem.Constant | None,
                      viscosity: tuple[float, float] | None, c_visc: fem.Constant | None) -> fem.Form:
        """c_tangent K_t (+ c_mass M consistent) (+ c_visc D) as one form."""
        V = self.V
        kin = self.kin
        a = c_tangent * self._tangent_integrand
        du, w = ufl.TrialFunction(V), ufl.TestFunction(V)
        dx = kin.measure(quadrature_degree(V.element.basix_element.degree))
        if density is not None:
            a = a + c_mass * density * ufl.dot(du, w) * kin.weight * dx
        if viscosity is not None:
            lv, mv = viscosity
            a = a + c_visc * ufl.inner(stress(kin.strain(du), lv, mv), kin.strain(w)) * kin.weight * dx
        return fem.form(a)

    def commit(self) -> float:
        """Make the last update the state of the step; return the step's plastic work (J, this rank's)."""
        res = self.trial
        dw = j2.plastic_work_increment(self.stress, res.stress, self.eps_p, res.eps_p)
        work = float(np.dot(self.points.volumes, dw))
        self.eps_p[:] = res.eps_p
        self.alpha[:] = res.alpha
        self.stress[:] = res.stress
        return work

    # -- measures (collective) -------------------------------------------------------------------------
    def stored_energy(self) -> float:
        """Stored elastic energy 1/2 int (eps - eps_p) : C : (eps - eps_p) dV = 1/2 int s : C^-1 : s dV (J)
        of the committed stress. Collective."""
        local = 0.5 * float(np.dot(self.points.volumes, np.einsum("ni,ni->n", self.stress,
                                                                  self._compliance(self.stress))))
        return self.comm.allreduce(local, op=MPI.SUM)

    def _compliance(self, s: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """C^-1 s for isotropic elasticity: eps = s / (2 mu) - lambda / (2 mu (3 lambda + 2 mu)) tr(s) 1."""
        lam, mu = self.law.lame_lambda, self.law.lame_mu
        out = s / (2.0 * mu)
        out[:, :3] -= (lam / (2.0 * mu * (3.0 * lam + 2.0 * mu)) * s[:, :3].sum(axis=1))[:, None]
        return out

    def max_plastic_strain(self) -> float:
        local = float(self.alpha.max()) if self.alpha.size else 0.0
        return self.comm.allreduce(local, op=MPI.MAX)

    def plastic_zone_volume(self) -> float:
        """Volume of the points that have flowed plastically (alpha > 0), m^3."""
        local = float(self.points.volumes[self.alpha > 0.0].sum())
        return self.comm.allreduce(local, op=MPI.SUM)

    def von_mises(self) -> npt.NDArray[np.float64]:
        """Von Mises stress (N,) of the committed state, Pa."""
        return j2.von_mises(self.stress)

    def cell_average(self, values: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Volume-weighted mean of point values over each owned cell."""
        w = self.points.volumes.reshape(-1, self.points.per_cell)
        v = values.reshape(-1, self.points.per_cell)
        return (w * v).sum(axis=1) / w.sum(axis=1)

    # -- checkpoints ---------------------------------------------------------------------------------------
    def arrays(self) -> dict[str, npt.NDArray[np.float64]]:
        return {"eps_p": self.eps_p, "alpha": self.alpha, "stress": self.stress}

    def coordinates(self) -> npt.NDArray[np.float64]:
        return self.points.coordinates

    def restore(self, arrays: dict[str, npt.NDArray[np.float64]]) -> None:
        self.eps_p[:] = arrays["eps_p"]
        self.alpha[:] = arrays["alpha"]
        self.stress[:] = arrays["stress"]
        self.sigma_q.x.array.reshape(-1, self.m)[self._rows4] = self.stress

    def destroy(self) -> None:
        self.f_int.destroy()
