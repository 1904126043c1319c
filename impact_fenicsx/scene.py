"""Scene files: one TOML file describes one run of a ball hitting a rigid floor.

`load_scene(path, overrides)` reads a TOML file (the bundled `scenes/thesis.toml` when `path` is None),
applies command line overrides ("section.key=value", from `--set`) and returns a frozen, validated `Scene`.
Every problem found (syntax, unknown keys, types, ranges, incompatible combinations) is collected and
raised together in one `SceneError`, before any simulation work starts.

The schema is declarative: each key is one line in its section's dataclass below, giving its kind, default
and allowed range (`_key(...)`); cross-key rules live in `_GROUPS` (alternative forms of the same data)
and `_RULES` (incompatible combinations). SI units throughout.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import hashlib
import json
import math
import re
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "DEFAULT_SCENE",
    "STRESS_FIELDS",
    "BallConfig",
    "ContactConfig",
    "MeshConfig",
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

DEFAULT_SCENE = Path(__file__).resolve().parents[1] / "scenes" / "thesis.toml"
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

# Kinds of values.
FLOAT, INT, BOOL, STR, STR_LIST, STEPS_OR_SECONDS = "float", "int", "bool", "str", "list of str", "steps|time"
_STEM = "__stem__"  # pseudo key holding the scene file stem while defaults are resolved


class SceneError(ValueError):
    """An invalid scene; `errors` lists every problem found, one string each."""

    def __init__(self, errors: Sequence[str], source: str = "<dict>") -> None:
        self.errors = list(errors)
        self.source = source
        n = len(self.errors)
        head = f"{source}: {n} problem{'' if n == 1 else 's'} in the scene:"
        super().__init__("\n".join([head, *(f"  {e}" for e in self.errors)]))


# ---------------------------------------------------------------------------------------------- schema


@dataclass(frozen=True)
class _Ref:
    """A bound given by another key's value times `factor`, e.g. ball.radius/4."""

    key: str
    factor: float = 1.0
    label: str = ""

    def text(self) -> str:
        """How the bound reads in messages."""
        return self.label or (self.key if self.factor == 1.0 else f"{self.factor:g}*{self.key}")


@dataclass(frozen=True)
class _Spec:
    """Kind, default and allowed values of one key."""

    kind: str
    default: Any = None  # a value, None (optional / derived later), or a callable(values) -> value
    gt: float | _Ref | None = None
    ge: float | _Ref | None = None
    lt: float | _Ref | None = None
    le: float | _Ref | None = None
    choices: tuple = ()  # allowed values (allowed items for STR_LIST)
    nonempty: bool = False


def _key(kind: str, default: Any = None, **limits: Any) -> Any:
    """Declare one scene key (a dataclass field carrying its `_Spec`)."""
    return field(metadata={"spec": _Spec(kind, default, **limits)})


def _section() -> Any:
    """Declare a section field of `Scene`."""
    return field(metadata={"section": True})


@dataclass(frozen=True)
class BallConfig:
    """[ball]: geometry, material and motion of the ball."""

    radius: float = _key(FLOAT, 0.01, gt=0.0, le=10.0)  # m
    density: float = _key(FLOAT, 7850.0, gt=0.0)  # kg/m^3
    youngs_modulus: float = _key(FLOAT, None, gt=0.0)  # Pa (E)
    poisson_ratio: float = _key(FLOAT, None, gt=-1.0, lt=0.5)  # 1 (nu)
    lame_lambda: float = _key(FLOAT, 121e9, gt=_Ref("ball.lame_mu", -2.0 / 3.0, "-2/3*ball.lame_mu"))  # Pa
    lame_mu: float = _key(FLOAT, 80.8e9, gt=0.0)  # Pa (shear modulus)
    yield_strength: float = _key(FLOAT, 2e9, gt=0.0)  # Pa
    speed: float = _key(FLOAT, 2.0, ge=0.0, lt=1e4)  # m/s, speed at first contact when drop_height = 0
    drop_height: float = _key(FLOAT, 0.0, ge=0.0)  # m, free fall height above first contact
    material_form: str = "lame"  # which pair was given: "youngs" (E, nu) or "lame" (lambda, mu)

    @property
    def wave_speed(self) -> float:
        """Longitudinal (P) wave speed c_L = sqrt((lambda + 2 mu) / rho), m/s."""
        return math.sqrt((self.lame_lambda + 2.0 * self.lame_mu) / self.density)

    @property
    def shear_wave_speed(self) -> float:
        """Shear (S) wave speed c_T = sqrt(mu / rho), m/s."""
        return math.sqrt(self.lame_mu / self.density)

    @property
    def bulk_modulus(self) -> float:
        """Bulk modulus K = lambda + 2/3 mu, Pa."""
        return self.lame_lambda + 2.0 * self.lame_mu / 3.0

    @property
    def mass(self) -> float:
        """Mass of the whole ball, kg."""
        return 4.0 / 3.0 * math.pi * self.radius**3 * self.density


@dataclass(frozen=True)
class MeshConfig:
    """[mesh]: element sizes and degree."""

    size_contact: float = _key(FLOAT, 40e-6, gt=0.0, lt=_Ref("ball.radius", 0.25, "ball.radius/4"))  # m
    size_far: float = _key(FLOAT, lambda v: min(1e-3, v["ball.radius"] / 10.0),
                           ge=_Ref("mesh.size_contact"), le=_Ref("ball.radius"))  # m
    refine_radius: float | None = _key(FLOAT, None, gt=0.0, le=_Ref("ball.radius"))  # m; None: solver derives
    degree: int = _key(INT, 1, choices=(1, 2))  # polynomial degree of the displacement


@dataclass(frozen=True)
class TimeConfig:
    """[time]: time step and end of the run (see `Scene.time_step` for the step actually used)."""

    dt: float | None = _key(FLOAT, None, gt=0.0)  # s; None: cfl * size_contact / c_L
    cfl: float | None = _key(FLOAT, None, gt=0.0, le=1000.0)  # 1; None: 0.25 unless dt is given
    end: float | None = _key(FLOAT, None, gt=0.0)  # s; None: until separation plus a margin
    max_steps: int = _key(INT, 10_000_000, ge=1)  # steps


@dataclass(frozen=True)
class ViscosityConfig:
    """[viscosity]: Kelvin-Voigt numerical viscosity (thesis eq. 1.25 / 4.3)."""

    lambda_v: float = _key(FLOAT, 0.0, ge=0.0)  # Pa s
    mu_v: float = _key(FLOAT, 0.0, ge=0.0)  # Pa s


@dataclass(frozen=True)
class ContactConfig:
    """[contact]: Signorini contact as a linear complementarity problem per step."""

    scheme: str = _key(STR, "redistributed", choices=("thesis", "redistributed", "redistributed_newmark"))
    solver: str = _key(STR, "tao", choices=("tao", "pgs", "active_set"))
    operator: str = _key(STR, "lumped", choices=("lumped", "consistent"))  # contact operator B (eq. 3.3)
    tao_type: str = _key(STR, "tron", choices=("tron", "gpcg", "bnls", "blmvm", "bncg"))
    tol: float = _key(FLOAT, 1e-10, gt=0.0, lt=1.0)  # 1, LCP tolerance relative to the largest free gap
    max_it: int = _key(INT, 500, ge=1)  # iterations
    candidate_factor: float = _key(FLOAT, 3.0, ge=1.0, le=100.0)  # 1, times the predicted Hertz radius
    energy_tolerance: float = _key(FLOAT, 1e-3, gt=0.0)  # 1, allowed relative energy growth


@dataclass(frozen=True)
class SolverConfig:
    """[solver]: linear solver of the implicit step (PETSc options -step_ksp_type etc.)."""

    # default: a direct solve (LU of the 2x2-block matrix, factorised once); the study found it the fastest
    # at every step size here (CG + Jacobi 3.6x slower at 1 h/c_L, 22x at 64 h/c_L)
    ksp_type: str = _key(STR, "preonly", choices=("cg", "preonly", "gmres", "minres"))
    pc_type: str = _key(STR, "lu", choices=("jacobi", "gamg", "cholesky", "lu", "bjacobi", "icc", "none", "sor"))
    rtol: float = _key(FLOAT, 1e-10, gt=0.0, lt=1.0)  # 1
    atol: float = _key(FLOAT, 1e-50, ge=0.0)  # residual norm, N (force units)
    max_it: int = _key(INT, 10000, ge=1)  # iterations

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
class OutputConfig:
    """[output]: what is written, how often, and where."""

    xdmf: bool = _key(BOOL, False)
    every: int = _key(INT, 50, ge=1)  # steps between XDMF frames
    history_every: int | None = _key(INT, None, ge=1)  # steps between history rows; None: about 2000 rows
    fields: tuple[str, ...] = _key(STR_LIST, (), choices=OUTPUT_FIELDS)
    report: bool = _key(BOOL, False)
    checkpoint_every: int | str | None = _key(STEPS_OR_SECONDS, None)  # steps (int) or wall time "600s"
    directory: str = _key(STR, lambda v: f"runs/{v['name']}", nonempty=True)  # relative to the cwd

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

    enabled: bool = _key(BOOL, False)
    recovery: str = _key(STR, "quadrature", choices=("nodal_average", "l2_projection", "quadrature"))
    every: int = _key(INT, 10, ge=1)  # steps between recoveries


@dataclass(frozen=True)
class Scene:
    """One validated run description; build it with `load_scene` or `scene_from_dict`."""

    name: str = _key(STR, lambda v: v[_STEM], nonempty=True)
    description: str = _key(STR, "")
    gravity: float = _key(FLOAT, 0.0, ge=0.0, le=1000.0)  # m/s^2, body force -rho g e_z; 0 = off
    ball: BallConfig = _section()
    mesh: MeshConfig = _section()
    time: TimeConfig = _section()
    viscosity: ViscosityConfig = _section()
    contact: ContactConfig = _section()
    solver: SolverConfig = _section()
    output: OutputConfig = _section()
    stress: StressConfig = _section()
    source: str = field(default="<dict>", compare=False)  # file path, or "<dict>"
    _raw: dict = field(default_factory=dict, compare=False, repr=False)  # the input (after overrides)

    # ------------------------------------------------------------------ derived values (not in to_dict)

    @property
    def impact_speed(self) -> float:
        """Speed at first contact, sqrt(speed^2 + 2 g h), m/s."""
        return math.sqrt(self.ball.speed**2 + 2.0 * self.gravity * self.ball.drop_height)

    @property
    def wave_speed(self) -> float:
        """Longitudinal wave speed c_L of the ball, m/s."""
        return self.ball.wave_speed

    @property
    def time_step(self) -> float:
        """Time step in s: time.dt, else time.cfl * size_contact / c_L, else the scheme's default (above)."""
        if self.time.dt is not None:
            return self.time.dt
        if self.time.cfl is None and self.contact.scheme in DEFAULT_STEPS_PER_CONTACT and self.impact_speed > 0:
            from .hertz import HertzImpact

            b = self.ball
            t_c = HertzImpact(b.radius, b.density, b.youngs_modulus, b.poisson_ratio, self.impact_speed).contact_time
            return t_c / DEFAULT_STEPS_PER_CONTACT[self.contact.scheme]
        cfl = DEFAULT_CFL[self.contact.scheme] if self.time.cfl is None else self.time.cfl
        return cfl * self.mesh.size_contact / self.ball.wave_speed

    # ------------------------------------------------------------------ conversions

    def to_dict(self) -> dict[str, Any]:
        """The resolved scene as a nested dict (defaults filled in, None values and derived values left out).

        The ball material appears in the form it was given (E and nu, or lambda and mu).
        """
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if "spec" in f.metadata:
                value = getattr(self, f.name)
                if value is not None:
                    out[f.name] = _plain(value)
            elif "section" in f.metadata:
                out[f.name] = _section_dict(f.name, getattr(self, f.name))
        return out

    def to_toml(self) -> str:
        """`to_dict()` as TOML text (loads back to the same scene)."""
        top = {k: v for k, v in self.to_dict().items() if not isinstance(v, dict)}
        lines = [f"{k} = {_toml_value(v)}" for k, v in top.items()]
        for sec, table in self.to_dict().items():
            if isinstance(table, dict):
                lines += ["", f"[{sec}]", *(f"{k} = {_toml_value(v)}" for k, v in table.items())]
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
        return _build(self._raw, source=self.source, stem=self.name, overrides=overrides)


# ------------------------------------------------------------------------------- cross-key declarations


@dataclass(frozen=True)
class _Group:
    """Alternative forms of the same data in one section: give keys of one form only, all of them."""

    section: str
    forms: tuple[tuple[str, ...], ...]
    names: tuple[str, ...]  # form names, stored in `record` when given
    record: str | None = None  # dataclass field recording the form used
    complete: Callable[[str, dict[str, float]], dict[str, float]] | None = None  # fills the other forms


def _complete_material(form: str, v: dict[str, float]) -> dict[str, float]:
    """E, nu, lambda and mu from whichever pair was given."""
    if form == "youngs":
        e, nu = v["youngs_modulus"], v["poisson_ratio"]
        return {"lame_lambda": e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)), "lame_mu": e / (2.0 * (1.0 + nu))}
    lam, mu = v["lame_lambda"], v["lame_mu"]
    return {"youngs_modulus": mu * (3.0 * lam + 2.0 * mu) / (lam + mu),
            "poisson_ratio": lam / (2.0 * (lam + mu))}


_GROUPS = (
    _Group("ball", (("youngs_modulus", "poisson_ratio"), ("lame_lambda", "lame_mu")), ("youngs", "lame"),
           record="material_form", complete=_complete_material),
    _Group("time", (("dt",), ("cfl",)), ("dt", "cfl")),
)


@dataclass(frozen=True)
class _Rule:
    """An incompatible combination: checked when all `keys` hold valid values."""

    keys: tuple[str, ...]
    violated: Callable[[dict[str, Any]], bool]
    message: Callable[[dict[str, Any]], str]


_RULES = (
    _Rule(("ball.drop_height", "gravity"),
          lambda v: v["ball.drop_height"] > 0.0 and v["gravity"] == 0.0,
          lambda v: f"ball.drop_height = {_fmt(v['ball.drop_height'])} needs gravity > 0 (gravity = "
                    f"{_fmt(v['gravity'])}): set gravity (e.g. 9.81) or give the impact speed as ball.speed"),
    _Rule(("ball.speed", "ball.drop_height", "gravity"),
          lambda v: v["ball.speed"] == 0.0 and v["ball.drop_height"] == 0.0 and v["gravity"] == 0.0,
          lambda v: f"ball.speed = {_fmt(v['ball.speed'])} with ball.drop_height = "
                    f"{_fmt(v['ball.drop_height'])} and gravity = {_fmt(v['gravity'])}: nothing happens; "
                    "give ball.speed > 0, or gravity > 0"),
    _Rule(("solver.ksp_type", "solver.pc_type"),
          lambda v: v["solver.ksp_type"] == "preonly" and v["solver.pc_type"] not in ("cholesky", "lu"),
          lambda v: f"solver.ksp_type = 'preonly' needs solver.pc_type 'cholesky' or 'lu' "
                    f"(got solver.pc_type = {_fmt(v['solver.pc_type'])})"),
    _Rule(("output.fields", "stress.enabled"),
          lambda v: not v["stress.enabled"] and any(f in STRESS_FIELDS for f in v["output.fields"]),
          lambda v: f"output.fields = {_fmt(list(v['output.fields']))} contains "
                    f"{', '.join(repr(f) for f in v['output.fields'] if f in STRESS_FIELDS)}, which needs "
                    "stress.enabled = true (got false): set stress.enabled = true"),
    _Rule(("contact.operator", "contact.solver"),
          lambda v: v["contact.operator"] == "consistent" and v["contact.solver"] == "tao",
          lambda v: "contact.operator = 'consistent' makes the LCP matrix non-symmetric, which is no QP for TAO: "
                    "use contact.solver = 'pgs' or 'active_set'"),
    _Rule(("mesh.degree", "contact.scheme"),
          lambda v: v["mesh.degree"] != 1 and v["contact.scheme"] != "thesis",
          lambda v: f"mesh.degree = {v['mesh.degree']} needs contact.scheme = 'thesis' (got "
                    f"{_fmt(v['contact.scheme'])}): the redistributed lumped mass exists for P1 only"),
)


def _schema() -> tuple[dict[str, _Spec], dict[str, type], dict[str, _Spec]]:
    """(top-level key specs, section classes, dotted key -> spec in resolution order)."""
    top: dict[str, _Spec] = {}
    sections: dict[str, type] = {}
    ordered: dict[str, _Spec] = {}
    for f in dataclasses.fields(Scene):
        if "spec" in f.metadata:
            top[f.name] = ordered[f.name] = f.metadata["spec"]
        elif "section" in f.metadata:
            cls = _SECTION_CLASSES[f.name]
            sections[f.name] = cls
            for g in dataclasses.fields(cls):
                if "spec" in g.metadata:
                    ordered[f"{f.name}.{g.name}"] = g.metadata["spec"]
    return top, sections, ordered


_SECTION_CLASSES = {"ball": BallConfig, "mesh": MeshConfig, "time": TimeConfig, "viscosity": ViscosityConfig,
                    "contact": ContactConfig, "solver": SolverConfig, "output": OutputConfig,
                    "stress": StressConfig}
_TOP, _SECTIONS, _KEYS = _schema()


def _section_keys(section: str) -> list[str]:
    """Scene keys of one section, in order."""
    return [k.partition(".")[2] for k in _KEYS if k.startswith(section + ".")]


# ----------------------------------------------------------------------------------------- formatting


def _fmt(value: Any) -> str:
    """A value as it would read in TOML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "a table"
    return repr(value)


def _num(x: float) -> str:
    """A bound in messages."""
    return f"{x:.12g}"


def _plain(value: Any) -> Any:
    """Tuples to lists, for dicts and JSON."""
    return list(value) if isinstance(value, tuple) else value


def _toml_value(value: Any) -> str:
    """A scalar or list of strings as TOML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=True)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def _suggest(word: str, candidates: Iterable[str]) -> str | None:
    """The closest candidate, or None."""
    found = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return found[0] if found else None


def _section_dict(name: str, obj: Any) -> dict[str, Any]:
    """One section of `Scene.to_dict`."""
    skip: set[str] = set()
    for g in _GROUPS:
        if g.section == name and g.record is not None:
            active = getattr(obj, g.record)
            for form, form_name in zip(g.forms, g.names, strict=True):
                if form_name != active:
                    skip.update(form)
    out = {}
    for f in dataclasses.fields(obj):
        if "spec" in f.metadata and f.name not in skip:
            value = getattr(obj, f.name)
            if value is not None:
                out[f.name] = _plain(value)
    return out


# ----------------------------------------------------------------------------------------- conversion


class _Bad(Exception):
    """A value of the wrong kind (the message says what is expected)."""


_SECONDS = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*s\s*$")


def _to_int(value: Any) -> int:
    """An int, or an integral float."""
    if isinstance(value, bool):
        raise _Bad("expected an integer, got a boolean")
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        if math.isfinite(value) and value == int(value):
            return int(value)
        raise _Bad("expected an integer")
    raise _Bad(f"expected an integer, got {_kind_name(value)}")


def _convert(kind: str, value: Any) -> Any:
    """`value` as the Python type of `kind`; raises _Bad."""
    if kind == FLOAT:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _Bad(f"expected a number, got {_kind_name(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise _Bad("expected a finite number")
        return value
    if kind == INT:
        return _to_int(value)
    if kind == BOOL:
        if not isinstance(value, bool):
            raise _Bad(f"expected true or false, got {_kind_name(value)}")
        return value
    if kind == STR:
        if not isinstance(value, str):
            raise _Bad(f"expected a string, got {_kind_name(value)}")
        return value
    if kind == STR_LIST:
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise _Bad(f"expected a list of strings, got {_kind_name(value)}")
        return tuple(value)
    if kind == STEPS_OR_SECONDS:
        expected = "expected a number of steps >= 1 or a wall time like '600s'"
        if isinstance(value, str):
            m = _SECONDS.match(value)
            if not m or float(m.group(1)) <= 0.0:
                raise _Bad(expected)
            return f"{m.group(1)}s"
        try:
            steps = _to_int(value)
        except _Bad:
            raise _Bad(expected) from None
        if steps < 1:
            raise _Bad(expected)
        return steps
    raise AssertionError(kind)


def _kind_name(value: Any) -> str:
    """What a TOML value is, for messages."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, Mapping):
        return "a table"
    return type(value).__name__


# ------------------------------------------------------------------------------------------- checking


def _unknown(section: str | None, key: str, value: Any) -> str:
    """Message for an unknown key (section None: top level), with the nearest allowed name."""
    dotted = key if section is None else f"{section}.{key}"
    shown = "" if isinstance(value, Mapping) or value is None else f" (value {_fmt(value)})"
    if section is None:
        what = "section" if isinstance(value, Mapping) else "key"
        allowed = [*_TOP, *_SECTIONS]
        guess = _suggest(key, allowed)
        if guess is None:  # a key that belongs in a section?
            guess = next((k for k in _KEYS if k.endswith("." + key)), None) or _suggest(key, _KEYS)
    else:
        what = "key"
        allowed = _section_keys(section)
        guess = _suggest(key, allowed)
        guess = f"{section}.{guess}" if guess else None
        if guess is None:  # a key of another section, or of the top level?
            guess = next((k for k in _KEYS if k == key or k.endswith("." + key)), None)
    if guess is not None:
        return f"unknown {what} '{dotted}'{shown}; did you mean '{guess}'?"
    where = "at the top level" if section is None else f"in [{section}]"
    return f"unknown {what} '{dotted}'{shown}; allowed {where}: {', '.join(allowed)}"


def _bound_text(spec: _Spec, values: dict[str, Any], bad: set[str]) -> str:
    """'> 0 and <= ball.radius (= 0.01)' etc."""
    parts = []
    for op, bound in ((">", spec.gt), (">=", spec.ge), ("<", spec.lt), ("<=", spec.le)):
        if isinstance(bound, _Ref):
            ref = values.get(bound.key)
            shown = "" if ref is None or bound.key in bad else f" (= {_num(ref * bound.factor)})"
            parts.append(f"{op} {bound.text()}{shown}")
        elif bound is not None:
            parts.append(f"{op} {_num(bound)}")
    return " and ".join(parts)


def _in_bounds(spec: _Spec, value: float, values: dict[str, Any], bad: set[str], refs: bool) -> bool | None:
    """Whether `value` satisfies the constant (refs False) or the key-relative (refs True) bounds.

    None when a relative bound cannot be evaluated (its key is missing or invalid).
    """
    checks = ((spec.gt, lambda b: value > b), (spec.ge, lambda b: value >= b),
              (spec.lt, lambda b: value < b), (spec.le, lambda b: value <= b))
    for bound, holds in checks:
        if bound is None or isinstance(bound, _Ref) != refs:
            continue
        if isinstance(bound, _Ref):
            ref = values.get(bound.key)
            if bound.key in bad or ref is None:
                return None
            bound = ref * bound.factor
        if not holds(bound):
            return False
    return True


def _check_value(key: str, spec: _Spec, value: Any, note: str) -> str | None:
    """Choice and emptiness problems of one converted value, or None."""
    if spec.nonempty and value == "":
        return f"{key} = ''{note}: must not be empty"
    if not spec.choices:
        return None
    allowed = ", ".join(_fmt(c) for c in spec.choices)
    if spec.kind == STR_LIST:
        problems = []
        for item in value:
            if item not in spec.choices:
                guess = _suggest(item, spec.choices)
                hint = f"; did you mean {guess!r}?" if guess else ""
                problems.append(f"unknown item {item!r}{hint}")
        seen = [item for i, item in enumerate(value) if item in value[:i]]
        problems += [f"duplicate item {item!r}" for item in dict.fromkeys(seen)]
        if problems:
            return f"{key} = {_fmt(list(value))}{note}: {'; '.join(problems)} (allowed items: {allowed})"
        return None
    if value not in spec.choices:
        guess = _suggest(value, [str(c) for c in spec.choices]) if isinstance(value, str) else None
        hint = f"; did you mean {guess!r}?" if guess else ""
        return f"{key} = {_fmt(value)}{note}: must be one of {allowed}{hint}"
    return None


def _structure(data: Mapping[str, Any], errors: list[str]) -> dict[str, Any]:
    """Flat {dotted key: value} of the known keys given (None values count as not given)."""
    given: dict[str, Any] = {}
    for top, value in data.items():
        if top in _SECTIONS:
            if value is None:
                continue
            if not isinstance(value, Mapping):
                errors.append(f"{top} = {_fmt(value)}: expected a table [{top}]")
                continue
            keys = _section_keys(top)
            for key, sub in value.items():
                if key not in keys:
                    errors.append(_unknown(top, key, sub))
                elif sub is not None:
                    given[f"{top}.{key}"] = sub
        elif top in _TOP:
            if value is not None:
                given[top] = value
        else:
            errors.append(_unknown(None, top, value))
    return given


def _groups(given: dict[str, Any], errors: list[str]) -> tuple[set[str], dict[str, str | None]]:
    """Check the alternative forms; return (keys of unused forms, {group section: form name used})."""
    unused: set[str] = set()
    used: dict[str, str | None] = {}
    for g in _GROUPS:
        dotted = [[f"{g.section}.{k}" for k in form] for form in g.forms]
        present = [i for i, form in enumerate(dotted) if any(k in given for k in form)]
        if len(present) > 1:
            alternatives = " or ".join(" + ".join(form) for form in dotted)
            got = ", ".join(f"{k} = {_fmt(given[k])}" for form in dotted for k in form if k in given)
            errors.append(f"{g.section}: give either {alternatives}, not both (got {got})")
        elif len(present) == 1:
            form = dotted[present[0]]
            have = [k for k in form if k in given]
            for k in form:
                if k not in given:
                    errors.append(f"{have[0]} needs {k} (got {have[0]} = {_fmt(given[have[0]])}; "
                                  f"give all of {' + '.join(form)}, or none)")
        if not present:  # the form with defaults, if any
            present = [i for i, form in enumerate(g.forms)
                       if all(_KEYS[f"{g.section}.{k}"].default is not None for k in form)][:1]
        used[g.section] = g.names[present[0]] if present else None
        for i, form in enumerate(dotted):
            if present and i != present[0]:
                unused.update(form)
    return unused, used


def _validate(data: Mapping[str, Any], source: str, stem: str) -> Scene:
    """Check everything, then build the Scene; raises SceneError listing all problems."""
    if not isinstance(data, Mapping):
        raise SceneError([f"a scene must be a table of sections, got {_kind_name(data)}"], source)
    errors: list[str] = []
    given = _structure(data, errors)
    unused, forms = _groups(given, errors)

    values: dict[str, Any] = {_STEM: stem}
    bad: set[str] = set()
    defaulted: set[str] = set()
    for key, spec in _KEYS.items():  # convert, fill defaults, constant bounds and choices, in order
        if key in given:
            try:
                value = _convert(spec.kind, given[key])
            except _Bad as exc:
                errors.append(f"{key} = {_fmt(given[key])}: {exc}")
                bad.add(key)
                continue
        elif key in unused:
            value = None
        elif callable(spec.default):
            try:
                value = spec.default({k: x for k, x in values.items() if k not in bad})
            except KeyError:  # derived from an invalid value, which is reported already
                bad.add(key)
                continue
            defaulted.add(key)
        else:
            value = spec.default
            defaulted.add(key)
        values[key] = value
        if value is None:
            continue
        note = " (default)" if key in defaulted else ""
        problem = _check_value(key, spec, value, note)
        if problem is None and isinstance(value, (int, float)) and not isinstance(value, bool):
            if _in_bounds(spec, value, values, bad, refs=False) is False:
                problem = f"{key} = {_fmt(value)}{note}: must be {_bound_text(spec, values, bad)}"
        if problem is not None:
            errors.append(problem)
            bad.add(key)

    for key, spec in _KEYS.items():  # bounds relative to other keys
        value = values.get(key)
        if key in bad or value is None or isinstance(value, (str, bool, tuple)):
            continue
        if _in_bounds(spec, value, values, bad, refs=True) is False:
            note = " (default)" if key in defaulted else ""
            errors.append(f"{key} = {_fmt(value)}{note}: must be {_bound_text(spec, values, bad)}")
            bad.add(key)

    for rule in _RULES:
        if all(k in values and k not in bad for k in rule.keys) and rule.violated(values):
            errors.append(rule.message(values))

    if errors:
        raise SceneError(errors, source)

    top = {k: values[k] for k in _TOP}
    sections = {}
    for name, cls in _SECTIONS.items():
        kw = {k: values[f"{name}.{k}"] for k in _section_keys(name)}
        for g in _GROUPS:
            if g.section == name and forms[name] is not None:
                if g.complete is not None:
                    kw.update(g.complete(forms[name], kw))
                if g.record is not None:
                    kw[g.record] = forms[name]
        sections[name] = cls(**kw)
    return Scene(**top, **sections, source=source, _raw=copy.deepcopy(dict(data)))


# ----------------------------------------------------------------------------------------- overrides


def parse_override(text: str) -> tuple[str, Any]:
    """Split "section.key=value" into (dotted key, value).

    The value is read as a TOML value (number, bool, quoted string, list), else taken as a bare string.

    Raises:
        ValueError: no '=' or an empty key.
    """
    key, eq, raw = text.partition("=")
    key = key.strip()
    if not eq or not key:
        raise ValueError(f"--set {text!r}: expected section.key=value")
    try:
        parsed = tomllib.loads(f"v = {raw}")
    except tomllib.TOMLDecodeError:
        return key, raw.strip()
    if set(parsed) != {"v"}:
        return key, raw.strip()
    return key, parsed["v"]


def _apply_overrides(data: Mapping[str, Any], overrides: Sequence[str]) -> tuple[dict[str, Any], list[str]]:
    """A copy of `data` with the overrides set; an override of one form drops the file's other forms."""
    out = copy.deepcopy(dict(data))
    errors: list[str] = []
    if isinstance(overrides, str):
        overrides = [overrides]
    from_overrides: set[str] = set()
    for text in overrides:
        try:
            key, value = parse_override(str(text))
        except ValueError as exc:
            errors.append(str(exc))
            continue
        parts = key.split(".")
        if len(parts) == 1 and key in _TOP:
            out[key] = value
        elif len(parts) == 2 and parts[0] in _SECTIONS and parts[1] in _section_keys(parts[0]):
            section, name = parts
            if out.get(section) is None:
                out[section] = {}
            table = out[section]
            if not isinstance(table, dict):
                continue  # reported by the validation ("expected a table")
            table[name] = value
            for g in _GROUPS:
                if g.section == section and any(name in form for form in g.forms):
                    for form in g.forms:
                        if name not in form:
                            for k in form:
                                if f"{section}.{k}" not in from_overrides:
                                    table.pop(k, None)
        else:
            sec = parts[0] if len(parts) == 2 and parts[0] in _SECTIONS else None
            errors.append(f"--set {text}: " + _unknown(sec, parts[-1] if sec else key, value))
            continue
        from_overrides.add(key)
    return out, errors


def _build(data: Mapping[str, Any], source: str, stem: str, overrides: Sequence[str]) -> Scene:
    """Apply overrides and validate, reporting override and scene problems together."""
    merged, override_errors = _apply_overrides(data, overrides)
    try:
        scene = _validate(merged, source, stem)
    except SceneError as exc:
        raise SceneError([*override_errors, *exc.errors], source) from None
    if override_errors:
        raise SceneError(override_errors, source)
    return scene


# ------------------------------------------------------------------------------------------ public API


def scene_from_dict(data: Mapping[str, Any], source: str = "<dict>", *, overrides: Sequence[str] = (),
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
    return _build(data, source=source, stem=name, overrides=overrides)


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
    return _build(data, source=source, stem=file.stem, overrides=overrides)
