"""The scene: one TOML file describes one run of a ball striking a floor (SI units everywhere).

`load_scene(path, overrides)` reads a TOML file (the bundled `scenes/thesis.toml` when `path` is None),
applies command line overrides ("section.key=value", from `--set`) and returns a frozen, validated `Scene`.
Every problem found (syntax, unknown keys, types, ranges, incompatible combinations) is collected and raised
together in one `SceneError`, before any simulation work starts.

Each key is one line in its section's dataclass below, giving its kind, default and allowed range
(`key(...)`, see config/schema.py for the engine); cross-key declarations are `GROUPS` (alternative forms of
the same data) and `RULES` (incompatible combinations).
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..elastic_constants import bulk_modulus, lame_from_young, p_wave_speed, s_wave_speed, young_from_lame
from .schema import (
    BOOL,
    FLOAT,
    INT,
    STEM,
    STEPS_OR_SECONDS,
    STR,
    STR_LIST,
    VECTOR3,
    Group,
    Ref,
    Rule,
    SceneError,
    Schema,
    fmt,
    key,
    parse_override,
    section,
    toml_value,
)

__all__ = [
    "DEFAULT_SCENE",
    "STRESS_FIELDS",
    "BallConfig",
    "ContactConfig",
    "FloorConfig",
    "GeometryConfig",
    "MeshConfig",
    "NewtonConfig",
    "OutputConfig",
    "Scene",
    "SceneError",
    "SolverConfig",
    "StressConfig",
    "TimeConfig",
    "ViscosityConfig",
    "load_scene",
    "parse_override",
    "scene_from_dict",
]

DEFAULT_SCENE = Path(__file__).resolve().parents[2] / "scenes" / "thesis.toml"
DICT_SCENE_NAME = "scene"  # scene name of a scene built from a dict without `name`
# Default time step when neither time.dt nor time.cfl is given. The thesis scheme keeps the thesis's choice,
# dt = 0.25 size_contact / c_L (about dx / 4 c, eq. 4.2). For the redistributed schemes the error-against-
# run-time study (benchmarks/study.py, docs/study.md) found the temporal error of contact time and peak force
# to depend on the number of steps per contact time, not on the mesh: the default is the cheapest number of
# steps per Hertz contact time that kept both within 0.5 % on every mesh (advice.MIN_STEPS_PER_CONTACT),
# twice that for Newmark, whose energy rises at release with fewer steps. Without an impact (a ball at rest)
# they fall back to DEFAULT_CFL.
DEFAULT_CFL = {"thesis": 0.25, "redistributed": 8.0, "redistributed_newmark": 8.0}
DEFAULT_STEPS_PER_CONTACT = {"redistributed": 214, "redistributed_newmark": 107}
OUTPUT_FIELDS = ("displacement", "velocity", "stress", "max_shear", "von_mises", "contact_pressure")
# output fields that need stress.enabled = true
STRESS_FIELDS = ("stress", "max_shear", "von_mises", "contact_pressure")


# ---------------------------------------------------------------------------------------------- sections


@dataclass(frozen=True)
class BallConfig:
    """[ball]: geometry, material and motion of the ball."""

    radius: float = key(FLOAT, 0.01, gt=0.0, le=10.0, unit="m", doc="radius of the ball")
    density: float = key(FLOAT, 7850.0, gt=0.0, unit="kg/m^3", doc="mass density of the ball")
    youngs_modulus: float = key(FLOAT, None, gt=0.0, unit="Pa",
                                doc="Young's modulus E, with ball.poisson_ratio (or give lame_lambda + lame_mu)")
    poisson_ratio: float = key(FLOAT, None, gt=-1.0, lt=0.5, unit="1",
                               doc="Poisson's ratio nu, with ball.youngs_modulus")
    lame_lambda: float = key(
        FLOAT, 121e9, gt=Ref("ball.lame_mu", -2.0 / 3.0, "-2/3*ball.lame_mu"), unit="Pa",
        doc="Lame's first parameter lambda, with ball.lame_mu (the default pair: the thesis's steel)")
    lame_mu: float = key(FLOAT, 80.8e9, gt=0.0, unit="Pa",
                         doc="shear modulus mu (Lame's second parameter), with ball.lame_lambda")
    yield_strength: float = key(
        FLOAT, 2e9, gt=0.0, unit="Pa",
        doc="yield stress Y: the stress monitor's yield checks, and the initial yield stress of a j2 ball")
    speed: float = key(
        FLOAT, 2.0, ge=0.0, lt=1e4, unit="m/s",
        doc="downward speed at the start: at first contact when drop_height = 0; the speed of each relaunch when "
            "impacts > 1")
    drop_height: float = key(
        FLOAT, 0.0, ge=0.0, unit="m",
        doc="free fall before first contact (needs gravity > 0), jumped analytically: impact speed sqrt(speed^2 + "
            "2 g h)")
    model: str = key(
        STR, "elastic", choices=("elastic", "j2"),
        doc="constitutive model: 'elastic' (linear, the thesis) or 'j2' (von Mises plasticity, small strains; "
            "docs/plasticity.md)")
    hardening_modulus: float = key(FLOAT, 0.0, ge=0.0, unit="Pa",
                                   doc="linear isotropic hardening modulus H of the j2 ball (0: perfectly plastic)")
    viscoplastic_viscosity: float = key(
        FLOAT, 0.0, ge=0.0, unit="Pa s",
        doc="Perzyna viscosity of the j2 ball (thesis eqs. 1.32, 1.37; 0: rate independent)")
    angle: float = key(FLOAT, 0.0, ge=0.0, lt=90.0, unit="deg",
                       doc="incidence angle from the floor normal; ball.speed is the resultant speed, the tangential "
                           "velocity points along +x (3D)")
    spin: tuple[float, float, float] = key(VECTOR3, (0.0, 0.0, 0.0), unit="rad/s",
                                           doc="initial angular velocity [wx, wy, wz] of the ball (3D)")
    impacts: int = key(INT, 1, ge=1, le=1000,
                       doc="impacts on the same spot: after each separation the ball is sent back at ball.speed")
    material_form: str = "lame"  # which pair was given: "youngs" (E, nu) or "lame" (lambda, mu)

    @property
    def wave_speed(self) -> float:
        """Longitudinal (P) wave speed c_L = sqrt((lambda + 2 mu) / rho), m/s."""
        return p_wave_speed(self.lame_lambda, self.lame_mu, self.density)

    @property
    def shear_wave_speed(self) -> float:
        """Shear (S) wave speed c_T = sqrt(mu / rho), m/s."""
        return s_wave_speed(self.lame_mu, self.density)

    @property
    def bulk_modulus(self) -> float:
        """Bulk modulus K = lambda + 2/3 mu, Pa."""
        return bulk_modulus(self.lame_lambda, self.lame_mu)

    @property
    def mass(self) -> float:
        """Mass of the whole ball, kg."""
        return 4.0 / 3.0 * math.pi * self.radius**3 * self.density


@dataclass(frozen=True)
class FloorConfig:
    """[floor]: what the ball lands on: the rigid plane of the thesis, or a deformable cylinder of revolution
    under it, axisymmetric about the same axis, its top face at z = -ball.radius (SI units). Material keys
    left out take the ball's values (the same steel)."""

    model: str = key(
        STR, "rigid", choices=("rigid", "elastic", "j2"),
        doc="what the ball lands on: 'rigid' (the thesis's plane), 'elastic' or 'j2' (a deformable body; "
            "docs/floor.md)")
    youngs_modulus: float | None = key(
        FLOAT, None, gt=0.0, unit="Pa",
        doc="the floor's Young's modulus, with floor.poisson_ratio; default: the ball's material")
    poisson_ratio: float | None = key(FLOAT, None, gt=-1.0, lt=0.5, unit="1",
                                      doc="the floor's Poisson's ratio, with floor.youngs_modulus")
    lame_lambda: float | None = key(FLOAT, None, gt=Ref("floor.lame_mu", -2.0 / 3.0, "-2/3*floor.lame_mu"), unit="Pa",
                                    doc="the floor's Lame lambda, with floor.lame_mu; default: the ball's material")
    lame_mu: float | None = key(FLOAT, None, gt=0.0, unit="Pa", doc="the floor's shear modulus, with floor.lame_lambda")
    density: float | None = key(FLOAT, None, gt=0.0, unit="kg/m^3", doc="the floor's density; default: the ball's")
    yield_strength: float | None = key(FLOAT, None, gt=0.0, unit="Pa",
                                       doc="yield stress of a j2 floor; default: the ball's")
    hardening_modulus: float | None = key(FLOAT, None, ge=0.0, unit="Pa",
                                          doc="hardening modulus of a j2 floor; default: the ball's")
    viscoplastic_viscosity: float | None = key(FLOAT, None, ge=0.0, unit="Pa s",
                                               doc="Perzyna viscosity of a j2 floor; default: the ball's")
    thickness: float = key(FLOAT, lambda v: 2.0 * v["ball.radius"], gt=0.0, le=100.0, unit="m",
                           doc="height of the floor cylinder; default 2 ball.radius")
    radius: float = key(FLOAT, lambda v: 2.0 * v["ball.radius"], gt=0.0, le=100.0, unit="m",
                        doc="radius of the floor cylinder, or of the floor sphere; default 2 ball.radius")
    support: str = key(
        STR, "fixed", choices=("fixed", "free", "absorbing"),
        doc="'fixed' (bottom face clamped), 'free' (a floating block), 'absorbing' (Lysmer-Kuhlemeyer dashpots on "
            "the bottom and outer faces: a half-space)")
    shape: str = key(
        STR, "cylinder", choices=("cylinder", "sphere"),
        doc="'cylinder' (a block or plate), or 'sphere': a second ball of radius floor.radius under the first "
            "(needs support 'free'; thickness unused)")
    material_form: str | None = None  # which pair was given: "youngs" or "lame" (None: the ball's)

    @property
    def deformable(self) -> bool:
        return self.model != "rigid"


KINEMATICS = ("auto", "axisymmetric", "3d")
SYMMETRIES = ("auto", "none", "half", "quarter")
#: copies of the modelled part that make the whole ball (the mirror images about the symmetry planes)
SYMMETRY_COPIES = {"none": 1, "half": 2, "quarter": 4}


@dataclass(frozen=True)
class GeometryConfig:
    """[geometry]: which model of the ball: the axisymmetric meridian plane or 3D, and which 3D symmetry.

    kinematics "auto" takes the axisymmetric model for a normal impact of a ball of revolution on an
    axisymmetric floor with no spin (every scene today), and 3D otherwise. symmetry "auto" takes the smallest
    3D model the motion allows: "quarter" (the planes x = 0 and y = 0) for a normal impact, "half" (the plane
    y = 0: motion in the x-z plane, spin about y) for an oblique one. See `Scene.kinematics`, `Scene.symmetry`.
    """

    kinematics: str = key(STR, "auto", choices=KINEMATICS,
                          doc="the model: 'axisymmetric' (the meridian plane), '3d', or 'auto' (see above)")
    symmetry: str = key(STR, "auto", choices=SYMMETRIES,
                        doc="the symmetry planes of the 3D model: 'none', 'half', 'quarter', or 'auto' (see above)")


@dataclass(frozen=True)
class MeshConfig:
    """[mesh]: element sizes and degree."""

    size_contact: float = key(FLOAT, 40e-6, gt=0.0, lt=Ref("ball.radius", 0.25, "ball.radius/4"), unit="m",
                              doc="element size near the contact (the floor is meshed alike)")
    size_far: float = key(
        FLOAT, lambda v: min(1e-3, v["ball.radius"] / 10.0), ge=Ref("mesh.size_contact"), le=Ref("ball.radius"),
        unit="m",
        doc="element size far from the contact; default min(1 mm, ball.radius/10)")
    refine_radius: float | None = key(
        FLOAT, None, gt=0.0, le=Ref("ball.radius"), unit="m",
        doc="radius of the refined zone at the contact; default from the Hertz contact radius (Tabor's plastic "
            "radius for j2)")
    degree: int = key(
        INT, 1, choices=(1, 2),
        doc="polynomial degree of the displacement: 1, or 2 against locking (P2 mass lumped by HRZ in the "
            "redistributed schemes)")


@dataclass(frozen=True)
class TimeConfig:
    """[time]: time step and end of the run (see `Scene.time_step` for the step actually used)."""

    dt: float | None = key(
        FLOAT, None, gt=0.0, unit="s",
        doc="time step (dt or cfl, not both); default 214 steps per Hertz contact time (redistributed), 107 "
            "(redistributed_newmark), 0.25 h/c_L (thesis)")
    cfl: float | None = key(FLOAT, None, gt=0.0, le=1000.0, unit="1",
                            doc="time step as a multiple of the CFL step h/c_L = mesh.size_contact / c_L")
    end: float | None = key(
        FLOAT, None, gt=0.0, unit="s",
        doc="end of the run; default: the ball's separation plus a margin (5 % of the Hertz contact time, more for "
            "plastic bodies)")
    max_steps: int = key(INT, 10_000_000, ge=1, doc="stop after this many steps (with a warning)")


@dataclass(frozen=True)
class ViscosityConfig:
    """[viscosity]: Kelvin-Voigt numerical viscosity (thesis eq. 1.25 / 4.3)."""

    lambda_v: float = key(FLOAT, 0.0, ge=0.0, unit="Pa s",
                          doc="Kelvin-Voigt numerical viscosity, the lambda-like coefficient (thesis eq. 4.3: 12.1e3)")
    mu_v: float = key(FLOAT, 0.0, ge=0.0, unit="Pa s",
                      doc="Kelvin-Voigt numerical viscosity, the mu-like coefficient (thesis eq. 4.3: 8.08e3)")


@dataclass(frozen=True)
class ContactConfig:
    """[contact]: Signorini contact as a linear complementarity problem per step."""

    scheme: str = key(
        STR, "redistributed", choices=("thesis", "redistributed", "redistributed_newmark"),
        doc="time scheme: 'thesis' (consistent mass), 'redistributed' (massless contact nodes), "
            "'redistributed_newmark' (averaged contact force); docs/stability.md")
    solver: str = key(
        STR, "tao", choices=("tao", "pgs", "active_set"),
        doc="LCP solver of the linear step: 'tao' (PETSc TAO, prefix contact_), 'pgs' (thesis sec. 3.4), "
            "'active_set' (semismooth Newton)")
    operator: str = key(
        STR, "lumped", choices=("lumped", "consistent"),
        doc="contact operator B: 'lumped', or the thesis's 'consistent' form of eq. 3.3 (rigid floor, elastic "
            "ball, pgs or active_set)")
    tao_type: str = key(STR, "tron", choices=("tron", "gpcg", "bnls", "blmvm", "bncg"),
                        doc="the TAO bound-constrained solver (contact.solver = 'tao')")
    tol: float = key(FLOAT, 1e-10, gt=0.0, lt=1.0, unit="1", doc="LCP tolerance, relative to the largest free gap")
    max_it: int = key(INT, 500, ge=1, doc="LCP iterations per step")
    candidate_factor: float = key(FLOAT, 3.0, ge=1.0, le=100.0, unit="1",
                                  doc="contact candidate nodes out to this many predicted contact radii")
    friction: float = key(FLOAT, 0.0, ge=0.0, le=10.0, unit="1",
                          doc="Coulomb's friction coefficient mu of the ball on the floor (0: frictionless): the 3D "
                              "model's, and the axisymmetric one's for the normal impact of an elastic ball on the "
                              "rigid floor (radial micro-slip)")
    energy_tolerance: float = key(
        FLOAT, 1e-3, gt=0.0, unit="1",
        doc="allowed energy rise, relative to the initial energy, before the run stops as unstable")


@dataclass(frozen=True)
class SolverConfig:
    """[solver]: linear solver of the implicit step (PETSc options -step_ksp_type etc.)."""

    # default: a direct solve (LU of the 2x2-block matrix, factorised once); the study found it the fastest
    # at every step size here (CG + Jacobi 3.6x slower at 1 h/c_L, 22x at 64 h/c_L)
    ksp_type: str = key(
        STR, "preonly", choices=("cg", "preonly", "gmres", "minres"),
        doc="KSP of the step solve (options prefix step_: -step_ksp_type on the command line works too)")
    pc_type: str = key(STR, "lu", choices=("jacobi", "gamg", "cholesky", "lu", "bjacobi", "icc", "none", "sor"),
                       doc="preconditioner of the step solve ('lu' or 'cholesky' with preonly: a direct solve)")
    rtol: float = key(FLOAT, 1e-10, gt=0.0, lt=1.0, unit="1", doc="KSP relative tolerance")
    atol: float = key(FLOAT, 1e-50, ge=0.0, unit="N", doc="KSP absolute tolerance on the residual norm")
    max_it: int = key(INT, 10000, ge=1, doc="KSP iterations")
    step: str = key(STR, "auto", choices=("auto", "linear", "newton"),
                    doc="'linear' (the precomputed fast path), 'newton', or 'auto': linear where every body is elastic")

    def petsc_options(self, prefix: str = "step_") -> dict[str, str | float | int]:
        """PETSc options database entries, e.g. {"step_ksp_type": "cg", ...}."""
        return {
            f"{prefix}ksp_type": self.ksp_type,
            f"{prefix}pc_type": self.pc_type,
            f"{prefix}ksp_rtol": self.rtol,
            f"{prefix}ksp_atol": self.atol,
            f"{prefix}ksp_max_it": self.max_it,
        }


@dataclass(frozen=True)
class NewtonConfig:
    """[newton]: the nonlinear step (PETSc SNES, options prefix newton_), used by nonlinear materials."""

    tol: float = key(FLOAT, 1e-9, gt=0.0, lt=1e-2, unit="1",
                     doc="Newton tolerance: the residual force relative to the Hertz peak force")
    max_it: int = key(INT, 50, ge=1, le=1000, doc="Newton iterations per step")


@dataclass(frozen=True)
class OutputConfig:
    """[output]: what is written, how often, and where."""

    xdmf: bool = key(BOOL, True, doc="write fields.xdmf (+ .h5; floor.xdmf for a deformable floor) for ParaView")
    every: int | None = key(INT, None, ge=1, doc="steps between XDMF frames; default from output.frames_per_contact")
    history_every: int | None = key(INT, None, ge=1,
                                    doc="steps between history.csv rows; default from output.rows_per_contact")
    frames_per_contact: int = key(INT, 100, ge=1, le=100_000,
                                  doc="XDMF frames per predicted (Hertz) contact time, whatever dt")
    rows_per_contact: int = key(INT, 1000, ge=1, le=1_000_000,
                                doc="history.csv rows per predicted (Hertz) contact time, whatever dt")
    fields: tuple[str, ...] = key(
        STR_LIST, (), choices=OUTPUT_FIELDS,
        doc="fields of stress.xdmf (all but displacement and velocity need stress.enabled); displacement and "
            "velocity are always in fields.xdmf")
    report: bool = key(BOOL, False,
                       doc="write report.md, report.html and the figures at the end (run.py report DIR does it later)")
    checkpoint_every: int | str | None = key(
        STEPS_OR_SECONDS, None,
        doc="a checkpoint every N steps (an integer) or every '600s' of wall time; default none")
    directory: str = key(STR, lambda v: f"runs/{v['name']}", nonempty=True,
                         doc="the run folder, relative to the working directory; default runs/<name>")

    @property
    def checkpoint_steps(self) -> int | None:
        """Steps between checkpoints, or None."""
        return self.checkpoint_every if isinstance(self.checkpoint_every, int) else None

    @property
    def checkpoint_seconds(self) -> float | None:
        """Wall time between checkpoints in s, or None."""
        if isinstance(self.checkpoint_every, str):
            return float(self.checkpoint_every[:-1])
        return None


@dataclass(frozen=True)
class StressConfig:
    """[stress]: stress recovery."""

    enabled: bool = key(
        BOOL, False,
        doc="recover the elastic ball's stresses: yield, the Perzyna estimate, the wave speed (docs/stress.md)")
    recovery: str = key(
        STR, "quadrature", choices=("nodal_average", "l2_projection", "quadrature"),
        doc="stress recovery: 'quadrature' (cell midpoints), 'nodal_average' (the thesis's), 'l2_projection'")
    every: int = key(INT, 10, ge=1, doc="steps between stress recoveries")


@dataclass(frozen=True)
class Scene:
    """One validated run description; build it with `load_scene` or `scene_from_dict`."""

    name: str = key(STR, lambda v: v[STEM], nonempty=True,
                    doc="the run's name: the default run folder is runs/<name>; default: the scene file's stem")
    description: str = key(STR, "", doc="free text, kept with the resolved scene in summary.json")
    gravity: float = key(FLOAT, 0.0, ge=0.0, le=1000.0, unit="m/s^2",
                         doc="gravitational acceleration g, a body force -rho g e_z; 0 (off) as in the thesis")
    ball: BallConfig = section()
    floor: FloorConfig = section()
    geometry: GeometryConfig = section()
    mesh: MeshConfig = section()
    time: TimeConfig = section()
    viscosity: ViscosityConfig = section()
    contact: ContactConfig = section()
    solver: SolverConfig = section()
    newton: NewtonConfig = section()
    output: OutputConfig = section()
    stress: StressConfig = section()
    source: str = field(default="<dict>", compare=False)  # file path, or "<dict>"
    _raw: dict = field(default_factory=dict, compare=False, repr=False)  # the input (after overrides)

    # ------------------------------------------------------------------ derived values (not in to_dict)

    @property
    def impact_speed(self) -> float:
        """Normal speed at first contact, sqrt((speed cos(angle))^2 + 2 g h), m/s (the speed itself for a normal
        impact): what Hertz, the time step and the normal restitution are counted in."""
        normal = self.ball.speed * math.cos(math.radians(self.ball.angle))
        return math.sqrt(normal**2 + 2.0 * self.gravity * self.ball.drop_height)

    @property
    def tangential_speed(self) -> float:
        """Tangential speed at first contact, speed sin(angle), along +x, m/s."""
        return self.ball.speed * math.sin(math.radians(self.ball.angle))

    @property
    def wave_speed(self) -> float:
        """Longitudinal wave speed c_L of the ball, m/s."""
        return self.ball.wave_speed

    @property
    def kinematics(self) -> str:
        """The model run: "axisymmetric" or "3d" (geometry.kinematics, "auto" resolved; `kinematics_reason`)."""
        return resolve_kinematics(self)[0]

    @property
    def kinematics_reason(self) -> str:
        """Why `kinematics` was chosen, in words (printed by the run)."""
        return resolve_kinematics(self)[1]

    @property
    def symmetry(self) -> str | None:
        """The 3D model's symmetry, "none", "half" or "quarter" ("auto" resolved); None for the axisymmetric."""
        return resolve_symmetry(self)[0]

    @property
    def symmetry_copies(self) -> int:
        """How many mirror images of the modelled part make the whole ball (1 for the axisymmetric model)."""
        sym = self.symmetry
        return 1 if sym is None else SYMMETRY_COPIES[sym]

    @property
    def floor_mass(self) -> float | None:
        """The mass of a floor free to move as a whole (floor.support = "free": pi R_f^2 T rho_f, kg; 4/3 pi
        R_f^3 rho_f for a sphere); None for one that cannot (rigid, fixed, absorbing)."""
        f = self.floor
        if not f.deformable or f.support != "free":
            return None
        if f.shape == "sphere":
            return 4.0 / 3.0 * math.pi * f.radius**3 * self.floor_material["density"]
        return math.pi * f.radius**2 * f.thickness * self.floor_material["density"]

    def hertz_impact(self, speed: float | None = None):
        """The quasi-static Hertz impact of this scene (analysis/hertz.py HertzImpact) at `speed` (default: the
        impact speed): the ball, and the floor's modulus, for a free floor its mass, for a spherical one its
        radius."""
        from ..analysis.hertz import HertzImpact

        b, floor = self.ball, self.floor_material
        return HertzImpact(b.radius, b.density, b.youngs_modulus, b.poisson_ratio,
                           self.impact_speed if speed is None else speed,
                           floor_youngs_modulus=floor["youngs_modulus"] if floor else None,
                           floor_poisson_ratio=floor["poisson_ratio"] if floor else None,
                           floor_mass=self.floor_mass,
                           floor_radius=self.floor.radius if self.floor.shape == "sphere" else None)

    @property
    def floor_material(self) -> dict[str, float] | None:
        """The deformable floor's material, the ball's values where the floor's keys were left out (SI units):
        youngs_modulus, poisson_ratio, lame_lambda, lame_mu, density, yield_strength, hardening_modulus,
        viscoplastic_viscosity. None for the rigid floor."""
        f, b = self.floor, self.ball
        if not f.deformable:
            return None
        own = f.material_form is not None
        src = f if own else b
        return {"youngs_modulus": src.youngs_modulus, "poisson_ratio": src.poisson_ratio,
                "lame_lambda": src.lame_lambda, "lame_mu": src.lame_mu,
                "density": b.density if f.density is None else f.density,
                "yield_strength": b.yield_strength if f.yield_strength is None else f.yield_strength,
                "hardening_modulus": b.hardening_modulus if f.hardening_modulus is None else f.hardening_modulus,
                "viscoplastic_viscosity": (b.viscoplastic_viscosity if f.viscoplastic_viscosity is None
                                           else f.viscoplastic_viscosity)}

    @property
    def time_step(self) -> float:
        """Time step in s: time.dt, else time.cfl * size_contact / c_L, else the scheme's default (above)."""
        if self.time.dt is not None:
            return self.time.dt
        if self.time.cfl is None and self.contact.scheme in DEFAULT_STEPS_PER_CONTACT and self.impact_speed > 0:
            return self.hertz_impact().contact_time / DEFAULT_STEPS_PER_CONTACT[self.contact.scheme]
        cfl = DEFAULT_CFL[self.contact.scheme] if self.time.cfl is None else self.time.cfl
        return cfl * self.mesh.size_contact / self.ball.wave_speed

    # ------------------------------------------------------------------ conversions

    def to_dict(self) -> dict[str, Any]:
        """The resolved scene as a nested dict (defaults filled in, None values and derived values left out).

        The ball material appears in the form it was given (E and nu, or lambda and mu).
        """
        return SCHEMA.to_dict(self)

    def to_toml(self) -> str:
        """`to_dict()` as TOML text (loads back to the same scene)."""
        top = {k: v for k, v in self.to_dict().items() if not isinstance(v, dict)}
        lines = [f"{k} = {toml_value(v)}" for k, v in top.items()]
        for sec, table in self.to_dict().items():
            if isinstance(table, dict):
                lines += ["", f"[{sec}]", *(f"{k} = {toml_value(v)}" for k, v in table.items())]
        return "\n".join(lines) + "\n"

    def digest(self, exclude: Iterable[str] = ()) -> str:
        """sha256 hex digest of the canonical JSON of `to_dict()`.

        Args:
            exclude: sections ("output") or dotted keys ("contact.max_it") left out of the digest.
        """
        data = self.to_dict()
        for item in exclude:
            head, _, tail = item.partition(".")
            if tail:
                data.get(head, {}).pop(tail, None)
            else:
                data.pop(head, None)
        text = json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
        return hashlib.sha256(text.encode("ascii")).hexdigest()

    def with_overrides(self, overrides: Sequence[str]) -> Scene:
        """A new validated scene: this scene's input with `overrides` ("section.key=value") applied.

        Derived defaults (mesh.size_far, output.directory, ...) are derived again from the new values.
        """
        return SCHEMA.build(self._raw, source=self.source, stem=self.name, overrides=overrides)


# ------------------------------------------------------------------------------- the model's kinematics


def _motion(v) -> dict:
    """What breaks the symmetries of a scene: an oblique incidence angle (degrees), a spin (rad/s), and friction,
    which the axisymmetric model carries for an elastic ball only (absent keys count as zero)."""
    get = v.get if isinstance(v, dict) else (lambda k, d=None: d)
    angle = get("ball.angle", 0.0) or 0.0
    spin = tuple(get("ball.spin", (0.0, 0.0, 0.0)) or (0.0, 0.0, 0.0))
    return {"angle": float(angle), "spin": spin, "friction": float(get("contact.friction", 0.0) or 0.0)}


def _kinematics_of(values: dict) -> tuple[str, str]:
    """(kinematics, reason) from the flat values of a scene."""
    asked = values["geometry.kinematics"]
    motion = _motion(values)
    oblique = motion["angle"] != 0.0
    spinning = any(w != 0.0 for w in motion["spin"])
    if asked == "axisymmetric":
        return "axisymmetric", "geometry.kinematics = 'axisymmetric' given"
    if asked == "3d":
        return "3d", "geometry.kinematics = '3d' given"
    if oblique or spinning:
        why = " and ".join(w for w, on in (("an oblique impact", oblique), ("a spin", spinning)) if on)
        return "3d", f"geometry.kinematics = 'auto': {why} is not axisymmetric"
    if motion["friction"] > 0.0 and values.get("ball.model", "elastic") != "elastic":
        return "3d", ("geometry.kinematics = 'auto': friction (contact.friction > 0) on a j2 ball has no "
                      "axisymmetric form (the axisymmetric radial micro-slip is the elastic ball's)")
    if motion["friction"] > 0.0:
        return "axisymmetric", ("geometry.kinematics = 'auto': a normal impact with friction (contact.friction > 0) "
                                "stays axisymmetric: radial micro-slip, no spin")
    return "axisymmetric", ("geometry.kinematics = 'auto': a normal impact of a ball of revolution on an "
                            "axisymmetric floor with no spin")


def _symmetry_of(values: dict) -> tuple[str | None, str]:
    """(symmetry, reason) of the 3D model from the flat values (None for the axisymmetric model)."""
    if _kinematics_of(values)[0] != "3d":
        return None, "axisymmetric model"
    asked = values["geometry.symmetry"]
    motion = _motion(values)
    wx, wy, wz = motion["spin"]
    in_plane = wx == 0.0 and wz == 0.0  # motion in the x-z plane, spin about y only
    normal = motion["angle"] == 0.0 and wy == 0.0 and in_plane
    smallest = "quarter" if normal else ("half" if in_plane else "none")
    if asked == "auto":
        return smallest, f"geometry.symmetry = 'auto': the smallest model the motion allows ({smallest})"
    return asked, f"geometry.symmetry = {asked!r} given"


def resolve_kinematics(scene) -> tuple[str, str]:
    """(kinematics, reason) of a Scene."""
    return _kinematics_of(_flat(scene))


def resolve_symmetry(scene) -> tuple[str | None, str]:
    """(symmetry, reason) of a Scene; None for the axisymmetric model."""
    return _symmetry_of(_flat(scene))


def _flat(scene) -> dict:
    """The flat "section.key" values that the kinematics depend on."""
    return {"geometry.kinematics": scene.geometry.kinematics, "geometry.symmetry": scene.geometry.symmetry,
            "ball.angle": scene.ball.angle, "ball.spin": scene.ball.spin, "contact.friction": scene.contact.friction,
            "ball.model": scene.ball.model}


def _symmetry_broken(v) -> str | None:
    """Why the asked symmetry is broken by the scene's motion, or None."""
    if _kinematics_of(v)[0] != "3d" or v["geometry.symmetry"] in ("auto", "none"):
        return None
    motion = _motion(v)
    wx, wy, wz = motion["spin"]
    asked = v["geometry.symmetry"]
    if asked == "half" and (wx != 0.0 or wz != 0.0):
        return (f"geometry.symmetry = 'half' keeps the motion in the x-z plane (spin about y only), but ball.spin = "
                f"{list(motion['spin'])} turns about x or z: use geometry.symmetry = 'none' or 'auto'")
    if asked == "quarter" and (motion["angle"] != 0.0 or any(w != 0.0 for w in motion["spin"])):
        return (f"geometry.symmetry = 'quarter' models a normal impact without spin, but ball.angle = "
                f"{motion['angle']} and ball.spin = {list(motion['spin'])}: use geometry.symmetry = 'half', "
                "'none' or 'auto'")
    return None


# the 3D model so far: an elastic or j2 ball on the rigid plane, with an impulse scheme
THREE_D_REFUSED = (
    ("floor.model", lambda v: v["floor.model"] != "rigid",
     "a deformable floor has no 3D form yet (the rigid plane only): use floor.model = 'rigid' or "
     "geometry.kinematics = 'axisymmetric'"),
    ("contact.scheme", lambda v: v["contact.scheme"] == "redistributed_newmark",
     "the 3D step needs an impulse scheme: contact.scheme = 'redistributed' or 'thesis'"),
    ("contact.operator", lambda v: v["contact.operator"] == "consistent",
     "the 3D contact acts on the nodes (contact.operator = 'lumped')"),
    ("stress.enabled", lambda v: bool(v["stress.enabled"]),
     "stress recovery is axisymmetric so far: set stress.enabled = false (fields.xdmf carries u and v in 3D)"),
    ("mesh.degree", lambda v: v["mesh.degree"] != 1,
     "the 3D ball is meshed with P1 tetrahedra so far: mesh.degree = 1"),
    ("ball.impacts", lambda v: v["ball.impacts"] > 1 and (v["ball.angle"] != 0.0 or v["contact.friction"] > 0.0
                                                         or any(w != 0.0 for w in v["ball.spin"])),
     "the relaunch after each impact sends the ball back along the normal only: ball.impacts = 1 for an oblique, "
     "spinning or frictional 3D impact"),
)


def _three_d_rules() -> tuple:
    rules = []
    for name, broken, cure in THREE_D_REFUSED:
        rules.append(Rule(("geometry.kinematics", name),
                          lambda v, b=broken: _kinematics_of(v)[0] == "3d" and b(v),
                          lambda v, n=name, c=cure: f"{n} = {fmt(v[n])} in 3D ({_kinematics_of(v)[1]}): {c}"))
    rules.append(Rule(("geometry.kinematics", "geometry.symmetry"),
                      lambda v: _kinematics_of(v)[0] != "3d" and v["geometry.symmetry"] != "auto",
                      lambda v: f"geometry.symmetry = {fmt(v['geometry.symmetry'])} is a symmetry of the 3D model, "
                                f"but the run is axisymmetric ({_kinematics_of(v)[1]}): set "
                                "geometry.kinematics = '3d' or leave geometry.symmetry = 'auto'"))
    rules.append(Rule(("geometry.symmetry",), lambda v: _symmetry_broken(v) is not None,
                      lambda v: _symmetry_broken(v)))
    rules.append(Rule(("geometry.kinematics", "ball.angle", "ball.spin"),
                      lambda v: v["geometry.kinematics"] == "axisymmetric" and (
                          v["ball.angle"] != 0.0 or any(w != 0.0 for w in v["ball.spin"])),
                      lambda v: "geometry.kinematics = 'axisymmetric' models a normal impact without spin, but "
                                f"ball.angle = {fmt(v['ball.angle'])}, ball.spin = {fmt(list(v['ball.spin']))}: use "
                                "geometry.kinematics = '3d' or 'auto'"))
    for name, broken, cure in AXISYMMETRIC_FRICTION_REFUSED:
        rules.append(Rule(("geometry.kinematics", "contact.friction", name),
                          lambda v, b=broken: (_kinematics_of(v)[0] == "axisymmetric" and v["contact.friction"] > 0.0
                                               and b(v)),
                          lambda v, n=name, c=cure: f"{n} = {fmt(v[n])} with contact.friction = "
                                                    f"{fmt(v['contact.friction'])} in the axisymmetric model "
                                                    f"({_kinematics_of(v)[1]}): {c}"))
    return tuple(rules)


# axisymmetric friction so far: the active-set step of an elastic ball on the rigid plane (solve/active_set.py)
AXISYMMETRIC_FRICTION_REFUSED = (
    ("ball.model", lambda v: v["ball.model"] != "elastic",
     "the axisymmetric friction step is the elastic ball's; the j2 ball with friction runs in 3D (its Newton step): "
     "use geometry.kinematics = '3d' or 'auto', or ball.model = 'elastic'"),
    ("floor.model", lambda v: v["floor.model"] != "rigid",
     "friction acts against the rigid floor only so far: use floor.model = 'rigid', or contact.friction = 0 for a "
     "deformable floor"),
    ("contact.scheme", lambda v: v["contact.scheme"] == "redistributed_newmark",
     "the friction step needs an impulse scheme: contact.scheme = 'redistributed' or 'thesis'"),
    ("contact.operator", lambda v: v["contact.operator"] == "consistent",
     "the friction step acts on the nodes: contact.operator = 'lumped'"),
    ("mesh.degree", lambda v: v["mesh.degree"] != 1,
     "the friction step is built and tested on P1 elements: mesh.degree = 1"),
    ("ball.impacts", lambda v: v["ball.impacts"] > 1,
     "the relaunch does not carry the friction state: ball.impacts = 1 with friction"),
    ("solver.step", lambda v: v["solver.step"] == "newton",
     "the axisymmetric friction step is its own active-set solver (the Newton step's friction is the 3D model's): "
     "solver.step = 'auto', or geometry.kinematics = '3d'"),
)


# ------------------------------------------------------------------------------- cross-key declarations


def _complete_material(form: str, v: dict[str, float]) -> dict[str, float]:
    """E, nu, lambda and mu from whichever pair was given."""
    if form == "youngs":
        lam, mu = lame_from_young(v["youngs_modulus"], v["poisson_ratio"])
        return {"lame_lambda": lam, "lame_mu": mu}
    e, nu = young_from_lame(v["lame_lambda"], v["lame_mu"])
    return {"youngs_modulus": e, "poisson_ratio": nu}


GROUPS = (
    Group("ball", (("youngs_modulus", "poisson_ratio"), ("lame_lambda", "lame_mu")), ("youngs", "lame"),
          record="material_form", complete=_complete_material),
    Group("floor", (("youngs_modulus", "poisson_ratio"), ("lame_lambda", "lame_mu")), ("youngs", "lame"),
          record="material_form", complete=_complete_material),
    Group("time", (("dt",), ("cfl",)), ("dt", "cfl")),
)

FLOOR_MATERIAL_KEYS = ("youngs_modulus", "poisson_ratio", "lame_lambda", "lame_mu", "density", "yield_strength",
                       "hardening_modulus", "viscoplastic_viscosity")
FLOOR_J2_KEYS = ("yield_strength", "hardening_modulus", "viscoplastic_viscosity")


RULES = (
    Rule(("stress.enabled", "ball.model"),
         lambda v: v["stress.enabled"] and v["ball.model"] != "elastic",
         lambda v: f"stress.enabled = true recovers Hooke's stress of the displacement, which is the elastic ball's "
                   f"(ball.model = {fmt(v['ball.model'])}): the j2 ball's stress, plastic strain and von Mises stress "
                   "are written by the run itself (fields.xdmf, plastic_snapshots.npz); set stress.enabled = false"),
    Rule(("floor.model", "contact.operator"),
         lambda v: v["floor.model"] != "rigid" and v["contact.operator"] == "consistent",
         lambda v: f"floor.model = {fmt(v['floor.model'])} needs contact.operator = 'lumped' (got 'consistent'): "
                   "the consistent operator is the rigid plane's"),
    Rule(("floor.model", "floor.support"),
         lambda v: v["floor.model"] == "rigid" and (
             v["floor.support"] != "fixed" or v["floor.shape"] != "cylinder"
             or any(v.get(f"floor.{k}") is not None for k in FLOOR_MATERIAL_KEYS)),
         lambda v: "floor.model = 'rigid' has no material, no support and no shape, but "
                   + ", ".join([f"floor.{k} = {fmt(v[f'floor.{k}'])}" for k in FLOOR_MATERIAL_KEYS
                                if v.get(f"floor.{k}") is not None]
                               + ([f"floor.support = {fmt(v['floor.support'])}"] if v["floor.support"] != "fixed"
                                  else [])
                               + ([f"floor.shape = {fmt(v['floor.shape'])}"] if v["floor.shape"] != "cylinder"
                                  else []))
                   + " given: set floor.model = 'elastic' or 'j2'"),
    Rule(("ball.impacts", "floor.support"),
         lambda v: v["ball.impacts"] > 1 and v["floor.model"] != "rigid" and v["floor.support"] == "free",
         lambda v: f"ball.impacts = {v['ball.impacts']} relaunches the ball at the same spot, but floor.support = "
                   "'free' lets the floor fly off after the first impact: use ball.impacts = 1, or a floor that "
                   "stays ('fixed' or 'absorbing')"),
    Rule(("floor.shape", "floor.support"),
         lambda v: v["floor.shape"] == "sphere" and v["floor.model"] != "rigid" and v["floor.support"] != "free",
         lambda v: "floor.shape = 'sphere' is a second ball, which moves as a whole: it needs floor.support = 'free' "
                   f"(got {fmt(v['floor.support'])})"),
    Rule(("floor.model",),
         lambda v: v["floor.model"] == "elastic" and any(v.get(f"floor.{k}") is not None for k in FLOOR_J2_KEYS),
         lambda v: "floor.model = 'elastic' has no plasticity, but "
                   + ", ".join(f"floor.{k} = {fmt(v[f'floor.{k}'])}" for k in FLOOR_J2_KEYS
                               if v.get(f"floor.{k}") is not None)
                   + " given: set floor.model = 'j2'"),
    Rule(("ball.drop_height", "gravity"),
         lambda v: v["ball.drop_height"] > 0.0 and v["gravity"] == 0.0,
         lambda v: f"ball.drop_height = {fmt(v['ball.drop_height'])} needs gravity > 0 (gravity = "
                   f"{fmt(v['gravity'])}): set gravity (e.g. 9.81) or give the impact speed as ball.speed"),
    Rule(("ball.speed", "ball.drop_height", "gravity"),
         lambda v: v["ball.speed"] == 0.0 and v["ball.drop_height"] == 0.0 and v["gravity"] == 0.0,
         lambda v: f"ball.speed = {fmt(v['ball.speed'])} with ball.drop_height = "
                   f"{fmt(v['ball.drop_height'])} and gravity = {fmt(v['gravity'])}: nothing happens; "
                   "give ball.speed > 0, or gravity > 0"),
    Rule(("solver.ksp_type", "solver.pc_type"),
         lambda v: v["solver.ksp_type"] == "preonly" and v["solver.pc_type"] not in ("cholesky", "lu"),
         lambda v: f"solver.ksp_type = 'preonly' needs solver.pc_type 'cholesky' or 'lu' "
                   f"(got solver.pc_type = {fmt(v['solver.pc_type'])})"),
    Rule(("output.fields", "stress.enabled"),
         lambda v: not v["stress.enabled"] and any(f in STRESS_FIELDS for f in v["output.fields"]),
         lambda v: f"output.fields = {fmt(list(v['output.fields']))} contains "
                   f"{', '.join(repr(f) for f in v['output.fields'] if f in STRESS_FIELDS)}, which needs "
                   "stress.enabled = true (got false): set stress.enabled = true"),
    Rule(("contact.operator", "contact.solver"),
         lambda v: v["contact.operator"] == "consistent" and v["contact.solver"] == "tao",
         lambda v: "contact.operator = 'consistent' makes the LCP matrix non-symmetric, which is no QP for TAO: "
                   "use contact.solver = 'pgs' or 'active_set'"),
    Rule(("ball.model", "contact.scheme"),
         lambda v: v["ball.model"] != "elastic" and v["contact.scheme"] == "redistributed_newmark",
         lambda v: f"ball.model = {fmt(v['ball.model'])} needs an impulse scheme for its Newton step: contact.scheme "
                   "= 'redistributed' or 'thesis' (got 'redistributed_newmark')"),
    Rule(("ball.model", "contact.operator"),
         lambda v: v["ball.model"] != "elastic" and v["contact.operator"] == "consistent",
         lambda v: f"ball.model = {fmt(v['ball.model'])} puts the contact into the Newton step as bounds on the "
                   "lumped gaps: contact.operator = 'lumped' (got 'consistent')"),
    Rule(("ball.model", "solver.step"),
         lambda v: v["ball.model"] != "elastic" and v["solver.step"] == "linear",
         lambda v: f"solver.step = 'linear' needs a linear material (ball.model = {fmt(v['ball.model'])}): use "
                   "solver.step = 'auto' or 'newton'"),
    Rule(("solver.step", "contact.scheme"),
         lambda v: v["solver.step"] == "newton" and v["contact.scheme"] == "redistributed_newmark",
         lambda v: "solver.step = 'newton' needs an impulse scheme: contact.scheme = 'redistributed' or 'thesis' "
                   "(got 'redistributed_newmark')"),
    Rule(("solver.step", "contact.operator"),
         lambda v: v["solver.step"] == "newton" and v["contact.operator"] == "consistent",
         lambda v: "solver.step = 'newton' needs contact.operator = 'lumped' (got 'consistent')"),
    Rule(("ball.impacts", "time.end"),
         lambda v: v["ball.impacts"] > 1 and v["time.end"] is not None,
         lambda v: f"ball.impacts = {v['ball.impacts']} ends each impact at its separation: leave time.end unset "
                   f"(got time.end = {fmt(v['time.end'])})"),
)


RULES = RULES + _three_d_rules()


SECTIONS = {"ball": BallConfig, "floor": FloorConfig, "geometry": GeometryConfig, "mesh": MeshConfig,
            "time": TimeConfig, "viscosity": ViscosityConfig, "contact": ContactConfig, "solver": SolverConfig,
            "newton": NewtonConfig, "output": OutputConfig, "stress": StressConfig}
SCHEMA = Schema(Scene, SECTIONS, GROUPS, RULES)


# ------------------------------------------------------------------------------------------ public API


def scene_from_dict(data: dict[str, Any], source: str = "<dict>", *, overrides: Sequence[str] = (),
                    name: str = DICT_SCENE_NAME) -> Scene:
    """Validate a nested dict (as tomllib would return it) into a Scene.

    Args:
        data: {"gravity": ..., "ball": {...}, ...}; None values count as not given.
        source: where the data came from, for messages.
        overrides: "section.key=value" strings applied first.
        name: scene name when `data` has no "name".

    Raises:
        SceneError: every problem found.
    """
    return SCHEMA.build(data, source=source, stem=name, overrides=overrides)


def load_scene(path: str | Path | None = None, overrides: Sequence[str] = ()) -> Scene:
    """Read, override and validate a TOML scene file.

    Args:
        path: the scene file; None for the bundled default, scenes/thesis.toml.
        overrides: "section.key=value" strings (the CLI's --set), values parsed as TOML.

    Raises:
        SceneError: every problem found (syntax errors alone, with their line number).
    """
    file = DEFAULT_SCENE if path is None else Path(path)
    source = str(file)
    try:
        raw = file.read_bytes()
    except FileNotFoundError:
        raise SceneError([f"scene file not found: {file}"], source) from None
    except OSError as exc:
        raise SceneError([f"cannot read scene file {file}: {exc.strerror}"], source) from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise SceneError([f"{file.name}: not UTF-8 text (byte {exc.start})"], source) from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError([f"{file.name}: TOML syntax error: {exc}"], source) from None
    return SCHEMA.build(data, source=source, stem=file.stem, overrides=overrides)
