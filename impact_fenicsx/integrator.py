"""Contact time integration: the thesis's trapezoidal scheme and the mass-redistributed Newmark scheme.

Both advance M a + D v + K u = f + C^T lambda with the trapezoidal rule (Newmark beta = 1/4, gamma = 1/2)
and enforce the Signorini condition at t^{k+1} (position level). Each step is split the same way, which is
the small interface the simulation uses:

    free_step(ksp)  solve S x = rhs(u^k, v^k) for the step without new contact forces -> u_free;
    correct(y)      add the contact response, with y = S^-1 C^T lambda^{k+1} from the precomputed columns;

so u^{k+1} = u_free + c y and the LCP matrix is c C S^-1 C^T with the scheme's constant `c`.

* `thesis` (eqs. 2.19-2.20 with the viscosity of 4.3): consistent mass, S = M + h/2 D + h^2/4 K, the new
  force acts over the whole step in the velocity update, c = h^2/2. Contact work per step
  lambda^{k+1} . (g^{k+1} - g^k) = -lambda^{k+1} . g^k <= 0 (the analogue of eq. 2.32 for this scheme).
* `redistributed` (Khenous, Laborde and Renard 2008): lumped mass with the contact nodes made massless,
  Newmark's average-acceleration rule in displacement form, S = K + 4/h^2 M_L + 2/h D, c = 1. The force is
  averaged over the step; contact work -(lambda^{k+1} . g^k + lambda^k . g^{k+1}) / 2 <= 0, which vanishes
  for massless contact nodes up to the release of a node: no spurious impact loss, a smooth force history.
"""

from __future__ import annotations

from petsc4py import PETSc


SCHEMES = ("thesis", "redistributed")

class Scheme:
    """Common state: displacement u, velocity v (PETSc vectors of V), the system matrix S."""

    name = ""
    S: PETSc.Mat

    def __init__(self, V, h: float, K: PETSc.Mat, D: PETSc.Mat | None, f: PETSc.Vec | None):
        self.V = V
        self.h = h
        self.K = K
        self.D = D
        self.f = f
        self.u = K.createVecRight()
        self.v = K.createVecRight()
        self.u_free = K.createVecRight()
        self.rhs = K.createVecRight()
        self.tmp = K.createVecRight()
        self.tmp2 = K.createVecRight()
        self.u_old = K.createVecRight()  # u^k, kept by correct() for the step's energy terms

    # -- energies (J) -------------------------------------------------------------------------------------
    def mass_mult(self, x: PETSc.Vec, y: PETSc.Vec) -> None:
        raise NotImplementedError

    def kinetic_energy(self) -> float:
        """1/2 v^T M v (thesis eq. 4.4)."""
        self.mass_mult(self.v, self.tmp)
        return 0.5 * self.v.dot(self.tmp)

    def elastic_energy(self) -> float:
        """1/2 u^T K u (thesis eq. 4.5)."""
        self.K.mult(self.u, self.tmp)
        return 0.5 * self.u.dot(self.tmp)

    def viscous_power_step(self, u_old: PETSc.Vec) -> float:
        """Energy dissipated by D over the last step: du^T D du / h, du = u^{k+1} - u^k (trapezoidal rule)."""
        if self.D is None:
            return 0.0
        self.tmp2.waxpy(-1.0, u_old, self.u)
        self.D.mult(self.tmp2, self.tmp)
        return self.tmp2.dot(self.tmp) / self.h

    def destroy(self) -> None:
        for obj in (self.u, self.v, self.u_free, self.rhs, self.tmp, self.tmp2, self.u_old, self.S):
            obj.destroy()


class ThesisTrapezoidal(Scheme):
    """Thesis eqs. 2.19-2.20 / 4.3 in velocity form, consistent mass."""

    name = "thesis"

    def __init__(self, V, h, M, K, D, f, bcs):
        super().__init__(V, h, K, D, f)
        self.M = M
        S = M.copy()
        S.axpy(h * h / 4.0, K, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        if D is not None:
            S.axpy(h / 2.0, D, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        # the explicit part M - h/2 D - h^2/4 K of eq. 4.3, once, so that a step costs two products
        R = S.duplicate(copy=True)
        R.scale(-1.0)
        R.axpy(2.0, M, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        self.R = R
        _unit_diagonal_on_bcs(S, bcs)
        self.S = S
        self.c = h * h / 2.0
        self.v_free = K.createVecRight()

    def mass_mult(self, x, y):
        self.M.mult(x, y)

    def free_step(self, ksp: PETSc.KSP) -> PETSc.Vec:
        h = self.h
        # rhs = (M - h/2 D - h^2/4 K) v - h K u + h f   (eq. 4.3 without the contact force)
        self.R.mult(self.v, self.rhs)
        self.K.mult(self.u, self.tmp)
        self.rhs.axpy(-h, self.tmp)
        if self.f is not None:
            self.rhs.axpy(h, self.f)
        self.v.copy(self.v_free)  # initial guess: the last velocity
        ksp.solve(self.rhs, self.v_free)
        # u_free = u + h/2 (v + v_free)   (eq. 2.20)
        self.u_free.waxpy(1.0, self.v, self.v_free)
        self.u_free.aypx(h / 2.0, self.u)
        return self.u_free

    def correct(self, y: PETSc.Vec | None) -> None:
        """u^{k+1} = u_free + h^2/2 y, v^{k+1} = v_free + h y."""
        self.u.copy(self.u_old)
        self.u_free.copy(self.u)
        self.v_free.copy(self.v)
        if y is not None:
            self.u.axpy(self.c, y)
            self.v.axpy(self.h, y)

    @staticmethod
    def contact_work(lam_old, lam_new, g_old, g_new) -> float:
        return float(lam_new @ (g_new - g_old))

    def destroy(self):
        super().destroy()
        self.v_free.destroy()
        self.R.destroy()


class RedistributedNewmark(Scheme):
    """Newmark average acceleration in displacement form with the redistributed lumped mass m."""

    name = "redistributed"

    def __init__(self, V, h, m: PETSc.Vec, K, D, f, bcs):
        super().__init__(V, h, K, D, f)
        self.m = m
        S = K.copy()
        if D is not None:
            S.axpy(2.0 / h, D, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        diag = m.copy()
        diag.scale(4.0 / (h * h))
        S.setDiagonal(diag, addv=PETSc.InsertMode.ADD_VALUES)
        diag.destroy()
        _unit_diagonal_on_bcs(S, bcs)
        self.S = S
        self.c = 1.0
        self.Ma = K.createVecRight()  # M a^k, the inertial force (0 on massless dofs)
        if f is not None:
            f.copy(self.Ma)  # at rest in strain, no contact force: M a^0 = f

    def mass_mult(self, x, y):
        y.pointwiseMult(self.m, x)

    def free_step(self, ksp: PETSc.KSP) -> PETSc.Vec:
        h = self.h
        # rhs = M (4/h^2 u + 4/h v) + M a + D (2/h u + v) + f
        self.tmp.waxpy(h, self.v, self.u)  # u + h v
        self.rhs.pointwiseMult(self.m, self.tmp)
        self.rhs.scale(4.0 / (h * h))
        self.rhs.axpy(1.0, self.Ma)
        if self.D is not None:
            self.tmp2.waxpy(2.0 / h, self.u, self.v)
            self.D.mult(self.tmp2, self.tmp)
            self.rhs.axpy(1.0, self.tmp)
        if self.f is not None:
            self.rhs.axpy(1.0, self.f)
        self.u_free.waxpy(h, self.v, self.u)  # initial guess: u + h v
        ksp.solve(self.rhs, self.u_free)
        return self.u_free

    def correct(self, y: PETSc.Vec | None) -> None:
        """u^{k+1} = u_free + y; v and M a from the Newmark relations."""
        h = self.h
        self.u.copy(self.u_old)
        self.u_free.copy(self.u)
        if y is not None:
            self.u.axpy(1.0, y)
        du = self.tmp2
        du.waxpy(-1.0, self.u_old, self.u)
        # M a^{k+1} = 4/h^2 M du - 4/h M v^k - M a^k
        self.tmp.pointwiseMult(self.m, du)
        self.Ma.scale(-1.0)
        self.Ma.axpy(4.0 / (h * h), self.tmp)
        self.tmp.pointwiseMult(self.m, self.v)
        self.Ma.axpy(-4.0 / h, self.tmp)
        # v^{k+1} = 2/h du - v^k
        self.v.scale(-1.0)
        self.v.axpy(2.0 / h, du)

    @staticmethod
    def contact_work(lam_old, lam_new, g_old, g_new) -> float:
        return float(0.5 * (lam_old + lam_new) @ (g_new - g_old))

    def destroy(self):
        super().destroy()
        self.Ma.destroy()


def _unit_diagonal_on_bcs(S: PETSc.Mat, bcs) -> None:
    """Put 1 on the (zeroed) diagonal of the axis u_r dofs so that S stays non-singular."""
    ones = S.createVecRight()
    for bc in bcs:
        dofs, n_owned = bc.dof_indices()
        ones.array[dofs[:n_owned]] = 1.0
    S.setDiagonal(ones, addv=PETSc.InsertMode.ADD_VALUES)
    ones.destroy()
