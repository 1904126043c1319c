"""The sweep's plots (impact_fenicsx/sweep/plots.py): the theory beside the runs, log axes over decades."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import REPO

from impact_fenicsx.config.scene import load_scene
from impact_fenicsx.sweep.cases import build_cases, parse_vary
from impact_fenicsx.sweep.plots import figure_names, plot_sweep, theory, theory_name, uses_log_axis
from impact_fenicsx.sweep.table import write_tables

COARSE = REPO / "scenes" / "coarse.toml"


def test_elastic_theory_follows_the_hertz_power_laws_in_speed():
    """Hertz impact (Johnson 11.4): delta_max ~ v^(4/5), so a = sqrt(R delta) ~ v^(2/5), F ~ delta^(3/2) ~ v^(6/5)
    and t_c ~ delta/v ~ v^(-1/5); the restitution is 1. Ratios at 1 and 10 m/s to rounding (1e-12)."""
    lo = theory(load_scene(COARSE, ["ball.speed=1.0"]))
    hi = theory(load_scene(COARSE, ["ball.speed=10.0"]))
    for key, power in (("contact_time", -0.2), ("max_contact_force", 1.2), ("max_contact_radius", 0.4),
                       ("max_indentation", 0.8)):
        assert hi[key] / lo[key] == pytest.approx(10.0**power, rel=1e-12), key
    assert lo["restitution"] == hi["restitution"] == 1.0
    # and its scale: the thesis ball at 2 m/s, t_c = 45.6 us (Johnson; analysis/hertz.py docstring)
    assert theory(load_scene(COARSE))["contact_time"] == pytest.approx(45.6e-6, rel=2e-3)
    assert theory(load_scene(COARSE, ["ball.speed=0", "gravity=9.81"])) == {}  # at rest: no impact


def test_plastic_theory_is_thornton_1997():
    """Thornton 1997 for the thesis ball with Y = 2 GPa, p_y = 1.6 Y (analysis/thornton.py, the issue's
    numbers): e = 0.652 at 2 m/s and 0.440 at 10 m/s, dent 18.50 um at 2 m/s (3 and 4 digits as given)."""
    j2 = ['ball.model="j2"', "ball.yield_strength=2e9"]
    at2 = theory(load_scene(COARSE, [*j2, "ball.speed=2.0"]))
    at10 = theory(load_scene(COARSE, [*j2, "ball.speed=10.0"]))
    assert at2["restitution"] == pytest.approx(0.652, abs=5e-4)
    assert at10["restitution"] == pytest.approx(0.440, abs=5e-4)
    assert at2["dent"] == pytest.approx(18.50e-6, abs=5e-9)
    # energy: what is not returned is the plastic work, 1/2 m v^2 (1 - e^2)
    m = load_scene(COARSE).ball.mass
    assert at2["plastic_work"] == pytest.approx(0.5 * m * 2.0**2 * (1 - at2["restitution"] ** 2), rel=1e-9)
    assert theory_name(load_scene(COARSE, j2)) == "Thornton 1997" and theory_name(load_scene(COARSE)) == "Hertz"


@pytest.mark.parametrize("values, log", [
    ((0.25, 0.5, 1, 2, 5, 10), True),  # 40x
    ((1, 10), True),  # exactly a decade
    ((1.0, 2.0, 5.0), False),
    ((0.0, 1.0, 100.0), False),  # zero: no log axis
    (("thesis", "redistributed"), False),
])
def test_log_axis_where_the_key_spans_decades(values, log):
    assert uses_log_axis(values) is log


def _fake_runs(tmp_path, cases, fail=()):
    """summary.json of each case with the Hertz values themselves (and error.txt for `fail`)."""
    for c in cases:
        folder = tmp_path / c.name
        folder.mkdir()
        if c.name in fail:
            (folder / "error.txt").write_text("ContactError: x\n")
        else:
            (folder / "summary.json").write_text(json.dumps({**theory(c.scene), "nsteps": 200, "wall_time": 0.2}))


def test_plots_are_written_for_numeric_and_categorical_keys(tmp_path):
    varies = [parse_vary("ball.speed=0.5,2,8"), parse_vary("ball.radius=0.005,0.01")]
    cases = build_cases(COARSE, varies)
    _fake_runs(tmp_path, cases, fail={"speed=8_radius=0.01"})
    shown = {}
    paths = plot_sweep(tmp_path, cases, varies, write_tables(tmp_path, cases, varies), shown=shown)
    names = sorted(p.name for p in paths)
    assert names == sorted(["sweep.png", "sweep_restitution.png", "sweep_contact_time.png",
                            "sweep_max_contact_force.png", "sweep_max_contact_radius.png",
                            "sweep_max_indentation.png"])
    assert sorted(shown) == names and all(p.exists() for p in paths)
    assert [p["ylabel"] for p in shown["sweep.png"]] == ["restitution", "contact time (us)", "peak force (N)",
                                                         "contact radius (mm)", "indentation (um)"]
    # what the contact-time panel shows: per radius a run line (the summaries' values in us; the failed case
    # left out) and Hertz's curve, on log axes (0.5 to 8 m/s)
    (panel,) = shown["sweep_contact_time.png"]
    assert (panel["xlabel"], panel["xscale"], panel["yscale"]) == ("ball.speed", "log", "log")
    lines = panel["lines"]
    assert sorted(lines) == ["Hertz radius=0.005", "Hertz radius=0.01", "run radius=0.005", "run radius=0.01"]
    for radius, speeds in (("0.005", [0.5, 2.0, 8.0]), ("0.01", [0.5, 2.0])):
        x, y = lines[f"run radius={radius}"]
        expect = [theory(load_scene(COARSE, [f"ball.speed={v}", f"ball.radius={radius}"]))["contact_time"] * 1e6
                  for v in speeds]
        assert x.tolist() == speeds
        np.testing.assert_allclose(y, expect, rtol=1e-12)  # the values written, scaled: rounding only
        # the drawn theory: Hertz's t_c ~ v^(-1/5) along the whole curve (Johnson 11.4), to rounding
        cx, cy = lines[f"Hertz radius={radius}"]
        assert (cx[0], cx[-1]) == pytest.approx((0.5, 8.0), rel=1e-12)
        np.testing.assert_allclose(cy * cx**0.2, cy[0] * cx[0] ** 0.2, rtol=1e-12)
        np.testing.assert_allclose(np.interp(speeds, cx, cy), expect, rtol=1e-2)  # linear between points
    other = tmp_path / "categorical"
    other.mkdir()
    varies = [parse_vary("contact.scheme=thesis,redistributed")]
    cases = build_cases(COARSE, varies)
    _fake_runs(other, cases)
    assert [p.name for p in plot_sweep(other, cases, varies, write_tables(other, cases, varies), only=["sweep"])] == [
        "sweep.png"]


def test_plastic_sweep_plots_the_dent_and_the_plastic_work(tmp_path):
    """A j2 run's summary names (permanent_dent, plastic_dissipation) get their panels, Thornton beside them."""
    varies = [parse_vary("ball.speed=0.5,2,10")]
    cases = build_cases(COARSE, varies, sets=['ball.model="j2"'])
    for c in cases:
        (tmp_path / c.name).mkdir()
        t = theory(c.scene)
        (tmp_path / c.name / "summary.json").write_text(json.dumps({
            "restitution": t["restitution"], "contact_time": t["contact_time"], "permanent_dent": t["dent"],
            "plastic_dissipation": t["plastic_work"], "wall_time": 1.0}))
    rows = write_tables(tmp_path, cases, varies)
    assert figure_names(varies, rows) == ["sweep", "sweep_restitution", "sweep_contact_time", "sweep_dent",
                                          "sweep_plastic_work"]
    share = plot_sweep(tmp_path, cases, varies, rows, only=["sweep_dent", "sweep_plastic_work"])  # one rank's
    assert [p.name for p in share] == ["sweep_dent.png", "sweep_plastic_work.png"]


# ------------------------------------------------------------------------------------------ oblique (issue 18)
from impact_fenicsx.sweep import oblique  # noqa: E402
from impact_fenicsx.sweep.table import read_table  # noqa: E402

FRICTION = ["contact.friction=0.3"]
OBLIQUE_NAMES = ["sweep_oblique", "sweep_restitution_tangential", "sweep_spin", "sweep_rebound_angle",
                 "sweep_rebound_angle_contact", "sweep_psi"]


def _oblique_rows(cases, es, k=0.41, text=True):
    """Hand-made rows of an oblique sweep, as sweep.csv gives them back (strings; `text`) or as numbers: the
    row's own restitution e, inertia ratio k, made-up tangential values (the plotted data must be these)."""
    rows = []
    for i, (c, e) in enumerate(zip(cases, es, strict=True)):
        row = {**dict(c.values), "case": c.name, "status": "done", "wall_time": 1.0,
               "restitution": e, "contact_time": 4e-5, "inertia_ratio": k, "restitution_tangential": 0.5 + 0.1 * i,
               "angular_velocity_final": [0.0, 40.0 + 10.0 * i, 0.0], "rebound_angle": 10.0 * i,
               "rebound_angle_contact": -5.0 + 7.0 * i, "psi1": 1.0 + 1.5 * i, "psi2": -0.5 - 0.2 * i, "error": None}
        if text:
            row = {key: "" if v is None else str(v) for key, v in row.items()}
        rows.append(row)
    return rows


def _reference(scene, e, k):
    """The rigid-body relations written out for one row (gross sliding, the rolling limit), scalar math."""
    mu, R, w0 = scene.contact.friction, scene.ball.radius, scene.ball.spin[1]
    th = math.radians(scene.ball.angle)
    V_n, V_t = scene.ball.speed * math.cos(th), scene.ball.speed * math.sin(th)
    v_c = V_t - R * w0
    s = 1.0 if v_c > 0 else -1.0
    p = mu * (1 + e) * V_n
    slides = (1 + 1 / k) * p <= abs(v_c)
    nan = math.nan
    sliding = {"restitution_tangential": 1 - s * p / V_t, "angular_velocity_final": w0 + s * p / (k * R),
               "rebound_angle": math.degrees(math.atan((V_t - s * p) / (e * V_n))),
               "rebound_angle_contact": math.degrees(math.atan((v_c - s * (1 + 1 / k) * p) / (e * V_n)))}
    # rolling limit: v_x' - R w' = 0 with v_x' = V_t - P/m, w' = w0 + P/(k m R): P/m = k v_c / (1 + k)
    P = k * v_c / (1 + k)
    rolling = {"restitution_tangential": (V_t - P) / V_t, "angular_velocity_final": w0 + P / (k * R),
               "rebound_angle": math.degrees(math.atan((V_t - P) / (e * V_n))), "rebound_angle_contact": 0.0}
    return ({q: (v if slides else nan) for q, v in sliding.items()}, rolling, slides)


@pytest.mark.parametrize("text", [True, False])
def test_oblique_sweep_plots_the_rows_beside_the_rigid_body(tmp_path, text):
    """e_t, w_y', both rebound angles against ball.angle: the run line is the rows' values (the spin parsed from
    "[0.0, 40.0, 0.0]"), the gross-sliding line the rigid-body impulse relations of each row's own e and k (NaN
    where the contact point would stop), the rolling limit v_c' = 0 at every row; psi2 against psi1 beside Maw
    et al.'s points and psi2 = psi1 - 4 chi. To rounding (1e-12)."""
    varies = [parse_vary("ball.angle=20,45,70,80")]
    cases = build_cases(COARSE, varies, sets=FRICTION)
    es, k = [0.9, 0.8, 0.95, 0.7], 0.41
    rows = _oblique_rows(cases, es, k, text)
    names = figure_names(varies, rows)
    assert names == ["sweep", "sweep_restitution", "sweep_contact_time", *OBLIQUE_NAMES]
    shown = {}
    paths = plot_sweep(tmp_path, cases, varies, rows, shown=shown)
    assert sorted(p.name for p in paths) == sorted(f"{n}.png" for n in names)
    assert all(p.exists() for p in paths)
    refs = [_reference(c.scene, e, k) for c, e in zip(cases, es, strict=True)]
    assert [r[2] for r in refs] == [False, False, True, True]  # rolls off at 20 and 45 deg, slides at 70, 80
    angles = [20.0, 45.0, 70.0, 80.0]
    for name, column, _ in oblique.OBLIQUE_PANELS:
        (panel,) = shown[f"{name}.png"]
        lines = panel["lines"]
        assert panel["xlabel"] == "ball.angle (deg)"
        x, y = lines["run"]
        assert x.tolist() == angles
        want = [float(r[column]) if column != "angular_velocity_final" else 40.0 + 10.0 * i
                for i, r in enumerate(rows)]
        np.testing.assert_allclose(y, want, rtol=1e-12)
        x, y = lines[oblique.SLIDING]
        assert x.tolist() == angles
        np.testing.assert_allclose(y, [r[0][column] for r in refs], rtol=1e-12, atol=1e-12)
        x, y = lines[oblique.ROLLING]
        np.testing.assert_allclose(y, [r[1][column] for r in refs], rtol=1e-12, atol=1e-12)
        assert oblique.CHUNG_OOI_LABEL not in lines  # the coarse steel ball is not Chung & Ooi's
    (spin,) = shown["sweep_spin.png"]
    assert spin["ylabel"] == "spin w_y' (rad/s)"
    (psi,) = shown["sweep_psi.png"]
    px, py = psi["lines"]["run"]
    np.testing.assert_allclose(px, [1.0, 2.5, 4.0, 5.5], rtol=1e-12)
    np.testing.assert_allclose(py, [-0.5, -0.7, -0.9, -1.1], rtol=1e-12)
    mx, my = psi["lines"][oblique.MAW_LABEL]
    assert mx.tolist() == [1.0, 2.0, 3.0, 4.0, 5.0] and my.tolist() == [-0.06, -0.84, -1.38, -1.44, -0.77]
    nu = cases[0].scene.ball.poisson_ratio
    chi = (1 - nu) * (1 + 1 / k) / (2 - nu)
    ((label, (gx, gy)),) = [(n, v) for n, v in psi["lines"].items() if n.startswith(oblique.MAW_LINE)]
    np.testing.assert_allclose(gx[0], 4 * chi, rtol=1e-12)
    np.testing.assert_allclose(gy, gx - 4 * chi, rtol=1e-12, atol=1e-12)
    assert oblique.chi(0.3, 0.4) == pytest.approx(1.441, abs=5e-4)  # the solid sphere, nu = 0.3
    # the combined figure has the five panels
    assert [p["ylabel"] for p in shown["sweep_oblique.png"]] == [
        *(p[2] for p in oblique.OBLIQUE_PANELS), "psi2 = kappa v_c' / (mu V_n)"]


def test_top_spin_turns_the_gross_sliding_relations(tmp_path):
    """Top spin faster than V_t / R: v_c = V_t - R w0 < 0, so friction drives the ball forward (s = -1): e_t > 1
    and w' = w0 - mu (1 + e) V_n / (k R) on the plotted gross-sliding lines."""
    varies = [parse_vary("ball.angle=30,60")]
    cases = build_cases(COARSE, varies, sets=[*FRICTION, "ball.spin=[0.0, 600.0, 0.0]"])
    rows = _oblique_rows(cases, [0.9, 0.9])
    shown = {}
    plot_sweep(tmp_path, cases, varies, rows, only=["sweep_restitution_tangential", "sweep_spin"], shown=shown)
    assert sorted(shown) == ["sweep_restitution_tangential.png", "sweep_spin.png"]
    (et,) = shown["sweep_restitution_tangential.png"]
    (w,) = shown["sweep_spin.png"]
    for i, c in enumerate(cases):
        sliding, _, slides = _reference(c.scene, 0.9, 0.41)
        assert slides and sliding["restitution_tangential"] > 1.0
        assert et["lines"][oblique.SLIDING][1][i] == pytest.approx(sliding["restitution_tangential"], rel=1e-12)
        V_n = c.scene.impact_speed
        assert w["lines"][oblique.SLIDING][1][i] == pytest.approx(600.0 - 0.3 * 1.9 * V_n / (0.41 * 0.01),
                                                                  rel=1e-12)


def test_chung_and_ooi_points_only_for_their_scene(tmp_path):
    """Chung and Ooi 2011 test 4's FE contact-point rebound angles are drawn for their Al2O3 sphere (R 2.5 mm,
    E 380 GPa, nu 0.23, 3.9 m/s, mu 0.092), not for the coarse steel ball nor for mu 2 % off."""
    scene = tmp_path / "alumina.toml"
    scene.write_text('name = "alumina"\n[ball]\nradius = 2.5e-3\ndensity = 4000.0\nyoungs_modulus = 380e9\n'
                     'poisson_ratio = 0.23\nspeed = 3.9\n[contact]\nfriction = 0.092\n')
    varies = [parse_vary("ball.angle=10,40,60")]
    cases = build_cases(scene, varies)
    assert oblique.chung_ooi_matches(cases[0].scene)
    assert not oblique.chung_ooi_matches(build_cases(scene, varies, sets=["contact.friction=0.094"])[0].scene)
    assert not oblique.chung_ooi_matches(build_cases(COARSE, varies, sets=FRICTION)[0].scene)
    shown = {}
    plot_sweep(tmp_path, cases, varies, _oblique_rows(cases, [0.99, 0.99, 0.99], k=0.4),
               only=["sweep_rebound_angle_contact"], shown=shown)
    (panel,) = shown["sweep_rebound_angle_contact.png"]
    x, y = panel["lines"][oblique.CHUNG_OOI_LABEL]
    assert x.tolist() == [10.0, 20.0, 30.0, 40.0, 50.0, 60.0]
    assert y.tolist() == [-1.6, -7.5, -3.6, 11.6, 29.4, 47.8]


def test_no_oblique_plots_without_an_angle_sweep_or_friction(tmp_path):
    """A sweep over ball.speed (oblique, with friction) and a sweep over ball.angle without friction (psi1 null,
    e_t 1) draw none of the oblique figures; so do rows with no finished case."""
    by_speed = [parse_vary("ball.speed=1,2")]
    cases = build_cases(COARSE, by_speed, sets=[*FRICTION, "ball.angle=45.0"])
    rows = _oblique_rows(cases, [0.9, 0.9])
    assert not set(figure_names(by_speed, rows)) & set(OBLIQUE_NAMES)
    shown = {}
    plot_sweep(tmp_path, cases, by_speed, rows, shown=shown)
    assert sorted(shown) == ["sweep.png", "sweep_contact_time.png", "sweep_restitution.png"]
    assert all(label.startswith(("run", "Hertz")) for p in shown["sweep.png"] for label in p["lines"])
    by_angle = [parse_vary("ball.angle=20,60")]
    cases = build_cases(COARSE, by_angle)
    rows = _oblique_rows(cases, [1.0, 1.0])
    for r in rows:
        r.update(restitution_tangential="1.0", psi1="", psi2="")
    assert figure_names(by_angle, rows) == ["sweep", "sweep_restitution", "sweep_contact_time"]
    rows = _oblique_rows(build_cases(COARSE, by_angle, sets=FRICTION), [0.9, 0.9])
    for r in rows:
        r["status"] = "failed"
    assert oblique.oblique_names(by_angle, rows) == []


def test_the_table_keeps_the_spin_and_the_plots_parse_it(tmp_path):
    """summary.json's angular_velocity_final is a sweep.csv column "[wx, wy, wz]"; read back, its y component
    is what the spin panel draws."""
    varies = [parse_vary("ball.angle=30,60")]
    cases = build_cases(COARSE, varies, sets=FRICTION)
    for i, c in enumerate(cases):
        (tmp_path / c.name).mkdir()
        (tmp_path / c.name / "summary.json").write_text(json.dumps({
            "restitution": 0.95, "contact_time": 4e-5, "velocity_final": [0.8, 0.0, 1.3],
            "angular_velocity_final": [0.0, 49.3 + i, 0.0], "inertia_ratio": 0.405, "restitution_tangential": 0.6,
            "rebound_angle": 30.0, "rebound_angle_contact": -20.0, "psi1": 2.0 + i, "psi2": -0.8, "wall_time": 1}))
    write_tables(tmp_path, cases, varies)
    columns, text_rows = read_table(tmp_path / "sweep.csv")
    assert "angular_velocity_final" in columns and text_rows[0]["angular_velocity_final"] == "[0.0, 49.3, 0.0]"
    shown = {}
    plot_sweep(tmp_path, cases, varies, text_rows, only=["sweep_spin"], shown=shown)
    np.testing.assert_allclose(shown["sweep_spin.png"][0]["lines"]["run"][1], [49.3, 50.3], rtol=1e-12)


@pytest.mark.parametrize("cell, expect", [
    ("[0.0, 49.3, 0.0]", [0.0, 49.3, 0.0]), ("(0 49.3 -1e-3)", [0.0, 49.3, -1e-3]), (" [1;2;3] ", [1.0, 2.0, 3.0]),
    ([0, 49.3, 0], [0.0, 49.3, 0.0]), (np.array([1.0, 2.0]), [1.0, 2.0]), ("", None), (None, None),
    ("[0.0, nan, 0.0]", None), ("[a, b]", None), ("[]", None), (True, None)])
def test_vector_cells_parse_robustly(cell, expect):
    assert oblique.vector(cell) == expect
