"""The linear step: superposition of the free motion and precomputed contact responses (thesis sec. 2.4).

For bodies whose internal force is K u (linear materials) and a frictionless contact, the step is

    u_s^{k+1} = u_s,free + c S_s^-1 F_s^T lambda^{k+1}      for each body s,
    0 <= lambda^{k+1}  _|_  g^{k+1} = q + A lambda^{k+1} >= 0,     q = phi0 + sum_s G_s u_s,free,

with A = c sum_s G_s S_s^-1 F_s^T (eq. 2.25). S_s is constant, so each body's KSP is set up once and the
responses Y_s = S_s^-1 F_s^T (one column per candidate) are computed once, by n_c solves. A step then costs one
solve per body for the free motion, one small LCP (skipped while nothing can touch) and a combination of the
precomputed responses, not a second solve. Collective on the communicator.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from ..contact import ContactError
from ..contact.lcp import make_lcp
from ..errors import InstabilityError
from ..parallel import agree
from .ksp import check_ksp, make_step_ksp

log = logging.getLogger(__name__)


@dataclass
class StepResult:
    """What a step solver produced (SI units); the arrays are the solver's buffers, copy to keep them."""

    lam: np.ndarray  # nodal contact forces at t^{k+1}, N
    gaps: np.ndarray  # gaps at t^{k+1}, m
    lcp_iterations: int = 0
    lcp_residual: float = 0.0  # m
    ksp_iterations: int = 0
    ksp_residual: float = 0.0
    contact_work: float = 0.0  # J, over the step
    newton_iterations: int = 0
    plastic_work: float = 0.0  # J, the ball's over the step
    floor_plastic_work: float = 0.0  # J, the floor's over the step
    lcp_solved: bool = False  # whether an LCP was solved (it is skipped while nothing can touch)
    friction_work: float = 0.0  # J, work of the friction forces on the ball over the step (<= 0)
    tangential_force: np.ndarray | None = None  # N, the sum of the friction forces (x, y, 0) on the modelled part
    stick_fraction: float = 0.0  # 1, the share of the contact area (lumped) whose nodes stick


def delassus_responses(ksp, S, side, comm) -> tuple[np.ndarray, np.ndarray, int]:
    """Y = S^-1 F^T (owned rows, one column per candidate) and the side's block G Y, by n_c solves with the
    step KSP. Collective. Returns (Y, W_side, iterations)."""
    rhs = S.createVecRight()
    sol = S.createVecRight()
    n_local = rhs.getLocalSize()
    Y = np.zeros((n_local, side.n))
    its = 0
    for j in range(side.n):
        side.unit_force(j, rhs.array)
        sol.set(0.0)
        ksp.solve(rhs, sol)
        check_ksp(ksp, f"Delassus column {j}")
        its += ksp.getIterationNumber()
        Y[:, j] = sol.array
    rhs.destroy()
    sol.destroy()
    return Y, side.gather_columns(Y), its


def check_delassus(W: np.ndarray, symmetric: bool) -> np.ndarray:
    """Symmetrise W when it should be symmetric (its asymmetry is the KSP tolerance) and check that its
    symmetric part is positive definite, which makes the LCP uniquely solvable (thesis Theorem 1)."""
    asym = np.abs(W - W.T).max() / np.abs(W).max()
    if symmetric:
        W = 0.5 * (W + W.T)
    eig = np.linalg.eigvalsh(0.5 * (W + W.T))
    if eig[0] <= 0.0:
        raise ContactError(f"Delassus matrix not positive definite (smallest eigenvalue {eig[0]:.3e})")
    log.debug("Delassus matrix: n=%d asymmetry %.1e condition %.2e", W.shape[0], asym, eig[-1] / eig[0])
    return W


class LinearStep:
    """The precomputed fast path for linear, frictionless bodies.

    Args:
        bodies: the bodies (run/model.py Body), each with a scheme; pair: the ContactPair, whose sides are in
        the order of `bodies`; scene: the Scene (contact and solver settings); comm; scope: the OptionsScope
        of the run; timers: the run's Timers (the LCP's time goes to "lcp").
    """

    name = "linear"

    def __init__(self, bodies, pair, scene, comm, scope, timers):
        self.bodies = bodies
        self.pair = pair
        self.comm = comm
        self.timers = timers
        self.kspes = []
        self._aij = []
        self.y = []
        self.lcp = None
        try:
            self._setup(bodies, pair, scene, comm, scope)
        except BaseException:
            self.destroy()
            raise

    def _setup(self, bodies, pair, scene, comm, scope) -> None:
        self.responses = []  # YT per body: one row per candidate, its response S^-1 F^T e_j (owned dofs)
        self.delassus_iterations = 0
        W = None
        for body, side in zip(bodies, pair.sides, strict=True):
            ksp, aij = make_step_ksp(body.scheme.S, scene.solver, comm, scope, prefix=body.prefix + "step_")
            self.kspes.append(ksp)
            self._aij.append(aij)
            Y, W_side, its = delassus_responses(ksp, body.scheme.S, side, comm)
            self.delassus_iterations += its
            self.responses.append(np.ascontiguousarray(Y.T))
            del Y
            W = W_side if W is None else W + W_side
        # checked redundantly on every rank; agreed, so that a failure on one rank only is everyone's at once
        error, self.W = None, W
        try:
            self.W = check_delassus(W, symmetric=all(side.lumped for side in pair.sides))
        except Exception as exc:  # noqa: BLE001 -- agreed below, raised on every rank
            error = exc
        agree(comm, error)
        self.c = bodies[0].scheme.c
        self.A = self.c * self.W  # LCP matrix Mc (eq. 2.25), m/N
        cc = scene.contact
        self.lcp = make_lcp(cc.solver, self.A, cc.tol, cc.max_it, cc.tao_type)
        n = pair.n
        self.q = np.zeros(n)
        self._gather = np.zeros(n)
        self.lam_new = np.zeros(n)
        self.g_new = np.zeros(n)
        self.y = [b.scheme.u.duplicate() for b in bodies]
        self.lumped = all(side.lumped for side in pair.sides)

    @property
    def ksp(self):
        """The ball's step KSP."""
        return self.kspes[0]

    def advance(self, k: int, t: float, lam: np.ndarray, g: np.ndarray) -> StepResult:
        """Step k (to time t) from the forces lam and gaps g of step k-1. Collective."""
        q = self.q
        its = 0
        ksp_res = 0.0
        for i, (body, ksp) in enumerate(zip(self.bodies, self.kspes, strict=True)):
            u_free = body.scheme.free_step(ksp)
            if ksp.getConvergedReason() <= 0:
                check_ksp(ksp, f"step {k} (t = {t:.4e} s)")
            its += ksp.getIterationNumber()
            ksp_res = max(ksp_res, ksp.getResidualNorm())
            side = self.pair.sides[i]
            if i == 0:
                side.gaps_from(u_free.array, out=q)
            else:
                q += side.gaps_from(u_free.array, out=self._gather)
        q += self.pair.phi0
        scheme_name = self.bodies[0].scheme.name
        if not np.isfinite(q).all():
            raise InstabilityError(f"{scheme_name} scheme: NaN/Inf in the displacement at step {k} "
                                   f"(t = {t:.4e} s); try a smaller time.dt or contact.scheme")
        lam_new, g_new = self.lam_new, self.g_new
        result = StepResult(lam_new, g_new, ksp_iterations=its, ksp_residual=ksp_res)
        if q.min() > 0.0 and not lam.any():
            lam_new[:] = 0.0  # no candidate can touch and no force was active: no LCP
            g_new[:] = q
        else:
            t_l = time.perf_counter()
            lam_new[:] = lam  # warm start
            # every rank solves the same LCP on the same data (q summed by one Allreduce, W replicated, a
            # deterministic solver), so a solver that fails fails on every rank at once and the error is
            # collective. A failure on one rank only (a fault of that process) is ended by the safety net
            # (parallel.py); an agreement here would cost an Allreduce a step (28 us, 5 % of the thesis run
            # on 2 ranks)
            try:
                res = self.lcp.solve(q, lam_new)
            except Exception as exc:
                h = self.bodies[0].scheme.h
                raise ContactError(f"{scheme_name} scheme, step {k} (t = {t:.4e} s, dt = {h:.3e} s): {exc}") from exc
            result.lcp_iterations, result.lcp_residual = res.iterations, res.residual
            result.lcp_solved = True
            np.dot(self.A, lam_new, out=g_new)
            g_new += q
            self.timers.add("lcp", time.perf_counter() - t_l)
        active = np.flatnonzero(lam_new > 0.0)
        for body, YT, y in zip(self.bodies, self.responses, self.y, strict=True):
            if active.size:
                # y = S^-1 F^T lambda from the precomputed responses (no second solve); the rows of YT past
                # the outermost active node are not touched, so a step costs n_active x n_dofs flops
                m = active[-1] + 1
                np.dot(lam_new[:m], YT[:m], out=y.array_w)
                body.scheme.correct(y)
            else:
                body.scheme.correct(None)
        if self.lumped:
            dq = g_new - g  # G du
        else:  # the ball's consistent force rows: F du
            s = self.bodies[0].scheme
            dq = self.pair.sides[0].work_coordinates(s.u.array_r - s.u_old.array_r)
        result.contact_work = self.bodies[0].scheme.contact_work(lam, lam_new, dq)
        return result

    def destroy(self) -> None:
        """Free the PETSc objects (also those of a set-up that failed half way). Collective."""
        if self.lcp is not None:
            self.lcp.destroy()
        for obj in (*self.kspes, *self._aij, *self.y):
            if obj is not None:
                obj.destroy()
        self.kspes, self._aij, self.y, self.lcp = [], [], [], None
