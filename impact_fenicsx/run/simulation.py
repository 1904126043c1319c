"""The impact run: the model wired to its step solver and ledger, and the time loop as a generator.

    sim = ImpactSimulation(scene)
    for report in sim.steps():      # one StepReport per time step
        ...
    summary = sim.summary()
    sim.destroy()

Data flows one way: scene -> plan -> model (bodies, contact pair) -> step solver -> StepReport -> monitors and
outputs (run/runner.py). Collective on the communicator throughout; every reduced number is identical on all
ranks, so all ranks take the same branches. Units are SI.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI

from ..contact import ContactError
from ..contact.lcp import certificate
from ..energy import EnergyLedger
from ..errors import InstabilityError
from ..geometry.kinematics import mirror_images
from ..solve.ksp import OptionsScope
from ..solve.linear import LinearStep
from ..solve.newton import NewtonStep
from .model import (
    build_ball,
    build_ball_3d,
    build_contact,
    build_contact_3d,
    build_floor,
    rigid_motion,
    rigid_translation,
)
from .plan import plan_run
from .timing import Timers

log = logging.getLogger(__name__)

#: history.csv: one row every plan.history_every steps (and at separation).
HISTORY_COLUMNS = (
    "time", "contact_force", "contact_nodes", "contact_radius", "kinetic_energy", "elastic_energy",
    "dissipated_energy", "contact_work", "total_energy", "ledger_residual", "mean_vertical_velocity",
    "indentation", "min_gap", "min_force", "max_complementarity", "lcp_residual", "lcp_iterations",
    "ksp_iterations",
)


@dataclass
class StepReport:
    """What one time step produced (SI units): what monitors and outputs read, and nothing else."""

    step: int
    time: float  # s
    contact_force: float  # N, total upward force on the ball
    contact_nodes: int
    contact_radius: float  # m
    separated: bool
    forces: np.ndarray  # N, nodal contact forces in candidate order (a view: copy to keep)
    gaps: np.ndarray  # m, gaps in candidate order (a view)
    energies: dict | None = None  # J, the ledger's terms, at history rows only
    # friction (contact.friction > 0; None otherwise): per candidate whether it sticks (bool) and its friction
    # force on the ball (N: (n, 2), x, y, of the modelled part in 3D; (n, 1), r, the whole ring, axisymmetric), as
    # the step's active set settled them (views: copy to keep)
    stick: np.ndarray | None = None
    tangential_forces: np.ndarray | None = None


@dataclass
class LoopState:
    """Everything the time loop accumulates (SI units); saved whole in a checkpoint."""

    lam: np.ndarray  # nodal contact forces, N
    g: np.ndarray  # gaps, m
    end: float | None  # end time, s (None until the ball separates, when time.end is not given)
    k: int = 0
    t: float = 0.0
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
    newton_iterations: int = 0
    end_reason: str = "end time"
    history: list = field(default_factory=list)
    # the impact under way (ball.impacts > 1 sends the ball back after each separation)
    impact_start: float = 0.0  # s
    cm_start: float = 0.0  # m, vertical displacement of the centre of mass when the impact started
    plastic_start: float = 0.0  # J, plastic work before the impact
    floor_plastic_start: float = 0.0  # J, the floor's
    dent_sum: float = 0.0  # m s, time integral of (u_z at the pole - u_cm) after separation
    dent_sq: float = 0.0  # m^2 s
    dent_time: float = 0.0  # s
    floor_dent_sum: float = 0.0  # m s, time integral of -u_z of the floor's top face on the axis
    impacts: list = field(default_factory=list)  # the records of the finished impacts
    # friction: the whole ball's tangential impulse so far (N s, vector; 0 axisymmetric) and the contact state the
    # step's active set starts from (per candidate: whether it sticks, its friction force x, y (3D) or r in N)
    tangential_impulse: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    stick: list = field(default_factory=list)
    friction_forces: list = field(default_factory=list)
    friction_uzawa_steps: int = 0  # the steps so far whose friction needed the Tresca projection (summary)


class _OutsideNodes:
    """The 3D contact certificate beyond the candidate set: the ball's surface nodes that are not candidates
    must stay above the floor (a node outside the set that reached it would carry no force). Collective."""

    def __init__(self, ball, cand):
        from dolfinx import fem

        from ..geometry.mesh3d import Tag3D

        V = ball.V
        bs = V.dofmap.index_map_bs
        dofs = fem.locate_dofs_topological(V.sub(ball.kin.vertical), V.mesh.topology.dim - 1,
                                           ball.facet_tags.find(Tag3D.SURFACE))
        n_owned = V.dofmap.index_map.size_local * bs
        dofs = np.setdiff1d(dofs[dofs < n_owned], cand.local_dofs).astype(np.int32)
        self.dofs = dofs
        self.z = V.tabulate_dof_coordinates()[dofs // bs, 2] if dofs.size else np.zeros(0)
        self.comm = V.mesh.comm

    def check(self, ball, k: int, t: float, scene) -> None:
        floor = -scene.ball.radius
        local = float((self.z + ball.scheme.u.array_r[self.dofs]).min(initial=np.inf)) - floor
        lowest = self.comm.allreduce(local, op=MPI.MIN)
        if lowest < 0.0:
            raise ContactError(
                f"a surface node outside the contact candidates reached the floor at step {k} (t = {t:.4e} s, "
                f"{-lowest:.3e} m below it): the contact outgrew the candidate cap. Raise "
                f"contact.candidate_factor (now {scene.contact.candidate_factor})")


class ImpactSimulation:
    """A ball striking the floor (thesis ch. 2-4). Collective on comm.

    Args:
        scene: the validated Scene; comm: the communicator of the run; timers: the run's Timers (a new one
        if None); scope: the OptionsScope recording the PETSc options set for this run (a new one if None;
        cleared by destroy() then); build: build the model now (and free what was built if that fails). The
        runner passes False and calls build() itself, so that a failure on one rank reaches its safety net
        (impact_fenicsx/parallel.py) before any collective clean-up.
    """

    def __init__(self, scene, comm: MPI.Comm = MPI.COMM_WORLD, timers: Timers | None = None,
                 scope: OptionsScope | None = None, build: bool = True):
        self.scene = scene
        self.comm = comm
        self.timers = timers if timers is not None else Timers()
        self._own_scope = scope is None
        self.scope = scope if scope is not None else OptionsScope()
        self.plan = plan_run(scene)
        self.warnings = list(self.plan.warnings)
        self.state: LoopState | None = None
        self.bodies = []
        self.solver = None
        if build:
            try:
                self.build()
            except BaseException:
                self.destroy()
                raise

    def build(self) -> None:
        """Build the model, the step solver and the ledger. Collective; on failure, destroy() frees what was
        built."""
        sc, plan, comm = self.scene, self.plan, self.comm
        self.kinematics, self.symmetry = sc.kinematics, sc.symmetry
        # the 3D model may be a half or a quarter of the ball: forces, energies and mass are the whole ball's
        self.copies = sc.symmetry_copies
        build = build_ball_3d if self.kinematics == "3d" else build_ball
        ball, self.cand, self.mesh_parameters, self.mesh_generated = build(sc, plan, comm, self.timers,
                                                                            self.bodies.append)
        self.ball = ball
        self.floor = floor_surface = None
        if sc.floor.deformable:
            self.floor, floor_surface, self.floor_mesh_parameters = build_floor(sc, plan, comm, self.timers,
                                                                                self.cand, self.bodies.append)
        if self.kinematics == "3d":
            self.pair, self.weights = build_contact_3d(sc, ball, self.cand, self.timers)
        else:
            self.pair, self.weights = build_contact(sc, ball, self.cand, self.timers, floor_surface)
        linear = all(b.material.linear for b in self.bodies)
        self.newton = sc.solver.step == "newton" or (sc.solver.step == "auto" and not linear)
        # the active-set step: the 3D model (not the Newton step's j2 ball), and the axisymmetric elastic ball with
        # Coulomb friction on the rigid plane (config/scene.py refuses the rest); frictionless axisymmetric runs
        # keep the linear or Newton step
        self.active_set = not self.newton and (self.kinematics == "3d" or sc.contact.friction > 0.0)
        with self.timers.phase("contact_setup"):
            if self.active_set:
                from ..solve.active_set import ActiveSetStep

                given = sc._raw.get("solver", {}) if isinstance(sc._raw, dict) else {}
                defaults = tuple(k for k in ("ksp_type", "pc_type", "rtol") if k not in given)
                self.solver = ActiveSetStep(self.bodies, self.pair, sc.contact, sc.solver, comm, self.scope,
                                            self.timers, defaults)
                if self.kinematics == "3d":
                    self._outside = _OutsideNodes(ball, self.cand)
                self.solver.pair_weights = self.weights
            elif self.newton:
                self.solver = NewtonStep(self.bodies, self.pair, sc, comm, self.scope, self.timers)
                self.solver.set_force_scale(plan.hertz["max_contact_force"] if plan.hertz
                                            else ball.mass * max(sc.gravity, 1e-30))
                if self.kinematics == "3d":  # the 3D j2 ball: its contact certificate as the active set's
                    self._outside = _OutsideNodes(ball, self.cand)
                    self.solver.pair_weights = self.weights
            else:
                self.solver = LinearStep(self.bodies, self.pair, sc, comm, self.scope, self.timers)
        side = self.pair.sides[0]
        self.force_weights = side.force_weights() * self.copies  # total upward force = force_weights . lambda
        # what monitors read as nodal forces (N): the LCP unknowns, or for the consistent operator the
        # pressures times the lumped areas
        self._force_scale = None if side.lumped else self.weights
        self.ndofs = sum(b.ndofs for b in self.bodies)
        self.mass = ball.mass * self.copies
        self.plastic = any(b.plastic is not None for b in self.bodies)
        self.ball_plastic = ball.plastic is not None
        self.floor_plastic = self.floor is not None and self.floor.plastic is not None
        dissipated = ("viscous",) + (("plastic",) if self.ball_plastic else ()) \
            + (("floor_plastic",) if self.floor_plastic else ()) \
            + (("absorbed",) if self.floor is not None and self.floor.dashpots is not None else ())
        self.friction = sc.contact.friction > 0.0
        if self.friction:
            dissipated += ("friction",)
        works = ("contact_work", "relaunch_work") if sc.ball.impacts > 1 else ("contact_work",)
        terms = {"kinetic": ball.kinetic_energy, "elastic": ball.elastic_energy, "potential": ball.potential_energy}
        if self.copies != 1:  # the ledger is the whole ball's
            terms = {k: (lambda f=f, c=self.copies: c * f()) for k, f in terms.items()}
        if self.floor is not None:
            terms.update({"floor_kinetic": self.floor.kinetic_energy, "floor_elastic": self.floor.elastic_energy})
        self.ledger = EnergyLedger(terms, dissipated, works)
        self.history_columns = HISTORY_COLUMNS + (("plastic_work",) if self.ball_plastic else ()) \
            + (("floor_plastic_work",) if self.floor_plastic else ()) \
            + (("newton_iterations",) if self.newton else ()) \
            + (("floor_kinetic_energy", "floor_elastic_energy") if self.floor is not None else ()) \
            + (("absorbed_energy",) if "absorbed" in dissipated else ()) \
            + (("tangential_force", "friction_work", "stick_fraction") if self.friction else ()) \
            + (("stick_radius",) if self.friction and self.kinematics != "3d" else ())
        # initial state: rigid translation towards the floor, touching it at the south pole
        if self.kinematics == "3d":
            rigid_motion(ball, np.array([sc.tangential_speed, 0.0, -plan.impact_speed]), np.array(sc.ball.spin),
                         self.symmetry)
        else:
            rigid_translation(ball, plan.impact_speed)
        # energies are judged relative to the initial energy, or for a ball at rest to m g size_contact
        self.energy_initial = self.ledger.start(self.mass * max(sc.gravity, 1e-30) * sc.mesh.size_contact)

    # -- views kept for tests and tools -----------------------------------------------------------------
    @property
    def scheme(self):
        """The ball's time scheme (its u and v)."""
        return self.ball.scheme

    @property
    def V(self):
        return self.ball.V

    @property
    def msh(self):
        return self.ball.msh

    @property
    def A(self) -> np.ndarray:
        """The LCP matrix of the linear step (m/N)."""
        return self.solver.A

    @property
    def W(self) -> np.ndarray:
        return self.solver.W

    @property
    def history(self) -> list[tuple]:
        """The history rows so far (history_columns)."""
        return self.state.history if self.state is not None else []

    # -- the time loop ----------------------------------------------------------------------------------
    def _new_state(self) -> LoopState:
        return LoopState(lam=np.zeros(self.pair.n), g=self.pair.phi0.copy(), end=self.plan.end)

    def start(self) -> None:
        """Create the loop state of a new run (a resumed run has it from its checkpoint)."""
        if self.state is None:
            self.state = self._new_state()
            for body in self.bodies:
                body.scheme.start()

    def steps(self):
        """Advance to the end of the run, yielding a StepReport after every step. Collective.

        Everything the loop accumulates lives in `self.state` (a LoopState) and the ledger, so a checkpoint
        can save it and a resumed run continues exactly where the interrupted one stopped. The time spent
        here (not in the consumer between steps) goes to the "time_loop" timer.
        """
        sc, plan, pair = self.scene, self.plan, self.pair
        self.start()
        st = self.state
        h = plan.dt
        n = pair.n
        ledger = self.ledger
        ball = self.ball
        tol_e = sc.contact.energy_tolerance
        every = plan.history_every
        max_steps = sc.time.max_steps
        radius_edge = pair.release_radii
        forces = np.zeros(n) if self._force_scale is not None else st.lam
        scheme_name = ball.scheme.name
        phi0_pole = pair.phi0[0]  # candidate 0 is the south pole, on the axis
        if self.active_set or (self.newton and self.kinematics == "3d"):
            self.solver.restore_contact_state(st.lam, st.stick, st.friction_forces)
            if self.friction:
                self.solver.uzawa_steps = st.friction_uzawa_steps
        images = mirror_images(self.symmetry)
        while True:
            t_step = time.perf_counter()
            t = st.t
            if st.end is not None and t >= st.end * (1 - 1e-12):
                if len(st.impacts) + 1 < sc.ball.impacts and sc.time.end is None:
                    self._relaunch()
                    continue
                break
            if st.end is None and t - st.impact_start >= plan.max_end:
                self.warnings.append(f"the ball had not separated from the floor after {t - st.impact_start:.4e} s "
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
            res = self.solver.advance(k, t, st.lam, st.g)
            lam_new, g_new = res.lam, res.gaps
            st.ksp_iterations += res.ksp_iterations
            st.worst_ksp_residual = max(st.worst_ksp_residual, res.ksp_residual)
            st.newton_iterations += res.newton_iterations
            if res.lcp_solved:
                st.lcp_iterations += res.lcp_iterations
                st.lcp_solves += 1
            active = np.flatnonzero(lam_new > 0.0)
            ledger.add("contact_work", self.copies * res.contact_work)
            for body in self.bodies:
                ledger.add(body.damping_term, self.copies * body.scheme.viscous_power_step(body.scheme.u_old))
            if self.ball_plastic:
                ledger.add("plastic", self.copies * res.plastic_work)
            if self.floor_plastic:
                ledger.add("floor_plastic", res.floor_plastic_work)
            if self.friction:
                ledger.add("friction", -self.copies * res.friction_work)
                if res.tangential_force is not None:
                    full = sum(R @ res.tangential_force for R in images)
                    st.tangential_impulse = [a + h * b for a, b in zip(st.tangential_impulse, full, strict=True)]
                    tangential = float(np.linalg.norm(full))
                else:
                    tangential = 0.0
                st.stick = self.solver.stick.tolist() if active.size else []
                st.friction_forces = self.solver.t_force.tolist() if active.size else []
                st.friction_uzawa_steps = int(self.solver.uzawa_steps)
            force = float(lam_new @ self.force_weights)
            if active.size and self.kinematics == "3d":
                st.had_contact = True
                # the contact radius of the patch's area (sum of the active nodes' lumped areas)
                radius = math.sqrt(self.copies * float(self.weights[active].sum()) / math.pi)
                st.max_radius = max(st.max_radius, radius)
                if force > st.max_force:
                    st.max_force, st.max_force_time = force, t
                self._outside.check(ball, k, t, sc)
            elif active.size:
                st.had_contact = True
                if active[-1] == n - 1:
                    raise ContactError(
                        f"the contact reached the edge of the candidate set (r = {pair.cand.r[-1]:.4e} m) at step "
                        f"{k} (t = {t:.4e} s): contact forces would be lost. Raise contact.candidate_factor "
                        f"(now {sc.contact.candidate_factor})")
                radius = float(radius_edge[active[-1]])
                st.max_radius = max(st.max_radius, radius)
                if force > st.max_force:
                    st.max_force, st.max_force_time = force, t
            else:
                radius = 0.0
            pen = max(0.0, -float(g_new.min()))
            st.max_penetration = max(st.max_penetration, pen)
            st.worst_lcp_residual = max(st.worst_lcp_residual, res.lcp_residual)
            if pen > 1e-3 * sc.mesh.size_contact:
                raise InstabilityError(
                    f"{scheme_name} scheme: contact certificate failed at step {k} (t = {t:.4e} s): penetration "
                    f"{pen:.3e} m; the LCP did not hold the nodes above the floor. Try a smaller time.dt, "
                    "a tighter contact.tol or another contact.solver")
            st.lam[:] = lam_new
            st.g[:] = g_new
            if self._force_scale is not None:
                np.multiply(st.lam, self._force_scale, out=forces)

            u_cm = ball.mean_vertical_displacement()
            indentation = st.cm_start - self._cm_position(u_cm)
            st.max_indentation = max(st.max_indentation, indentation)
            if force > 0.0:
                st.last_positive = (t - h, st.prev_force, t, force)
            st.prev_force = force
            separated = False
            if st.had_contact and force == 0.0:
                if self.approach_velocity() < 0.0:
                    separated = True
                    if st.separated_at is None:
                        st.separated_at = t
                        if st.end is None:
                            st.end = t + plan.margin
            elif force > 0.0 and st.separated_at is not None:
                st.separated_at = None  # contact resumed
                st.dent_sum = st.dent_sq = st.dent_time = st.floor_dent_sum = 0.0
                if sc.time.end is None:
                    st.end = None
            if separated and self.plastic:
                # the permanent flattening on the axis: the pole's height over the centre of mass, averaged
                # over the free flight after separation (the ball's vibration averages out); a free floor's
                # top on the axis likewise over its own centre of mass
                u_floor = self._floor_pole_displacement()
                dent = (st.g[0] - phi0_pole + u_floor) - u_cm
                st.dent_sum += dent * h
                st.dent_sq += dent * dent * h
                st.dent_time += h
                if self.floor is not None and sc.floor.support == "free":
                    u_floor -= self.floor.mean_vertical_displacement()
                st.floor_dent_sum -= u_floor * h

            energies = None
            if k % every == 0 or st.separated_at == t:
                energies = ledger.values()
                E = ledger.mechanical(energies)
                relaunched = ledger.accumulated.get("relaunch_work", 0.0)
                rel = (E - ledger.initial - relaunched) / ledger.scale
                st.max_rel_increase = max(st.max_rel_increase, rel)
                cert = certificate(st.lam, st.g, res.lcp_residual)
                row = (t, force, int(active.size), radius, energies["kinetic"], energies["elastic"],
                       ledger.accumulated["viscous"], ledger.accumulated["contact_work"], E,
                       ledger.residual(E), ball.mean_vertical_velocity(), indentation, cert.min_gap,
                       cert.min_force, cert.max_complementarity, res.lcp_residual,
                       res.lcp_iterations, res.ksp_iterations)
                if self.ball_plastic:
                    row += (ledger.accumulated["plastic"],)
                if self.floor_plastic:
                    row += (ledger.accumulated["floor_plastic"],)
                if self.newton:
                    row += (res.newton_iterations,)
                if self.floor is not None:
                    row += (energies["floor_kinetic"], energies["floor_elastic"])
                if "absorbed" in ledger.accumulated:
                    row += (ledger.accumulated["absorbed"],)
                if self.friction:
                    row += (tangential, ledger.accumulated["friction"], res.stick_fraction if active.size else 0.0)
                    if self.kinematics != "3d":
                        row += (self._stick_radius(lam_new, radius_edge),)
                st.history.append(row)
                if rel > tol_e:
                    raise InstabilityError(
                        f"{scheme_name} scheme: energy grew by {rel:.3e} of the initial energy at step {k} "
                        f"(t = {t:.4e} s, dt = {h:.3e} s = {h / plan.cfl_step:.3g} h/c_L), beyond "
                        f"contact.energy_tolerance = {tol_e:g}. Likely cure: a smaller time.dt, or "
                        "contact.scheme = 'redistributed'")
            self.timers.add("time_loop", time.perf_counter() - t_step)
            yield StepReport(k, t, force, int(active.size), radius, separated, forces, st.g, energies,
                             *((self.solver.stick, self.solver.t_force) if self.friction else (None, None)))

    def _stick_radius(self, lam: np.ndarray, radius_edge: np.ndarray) -> float:
        """The axisymmetric stick radius c (m): the outermost sticking contact node plus half a node spacing (the
        contact radius's rule, so that c = a when every loaded node sticks); 0 without a sticking node."""
        sticking = np.flatnonzero(self.solver.stick & (lam > 0.0))
        return float(radius_edge[sticking[-1]]) if sticking.size else 0.0

    def _relaunch(self) -> None:
        """Send the ball back at ball.speed for the next impact on the same spot, keeping its deformation,
        plastic strain, residual stresses and internal vibration: the rigid-body part of the velocity is
        replaced by -ball.speed e_z, and a rigid translation puts the lowest candidate back on the floor (no
        strain changes). The energy given (kinetic, and potential under gravity) is the ledger's
        relaunch work. Collective."""
        st, ball, sc = self.state, self.ball, self.scene
        st.impacts.append(self.impact_record())
        e_before = self.ledger.mechanical()
        v_cm = ball.mean_vertical_velocity()
        ball.scheme.v.axpy(-(v_cm + sc.ball.speed), ball.ez)
        g_min = float(st.g.min())
        ball.scheme.u.axpy(-g_min, ball.ez)
        st.g -= g_min
        self.ledger.add("relaunch_work", self.ledger.mechanical() - e_before)
        st.impact_start = st.t
        st.cm_start = self._cm_position()
        st.plastic_start = self.ledger.accumulated.get("plastic", 0.0)
        st.floor_plastic_start = self.ledger.accumulated.get("floor_plastic", 0.0)
        st.end = None
        st.had_contact = False
        st.separated_at = None
        st.last_positive = None
        st.prev_force = 0.0
        st.max_force = st.max_force_time = st.max_radius = st.max_indentation = 0.0
        st.dent_sum = st.dent_sq = st.dent_time = st.floor_dent_sum = 0.0

    def _cm_position(self, u_ball: float | None = None) -> float:
        """The ball's centre-of-mass displacement along z (m; `u_ball` if already computed), relative to the
        floor's when the floor moves as a whole (support "free"): the indentation is the approach of the two
        centres of mass since the impact began (for a clamped or absorbing floor, the ball's own: the floor's
        far field stays). Collective."""
        u = self.ball.mean_vertical_displacement() if u_ball is None else u_ball
        if self.floor is not None and self.scene.floor.support == "free":
            u -= self.floor.mean_vertical_displacement()
        return u

    def approach_velocity(self) -> float:
        """The ball's centre of mass velocity towards the floor, relative to the floor's (m/s; < 0: apart)."""
        v = -self.ball.mean_vertical_velocity()
        if self.floor is not None:
            v += self.floor.mean_vertical_velocity()
        return v

    def _floor_pole_displacement(self) -> float:
        """The vertical displacement of the floor's top face on the axis (m; 0 for the rigid floor)."""
        if self.floor is None:
            return 0.0
        surface = self.pair.sides[1]
        return float(surface.values_at(self.floor.scheme.u.array_r)[0])

    # -- results ----------------------------------------------------------------------------------------
    def contact_time(self) -> float | None:
        """Time from first contact (t = 0 of the impact) to the release, with the last force interval
        extrapolated to zero linearly in F^(2/3) (Hertz: F ~ delta^(3/2), delta linear in t at release)."""
        lp = self.state.last_positive
        if lp is None or self.state.separated_at is None:
            return None
        t0, f0, t1, f1 = lp
        a0, a1 = f0 ** (2 / 3), f1 ** (2 / 3)
        if a0 <= a1:  # force not decreasing: no extrapolation
            return t1 - self.state.impact_start
        return t1 + min(self.plan.dt, a1 * (t1 - t0) / (a0 - a1)) - self.state.impact_start

    def impact_record(self) -> dict:
        """The numbers of the impact under way (SI units): what summary.json gives per impact."""
        st = self.state
        separated = st.separated_at is not None
        rebound = self.ball.mean_vertical_velocity()
        v0 = self.plan.impact_speed if not st.impacts else self.scene.ball.speed
        rec = {
            "contact_time": self.contact_time(),
            "max_contact_force": st.max_force,
            "max_contact_force_time": st.max_force_time - st.impact_start,
            "max_contact_radius": st.max_radius,
            "max_indentation": st.max_indentation,
            "rebound_speed": rebound if separated else None,
            "restitution": (rebound / v0) if (separated and v0 > 0) else None,
        }
        if self.floor is not None:
            # a floor that moves (support "free"): the ball's rebound alone says little; Newton's restitution
            # compares the speeds of separation and approach, e = (v_ball' - v_floor') / v0 (floor at rest before)
            floor_v = self.floor.mean_vertical_velocity()
            rec["floor_velocity"] = floor_v if separated else None
            rec["restitution_relative"] = (rebound - floor_v) / v0 if (separated and v0 > 0) else None
        if self.floor_plastic:
            rec["floor_permanent_dent"] = st.floor_dent_sum / st.dent_time if st.dent_time > 0 else None
            rec["floor_plastic_dissipation"] = self.ledger.accumulated["floor_plastic"] - st.floor_plastic_start
        if self.ball_plastic:
            dent = st.dent_sum / st.dent_time if st.dent_time > 0 else None
            spread = math.sqrt(max(st.dent_sq / st.dent_time - dent * dent, 0.0)) if dent is not None else None
            rec.update({
                "plastic_dissipation": self.ledger.accumulated["plastic"] - st.plastic_start,
                "permanent_dent": dent,
                "permanent_dent_vibration": spread,
                "permanent_dent_window": st.dent_time,
            })
        return rec

    def _strain_warning(self) -> None:
        """The peak strain, from the measured indentation through Hertz (p0 / E* = 2 a / (pi R), a =
        sqrt(R delta)); beyond 0.1 the neglected quadratic part of the strain is 5 % of it."""
        delta = max(self.state.max_indentation, 0.0)
        strain = 2.0 / math.pi * math.sqrt(delta / self.scene.ball.radius)
        if strain > 0.1:
            text = (f"peak strain about {strain:.2f} (2 a / (pi R) with a = sqrt(R delta) = "
                    f"{math.sqrt(self.scene.ball.radius * delta):.3e} m from the measured maximum indentation "
                    f"{delta:.3e} m): beyond 0.1, small-strain (linear) elasticity no longer holds and the "
                    "results are qualitative")
            if text not in self.warnings:
                self.warnings.append(text)
                log.warning("warning: %s", text)

    def summary(self) -> dict:
        """The simulation's contribution to summary.json (SI units). Collective.

        The impact keys (contact time to restitution, and for a plastic ball the dent and the plastic work)
        describe the first impact; with ball.impacts > 1 `impacts` lists them per impact.
        """
        r = self.state
        self._strain_warning()
        values = self.ledger.values()
        E_final = values["kinetic"] + values["elastic"] + values["potential"]  # the ball's
        ball = self.ball
        records = [*r.impacts, self.impact_record()]
        first = records[0]
        out = {
            **{k: first[k] for k in ("contact_time", "max_contact_force", "max_contact_force_time",
                                     "max_contact_radius", "max_indentation", "rebound_speed", "restitution")},
            "impact_speed": self.plan.impact_speed,
            "energy_initial": self.energy_initial,
            "energy_final": E_final,
            "energy_max_rel_increase": r.max_rel_increase,
            "energy_dissipated_viscous": self.ledger.accumulated["viscous"],
            "energy_contact_work": self.ledger.accumulated["contact_work"],
            "max_penetration": r.max_penetration,
            "worst_lcp_residual": r.worst_lcp_residual,
            "worst_ksp_residual": r.worst_ksp_residual,
            "hertz": self.plan.hertz,
            "mass": self.mass,
            "ndofs": self.ndofs,
            "ncandidates": self.pair.n,
            "nsteps": r.k,
            "dt": self.plan.dt,
            "dt_over_cfl": self.plan.dt / self.plan.cfl_step,
            "final_time": r.t,
            "end_reason": r.end_reason,
            "scheme": ball.scheme.name,
            **self._solver_summary(),
            "ranks": self.comm.size,
            "mesh_key": self.mesh_parameters.key(),
            "mesh_generated": bool(self.mesh_generated),
            "refine_radius": self.plan.refine_radius,
            "candidate_radius": self.plan.candidate_radius,
        }
        out.update(self._kinematics_summary())
        if ball.plastic is not None:
            field = ball.plastic
            out.update({
                "model": self.scene.ball.model,
                "plastic_dissipation": first["plastic_dissipation"],
                "permanent_dent": first["permanent_dent"],
                "permanent_dent_vibration": first["permanent_dent_vibration"],
                "permanent_dent_window": first["permanent_dent_window"],
                "max_plastic_strain": field.max_plastic_strain(),
                "plastic_zone_volume": self.copies * field.plastic_zone_volume(),  # the whole ball's
                "energy_plastic": self.ledger.accumulated["plastic"],
            })
            if out["max_plastic_strain"] > 0.05:
                text = (f"the equivalent plastic strain reaches {out['max_plastic_strain']:.3f}: beyond about 0.05 "
                        "the small-strain model (no change of geometry, linear kinematics) is qualitative")
                if text not in self.warnings:
                    self.warnings.append(text)
                    log.warning("warning: %s", text)
        if self.floor is not None:
            out.update({
                "floor_model": self.scene.floor.model,
                "floor_support": self.scene.floor.support,
                "floor_ndofs": self.floor.ndofs,
                "floor_mass": self.floor.mass,
                "floor_energy_final": values["floor_kinetic"] + values["floor_elastic"],
                "floor_velocity": first["floor_velocity"],
                "restitution_relative": first["restitution_relative"],
            })
            if "absorbed" in self.ledger.accumulated:
                out["floor_energy_absorbed"] = self.ledger.accumulated["absorbed"]
            if self.floor_plastic:
                out["floor_permanent_dent"] = first["floor_permanent_dent"]
                out["floor_plastic_dissipation"] = first["floor_plastic_dissipation"]
                out["floor_max_plastic_strain"] = self.floor.plastic.max_plastic_strain()
                out["floor_plastic_zone_volume"] = self.floor.plastic.plastic_zone_volume()
        if self.scene.ball.impacts > 1:
            keys = ("restitution", "permanent_dent", "plastic_dissipation", "contact_time", "max_contact_force",
                    "max_indentation")
            out["impacts"] = [{k: rec.get(k) for k in keys if k in rec} for rec in records]
            out["energy_relaunch_work"] = self.ledger.accumulated["relaunch_work"]
        out["warnings"] = self.warnings
        return out

    def _kinematics_summary(self) -> dict:
        """The model (kinematics, symmetry, dofs) and the ball's rigid motion at the end (vectors, SI units):
        the centre of mass velocity and the angular velocity about the centre of mass. Collective."""
        out = {"kinematics": self.kinematics, "kinematics_reason": self.scene.kinematics_reason,
               "symmetry": self.symmetry, "dofs": self.ndofs}
        if self.kinematics == "3d":
            motion = self.ball.rigid_body_motion(self.symmetry)
            out["velocity_final"] = [float(c) for c in motion["velocity"]]
            out["angular_velocity_final"] = [float(c) for c in motion["angular_velocity"]]
            self._rotation_warning(float(np.linalg.norm(motion["angular_velocity"])))
            out.update(self._tangential_summary(motion))
        else:  # a body of revolution moves along its axis and does not turn
            out["velocity_final"] = [0.0, 0.0, float(self.ball.mean_vertical_velocity())]
            out["angular_velocity_final"] = [0.0, 0.0, 0.0]
            if self.friction:  # the 3D run's tangential keys: zero by symmetry (the radial forces of a ring cancel)
                inertia = np.zeros((3, 3))
                inertia[0, 0] = inertia[1, 1] = self._axisymmetric_inertia()
                out.update(self._tangential_summary({"velocity": np.array(out["velocity_final"]),
                                                     "angular_velocity": np.zeros(3), "inertia": inertia}))
        return out

    def _axisymmetric_inertia(self) -> float:
        """The moment of inertia about a diameter (kg m^2) of the ball of revolution with the model's own mass
        matrix: J = int rho (r^2 / 2 + z^2) dV = (M e_z) . f, f the vertical field r^2 / 2 + z^2 about the centre
        (the origin). Collective."""
        ball = self.ball
        n, bs = ball.V.dofmap.index_map.size_local, ball.kin.block_size
        x = ball.V.tabulate_dof_coordinates()[:n]
        mz = ball.mz.array_r.reshape(n, bs)[:, ball.kin.vertical]
        local = float(mz @ (0.5 * x[:, 0] ** 2 + x[:, 1] ** 2))
        return self.comm.allreduce(local, op=MPI.SUM)

    def _tangential_summary(self, motion: dict) -> dict:
        """The oblique impact's rebound (SI units, angles in degrees from the normal, positive along +x):

            e_t = v_x' / V_t,   rebound angle atan(v_x' / v_z'),
            contact point v_c = v + w x r_c with r_c = (0, 0, -R): v_cx = v_x - R w_y,
            rebound_angle_contact = atan(v_cx' / v_z') (Chung and Ooi 2011's recoil angle),
            psi = kappa v_cx / (mu V_n), kappa = 2 (1 - nu) / (2 - nu) (Maw, Barber and Fawcett 1976; psi1 before,
            psi2 after the impact, both over the incident normal speed V_n),

        with V_t = ball.speed sin(angle), V_n the normal impact speed. None where undefined (no tangential
        speed, no friction, no separation)."""
        sc = self.scene
        v, w, inertia = motion["velocity"], motion["angular_velocity"], motion["inertia"]
        R, mu = sc.ball.radius, sc.contact.friction
        V_t, V_n = sc.tangential_speed, self.plan.impact_speed
        w0 = np.asarray(sc.ball.spin, dtype=float)
        separated = self.state.separated_at is not None
        vc0 = V_t - R * w0[1]
        vc1 = float(v[0] - R * w[1])
        nu = sc.ball.poisson_ratio
        kappa = 2.0 * (1.0 - nu) / (2.0 - nu)
        usable = separated and V_n > 0.0
        out = {
            "inertia_ratio": float(inertia[1, 1]) / (self.mass * R**2),
            "restitution_tangential": float(v[0]) / V_t if (separated and V_t > 0.0) else None,
            "rebound_angle": math.degrees(math.atan2(float(v[0]), float(v[2]))) if separated else None,
            "rebound_angle_contact": math.degrees(math.atan2(vc1, float(v[2]))) if separated else None,
            "tangential_impulse": float(self.state.tangential_impulse[0]),
            "friction_dissipation": float(self.ledger.accumulated.get("friction", 0.0)),
            "psi1": kappa * vc0 / (mu * V_n) if (mu > 0.0 and V_n > 0.0) else None,
            "psi2": kappa * vc1 / (mu * V_n) if (mu > 0.0 and usable) else None,
        }
        if mu > 0.0:
            out["friction_uzawa_steps"] = int(self.solver.uzawa_steps)
        return out

    def _rotation_warning(self, spin: float) -> None:
        """Small-strain kinematics turn a body by u = theta (e x X), which is no rigid rotation: its exact strain
        is about theta^2 / 2, so the linear model moves the surface by up to R theta^2 / 2 against a true rotation
        (Bathe, Finite Element Procedures, sec. 6.2). Warn when that exceeds 1 % of the indentation; theta is the
        final spin times the run's time (the rotation of a spin kept over the whole run)."""
        theta = spin * self.state.t
        shape = 0.5 * self.scene.ball.radius * theta**2
        delta = max(self.state.max_indentation, self.scene.mesh.size_contact * 1e-3)
        if shape > 0.01 * delta:
            text = (f"the ball turns by about {theta:.3e} rad over the run ({spin:.4g} rad/s for "
                    f"{self.state.t:.3e} s): small-strain kinematics make its rotation a shear, off a rigid "
                    f"rotation by R theta^2 / 2 = {shape:.3e} m, {shape / delta:.1%} of the indentation "
                    f"{delta:.3e} m: beyond about 1 % the contact geometry of a spinning ball is off by that much")
            if text not in self.warnings:
                self.warnings.append(text)
                log.warning("warning: %s", text)

    def _solver_summary(self) -> dict:
        """What the step solver reports: its kind, KSP, LCP or Newton counts."""
        r = self.state
        if self.active_set:
            sv = self.solver
            return {
                "step_solver": "active_set",
                "contact_solver": "primal_dual_active_set",
                "ksp": f"{sv.ksp_type}/{sv.pc_type}",
                "ksp_iterations": r.ksp_iterations,
                "ksp_iterations_per_solve": sv.ksp_iterations / max(sv.solves, 1),
                "linear_solves": sv.solves,
                "pc_setup_wall_time": sv.pc_setup_time,
                "lcp_solves": r.lcp_solves,
                "lcp_iterations": r.lcp_iterations,
            }
        if self.newton:
            ksp = self.solver.ksp
            return {
                "step_solver": "newton",
                "contact_solver": "semismooth_newton",
                "ksp": f"{ksp.getType()}/{ksp.getPC().getType()}",
                "ksp_iterations": r.ksp_iterations,
                "newton_iterations": r.newton_iterations,
                "newton_iterations_per_step": r.newton_iterations / max(r.k, 1),
                "newton_factorisations": {"tangent": self.solver.tangent_factorisations,
                                          "elastic": self.solver.elastic_factorisations},
                "newton_line_search_cuts": self.solver.line_search_cuts,
                "newton_wall_times": {k: self.timers[f"newton_{k}"]
                                      for k in ("constitutive", "assembly", "linear_solve")},
            }
        lcp = self.solver.lcp
        return {
            "step_solver": "linear",
            "contact_solver": lcp.name if not hasattr(lcp, "type") else f"tao/{lcp.type}",
            "ksp": f"{self.solver.ksp.getType()}/{self.solver.ksp.getPC().getType()}",
            "ksp_iterations": r.ksp_iterations,
            "delassus_ksp_iterations": self.solver.delassus_iterations,
            "lcp_solves": r.lcp_solves,
            "lcp_iterations": r.lcp_iterations,
        }

    def destroy(self) -> None:
        """Free the PETSc objects and the options set for this run. Collective; safe to call twice."""
        if self.solver is not None:
            self.solver.destroy()
            self.solver = None
        for body in self.bodies:
            body.destroy()
        self.bodies = []
        if self._own_scope:
            self.scope.clear()
