"""Tests of impact_fenicsx.report: figures and report.md of a run folder, and `run.py report DIR`."""

from __future__ import annotations

import csv
import json
import math
import shutil

import numpy as np
import pytest
from conftest import run_python

from impact_fenicsx.analysis import hertz, report

PNGS = [name for name, _ in report.FIGURES.values()]
#: What a run makes: every run the energy, force and their new views; a j2 ball its plastic zone and residual
#: stress; stress.enabled the thesis's stress figures.
BASE = ["energy", "energy_partition", "force", "hysteresis"]
PLASTIC = ["plastic_zone", "residual"]
STRESS = ["wave", "pressure", "pressure_rt", "max_shear", "contours", "perzyna"]
THREE_D = ["patch", "stress_3d"]  # a 3D run: the contact patch and the 3D stress view, no axisymmetric stress
FRICTION = ["friction", "stick_slip"]  # a run with friction (contact_patch.npz then holds the stick flags)
FRICTION_AXISYMMETRIC = ["stick_radius"]  # an axisymmetric run with friction: the stick radius over time
ELASTIC_PNGS = [report.FIGURES[k][0] for k in BASE + STRESS]  # the coarse elastic run with stresses
J2_PNGS = [report.FIGURES[k][0] for k in BASE + PLASTIC]
BLOCK_PNGS = [report.FIGURES[k][0] for k in BASE]
COARSE = ["--set", "mesh.size_contact=160e-6", "--set", "output.report=true", "--force", "-q"]


def _non_blank(path):
    import matplotlib.image as mpimg

    img = mpimg.imread(str(path))
    return img.size > 0 and float(np.ptp(img[..., :3])) > 0.0


@pytest.fixture(scope="module")
def coarse_run(tmp_path_factory):
    """A coarse drop (768 dofs, 221 steps, about 1 s) with stresses and the report, run as `run.py`."""
    out = tmp_path_factory.mktemp("report") / "coarse"
    proc = run_python(["run.py", "scenes/coarse.toml", "--out", str(out), "--force", "-q",
                       "--set", "stress.enabled=true", "--set", "output.report=true"], timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.mark.subprocess
def test_run_writes_the_report(coarse_run):
    md = (coarse_run / "report.md").read_text()
    # a new figure needs a place in these tests
    assert set(BASE + PLASTIC + STRESS + THREE_D + FRICTION + FRICTION_AXISYMMETRIC) == set(report.FIGURES)
    for name in ELASTIC_PNGS:
        assert (coarse_run / name).exists(), name
        assert _non_blank(coarse_run / name), name
        assert f"]({name})" in md, name
    assert (coarse_run / "report.html").exists()
    table = _numbers_table(md)
    summary = json.loads((coarse_run / "summary.json").read_text())
    history = _history(coarse_run / "history.csv")
    # the simulation column is the run's: summary.json, and the force history read here with the csv module
    # (every step is a history row on the coarse drop); the report prints 4 significant digits
    assert _value(table["contact time"][0]) == pytest.approx(summary["contact_time"], rel=5e-4)
    assert _value(table["peak contact force"][0]) == pytest.approx(max(history["contact_force"]), rel=5e-3)
    assert "tangential_force" not in history and "## Friction" not in md  # frictionless: no friction figure
    for key in FRICTION:
        assert not (coarse_run / report.FIGURES[key][0]).exists(), key
    assert _value(table["max von Mises stress"][0]) == pytest.approx(summary["max_von_mises_stress"], rel=5e-4)
    # the Hertz column is Johnson's quasi-static impact (11.4), computed here from the scene's numbers: the
    # energy integral m v'^2 / 2 = m v^2 / 2 - 8/15 E* R^(1/2) delta^(5/2) gives the maximum indentation
    # delta = (15 m v^2 / (16 E* R^(1/2)))^(2/5), the force F_max = 4/3 E* R^(1/2) delta^(3/2), and the
    # contact time t_c = 2 delta / v int_0^1 (1 - x^(5/2))^(-1/2) dx; the report prints 4 digits: 5e-4
    from scipy.integrate import quad

    ball = summary["scene"]["ball"]
    R, rho, lam, mu, v = (ball[k] for k in ("radius", "density", "lame_lambda", "lame_mu", "speed"))
    E = mu * (3 * lam + 2 * mu) / (lam + mu)
    nu = lam / (2 * (lam + mu))
    e_star = E / (1 - nu**2)  # a rigid floor
    m = 4 / 3 * math.pi * R**3 * rho
    delta = (15 * m * v**2 / (16 * e_star * math.sqrt(R))) ** 0.4
    t_c = 2 * delta / v * quad(lambda x: (1 - x**2.5) ** -0.5, 0, 1)[0]
    assert _value(table["contact time"][1]) == pytest.approx(t_c, rel=5e-4)
    assert _value(table["peak contact force"][1]) == pytest.approx(4 / 3 * e_star * math.sqrt(R) * delta**1.5,
                                                                   rel=5e-4)
    assert _value(table["max indentation"][1]) == pytest.approx(delta, rel=5e-4)


_UNITS = {"us": 1e-6, "kN": 1e3, "N": 1.0, "mm": 1e-3, "um": 1e-6, "GPa": 1e9, "J": 1.0, "m/s": 1.0,
          "mm^3": 1e-9, "deg": 1.0, "rad/s": 1.0}


def _value(cell: str) -> float:
    """'44.74 us' -> 4.474e-05 (SI)."""
    number, unit = cell.split()[:2]
    return float(number) * _UNITS[unit]


def _numbers_table(md: str, section: str = "Numbers") -> dict[str, list[str]]:
    """The rows of a 4-column table of report.md (by its section title): quantity -> the other 3 cells."""
    body = md.split(f"## {section}", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in body.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0] not in ("quantity", "---"):
            rows[cells[0]] = cells[1:]
    return rows


def _history(path) -> dict[str, list[float]]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return {name: [float(r[i]) for r in rows[1:]] for i, name in enumerate(rows[0])}


@pytest.mark.subprocess
def test_report_subcommand_rebuilds_it(coarse_run, tmp_path):
    folder = tmp_path / "copy"
    shutil.copytree(coarse_run, folder)
    for name in [*ELASTIC_PNGS, "report.md", "report.html"]:
        (folder / name).unlink()
    proc = run_python(["run.py", "report", str(folder)], timeout=300)
    assert proc.returncode == 0, proc.stderr
    md = (folder / "report.md").read_text()
    for name in ELASTIC_PNGS:
        assert _non_blank(folder / name), name
        assert f"]({name})" in md


@pytest.mark.subprocess
def test_report_subcommand_refuses_a_folder_without_a_run(tmp_path):
    proc = run_python(["run.py", "report", str(tmp_path)], timeout=120)
    assert proc.returncode == 2
    assert "summary.json" in proc.stderr


def test_report_without_stresses(tmp_path):
    from conftest import REPO

    from impact_fenicsx.config.scene import load_scene
    from impact_fenicsx.run.runner import run_scene

    run_scene(load_scene(REPO / "scenes" / "coarse.toml"), tmp_path, force=True, quiet=True)
    md = report.build(tmp_path).read_text()
    assert "fig_energy.png" in md and "fig_force.png" in md
    assert "stress.enabled = false" in md
    assert _non_blank(tmp_path / "fig_energy.png")


def test_hertz_volume_integrals_max_shear():
    # 0.31 p0 at nu = 0.3 (Johnson 3.4); the 400 x 400 grid over 4a has cells of 0.01 a, and the maximum is
    # flat (quadratic) there, so the grid maximum is within 1e-3 of it
    a, p0 = 5.566e-4, 8.178e9
    tau, vm, vol, rate = report.hertz_volume_integrals(a, p0, 0.3, 2e9)
    assert tau == pytest.approx(0.310 * p0, rel=2e-3)
    # on the axis two principal stresses are equal, so von Mises = 2 x max shear there
    assert vm >= 2 * tau * (1 - 2e-3)
    assert vol > 0 and rate < 0
    assert report.hertz_volume_integrals(a, 0.1 * p0, 0.3, 2e9)[2:] == (0.0, 0.0)  # 0.62 p0 < 2 GPa: no yield


def test_hertz_p0():
    assert report.hertz_p0(1.0, 1.0) == pytest.approx(3 / (2 * math.pi), rel=1e-15)
    assert report.hertz_p0(1.0, 0.0) == 0.0
    h = hertz.HertzImpact.thesis_case()
    p0 = report.hertz_p0(h.max_contact_force, h.max_contact_radius)
    assert p0 == pytest.approx(h.max_pressure, rel=1e-14)


# ------------------------------------------------------------------------------ j2 ball, deformable floor
@pytest.fixture(scope="module")
def j2_run(tmp_path_factory):
    """scenes/plastic.toml (thesis ball, 2 m/s, j2, Y = 2 GPa) at 160 um: 768 dofs, about 3 s."""
    out = tmp_path_factory.mktemp("report_j2") / "j2"
    proc = run_python(["run.py", "scenes/plastic.toml", "--out", str(out), *COARSE], timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="module")
def block_run(tmp_path_factory):
    """scenes/block.toml (the thesis ball on a 3 cm steel block) at 160 um, about 2 s."""
    out = tmp_path_factory.mktemp("report_block") / "block"
    proc = run_python(["run.py", "scenes/block.toml", "--out", str(out), *COARSE], timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out


def _thesis_ball(summary):
    """R, rho, E, nu, v, Y of the run's ball, from its scene (Lame parameters to E, nu: Johnson's relations)."""
    ball = summary["scene"]["ball"]
    lam, mu = ball["lame_lambda"], ball["lame_mu"]
    return (ball["radius"], ball["density"], mu * (3 * lam + 2 * mu) / (lam + mu), lam / (2 * (lam + mu)),
            ball["speed"], ball["yield_strength"])


def _thornton_by_hand(R, rho, es, v, Y):
    """Thornton 1997 written out here (independent of thornton.py): the yield velocity and closed-form e of
    his eq. for a sphere (R, rho) on a flat of infinite mass with the contact modulus es, and the dent from
    the loading line and the enlarged-radius unloading. p_y = 1.6 Y; returns (e, delta_r in m)."""
    m = 4 / 3 * math.pi * R**3 * rho
    py = 1.6 * Y
    vy = math.sqrt(math.pi**4 / 40) * math.sqrt(py**5 / (es**4 * rho))  # Thornton's 1.56 (p_y^5/(E*^4 rho))^1/2
    r = vy / v
    e = math.sqrt(6 * math.sqrt(3) / 5) * math.sqrt(1 - r**2 / 6) * (r / (r + 2 * math.sqrt(6 / 5 - r**2 / 5))) ** 0.25
    ay = math.pi * py * R / (2 * es)
    dy = ay**2 / R
    fy = 4 / 3 * es * math.sqrt(R) * dy**1.5
    k = math.pi * py * R
    # 1/2 m v^2 = 2/5 F_y delta_y + F_y x + k x^2 / 2 with x = delta* - delta_y
    x = max(np.roots([k / 2, fy, 0.4 * fy * dy - 0.5 * m * v**2]).real)
    d_star, f_star = dy + x, fy + k * x
    rp = 4 * es * (R * d_star) ** 1.5 / (3 * f_star)
    return e, d_star - (3 * f_star / (4 * es * math.sqrt(rp))) ** (2 / 3)


@pytest.mark.subprocess
def test_j2_report_has_its_figures(j2_run):
    md = (j2_run / "report.md").read_text()
    for name in J2_PNGS:
        assert _non_blank(j2_run / name), name
        assert f"]({name})" in md, name
    for key in STRESS:  # stress.enabled stays false for j2: no stress figures, and the report says so
        assert not (j2_run / report.FIGURES[key][0]).exists(), key
    assert "stress.enabled = false" in md
    assert (j2_run / "report.html").read_text().count("<img") == len(J2_PNGS)


@pytest.mark.subprocess
def test_j2_report_against_thornton_and_johnson(j2_run):
    from impact_fenicsx.analysis import thornton

    md = (j2_run / "report.md").read_text()
    table = _numbers_table(md, "Plasticity: against Thornton 1997")
    summary = json.loads((j2_run / "summary.json").read_text())
    R, rho, E, nu, v, Y = _thesis_ball(summary)
    e_th, dent_th = _thornton_by_hand(R, rho, E / (1 - nu**2), v, Y)
    # Thornton's column against the model written out above; the report prints 4 significant digits (5e-4)
    assert float(table["restitution"][1]) == pytest.approx(e_th, rel=5e-4)
    assert _value(table["permanent dent (approach left after separation)"][1]) == pytest.approx(dent_th, rel=5e-4)
    # and against the published numbers for this ball (e = 0.652, dent 18.5 um, to their last digit)
    assert float(table["restitution"][1]) == pytest.approx(0.652, abs=5e-4)
    assert _value(table["permanent dent (approach left after separation)"][1]) == pytest.approx(18.5e-6, abs=5e-8)
    # the simulation column is the run's summary
    assert float(table["restitution"][0]) == pytest.approx(summary["restitution"], rel=5e-4)
    assert _value(table["permanent dent (approach left after separation)"][0]) == pytest.approx(
        summary["permanent_dent"], rel=5e-4)
    assert _value(table["plastic work"][0]) == pytest.approx(summary["plastic_dissipation"], rel=5e-4)
    # Thornton's plastic work is all of his loss, (1 - e^2) 1/2 m v^2 with the sphere's mass
    m = 4 / 3 * math.pi * R**3 * rho
    assert _value(table["plastic work"][1]) == pytest.approx((1 - e_th**2) * 0.5 * m * v**2, rel=5e-4)
    # first yield: Johnson's column is thornton.first_yield_contact (von Mises on the axis, p0 = 1.61 Y)
    fy = thornton.first_yield_contact(R, m, E / (1 - nu**2), nu, Y)
    assert _value(table["first yield: contact force"][2]) == pytest.approx(fy.force, rel=5e-4)
    assert _value(table["first yield: approach"][2]) == pytest.approx(fy.approach, rel=5e-4)
    assert float(table["first yield: peak pressure p0 / Y"][2].split()[0]) == pytest.approx(1.60, abs=0.02)  # Johnson
    # the run's first yield is the first history row with plastic work, read here with the csv module
    history = _history(j2_run / "history.csv")
    i = next(k for k, w in enumerate(history["plastic_work"]) if w > 0)
    assert _value(table["first yield: contact force"][0]) == pytest.approx(history["contact_force"][i], rel=5e-4)
    assert _value(table["first yield: time"][0]) == pytest.approx(history["time"][i], rel=5e-4)
    # the energy check, printed: (1 - e^2) E0 = plastic + vibration + viscous + contact loss
    cell = table["(1 - e^2) E0 against plastic + vibration + viscous + contact (+ floor)"][0]
    lhs, rhs = (_value(c) for c in cell.split(" against "))
    e0, e = summary["energy_initial"], summary["restitution"]
    assert lhs == pytest.approx((1 - e**2) * e0, rel=5e-4)
    vib = summary["energy_final"] - 0.5 * summary["mass"] * summary["rebound_speed"] ** 2
    assert rhs == pytest.approx(summary["plastic_dissipation"] + vib - summary["energy_contact_work"], rel=5e-4)


@pytest.mark.subprocess
def test_rate_independent_run_gets_the_perzyna_range(j2_run):
    md = (j2_run / "report.md").read_text()
    table = _numbers_table(md, "Plastic work against the thesis's Perzyna estimate")
    integral = _value(table["int mu dE_p/dt dt on the Hertz field (J Pa s)"][1].replace("J Pa s", "J"))
    assert integral < 0  # the thesis's sign: energy leaves
    lo, hi = (_value(c) for c in table["the estimate at the thesis's mu = 1e5 .. 1e6 Pa s"][1].split(" .. "))
    # E_p = -int / mu at mu = 1e5 and 1e6 Pa s (printed to 4 digits)
    assert lo == pytest.approx(-integral / 1e5, rel=1e-3) and hi == pytest.approx(-integral / 1e6, rel=1e-3)
    assert "They differ because" in md


@pytest.mark.subprocess
def test_perzyna_estimate_meets_the_coupled_model_at_large_mu(tmp_path):
    """At mu = 1e8 Pa s the flow relaxes the stress on the time scale mu / (2G) = 0.6 ms, 14 contact times:
    the stress stays near the elastic one, and the coupled plastic work approaches Perzyna's power
    sigma : d eps_p/dt = (|dev| - k) |dev| / mu on the Hertz field, twice eq. 4.8 as printed."""
    out = tmp_path / "mu1e8"
    proc = run_python(["run.py", "scenes/plastic.toml", "--out", str(out), "--set",
                       "ball.viscoplastic_viscosity=1e8", *COARSE], timeout=300)
    assert proc.returncode == 0, proc.stderr
    md = (out / "report.md").read_text()
    table = _numbers_table(md, "Plastic work against the thesis's Perzyna estimate")
    summary = json.loads((out / "summary.json").read_text())
    run_cell, thesis_cell, law_cell = table["plastic work at mu = 1e+08 Pa s"]
    integral = _value(table["int mu dE_p/dt dt on the Hertz field (J Pa s)"][1].replace("J Pa s", "J"))
    assert _value(run_cell) == pytest.approx(summary["plastic_dissipation"], rel=5e-4)
    assert _value(thesis_cell) == pytest.approx(-integral / 1e8, rel=1e-3)  # eq. 4.8 / mu, 4 digits each
    assert _value(law_cell) == pytest.approx(2 * _value(thesis_cell), rel=1e-3)
    # the relaxation over the contact is 2 G t_c / mu = 0.074 of the overstress, which shifts the plastic
    # work by about as much (measured 1.7 % at 160 um): 10 % leaves room for the coarse mesh's stress field
    assert summary["plastic_dissipation"] == pytest.approx(_value(law_cell), rel=0.10)
    # ... and tells the factor 2 apart: eq. 4.8 as printed is half of it
    assert abs(summary["plastic_dissipation"] / _value(thesis_cell) - 2.0) < 0.2


def _partition_by_hand(history, e0, floor: bool):
    """The ledger's terms over E0 read from history.csv with the csv module (energy.py's balance)."""
    terms = {"kinetic (ball)": history["kinetic_energy"], "stored elastic (ball)": history["elastic_energy"],
             "viscous (Kelvin-Voigt)": history["dissipated_energy"],
             "taken by the contact (-W_c)": [-w for w in history["contact_work"]]}
    if "plastic_work" in history:
        terms["plastic work (ball)"] = history["plastic_work"]
    if floor:
        terms["kinetic (floor)"] = history["floor_kinetic_energy"]
        terms["stored elastic (floor)"] = history["floor_elastic_energy"]
    return {k: np.asarray(v) / e0 for k, v in terms.items()}


@pytest.mark.subprocess
@pytest.mark.parametrize("which", ["j2_run", "block_run"])
def test_energy_partition_sums_to_one(which, request):
    folder = request.getfixturevalue(which)
    summary = json.loads((folder / "summary.json").read_text())
    history = _history(folder / "history.csv")
    t, terms, residual = report.energy_partition(report.RunData(folder))
    expected = _partition_by_hand(history, summary["energy_initial"], floor=which == "block_run")
    assert set(terms) == set(expected)  # the floor's terms are there for the block, plastic work for j2
    for k, v in expected.items():
        np.testing.assert_allclose(terms[k], v, rtol=1e-13, atol=1e-16, err_msg=k)
    # the bands sum to 1 within the ledger residual (both read from a 17-digit csv: 1e-12)
    total = np.sum(list(terms.values()), axis=0)
    np.testing.assert_allclose(total - 1.0, residual, atol=1e-12)
    assert np.max(np.abs(residual)) < 1e-8  # and the ledger closed (the Newton tolerance)
    if which == "j2_run":
        assert terms["plastic work (ball)"][-1] == pytest.approx(
            summary["plastic_dissipation"] / summary["energy_initial"], rel=1e-12)
        assert terms["plastic work (ball)"][-1] > 0.2  # a quarter of the energy at 2 m/s (e = 0.84)
    else:
        peak = np.max(terms["stored elastic (floor)"])
        # the floor stores about half the elastic energy at maximum compression: equal steels, equal compliance
        # (1 - nu^2)/E in the combined modulus, so the Hertz energy splits 1:1 between the bodies; 0.4-0.6
        # leaves room for the block's finite size and the wave it carries away
        assert 0.4 < peak < 0.6


@pytest.mark.subprocess
def test_block_report_shows_the_floor(block_run):
    md = (block_run / "report.md").read_text()
    for name in BLOCK_PNGS:
        assert _non_blank(block_run / name), name
        assert f"]({name})" in md, name
    for key in PLASTIC + STRESS:
        assert not (block_run / report.FIGURES[key][0]).exists(), key
    assert "## Plasticity" not in md and "Perzyna estimate" not in md  # elastic ball and floor
    table = _numbers_table(md)
    summary = json.loads((block_run / "summary.json").read_text())
    assert _value(table["floor energy left (kinetic + elastic)"][0]) == pytest.approx(
        summary["floor_energy_final"], rel=5e-4)
    # Hertz with the combined modulus of ball and block (the same steel): 1/E* = 2 (1 - nu^2)/E, the issue's
    # 60.2 us for this case; computed here as in test_run_writes_the_report
    from scipy.integrate import quad

    R, rho, E, nu, v, _ = _thesis_ball(summary)
    e_star = E / (2 * (1 - nu**2))
    m = 4 / 3 * math.pi * R**3 * rho
    delta = (15 * m * v**2 / (16 * e_star * math.sqrt(R))) ** 0.4
    t_c = 2 * delta / v * quad(lambda x: (1 - x**2.5) ** -0.5, 0, 1)[0]
    assert _value(table["contact time"][1]) == pytest.approx(t_c, rel=5e-4)
    assert _value(table["contact time"][1]) == pytest.approx(60.2e-6, abs=0.05e-6)
    assert "E* = 115.4 GPa" in md  # the header names the combined modulus (E/(2(1 - nu^2)) = 115.4 GPa)
    # the Hertz impact the figures draw (force history, hysteresis) is this one too
    assert report.RunData(block_run).impact.contact_time == pytest.approx(t_c, rel=1e-6)


@pytest.mark.subprocess
def test_two_balls_report_the_relative_restitution_and_the_collision(tmp_path):
    """floor.shape = "sphere", the ball at 4 m/s on an equal ball at rest: the header names the sphere; Hertz
    is the rigid plane's at 2 m/s (R/2, m/2, E*/2, 4 m/s); the ball's own restitution is set beside 0 (equal
    masses: it stops), the relative one beside 1, and the floor keeps the whole energy as the 1-D elastic
    collision of equal masses says."""
    out = tmp_path / "two"
    proc = run_python(["run.py", "scenes/coarse.toml", "--out", str(out), "--set", "ball.speed=4", "--set",
                       "floor.model=elastic", "--set", "floor.shape=sphere", "--set", "floor.support=free", "--set",
                       "floor.radius=0.01", *COARSE], timeout=300)
    assert proc.returncode == 0, proc.stderr
    md = (out / "report.md").read_text()
    assert "Floor: elastic sphere, radius 10 mm, support free" in md
    table = _numbers_table(md)
    summary = json.loads((out / "summary.json").read_text())
    assert _value(table["contact time"][1]) == pytest.approx(45.59e-6, abs=0.01e-6)  # the rigid plane's, 2 m/s
    assert float(table["restitution"][1]) == 0.0
    assert float(table["restitution, relative speeds"][0]) == pytest.approx(summary["restitution_relative"],
                                                                           rel=1e-5)
    assert float(table["restitution, relative speeds"][1]) == 1.0
    e0 = 0.5 * (4.0 / 3.0 * math.pi * 0.01**3 * 7850.0) * 4.0**2
    assert _value(table["floor energy left (kinetic + elastic)"][1]) == pytest.approx(e0, rel=5e-4)


@pytest.mark.subprocess
def test_elastic_ball_denting_a_j2_floor(tmp_path):
    """The issue's soft floor (aluminium-like: E 70 GPa, nu 0.33, Y 300 MPa) under the elastic thesis ball:
    Thornton with the combined modulus and the floor's yield strength, the dent the floor's."""
    out = tmp_path / "jfloor"
    proc = run_python(["run.py", "scenes/block.toml", "--out", str(out), "--set", 'floor.model="j2"',
                       "--set", "floor.youngs_modulus=70e9", "--set", "floor.poisson_ratio=0.33",
                       "--set", "floor.yield_strength=300e6", *COARSE], timeout=300)
    assert proc.returncode == 0, proc.stderr
    md = (out / "report.md").read_text()
    for name in BLOCK_PNGS:
        assert _non_blank(out / name), name
    assert "only a j2 ball writes it" in md  # no plastic_snapshots.npz for the floor: said, not failed
    summary = json.loads((out / "summary.json").read_text())
    R, rho, E, nu, v, _ = _thesis_ball(summary)
    es = 1 / ((1 - nu**2) / E + (1 - 0.33**2) / 70e9)
    e_th, dent_th = _thornton_by_hand(R, rho, es, v, 300e6)
    table = _numbers_table(md, "Plasticity: against Thornton 1997")
    assert float(table["restitution"][1]) == pytest.approx(e_th, rel=5e-4)  # 4 digits printed
    dent = table["permanent dent (approach left after separation)"]
    assert _value(dent[1]) == pytest.approx(dent_th, rel=5e-4)
    assert _value(dent[0]) == pytest.approx(summary["floor_permanent_dent"], rel=5e-4)
    assert _value(table["plastic work"][0]) == pytest.approx(summary["floor_plastic_dissipation"], rel=5e-4)
    numbers = _numbers_table(md)
    assert _value(numbers["floor permanent dent"][0]) == pytest.approx(summary["floor_permanent_dent"], rel=5e-4)


@pytest.mark.subprocess
@pytest.mark.parametrize("which", ["j2_run", "block_run"])
def test_report_subcommand_rebuilds_j2_and_floor_reports(which, request, tmp_path):
    folder = tmp_path / "copy"
    shutil.copytree(request.getfixturevalue(which), folder)
    pngs = J2_PNGS if which == "j2_run" else BLOCK_PNGS
    for name in [*pngs, "report.md", "report.html"]:
        (folder / name).unlink()
    proc = run_python(["run.py", "report", str(folder)], timeout=300)
    assert proc.returncode == 0, proc.stderr
    md = (folder / "report.md").read_text()
    for name in pngs:
        assert _non_blank(folder / name), name
        assert f"]({name})" in md, name


# ------------------------------------------------------------------------------------------------ 3D (issue 17)
@pytest.fixture(scope="module")
def run_3d(tmp_path_factory):
    """The coarse drop on the quarter 3D model (6243 dofs, 219 steps, about 4 s) with fields.xdmf and the
    report, run as `run.py`."""
    out = tmp_path_factory.mktemp("report_3d") / "c3d"
    proc = run_python(["run.py", "scenes/coarse.toml", "--out", str(out), "--set", 'geometry.kinematics="3d"',
                       "--set", "output.xdmf=true", "--set", "output.report=true", "--force", "-q"], timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.mark.subprocess
def test_3d_report_has_the_patch_and_the_stress_view(run_3d):
    md = (run_3d / "report.md").read_text()
    for name in [report.FIGURES[k][0] for k in BASE + THREE_D]:
        assert _non_blank(run_3d / name), name
        assert f"]({name})" in md, name
    for key in STRESS + PLASTIC + FRICTION:  # no axisymmetric stress data in 3D, no friction: left out, not failed
        assert not (run_3d / report.FIGURES[key][0]).exists(), key
    assert "Figure" not in md.split("## Notes", 1)[1].split("## Figures", 1)[0]  # no "Figure ... not made"
    assert "kinematics 3d" in md
    summary = json.loads((run_3d / "summary.json").read_text())
    table = _numbers_table(md)
    assert table["kinematics"][0] == "3d" and table["symmetry"][0] == "quarter"
    assert int(table["dofs"][0]) == summary["dofs"] == summary["ndofs"]
    v = [float(c) for c in table["velocity_final"][0].split("]")[0].strip("[").split(",")]
    np.testing.assert_allclose(v, summary["velocity_final"], rtol=5e-4, atol=5e-4 * abs(summary["impact_speed"]))
    w = [float(c) for c in table["angular_velocity_final"][0].split("]")[0].strip("[").split(",")]
    np.testing.assert_allclose(w, summary["angular_velocity_final"], rtol=5e-4, atol=1e-12)
    # the peak nodal pressure printed is the patch's, F_i / w_i at the peak force (4 digits)
    patch = np.load(run_3d / "contact_patch.npz")
    p_max = float((patch["peak_forces"] / patch["weights"]).max())
    assert _value(table["max contact pressure (nodal F/w at the peak force)"][0]) == pytest.approx(p_max, rel=5e-4)
    assert (run_3d / "report.html").read_text().count("<img") == len(BASE + THREE_D)


@pytest.mark.subprocess
def test_3d_stress_view_is_the_peak_frame(run_3d):
    """The 3D view's frame is fields.xdmf's nearest the peak force (frames every 2 steps here), and its von
    Mises maximum is Hertz's at that force: 0.62 p0 below the surface for nu = 0.3 (Johnson sec. 3.4, fig.
    4.6; hertz_volume_integrals on the Hertz field), with p0 = 3F/(2 pi a^2) of the run's peak. Measured
    on this run: +1.4 % (5.172 against 5.101 GPa; the P1 cells at 160 um are constant-stress pieces of a
    maximum 0.48 a = 1.7 cells deep, and the largest lands on its flat top). The bound, 10 %, leaves room
    for another mesh; a wrong material (Lame constants swapped: the stress of the same strain changes by tens
    of per cent) or the strain of a wrong frame (the rest state: 0) fails it."""
    from impact_fenicsx.analysis.report.view3d import stress_3d_view, xdmf_frames

    run = report.RunData(run_3d)
    view = stress_3d_view(run)
    summary = run.summary
    _, _, frames = xdmf_frames(run_3d / "fields.xdmf")
    dt = summary["dt"]
    assert abs(float(view["time"]) - summary["max_contact_force_time"]) <= 1.5 * dt
    assert abs(float(view["time"]) - summary["max_contact_force_time"]) == min(
        abs(t - summary["max_contact_force_time"]) for t, _ in frames)
    f, a = summary["max_contact_force"], summary["max_contact_radius"]
    p0 = float(report.hertz_p0(f, a))
    _, vm_hertz, _, _ = report.hertz_volume_integrals(a, p0, run.nu, run.yield_strength)
    assert float(view["max_von_mises"]) == pytest.approx(vm_hertz, rel=0.10)


def test_tet_von_mises_of_a_uniform_strain():
    """A linear displacement u = (E + W) X (E symmetric, W a rotation rate: no stress) on four tetrahedra of
    a unit cube gives the same stress in every one: von Mises from the principal stresses (numpy's
    eigenvalues) of sigma = lambda tr(E) I + 2 mu E, to round-off."""
    from impact_fenicsx.analysis.report.view3d import tet_von_mises

    rng = np.random.default_rng(7)
    E = rng.normal(size=(3, 3)) * 1e-3
    E = 0.5 * (E + E.T)
    W = rng.normal(size=(3, 3)) * 1e-3
    W = 0.5 * (W - W.T)
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [1, 1, 0]], dtype=float) * 1e-3
    cells = np.array([[0, 1, 2, 3], [1, 2, 3, 4], [1, 2, 4, 5], [0, 2, 1, 3]])
    u = pts @ (E + W).T
    lam, mu = 121e9, 80.8e9
    s = np.linalg.eigvalsh(lam * np.trace(E) * np.eye(3) + 2 * mu * E)
    expected = math.sqrt(0.5 * ((s[0] - s[1]) ** 2 + (s[1] - s[2]) ** 2 + (s[2] - s[0]) ** 2))
    np.testing.assert_allclose(tet_von_mises(pts, cells, u, lam, mu), expected, rtol=1e-9)


def test_the_patch_mirrors_to_the_whole_plane():
    """A quarter model's candidates mirror into the four quadrants; those on a symmetry plane (x = 0 or y = 0,
    which a reflection maps to themselves) are kept once."""
    from impact_fenicsx.analysis.report.view3d import mirrored

    patch = {"x": np.array([0.0, 1e-4, 0.0, 2e-4]), "y": np.array([0.0, 0.0, 1e-4, 3e-4]),
             "symmetry": np.array("quarter")}
    x, y, v = mirrored(patch, np.array([1.0, 2.0, 3.0, 4.0]))
    got = sorted(zip(np.round(x * 1e4, 12), np.round(y * 1e4, 12), v, strict=True))
    expected = sorted([(0.0, 0.0, 1.0), (1.0, 0.0, 2.0), (-1.0, 0.0, 2.0), (0.0, 1.0, 3.0), (0.0, -1.0, 3.0),
                       (2.0, 3.0, 4.0), (2.0, -3.0, 4.0), (-2.0, 3.0, 4.0), (-2.0, -3.0, 4.0)])
    assert got == expected


# ------------------------------------------------------------------------------------ friction (issue 18)
def _oblique_report_run(out, angle, mu):
    """`run.py` on the coarse ball at `angle` degrees with friction `mu`, 300 um on the 3D half model, with the
    report; returns the run folder."""
    proc = run_python(["run.py", "scenes/coarse.toml", "--out", str(out), "--set", f"ball.angle={angle}", "--set",
                       f"contact.friction={mu}", "--set", "mesh.size_contact=300e-6", "--set", "mesh.size_far=1.5e-3",
                       "--set", "output.report=true", "--force", "-q"], timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="module")
def friction_run(tmp_path_factory):
    """The coarse ball at 60 degrees with mu = 0.1 on the 3D half model (300 um, 6294 dofs, 216 steps, about
    13 s) with the report, run as `run.py`: psi1 = 14.3, far beyond Maw's 4 chi = 5.77, gross sliding all through."""
    return _oblique_report_run(tmp_path_factory.mktemp("report_friction") / "f60", angle=60, mu=0.1)


def _panel(data, ylabel):
    return next(p for p in data if p["ylabel"] == ylabel)


@pytest.mark.subprocess
def test_friction_figure_draws_the_history(friction_run, tmp_path):
    """fig_friction's lines are history.csv's columns (read with the csv module): |T| and mu F with mu of
    scene.toml's contact.friction, the stick fraction and the energies. In gross sliding every contact node
    slips, so |T| = mu F where loaded (measured: 0.99898 .. 1.0000000010 of mu F over the 204 loaded rows; the
    low end is the first step's) and nothing sticks: the stick/slip map shows every loaded node slipping."""
    import tomllib

    md = (friction_run / "report.md").read_text()
    name = report.FIGURES["friction"][0]
    assert _non_blank(friction_run / name) and f"]({name})" in md
    assert (friction_run / report.FIGURES["stick_slip"][0]).exists() and "holds no per-node stick flags" not in md
    patch = np.load(friction_run / "contact_patch.npz")
    assert not patch["stick"].any() and not patch["peak_stick"].any()
    mu = tomllib.loads((friction_run / "scene.toml").read_text())["contact"]["friction"]
    assert mu == 0.1
    h = {k: np.asarray(v) for k, v in _history(friction_run / "history.csv").items()}
    data = report.fig_friction(report.RunData(friction_run), tmp_path / name)
    t = h["time"] * 1e6
    forces = _panel(data, "force (N)")["lines"]
    expected = {"tangential force |T|": h["tangential_force"], f"mu F (mu = {mu:g})": mu * h["contact_force"]}
    stick = _panel(data, "stick fraction")["lines"]
    energy = _panel(data, "energy (J)")["lines"]
    cols = {"kinetic": "kinetic_energy", "elastic": "elastic_energy", "friction work": "friction_work",
            "total mechanical (total_energy)": "total_energy"}
    assert set(forces) == set(expected) and set(stick) == {"stick fraction (of the contact area)"}
    assert set(energy) == {*cols, "total + friction work"}
    for label, y in expected.items():
        np.testing.assert_allclose(forces[label][0], t, rtol=1e-12)
        np.testing.assert_allclose(forces[label][1], y, rtol=1e-12, atol=0, err_msg=label)
    np.testing.assert_allclose(stick["stick fraction (of the contact area)"][1], h["stick_fraction"], rtol=1e-12)
    for label, col in cols.items():
        np.testing.assert_allclose(energy[label][1], h[col], rtol=1e-12, err_msg=label)
    np.testing.assert_allclose(energy["total + friction work"][1], h["total_energy"] + h["friction_work"], rtol=1e-12)
    loaded = h["contact_force"] > 0.0
    assert loaded.sum() > 100
    ratio = forces["tangential force |T|"][1][loaded] / forces[f"mu F (mu = {mu:g})"][1][loaded]
    assert np.all(np.abs(ratio - 1.0) < 2e-3)  # gross sliding: T = mu F within 0.2 %
    assert np.all(stick["stick fraction (of the contact area)"][1] == 0.0)
    # friction takes energy and never gives it: the work rises, and total + friction work stays at E0
    assert np.all(np.diff(h["friction_work"]) >= 0.0) and h["friction_work"][-1] > 0.1 * h["total_energy"][0]
    e0 = json.loads((friction_run / "summary.json").read_text())["energy_initial"]
    np.testing.assert_allclose(energy["total + friction work"][1] - h["contact_work"], e0, rtol=1e-8)


@pytest.mark.subprocess
def test_friction_energy_partition_closes(friction_run):
    """The partition carries the friction work: the bands sum to 1 within the ledger residual, the friction
    band ends at summary.json's friction_dissipation over E0 (0.139 here)."""
    summary = json.loads((friction_run / "summary.json").read_text())
    _, terms, residual = report.energy_partition(report.RunData(friction_run))
    assert "friction work (Coulomb)" in terms
    total = np.sum(list(terms.values()), axis=0)
    np.testing.assert_allclose(total - 1.0, residual, atol=1e-12)
    assert np.max(np.abs(residual)) < 1e-8
    assert terms["friction work (Coulomb)"][-1] == pytest.approx(
        summary["friction_dissipation"] / summary["energy_initial"], rel=1e-12)


@pytest.mark.subprocess
def test_friction_table_against_the_rigid_body(friction_run):
    """The table prints summary.json's e_t, angles, impulse, psi1 / psi2 and friction loss (4-5 digits) and,
    beside them, the rigid body's gross-sliding impulse relations computed here with the run's e and k:
    v_x' = V_t - mu (1 + e) V_n, w' = mu (1 + e) V_n / (k R), v_c' = v_x' - R w', psi = kappa v_c / (mu V_n).
    Measured: e_t 0.88457 against 0.88454, the contact point's angle 46.16 against 46.09 deg, psi2 8.578
    against 8.556 (Maw's e = 1, k = 0.4: psi1 - 4 chi = 8.501), friction loss 0.009059 against 0.009045 J."""
    md = (friction_run / "report.md").read_text()
    s = json.loads((friction_run / "summary.json").read_text())
    table = _numbers_table(md, "Friction and oblique impact")
    ball = s["scene"]["ball"]
    mu, R, nu = 0.1, ball["radius"], ball["lame_lambda"] / (2 * (ball["lame_lambda"] + ball["lame_mu"]))
    e, k, m, V_n = s["restitution"], s["inertia_ratio"], s["mass"], s["impact_speed"]
    V_t = ball["speed"] * math.sin(math.radians(60.0))
    p = mu * (1 + e) * V_n
    v_x, w = V_t - p, p / (k * R)
    v_c, v_z = v_x - R * w, e * V_n
    kappa = 2 * (1 - nu) / (2 - nu)
    assert table["regime"][1] == "gross sliding"
    for key, ref, rel in [("restitution_tangential", v_x / V_t, 1e-3),
                          ("rebound_angle", math.degrees(math.atan2(v_x, v_z)), 1e-3),
                          ("rebound_angle_contact", math.degrees(math.atan2(v_c, v_z)), 1e-2),
                          ("psi1", kappa * V_t / (mu * V_n), 1e-9), ("psi2", kappa * v_c / (mu * V_n), 1e-2)]:
        sim, rig = (float(c.split()[0]) for c in table[key][:2])
        assert sim == pytest.approx(s[key], rel=5e-5 if key == "restitution_tangential" else 5e-4), key
        assert rig == pytest.approx(ref, rel=5e-4), key
        assert s[key] == pytest.approx(ref, rel=rel), key
    assert float(table["tangential_impulse"][1].split()[0]) == pytest.approx(-p * m, rel=5e-4)
    loss = 0.5 * m * (V_t**2 - v_x**2) - 0.5 * k * m * R**2 * w**2
    assert _value(table["friction_dissipation"][1]) == pytest.approx(loss, rel=5e-4)
    assert _value(table["friction_dissipation"][0]) == pytest.approx(s["friction_dissipation"], rel=5e-4)
    assert _value(table["friction_dissipation"][0]) == pytest.approx(loss, rel=1e-2)
    chi = (1 - nu) * (1 + 1 / 0.4) / (2 - nu)
    assert float(table["psi2"][2]) == pytest.approx(s["psi1"] - 4 * chi, rel=5e-4)
    assert float(table["max T / (mu F) over the contact"][0]) == pytest.approx(1.0, abs=1e-4)
    numbers = _numbers_table(md)  # the 3D rows: the rigid body's rebound beside the run's
    assert _value(numbers["initial energy"][1]) == pytest.approx(0.5 * 4 / 3 * math.pi * R**3 * ball["density"]
                                                                 * ball["speed"] ** 2, rel=5e-4)
    assert "(rigid body)" in numbers["velocity_final"][1] and "(rigid body)" in numbers["angular_velocity_final"][1]


def test_maw_psi2_curve():
    """Maw, Barber and Fawcett for nu = 0.3: the issue's table at psi1 = 1 .. 5, 0 at psi1 = 0 and at
    4 chi = 5.766, psi1 - 4 chi beyond; for another nu only the gross-sliding line."""
    chi = 0.7 * 3.5 / 1.7
    assert chi == pytest.approx(1.441, abs=5e-4)
    for x, y in zip([1, 2, 3, 4, 5], [-0.06, -0.84, -1.38, -1.44, -0.77], strict=True):
        assert report.maw_psi2(float(x), 0.3) == pytest.approx(y, abs=1e-12)
    assert report.maw_psi2(4 * chi, 0.3) == pytest.approx(0.0, abs=1e-12)
    assert report.maw_psi2(10.0, 0.3) == pytest.approx(10.0 - 4 * chi, rel=1e-12)
    assert report.maw_psi2(0.5, 0.3) == pytest.approx(-0.03, abs=1e-12)  # linear from psi2(0) = 0
    assert report.maw_psi2(-1.0, 0.3) is None and report.maw_psi2(3.0, 0.23) is None


@pytest.fixture(scope="module")
def partial_slip_run(tmp_path_factory):
    """The coarse ball at 20 degrees with mu = 0.3 (psi1 = 0.98: Maw's partial slip, a stick zone that grows and
    shrinks) on the 3D half model at 300 um with the report (about 22 s), run as `run.py`."""
    return _oblique_report_run(tmp_path_factory.mktemp("report_partial_slip") / "a20", angle=20, mu=0.3)


@pytest.mark.subprocess
def test_stick_slip_map_of_recorded_flags(partial_slip_run, tmp_path):
    """contact_patch.npz's per-node flags of a partial-slip run (`stick` records x candidates, `peak_stick`,
    and the friction forces `tangential_forces`) against history.csv: each record's stick share of the loaded
    area is the row's stick_fraction and copies x sum t_x its tangential force (measured: equal, and 4e-16 of
    the largest), every t_i inside its Coulomb disk, only loaded nodes stick; the map's stick and slip points
    are the flagged candidates mirrored to the whole plane (the half model: a node off y = 0 twice), some
    sticking and some slipping at the peak (measured 11 of 13 loaded nodes stick), and report.md lists it."""
    folder = partial_slip_run
    patch = dict(np.load(folder / "contact_patch.npz"))
    h = {k: np.asarray(v) for k, v in _history(folder / "history.csv").items()}
    w, mu = patch["weights"], 0.3
    n = w.size
    assert patch["stick"].shape == patch["forces"].shape
    assert patch["tangential_forces"].shape == (*patch["forces"].shape, 2)
    records = zip(patch["times"], patch["forces"], patch["stick"], patch["tangential_forces"], strict=True)
    for t, f, stick, tf in records:
        row = np.flatnonzero(h["time"] == t)
        assert row.size == 1, t
        assert not np.any(stick & (f <= 0)) and np.all(tf[f <= 0] == 0.0)
        assert np.all(np.linalg.norm(tf, axis=1) <= mu * f * (1 + 1e-6))
        assert w[stick].sum() / w[f > 0].sum() == pytest.approx(h["stick_fraction"][row[0]], rel=1e-12, abs=1e-15)
        assert abs(int(patch["copies"]) * tf[:, 0].sum()) == pytest.approx(h["tangential_force"][row[0]], rel=1e-9,
                                                                          abs=1e-12 * h["tangential_force"].max())
    loaded = patch["peak_forces"] > 0
    assert 0 < patch["peak_stick"].sum() < loaded.sum() and patch["peak_stick"].shape == (n,)
    run = report.RunData(folder)
    data = report.fig_stick_slip(run, tmp_path / "map.png")
    assert _non_blank(tmp_path / "map.png")
    from impact_fenicsx.analysis.report.friction import stick_panels

    panels = stick_panels(run)
    assert len(data) == len(panels) >= 4
    copies = np.where(np.isclose(patch["y"], 0.0, atol=1e-12 * run.radius), 1, 2)  # half model: mirror in y
    for panel, (_, _, i) in zip(data, panels, strict=True):
        forces = patch["peak_forces"] if i is None else patch["forces"][i]
        stick = patch["peak_stick"] if i is None else patch["stick"][i]
        slip = (forces > 0) & ~stick
        assert panel["lines"]["stick"][0].size == copies[stick].sum()
        assert panel["lines"]["slip"][0].size == copies[slip].sum()
        share = patch["weights"][stick].sum() / patch["weights"][forces > 0].sum()
        assert f"stick {share:.2f} of the area" in panel["title"]
    md = (folder / "report.md").read_text()
    assert f"]({report.FIGURES['stick_slip'][0]})" in md and "holds no per-node stick flags" not in md
    assert _non_blank(folder / report.FIGURES["stick_slip"][0])


@pytest.mark.subprocess
def test_the_axisymmetric_friction_report_draws_the_stick_radius(tmp_path):
    """A normal impact with friction (mu = 0.2, 40 um) runs axisymmetric: its report draws the stick radius c
    against the contact radius a over time (fig_stick_radius.png, from history.csv) and, in the friction table,
    c/a's median over the loading beside mu / beta; there is no contact patch to map. The lines are history.csv's
    columns; the median is the loading window's (measured 0.714, docs/friction.md)."""
    out = tmp_path / "axi"
    proc = run_python(["run.py", "scenes/coarse.toml", "--out", str(out), "--set", "contact.friction=0.2", "--set",
                       "mesh.size_contact=40e-6", "--set", "mesh.size_far=1.5e-3", "--set", "output.report=true",
                       "--force", "-q"], timeout=300)
    assert proc.returncode == 0, proc.stderr
    md = (out / "report.md").read_text()
    name = report.FIGURES["stick_radius"][0]
    assert _non_blank(out / name) and f"]({name})" in md
    assert not (out / report.FIGURES["stick_slip"][0]).exists() and not (out / "contact_patch.npz").exists()
    h = {k: np.asarray(v) for k, v in _history(out / "history.csv").items()}
    run = report.RunData(out)
    data = report.fig_stick_radius(run, tmp_path / name)
    radii = _panel(data, "radius (mm)")["lines"]
    np.testing.assert_allclose(radii["stick radius c"][1], h["stick_radius"] * 1e3, rtol=1e-12)
    np.testing.assert_allclose(radii["contact radius a"][1], h["contact_radius"] * 1e3, rtol=1e-12)
    touching = h["contact_radius"] > 0.0
    ratio = _panel(data, "c / a")["lines"]["c / a"][1]
    np.testing.assert_allclose(ratio, h["stick_radius"][touching] / h["contact_radius"][touching], rtol=1e-12)
    median, rows = report.loading_stick_ratio(run)
    assert 0.6 < median < 0.8 and rows.sum() > 40
    assert f"| stick radius c/a over the loading (median) | {median:.3f} |" in md
