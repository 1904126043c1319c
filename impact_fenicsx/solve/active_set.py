"""The distributed contact step of the 3D model: a bound-constrained step solved by a primal-dual active set,
each linear solve a projected CG with GAMG (options prefix `step_`). The same step serves the axisymmetric model
with Coulomb friction (a normal impact: block size 2, the dofs r then z; one tangential direction, the radial,
so the Coulomb disk below is the interval |t_i| <= mu lambda_i; the axis nodes' u_r is a Dirichlet row, they
never slip), its PC the LU of S (AXISYMMETRIC_PC: the 2D operator is small, and only the z translation is a
rigid motion of it, no near-nullspace for GAMG; the 20 um ball at mu = 0.1, 7438 dofs: LU 7.3 s, Cholesky 8.8 s,
GAMG 9.7 s with 18.8 CG iterations a solve against 10.8), made whole on every rank in parallel (PCREDUNDANT:
the 40 um run on 2 ranks in 3.9 s against MUMPS's 7.0 s).

With an impulse scheme (integrators/schemes.py: `thesis` or `redistributed`) the step's unknown is the velocity
increment x = v^{k+1} - v^k, and the contact impulse h lambda acts on the vertical dofs of the candidate nodes:

    S x = b + h G^T lambda,     u^{k+1} = u^k + h v^k + h/2 x,
    0 <= lambda  _|_  g = phi0 + G u^{k+1} >= 0,

b the free step's right-hand side (eq. 4.3 without contact). g >= 0 is the bound x_i >= l_i = -2/h (phi0_i +
(u^k + h v^k)_i) on each candidate's vertical dof, so the step is the bound-constrained quadratic programme
min 1/2 x^T S x - b^T x over those bounds (S is symmetric positive definite). The primal-dual active set
method (Hintermueller, Ito and Kunisch 2002, SIAM J. Optim. 13) guesses the set A of the bounds that hold with
equality, solves S x = b with x_A = l_A, reads the multipliers mu = (S x - b)_A = h lambda_A, and updates
A = {mu > 0} u {x < l} until A repeats; it converges in a few iterations from the last step's set.

Coulomb friction (contact.friction = mu > 0) adds the tangential dofs of each contact node, with the slip over the
step s_i = u_t^{k+1} - u_t^k = h v_t^k + h/2 x_t (the plane is at rest) and the friction force t_i (N) on the ball:
|t_i| <= mu lambda_i, s_i = 0 where |t_i| < mu lambda_i (stick), t_i = -mu lambda_i s_i / |s_i| otherwise (slip):
the isotropic Coulomb disk, not a pyramid. The same active-set iteration classifies the contact nodes by
q_i = t_i - c_i s_i (Alart and Curnier 1991; the primal-dual active set of Hueeber, Stadler and Wohlmuth 2008,
SIAM J. Sci. Comput. 30), c_i = 2 S_ii / h^2 the node's stiffness against slip: stick where |q_i| <= mu lambda_i
(both tangential dofs fixed at zero slip, t_i their multiplier), slip otherwise (t_i = mu lambda_i q_i / |q_i|
applied as a load, lambda_i of the last iterate: a Tresca fixed point inside the active set), until the sets
repeat and the slip forces move by less than FRICTION_TOL of the largest mu lambda.

Each solve is CG on the projected operator P S P + (I - P) (P zeroes the rows and columns of A), preconditioned by
P B P + (I - P) with B the GAMG (or any PC) of S, built once: neither a Delassus matrix nor a factorisation is held,
and the only replicated arrays are the candidates' values (one Allreduce a solve). Collective.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from ..contact import ContactError
from ..errors import InstabilityError
from .ksp import check_ksp, reason_name
from .linear import StepResult

log = logging.getLogger(__name__)

DEFAULT_RTOL_3D = 1e-8  # the CG tolerance relative to the step's right-hand side, unless solver.rtol is given
AXISYMMETRIC_PC = "lu"  # the axisymmetric body's default PC of S (a 2D mesh: small; no rigid rotations for GAMG)
FRICTION_TOL = 1e-8  # the friction fixed point's change of the slip forces, relative to the largest mu lambda
UZAWA_STEP = 0.5  # the first rho of the Tresca projection t <- proj(t - rho c s) after a stick-slip cycle
STALLS_TO_PROJECTION = 5  # iterations on unchanged sets whose change falls by less than STALL_RATE, then
STALL_RATE = 0.9  # the projection (in the projection, 2 iterations whose change does not fall: a shorter step)
ANDERSON_DEPTH = 5  # the slip forces' fixed point is accelerated over this many past iterates (Anderson 1965)


def _anderson(history: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """The next iterate of the fixed point x = g(x) from the pairs (x_j, g_j) of the last iterations (Anderson
    1965; Walker and Ni 2011, SIAM J. Numer. Anal. 49, eq. 2.2 with beta = 1): with f_j = g_j - x_j,
    gamma = argmin |f_k - dF gamma| over the differences dF of successive f (dG of successive g), and
    x_{k+1} = g_k - dG gamma. With one pair it is the plain fixed-point step g_k."""
    g_k = history[-1][1]
    if len(history) < 2:
        return g_k
    f = np.array([g - x for x, g in history])
    g = np.array([g for _, g in history])
    dF, dG = np.diff(f, axis=0).T, np.diff(g, axis=0).T
    gamma = np.linalg.lstsq(dF, f[-1], rcond=None)[0]
    return g_k - dG @ gamma


def rigid_body_modes(V: fem.FunctionSpace) -> PETSc.NullSpace:
    """The six rigid-body modes of a 3D displacement space (three translations, three rotations about the
    origin), orthonormalised: GAMG's near-nullspace for elasticity (MatSetNearNullSpace). Collective."""
    n = V.dofmap.index_map.size_local
    bs = V.dofmap.index_map_bs
    if bs != 3:
        raise ValueError(f"rigid-body modes are built for 3D spaces (block size 3), not block size {bs}")
    x = V.tabulate_dof_coordinates()[:n]
    holder = fem.Function(V)
    modes = [holder.x.petsc_vec.copy() for _ in range(6)]
    for k in range(3):  # translations e_k
        a = np.zeros((n, 3))
        a[:, k] = 1.0
        modes[k].array[:] = a.ravel()
    # rotations about e_x, e_y, e_z: w x x
    for k, w in enumerate(np.eye(3)):
        modes[3 + k].array[:] = np.cross(w, x).ravel()
    # modified Gram-Schmidt in the PETSc inner product
    for i, m in enumerate(modes):
        for prev in modes[:i]:
            m.axpy(-m.dot(prev), prev)
        m.normalize()
    ns = PETSc.NullSpace().create(vectors=modes, comm=V.mesh.comm)
    for m in modes:
        m.destroy()
    return ns


class _Projected:
    """The operator P S P + (I - P) of a fixed set (python MATSHELL context); `keep` is 1 on free dofs."""

    def __init__(self, S: PETSc.Mat, keep: PETSc.Vec, fixed: PETSc.Vec):
        self.S, self.keep, self.fixed = S, keep, fixed
        self.t = keep.duplicate()
        self.t2 = keep.duplicate()

    def mult(self, mat, x, y):
        self.t.pointwiseMult(x, self.keep)
        self.S.mult(self.t, y)
        y.pointwiseMult(y, self.keep)
        self.t2.pointwiseMult(x, self.fixed)
        y.axpy(1.0, self.t2)

    def release(self):  # not `destroy`: petsc4py calls a context's destroy(obj) itself
        self.t.destroy()
        self.t2.destroy()


class _ProjectedPC:
    """The preconditioner P B P + (I - P), B a PC of S set up once (python PCSHELL context)."""

    def __init__(self, inner: PETSc.PC, keep: PETSc.Vec, fixed: PETSc.Vec):
        self.inner, self.keep, self.fixed = inner, keep, fixed
        self.t = keep.duplicate()
        self.t2 = keep.duplicate()

    def apply(self, pc, x, y):
        self.t.pointwiseMult(x, self.keep)
        self.inner.apply(self.t, y)
        y.pointwiseMult(y, self.keep)
        self.t2.pointwiseMult(x, self.fixed)
        y.axpy(1.0, self.t2)

    def release(self):  # not `destroy`: petsc4py calls a context's destroy(obj) itself
        self.t.destroy()
        self.t2.destroy()


class ActiveSetStep:
    """The step of one body against the rigid plane (3D, or axisymmetric with friction), by primal-dual active set
    + projected CG.

    Args:
        bodies: [the ball] (run/model.py Body with an impulse scheme); pair: the ContactPair (its candidate set's
        `local_dofs` are the owned vertical dofs of the candidates); contact: the scene's ContactConfig (tol,
        max_it); solver: its SolverConfig (ksp_type, pc_type, rtol, atol, max_it); use_defaults: which of
        ksp_type / pc_type / rtol the scene did not give (then CG, GAMG and DEFAULT_RTOL_3D); comm; scope: the run's OptionsScope;
        timers: the run's Timers.

    Attributes after each step: iterations (active-set iterations), solves, ksp_iterations.
    """

    name = "active_set"

    def __init__(self, bodies, pair, contact, solver, comm, scope, timers,
                 use_defaults=("ksp_type", "pc_type", "rtol")):
        if len(bodies) != 1:
            raise ValueError("the 3D active-set step takes one body against the rigid plane")
        self.body = bodies[0]
        self.bodies = bodies
        self.pair = pair
        self.comm = comm
        self.timers = timers
        self.tol = contact.tol
        self.max_it = contact.max_it
        self.friction = getattr(contact, "friction", 0.0)
        scheme = self.body.scheme
        if not getattr(scheme, "impulse", False) or not hasattr(scheme, "dv"):
            raise ValueError(f"the 3D step needs an impulse scheme ('thesis' or 'redistributed'), not {scheme.name!r}")
        self.scheme = scheme
        self.h = scheme.h
        self._objects = []
        try:
            self._setup(solver, scope, use_defaults)
        except BaseException:
            self.destroy()
            raise

    def _setup(self, cfg, scope, use_defaults) -> None:
        S = self.scheme.S
        self.S_aij = S.convert("aij", PETSc.Mat())
        self._objects.append(self.S_aij)
        self.S_aij.setBlockSize(self.body.V.dofmap.index_map_bs)
        self.S_aij.setOption(PETSc.Mat.Option.SYMMETRIC, True)
        self.S_aij.setOption(PETSc.Mat.Option.SPD, True)
        self.bs = self.body.V.dofmap.index_map_bs  # 3 (x, y, z) in 3D, 2 (r, z) on the meridian plane
        self.nt = self.bs - 1  # the tangential components: x, y in 3D, r on the meridian plane
        if self.bs == 3:
            self.nullspace = rigid_body_modes(self.body.V)
            self._objects.append(self.nullspace)
            self.S_aij.setNearNullSpace(self.nullspace)
        opts = PETSc.Options()
        # the axisymmetric body is small (a 2D mesh): a direct factorisation of S (AXISYMMETRIC_PC below)
        default_pc = "gamg" if self.bs == 3 else AXISYMMETRIC_PC
        pc_type = default_pc if "pc_type" in use_defaults else cfg.pc_type
        pc_type = opts.getString("step_pc_type", pc_type)
        ksp_type = "cg" if ("ksp_type" in use_defaults or cfg.ksp_type == "preonly") else cfg.ksp_type
        if pc_type == "gamg":  # smoothed aggregation with Chebyshev/Jacobi smoothing (the elasticity default)
            scope.set_default("step_pc_gamg_type", "agg")
            scope.set_default("step_mg_levels_ksp_type", "chebyshev")
            scope.set_default("step_mg_levels_pc_type", "jacobi")
            scope.set_default("step_pc_gamg_coarse_eq_limit", 1000)
            # plain aggregation: measured 0.82 of the smoothed aggregation's run time on the 40 um quarter ball
            # (more CG iterations, 44 against 35, each cheaper: sparser coarse operators)
            scope.set_default("step_pc_gamg_agg_nsmooths", 0)
            # two Chebyshev sweeps a level (PETSc's default). One (-step_mg_levels_ksp_max_it 1: 47 CG iterations a
            # solve against 36, each cheaper) took 0.67-0.70 of the time loop of 10 us of the 40 um quarter ball (1
            # rank, side by side; SOR 1.4-1.5, smoothed aggregation 1.2, threshold 0.02 1.3) and the whole 40 um run
            # 54.6 s on 2 ranks, but a resumed frictional run on 2 ranks then left the uninterrupted one by 4.4e-7 of
            # the tangential force (1e-7 is the bound; 4e-9 with two sweeps); with rtol 1e-9 as well it held, at 92.7 s
            # on the (noisy) machine: not the default
        self.inner = PETSc.PC().create(self.comm)
        self._objects.append(self.inner)
        self.inner.setOptionsPrefix("step_")
        self.inner.setOperators(self.S_aij)
        if self.bs == 2 and pc_type in ("lu", "cholesky") and self.comm.size > 1:
            # the small 2D operator factorised whole on every rank (PCREDUNDANT, as solve/ksp.py's linear step):
            # each of the many PC applications is then a local solve, not a distributed MUMPS one
            self.inner.setType("redundant")
            scope.set_default("step_redundant_pc_type", pc_type)
            scope.set_default("step_redundant_pc_factor_mat_ordering_type", "nd")
        else:
            self.inner.setType(pc_type)
        if pc_type in ("lu", "cholesky") and self.comm.size > 1 and self.bs == 3:
            self.inner.setFactorSolverType("mumps")
        self.inner.setFromOptions()
        t0 = time.perf_counter()
        self.inner.setUp()
        self.pc_setup_time = time.perf_counter() - t0
        self.pc_type = self.inner.getType()

        self.keep = S.createVecRight()
        self.fixed = S.createVecRight()
        self._objects += [self.keep, self.fixed]
        self.keep.set(1.0)
        self.fixed.set(0.0)
        self._op_ctx = _Projected(self.S_aij, self.keep, self.fixed)
        self._pc_ctx = _ProjectedPC(self.inner, self.keep, self.fixed)
        n_local = S.getLocalSize()[0]
        self.op = PETSc.Mat().createPython(((n_local, PETSc.DECIDE), (n_local, PETSc.DECIDE)), self._op_ctx,
                                           comm=self.comm)
        self.op.setUp()
        self._objects.append(self.op)
        self.ksp = PETSc.KSP().create(self.comm)
        self._objects.append(self.ksp)
        self.ksp.setOptionsPrefix("step_")
        self.ksp.setOperators(self.op)
        self.ksp.setType(ksp_type)
        # 3D default 1e-8 (relative to the step's right-hand side): the peak force of the 40 um quarter ball is the
        # same to 9 digits as with 1e-10, at 0.8 of the iterations
        self.rtol = DEFAULT_RTOL_3D if "rtol" in use_defaults else cfg.rtol
        self.atol, self.ksp_max_it = cfg.atol, cfg.max_it
        self.ksp.setTolerances(rtol=cfg.rtol, atol=cfg.atol, max_it=cfg.max_it)
        self.ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
        self.ksp.setFromOptions()
        pc = self.ksp.getPC()
        pc.setType(PETSc.PC.Type.PYTHON)
        pc.setPythonContext(self._pc_ctx)
        self.ksp.setUp()
        self.ksp_type = self.ksp.getType()

        cand = self.pair.cand
        self.rows = cand.local_dofs  # owned vertical dofs of the candidates (this rank's)
        n = cand.n
        self.lam_new = np.zeros(n)
        self.g_new = np.zeros(n)
        self._lb = np.zeros(n)
        self._x = np.zeros(n)
        self._mu = np.zeros(n)
        self._gap = np.zeros(n)
        self._last_iterations = 0
        self.w = S.createVecRight()
        self.t_b = S.createVecRight()
        self.dv_previous = S.createVecRight()
        self._objects += [self.w, self.t_b, self.dv_previous]
        self._have_previous = False
        self.extrapolate = PETSc.Options().getBool("step_extrapolate", True)
        self.rhs = S.createVecRight()
        self.x = S.createVecRight()
        self.z = S.createVecRight()
        self.r = S.createVecRight()
        self.y = S.createVecRight()
        self._objects += [self.rhs, self.x, self.z, self.r, self.y]
        self.active = np.zeros(n, dtype=bool)
        self.stick = np.zeros(n, dtype=bool)
        self.t_force = np.zeros((n, self.nt))  # N, friction forces on the ball at the candidates (x, y; or r)
        self._buf3 = np.zeros((n, self.bs))
        self._out3 = np.zeros((n, self.bs))
        if self.friction > 0.0:
            # c_i = 2 S_ii / h^2 (N/m) of the node's tangential dofs that are free (a symmetry plane's dof is a
            # Dirichlet row of S with 1 on the diagonal: left out; both fixed, on the axis: no slip at all)
            diag = S.createVecRight()
            self.S_aij.getDiagonal(diag)
            for bc in self.body.bcs:
                owned = bc.dof_indices()[0]
                diag.array[owned[owned < diag.getLocalSize()]] = 0.0
            d = self._gather3(diag.array_r)[:, :self.nt]
            self.c_slip = 2.0 * d.max(axis=1) / self.h**2
            diag.destroy()
            self.bf = S.createVecRight()
            self._objects.append(self.bf)
        self.iterations = self.solves = 0
        self.ksp_iterations = 0
        self.uzawa_steps = 0  # steps whose friction needed the projection after a stick-slip cycle
        self.pair_weights = None  # the candidates' lumped contact areas (m^2), for the stick fraction
        self.setups = 1

    # -- one projected solve -------------------------------------------------------------------------------
    def _set_fixed(self, fixed_mask: np.ndarray, stick: np.ndarray | None = None) -> None:
        """Make the vertical dofs of the candidates in `fixed_mask` (candidate order, all ranks), and the tangential
        dofs of those in `stick`, the constrained dofs of P."""
        self.keep.set(1.0)
        self.fixed.set(0.0)
        slots = self.pair.cand.slots
        rows = self.rows[fixed_mask[slots]]
        if stick is not None:
            st = self.rows[stick[slots]]
            rows = np.concatenate([rows, *(st - self.nt + c for c in range(self.nt))])
        self.keep.array[rows] = 0.0
        self.fixed.array[rows] = 1.0

    def _gather3(self, local: np.ndarray) -> np.ndarray:
        """(n, bs): the x, y, z values (3D) or the r, z values (axisymmetric) of a dof vector's owned array at the
        candidates, on every rank (a view of one buffer that the next call overwrites: copy what is kept).
        Collective."""
        buf = self._buf3
        buf[:] = 0.0
        slots = self.pair.cand.slots
        for c in range(self.bs):
            buf[slots, c] = local[self.rows - self.nt + c]
        self.comm.Allreduce(buf, self._out3, op=MPI.SUM)
        return self._out3

    def _solve(self, b: PETSc.Vec, x: PETSc.Vec, what: str) -> int:
        """x <- the solution of S x = b with x fixed at its current values on the constrained dofs. Collective."""
        # z = x_new - x solves (P S P + I - P) z = P (b - S x): zero on the constrained dofs
        self.S_aij.mult(x, self.r)
        self.r.aypx(-1.0, b)
        self.r.pointwiseMult(self.r, self.keep)
        # the tolerance is relative to the step's right-hand side P b, not to the initial residual: a good
        # initial guess (the extrapolated increment) then saves iterations
        self.t_b.pointwiseMult(b, self.keep)
        self.ksp.setTolerances(rtol=0.0, atol=max(self.atol, self.rtol * self.t_b.norm()), max_it=self.ksp_max_it)
        self.z.set(0.0)
        self.ksp.solve(self.r, self.z)
        if self.ksp.getConvergedReason() <= 0:
            check_ksp(self.ksp, what)
        x.axpy(1.0, self.z)
        its = self.ksp.getIterationNumber()
        self.solves += 1
        self.ksp_iterations += its
        return its

    # -- the step ------------------------------------------------------------------------------------------
    def advance(self, k: int, t: float, lam: np.ndarray, g: np.ndarray) -> StepResult:
        """Step k (to time t) from the forces lam and gaps g of step k-1. Collective.

        While nothing touched in the last step, the free step (one unconstrained solve) says whether anything
        can touch now; otherwise the active set starts from the last step's set without a free solve."""
        sc, cand, h = self.scheme, self.pair.cand, self.h
        where = f"step {k} (t = {t:.4e} s)"
        its0 = self.ksp_iterations
        b = sc.free_rhs()
        self.w.waxpy(h, sc.v, sc.u)  # u^k + h v^k
        base = cand.gather(self.w.array_r, out=self._x) + self.pair.phi0
        lb = self._lb
        np.multiply(base, -2.0 / h, out=lb)  # g >= 0  <=>  x >= lb on the candidates' vertical dofs
        gap_tol = self.tol * max(float(np.abs(base).max()), 1e-300)  # m, relative to the largest gap
        # the initial guess: the increment extrapolated linearly from the last two steps (2 dv^k - dv^{k-1})
        sc.dv.copy(self.x)
        if self.extrapolate and self._have_previous:
            self.x.scale(2.0)
            self.x.axpy(-1.0, self.dv_previous)
        sc.dv.copy(self.dv_previous)
        self._have_previous = True
        result = StepResult(self.lam_new, self.g_new)
        active = self.active
        if not active.any():
            self._set_fixed(active)
            self._solve(b, self.x, where)
            gap = 0.5 * h * (cand.gather(self.x.array_r, out=self._x) - lb)
            if not np.isfinite(gap).all():
                raise InstabilityError(f"{sc.name} scheme: NaN/Inf in the displacement at {where}; try a smaller "
                                       "time.dt")
            active = gap < -gap_tol
            if not active.any():  # free flight: nothing touches
                self.lam_new[:] = 0.0
                self.g_new[:] = gap
                self.stick[:] = False
                self.t_force[:] = 0.0
                sc.accept_increment(self.x)
                self._finish(result, its0, lam, g)
                return result
        t_l = time.perf_counter()
        if self.friction > 0.0:
            active = self._active_set_friction(b, lb, active, gap_tol, where, result)
        else:
            active = self._active_set(b, lb, active, gap_tol, where)
        result.lcp_iterations = self._last_iterations
        result.lcp_solved = True
        mu, gap = self._mu, self._gap
        self.lam_new[:] = np.where(active, np.maximum(mu, 0.0) / h, 0.0)
        # the next step starts from the nodes that carry a force, as a resumed run does (restore_contact_state):
        # a node held in contact by the projection with its force clipped to zero is not carried over (it was,
        # and Chung and Ooi's spin-only ball at w0 = 0.5 rad/s then cycled 41 <-> 42 nodes for 500 iterations at
        # step 133, where the run resumed at step 132 settled in 13)
        self.active = self.lam_new > 0.0
        self.g_new[:] = gap
        result.lcp_residual = float(max(np.abs(gap[active]).max(initial=0.0), max(0.0, -gap.min())))
        sc.accept_increment(self.x)
        self.timers.add("lcp", time.perf_counter() - t_l)
        self._finish(result, its0, lam, g)
        return result

    def _finish(self, result: StepResult, its0: int, lam: np.ndarray, g: np.ndarray) -> None:
        result.ksp_iterations = self.ksp_iterations - its0
        result.ksp_residual = self.ksp.getResidualNorm()
        dq = self.g_new - g  # G du (the lumped operator)
        result.contact_work = self.scheme.contact_work(lam, self.lam_new, dq)

    def _active_set(self, b, lb, active, gap_tol, where) -> np.ndarray:
        """The primal-dual active set iterations from `active`: x (self.x) and the multipliers mu = h lambda
        (self._mu) and gaps (self._gap) of the settled set, which is returned. Collective."""
        sc, cand, h = self.scheme, self.pair.cand, self.h
        seen = set()
        for it in range(1, self.max_it + 1):
            self._set_fixed(active)
            mine = active[cand.slots]
            self.x.array[self.rows[mine]] = lb[cand.slots[mine]]
            self._solve(b, self.x, where)
            self.S_aij.mult(self.x, self.y)
            self.y.axpy(-1.0, b)  # mu = S x - b: h lambda on the constrained dofs, ~0 elsewhere
            mu = cand.gather(self.y.array_r, out=self._mu)
            gap = 0.5 * h * (cand.gather(self.x.array_r, out=self._x) - lb)  # m
            self._gap[:] = gap
            new = np.where(active, mu > 0.0, gap < -gap_tol)
            if np.array_equal(new, active):
                self._last_iterations = it
                self.iterations += it
                return active
            key = new.tobytes()
            if key in seen:  # a cycle of active sets (ping-pong)
                raise ContactError(f"{sc.name} scheme, {where}: the primal-dual active set cycles after {it} "
                                   f"iterations ({int(new.sum())} active of {cand.n} candidates); try a smaller "
                                   "time.dt")
            seen.add(key)
            active = new
        raise ContactError(f"{sc.name} scheme, {where}: the primal-dual active set did not settle in "
                           f"contact.max_it = {self.max_it} iterations")

    def _active_set_friction(self, b, lb, active, gap_tol, where, result) -> np.ndarray:
        """The active set with Coulomb friction (module docstring): x (self.x), mu = h lambda (self._mu), the gaps
        (self._gap) and the friction forces (self.t_force) of the settled sets; returns the normal set and fills
        the result's friction work, tangential force and stick fraction. Collective."""
        sc, cand, h, mu_f = self.scheme, self.pair.cand, self.h, self.friction
        slots, rows = cand.slots, self.rows
        nt = self.nt
        v_t = self._gather3(sc.v.array_r)[:, :nt].copy()  # m/s, the candidates' tangential velocity at t^k
        # the first guess: last step's stick nodes stick, the others slip along their velocity with the
        # last step's force
        speed = np.linalg.norm(v_t, axis=1)
        stick = active & (self.stick | (speed == 0.0))
        lam_prev = self.lam_new.copy()
        t_prev = self.t_force.copy()
        direction = np.where(speed[:, None] > 0.0, v_t / np.where(speed > 0.0, speed, 1.0)[:, None], 0.0)
        slip_force = np.where((active & ~stick)[:, None],
                              np.where(np.linalg.norm(t_prev, axis=1)[:, None] > 0.0, t_prev,
                                       -mu_f * lam_prev[:, None] * direction), 0.0)
        history: list[tuple[np.ndarray, np.ndarray]] = []  # (x, g(x)) of the fixed point while the sets hold
        seen: set[bytes] = set()  # the (normal, stick) sets tried: one seen again is a cycle
        uzawa = False  # after a cycle: every contact node loaded, t <- proj(t - rho c s) (module docstring)
        rho, previous, stalls = UZAWA_STEP, np.inf, 0  # the projection's step, its last change, non-decreases
        seen_normal: set[bytes] = set()  # the normal sets met in the projection
        locked = None  # the nodes held in contact once the normal set cycled in the projection
        for it in range(1, self.max_it + 1):
            self._set_fixed(active, stick)
            mine = active[slots]
            self.x.array[rows[mine]] = lb[slots[mine]]
            st = stick[slots]
            for c in range(nt):  # stick: zero slip, x_t = -2 v_t^k
                self.x.array[rows[st] - nt + c] = -2.0 * v_t[slots[st], c]
            b.copy(self.bf)
            sl = (active & ~stick)[slots]
            for c in range(nt):  # slip: the friction impulse h t as a load
                self.bf.array[rows[sl] - nt + c] += h * slip_force[slots[sl], c]
            self._solve(self.bf, self.x, where)
            self.S_aij.mult(self.x, self.y)
            self.y.axpy(-1.0, self.bf)  # h lambda (vertical) and h t (tangential, stick) on the fixed dofs
            reaction = self._gather3(self.y.array_r).copy()
            mu = self._mu
            mu[:] = reaction[:, nt]
            xc = self._gather3(self.x.array_r)
            gap = 0.5 * h * (xc[:, nt] - lb)
            self._gap[:] = gap
            lam_it = np.where(active, np.maximum(mu, 0.0) / h, 0.0)
            t_it = np.where(stick[:, None], reaction[:, :nt] / h, slip_force)
            slip = h * v_t + 0.5 * h * xc[:, :nt]  # m, over the step
            new_active = np.where(active, mu > 0.0, gap < -gap_tol)
            if uzawa:
                # an edge node that enters and leaves in turn (its slip force, lagged by one iteration, lifts it):
                # once the normal set repeats in the projection, such nodes stay in contact, where the slip force
                # mu lambda and the lambda it leaves have a common fixed point (lambda_0 / (1 + mu beta) for a
                # node whose lambda falls by beta per newton of its own slip force); the force is clipped at zero
                # should it end tensile
                if locked is not None:
                    new_active |= locked
                elif not np.array_equal(new_active, active) and new_active.tobytes() in seen_normal:
                    locked = new_active | active
                    new_active = locked.copy()
                seen_normal.add(new_active.tobytes())
            q = t_it - self.c_slip[:, None] * slip
            qn = np.linalg.norm(q, axis=1)
            bound = mu_f * lam_it
            if uzawa:  # the Tresca projection of the damped Alart-Curnier point, no node held
                q = t_it - rho * self.c_slip[:, None] * slip
                qn = np.linalg.norm(q, axis=1)
                new_stick = np.zeros_like(active)
                new_slip_force = np.where(new_active[:, None], q * np.minimum(
                    1.0, bound / np.where(qn > 0.0, qn, 1.0))[:, None], 0.0)
            else:
                new_stick = new_active & (qn <= bound)
                new_slip_force = np.where((new_active & ~new_stick)[:, None],
                                          bound[:, None] * q / np.where(qn > 0.0, qn, 1.0)[:, None], 0.0)
            change = float(np.abs(new_slip_force - slip_force).max(initial=0.0))
            log.debug("friction it %d%s: %d -> %d active, %d -> %d stick, change %.3e of %.3e", it,
                      " (projection)" if uzawa else "", active.sum(), new_active.sum(), stick.sum(),
                      new_stick.sum(), change, float(bound.max(initial=0.0)))
            same_sets = np.array_equal(new_active, active) and np.array_equal(new_stick, stick)
            settled = (same_sets and change <= FRICTION_TOL * max(float(bound.max(initial=0.0)), 1e-300))
            if settled:
                self._last_iterations = it
                self.iterations += it
                self.t_force[:] = np.where(active[:, None], t_it, 0.0)
                if uzawa:  # a node strictly inside its disk does not slip (to the tolerance)
                    stick = active & (np.linalg.norm(self.t_force, axis=1) < (1.0 - 1e-6) * bound)
                    self.uzawa_steps += 1
                self.stick[:] = stick
                result.friction_work = float(np.sum(self.t_force * slip))
                # the sum of the friction forces (x, y, 0); on the meridian plane each candidate is a ring whose
                # radial forces cancel: zero by symmetry
                result.tangential_force = (np.append(self.t_force.sum(axis=0), 0.0) if nt == 2 else np.zeros(3))
                w = self.pair_weights if self.pair_weights is not None else np.ones(cand.n)
                area = float(w[active].sum())
                result.stick_fraction = float(w[stick].sum()) / area if area > 0.0 else 0.0
                return active
            rate = 1.0 if uzawa else STALL_RATE  # the projection: an oscillation; the fixed point: a crawl
            stalls = stalls + 1 if (same_sets and change >= rate * previous) else 0
            previous = change if same_sets else np.inf
            if uzawa and stalls >= 2:  # a step too long for the nodes' coupling oscillates (I - rho c C has an
                # eigenvalue below -1): where the change stops falling, a quarter of the step, the history restarted
                rho, stalls, previous = rho / 4.0, 0, np.inf
                history.clear()
            stalled = not uzawa and stalls >= STALLS_TO_PROJECTION  # the fixed point stagnates on fixed sets
            if same_sets:
                history.append((slip_force.ravel().copy(), new_slip_force.ravel().copy()))
                del history[:-ANDERSON_DEPTH - 1]
                new_slip_force = _anderson(history).reshape(slip_force.shape)
            else:
                history.clear()
            key = new_active.tobytes() + new_stick.tobytes()
            if stalled or (not uzawa and not same_sets and key in seen):  # ping-pong at the stick-slip edge, or stagnation
                uzawa = True
                stalls, previous = 0, np.inf
                history.clear()
                t_all = np.where(stick[:, None], t_it, new_slip_force)  # held nodes: their reaction, into the disk
                tn = np.linalg.norm(t_all, axis=1)
                new_slip_force = np.where(new_active[:, None], t_all * np.minimum(
                    1.0, bound / np.where(tn > 0.0, tn, 1.0))[:, None], 0.0)
                new_stick = np.zeros_like(active)
            seen.add(key)
            active, stick, slip_force = new_active, new_stick, new_slip_force
        raise ContactError(f"{sc.name} scheme, {where}: Coulomb friction (contact.friction = {mu_f:g}) did not "
                           f"settle in contact.max_it = {self.max_it} active-set iterations (last change of the slip "
                           f"forces {change:.3e} N, {int(active.sum())} in contact, {int(stick.sum())} sticking); "
                           "try a smaller time.dt")

    def restore_contact_state(self, lam: np.ndarray, stick: list, forces: list) -> None:
        """Start the active set where a checkpointed (or a new) run left it: contact where lam > 0, and the
        friction state per candidate (empty lists: none)."""
        self.active[:] = lam > 0.0
        self.lam_new[:] = lam
        self.stick[:] = np.asarray(stick, dtype=bool) if len(stick) else False
        self.t_force[:] = np.asarray(forces, dtype=float).reshape(-1, self.nt) if len(forces) else 0.0

    # -- views ---------------------------------------------------------------------------------------------
    def describe(self) -> str:
        return f"{self.ksp_type} + {self.pc_type} (projected on the active set)"

    @property
    def lcp(self):
        return None

    def destroy(self) -> None:
        """Free the PETSc objects, the solver before what it uses (also after a failed set-up). Collective."""
        for obj in reversed(self._objects):
            if obj is not None:
                obj.destroy()
        self._objects = []
        for name in ("_op_ctx", "_pc_ctx"):
            ctx = getattr(self, name, None)
            if ctx is not None:
                ctx.release()
                setattr(self, name, None)


__all__ = ["ActiveSetStep", "reason_name", "rigid_body_modes"]
