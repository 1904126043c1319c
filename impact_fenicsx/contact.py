"""Signorini contact with the rigid floor: candidate nodes, gaps, the Delassus matrix and the LCP solvers.

Thesis eqs. 2.21-2.26. The floor is the plane z = -R. For candidate node i the gap is
g_i = phi0_i + u_z,i (eq. 2.22, phi0_i = z_i + R), and the contact force on the ball is C^T lambda, with
lambda_i >= 0 the nodal force in newtons acting upward on the u_z dof of node i.

Contact operator B (eq. 3.3): we use the *lumped* boundary form along the floor normal, B = C^T W with
W = diag(w_i), w_i = 2 pi int phi_i r ds, and solve for the nodal forces lambda = W N. The consistent form
int nu phi_i phi_j ds couples neighbouring nodes and uses the ball's normal instead of the floor's: its force is
then not along the gradient of the gap, which breaks the energy identity (2.32) (a node just outside the contact
set is pushed while its gap changes) and makes Mc non-symmetric, so the LCP is no longer a QP. With the lumped
form Mc = c C S^-1 C^T is symmetric positive definite (checked), the LCP is the bound-constrained QP
min 1/2 l^T Mc l + q^T l, l >= 0, and the contact work per step is -lambda^{k+1} . g^k <= 0.

Every rank solves the same small LCP redundantly (the n_c candidate values are summed over ranks with one
Allreduce); only candidate dofs cross ranks.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from .mesh import Tag

log = logging.getLogger(__name__)


class ContactError(RuntimeError):
    """The contact problem failed (LCP not converged, candidate set too small, certificate failed)."""


class CandidateSet:
    """The candidate contact nodes: the nodes of the CONTACT arc, numbered globally by radius.

    Attributes (identical on all ranks): n (count), r, z, phi0 (initial gaps, m); per rank: local_dofs
    (owned u_z dofs) and slots (their global candidate numbers). Collective on comm.
    """

    def __init__(self, V: fem.FunctionSpace, facet_tags, ball_radius: float):
        msh = V.mesh
        self.comm = msh.comm
        fdim = msh.topology.dim - 1
        dofs = fem.locate_dofs_topological(V.sub(1), fdim, facet_tags.find(Tag.CONTACT))
        n_owned = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
        dofs = np.sort(dofs[dofs < n_owned]).astype(np.int32)
        xyz = V.tabulate_dof_coordinates()[dofs // 2]
        mine = np.column_stack([xyz[:, 0], xyz[:, 1]])
        everyone = self.comm.allgather(mine)
        allrz = np.vstack(everyone) if everyone else np.zeros((0, 2))
        order = np.lexsort((allrz[:, 1], allrz[:, 0]))
        self.r = allrz[order, 0].copy()
        self.z = allrz[order, 1].copy()
        self.n = len(self.r)
        if self.n == 0:
            raise ContactError("no candidate contact node: the CONTACT arc of the mesh is empty")
        offsets = np.cumsum([0] + [len(e) for e in everyone])
        inverse = np.empty(self.n, dtype=np.int64)
        inverse[order] = np.arange(self.n)
        self.local_dofs = dofs
        self.slots = inverse[offsets[self.comm.rank]: offsets[self.comm.rank + 1]]
        self.phi0 = self.z + ball_radius  # eq. 2.22: distance to the floor z = -R at t = 0
        self._buf = np.zeros(self.n)
        self._out = np.zeros(self.n)

    def gather(self, local_array: npt.NDArray[np.float64], out: npt.NDArray[np.float64] | None = None):
        """Candidate values of a dof vector (owned local array), on every rank. Collective."""
        self._buf[:] = 0.0
        self._buf[self.slots] = local_array[self.local_dofs]
        out = self._out if out is None else out
        self.comm.Allreduce(self._buf, out, op=MPI.SUM)
        return out

    def gaps(self, u_local: npt.NDArray[np.float64], out=None) -> npt.NDArray[np.float64]:
        """g = phi0 + u_z at the candidates (m), eq. 2.22. Collective."""
        g = self.gather(u_local, out)
        g += self.phi0
        return g


def delassus_responses(ksp: PETSc.KSP, S: PETSc.Mat, cand: CandidateSet,
                       forces: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """Y = S^-1 F (owned rows, one column per candidate) and W = C Y, by n_c solves with the step KSP.

    F is C^T (a unit upward force on the u_z dof of each candidate: the lumped operator), or the rows of
    `forces` (n_c x owned dofs: the consistent operator, a unit pressure around each candidate). For the
    lumped operator W is symmetric: it is symmetrised (its asymmetry is the KSP tolerance) and checked
    positive definite, which makes the LCP uniquely solvable (thesis Theorem 1); for the consistent one the
    symmetric part is checked. Collective. Returns (Y, W, iterations).
    """
    rhs = S.createVecRight()
    sol = S.createVecRight()
    n_local = rhs.getLocalSize()
    Y = np.zeros((n_local, cand.n))
    its = 0
    slot_of_dof = dict(zip(cand.slots.tolist(), cand.local_dofs.tolist(), strict=True))
    for j in range(cand.n):
        if forces is None:
            rhs.set(0.0)
            if j in slot_of_dof:
                rhs.array[slot_of_dof[j]] = 1.0
        else:
            rhs.array[:] = forces[j]
        sol.set(0.0)
        ksp.solve(rhs, sol)
        check_ksp(ksp, f"Delassus column {j}")
        its += ksp.getIterationNumber()
        Y[:, j] = sol.array
    rhs.destroy()
    sol.destroy()
    Wl = np.zeros((cand.n, cand.n))
    Wl[cand.slots, :] = Y[cand.local_dofs, :]
    W = np.zeros_like(Wl)
    cand.comm.Allreduce(Wl, W, op=MPI.SUM)
    asym = np.abs(W - W.T).max() / np.abs(W).max()
    if forces is None:
        W = 0.5 * (W + W.T)
    eig = np.linalg.eigvalsh(0.5 * (W + W.T))
    if eig[0] <= 0.0:
        raise ContactError(f"Delassus matrix not positive definite (smallest eigenvalue {eig[0]:.3e})")
    log.debug("Delassus matrix: n=%d asymmetry %.1e condition %.2e", cand.n, asym, eig[-1] / eig[0])
    return Y, W, its


def check_ksp(ksp: PETSc.KSP, what: str) -> None:
    """Raise with PETSc's reason when a KSP solve did not converge."""
    reason = ksp.getConvergedReason()
    if reason <= 0:
        names = {v: k for k, v in vars(PETSc.KSP.ConvergedReason).items() if isinstance(v, int)}
        raise RuntimeError(f"linear solver ({ksp.getOptionsPrefix()}) did not converge in {what}: "
                           f"{names.get(reason, reason)} after {ksp.getIterationNumber()} iterations, "
                           f"residual {ksp.getResidualNorm():.3e}")


@dataclass
class LCPResult:
    iterations: int
    residual: float  # ||min(diag(A) x, A x + q)||_inf, in metres (thesis eq. 3.5 in gap units)


class LCP:
    """The contact LCP 0 <= x _|_ A x + q >= 0 with A = c W (m/N) symmetric positive definite.

    Solved in Jacobi-scaled variables y = x / s, s = diag(A)^-1/2, so that the scaled matrix has a unit
    diagonal. Subclasses implement `_solve_scaled`.
    """

    def __init__(self, A: np.ndarray, tol: float, max_it: int):
        self.n = A.shape[0]
        self.d = np.diag(A).copy()
        self.s = 1.0 / np.sqrt(self.d)
        self.As = A * np.outer(self.s, self.s)
        self.A = A
        self.tol = tol
        self.max_it = max_it

    def solve(self, q: np.ndarray, x: np.ndarray) -> LCPResult:
        """Solve for x (N) in place, warm-started from its content. Raises ContactError if not converged."""
        qs = q * self.s
        y = x / self.s
        scale = max(np.abs(qs).max(), np.finfo(float).tiny)
        its = self._solve_scaled(qs, y, self.tol * scale)
        np.maximum(y, 0.0, out=y)
        x[:] = y * self.s
        w = self.As @ y + qs
        res = float(np.abs(np.minimum(y, w) / self.s).max())
        return LCPResult(its, res)

    def destroy(self) -> None:
        pass


class PGS(LCP):
    """Projected Gauss-Seidel (thesis eq. 3.4) with the stopping residual of eq. 3.5."""

    name = "pgs"

    def _solve_scaled(self, q, y, atol):
        A = self.As
        for it in range(1, self.max_it + 1):
            for i in range(self.n):
                y[i] = max(0.0, y[i] - (q[i] + A[i] @ y))
            if np.abs(np.minimum(y, A @ y + q)).max() <= atol:
                return it
        raise ContactError(f"projected Gauss-Seidel did not converge in {self.max_it} sweeps "
                           f"(residual {np.abs(np.minimum(y, A @ y + q)).max():.3e} > {atol:.3e}); "
                           "raise contact.max_it or use contact.solver = 'tao'")


class ActiveSet(LCP):
    """Primal-dual active set (semismooth Newton) method for the LCP (Hintermueller, Ito and Kunisch 2002).

    J = {i : y_i - w_i > 0} with w = A y + q; y_J solves A_JJ y_J = -q_J, y = 0 elsewhere; repeat until J
    stops changing. Exact to round-off when it stops, one or two small dense solves a step when warm-started
    from the last step's forces. A set that recurs before convergence (cycling, possible for a general SPD
    matrix) or max_it reached raises ContactError.
    """

    name = "active_set"

    def _solve_scaled(self, q, y, atol):
        A = self.As
        w = A @ y + q
        J = (y - w) > 0.0
        seen = set()
        for it in range(1, self.max_it + 1):
            key = J.tobytes()
            if key in seen:
                break
            seen.add(key)
            y[:] = 0.0
            if J.any():
                idx = np.flatnonzero(J)
                y[idx] = np.linalg.solve(A[np.ix_(idx, idx)], -q[idx])
            w = A @ y + q
            J_new = (y - w) > 0.0
            if np.array_equal(J_new, J) and np.abs(np.minimum(y, w)).max() <= atol:
                return it
            J = J_new
        raise ContactError(f"the active-set LCP solver did not converge ({'cycling' if it < self.max_it else 'max_it'}"
                           f" after {it} iterations, residual {np.abs(np.minimum(y, w)).max():.3e} > {atol:.3e});"
                           " use contact.solver = 'tao'")


class TaoQP(LCP):
    """The LCP as the bound-constrained QP min 1/2 y^T A y + q^T y, y >= 0, solved with PETSc TAO.

    The TAO object has the options prefix `contact_`, so -contact_tao_type, -contact_tao_monitor, ... work.
    A solve that ends with a negative TAO reason raises ContactError naming the reason.
    """

    name = "tao"

    def __init__(self, A, tol, max_it, tao_type="tron", prefix="contact_"):
        super().__init__(A, tol, max_it)
        n = self.n
        self.H = PETSc.Mat().createDense((n, n), array=self.As.copy(), comm=PETSc.COMM_SELF)
        self.H.assemble()
        self.y = PETSc.Vec().createSeq(n)
        self.g = PETSc.Vec().createSeq(n)
        self.q = PETSc.Vec().createSeq(n)
        self.lb = PETSc.Vec().createSeq(n)
        self.ub = PETSc.Vec().createSeq(n)
        self.lb.set(0.0)
        self.ub.set(PETSc.INFINITY)
        self.tao = PETSc.TAO().create(PETSc.COMM_SELF)
        self.tao.setOptionsPrefix(prefix)
        self.tao.setType(tao_type)
        self.tao.setObjectiveGradient(self._objective_gradient, self.g)
        self.tao.setHessian(self._hessian, self.H)
        self.tao.setVariableBounds(self.lb, self.ub)
        self.tao.setMaximumIterations(max_it)
        self.tao.setFromOptions()
        self.type = self.tao.getType()

    def _objective_gradient(self, tao, y, g):
        self.H.mult(y, g)
        f = 0.5 * y.dot(g) + self.q.dot(y)
        g.axpy(1.0, self.q)
        return f

    def _hessian(self, tao, y, H, P):
        pass  # constant

    def _solve_scaled(self, q, y, atol):
        self.q.array[:] = q
        self.y.array[:] = np.maximum(y, 0.0)
        self.tao.setTolerances(gatol=atol, grtol=0.0, gttol=0.0)
        self.tao.solve(self.y)
        reason = self.tao.getConvergedReason()
        if reason < 0:
            names = {v: k for k, v in vars(PETSc.TAO.ConvergedReason).items() if isinstance(v, int)}
            _, gnorm, _ = self.tao.getSolutionNorm()
            raise ContactError(f"TAO ({self.type}) did not solve the contact LCP: {names.get(reason, reason)} "
                               f"after {self.tao.getIterationNumber()} iterations (projected gradient norm "
                               f"{gnorm:.3e}, tolerance {atol:.3e}); raise contact.max_it "
                               "or try -contact_tao_type bnls / contact.solver = 'pgs'")
        y[:] = self.y.array
        return self.tao.getIterationNumber()

    def destroy(self):
        for obj in (self.tao, self.H, self.y, self.g, self.q, self.lb, self.ub):
            obj.destroy()


def make_lcp(kind: str, A: np.ndarray, tol: float, max_it: int, tao_type: str = "tron") -> LCP:
    if kind == "tao":
        return TaoQP(A, tol, max_it, tao_type)
    if kind == "pgs":
        return PGS(A, tol, max_it)
    if kind == "active_set":
        return ActiveSet(A, tol, max_it)
    raise ValueError(f"contact.solver = {kind!r}: allowed 'tao', 'pgs', 'active_set'")


@dataclass
class Certificate:
    """Complementarity certificate of one step (SI units)."""

    min_gap: float  # m
    min_force: float  # N
    max_complementarity: float  # max |lambda_i g_i|, J
    residual: float  # m


def certificate(lam: np.ndarray, g: np.ndarray, residual: float) -> Certificate:
    return Certificate(float(g.min()), float(lam.min()), float(np.abs(lam * g).max()), residual)
