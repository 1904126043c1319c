"""The sweep's plots (impact_fenicsx/sweep/plots.py): the theory beside the runs, log axes over decades."""

from __future__ import annotations

import json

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
