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

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from . import operators as ops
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


class InstabilityError(RuntimeError):
    """The run left its scheme's energy bound or failed its contact certificate; no summary is valid."""


@dataclass
class StepReport:
    """What one time step produced (SI units)."""

    step: int
    time: float
    contact_force: float  # N, total
    contact_nodes: int
    in_contact: bool
    separated: bool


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
    a_ref = max(a_ref, 2.0 * scene.mesh.size_contact)
    cand = min(scene.contact.candidate_factor * a_ref, 0.9 * b.radius)
    refine = scene.mesh.refine_radius
    if refine is None:
        refine = min(max(2.0 * a_ref, 8.0 * scene.mesh.size_contact), b.radius / 2)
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
    return RunPlan(v, hertz, a_ref, cand, refine, dt, cfl_step, end, max_end, margin, history_every, warnings)


class ImpactSimulation:
    """A ball striking the rigid floor z = -R (thesis ch. 2-4). Collective on comm."""

    def __init__(self, scene, comm: MPI.Comm = MPI.COMM_WORLD):
        self.scene = scene
        self.comm = comm
        self.timers = {"mesh": 0.0, "assembly": 0.0, "contact_setup": 0.0, "time_loop": 0.0, "output": 0.0,
                       "lcp": 0.0}
        self.plan = plan_run(scene)
        self.warnings = list(self.plan.warnings)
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
        self.Y, self.W, self.delassus_iterations = delassus_responses(self.ksp, self.scheme.S, self.cand)
        self.A = self.scheme.c * self.W  # LCP matrix Mc (eq. 2.25), m/N
        cc = sc.contact
        self.lcp = make_lcp(cc.solver, self.A, cc.tol, cc.max_it, cc.tao_type)
        self.y = K.createVecRight()
        self.weights = self.cand.gather(ops.boundary_weights(V, self.facet_tags).array).copy()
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
        (or PETSC_OPTIONS) override them. Direct factorisations use MUMPS in parallel.
        """
        cfg = self.scene.solver
        ksp = PETSc.KSP().create(self.comm)
        ksp.setOptionsPrefix("step_")
        self._S_aij = None
        if cfg.pc_type in ("gamg", "cholesky", "icc"):  # these need the point (AIJ) format
            S.setOption(PETSc.Mat.Option.SYMMETRIC, True)
            self._S_aij = S = S.convert("aij", PETSc.Mat())
        ksp.setOperators(S)
        ksp.setType(cfg.ksp_type)
        ksp.getPC().setType(cfg.pc_type)
        if cfg.pc_type in ("cholesky", "lu") and self.comm.size > 1:
            ksp.getPC().setFactorSolverType("mumps")
        ksp.setTolerances(rtol=cfg.rtol, atol=cfg.atol, max_it=cfg.max_it)
        if cfg.pc_type in ("lu", "cholesky") and self.comm.size == 1:
            ksp.getPC().setFactorOrdering("nd")  # nested dissection: the least fill here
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
    def steps(self):
        """Advance to the end of the run, yielding a StepReport after every step. Collective."""
        sc, plan = self.scene, self.plan
        s, cand, lcp = self.scheme, self.cand, self.lcp
        h = plan.dt
        n = cand.n
        lam = np.zeros(n)
        lam_new = np.zeros(n)
        g = cand.phi0.copy()
        self.contact_forces, self.gaps = lam, g
        s.start()
        q = np.zeros(n)
        g_new = np.zeros(n)
        Ylocal = self.Y
        y = self.y
        E0 = self.energy_initial
        # energies are judged relative to the initial energy, or for a ball at rest to m g size_contact
        e_scale = E0 if E0 > 0 else self.mass * max(sc.gravity, 1e-30) * sc.mesh.size_contact
        tol_e = sc.contact.energy_tolerance
        every = sc.output.history_every or plan.history_every
        rows = []
        self.history = rows
        contact_work = 0.0
        dissipated = 0.0
        max_pen = 0.0
        max_force = 0.0
        max_force_time = 0.0
        max_radius = 0.0
        max_indent = 0.0
        max_rel_increase = 0.0
        worst_residual = 0.0
        worst_ksp_residual = 0.0
        had_contact = False
        last_positive = None  # (t_prev, F_prev, t, F) of the last step with force
        separated_at = None
        end = plan.end
        max_steps = sc.time.max_steps
        ksp_total = 0
        lcp_total = 0
        lcp_solves = 0
        u_cm = 0.0
        spacing = np.diff(cand.r)
        radius_edge = np.append(cand.r[:-1] + 0.5 * spacing, cand.r[-1])
        prev_force = 0.0
        t_loop = time.perf_counter()
        k = 0
        t = 0.0
        self.end_reason = "end time"
        while True:
            if end is not None and t >= end * (1 - 1e-12):
                break
            if end is None and t >= plan.max_end:
                self.warnings.append(f"the ball had not separated from the floor after {t:.4e} s "
                                     f"({plan.max_end / plan.hertz['contact_time']:.1f} Hertz contact times)")
                self.end_reason = "no separation"
                break
            if k >= max_steps:
                self.warnings.append(f"stopped at time.max_steps = {max_steps} before the end")
                self.end_reason = "max_steps"
                break
            k += 1
            t = k * h
            u_free = s.free_step(self.ksp)
            reason = self.ksp.getConvergedReason()
            if reason <= 0:
                check_ksp(self.ksp, f"step {k} (t = {t:.4e} s)")
            its = self.ksp.getIterationNumber()
            ksp_total += its
            worst_ksp_residual = max(worst_ksp_residual, self.ksp.getResidualNorm())
            cand.gaps(u_free.array, out=q)
            if not np.isfinite(q).all():
                raise InstabilityError(f"{s.name} scheme: NaN/Inf in the displacement at step {k} "
                                       f"(t = {t:.4e} s); try a smaller time.dt or contact.scheme")
            lcp_its = 0
            residual = 0.0
            if q.min() > 0.0 and not lam.any():
                lam_new[:] = 0.0  # no candidate can touch and no force was active: no LCP
                g_new[:] = q
            else:
                t_l = time.perf_counter()
                lam_new[:] = lam
                res = lcp.solve(q, lam_new)
                lcp_its, residual = res.iterations, res.residual
                np.dot(self.A, lam_new, out=g_new)
                g_new += q
                self.timers["lcp"] += time.perf_counter() - t_l
                lcp_total += lcp_its
                lcp_solves += 1
            active = np.flatnonzero(lam_new > 0.0)
            if active.size:
                y.array[:] = Ylocal[:, active] @ lam_new[active]
                s.correct(y)
            else:
                s.correct(None)
            contact_work += s.contact_work(lam, lam_new, g, g_new)
            dissipated += s.viscous_power_step(s.u_old)
            force = float(lam_new.sum())
            if active.size:
                had_contact = True
                if active[-1] == n - 1:
                    raise ContactError(
                        f"the contact reached the edge of the candidate set (r = {cand.r[-1]:.4e} m) at step {k} "
                        f"(t = {t:.4e} s): contact forces would be lost. Raise contact.candidate_factor "
                        f"(now {sc.contact.candidate_factor})")
                radius = float(radius_edge[active[-1]])
                max_radius = max(max_radius, radius)
                if force > max_force:
                    max_force, max_force_time = force, t
            else:
                radius = 0.0
            pen = max(0.0, -float(g_new.min()))
            max_pen = max(max_pen, pen)
            worst_residual = max(worst_residual, residual)
            if pen > 1e-3 * sc.mesh.size_contact:
                raise InstabilityError(
                    f"{s.name} scheme: contact certificate failed at step {k} (t = {t:.4e} s): penetration "
                    f"{pen:.3e} m; the LCP did not hold the nodes above the floor. Try a smaller time.dt, "
                    "a tighter contact.tol or another contact.solver")
            lam, lam_new = lam_new, lam
            g, g_new = g_new, g
            self.contact_forces, self.gaps = lam, g  # current nodal forces (N) and gaps (m), for monitors

            u_cm = self.mz.dot(s.u) / self.mass
            max_indent = max(max_indent, -u_cm)
            if force > 0.0:
                last_positive = (t - h, prev_force, t, force) if k > 1 else (0.0, 0.0, t, force)
            prev_force = force
            separated = False
            if had_contact and force == 0.0:
                v_cm = self.mz.dot(s.v) / self.mass
                if v_cm > 0.0:
                    separated = True
                    if separated_at is None:
                        separated_at = t
                        if end is None:
                            end = t + plan.margin
            elif force > 0.0 and separated_at is not None:
                separated_at = None  # contact resumed
                if sc.time.end is None:
                    end = None

            if k % every == 0 or separated_at == t:
                E, kin, el = self._energies()
                rel = (E - E0) / e_scale
                max_rel_increase = max(max_rel_increase, rel)
                ledger = (E + dissipated - contact_work - E0) / e_scale
                cert = certificate(lam, g, residual)
                rows.append((t, force, int(active.size), radius, kin, el, dissipated, contact_work, E, ledger,
                             self.mz.dot(s.v) / self.mass, -u_cm, cert.min_gap, cert.min_force,
                             cert.max_complementarity, residual, lcp_its, its))
                if rel > tol_e:
                    raise InstabilityError(
                        f"{s.name} scheme: energy grew by {rel:.3e} of the initial energy at step {k} "
                        f"(t = {t:.4e} s, dt = {h:.3e} s = {h / plan.cfl_step:.3g} h/c_L), beyond "
                        f"contact.energy_tolerance = {tol_e:g}. Likely cure: a smaller time.dt, or "
                        "contact.scheme = 'redistributed'")
            yield StepReport(k, t, force, int(active.size), bool(active.size), separated)

        self.timers["time_loop"] = time.perf_counter() - t_loop - self.timers.get("output_in_loop", 0.0)
        self.nsteps = k
        self.final_time = t
        self.results = dict(
            max_contact_force=max_force, max_force_time=max_force_time, max_contact_radius=max_radius,
            max_indentation=max_indent, max_penetration=max_pen, energy_max_rel_increase=max_rel_increase,
            contact_work=contact_work, dissipated=dissipated, worst_lcp_residual=worst_residual,
            worst_ksp_residual=worst_ksp_residual, ksp_iterations=ksp_total, lcp_iterations=lcp_total,
            lcp_solves=lcp_solves, last_positive=last_positive, separated_at=separated_at,
            had_contact=had_contact,
        )

    # ------------------------------------------------------------------------------------------ results
    def contact_time(self) -> float | None:
        """Time from first contact (t = 0) to the release, with the last force interval extrapolated to zero
        linearly in F^(2/3) (Hertz: F ~ delta^(3/2), delta linear in t at release)."""
        lp = self.results["last_positive"]
        if lp is None or self.results["separated_at"] is None:
            return None
        t0, f0, t1, f1 = lp
        a0, a1 = f0 ** (2 / 3), f1 ** (2 / 3)
        if a0 <= a1:  # force not decreasing: no extrapolation
            return t1
        return t1 + min(self.plan.dt, a1 * (t1 - t0) / (a0 - a1))

    def summary(self) -> dict:
        """The run's numbers for summary.json (SI units)."""
        r = self.results
        E_final = self._energies()[0]
        rebound = self.mz.dot(self.scheme.v) / self.mass
        v0 = self.plan.impact_speed
        out = {
            "contact_time": self.contact_time(),
            "max_contact_force": r["max_contact_force"],
            "max_contact_force_time": r["max_force_time"],
            "max_contact_radius": r["max_contact_radius"],
            "max_indentation": r["max_indentation"],
            "rebound_speed": rebound if r["separated_at"] is not None else None,
            "restitution": (rebound / v0) if (r["separated_at"] is not None and v0 > 0) else None,
            "impact_speed": v0,
            "energy_initial": self.energy_initial,
            "energy_final": E_final,
            "energy_max_rel_increase": r["energy_max_rel_increase"],
            "energy_dissipated_viscous": r["dissipated"],
            "energy_contact_work": r["contact_work"],
            "max_penetration": r["max_penetration"],
            "worst_lcp_residual": r["worst_lcp_residual"],
            "worst_ksp_residual": r["worst_ksp_residual"],
            "hertz": self.plan.hertz,
            "mass": self.mass,
            "ndofs": self.ndofs,
            "ncandidates": self.cand.n,
            "nsteps": self.nsteps,
            "dt": self.plan.dt,
            "dt_over_cfl": self.plan.dt / self.plan.cfl_step,
            "final_time": self.final_time,
            "end_reason": self.end_reason,
            "scheme": self.scheme.name,
            "contact_solver": self.lcp.name if not hasattr(self.lcp, "type") else f"tao/{self.lcp.type}",
            "ksp": f"{self.ksp.getType()}/{self.ksp.getPC().getType()}",
            "ksp_iterations": r["ksp_iterations"],
            "delassus_ksp_iterations": self.delassus_iterations,
            "lcp_solves": r["lcp_solves"],
            "lcp_iterations": r["lcp_iterations"],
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
