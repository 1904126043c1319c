"""The model of a run: the bodies (mesh, space, material, operators, time scheme) and the contact pair.

Built from the scene and the plan, collectively. The ball is the half disk of geometry/mesh.py with its
candidate arc; the floor is the rigid plane z = -R, or a deformable cylinder of revolution under the ball
(floor.model "elastic" or "j2": the rectangle of geometry/mesh.py, clamped, free or with absorbing dashpots on
its bottom and outer faces), whose top face the ball's candidates touch (contact/surfaces.py).
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from ..contact import ContactError
from ..contact.candidates import CandidateSet
from ..contact.pair import BallSide, ContactPair
from ..contact.surfaces import FloorSurface, RigidPlane
from ..geometry.kinematics import finish_rigid_body_motion, kinematics_for, mirror_images, rigid_body_motion
from ..geometry.mesh import (
    FloorMeshParameters,
    FloorSphereMeshParameters,
    FloorTag,
    MeshParameters,
    Tag,
    load_floor_mesh,
    load_mesh,
)
from ..integrators.schemes import make_scheme
from ..physics import forms
from ..physics.materials import ElasticMaterial, PlasticMaterial
from .plan import MAX_CANDIDATES


class Body:
    """One deformable body of revolution: mesh, displacement space, material, operators and time scheme.

    Attributes: name ("ball"), prefix (of its PETSc objects), msh, facet_tags, kin (kinematics), V, bcs,
    material, K (stiffness), D (damping or None), scheme, f (body force or None), ez (rigid unit vertical
    translation), mz (M e_z: vertical momentum of a velocity field is mz . v), mass (kg), ndofs.
    """

    def __init__(self, name: str, prefix: str, msh, facet_tags, V, bcs, material):
        self.name, self.prefix = name, prefix
        self.msh, self.facet_tags = msh, facet_tags
        self.kin = kinematics_for(msh)
        self.V, self.bcs, self.material = V, bcs, material
        self.K = self.D = self.scheme = self.f = None
        self.ez = self.mz = None
        self.plastic = None  # physics.plasticity.J2Field of a j2 body: its quadrature-point state
        self.dashpots = None  # the absorbing boundary's damping matrix (part of D), or None
        self.damping_term = "viscous"  # the ledger term its damping D dissipates into
        self.mass = 0.0
        self.ndofs = V.dofmap.index_map.size_global * V.dofmap.index_map_bs
        self._nodal_mass = None

    def assemble(self, scheme_name: str, h: float, massless_dofs: np.ndarray, gravity: float,
                 dashpots: PETSc.Mat | None = None) -> None:
        """K, D and the time scheme with its mass; the gravity load -g M e_z. `dashpots` (an absorbing
        boundary's damping matrix) is taken over by the body. Collective."""
        mat, V = self.material, self.V
        self.K = forms.assemble_matrix(forms.elastic_form(V, mat.lame_lambda, mat.lame_mu), self.bcs)
        if mat.viscous:  # no viscosity form when it is zero
            self.D = forms.assemble_matrix(forms.elastic_form(V, mat.viscosity_lambda, mat.viscosity_mu),
                                           self.bcs)
        self.dashpots = dashpots
        if dashpots is not None:
            if self.D is None:
                self.D = dashpots.copy()
            else:
                self.D.axpy(1.0, dashpots, PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
        self.ez = forms.vertical_unit_field(V)
        self.mz = self.K.createVecRight()
        self.scheme = make_scheme(scheme_name, V, h, mat, self.K, self.D, None, self.bcs, massless_dofs, dashpots)
        self.scheme.mass_mult(self.ez, self.mz)
        if gravity > 0:  # body force -rho g e_z as nodal forces, f = -g M e_z with the scheme's mass (N)
            self.f = self.mz.copy()
            self.f.scale(-gravity)
            self.scheme.f = self.f
        self.mass = self.mz.dot(self.ez)  # total mass of the discrete body (kg)
        if not mat.linear:
            from ..physics.plasticity import J2Field

            self.plastic = J2Field(V, mat, h)

    @property
    def quadrature_state(self):
        """What checkpoints save at the quadrature points (None for a linear material)."""
        return self.plastic

    # -- energies (J) and rigid-body measures -----------------------------------------------------------
    def kinetic_energy(self) -> float:
        return self.scheme.kinetic_energy()

    def elastic_energy(self) -> float:
        """1/2 u^T K u, or for a plastic body the stored elastic energy of its stress."""
        if self.plastic is not None:
            return self.plastic.stored_energy()
        return self.scheme.elastic_energy()

    def potential_energy(self) -> float:
        """Potential of the body force, -f . u."""
        return -self.f.dot(self.scheme.u) if self.f is not None else 0.0

    def mean_vertical_velocity(self) -> float:
        """Velocity of the centre of mass along z, m/s."""
        return self.mz.dot(self.scheme.v) / self.mass

    def mean_vertical_displacement(self) -> float:
        """Displacement of the centre of mass along z, m."""
        return self.mz.dot(self.scheme.u) / self.mass

    def owned_node_coordinates(self) -> np.ndarray:
        n = self.V.dofmap.index_map.size_local
        return np.ascontiguousarray(self.V.tabulate_dof_coordinates()[:n, :self.kin.block_size])

    def rigid_body_motion(self, symmetry: str | None) -> dict:
        """The whole ball's velocity (m/s), angular velocity (rad/s) about its centre of mass, momentum and
        angular momentum, from the modelled part of a 3D body mirrored by its symmetry planes (see
        geometry/kinematics.py rigid_body_motion). Collective."""
        from mpi4py import MPI

        n, bs = self.V.dofmap.index_map.size_local, self.kin.block_size
        if bs != 3:
            raise ValueError("rigid_body_motion is the 3D body's")
        # reference positions: the linear theory conserves sum_i X_i x (M v)_i (its rotations are the kernel of K)
        pos = self.owned_node_coordinates()
        self.scheme.mass_mult(self.scheme.v, self.scheme.tmp)
        p = self.scheme.tmp.array_r.reshape(n, 3).copy()
        if self._nodal_mass is None:
            ones = self.scheme.v.duplicate()
            ones.set(1.0)
            self.scheme.mass_mult(ones, self.scheme.tmp)
            # lumped nodal mass (row sums); a symmetry dof carries no mass in M: take the node's largest
            self._nodal_mass = self.scheme.tmp.array_r.reshape(n, 3).max(axis=1).copy()
            # the second moment int rho x_j x_k dV = X_k^T M X_j with the scheme's own mass matrix (consistent or
            # lumped: the inertia the model has), from the z dofs (no symmetry plane holds them)
            second = np.zeros((3, 3))
            for j in range(3):
                ones.set(0.0)
                ones.array.reshape(n, 3)[:, 2] = pos[:, j]
                self.scheme.mass_mult(ones, self.scheme.tmp)
                second[j] = self.scheme.tmp.array_r.reshape(n, 3)[:, 2] @ pos
            self._second_moment = second
            ones.destroy()
        parts = rigid_body_motion(pos, p, self._nodal_mass)
        parts["second_moment"] = self._second_moment
        comm = self.msh.comm
        reduced = {k: comm.allreduce(v, op=MPI.SUM) for k, v in parts.items()}
        return finish_rigid_body_motion(reduced, mirror_images(symmetry))

    def destroy(self) -> None:
        if self.plastic is not None:
            self.plastic.destroy()
            self.plastic = None
        if self.scheme is not None:
            self.scheme.destroy()
        for obj in (self.K, self.D, self.dashpots, self.f, self.ez, self.mz):
            if obj is not None:
                obj.destroy()


def ball_material(scene) -> ElasticMaterial:
    """The ball's material: ball.model "elastic" (the thesis) or "j2" (von Mises plasticity)."""
    b, vis = scene.ball, scene.viscosity
    if b.model == "j2":
        return PlasticMaterial(b.density, b.lame_lambda, b.lame_mu, vis.lambda_v, vis.mu_v, b.yield_strength,
                               b.hardening_modulus, b.viscoplastic_viscosity)
    return ElasticMaterial(b.density, b.lame_lambda, b.lame_mu, vis.lambda_v, vis.mu_v)


def build_ball(scene, plan, comm, timers, register) -> tuple[Body, CandidateSet, MeshParameters, bool]:
    """The ball: its mesh (cached), space, axis condition, candidate set and operators. Collective.

    `register(body)` is called as soon as the body exists, so that its owner frees what was built if a later
    part fails. Returns (body, candidates, mesh parameters, whether the mesh was generated now).
    """
    b = scene.ball
    with timers.phase("mesh"):
        params = MeshParameters(b.radius, scene.mesh.size_contact, scene.mesh.size_far, plan.refine_radius,
                                plan.candidate_radius)
        msh, _, facet_tags, generated = load_mesh(params, comm)
    with timers.phase("assembly"):
        V = forms.vector_space(msh, scene.mesh.degree)
        bcs = [forms.axis_condition(V, facet_tags.find(Tag.AXIS))]
        body = Body("ball", "", msh, facet_tags, V, bcs, ball_material(scene))
        register(body)
        cand = CandidateSet(V, facet_tags.find(Tag.CONTACT), body.kin.vertical)
        if cand.n > MAX_CANDIDATES:
            raise ContactError(
                f"{cand.n} contact candidates (contact.candidate_factor = {scene.contact.candidate_factor} "
                f"Hertz radii on mesh.size_contact = {scene.mesh.size_contact:g} m) is more than "
                f"{MAX_CANDIDATES}: each needs a solve and a stored response; lower contact.candidate_factor")
        body.assemble(scene.contact.scheme, plan.dt, cand.local_dofs, scene.gravity)
    return body, cand, params, generated


def floor_material(scene) -> ElasticMaterial:
    """The floor's material (floor.model "elastic" or "j2"; the ball's values where the floor's are not given)."""
    m = scene.floor_material
    if scene.floor.model == "j2":
        return PlasticMaterial(m["density"], m["lame_lambda"], m["lame_mu"], 0.0, 0.0, m["yield_strength"],
                               m["hardening_modulus"], m["viscoplastic_viscosity"])
    return ElasticMaterial(m["density"], m["lame_lambda"], m["lame_mu"])


def floor_mesh_parameters(scene, plan) -> FloorMeshParameters | FloorSphereMeshParameters:
    """The floor's mesh: refined under the contact like the ball (mesh.size_contact within the refine radius,
    growing to mesh.size_far), then graded on to a tenth of the smallest of the block's size and the shear
    wavelength c_S t_contact far away. A spherical floor is meshed as the ball is (mirrored), with its own
    radius."""
    f, mesh = scene.floor, scene.mesh
    if f.shape == "sphere":
        return FloorSphereMeshParameters(f.radius, mesh.size_contact, mesh.size_far, plan.refine_radius,
                                         min(plan.candidate_radius, 0.9 * f.radius), -scene.ball.radius)
    mat = floor_material(scene)
    t_c = plan.hertz["contact_time"] if plan.hertz else plan.expected_end
    size_max = max(mesh.size_far, min(f.thickness, f.radius, mat.s_wave_speed * t_c) / 10.0)
    return FloorMeshParameters(f.radius, f.thickness, mesh.size_contact, mesh.size_far, plan.refine_radius,
                               size_max, -scene.ball.radius)


def build_floor(scene, plan, comm, timers, cand: CandidateSet,
                register) -> tuple[Body, FloorSurface, FloorMeshParameters | FloorSphereMeshParameters]:
    """The deformable floor: mesh, space, supports, its top face as the contact surface of the ball's
    candidates, and its operators. `register(body)` as for build_ball. Collective."""
    f = scene.floor
    with timers.phase("mesh"):
        params = floor_mesh_parameters(scene, plan)
        msh, _, facet_tags, _ = load_floor_mesh(params, comm)
    with timers.phase("assembly"):
        V = forms.vector_space(msh, scene.mesh.degree)
        bcs = [forms.axis_condition(V, facet_tags.find(FloorTag.AXIS))]
        if f.support == "fixed":
            bcs.append(forms.clamp_condition(V, facet_tags.find(FloorTag.BOTTOM)))
        body = Body("floor", "floor_", msh, facet_tags, V, bcs, floor_material(scene))
        if f.support == "absorbing":
            body.damping_term = "absorbed"  # its only damping is the dashpots'
        register(body)
        surface = FloorSurface(V, facet_tags, cand.r, bcs=bcs)
        dashpots = None
        if f.support == "absorbing":
            mat = body.material
            dashpots = forms.assemble_matrix(
                forms.dashpot_form(V, facet_tags, (FloorTag.BOTTOM, FloorTag.OUTER), mat.density,
                                   mat.p_wave_speed, mat.s_wave_speed), bcs)
        body.assemble(scene.contact.scheme, plan.dt, surface.massless_dofs(), 0.0, dashpots)
    return body, surface, params


def build_contact(scene, ball: Body, cand: CandidateSet, timers,
                  floor_surface: FloorSurface | None = None) -> tuple[ContactPair, np.ndarray]:
    """The pair of the ball's candidates and the floor (the rigid plane z = -R, or the deformable floor's top
    face), and the lumped surface weights w_i (m^2: nodal force / w_i is a mean pressure). Collective."""
    with timers.phase("contact_setup"):
        BT = None
        if scene.contact.operator == "consistent":
            BT = forms.consistent_contact_rows(ball.V, ball.facet_tags, Tag.CONTACT, cand, ball.bcs)
        if floor_surface is None:
            pair = ContactPair(cand, RigidPlane(-scene.ball.radius), [BallSide(cand, BT)])
        else:
            pair = ContactPair(cand, floor_surface, [BallSide(cand, BT), floor_surface])
        w = forms.boundary_weights(ball.V, ball.facet_tags, Tag.CONTACT)
        weights = cand.gather(w.array).copy()
        w.destroy()
    return pair, weights


def rigid_translation(body: Body, speed: float) -> None:
    """Initial state: rigid translation towards the floor at `speed` (m/s)."""
    body.scheme.v.axpy(-speed, body.ez)



def build_ball_3d(scene, plan, comm, timers, register):
    """The 3D ball (geometry.kinematics = "3d"): the tetrahedral mesh of the full, half or quarter ball
    (geometry/mesh3d.py, cached), its space, the symmetry conditions u . n = 0 on the symmetry planes, the
    candidates (the nodes of the spherical cap about the south pole out to the candidate radius) and the
    operators. Collective. Returns (body, candidates, mesh parameters, generated)."""
    from ..geometry.mesh3d import Mesh3DParameters, Tag3D, load_mesh3d

    b = scene.ball
    sym = scene.symmetry
    with timers.phase("mesh"):
        params = Mesh3DParameters(b.radius, scene.mesh.size_contact, scene.mesh.size_far, plan.refine_radius,
                                  plan.candidate_radius, sym)
        msh, _, facet_tags, generated = load_mesh3d(params, comm)
    with timers.phase("assembly"):
        V = forms.vector_space(msh, scene.mesh.degree)
        bcs = []
        if sym in ("half", "quarter"):
            bcs.append(forms.symmetry_condition(V, facet_tags.find(Tag3D.SYM_Y), 1))
        if sym == "quarter":
            bcs.append(forms.symmetry_condition(V, facet_tags.find(Tag3D.SYM_X), 0))
        body = Body("ball", "", msh, facet_tags, V, bcs, ball_material(scene))
        register(body)
        cand = CandidateSet(V, facet_tags.find(Tag3D.CONTACT), body.kin.vertical)
        body.assemble(scene.contact.scheme, plan.dt, cand.local_dofs, scene.gravity)
    return body, cand, params, generated


def build_contact_3d(scene, ball: Body, cand: CandidateSet, timers) -> tuple[ContactPair, np.ndarray]:
    """The 3D pair: the ball's candidate nodes against the rigid plane z = -R (normal e_z; the tangential
    directions e_x, e_y carry no force without friction), and the lumped surface weights w_i (m^2)."""
    from ..geometry.mesh3d import Tag3D

    with timers.phase("contact_setup"):
        pair = ContactPair(cand, RigidPlane(-scene.ball.radius), [BallSide(cand)])
        w = forms.boundary_weights(ball.V, ball.facet_tags, Tag3D.CONTACT)
        weights = cand.gather(w.array).copy()
        w.destroy()
    return pair, weights


def rigid_motion(body: Body, velocity: np.ndarray, spin: np.ndarray, symmetry: str | None) -> None:
    """Initial state of the 3D ball: the rigid motion v = V + w x (X - c) (m/s), c the centre of mass of the
    model's own mass matrix (mirrored by the symmetry planes; on a mesh graded towards the pole it sits below the
    geometric centre: 1.3e-5 m on the 0.1 m ball of scenes/friction/chung-ooi-spin.toml, and a spin about the
    origin would give the centre of mass a velocity w x c). In the small-strain kinematics an exact zero-strain
    field (test: tests/run/test_impact_3d.py). Collective."""
    n = body.V.dofmap.index_map.size_local
    X = body.owned_node_coordinates()
    spin = np.asarray(spin, dtype=float)
    centre = body.rigid_body_motion(symmetry)["centre"] if np.any(spin != 0.0) else np.zeros(3)
    body.scheme.v.array[:] = (np.asarray(velocity)[None, :] + np.cross(spin, X - centre)).ravel()[: 3 * n]
