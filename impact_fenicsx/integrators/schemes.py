"""Contact time integration: the thesis's trapezoidal scheme and two mass-redistributed schemes.

All three advance M a + D v + f_int(u) = f + C^T lambda with the trapezoidal rule (Newmark beta = 1/4,
gamma = 1/2) and enforce the Signorini condition at t^{k+1} (position level). Each scheme owns its mass
(consistent or lumped) and declares the interface the step solvers use (`Scheme`):

    free_step(ksp)  the linear step without new contact forces, S x = rhs(u^k, v^k) -> u_free;
    correct(y)      add the contact response y = S^-1 C^T lambda^{k+1} (precomputed columns): u = u_free + c y;
    contact_work    the work of the contact forces over the step;

so the linear LCP matrix is c C S^-1 C^T with the scheme's constant `c`. The impulse schemes also give the
nonlinear step (solve/newton.py) its residual: `inertia_residual`, `accept`.

* `thesis` (eqs. 2.19-2.20 with the viscosity of 4.3): consistent mass, S = M + h/2 D + h^2/4 K, the new
  force acts over the whole step in the velocity update, c = h^2/2. Contact work per step
  lambda^{k+1} . (g^{k+1} - g^k) = -lambda^{k+1} . g^k <= 0 (the analogue of eq. 2.32 for this scheme).
* `redistributed`: the same update with the lumped mass in which the contact nodes are massless (Khenous,
  Laborde and Renard 2008). Contact work -lambda^{k+1} . g^k <= 0 for any dt; a massless node carries no
  kinetic energy into the contact, so the loss at small steps is smaller than the thesis scheme's (1.3e-7
  against 2e-6 of the initial energy at 0.25 h/c_L on the coarse drop; equal, 3.5e-4, at 20 h/c_L).
* `redistributed_newmark`: massless contact nodes with Newmark's average-acceleration rule in displacement
  form, S = K + 4/h^2 M_L + 2/h D, c = 1. The force is averaged over the step; contact work
  (lambda^k . g^{k+1} - lambda^{k+1} . g^k) / 2, which is positive when a node is released, so the energy
  can grow at large steps, erratically in dt (measured on the coarse drop: <= 3e-13 up to 20 h/c_L, 9e-4 at
  60, 3.9e-3 at 100, where the run stops with an InstabilityError). The stability issue's lead; kept for
  comparison.

The thesis's position-level scheme has no measured step limit here (docs/stability.md): with the lumped
contact operator it is dissipative for every dt.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from petsc4py import PETSc

from ..physics import forms

SCHEMES = ("thesis", "redistributed", "redistributed_newmark")


class Scheme(ABC):
    """The state u, v (PETSc vectors of V) of one body, its mass and its step matrix S.

    Args:
        V: the displacement space; h: the step (s); material: an ElasticMaterial (density, Lame and viscosity
        parameters of the linear operators); K, D: stiffness and the whole damping (None: none); f: body force
        vector or None; bcs: the Dirichlet conditions; massless_dofs: the contact dofs whose nodes a
        redistributed mass leaves massless; extra_damping: a damping matrix outside the material's forms (the
        absorbing boundary's dashpots), added to S.
    """

    name = ""
    S: PETSc.Mat
    c: float  # u^{k+1} = u_free + c S^-1 C^T lambda^{k+1}
    #: Whether the scheme applies the contact force as the impulse h lambda^{k+1} (the Newton step needs it).
    impulse = True

    def __init__(self, V, h: float, material, K: PETSc.Mat, D: PETSc.Mat | None, f: PETSc.Vec | None, bcs):
        self.V = V
        self.h = h
        self.material = material
        self.K = K
        self.D = D
        self.f = f
        self.bcs = bcs
        self.u = K.createVecRight()
        self.v = K.createVecRight()
        self.u_free = K.createVecRight()
        self.rhs = K.createVecRight()
        self.tmp = K.createVecRight()
        self.tmp2 = K.createVecRight()
        self.u_old = K.createVecRight()  # u^k, kept by correct() for the step's energy terms

    def start(self) -> None:  # noqa: B027 -- a hook: most schemes need nothing
        """Called once before the first step, after the initial u and v are set."""

    def state_vectors(self) -> dict[str, PETSc.Vec]:
        """The vectors that carry the state from step to step (what a checkpoint saves)."""
        return {"u": self.u, "v": self.v}

    @abstractmethod
    def mass_mult(self, x: PETSc.Vec, y: PETSc.Vec) -> None:
        """y = M x with the scheme's mass."""

    @abstractmethod
    def free_step(self, ksp: PETSc.KSP) -> PETSc.Vec:
        """Advance without new contact forces; returns u_free (owned by the scheme)."""

    @abstractmethod
    def correct(self, y: PETSc.Vec | None) -> None:
        """u^{k+1} = u_free + c y (y = S^-1 C^T lambda^{k+1}, None for no contact force), and v^{k+1}."""

    @staticmethod
    @abstractmethod
    def contact_work(lam_old: np.ndarray, lam_new: np.ndarray, dq: np.ndarray) -> float:
        """Work of the contact forces over the step (J) given the change dq of the contact coordinates."""

    # -- energies (J) -------------------------------------------------------------------------------------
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


def _assemble(V, material, mass_factor: float, c_k: float, c_d: float, bcs, diagonal: float):
    return forms.assemble_matrix(
        forms.combined_form(V, material.density, mass_factor, *material.combination(c_k, c_d)), bcs, diagonal)


class ThesisTrapezoidal(Scheme):
    """Thesis eqs. 2.19-2.20 / 4.3 in velocity form with the consistent mass: the contact impulse
    h lambda^{k+1} acts in the velocity update. RedistributedTrapezoidal runs the same update with a lumped
    mass whose contact nodes are massless."""

    name = "thesis"

    def __init__(self, V, h, material, K, D, f, bcs, massless_dofs=None, extra_damping=None):
        super().__init__(V, h, material, K, D, f, bcs)
        m = self._lumped_mass(massless_dofs)
        consistent = 1.0 if m is None else 0.0
        # S = M + h/2 D + h^2/4 K (eq. 4.3), assembled once as one form (plus a boundary damping, if any)
        self.S = _assemble(V, material, consistent, h * h / 4.0, h / 2.0, bcs, diagonal=1.0)
        if extra_damping is not None:
            self.S.axpy(h / 2.0, extra_damping, PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
        if m is None:
            self.M = forms.assemble_matrix(forms.mass_form(V, material.density), bcs)
            self.m = None
        else:
            self.S.setDiagonal(m, addv=PETSc.InsertMode.ADD_VALUES)
            self.M = None
            self.m = m
        self.c = h * h / 2.0
        self.v_free = K.createVecRight()
        self.dv = K.createVecRight()  # the free velocity increment; the last one is the next initial guess

    def _lumped_mass(self, massless_dofs):
        """None: the consistent mass (the thesis)."""
        return None

    def state_vectors(self):
        return {**super().state_vectors(), "dv": self.dv}  # dv: the next initial guess

    def mass_mult(self, x, y):
        if self.M is not None:
            self.M.mult(x, y)
        else:
            y.pointwiseMult(self.m, x)

    def free_rhs(self) -> PETSc.Vec:
        """The right-hand side of eq. 4.3 in the increment dv = v^{k+1} - v^k without the contact force,
        rhs = h f - h K (u^k + h/2 v^k) - h D v^k (owned by the scheme)."""
        h = self.h
        self.tmp.waxpy(h / 2.0, self.v, self.u)
        self.K.mult(self.tmp, self.rhs)
        self.rhs.scale(-h)
        if self.D is not None:
            self.D.mult(self.v, self.tmp)
            self.rhs.axpy(-h, self.tmp)
        if self.f is not None:
            self.rhs.axpy(h, self.f)
        return self.rhs

    def accept_increment(self, dv: PETSc.Vec) -> None:
        """Take the step's velocity increment dv (contact impulse included): v^{k+1} = v^k + dv, u^{k+1} = u^k +
        h v^k + h/2 dv (eq. 2.20); dv is also the next step's initial guess."""
        self.u.copy(self.u_old)
        self.u.axpy(self.h, self.v)
        self.u.axpy(self.h / 2.0, dv)
        self.v.axpy(1.0, dv)
        dv.copy(self.dv)

    def free_step(self, ksp: PETSc.KSP) -> PETSc.Vec:
        """Eq. 4.3 without the contact force, solved for the increment dv = v_free - v^k:
        S dv = h f - h K (u^k + h/2 v^k) - h D v^k (the same system; the small increment keeps the solver's
        relative tolerance relative to the change, not to the rigid-body velocity)."""
        h = self.h
        self.free_rhs()
        ksp.solve(self.rhs, self.dv)
        self.v_free.waxpy(1.0, self.dv, self.v)
        # u_free = u + h/2 (v + v_free)   (eq. 2.20)
        self.u_free.waxpy(h, self.v, self.u)
        self.u_free.axpy(h / 2.0, self.dv)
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
    def contact_work(lam_old, lam_new, dq) -> float:
        """Work of the contact impulse over the step, lambda^{k+1} . dq, with dq the change of the contact
        coordinates (the gaps, for the lumped operator: then -lambda^{k+1} . g^k <= 0)."""
        return float(lam_new @ dq)

    # -- the nonlinear step (solve/newton.py) ----------------------------------------------------------------
    # With u^{k+1} = u^k + h/2 (v^k + v^{k+1}) the update M (v^{k+1} - v^k) = h [f - (f_int^k + f_int^{k+1})/2
    # - D (u^{k+1} - u^k)/h + C^T lambda^{k+1}] is, times h/2, the residual in u^{k+1} = x
    #     R(x) = M (x - u^k - h v^k) + h/2 D (x - u^k) + h^2/4 (f_int(x) + f_int^k - 2 f) - c C^T lambda,
    # c = h^2/2, whose Jacobian M + h/2 D + h^2/4 K_t is S for a linear material.
    jacobian_coefficients = property(lambda self: (1.0, self.h / 2.0, self.h * self.h / 4.0))

    def inertia_residual(self, x: PETSc.Vec, out: PETSc.Vec) -> None:
        """out = M (x - u^k - h v^k) + h/2 D (x - u^k)."""
        self.tmp2.waxpy(-1.0, self.u, x)  # x - u
        if self.D is not None:
            self.D.mult(self.tmp2, out)
            out.scale(self.h / 2.0)
        else:
            out.set(0.0)
        self.tmp2.axpy(-self.h, self.v)
        self.mass_mult(self.tmp2, self.tmp)
        out.axpy(1.0, self.tmp)

    def accept(self, x: PETSc.Vec) -> None:
        """Take u^{k+1} = x from a nonlinear solve: v^{k+1} = 2 (u^{k+1} - u^k) / h - v^k (eq. 2.20)."""
        self.u.copy(self.u_old)
        x.copy(self.u)
        self.tmp2.waxpy(-1.0, self.u_old, self.u)
        self.v.scale(-1.0)
        self.v.axpy(2.0 / self.h, self.tmp2)

    def destroy(self):
        super().destroy()
        self.v_free.destroy()
        self.dv.destroy()
        for obj in (self.M, self.m):
            if obj is not None:
                obj.destroy()


class RedistributedTrapezoidal(ThesisTrapezoidal):
    """The thesis's update (contact impulse h lambda^{k+1}) with the redistributed lumped mass: massless
    contact nodes (Khenous, Laborde and Renard 2008). Contact work -lambda^{k+1} . g^k <= 0 for any dt."""

    name = "redistributed"

    def _lumped_mass(self, massless_dofs):
        return forms.lumped_mass(self.V, self.material.density, massless_dofs, self.bcs)


class RedistributedNewmark(Scheme):
    """Newmark average acceleration in displacement form with the redistributed lumped mass m: the lead of
    the stability issue. The contact force is averaged over the step, so the contact work per step is
    (lambda^k . g^{k+1} - lambda^{k+1} . g^k) / 2: negative at impact, positive when a node is released."""

    name = "redistributed_newmark"
    impulse = False

    def __init__(self, V, h, material, K, D, f, bcs, massless_dofs=None, extra_damping=None):
        super().__init__(V, h, material, K, D, f, bcs)
        self.m = m = forms.lumped_mass(V, material.density, massless_dofs, bcs)
        S = _assemble(V, material, 0.0, 1.0, 2.0 / h, bcs, diagonal=1.0)  # K + 2/h D
        if extra_damping is not None:
            S.axpy(2.0 / h, extra_damping, PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
        diag = m.copy()
        diag.scale(4.0 / (h * h))
        S.setDiagonal(diag, addv=PETSc.InsertMode.ADD_VALUES)
        diag.destroy()
        self.S = S
        self.c = 1.0
        self.Ma = K.createVecRight()  # M a^k, the inertial force (0 on massless dofs)
        self.d = K.createVecRight()

    def state_vectors(self):
        return {**super().state_vectors(), "Ma": self.Ma, "d": self.d}

    def start(self) -> None:
        if self.f is not None:
            self.f.copy(self.Ma)  # no strain, no contact force, rigid velocity: M a^0 = f

    def mass_mult(self, x, y):
        y.pointwiseMult(self.m, x)

    def free_step(self, ksp: PETSc.KSP) -> PETSc.Vec:
        """Newmark's predictor-corrector form of S u^{k+1} = M (4/h^2 u + 4/h v + a) + D (2/h u + v) + f,
        solved for the increment d = u_free - (u^k + h v^k): S d = M a^k + f - K (u^k + h v^k) - D v^k."""
        h = self.h
        self.tmp2.waxpy(h, self.v, self.u)  # u + h v
        self.K.mult(self.tmp2, self.rhs)
        self.rhs.aypx(-1.0, self.Ma)
        if self.D is not None:
            self.D.mult(self.v, self.tmp)
            self.rhs.axpy(-1.0, self.tmp)
        if self.f is not None:
            self.rhs.axpy(1.0, self.f)
        ksp.solve(self.rhs, self.d)  # the last increment is the initial guess
        self.u_free.waxpy(1.0, self.d, self.tmp2)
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
    def contact_work(lam_old, lam_new, dq) -> float:
        """Work of the averaged contact force, (lambda^k + lambda^{k+1})/2 . dq."""
        return float(0.5 * (lam_old + lam_new) @ dq)

    def destroy(self):
        super().destroy()
        for obj in (self.Ma, self.d, self.m):
            obj.destroy()


SCHEME_CLASSES = {"thesis": ThesisTrapezoidal, "redistributed": RedistributedTrapezoidal,
                  "redistributed_newmark": RedistributedNewmark}


def make_scheme(name: str, V, h, material, K, D, f, bcs, massless_dofs, extra_damping=None) -> Scheme:
    """The scheme `name` (contact.scheme) for one body. D is the whole damping matrix (Kelvin-Voigt plus
    `extra_damping`, a boundary damping that the material's combined forms do not know)."""
    return SCHEME_CLASSES[name](V, h, material, K, D, f, bcs, massless_dofs, extra_damping)
