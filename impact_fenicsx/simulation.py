"""The impact run: set-up (mesh, operators, contact), the time loop as a generator, and its summary.

    sim = ImpactSimulation(scene)
    for report in sim.steps():      # one StepReport per time step
        ...
    summary = sim.summary()
    sim.destroy()

Collective on the communicator throughout; every reduced number is identical on all ranks, so all ranks take
the same branches. Units are SI.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import pickle
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from . import operators as ops
from .advice import time_step_advice
from .contact import CandidateSet, ContactError, certificate, check_ksp, delassus_responses, make_lcp
from .hertz import HertzImpact, static_contact
from .integrator import Material, RedistributedNewmark, RedistributedTrapezoidal, ThesisTrapezoidal
from .mesh import MeshParameters, load_mesh

log = logging.getLogger(__name__)

HISTORY_COLUMNS = (
    "time", "contact_force", "contact_nodes", "contact_radius", "kinetic_energy", "elastic_energy",
    "dissipated_energy", "contact_work", "total_energy", "ledger_residual", "mean_vertical_velocity",
    "indentation", "min_gap", "min_force", "max_complementarity", "lcp_residual", "lcp_iterations",
    "ksp_iterations",
)


REDUNDANT_DIRECT_MAX_DOFS = 200_000  # see ImpactSimulation._make_ksp


class InstabilityError(RuntimeError):
    """The run left its scheme's energy bound or failed its contact certificate; no summary is valid."""


@dataclass
class StepReport:
    """What one time step produced (SI units)."""

    step: int
    time: float
    contact_force: float  # N, total
    contact_nodes: int
    separated: bool


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable or does not match the run that wants to resume from it."""


@dataclass
class LoopState:
    """Everything the time loop accumulates (SI units); saved whole in a checkpoint."""

    lam: np.ndarray  # nodal contact forces, N
    g: np.ndarray  # gaps, m
    end: float | None  # end time, s (None until the ball separates, when time.end is not given)
    k: int = 0
    t: float = 0.0
    contact_work: float = 0.0  # J, work of the contact forces on the ball
    dissipated: float = 0.0  # J, viscous dissipation
    max_penetration: float = 0.0
    max_force: float = 0.0
    max_force_time: float = 0.0
    max_radius: float = 0.0
    max_indentation: float = 0.0
    max_rel_increase: float = 0.0
    worst_lcp_residual: float = 0.0
    worst_ksp_residual: float = 0.0
    had_contact: bool = False
    last_positive: tuple | None = None  # (t_prev, F_prev, t, F) of the last step with force
    prev_force: float = 0.0
    separated_at: float | None = None
    ksp_iterations: int = 0
    lcp_iterations: int = 0
    lcp_solves: int = 0
    end_reason: str = "end time"
    history: list = field(default_factory=list)


@dataclass
class RunPlan:
    """Quantities derived from the scene before any work: reference Hertz values, mesh sizes, dt, end."""

    impact_speed: float  # m/s at first contact
    hertz: dict | None  # Hertz impact values (None at zero impact speed)
    reference_radius: float  # m, contact radius the candidate set is sized for
    candidate_radius: float  # m
    refine_radius: float  # m
    dt: float  # s
    cfl_step: float  # s, size_contact / c_L
    end: float | None  # s, fixed end time, or None: until separation plus margin
    max_end: float  # s, where a run that never separates stops
    margin: float  # s, time simulated after separation
    history_every: int  # steps between history rows when output.history_every is not given
    warnings: list[str] = field(default_factory=list)


MAX_CELLS = 4e6  # triangles; far beyond what a 2-core machine steps in reasonable time (10 um: 50 000)
MAX_CANDIDATES = 2000  # contact candidates: the precomputed responses hold n_c x n_dofs numbers


def estimated_cells(radius: float, size_contact: float, size_far: float, refine: float) -> float:
    """Triangles of the graded half disk (area / (sqrt(3)/4 h^2)) before it is meshed: the quarter disk of
    the refined zone at size_contact, the rest of the half disk at size_far (an overestimate by the grading
    zone, which is counted at neither)."""
    tri = np.sqrt(3.0) / 4.0
    near = np.pi * min(refine, radius) ** 2 / 4.0
    return near / (tri * size_contact**2) + max(np.pi * radius**2 / 2.0 - near, 0.0) / (tri * size_far**2)


def plan_run(scene) -> RunPlan:
    """Derive the run's reference quantities (Hertz: Johnson, Contact Mechanics, ch. 11)."""
    b = scene.ball
    v = scene.impact_speed
    warnings = []
    hertz = None
    a_ref = 0.0
    if v > 0:
        h = HertzImpact(b.radius, b.density, b.youngs_modulus, b.poisson_ratio, v)
        hertz = h.as_dict()
        a_ref = h.max_contact_radius
    e_star = b.youngs_modulus / (1.0 - b.poisson_ratio**2)
    if scene.gravity > 0:
        a_static, _, _ = static_contact(b.mass * scene.gravity, b.radius, e_star)
        a_ref = max(a_ref, a_static)
    # checks of the scene against what the discretisation can do (measured by benchmarks/stability.py)
    if scene.mesh.degree != 1 and scene.contact.scheme != "thesis":
        raise ValueError(f"mesh.degree = {scene.mesh.degree} needs contact.scheme = 'thesis' (got "
                         f"{scene.contact.scheme!r}): the redistributed lumped mass exists for P1 only")
    if scene.mesh.degree == 1 and b.poisson_ratio > 0.45:
        warnings.append(
            f"ball.poisson_ratio = {b.poisson_ratio:g} with P1 elements: linear triangles lock as nu -> 1/2, "
            "the ball comes out too stiff and the contact too short (measured on the 160 um rubber drop: "
            "contact time -4.9 % against Hertz at nu = 0.49, -16 % at 0.499). Use mesh.degree = 2 with "
            "contact.scheme = 'thesis' (-2.0 % at both)")
    if a_ref < 2.0 * scene.mesh.size_contact:
        warnings.append(
            f"the Hertz contact radius {a_ref:.3e} m spans fewer than 2 elements of mesh.size_contact = "
            f"{scene.mesh.size_contact:.3e} m: the contact is under-resolved and its force and duration are "
            "off (measured: contact time -5 % at a = 0.56 size_contact, -49 % at 0.16); use "
            "mesh.size_contact <= a/4")
    a_ref = max(a_ref, 2.0 * scene.mesh.size_contact)
    cand = min(scene.contact.candidate_factor * a_ref, 0.9 * b.radius)
    refine = scene.mesh.refine_radius
    if refine is None:
        refine = min(max(2.0 * a_ref, 8.0 * scene.mesh.size_contact), b.radius / 2)
    cells = estimated_cells(b.radius, scene.mesh.size_contact, scene.mesh.size_far, refine)
    if cells > MAX_CELLS:
        raise ValueError(
            f"mesh.size_contact = {scene.mesh.size_contact:g} m, mesh.size_far = {scene.mesh.size_far:g} m and "
            f"refine radius {refine:.3g} m would make about {cells:.2e} triangles on the ball of radius "
            f"{b.radius:g} m (limit {MAX_CELLS:.0e}): raise mesh.size_contact or mesh.size_far, or give a smaller "
            "mesh.refine_radius")
    cfl_step = scene.mesh.size_contact / b.wave_speed
    dt = scene.time_step
    if hertz is not None:
        t_c = hertz["contact_time"]
        margin = max(0.05 * t_c, 10 * dt)
        max_end = 4.0 * t_c + margin
    else:
        # Ball resting on the floor: no impact; a run needs time.end (default: 20 periods of the Hertz
        # spring at its static load, k = 3/2 F / delta).
        a_s, d_s, _ = static_contact(b.mass * scene.gravity, b.radius, e_star)
        period = 2 * math.pi * math.sqrt(b.mass / (1.5 * b.mass * scene.gravity / d_s))
        margin = 0.0
        max_end = 20 * period
    end = scene.time.end
    if end is None and hertz is None:
        end = max_end
    if dt > (end or max_end):
        raise ValueError(f"time.dt = {dt:.3e} s is longer than the simulated time {(end or max_end):.3e} s")
    expected_steps = (end or (hertz["contact_time"] + margin)) / dt
    history_every = max(1, int(expected_steps // 2000))
    plan = RunPlan(v, hertz, a_ref, cand, refine, dt, cfl_step, end, max_end, margin, history_every, warnings)
    warnings += time_step_advice(scene, plan)  # plan.warnings is this same list
    return plan


class ImpactSimulation:
    """A ball striking the rigid floor z = -R (thesis ch. 2-4). Collective on comm."""

    def __init__(self, scene, comm: MPI.Comm = MPI.COMM_WORLD):
        self.scene = scene
        self.comm = comm
        self.timers = {"mesh": 0.0, "assembly": 0.0, "contact_setup": 0.0, "time_loop": 0.0, "output": 0.0,
                       "lcp": 0.0}
        self.plan = plan_run(scene)
        self.warnings = list(self.plan.warnings)
        self.state: LoopState | None = None
        self._setup()

    # ------------------------------------------------------------------------------------------ set-up
    def _setup(self) -> None:
        sc, plan, comm = self.scene, self.plan, self.comm
        b = sc.ball
        t0 = time.perf_counter()
        self.mesh_parameters = MeshParameters(b.radius, sc.mesh.size_contact, sc.mesh.size_far,
                                              plan.refine_radius, plan.candidate_radius)
        self.msh, _, self.facet_tags, self.mesh_generated = load_mesh(self.mesh_parameters, comm)
        self.timers["mesh"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        V = self.V = ops.vector_space(self.msh, sc.mesh.degree)
        self.bcs = [ops.axis_condition(V, self.facet_tags)]
        self.cand = CandidateSet(V, self.facet_tags, b.radius)
        if self.cand.n > MAX_CANDIDATES:
            raise ContactError(
                f"{self.cand.n} contact candidates (contact.candidate_factor = {sc.contact.candidate_factor} "
                f"Hertz radii on mesh.size_contact = {sc.mesh.size_contact:g} m) is more than {MAX_CANDIDATES}: "
                "each needs a solve and a stored response; lower contact.candidate_factor")
        K = ops.assemble_matrix(ops.elastic_form(V, b.lame_lambda, b.lame_mu), self.bcs)
        D = None
        vis = sc.viscosity
        if vis.lambda_v > 0 or vis.mu_v > 0:  # no viscosity form when it is zero
            D = ops.assemble_matrix(ops.elastic_form(V, vis.lambda_v, vis.mu_v), self.bcs)
        self.ez = ops.vertical_unit_field(V)
        self.mz = K.createVecRight()  # M e_z: the vertical momentum of a velocity field is mz . v
        h = plan.dt
        mat = Material(b.density, b.lame_lambda, b.lame_mu, vis.lambda_v, vis.mu_v)
        m = None
        if sc.contact.scheme != "thesis":  # massless contact nodes (Khenous, Laborde and Renard 2008)
            m = ops.redistributed_lumped_mass(V, b.density, self.cand.local_dofs, self.bcs)
        cls = {"thesis": ThesisTrapezoidal, "redistributed": RedistributedTrapezoidal,
               "redistributed_newmark": RedistributedNewmark}[sc.contact.scheme]
        self.scheme = cls(V, h, mat, K, D, None, self.bcs, m=m)
        self.scheme.mass_mult(self.ez, self.mz)
        self._mass_mat = m
        self.f = self.scheme.f = self._gravity_load()
        self.K, self.D = K, D
        self.mass = self.mz.dot(self.ez)  # total mass of the discrete ball (kg)
        self.ksp = self._make_ksp(self.scheme.S)
        self.timers["assembly"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        # the contact operator: lumped (B = C^T W, unknowns nodal forces) or the thesis's consistent form
        # (eq. 3.3 with the ball's normal, unknowns nodal pressures; Mc is then not symmetric)
        self.BT = None
        self.force_weights = np.ones(self.cand.n)  # total upward force = force_weights . x
        if sc.contact.operator == "consistent":
            self.BT = ops.consistent_contact_rows(V, self.facet_tags, self.cand, self.bcs)
            wz = np.zeros(self.cand.n)
            self.comm.Allreduce(self.BT[:, 1::2].sum(axis=1), wz, op=MPI.SUM)
            self.force_weights = wz
            self._dq_local = np.zeros(self.cand.n)
        Y, self.W, self.delassus_iterations = delassus_responses(self.ksp, self.scheme.S, self.cand, self.BT)
        self.YT = np.ascontiguousarray(Y.T)  # one row per candidate: its response S^-1 C^T e_j (owned dofs)
        del Y
        self.A = self.scheme.c * self.W  # LCP matrix Mc (eq. 2.25), m/N
        cc = sc.contact
        self.lcp = make_lcp(cc.solver, self.A, cc.tol, cc.max_it, cc.tao_type)
        self.y = K.createVecRight()
        self.weights = self.cand.gather(ops.boundary_weights(V, self.facet_tags).array).copy()
        # what monitors read as nodal forces (N): the LCP unknowns, or for the consistent operator the
        # pressures times the lumped areas
        self._force_scale = self.weights if self.BT is not None else None
        self.timers["contact_setup"] = time.perf_counter() - t0
        self.ndofs = V.dofmap.index_map.size_global * V.dofmap.index_map_bs

        # initial state: rigid translation towards the floor, touching it at the south pole
        self.scheme.v.axpy(-plan.impact_speed, self.ez)
        self.energy_initial = self._energies()[0]
        if self.energy_initial <= 0:
            self.energy_initial = 0.0

    def _gravity_load(self) -> PETSc.Vec | None:
        """Body force -rho g e_z as nodal forces, f = -g M e_z with the scheme's mass (N)."""
        if self.scene.gravity <= 0:
            return None
        f = self.mz.copy()
        f.scale(-self.scene.gravity)
        return f

    def _make_ksp(self, S: PETSc.Mat) -> PETSc.KSP:
        """One KSP and one preconditioner set-up for the whole run (S is constant), options prefix `step_`.

        The scene's [solver] values are set first, so -step_ksp_type, -step_pc_type, ... on the command line
        (or PETSC_OPTIONS) override them. A direct factorisation uses nested dissection; in parallel, a matrix
        of up to REDUNDANT_DIRECT_MAX_DOFS dofs is factorised whole on every rank (PCREDUNDANT: each step
        gathers the right-hand side, about 20 kB on the thesis mesh), which measured twice as fast as MUMPS
        on 2 ranks here (12.3 s against 23.6 s for the thesis run); larger ones use MUMPS.
        """
        cfg = self.scene.solver
        ksp = PETSc.KSP().create(self.comm)
        ksp.setOptionsPrefix("step_")
        self._S_aij = None
        opts = PETSc.Options()
        pc_name = opts.getString("step_pc_type", cfg.pc_type)  # the command line wins over the scene
        if pc_name in ("gamg", "cholesky", "icc", "hypre", "ml"):  # these need the point (AIJ) format
            S.setOption(PETSc.Mat.Option.SYMMETRIC, True)
            self._S_aij = S = S.convert("aij", PETSc.Mat())
        ksp.setOperators(S)
        ksp.setType(cfg.ksp_type)
        pc = ksp.getPC()
        direct = cfg.pc_type in ("cholesky", "lu")
        if direct and self.comm.size > 1 and S.getSize()[0] <= REDUNDANT_DIRECT_MAX_DOFS \
                and not opts.hasName("step_pc_type"):
            pc.setType("redundant")
            for key, value in (("step_redundant_pc_type", cfg.pc_type),
                               ("step_redundant_pc_factor_mat_ordering_type", "nd")):
                if not opts.hasName(key):
                    opts.setValue(key, value)
        else:
            pc.setType(cfg.pc_type)
            if direct and self.comm.size > 1:
                pc.setFactorSolverType("mumps")
            elif direct:
                pc.setFactorOrdering("nd")  # nested dissection: the least fill here
        ksp.setTolerances(rtol=cfg.rtol, atol=cfg.atol, max_it=cfg.max_it)
        ksp.setFromOptions()
        # the previous step is the initial guess (a direct solve ignores it)
        ksp.setInitialGuessNonzero(ksp.getType() != PETSc.KSP.Type.PREONLY)
        ksp.setUp()
        return ksp

    # ------------------------------------------------------------------------------------------ diagnostics
    def _energies(self) -> tuple[float, float, float]:
        """(total, kinetic, elastic) in J; total includes the body-force potential -f . u."""
        s = self.scheme
        kin = s.kinetic_energy()
        el = s.elastic_energy()
        grav = -self.f.dot(s.u) if self.f is not None else 0.0
        return kin + el + grav, kin, el

    # ------------------------------------------------------------------------------------------ time loop
    def _new_state(self) -> LoopState:
        n = self.cand.n
        st = LoopState(lam=np.zeros(n), g=self.cand.phi0.copy(), end=self.plan.end)
        return st

    def steps(self):
        """Advance to the end of the run, yielding a StepReport after every step. Collective.

        Everything the loop accumulates lives in `self.state` (a LoopState), so a checkpoint can save it and
        a resumed run continues exactly where the interrupted one stopped.
        """
        sc, plan = self.scene, self.plan
        s, cand, lcp = self.scheme, self.cand, self.lcp
        if self.state is None:
            self.state = self._new_state()
            s.start()
        st = self.state
        h = plan.dt
        n = cand.n
        lam_new = np.zeros(n)
        q = np.zeros(n)
        g_new = np.zeros(n)
        YT = self.YT
        y = self.y
        y_arr = y.array_w
        E0 = self.energy_initial
        # energies are judged relative to the initial energy, or for a ball at rest to m g size_contact
        e_scale = E0 if E0 > 0 else self.mass * max(sc.gravity, 1e-30) * sc.mesh.size_contact
        tol_e = sc.contact.energy_tolerance
        every = sc.output.history_every or plan.history_every
        max_steps = sc.time.max_steps
        spacing = np.diff(cand.r)
        radius_edge = np.append(cand.r[:-1] + 0.5 * spacing, cand.r[-1])
        self.contact_forces, self.gaps = st.lam, st.g
        if self._force_scale is not None:
            self.contact_forces = st.lam * self._force_scale
        t_loop = time.perf_counter()
        while True:
            t = st.t
            if st.end is not None and t >= st.end * (1 - 1e-12):
                break
            if st.end is None and t >= plan.max_end:
                self.warnings.append(f"the ball had not separated from the floor after {t:.4e} s "
                                     f"({plan.max_end / plan.hertz['contact_time']:.1f} Hertz contact times)")
                st.end_reason = "no separation"
                break
            if st.k >= max_steps:
                self.warnings.append(f"stopped at time.max_steps = {max_steps} before the end")
                st.end_reason = "max_steps"
                break
            st.k += 1
            k = st.k
            st.t = t = k * h
            u_free = s.free_step(self.ksp)
            if self.ksp.getConvergedReason() <= 0:
                check_ksp(self.ksp, f"step {k} (t = {t:.4e} s)")
            its = self.ksp.getIterationNumber()
            st.ksp_iterations += its
            st.worst_ksp_residual = max(st.worst_ksp_residual, self.ksp.getResidualNorm())
            cand.gaps(u_free.array, out=q)
            if not np.isfinite(q).all():
                raise InstabilityError(f"{s.name} scheme: NaN/Inf in the displacement at step {k} "
                                       f"(t = {t:.4e} s); try a smaller time.dt or contact.scheme")
            lam = st.lam
            lcp_its = 0
            residual = 0.0
            if q.min() > 0.0 and not lam.any():
                lam_new[:] = 0.0  # no candidate can touch and no force was active: no LCP
                g_new[:] = q
            else:
                t_l = time.perf_counter()
                lam_new[:] = lam  # warm start
                try:
                    res = lcp.solve(q, lam_new)
                except ContactError as exc:
                    raise ContactError(f"{s.name} scheme, step {k} (t = {t:.4e} s, dt = {h:.3e} s): {exc}") from exc
                lcp_its, residual = res.iterations, res.residual
                np.dot(self.A, lam_new, out=g_new)
                g_new += q
                self.timers["lcp"] += time.perf_counter() - t_l
                st.lcp_iterations += lcp_its
                st.lcp_solves += 1
            active = np.flatnonzero(lam_new > 0.0)
            if active.size:
                # y = S^-1 C^T lambda from the precomputed responses (no second solve); the rows of YT past
                # the outermost active node are not touched, so a step costs n_active x n_dofs flops
                m = active[-1] + 1
                np.dot(lam_new[:m], YT[:m], out=y_arr)
                s.correct(y)
            else:
                s.correct(None)
            if self.BT is None:
                dq = g_new - st.g  # C du
            else:  # B^T du
                self._dq_local[:] = self.BT @ self._du(s)
                dq = np.zeros(n)
                self.comm.Allreduce(self._dq_local, dq, op=MPI.SUM)
            st.contact_work += s.contact_work(lam, lam_new, dq)
            st.dissipated += s.viscous_power_step(s.u_old)
            force = float(lam_new @ self.force_weights)
            if active.size:
                st.had_contact = True
                if active[-1] == n - 1:
                    raise ContactError(
                        f"the contact reached the edge of the candidate set (r = {cand.r[-1]:.4e} m) at step {k} "
                        f"(t = {t:.4e} s): contact forces would be lost. Raise contact.candidate_factor "
                        f"(now {sc.contact.candidate_factor})")
                radius = float(radius_edge[active[-1]])
                st.max_radius = max(st.max_radius, radius)
                if force > st.max_force:
                    st.max_force, st.max_force_time = force, t
            else:
                radius = 0.0
            pen = max(0.0, -float(g_new.min()))
            st.max_penetration = max(st.max_penetration, pen)
            st.worst_lcp_residual = max(st.worst_lcp_residual, residual)
            if pen > 1e-3 * sc.mesh.size_contact:
                raise InstabilityError(
                    f"{s.name} scheme: contact certificate failed at step {k} (t = {t:.4e} s): penetration "
                    f"{pen:.3e} m; the LCP did not hold the nodes above the floor. Try a smaller time.dt, "
                    "a tighter contact.tol or another contact.solver")
            st.lam[:] = lam_new
            st.g[:] = g_new
            if self._force_scale is not None:
                self.contact_forces = st.lam * self._force_scale

            u_cm = self.mz.dot(s.u) / self.mass
            st.max_indentation = max(st.max_indentation, -u_cm)
            if force > 0.0:
                st.last_positive = (t - h, st.prev_force, t, force)
            st.prev_force = force
            separated = False
            if st.had_contact and force == 0.0:
                if self.mz.dot(s.v) > 0.0:
                    separated = True
                    if st.separated_at is None:
                        st.separated_at = t
                        if st.end is None:
                            st.end = t + plan.margin
            elif force > 0.0 and st.separated_at is not None:
                st.separated_at = None  # contact resumed
                if sc.time.end is None:
                    st.end = None

            if k % every == 0 or st.separated_at == t:
                E, kin, el = self._energies()
                rel = (E - E0) / e_scale
                st.max_rel_increase = max(st.max_rel_increase, rel)
                ledger = (E + st.dissipated - st.contact_work - E0) / e_scale
                cert = certificate(st.lam, st.g, residual)
                st.history.append((t, force, int(active.size), radius, kin, el, st.dissipated, st.contact_work,
                                   E, ledger, self.mz.dot(s.v) / self.mass, -u_cm, cert.min_gap,
                                   cert.min_force, cert.max_complementarity, residual, lcp_its, its))
                if rel > tol_e:
                    raise InstabilityError(
                        f"{s.name} scheme: energy grew by {rel:.3e} of the initial energy at step {k} "
                        f"(t = {t:.4e} s, dt = {h:.3e} s = {h / plan.cfl_step:.3g} h/c_L), beyond "
                        f"contact.energy_tolerance = {tol_e:g}. Likely cure: a smaller time.dt, or "
                        "contact.scheme = 'redistributed'")
            yield StepReport(k, t, force, int(active.size), separated)
        self.timers["time_loop"] += time.perf_counter() - t_loop

    def _du(self, s) -> np.ndarray:
        """u^{k+1} - u^k on the owned dofs (a new array; the consistent operator only)."""
        return s.u.array_r - s.u_old.array_r

    @property
    def history(self) -> list[tuple]:
        """The history rows so far (HISTORY_COLUMNS)."""
        return self.state.history if self.state is not None else []

    # ------------------------------------------------------------------------------------------ checkpoints
    def save_checkpoint(self, folder: Path, extra: dict | None = None) -> None:
        """Write the state atomically to folder/checkpoint (one npz per rank and meta.json). Collective.

        Holds u, v and the scheme's other state vectors, the contact forces and gaps, the step, the time, the
        accumulated energies, maxima and history, the warnings, the scene digest and the mesh key; `extra`
        (rank 0's, picklable: e.g. a monitor's state) goes into extra.pkl and comes back from load_checkpoint.
        """
        final = folder / "checkpoint"
        tmp = folder / "checkpoint.tmp"
        comm = self.comm
        if comm.rank == 0:
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.mkdir(parents=True)
        comm.Barrier()
        # values by node, with the node coordinates: the mesh partition may differ between runs
        arrays = {name: vec.array_r.reshape(-1, 2).copy() for name, vec in self.scheme.state_vectors().items()}
        arrays["_coordinates"] = self._owned_node_coordinates()
        np.savez(tmp / f"rank{comm.rank}.npz", **arrays)
        comm.Barrier()
        if comm.rank == 0:
            st = dataclasses.asdict(self.state)
            st["lam"] = self.state.lam.tolist()
            st["g"] = self.state.g.tolist()
            meta = {"scene_digest": self.scene.digest(exclude=["output", "time.end"]),
                    "mesh_key": self.mesh_parameters.key(), "ranks": comm.size, "state": st,
                    "warnings": self.warnings, "timers": self.timers, "energy_initial": self.energy_initial}
            (tmp / "meta.json").write_text(json.dumps(meta))
            with open(tmp / "extra.pkl", "wb") as fh:
                pickle.dump(extra or {}, fh)
            old = folder / "checkpoint.old"
            shutil.rmtree(old, ignore_errors=True)
            if final.exists():
                os.replace(final, old)
            os.replace(tmp, final)
            shutil.rmtree(old, ignore_errors=True)
        comm.Barrier()

    def _owned_node_coordinates(self) -> np.ndarray:
        n = self.V.dofmap.index_map.size_local
        return np.ascontiguousarray(self.V.tabulate_dof_coordinates()[:n, :2])

    def load_checkpoint(self, folder: Path) -> dict:
        """Restore the state written by save_checkpoint; refuse a different scene, mesh or rank count.

        Returns the `extra` dict that was saved with it (on rank 0; empty elsewhere)."""
        path = folder / "checkpoint"
        meta = json.loads((path / "meta.json").read_text())
        digest = self.scene.digest(exclude=["output", "time.end"])
        problems = []
        if meta["scene_digest"] != digest:
            problems.append("the scene differs from the one the checkpoint was written with")
        if meta["mesh_key"] != self.mesh_parameters.key():
            problems.append(f"the mesh differs (checkpoint {meta['mesh_key']}, now {self.mesh_parameters.key()})")
        if meta["ranks"] != self.comm.size:
            problems.append(f"the checkpoint was written by {meta['ranks']} ranks, this run has {self.comm.size}")
        if problems:
            raise CheckpointError(f"cannot resume from {path}: " + "; ".join(problems))
        # every rank reads all rank files and picks its own nodes by their coordinates (the same floats: both
        # runs read the same mesh file)
        parts = [np.load(path / f"rank{r}.npz") for r in range(meta["ranks"])]
        keys = np.concatenate([p["_coordinates"] for p in parts]).view(np.complex128).ravel()
        order = np.argsort(keys)
        mine = self._owned_node_coordinates().view(np.complex128).ravel()
        pos = np.searchsorted(keys[order], mine)
        pos = np.minimum(pos, len(keys) - 1)
        if not np.array_equal(keys[order][pos], mine):
            raise CheckpointError(f"cannot resume from {path}: its nodes are not those of this mesh")
        rows = order[pos]
        for name, vec in self.scheme.state_vectors().items():
            vec.array[:] = np.concatenate([p[name] for p in parts])[rows].ravel()
        st = meta["state"]
        st["lam"] = np.array(st["lam"])
        st["g"] = np.array(st["g"])
        st["history"] = [tuple(r) for r in st["history"]]
        st["last_positive"] = tuple(st["last_positive"]) if st["last_positive"] else None
        self.state = LoopState(**st)
        self.warnings[:] = meta["warnings"]
        self.energy_initial = meta["energy_initial"]
        for key in ("mesh", "assembly", "contact_setup", "time_loop", "output", "lcp"):
            self.timers[key] = meta["timers"].get(key, 0.0) + (self.timers[key] if key != "time_loop" else 0.0)
        extra = {}
        if self.comm.rank == 0 and (path / "extra.pkl").exists():
            with open(path / "extra.pkl", "rb") as fh:
                extra = pickle.load(fh)
        return extra

    # ------------------------------------------------------------------------------------------ results
    def contact_time(self) -> float | None:
        """Time from first contact (t = 0) to the release, with the last force interval extrapolated to zero
        linearly in F^(2/3) (Hertz: F ~ delta^(3/2), delta linear in t at release)."""
        lp = self.state.last_positive
        if lp is None or self.state.separated_at is None:
            return None
        t0, f0, t1, f1 = lp
        a0, a1 = f0 ** (2 / 3), f1 ** (2 / 3)
        if a0 <= a1:  # force not decreasing: no extrapolation
            return t1
        return t1 + min(self.plan.dt, a1 * (t1 - t0) / (a0 - a1))

    def summary(self) -> dict:
        """The run's numbers for summary.json (SI units)."""
        r = self.state
        # post-run warnings: the peak strain, from the measured indentation through Hertz (p0 / E* =
        # 2 a / (pi R), a = sqrt(R delta)); beyond 0.1 the neglected quadratic part of the strain is 5 % of it
        delta = max(r.max_indentation, 0.0)
        strain = 2.0 / math.pi * math.sqrt(delta / self.scene.ball.radius)
        if strain > 0.1:
            text = (f"peak strain about {strain:.2f} (2 a / (pi R) with a = sqrt(R delta) = "
                    f"{math.sqrt(self.scene.ball.radius * delta):.3e} m from the measured maximum indentation "
                    f"{delta:.3e} m): beyond 0.1, small-strain (linear) elasticity no longer holds and the "
                    "results are qualitative")
            if text not in self.warnings:
                self.warnings.append(text)
                log.warning("warning: %s", text)
        E_final = self._energies()[0]
        rebound = self.mz.dot(self.scheme.v) / self.mass
        v0 = self.plan.impact_speed
        separated = r.separated_at is not None
        out = {
            "contact_time": self.contact_time(),
            "max_contact_force": r.max_force,
            "max_contact_force_time": r.max_force_time,
            "max_contact_radius": r.max_radius,
            "max_indentation": r.max_indentation,
            "rebound_speed": rebound if separated else None,
            "restitution": (rebound / v0) if (separated and v0 > 0) else None,
            "impact_speed": v0,
            "energy_initial": self.energy_initial,
            "energy_final": E_final,
            "energy_max_rel_increase": r.max_rel_increase,
            "energy_dissipated_viscous": r.dissipated,
            "energy_contact_work": r.contact_work,
            "max_penetration": r.max_penetration,
            "worst_lcp_residual": r.worst_lcp_residual,
            "worst_ksp_residual": r.worst_ksp_residual,
            "hertz": self.plan.hertz,
            "mass": self.mass,
            "ndofs": self.ndofs,
            "ncandidates": self.cand.n,
            "nsteps": r.k,
            "dt": self.plan.dt,
            "dt_over_cfl": self.plan.dt / self.plan.cfl_step,
            "final_time": r.t,
            "end_reason": r.end_reason,
            "scheme": self.scheme.name,
            "contact_solver": self.lcp.name if not hasattr(self.lcp, "type") else f"tao/{self.lcp.type}",
            "ksp": f"{self.ksp.getType()}/{self.ksp.getPC().getType()}",
            "ksp_iterations": r.ksp_iterations,
            "delassus_ksp_iterations": self.delassus_iterations,
            "lcp_solves": r.lcp_solves,
            "lcp_iterations": r.lcp_iterations,
            "ranks": self.comm.size,
            "mesh_key": self.mesh_parameters.key(),
            "mesh_generated": bool(self.mesh_generated),
            "refine_radius": self.plan.refine_radius,
            "candidate_radius": self.plan.candidate_radius,
            "warnings": self.warnings,
        }
        return out

    def destroy(self) -> None:
        """Free the PETSc objects. Collective."""
        self.lcp.destroy()
        self.ksp.destroy()
        if self._S_aij is not None:
            self._S_aij.destroy()
        self.scheme.destroy()
        for obj in (self.K, self.D, self._mass_mat, self.f, self.ez, self.mz, self.y):
            if obj is not None:
                obj.destroy()
