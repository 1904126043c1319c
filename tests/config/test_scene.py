"""Scene files: defaults, validation messages, overrides, round trips and digests (pure Python)."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import pytest

from impact_fenicsx.config.scene import (
    DEFAULT_CFL,
    DEFAULT_SCENE,
    DEFAULT_STEPS_PER_CONTACT,
    BallConfig,
    Scene,
    SceneError,
    load_scene,
    parse_override,
    scene_from_dict,
)


def write(tmp_path, text: str, name: str = "case"):
    """Write a scene file and return its path."""
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def errors_of(data: dict, overrides=()) -> list[str]:
    """The problems scene_from_dict reports for `data`."""
    with pytest.raises(SceneError) as info:
        scene_from_dict(data, overrides=overrides)
    assert str(info.value).count("\n") == len(info.value.errors)  # header plus one line per problem
    return info.value.errors


# ------------------------------------------------------------------------------------------- defaults


def test_defaults_from_minimal_file(tmp_path):
    s = load_scene(write(tmp_path, "[ball]\n", name="tiny"))
    assert s.name == "tiny" and s.description == "" and s.source.endswith("tiny.toml")
    assert s.gravity == 0.0
    b = s.ball
    assert (b.radius, b.density, b.yield_strength, b.speed, b.drop_height) == (0.01, 7850.0, 2e9, 2.0, 0.0)
    assert (b.lame_lambda, b.lame_mu, b.material_form) == (121e9, 80.8e9, "lame")
    assert b.wave_speed == pytest.approx(math.sqrt((121e9 + 2 * 80.8e9) / 7850.0), rel=1e-15)
    m = s.mesh
    assert (m.size_contact, m.size_far, m.refine_radius, m.degree) == (40e-6, 1e-3, None, 1)
    assert (s.time.dt, s.time.cfl, s.time.end, s.time.max_steps) == (None, None, None, 10_000_000)
    # the redistributed default: a fixed number of steps per Hertz contact time (45.594 us for this ball)
    assert s.time_step == pytest.approx(45.594e-6 / DEFAULT_STEPS_PER_CONTACT["redistributed"], rel=1e-4)
    assert (s.viscosity.lambda_v, s.viscosity.mu_v) == (0.0, 0.0)
    c = s.contact
    assert (c.scheme, c.solver, c.tao_type, c.tol, c.max_it) == ("redistributed", "tao", "tron", 1e-10, 500)
    assert (c.candidate_factor, c.energy_tolerance) == (3.0, 1e-3)
    k = s.solver
    assert (k.ksp_type, k.pc_type, k.rtol, k.atol, k.max_it) == ("preonly", "lu", 1e-10, 1e-50, 10000)
    assert k.petsc_options()["step_ksp_type"] == "preonly"
    o = s.output
    assert (o.xdmf, o.every, o.history_every, o.fields, o.report) == (True, None, None, (), False)
    assert (o.frames_per_contact, o.rows_per_contact) == (100, 1000)
    assert (o.checkpoint_every, o.directory) == (None, "runs/tiny")
    assert (s.stress.enabled, s.stress.recovery, s.stress.every) == (False, "quadrature", 10)
    assert s.impact_speed == 2.0


def test_empty_dict_is_the_default_scene_named_scene():
    s = scene_from_dict({})
    assert s.name == "scene" and s.output.directory == "runs/scene"
    assert s == scene_from_dict({"ball": {}, "mesh": None})


def test_derived_defaults_follow_their_inputs():
    s = scene_from_dict({"name": "small", "ball": {"radius": 0.005}})
    assert s.mesh.size_far == pytest.approx(5e-4)
    assert s.output.directory == "runs/small"


def test_types_are_normalised():
    s = scene_from_dict({"ball": {"density": 8000}, "time": {"max_steps": 100.0}})
    assert type(s.ball.density) is float and s.ball.density == 8000.0
    assert type(s.time.max_steps) is int and s.time.max_steps == 100


def test_scene_is_frozen():
    s = scene_from_dict({})
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.gravity = 9.81  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.ball.radius = 1.0  # type: ignore[misc]
    assert hash(s) == hash(scene_from_dict({}))


def test_default_scene_file():
    """load_scene() without a path is the thesis run of scenes/thesis.toml: each value as the file, read by
    tomllib directly, gives it, and the thesis's own numbers (Dill 2016 ch. 4: a 1 cm steel ball at 2 m/s,
    40 um at the contact, dt = dx / 25600, eq. 4.2)."""
    if not DEFAULT_SCENE.exists():
        pytest.skip(f"{DEFAULT_SCENE} is not there")
    s = load_scene()
    raw = tomllib.loads(DEFAULT_SCENE.read_text())
    assert s.name == raw["name"] == "thesis"
    for section, values in raw.items():
        if not isinstance(values, dict):
            continue
        for key, value in values.items():
            assert getattr(getattr(s, section), key) == value, f"{section}.{key}"
    assert (s.ball.radius, s.ball.speed, s.mesh.size_contact) == (0.01, 2.0, 40e-6)
    # dt = dx / 25600 (thesis eq. 4.2): one rounding of the division
    assert s.time_step == pytest.approx(40e-6 / 25600, rel=1e-15)


def test_drop_height_sets_impact_speed():
    s = scene_from_dict({"gravity": 9.81, "ball": {"speed": 1.0, "drop_height": 0.5}})
    assert s.impact_speed == pytest.approx(math.sqrt(1.0 + 2 * 9.81 * 0.5), rel=1e-15)


def test_ball_resting_on_the_floor_needs_gravity():
    assert scene_from_dict({"gravity": 9.81, "ball": {"speed": 0.0}}).impact_speed == 0.0
    (msg,) = errors_of({"ball": {"speed": 0.0}})
    assert "nothing happens" in msg and "ball.speed = 0.0" in msg


def test_time_step_from_cfl_or_dt():
    s = scene_from_dict({"time": {"cfl": 0.5}})
    assert s.time_step == pytest.approx(0.5 * 40e-6 / s.ball.wave_speed, rel=1e-15)
    assert scene_from_dict({"time": {"dt": 1e-9}}).time_step == 1e-9
    thesis = scene_from_dict({"contact": {"scheme": "thesis"}})
    assert thesis.time_step == pytest.approx(DEFAULT_CFL["thesis"] * 40e-6 / thesis.ball.wave_speed, rel=1e-15)
    # no impact (a ball at rest under gravity): the CFL default
    rest = scene_from_dict({"gravity": 9.81, "ball": {"speed": 0.0}})
    assert rest.time_step == pytest.approx(DEFAULT_CFL["redistributed"] * 40e-6 / rest.ball.wave_speed, rel=1e-15)


def test_checkpoint_every_steps_or_seconds():
    o = scene_from_dict({"output": {"checkpoint_every": 200}}).output
    assert (o.checkpoint_steps, o.checkpoint_seconds) == (200, None)
    o = scene_from_dict({"output": {"checkpoint_every": "600s"}}).output
    assert (o.checkpoint_steps, o.checkpoint_seconds) == (None, 600.0)


# ------------------------------------------------------------------------------------- range errors


@pytest.mark.parametrize(
    ("data", "key", "shown", "allowed"),
    [
        ({"gravity": 2000.0}, "gravity", "2000.0", "<= 1000"),
        ({"gravity": -1.0}, "gravity", "-1.0", ">= 0"),
        ({"ball": {"radius": -0.5}}, "ball.radius", "-0.5", "> 0"),
        ({"ball": {"radius": 20.0}}, "ball.radius", "20.0", "<= 10"),
        ({"ball": {"density": 0.0}}, "ball.density", "0.0", "> 0"),
        ({"ball": {"youngs_modulus": 2e11, "poisson_ratio": 0.5}}, "ball.poisson_ratio", "0.5", "< 0.5"),
        ({"ball": {"youngs_modulus": 2e11, "poisson_ratio": -1.0}}, "ball.poisson_ratio", "-1.0", "> -1"),
        ({"ball": {"youngs_modulus": -2e11, "poisson_ratio": 0.3}}, "ball.youngs_modulus", "-200000000000.0",
         "> 0"),
        ({"ball": {"lame_lambda": -6e10, "lame_mu": 8.08e10}}, "ball.lame_lambda", "-60000000000.0",
         "> -2/3*ball.lame_mu"),
        ({"ball": {"lame_lambda": 1e11, "lame_mu": 0.0}}, "ball.lame_mu", "0.0", "> 0"),
        ({"ball": {"yield_strength": -1.0}}, "ball.yield_strength", "-1.0", "> 0"),
        ({"ball": {"speed": 1e4}}, "ball.speed", "10000.0", "< 10000"),
        ({"gravity": 9.81, "ball": {"drop_height": -0.1}}, "ball.drop_height", "-0.1", ">= 0"),
        ({"mesh": {"size_contact": 0.003}}, "mesh.size_contact", "0.003", "< ball.radius/4 (= 0.0025)"),
        ({"mesh": {"size_contact": 0.0}}, "mesh.size_contact", "0.0", "> 0"),
        ({"mesh": {"size_far": 1e-5}}, "mesh.size_far", "1e-05", ">= mesh.size_contact (= 4e-05)"),
        ({"mesh": {"size_far": 0.02}}, "mesh.size_far", "0.02", "<= ball.radius (= 0.01)"),
        ({"mesh": {"refine_radius": 0.02}}, "mesh.refine_radius", "0.02", "<= ball.radius"),
        ({"mesh": {"degree": 3}}, "mesh.degree", "3", "one of 1, 2"),
        ({"time": {"dt": 0.0}}, "time.dt", "0.0", "> 0"),
        ({"time": {"cfl": 2000.0}}, "time.cfl", "2000.0", "<= 1000"),
        ({"time": {"end": -1e-3}}, "time.end", "-0.001", "> 0"),
        ({"time": {"max_steps": 0}}, "time.max_steps", "0", ">= 1"),
        ({"viscosity": {"mu_v": -1.0}}, "viscosity.mu_v", "-1.0", ">= 0"),
        ({"contact": {"scheme": "mortar"}}, "contact.scheme", "'mortar'", "'thesis', 'redistributed'"),
        ({"contact": {"tao_type": "gpgc"}}, "contact.tao_type", "'gpgc'", "did you mean 'gpcg'?"),
        ({"contact": {"tol": 1.0}}, "contact.tol", "1.0", "< 1"),
        ({"contact": {"max_it": 0}}, "contact.max_it", "0", ">= 1"),
        ({"contact": {"candidate_factor": 0.5}}, "contact.candidate_factor", "0.5", ">= 1"),
        ({"contact": {"energy_tolerance": 0.0}}, "contact.energy_tolerance", "0.0", "> 0"),
        ({"solver": {"pc_type": "ilu"}}, "solver.pc_type", "'ilu'", "'jacobi'"),
        ({"solver": {"rtol": 0.0}}, "solver.rtol", "0.0", "> 0"),
        ({"solver": {"atol": -1.0}}, "solver.atol", "-1.0", ">= 0"),
        ({"output": {"every": 0}}, "output.every", "0", ">= 1"),
        ({"output": {"history_every": -2}}, "output.history_every", "-2", ">= 1"),
        ({"output": {"fields": ["vonmises"]}}, "output.fields", "'vonmises'", "did you mean 'von_mises'?"),
        ({"output": {"fields": ["velocity", "velocity"]}}, "output.fields", "'velocity'", "duplicate"),
        ({"output": {"checkpoint_every": "0s"}}, "output.checkpoint_every", "'0s'", "'600s'"),
        ({"output": {"checkpoint_every": "10min"}}, "output.checkpoint_every", "'10min'", "'600s'"),
        ({"output": {"checkpoint_every": 0}}, "output.checkpoint_every", "0", ">= 1"),
        ({"output": {"directory": ""}}, "output.directory", "''", "not be empty"),
        ({"stress": {"recovery": "nodal"}}, "stress.recovery", "'nodal'", "'nodal_average'"),
        ({"stress": {"every": 0}}, "stress.every", "0", ">= 1"),
    ],
)
def test_range_error_names_key_value_and_allowed(data, key, shown, allowed):
    (msg,) = errors_of(data)
    assert msg.startswith(f"{key} = ") and shown in msg and allowed in msg


@pytest.mark.parametrize(
    ("data", "key", "shown", "expected"),
    [
        ({"gravity": True}, "gravity", "true", "expected a number"),
        ({"ball": {"radius": "big"}}, "ball.radius", "'big'", "expected a number"),
        ({"ball": {"radius": [0.01]}}, "ball.radius", "[0.01]", "expected a number"),
        ({"mesh": {"degree": 1.5}}, "mesh.degree", "1.5", "expected an integer"),
        ({"mesh": {"degree": True}}, "mesh.degree", "true", "expected an integer"),
        ({"output": {"xdmf": 1}}, "output.xdmf", "1", "expected true or false"),
        ({"output": {"fields": "velocity"}}, "output.fields", "'velocity'", "expected a list of strings"),
        ({"contact": {"solver": 3}}, "contact.solver", "3", "expected a string"),
        ({"ball": {"density": float("nan")}}, "ball.density", "nan", "finite"),
        ({"mesh": 3}, "mesh", "3", "expected a table"),
    ],
)
def test_type_errors(data, key, shown, expected):
    (msg,) = errors_of(data)
    assert msg.startswith(f"{key} = {shown}") and expected in msg


def test_several_errors_are_all_listed(tmp_path):
    path = write(tmp_path, """
gravity = -9.81
[ball]
radius = -1.0
radus = 0.01
density = "heavy"
[mesh]
degree = 4
[contact]
solver = "newton"
""")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    errors = info.value.errors
    assert len(errors) == 6, errors
    text = str(info.value)
    for part in ("gravity = -9.81", "ball.radius = -1.0", "'ball.radus'", "ball.density = 'heavy'",
                 "mesh.degree = 4", "contact.solver = 'newton'"):
        assert part in text
    assert isinstance(info.value, ValueError)
    assert text.splitlines()[1:] == [f"  {e}" for e in errors]


def test_bound_on_an_invalid_key_is_not_reported_twice():
    errors = errors_of({"ball": {"radius": -1.0}})  # size_contact < radius/4 would fail as well
    assert len(errors) == 1 and errors[0].startswith("ball.radius")


# --------------------------------------------------------------------------------------- unknown keys


@pytest.mark.parametrize(
    ("data", "unknown", "suggestion"),
    [
        ({"ball": {"radus": 0.02}}, "ball.radus", "ball.radius"),
        ({"bal": {"radius": 0.02}}, "bal", "ball"),
        ({"gravty": 9.81}, "gravty", "gravity"),
        ({"radius": 0.02}, "radius", "ball.radius"),
        ({"ball": {"gravity": 9.81}}, "ball.gravity", "gravity"),
        ({"contact": {"maxit": 9}}, "contact.maxit", "contact.max_it"),
        ({"output": {"feilds": []}}, "output.feilds", "output.fields"),
    ],
)
def test_unknown_key_suggests_nearest(data, unknown, suggestion):
    (msg,) = errors_of(data)
    assert f"'{unknown}'" in msg and f"did you mean '{suggestion}'?" in msg


def test_unknown_key_without_near_match_lists_allowed():
    (msg,) = errors_of({"viscosity": {"zzz": 1}})
    assert "'viscosity.zzz'" in msg and "lambda_v, mu_v" in msg


def test_study_is_not_a_section():
    (msg,) = errors_of({"study": {"speeds": [1.0, 2.0]}})
    assert "unknown section 'study'" in msg


def test_toml_syntax_error_reports_line(tmp_path):
    path = write(tmp_path, "[ball]\nradius = 0.01\ndensity = = 7850\n")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    (msg,) = info.value.errors
    assert "TOML syntax error" in msg and "line 3" in msg and "case.toml" in msg


def test_missing_file(tmp_path):
    with pytest.raises(SceneError, match="not found"):
        load_scene(tmp_path / "nope.toml")


# ------------------------------------------------------------------------------------------- material


def test_both_material_forms_is_an_error():
    (msg,) = errors_of({"ball": {"youngs_modulus": 2e11, "poisson_ratio": 0.3, "lame_lambda": 1e11,
                                 "lame_mu": 8e10}})
    assert "not both" in msg and "ball.youngs_modulus = 200000000000.0" in msg and "ball.lame_lambda" in msg


@pytest.mark.parametrize(
    ("ball", "given", "missing"),
    [
        ({"youngs_modulus": 2e11}, "ball.youngs_modulus", "ball.poisson_ratio"),
        ({"poisson_ratio": 0.3}, "ball.poisson_ratio", "ball.youngs_modulus"),
        ({"lame_mu": 8e10}, "ball.lame_mu", "ball.lame_lambda"),
    ],
)
def test_half_a_material_pair_is_an_error(ball, given, missing):
    (msg,) = errors_of({"ball": ball})
    assert f"{given} needs {missing}" in msg


@pytest.mark.parametrize(("e", "nu"), [(210e9, 0.3), (70e9, 0.33), (1e6, 0.49), (5e9, -0.5), (2e11, 0.0)])
def test_youngs_form_gives_consistent_lame(e, nu):
    b = scene_from_dict({"ball": {"youngs_modulus": e, "poisson_ratio": nu}}).ball
    lam, mu = b.lame_lambda, b.lame_mu
    assert b.material_form == "youngs"
    assert mu * (3 * lam + 2 * mu) / (lam + mu) == pytest.approx(e, rel=1e-12)
    assert lam / (2 * (lam + mu)) == pytest.approx(nu, rel=1e-12, abs=1e-15)
    assert mu == pytest.approx(e / (2 * (1 + nu)), rel=1e-12)


@pytest.mark.parametrize(("lam", "mu"), [(121e9, 80.8e9), (1e9, 1e9), (-0.5e9, 1e9), (0.0, 3e9)])
def test_lame_form_gives_consistent_youngs(lam, mu):
    b = scene_from_dict({"ball": {"lame_lambda": lam, "lame_mu": mu}}).ball
    assert b.material_form == "lame"
    assert b.youngs_modulus == pytest.approx(mu * (3 * lam + 2 * mu) / (lam + mu), rel=1e-12)
    back = scene_from_dict({"ball": {"youngs_modulus": b.youngs_modulus,
                                     "poisson_ratio": b.poisson_ratio}}).ball
    assert back.lame_lambda == pytest.approx(lam, rel=1e-12, abs=1e-3)
    assert back.lame_mu == pytest.approx(mu, rel=1e-12)
    assert b.bulk_modulus > 0 and b.wave_speed > b.shear_wave_speed > 0


# ------------------------------------------------------------------------------------- combinations


@pytest.mark.parametrize(
    ("data", "parts"),
    [
        ({"ball": {"drop_height": 0.1}}, ["ball.drop_height = 0.1", "gravity"]),
        ({"time": {"dt": 1e-9, "cfl": 0.5}}, ["time.dt = 1e-09", "time.cfl = 0.5", "not both"]),
        ({"solver": {"ksp_type": "preonly", "pc_type": "jacobi"}},
         ["solver.ksp_type = 'preonly'", "'cholesky'", "'jacobi'"]),
        ({"output": {"fields": ["displacement", "von_mises"]}}, ["output.fields", "'von_mises'",
                                                                 "stress.enabled = true"]),
        ({"floor": {"model": "elastic", "shape": "sphere"}}, ["floor.shape = 'sphere'", "floor.support = 'free'",
                                                              "(got 'fixed')"]),
        ({"floor": {"shape": "sphere"}}, ["floor.model = 'rigid'", "floor.shape = 'sphere' given",
                                          "floor.model = 'elastic' or 'j2'"]),
        ({"ball": {"impacts": 3}, "floor": {"model": "elastic", "support": "free"}},
         ["ball.impacts = 3", "floor.support = 'free'", "ball.impacts = 1"]),
    ],
)
def test_incompatible_combinations(data, parts):
    (msg,) = errors_of(data)
    for part in parts:
        assert part in msg


@pytest.mark.parametrize(
    "data",
    [
        {"solver": {"ksp_type": "preonly", "pc_type": "lu"}},
        {"solver": {"ksp_type": "cg", "pc_type": "cholesky"}},
        {"output": {"report": True}},
        {"output": {"fields": ["stress", "max_shear"]}, "stress": {"enabled": True}},
        {"gravity": 9.81, "ball": {"drop_height": 0.2}},
        {"floor": {"model": "j2", "shape": "sphere", "support": "free", "radius": 0.02}},
    ],
)
def test_compatible_combinations(data):
    scene_from_dict(data)


@pytest.mark.parametrize(("floor", "mass"), [
    ({}, None),
    ({"model": "elastic"}, None),
    ({"model": "elastic", "support": "absorbing"}, None),
    ({"model": "elastic", "support": "free", "radius": 0.03, "thickness": 0.02, "density": 2700.0},
     math.pi * 0.03**2 * 0.02 * 2700.0),
    ({"model": "elastic", "support": "free", "shape": "sphere", "radius": 0.02},
     4.0 / 3.0 * math.pi * 0.02**3 * 7850.0),
])
def test_the_floor_mass_is_that_of_a_floor_free_to_move(floor, mass):
    """Scene.floor_mass: a free block or sphere (the ball's density where the floor's is not given); None where
    the floor cannot move as a whole. It enters Hertz through the effective mass (analysis/hertz.py)."""
    scene = scene_from_dict({"floor": floor})
    assert scene.floor_mass == (None if mass is None else pytest.approx(mass, rel=1e-15))
    h = scene.hertz_impact()
    assert h.floor_mass == scene.floor_mass
    assert h.floor_radius == (floor["radius"] if floor.get("shape") == "sphere" else None)


# ----------------------------------------------------------------------------------------- overrides


@pytest.mark.parametrize(
    ("text", "key", "value"),
    [
        ("ball.radius=0.02", "ball.radius", 0.02),
        ("ball.radius = 2e-2", "ball.radius", 0.02),
        ("time.max_steps=1_000", "time.max_steps", 1000),
        ("output.xdmf=true", "output.xdmf", True),
        ("contact.solver=pgs", "contact.solver", "pgs"),
        ("contact.solver='pgs'", "contact.solver", "pgs"),
        ('output.fields=["displacement", "velocity"]', "output.fields", ["displacement", "velocity"]),
        ("output.checkpoint_every=600s", "output.checkpoint_every", "600s"),
        ("name=my run", "name", "my run"),
        ("gravity=9.81", "gravity", 9.81),
    ],
)
def test_parse_override(text, key, value):
    assert parse_override(text) == (key, value)


def test_overrides_are_applied(tmp_path):
    path = write(tmp_path, "[ball]\nradius = 0.01\n[contact]\nsolver = 'tao'\n")
    s = load_scene(path, ["ball.radius=0.02", "ball.density=8000", "output.xdmf=true", "contact.solver=pgs",
                          "gravity=9.81", "output.checkpoint_every=600s"])
    assert s.ball.radius == 0.02 and s.ball.density == 8000.0 and s.output.xdmf is True
    assert s.contact.solver == "pgs" and s.gravity == 9.81 and s.output.checkpoint_seconds == 600.0


def test_override_of_one_material_form_replaces_the_other(tmp_path):
    path = write(tmp_path, "[ball]\nlame_lambda = 1e11\nlame_mu = 8e10\n")
    b = load_scene(path, ["ball.youngs_modulus=2e11", "ball.poisson_ratio=0.3"]).ball
    assert b.material_form == "youngs" and b.youngs_modulus == 2e11
    with pytest.raises(SceneError, match="not both"):  # both forms from --set are still an error
        scene_from_dict({}, overrides=["ball.lame_mu=8e10", "ball.lame_lambda=1e11",
                                       "ball.youngs_modulus=2e11", "ball.poisson_ratio=0.3"])


@pytest.mark.parametrize(
    ("override", "parts"),
    [
        ("ball.radus=0.02", ["--set ball.radus=0.02", "did you mean 'ball.radius'?"]),
        ("gravty=9.81", ["--set gravty=9.81", "did you mean 'gravity'?"]),
        ("bal.radius=0.02", ["--set bal.radius=0.02", "'bal.radius'", "did you mean 'ball.radius'?"]),
        ("ball.radius.x=1", ["--set ball.radius.x=1", "unknown"]),
        ("ball.radius", ["'ball.radius'", "section.key=value"]),
        ("=3", ["section.key=value"]),
    ],
)
def test_bad_override_errors(override, parts):
    (msg,) = errors_of({}, overrides=[override])
    for part in parts:
        assert part in msg


def test_override_and_file_errors_are_reported_together(tmp_path):
    path = write(tmp_path, "[ball]\nradius = -1.0\n")
    with pytest.raises(SceneError) as info:
        load_scene(path, ["ball.radus=1", "contact.solver=newton"])
    assert len(info.value.errors) == 3


def test_with_overrides_returns_a_new_validated_scene(tmp_path):
    s = load_scene(write(tmp_path, "[ball]\nradius = 0.01\n", name="base"))
    t = s.with_overrides(["ball.radius=0.005", "contact.scheme=thesis"])
    assert (t.ball.radius, t.contact.scheme, t.mesh.size_far, t.name) == (0.005, "thesis", 5e-4, "base")
    assert (s.ball.radius, s.contact.scheme) == (0.01, "redistributed")
    assert t.with_overrides([]) == t
    assert t.with_overrides(["ball.radius=0.01", "contact.scheme=redistributed"]) == s
    with pytest.raises(SceneError, match="ball.radius = -0.01"):
        s.with_overrides(["ball.radius=-0.01"])


# ------------------------------------------------------------------------------- round trip, digest


ROUND_TRIP = [
    {},
    {"name": "a", "description": "steel", "gravity": 9.81, "ball": {"drop_height": 0.1, "speed": 0.0}},
    {"ball": {"youngs_modulus": 2e11, "poisson_ratio": 0.3, "radius": 0.005},
     "mesh": {"refine_radius": 1e-3}},
    {"time": {"cfl": 0.5, "end": 1e-4}, "viscosity": {"mu_v": 1.0}, "output": {"checkpoint_every": "600s"}},
    {"time": {"dt": 1e-9}, "output": {"fields": ["velocity", "stress"], "checkpoint_every": 100},
     "stress": {"enabled": True, "recovery": "l2_projection"},
     "solver": {"ksp_type": "preonly", "pc_type": "lu"}},
]


@pytest.mark.parametrize("data", ROUND_TRIP)
def test_to_dict_round_trip(data):
    s = scene_from_dict(data)
    d = s.to_dict()
    assert scene_from_dict(d) == s
    assert scene_from_dict(tomllib.loads(s.to_toml())) == s
    assert tomllib.loads(s.to_toml()) == d
    assert None not in [v for table in d.values() if isinstance(table, dict) for v in table.values()]
    assert set(d) == {"name", "description", "gravity", "ball", "floor", "geometry", "mesh", "time", "viscosity",
                      "contact", "solver", "newton", "output", "stress"}


def test_to_dict_keeps_the_material_form_given():
    d = scene_from_dict({"ball": {"youngs_modulus": 2e11, "poisson_ratio": 0.3}}).to_dict()["ball"]
    assert "youngs_modulus" in d and "poisson_ratio" in d and "lame_lambda" not in d and "lame_mu" not in d
    d = scene_from_dict({}).to_dict()["ball"]
    assert "lame_lambda" in d and "youngs_modulus" not in d
    assert "wave_speed" not in d  # derived values are left out


def test_file_round_trip(tmp_path):
    s = load_scene(write(tmp_path, "gravity = 9.81\n[ball]\nspeed = 3\n", name="fall"))
    again = load_scene(write(tmp_path, s.to_toml(), name="other"))
    assert again == s  # name and directory come from the first file's stem


def test_digest():
    a = scene_from_dict({})
    assert len(a.digest()) == 64 and int(a.digest(), 16) >= 0
    assert a.digest() == scene_from_dict({"ball": {"density": 7850}}).digest()
    assert a.digest() == scene_from_dict({}, source="elsewhere").digest()
    changes = ("ball.radius=0.02", "ball.speed=2.5", "contact.solver=pgs", "output.every=5", "time.cfl=0.25")
    changed = [scene_from_dict({}, overrides=[o]).digest() for o in changes]
    assert a.digest() not in changed and len(set(changed)) == len(changed)
    every5 = scene_from_dict({}, overrides=["output.every=5"])
    assert every5.digest(exclude=["output"]) == a.digest(["output"])
    max_it7 = scene_from_dict({"contact": {"max_it": 7}})
    assert a.digest(["contact.max_it"]) == max_it7.digest(["contact.max_it"])


def test_schema_keys_are_dataclass_fields():
    names = {f.name for f in dataclasses.fields(BallConfig)}
    assert {"youngs_modulus", "poisson_ratio", "lame_lambda", "lame_mu", "material_form"} <= names
    assert [f.name for f in dataclasses.fields(Scene)][:3] == ["name", "description", "gravity"]


# ---------------------------------------------------------------- oblique impact, spin, friction (issue 18)


@pytest.mark.parametrize(
    ("sets", "kinematics", "symmetry"),
    [
        ([], "axisymmetric", None),
        (["ball.angle=30"], "3d", "half"),
        (["ball.spin=[0.0, 50.0, 0.0]"], "3d", "half"),
        (["ball.spin=[0.0, 0.0, 10.0]"], "3d", "none"),
        (["ball.angle=30", "ball.spin=[5.0, 0.0, 0.0]"], "3d", "none"),
        (["contact.friction=0.3"], "axisymmetric", None),  # a normal impact with friction stays axisymmetric
        (["contact.friction=0.3", 'geometry.kinematics="3d"'], "3d", "quarter"),
    ],
)
def test_oblique_spin_and_friction_choose_the_model(sets, kinematics, symmetry):
    s = load_scene("scenes/coarse.toml", sets)
    assert (s.kinematics, s.symmetry) == (kinematics, symmetry)


def test_the_normal_and_tangential_speeds_split_the_resultant():
    s = load_scene("scenes/coarse.toml", ["ball.angle=30", "ball.speed=4.0"])
    assert s.impact_speed == pytest.approx(4.0 * math.cos(math.radians(30.0)), rel=1e-15)
    assert s.tangential_speed == pytest.approx(2.0, rel=1e-15)
    assert s.impact_speed**2 + s.tangential_speed**2 == pytest.approx(16.0, rel=1e-15)


@pytest.mark.parametrize(
    ("sets", "words"),
    [
        (["ball.angle=90"], ["ball.angle", "90", "< 90"]),
        (["ball.angle=-5"], ["ball.angle", "-5", ">= 0"]),
        (["contact.friction=-0.1"], ["contact.friction", "-0.1", ">= 0"]),
        (["contact.friction=11"], ["contact.friction", "11", "<= 10"]),
        (["ball.spin=[1.0, 2.0]"], ["ball.spin", "3 numbers"]),
        (['ball.spin="fast"'], ["ball.spin", "3 numbers"]),
        (['geometry.kinematics="axisymmetric"', "ball.angle=30"], ["axisymmetric", "ball.angle = 30", "'3d'"]),
        # axisymmetric friction is the elastic ball's on the rigid floor, with an impulse scheme on P1 nodes
        (["contact.friction=0.2", "floor.model=elastic"],
         ["floor.model = 'elastic'", "contact.friction = 0.2", "axisymmetric", "floor.model = 'rigid'"]),
        (['geometry.kinematics="axisymmetric"', "contact.friction=0.2", "ball.model=j2"],
         ["ball.model = 'j2'", "contact.friction = 0.2", "axisymmetric", "ball.model = 'elastic'"]),
        (["contact.friction=0.2", "contact.scheme=redistributed_newmark"],
         ["contact.scheme = 'redistributed_newmark'", "impulse scheme"]),
        (["contact.friction=0.2", "contact.operator=consistent"], ["contact.operator = 'consistent'", "'lumped'"]),
        (["contact.friction=0.2", "mesh.degree=2"], ["mesh.degree = 2", "mesh.degree = 1"]),
        (["contact.friction=0.2", "ball.impacts=2"], ["ball.impacts = 2", "ball.impacts = 1"]),
        (["contact.friction=0.2", "solver.step=newton"], ["solver.step = 'newton'", "solver.step = 'auto'"]),
        (['geometry.symmetry="quarter"', "ball.angle=30"], ["quarter", "ball.angle"]),
        (['geometry.symmetry="half"', "ball.spin=[0.0, 0.0, 3.0]"], ["half", "ball.spin"]),
        (["ball.angle=30", "ball.impacts=2"], ["ball.impacts", "normal only"]),
    ],
)
def test_oblique_keys_refuse_what_they_cannot_do(sets, words):
    with pytest.raises(SceneError) as err:
        load_scene("scenes/coarse.toml", sets)
    text = str(err.value)
    for w in words:
        assert w in text, (w, text)
