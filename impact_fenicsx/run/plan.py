"""The run's plan: what is derived from the scene before any work (reference values, sizes, dt, end, cadence).

Pure arithmetic on the validated scene and the closed-form theories (analysis/): no mesh, no PETSc. The
checks here are those of the scene against what the discretisation can do (measured by
benchmarks/stability.py); the scene's own consistency is checked by config/scene.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..analysis.advice import time_step_advice
from ..analysis.hertz import static_contact

MAX_CELLS = 4e6  # triangles; far beyond what a 2-core machine steps in reasonable time (10 um: 50 000)
MAX_CANDIDATES = 2000  # contact candidates: the precomputed responses hold n_c x n_dofs numbers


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
    history_every: int  # steps between history rows
    frame_every: int  # steps between XDMF frames
    warnings: list[str] = field(default_factory=list)

    @property
    def expected_end(self) -> float:
        """The end time the progress line counts towards, s."""
        return self.end or (self.hertz["contact_time"] + self.margin)


def sphere_fundamental_period(radius: float, shear_wave_speed: float) -> float:
    """Period (s) of the slowest free vibration of an elastic sphere, the n = 2 spheroidal ("football")
    mode, omega R / c_T = 2.64 for nu = 0.3 (Lamb 1882; Love, Mathematical Theory of Elasticity, sec. 195).
    The value moves by a few per cent over nu = 0.25 to 0.35; the dent window only needs its scale."""
    return 2.0 * math.pi * radius / (2.64 * shear_wave_speed)


def plastic_contact_radius(scene) -> float:
    """The contact radius (m) of a fully plastic impact, for sizing the candidates and the refined zone of a
    j2 ball or floor: the impact energy spent at the fully plastic mean pressure p_m = 2.8 Y of the softer
    plastic body (Tabor's hardness; Johnson, Contact Mechanics sec. 6.3), 1/2 m v^2 = int p_m pi a^2 d delta
    with a^2 = 2 R delta (a flattened cap), so delta = (m v^2 / (2 pi p_m R))^(1/2), a = (2 R delta)^(1/2).
    0 when no body is plastic. (The thesis ball at 2 m/s: 0.62 mm; the finite element contact, 0.65 mm.)"""
    b = scene.ball
    yields = [b.yield_strength] if b.model == "j2" else []
    if scene.floor.model == "j2":
        yields.append(scene.floor_material["yield_strength"])
    if not yields or scene.impact_speed <= 0:
        return 0.0
    p_m = 2.8 * min(yields)
    delta = math.sqrt(b.mass * scene.impact_speed**2 / (2.0 * math.pi * p_m * b.radius))
    return math.sqrt(2.0 * b.radius * min(delta, b.radius))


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
    floor = scene.floor_material  # None for the rigid floor
    if v > 0:  # Hertz with the combined modulus of both bodies (and the effective mass for a free floor)
        h = scene.hertz_impact()
        hertz = h.as_dict()
        a_ref = h.max_contact_radius
    e_star = b.youngs_modulus / (1.0 - b.poisson_ratio**2)
    if floor:
        e_star = 1.0 / (1.0 / e_star + (1.0 - floor["poisson_ratio"] ** 2) / floor["youngs_modulus"])
    if scene.gravity > 0:
        a_static, _, _ = static_contact(b.mass * scene.gravity, b.radius, e_star)
        a_ref = max(a_ref, a_static)
    if scene.mesh.degree == 1 and b.poisson_ratio > 0.45:
        warnings.append(
            f"ball.poisson_ratio = {b.poisson_ratio:g} with P1 elements: linear triangles lock as nu -> 1/2, "
            "the ball comes out too stiff and the contact too short (measured on the 160 um rubber drop: "
            "contact time -4.9 % against Hertz at nu = 0.49, -16 % at 0.499). Use mesh.degree = 2 (-2.0 % at both "
            "with the thesis scheme)")
    if a_ref < 2.0 * scene.mesh.size_contact:
        warnings.append(
            f"the Hertz contact radius {a_ref:.3e} m spans fewer than 2 elements of mesh.size_contact = "
            f"{scene.mesh.size_contact:.3e} m: the contact is under-resolved and its force and duration are "
            "off (measured: contact time -5 % at a = 0.56 size_contact, -49 % at 0.16); use "
            "mesh.size_contact <= a/4")
    a_ref = max(a_ref, 2.0 * scene.mesh.size_contact)
    a_plastic = plastic_contact_radius(scene)  # 0 unless a body is plastic: its contact can outgrow Hertz's
    cand = min(max(scene.contact.candidate_factor * a_ref, 2.0 * a_plastic), 0.9 * b.radius)
    refine = scene.mesh.refine_radius
    if refine is None:
        refine = min(max(2.0 * a_ref, 8.0 * scene.mesh.size_contact, 1.2 * a_plastic), b.radius / 2)
    cells = estimated_cells(b.radius, scene.mesh.size_contact, scene.mesh.size_far, refine)
    if cells > MAX_CELLS:
        raise ValueError(
            f"mesh.size_contact = {scene.mesh.size_contact:g} m, mesh.size_far = {scene.mesh.size_far:g} m and "
            f"refine radius {refine:.3g} m would make about {cells:.2e} triangles on the ball of radius "
            f"{b.radius:g} m (limit {MAX_CELLS:.0e}): raise mesh.size_contact or mesh.size_far, or give a smaller "
            "mesh.refine_radius")
    if scene.floor.deformable and scene.floor.shape == "sphere":  # meshed as the ball is (geometry/mesh.py)
        r_f = scene.floor.radius
        cells = estimated_cells(r_f, scene.mesh.size_contact, scene.mesh.size_far, min(refine, r_f / 2))
        if cells > MAX_CELLS:
            raise ValueError(
                f"floor.radius = {r_f:g} m with mesh.size_contact = {scene.mesh.size_contact:g} m and "
                f"mesh.size_far = {scene.mesh.size_far:g} m would make about {cells:.2e} triangles on the spherical "
                f"floor (limit {MAX_CELLS:.0e}): raise mesh.size_far or give a smaller floor.radius")
    cfl_step = scene.mesh.size_contact / b.wave_speed
    dt = scene.time_step
    if hertz is not None:
        t_c = hertz["contact_time"]
        margin = max(0.05 * t_c, 10 * dt)
        if b.model != "elastic" or scene.floor.model == "j2":  # the dent is averaged over the free flight:
            # two periods of the ball's slowest mode
            margin = max(margin, 2.0 * sphere_fundamental_period(b.radius, b.shear_wave_speed))
        max_end = 4.0 * t_c + margin
        period = t_c  # what the output cadence is counted in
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
    out = scene.output
    steps_per_period = period / dt
    history_every = out.history_every or max(1, int(steps_per_period / out.rows_per_contact))
    frame_every = out.every or max(1, round(steps_per_period / out.frames_per_contact))
    plan = RunPlan(v, hertz, a_ref, cand, refine, dt, cfl_step, end, max_end, margin, history_every,
                   frame_every, warnings)
    warnings += time_step_advice(scene, plan)  # plan.warnings is this same list
    return plan
