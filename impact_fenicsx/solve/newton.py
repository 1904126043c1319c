"""The nonlinear step: Newton with the contact conditions inside it, for bodies whose internal force is not K u.

For the impulse schemes (thesis, redistributed; integrators/schemes.py) the step is the residual, in u^{k+1} = x,

    R(x) = M (x - u^k - h v^k) + h/2 D (x - u^k) + h^2/4 (f_int(x) + f_int^k - 2 f) = c C^T lambda,   c = h^2/2,

with the Signorini condition at t^{k+1}: g = phi0 + C x >= 0, lambda >= 0, lambda . g = 0 (thesis eqs. 2.21-2.24).
Against the rigid plane the gap of candidate i is phi0_i + x_i at its vertical dof, so the contact condition is
the bound x_i >= l_i = -phi0_i with the multiplier c lambda_i = R_i: a complementarity problem

    min(x_i - l_i, R_i(x) / d_i) = 0 at the candidates,   R_j(x) = 0 at every other dof,

solved by a semismooth Newton (primal-dual active set) method (Hintermueller, Ito and Kunisch 2002): each
iteration takes the active set A = {i : R_i - d_i (x_i - l_i) > 0} (d_i = J_ii puts both terms in force
units), fixes x_i = l_i on A and solves J dx = -R on the others with the Jacobian J = M + h/2 D + h^2/4 K_t of
the consistent tangent (physics/plasticity.py), by LU on the meridian plane and by CG + GAMG with the six
rigid-body modes as near-nullspace on a 3D ball (J is symmetric positive definite with A eliminated: the
consistent tangent of the radial return is symmetric; options prefix `newton_`: -newton_ksp_type,
-newton_pc_type...). It stops when the active set is the one of the last iteration, the residual off it is
below newton.tol of the Hertz peak force, the multipliers are nonnegative and no free candidate is below its
bound; the elastic problem (a linear one with an active set) then takes as many iterations as the contact set
changes, plus one. PETSc's own VI solvers were measured first: their active-set test has an absolute 1e-8
bound tolerance that reads a gap of 4 nm as contact at our micrometre displacements (the 2-node contact of
the coarse drop at 0.1 m/s came out with 3.8 N unbalanced and an energy rise of 2e-4).

With a deformable floor the gap is phi0_i + x_ball,i - (N x_floor)_i (contact/surfaces.py): a linear
constraint, made a bound by a change of unknowns, z = the dofs of both bodies with each candidate's vertical
dof replaced by its gap, x = T z + c (T the identity but for the candidates' rows, x_ball,i = z_i - phi0_i +
N_i x_floor). The step is then the same bound-constrained problem in z, with residual T^T R(x) and Jacobian
T^T J T (both bodies in one system, either of them nonlinear), and lambda_i = (T^T R)_i / c again.

A step that does not converge stops the run with the reason, the step, the residual and a cure. Collective.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from mpi4py import MPI
from petsc4py import PETSc

from ..errors import SolverError
from .ksp import REDUNDANT_DIRECT_MAX_DOFS, check_ksp
from .linear import StepResult

log = logging.getLogger(__name__)

THREE_D_RTOL = 1e-9  # the CG tolerance of a 3D Newton direction, relative to its right-hand side


class BodyNewton:
    """One body's part of the Newton step: its residual, Jacobian and potential at a trial displacement.

    Args:
        body: a run.model.Body with an impulse scheme; body.plastic a J2Field, or None for a linear material
        (whose Jacobian is the scheme's constant S); timers: the run's Timers.
    """

    def __init__(self, body, timers):
        self.body = body
        self.timers = timers
        s = self.scheme = body.scheme
        if not s.impulse:
            raise SolverError(f"contact.scheme = {s.name!r} has no nonlinear step: use 'redistributed' or "
                              "'thesis' with a nonlinear material")
        self.field = body.plastic
        msh = body.V.mesh
        c_mass, c_visc, c_tan = s.jacobian_coefficients
        self.c_tan = c_tan
        self._c_tan = fem.Constant(msh, PETSc.ScalarType(c_tan))
        self._c_mass = fem.Constant(msh, PETSc.ScalarType(c_mass))
        self._c_visc = fem.Constant(msh, PETSc.ScalarType(c_visc))
        mat = body.material
        viscosity = (mat.viscosity_lambda, mat.viscosity_mu) if mat.viscous else None
        self.S_aij = s.S.convert("aij", PETSc.Mat())  # the elastic Jacobian: what J is wherever no point yields
        self.J = None
        if self.field is not None:
            self.jac_form = self.field.jacobian_form(self._c_tan, mat.density if s.m is None else None,
                                                     self._c_mass, viscosity, self._c_visc)
            im = body.V.dofmap.index_map
            bs = body.V.dofmap.index_map_bs
            self._bc_mask = np.zeros((im.size_local + im.num_ghosts) * bs, dtype=bool)
            for bc in body.bcs:
                self._bc_mask[bc.dof_indices()[0]] = True
        self.J_base = None  # the Jacobian at the elastic tangent (built at the first `jacobian`)
        self._f_int = s.u.duplicate() if self.field is None else None  # the field owns its f_int
        self.f_int_old = s.u.duplicate()  # f_int^k
        self.f_int_old.set(0.0)
        self.x = s.u.duplicate()  # the trial displacement
        self._work = s.u.duplicate()
        self._work2 = s.u.duplicate()

    def predictor(self) -> PETSc.Vec:
        """x = u^k + h v^k (the trial displacement vector, owned here)."""
        s = self.scheme
        self.x.waxpy(s.h, s.v, s.u)
        return self.x

    def evaluate(self) -> None:
        """The return map and the internal force at self.x."""
        if self.field is not None:
            t0 = time.perf_counter()
            self.field.update(self.x)
            t1 = time.perf_counter()
            self._f_int = self.field.internal_force()
            self.timers.add("newton_constitutive", t1 - t0)
            self.timers.add("newton_assembly", time.perf_counter() - t1)
        else:
            self.body.K.mult(self.x, self._f_int)

    def yielding(self) -> bool:
        """Whether a point of this rank yields at the last evaluation (local)."""
        return self.field is not None and bool(self.field.trial.plastic.any())

    def residual(self, F: PETSc.Vec) -> None:
        """F = R(x) (after evaluate); F = x at the Dirichlet dofs (unit rows of J)."""
        s, x = self.scheme, self.x
        s.inertia_residual(x, F)
        F.axpy(self.c_tan, self._f_int)
        F.axpy(self.c_tan, self.f_int_old)
        if s.f is not None:
            F.axpy(-2.0 * self.c_tan, s.f)
        fem_petsc.set_bc(F, self.body.bcs, x0=x, alpha=-1.0)

    def jacobian(self) -> PETSc.Mat:
        """M + h/2 D + h^2/4 K_t at the last evaluated point (the tangent of a plastic body; S otherwise): the
        elastic Jacobian (assembled once) plus h^2/4 (K_t - K) over the cells with a yielding point
        (J2Field.tangent_correction), the Dirichlet rows and columns left out; equal to the full assembly
        `_assemble_full()` to round-off (tests/solve/test_newton.py). Collective."""
        if self.field is None:
            return self.S_aij
        t0 = time.perf_counter()
        if self.J_base is None:
            self.J_base = self._assemble_full(elastic=True)
            self.J = self.J_base.duplicate(copy=True)
            self.J.setOption(PETSc.Mat.Option.KEEP_NONZERO_PATTERN, True)
        J = self.J
        self.J_base.copy(J, PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        dofs, mats = self.field.tangent_correction(self.c_tan)
        if dofs.shape[0]:
            dofs = np.where(self._bc_mask[dofs], -1, dofs).astype(PETSc.IntType)  # rows/columns left out
            J.setValuesLocalRCV(dofs, dofs, mats.reshape(dofs.shape[0], -1), addv=PETSc.InsertMode.ADD_VALUES)
        J.assemble()
        self.timers.add("newton_assembly", time.perf_counter() - t0)
        return J

    def _assemble_full(self, elastic: bool = False) -> PETSc.Mat:
        """The Jacobian assembled over the whole mesh from the tangent form: at the elastic tangent (the
        constant matrix `jacobian` adds the yielding cells' corrections to), or at the last update's
        consistent tangent (the reference `jacobian` equals to round-off). A new matrix. Collective."""
        if elastic:
            self.field.set_elastic_tangent()
        else:
            self.field.set_tangent()
        J = fem_petsc.create_matrix(self.jac_form)
        J.setOption(PETSc.Mat.Option.KEEP_NONZERO_PATTERN, True)
        fem_petsc.assemble_matrix(J, self.jac_form, bcs=self.body.bcs, diagonal=1.0)
        J.assemble()
        s = self.scheme
        if s.m is not None:  # the lumped mass
            J.setDiagonal(s.m, addv=PETSc.InsertMode.ADD_VALUES)
        if self.body.dashpots is not None:
            J.axpy(s.h / 2.0, self.body.dashpots, PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
        return J

    def merit_terms(self) -> np.ndarray:
        """This rank's terms of the step's potential Pi(x), whose gradient is R(x) (after evaluate):
        1/2 (x - u - h v)^T M (x - u - h v) + h/4 (x - u)^T D (x - u) + h^2/4 (W(x) + (f_int^k - 2 f) . x), with W
        the material's incremental potential (1/2 x^T K x for the elastic material). Convex for
        rate-independent and Perzyna J2: the Newton direction is a descent direction of it. Local (sum the
        terms over the ranks; their magnitudes are the scale of Pi's round-off)."""
        s, x = self.scheme, self.x
        t = self._work
        t.waxpy(-1.0, s.u, x)  # x - u
        terms = np.zeros(4)
        if s.D is not None:
            s.D.mult(t, self._work2)
            terms[0] = s.h / 4.0 * np.dot(t.array_r, self._work2.array_r)
        t.axpy(-s.h, s.v)
        s.mass_mult(t, self._work2)
        terms[1] = 0.5 * np.dot(t.array_r, self._work2.array_r)
        xa = x.array_r
        w = self.field.incremental_potential() if self.field is not None else 0.5 * np.dot(xa, self._f_int.array_r)
        self.f_int_old.copy(self._work2)
        if s.f is not None:
            self._work2.axpy(-2.0, s.f)
        terms[2] = self.c_tan * w
        terms[3] = self.c_tan * np.dot(self._work2.array_r, xa)
        return terms

    def commit(self) -> float:
        """Take x as u^{k+1}: the plastic state, f_int^k, v^{k+1}. Returns this rank's plastic work (J)."""
        work = self.field.commit() if self.field is not None else 0.0
        self._f_int.copy(self.f_int_old)
        self.scheme.accept(self.x)
        return work

    def restore_internal_force(self) -> None:
        """f_int^k of a resumed run, from the restored stress (or K u). Collective."""
        if self.field is not None:
            self.field.sigma_q.x.array.reshape(-1, self.field.m)[self.field._rows4] = self.field.stress
            self.field.internal_force().copy(self.f_int_old)
        else:
            self.body.K.mult(self.scheme.u, self.f_int_old)

    def destroy(self) -> None:
        for obj in (self.J, self.J_base, self.S_aij, self.f_int_old, self.x, self._work, self._work2):
            if obj is not None:
                obj.destroy()
        if self.field is None:
            self._f_int.destroy()


class NewtonStep:
    """The nonlinear step of the ball against the rigid plane, or of the ball and a deformable floor.

    Args:
        bodies: [ball] or [ball, floor], each with body.plastic a physics.plasticity.J2Field or None (a linear
        material, through the same Newton); pair: the ContactPair; scene; comm; scope: the run's OptionsScope;
        timers: the run's Timers.
    """

    name = "newton"
    #: A lagged (chord) tangent is kept while each iteration reduces the residual by at least this factor.
    #: Measured on scenes/plastic.toml (1 rank, time loop): 0.5 -> 12.3 s and 6.8 iterations a step, 0.25 ->
    #: 12.1 s, 0.1 -> 11.5 s and 5.0, 0 (a fresh tangent every iteration) -> 11.5 s and 4.2: the assembly and
    #: the line search, not the factorisations, set the cost of a step.
    CHORD_CONTRACTION = 0.1

    def __init__(self, bodies, pair, scene, comm, scope, timers):
        self.pair = pair
        self.comm = comm
        self.timers = timers
        self.two = pair.surface.deformable
        if self.two != (len(bodies) == 2):  # checked before any PETSc object is made (nothing to destroy)
            raise ValueError("the Newton step needs the floor body exactly when the floor is deformable")
        self.parts = [BodyNewton(b, timers) for b in bodies]
        ball = self.parts[0]
        self.three_d = ball.body.V.mesh.topology.dim == 3
        self.nullspace = None
        self.scheme = ball.scheme
        self.c = ball.scheme.c
        cand = pair.cand
        self._cand_dofs = cand.local_dofs  # the candidates' rows in the local part of z
        if self.two:
            self._setup_two_bodies()
            self._lb_cand = np.zeros(cand.local_dofs.size)  # z_i = g_i >= 0
            self._row_offset = self._z_lo  # local index + offset = global row of z
            self.S_z = self._combined_jacobian([p.S_aij for p in self.parts])
        else:
            self._lb_cand = -pair.phi0[cand.slots]  # x_i >= -phi0_i
            lo, _ = ball.scheme.u.getOwnershipRange()
            self._row_offset = lo
            self.S_z = ball.S_aij
        self.z = self.S_z.createVecRight()
        self.R = self.z.duplicate()
        self.dz = self.z.duplicate()
        self._trial = self.z.duplicate()
        self._grad = self.z.duplicate()
        self._work = self.z.duplicate()
        # the scaling d_i of the complementarity test (any positive one will do): the elastic Jacobian's
        # diagonal, which puts R_i and d_i (z_i - l_i) in the same units
        diag = self.S_z.getDiagonal()
        self._d_cand = diag.array_r[cand.local_dofs].copy()
        diag.destroy()
        self.J_elastic = self.S_z.duplicate()
        self.J_elastic.setOption(PETSc.Mat.Option.KEEP_NONZERO_PATTERN, True)
        if self.three_d:  # GAMG's near-nullspace: the rigid-body modes of the ball
            from .active_set import rigid_body_modes

            if self.two:
                raise ValueError("the 3D Newton step takes the ball against the rigid plane only")
            self.nullspace = rigid_body_modes(ball.body.V)
            for mat in (self.S_z, self.J_elastic):
                mat.setBlockSize(3)
                mat.setNearNullSpace(self.nullspace)
        self.J_z = None  # the tangent in z (two bodies: T^T J T)
        self._elastic_key = None
        self._tangent_key = None
        self._tangent_stale = True
        self.elastic_factorisations = 0
        self.tangent_factorisations = 0
        self.line_search_cuts = 0
        self.trace = None  # a list to record (step, iteration, residual, active set changed, bad) into
        self.length = scene.mesh.size_contact  # the gap tolerance is relative to it
        self.force_scale = 1.0
        cfg = scene.newton
        self.tol = cfg.tol
        self.max_it = cfg.max_it
        self.ksp = self._make_ksp(scope)
        self.ksp_elastic = self._make_ksp(scope)
        n = pair.n
        self.lam = np.zeros(n)
        self.gaps = np.zeros(n)
        self._lam_local = np.zeros(n)
        self.iterations = 0
        self._ksp_its = 0
        # Coulomb friction (3D, rigid plane): the held tangential dofs, the slip loads, the state per candidate
        self.friction = float(getattr(scene.contact, "friction", 0.0))
        self.friction_max_it = int(getattr(scene.contact, "max_it", 500))  # friction iterations a step
        self._stick_idx = self._stick_val = self._load_idx = self._load_val = None
        self._forced = None  # the candidates held in contact by the friction's projection (all ranks), or None
        self.stick = np.zeros(n, dtype=bool)
        self.t_force = np.zeros((n, 2))  # N, the friction forces on the ball (x, y)
        self.uzawa_steps = 0  # steps the friction finished by the projection
        self.friction_iterations = 0
        self.pair_weights = None  # the candidates' lumped areas (m^2), for the stick fraction
        self._friction_result = (0.0, None, 0.0)
        if self.friction > 0.0:
            if not self.three_d or self.two:
                raise ValueError("friction in the Newton step is built for the 3D ball on the rigid plane")
            # c_i = J_ii / c (N/m) against slip of the node's free tangential dofs (a symmetry plane's dof is a
            # Dirichlet row: left out, and its slip and force are zero)
            diag = self.S_z.getDiagonal()
            free = np.ones(diag.getLocalSize())
            for bc in ball.body.bcs:
                owned = bc.dof_indices()[0]
                free[owned[owned < free.size]] = 0.0
            self._t_free = (self._gather_t(free)[:, :2] > 0.5).astype(float)
            self._c_slip = (self._gather_t(diag.array_r)[:, :2] * self._t_free).max(axis=1) / self.c
            diag.destroy()

    # -- two bodies: the combined unknowns z and x = T z + c ------------------------------------------
    def _setup_two_bodies(self) -> None:
        """The layout of z (this rank: its ball dofs, then its floor dofs), T and c. Collective."""
        comm = self.comm
        ball, floor = self.parts
        nb, nf = ball.scheme.u.getLocalSize(), floor.scheme.u.getLocalSize()
        self._nb, self._nf = nb, nf
        n_loc = nb + nf
        self._z_lo = comm.exscan(n_loc) or 0
        # global z index of every floor dof: the owner's z offset + its ball size + the local position
        f_lo, _ = floor.scheme.u.getOwnershipRange()
        starts = comm.allgather((f_lo, self._z_lo + nb))
        surf = self.pair.surface
        cand = self.pair.cand
        T = PETSc.Mat().createAIJ(((n_loc, PETSc.DECIDE), (n_loc, PETSc.DECIDE)), nnz=(4, 4), comm=comm)
        T.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
        T.setUp()
        lo = self._z_lo
        for i in range(n_loc):
            T.setValue(lo + i, lo + i, 1.0, addv=PETSc.InsertMode.ADD_VALUES)
        # the candidates' rows: x_ball,i = z_i - phi0_i + sum_k w_ik x_floor,k
        slot_row = dict(zip(cand.slots.tolist(), cand.local_dofs.tolist(), strict=True))
        f_owner_lo = np.array([s[0] for s in starts])
        for j, gdof, w in zip(surf.rows, surf.global_dofs, surf.weights, strict=True):
            if int(j) not in slot_row:
                continue
            owner = int(np.searchsorted(f_owner_lo, gdof, side="right") - 1)
            col = starts[owner][1] + (int(gdof) - starts[owner][0])
            T.setValue(lo + slot_row[int(j)], col, float(w), addv=PETSc.InsertMode.ADD_VALUES)
        T.assemble()
        self.T = T
        self.c_shift = T.createVecRight()
        self.c_shift.set(0.0)
        self.c_shift.array[cand.local_dofs] = -self.pair.phi0[cand.slots]
        is_b = PETSc.IS().createStride(nb, first=lo, step=1, comm=comm)
        is_f = PETSc.IS().createStride(nf, first=lo + nb, step=1, comm=comm)
        self._is = (is_b, is_f)
        self._X = T.createVecLeft()  # x of both bodies
        self._F = T.createVecLeft()  # R(x) of both bodies
        self._JX = None  # diag(J_ball, J_floor) in AIJ

    def _combined_jacobian(self, mats, result=None) -> PETSc.Mat:
        """T^T diag(J_ball, J_floor) T. Collective."""
        is_b, is_f = self._is
        nest = PETSc.Mat().createNest([[mats[0], None], [None, mats[1]]], isrows=[is_b, is_f],
                                      iscols=[is_b, is_f], comm=self.comm)
        jx = nest.convert("aij", PETSc.Mat())
        nest.destroy()
        out = jx.PtAP(self.T, result) if result is not None else jx.PtAP(self.T)
        jx.destroy()
        # the active set is eliminated in place (zeroRowsColumns): keep the pattern the next PtAP fills
        out.setOption(PETSc.Mat.Option.KEEP_NONZERO_PATTERN, True)
        return out

    def _set_trial(self, z: PETSc.Vec) -> None:
        """The bodies' trial displacements of z (x = T z + c with two bodies, x = z with one)."""
        if not self.two:
            z.copy(self.parts[0].x)
            return
        self.T.mult(z, self._X)
        self._X.axpy(1.0, self.c_shift)
        xa = self._X.array_r
        self.parts[0].x.array[:] = xa[: self._nb]
        self.parts[1].x.array[:] = xa[self._nb:]

    def _evaluate(self, z: PETSc.Vec) -> tuple[float, float]:
        """Return map, internal forces and the potential (value, round-off scale) at z; whether a point
        yields (self._yield_now). Collective: one Allreduce."""
        self._set_trial(z)
        for p in self.parts:
            p.evaluate()
        loads = [-float(np.dot(self._load_val, z.array_r[self._load_idx]))] if self._load_idx is not None else []
        local = np.concatenate([p.merit_terms() for p in self.parts] + [loads]
                               + [[float(any(p.yielding() for p in self.parts))]])
        total = np.zeros_like(local)
        self.comm.Allreduce(local, total, op=MPI.SUM)
        self._yield_now = bool(total[-1] > 0.0)
        terms = total[:-1]
        return float(terms.sum()), float(np.abs(terms).sum())

    def _residual(self, R: PETSc.Vec) -> None:
        """R = the residual in z (after _evaluate): R(x), or T^T R(x); less c T at the slipping nodes'
        tangential dofs with friction (their slip forces T as loads)."""
        if not self.two:
            self.parts[0].residual(R)
            if self._load_idx is not None and self._load_idx.size:
                R.array[self._load_idx] -= self._load_val
            return
        ball, floor = self.parts
        ball.residual(ball._work)
        floor.residual(floor._work)
        fa = self._F.array
        fa[: self._nb] = ball._work.array_r
        fa[self._nb:] = floor._work.array_r
        self.T.multTranspose(self._F, R)

    def _yielding(self) -> bool:
        """Whether a point yields at the last evaluation (agreed in _evaluate)."""
        return self._yield_now

    def _tangent(self) -> PETSc.Mat:
        """The Jacobian in z at the last evaluation. Collective."""
        if not self.two:
            return self.parts[0].jacobian()
        mats = [p.jacobian() for p in self.parts]
        self.J_z = self._combined_jacobian(mats, self.J_z)
        return self.J_z

    def set_force_scale(self, force: float) -> None:
        """The force (N) the Newton tolerance is relative to (the Hertz peak force)."""
        self.force_scale = force

    def _make_ksp(self, scope) -> PETSc.KSP:
        ksp = PETSc.KSP().create(self.comm)
        ksp.setOptionsPrefix("newton_")
        if self.three_d:
            # CG + smoothed-aggregation GAMG with Chebyshev/Jacobi smoothing, as the 3D elastic step
            # (solve/active_set.py); the Newton iteration measures its own residual, so the inexact direction
            # costs at most an iteration: rtol 1e-9 of the direction's right-hand side
            ksp.setType("cg")
            ksp.getPC().setType("gamg")
            for key, value in (("pc_gamg_type", "agg"), ("mg_levels_ksp_type", "chebyshev"),
                               ("mg_levels_pc_type", "jacobi"), ("pc_gamg_coarse_eq_limit", 1000),
                               ("pc_gamg_agg_nsmooths", 0)):
                scope.set_default(f"newton_{key}", value)
            ksp.setTolerances(rtol=THREE_D_RTOL, atol=0.0, max_it=2000)
            ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
            ksp.setFromOptions()
            return ksp
        ksp.setType("preonly")
        pc = ksp.getPC()
        if self.comm.size > 1 and self.S_z.getSize()[0] <= REDUNDANT_DIRECT_MAX_DOFS \
                and not PETSc.Options().hasName("newton_pc_type"):
            pc.setType("redundant")
            scope.set_default("newton_redundant_pc_type", "lu")
            scope.set_default("newton_redundant_pc_factor_mat_ordering_type", "nd")
        else:
            pc.setType("lu")
            if self.comm.size > 1:
                pc.setFactorSolverType("mumps")
            else:
                pc.setFactorOrdering("nd")
        ksp.setFromOptions()
        return ksp

    # -- the Newton direction ----------------------------------------------------------------------------
    def _pins(self, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The unknowns held at a value in this iteration (local indices, values): the active candidates'
        vertical dofs at their bound, and with friction the sticking nodes' tangential dofs at zero slip."""
        on = self._cand_dofs[active]
        if self._stick_idx is None:
            return on, self._lb_cand[active]
        return np.concatenate([on, self._stick_idx]), np.concatenate([self._lb_cand[active], self._stick_val])

    def _direction(self, active: np.ndarray, z: PETSc.Vec, R: PETSc.Vec, dz: PETSc.Vec, where: str) -> int:
        """dz_i = l_i - z_i on the pinned unknowns P (the active set A, and the sticking tangential dofs),
        J dz = -R on the others (R is overwritten). When no point yields, J is the constant elastic Jacobian,
        whose factorisation (with P eliminated) is kept while P does not change; otherwise the tangent is
        assembled and factorised, and kept (a chord step) while it contracts the residual fast enough and P
        stays. Returns the KSP iterations. Collective."""
        on, values = self._pins(active)
        rows = (on + self._row_offset).astype(PETSc.IntType)
        dz.set(0.0)
        dz.array[on] = values - z.array_r[on]
        key = on.tobytes()
        pinned_here = bool(np.any(dz.array_r[on] != 0.0))
        agreed = self.comm.allreduce(np.array([float(key != self._elastic_key), float(key != self._tangent_key),
                                               float(pinned_here)]), op=MPI.SUM)
        elastic_changed, tangent_changed, pinned = (bool(v > 0.0) for v in agreed)
        if not self._yielding():
            if elastic_changed:
                self.S_z.copy(self.J_elastic, PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
                self.J_elastic.zeroRowsColumns(rows, diag=1.0)
                self.ksp_elastic.setOperators(self.J_elastic)  # factorised at the next solve
                self.elastic_factorisations += 1
            self._elastic_key = key
            # the right-hand side of the eliminated system: -R - S dz_A off A, dz_A on A
            self.S_z.mult(dz, self._work)
            R.scale(-1.0)
            R.axpy(-1.0, self._work)
            R.array[on] = dz.array_r[on]
            ksp = self.ksp_elastic
        else:
            if self._tangent_stale or tangent_changed or pinned:
                J = self._tangent()  # a fresh tangent: assemble, eliminate the active set, factorise
                if self.nullspace is not None:
                    J.setNearNullSpace(self.nullspace)
                R.scale(-1.0)
                J.zeroRowsColumns(rows, diag=1.0, x=dz, b=R)
                self.ksp.setOperators(J)
                self.tangent_factorisations += 1
                self._tangent_key = key
                self._tangent_stale = False
            else:
                # the last factorised tangent (chord step): the active set is the same and already at its bound
                R.scale(-1.0)
                R.array[on] = 0.0
            ksp = self.ksp
        t0 = time.perf_counter()
        ksp.solve(R, dz)
        self.timers.add("newton_linear_solve", time.perf_counter() - t0)
        if ksp.getConvergedReason() <= 0:
            check_ksp(ksp, where)
        return ksp.getIterationNumber()

    # -- the step ----------------------------------------------------------------------------------------
    def _predictor(self, z: PETSc.Vec, lam: np.ndarray) -> None:
        """z of the predictor x = u^k + h v^k of every body, inside the bounds, with the candidates in contact
        at the last step (lam > 0) on their bound: the active set of the last step is the first guess."""
        if not self.two:
            self.parts[0].predictor().copy(z)
        else:
            xb, xf = (p.predictor() for p in self.parts)
            za = z.array
            za[: self._nb] = xb.array_r
            za[self._nb:] = xf.array_r
            surf, cand = self.pair.surface, self.pair.cand
            g = self.pair.phi0 + cand.gather(xb.array_r, out=self.gaps) + surf.gaps_from(xf.array_r, self.lam)
            za[cand.local_dofs] = g[cand.slots]  # the candidates' unknowns are their gaps
        za = z.array
        dofs = self._cand_dofs
        za[dofs] = np.where(lam[self.pair.cand.slots] > 0.0, self._lb_cand, np.maximum(za[dofs], self._lb_cand))

    def advance(self, k: int, t: float, lam: np.ndarray, g: np.ndarray) -> StepResult:
        """Step k (to time t) from the forces lam and gaps g of step k-1. Collective."""
        self._predictor(self.z, lam)
        # a lagged tangent never crosses steps: a resumed run (which cannot restore a factorisation) then
        # takes the same iterations as the uninterrupted one
        self._tangent_stale = True
        self._ksp_its = 0
        if self.friction > 0.0:
            its, active, Ri = self._friction_iterations(k, t)
        else:
            its, active, Ri = self._newton(k, t)
        return self._accept(its, active, Ri, g)

    def _newton(self, k: int, t: float) -> tuple[int, np.ndarray, np.ndarray]:
        """The semismooth Newton iterations of the step from self.z, with the sticking tangential dofs held
        (self._stick_idx) and the slip forces as loads (self._load_idx): (the iterations, this rank's active
        candidates, their residuals R_i = c lambda_i). Collective."""
        s = self.scheme
        z, R, dz, zt = self.z, self.R, self.dz, self._trial
        dofs, lb = self._cand_dofs, self._lb_cand
        atol = self.tol * self.c * self.force_scale
        active_prev = None
        rnorm_prev = np.inf
        pi, _ = self._evaluate(z)
        for it in range(1, self.max_it + 1):
            self._residual(R)
            Ri = R.array_r[dofs]
            gap = z.array_r[dofs] - lb
            active = Ri - self._d_cand * gap > 0.0
            forced = self._forced[self.pair.cand.slots] if self._forced is not None else None
            if forced is not None:  # nodes held in contact by the friction's projection (a lock, below)
                active |= forced
            # converged: the same active set as last time, small residual off it, admissible multipliers
            # the residual off the pinned unknowns, summed over those rows (|R|^2 - |R_A|^2 would lose it to
            # rounding: sqrt(eps) |R_A| is above newton.tol when the contact forces are large)
            Rf = R.array_r.copy()
            Rf[self._pins(active)[0]] = 0.0
            r2 = float(np.dot(Rf, Rf))
            tensile = active & (Ri < -atol) if forced is None else active & ~forced & (Ri < -atol)
            bad = np.count_nonzero(tensile) + np.count_nonzero(~active & (gap < -1e-12 * self.length))
            changed = active_prev is None or not np.array_equal(active, active_prev)
            sums = self.comm.allreduce(np.array([r2, float(changed), float(bad)]), op=MPI.SUM)
            rnorm = float(np.sqrt(max(sums[0], 0.0)))
            flags = sums[1:].astype(int)
            if self.trace is not None:
                self.trace.append((k, it, rnorm / (self.c * self.force_scale), int(flags[0]), int(flags[1])))
            if it > 1 and flags[0] == 0 and flags[1] == 0 and rnorm <= atol:
                self.iterations += it - 1
                return it - 1, active, Ri.copy()
            if it > 1 and rnorm > self.CHORD_CONTRACTION * rnorm_prev:
                self._tangent_stale = True  # the lagged tangent converges too slowly: a fresh one next
            rnorm_prev = rnorm
            active_prev = active.copy()
            R.copy(self._grad)
            self._ksp_its += self._direction(active, z, R, dz, f"Newton iteration {it} of step {k} (t = {t:.4e} s)")
            # backtracking (Armijo) on the potential, the trial point kept inside the bounds
            slope = self._grad.dot(dz)
            step = 1.0
            on, values = self._pins(active)
            for _ in range(12):
                zt.waxpy(step, dz, z)
                zta = zt.array
                zta[dofs] = np.maximum(zta[dofs], lb)
                zta[on] = values  # exactly on the bound (z + (l - z) need not round to l)
                pi_t, scale = self._evaluate(zt)
                # near the solution the decrease falls below the potential's round-off (its terms cancel):
                # there the full Newton step is taken
                if slope >= 0.0 or pi_t <= pi + 1e-4 * step * slope + 1e-12 * scale:
                    break
                step *= 0.5
            self.line_search_cuts += step < 1.0
            zt.copy(z)
            pi = pi_t
        raise SolverError(
            f"Newton ({s.name} scheme) did not converge at step {k} (t = {t:.4e} s, dt = {s.h:.3e} s) in "
            f"newton.max_it = {self.max_it} iterations: residual {rnorm / (self.c * self.force_scale):.3e} "
            f"of the reference force (tolerance {self.tol:g}), active set changed in the last iteration: "
            f"{bool(flags[0])}, inadmissible contact values: {int(flags[1])}. Likely cure: a smaller time.dt "
            "(fewer points yielding and fewer contact changes in one step), more newton.max_it, or a looser "
            "newton.tol")

    def _accept(self, its: int, active: np.ndarray, Ri: np.ndarray, g: np.ndarray) -> StepResult:
        """The state of the last trial point z: contact forces (the bound multipliers lambda_i = R_i / c on the
        active set), gaps, the plastic work; the step's result. Collective."""
        cand = self.pair.cand
        self._lam_local[:] = 0.0
        self._lam_local[cand.slots] = np.where(active, np.maximum(Ri, 0.0), 0.0) / self.c
        self.comm.Allreduce(self._lam_local, self.lam, op=MPI.SUM)
        ball = self.parts[0]
        cand.gather(ball.x.array_r, out=self.gaps)
        if self.two:
            self.gaps += self.pair.surface.gaps_from(self.parts[1].x.array_r, self._lam_local)
        self.gaps += self.pair.phi0
        result = StepResult(self.lam, self.gaps, newton_iterations=its, ksp_iterations=self._ksp_its)
        result.contact_work = float(self.lam @ (self.gaps - g))  # lambda^{k+1} . (g^{k+1} - g^k) = -lambda . g^k
        if self.friction > 0.0:
            f = self._friction_result
            result.friction_work, result.tangential_force, result.stick_fraction = f
        works = self.comm.allreduce(np.array([p.commit() for p in self.parts]), op=MPI.SUM)
        result.plastic_work = float(works[0])
        if self.two:
            result.floor_plastic_work = float(works[1])
        return result

    # -- Coulomb friction around the Newton iterations (3D, rigid plane) --------------------------------------
    def _set_friction(self, stick: np.ndarray, slip_force: np.ndarray, u_t: np.ndarray) -> None:
        """Hold the tangential dofs of the sticking candidates (all-rank mask) at zero slip, x_t = u_t^k, and load
        the others' with their slip forces (N, the ball's): R(x) = c (C^T lambda + T). Local."""
        slots, dofs = self.pair.cand.slots, self._cand_dofs
        st = stick[slots]
        self._stick_idx = np.concatenate([dofs[st] - 2, dofs[st] - 1])
        self._stick_val = np.concatenate([u_t[slots[st], 0], u_t[slots[st], 1]])
        sl = ~st & np.any(slip_force[slots] != 0.0, axis=1)
        self._load_idx = np.concatenate([dofs[sl] - 2, dofs[sl] - 1])
        self._load_val = self.c * np.concatenate([slip_force[slots[sl], 0], slip_force[slots[sl], 1]])

    def _gather_t(self, local: np.ndarray) -> np.ndarray:
        """(n, 3) x, y, z values of a local dof array at the candidates, on every rank. Collective."""
        buf = np.zeros((self.pair.cand.n, 3))
        slots, dofs = self.pair.cand.slots, self._cand_dofs
        for c in range(3):
            buf[slots, c] = local[dofs - 2 + c]
        out = np.zeros_like(buf)
        self.comm.Allreduce(buf, out, op=MPI.SUM)
        return out

    def _friction_iterations(self, k: int, t: float) -> tuple[int, np.ndarray, np.ndarray]:
        """The step with Coulomb friction: Newton (the normal contact and the material inside it) for fixed
        stick/slip sets and slip forces, around it the classification of the contact nodes by the
        Alart-Curnier point q = t - c_i s (the frictional active set of solve/active_set.py: c_i = J_ii / c the
        node's stiffness against slip, s = x_t - u_t^k its slip over the step, t its friction force) and the
        Tresca fixed point t = mu lambda q / |q| of the slipping nodes, Anderson-accelerated; a stick-slip
        cycle or a crawl ends in the projection t <- proj_disk(t - rho c s) with every contact node loaded
        (rho quartered where its change stops falling). Converged when the sets repeat and the slip forces
        move by less than FRICTION_TOL of the largest mu lambda. Collective."""
        from .active_set import ANDERSON_DEPTH, FRICTION_TOL, STALL_RATE, STALLS_TO_PROJECTION, UZAWA_STEP, _anderson

        n, mu_f, c = self.pair.cand.n, self.friction, self.c
        u_t = self._gather_t(self.scheme.u.array_r)[:, :2].copy()  # m, the candidates' tangential u^k
        v_t = self._gather_t(self.scheme.v.array_r)[:, :2]
        lam_prev = self.lam.copy()
        speed = np.linalg.norm(v_t, axis=1)
        in_contact = lam_prev > 0.0
        stick = in_contact & (self.stick | (speed == 0.0))
        direction = np.where(speed[:, None] > 0.0, v_t / np.where(speed > 0.0, speed, 1.0)[:, None], 0.0)
        slip_force = np.where((in_contact & ~stick)[:, None],
                              np.where(np.linalg.norm(self.t_force, axis=1)[:, None] > 0.0, self.t_force,
                                       -mu_f * lam_prev[:, None] * direction), 0.0)
        history: list[tuple[np.ndarray, np.ndarray]] = []
        seen: set[bytes] = set()
        seen_contact: set[bytes] = set()  # the contact sets met in the projection
        self._forced = None
        uzawa, rho, previous, stalls = False, UZAWA_STEP, np.inf, 0
        total = 0
        for outer in range(1, self.friction_max_it + 1):
            self._set_friction(stick, slip_force, u_t)
            its, active, Ri = self._newton(k, t)
            total += its
            self._lam_local[:] = 0.0
            self._lam_local[self.pair.cand.slots] = np.where(active, np.maximum(Ri, 0.0), 0.0) / c
            lam = np.zeros(n)
            self.comm.Allreduce(self._lam_local, lam, op=MPI.SUM)
            self._residual(self.R)  # the residual at z with the loads: R_t / c = the stick nodes' reaction
            react = self._gather_t(self.R.array_r)[:, :2] * self._t_free / c
            xt = self._gather_t(self.z.array_r)[:, :2]
            slip = (xt - u_t) * self._t_free  # a symmetry plane's dof does not slip (its force is its mirror's)
            contact = lam > 0.0
            if uzawa:
                # an edge node that enters and leaves in turn (its lagged slip force lifting it): once the contact
                # set repeats in the projection such nodes are held in contact (their force clipped at zero
                # should it end tensile), as solve/active_set.py does
                if self._forced is not None:
                    contact |= self._forced
                elif not np.array_equal(contact, in_contact) and contact.tobytes() in seen_contact:
                    self._forced = contact | in_contact
                    contact = self._forced.copy()
                seen_contact.add(contact.tobytes())
            t_it = np.where(stick[:, None], react, slip_force)
            bound = mu_f * lam
            if uzawa:
                q = t_it - rho * self._c_slip[:, None] * slip
                qn = np.linalg.norm(q, axis=1)
                new_stick = np.zeros(n, dtype=bool)
                new_force = np.where(contact[:, None], q * np.minimum(1.0, bound / np.where(qn > 0, qn, 1.0))[:, None],
                                     0.0)
            else:
                q = t_it - self._c_slip[:, None] * slip
                qn = np.linalg.norm(q, axis=1)
                new_stick = contact & (qn <= bound)
                new_force = np.where((contact & ~new_stick)[:, None],
                                     bound[:, None] * q / np.where(qn > 0.0, qn, 1.0)[:, None], 0.0)
            change = float(np.abs(new_force - slip_force).max(initial=0.0))
            same = np.array_equal(new_stick, stick) and np.array_equal(contact, in_contact)
            log.debug("Newton friction it %d%s: %d -> %d in contact, %d -> %d stick, change %.3e of %.3e", outer,
                      " (projection)" if uzawa else "", in_contact.sum(), contact.sum(), stick.sum(),
                      new_stick.sum(), change, float(bound.max(initial=0.0)))
            if same and change <= FRICTION_TOL * max(float(bound.max(initial=0.0)), 1e-300):
                self.t_force[:] = np.where(contact[:, None], t_it, 0.0)
                if uzawa:
                    stick = contact & (np.linalg.norm(self.t_force, axis=1) < (1.0 - 1e-6) * bound)
                    self.uzawa_steps += 1
                self.stick[:] = stick
                self.friction_iterations += outer
                w = self.pair_weights if self.pair_weights is not None else np.ones(n)
                area = float(w[contact].sum())
                self._forced = None
                self._friction_result = (float(np.sum(self.t_force * slip)),
                                         np.append(self.t_force.sum(axis=0), 0.0),
                                         float(w[stick].sum()) / area if area > 0.0 else 0.0)
                return total, active, Ri
            rate = 1.0 if uzawa else STALL_RATE
            stalls = stalls + 1 if (same and change >= rate * previous) else 0
            previous = change if same else np.inf
            if uzawa and stalls >= 2:
                rho, stalls, previous = rho / 4.0, 0, np.inf
                history.clear()
            stalled = not uzawa and stalls >= STALLS_TO_PROJECTION
            if same:
                history.append((slip_force.ravel().copy(), new_force.ravel().copy()))
                del history[:-ANDERSON_DEPTH - 1]
                new_force = _anderson(history).reshape(slip_force.shape)
            else:
                history.clear()
            key = contact.tobytes() + new_stick.tobytes()
            if stalled or (not uzawa and not same and key in seen):
                uzawa, stalls, previous = True, 0, np.inf
                history.clear()
                t_all = np.where(stick[:, None], t_it, new_force)
                tn = np.linalg.norm(t_all, axis=1)
                new_force = np.where(contact[:, None], t_all * np.minimum(1.0, bound / np.where(tn > 0, tn, 1.0))[:, None],
                                     0.0)
                new_stick = np.zeros(n, dtype=bool)
            seen.add(key)
            stick, slip_force, in_contact = new_stick, new_force * self._t_free, contact
        raise SolverError(f"Coulomb friction (contact.friction = {mu_f:g}) around the Newton step did not settle "
                          f"at step {k} (t = {t:.4e} s) in contact.max_it = {self.friction_max_it} friction iterations (last "
                          f"change of the slip forces {change:.3e} N, {int(contact.sum())} in contact, "
                          f"{int(stick.sum())} sticking); try a smaller time.dt")

    def restore_contact_state(self, lam: np.ndarray, stick: list, forces: list) -> None:
        """The friction state of a checkpointed run (empty lists: none); the contact forces come with lam."""
        self.lam[:] = lam
        if self.friction > 0.0:
            self.stick[:] = np.asarray(stick, dtype=bool) if len(stick) else False
            self.t_force[:] = np.asarray(forces, dtype=float).reshape(-1, 2) if len(forces) else 0.0

    def restore_internal_force(self) -> None:
        """f_int^k of every body of a resumed run. Collective."""
        for p in self.parts:
            p.restore_internal_force()

    def describe(self) -> str:
        """What solves the Newton directions (the run's log)."""
        return (f"Newton with the contact inside (semismooth), directions by {self.ksp.getType()} + "
                f"{self.ksp.getPC().getType()}")

    @property
    def lcp(self):
        return None

    def destroy(self) -> None:
        for p in self.parts:
            p.destroy()
        objs = [self.ksp, self.ksp_elastic, self.J_elastic, self.J_z, self.z, self.R, self.dz, self._trial,
                self._grad, self._work, self.nullspace]
        if self.two:
            objs += [self.S_z, self.T, self.c_shift, self._X, self._F, *self._is]
        for obj in objs:
            if obj is not None:
                obj.destroy()
