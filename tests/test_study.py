"""The error-against-run-time study (impact_fenicsx/studies/accuracy.py, run by benchmarks/study.py): Richardson
extrapolation, and a cheap dt ladder."""

from __future__ import annotations

import csv
import math
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from impact_fenicsx.analysis.convergence import fitted_order, pairwise_orders, richardson
from impact_fenicsx.studies.accuracy import (
    BLOCK_FLOOR,
    PLASTIC_SCENE,
    PLASTIC_STUDIES,
    Case,
    Plan,
    _run_key,
    build_cases,
    plastic_time_step,
    plot,
    run_cases,
    run_study,
)
from impact_fenicsx.config.scene import load_scene

# ------------------------------------------------------------------------------------ Richardson (exact data)


@pytest.mark.parametrize("p", [1.0, 2.0, 1.5])
def test_richardson_recovers_order_and_limit(p):
    levels = [0.01, 0.02, 0.04, 0.08]
    values = [3.0 + 0.7 * h**p for h in levels]
    r = richardson(levels, values, order=2.0)
    # exact data: order and limit to rounding (1e-9 is log/division round-off on these magnitudes)
    assert r["observed_order"] == pytest.approx(p, abs=1e-9)
    assert r["reference"] == pytest.approx(3.0, abs=1e-12)
    errors = [v / 3.0 - 1 for v in values]
    assert all(o == pytest.approx(p, abs=1e-9) for o in pairwise_orders(levels, errors))
    assert fitted_order(levels, errors) == pytest.approx(p, abs=1e-9)


def test_richardson_falls_back_to_the_theoretical_order():
    # differences change sign: not in the asymptotic range, so the theoretical order is used and flagged
    r = richardson([1.0, 2.0, 4.0], [1.0, 1.1, 1.05], order=2.0)
    assert r["observed_order"] is None and r["order_used"] == 2.0 and "change sign" in r["note"]
    assert r["reference"] == pytest.approx(1.0 - 0.1 / 3.0)
    # equal finest values (a quantity read off the node spacing) are their own limit
    assert richardson([1.0, 2.0, 4.0], [5.0, 5.0, 6.0], 1.0)["reference"] == 5.0


# ------------------------------------------------------------------------------------ a cheap dt ladder

CFL = (0.5, 1.0, 2.0, 4.0)  # dt / (h / c_L) on the 160 um mesh: 3516 ... 441 steps, about 3 s in all


@pytest.fixture(scope="module")
def ladder(tmp_path_factory):
    comm = MPI.COMM_WORLD
    out = comm.bcast(str(tmp_path_factory.mktemp("study")) if comm.rank == 0 else None, root=0)
    cases = [
        Case("time", scheme, "lu", "tron", 160e-6, c)
        for scheme in ("redistributed", "redistributed_newmark")
        for c in CFL
    ]
    rows = run_cases(cases, Path(out), comm, warm_up=False)
    assert all(r["status"] == "ok" for r in rows), [r["status"] for r in rows]
    return {
        scheme: sorted((r for r in rows if r["scheme"] == scheme), key=lambda r: r["dt"])
        for scheme in ("redistributed", "redistributed_newmark")
    }


def test_halving_dt_halves_the_contact_time_error(ladder):
    """The redistributed scheme is first order in the contact time.

    The contact impulse h lambda^{k+1} acts at the end of the step (backward Euler in the contact force),
    and the release is located to within one step (the extrapolation of the last force interval is capped
    at one step): the error is O(dt), so halving dt halves it. Band: the node-by-node release makes the
    per-ladder order scatter by about +-0.5 around 1 (docs/study.md, 160 um: 0.9 to 1.5 between levels);
    second order would be 2.
    """
    rows = ladder["redistributed"]
    dts = [r["dt"] for r in rows]
    t_c = [r["contact_time"] for r in rows]
    rich = richardson(dts[:3], t_c[:3], order=2.0)
    errors = [t / rich["reference"] - 1.0 for t in t_c]
    orders = pairwise_orders(dts, errors)
    print(
        f"\nredistributed, 160 um: contact time {[f'{t * 1e6:.4f}' for t in t_c]} us at cfl {CFL}; "
        f"Richardson order {rich['observed_order']}, pairwise orders of the error {orders}"
    )
    # first order, p = 1 (second order would be 2): measured 0.852 (Richardson of the three smallest steps,
    # equal to the pairwise orders 0.852, 0.852) and 0.920 between the two largest; 0.25, the measured
    # scatter 0.15 of the node-by-node release plus a tenth
    assert rich["observed_order"] is not None and rich["observed_order"] == pytest.approx(1.0, abs=0.25)
    # the coarsest step's error against the reference is 2^p times the next one's, p in the same band
    assert math.log2(errors[3] / errors[2]) == pytest.approx(1.0, abs=0.25)
    assert errors[3] > 0  # the capped extrapolation releases late, never early


def test_both_redistributed_schemes_converge_to_one_limit(ladder):
    """The two massless-node schemes share the spatial discretisation, so their dt -> 0 limits agree.

    Tolerance: the spread of the two limits is the extrapolation's uncertainty, measured 5e-5 of the contact
    time and 3e-5 of the peak force on this mesh with a finer ladder (docs/study.md); 5e-4 is a tenth of the
    0.5 % target.
    """
    refs = {}
    for scheme, rows in ladder.items():
        dts = [r["dt"] for r in rows][:3]
        refs[scheme] = {
            key: richardson(dts, [r[key] for r in rows][:3], order=2.0)["reference"]
            for key in ("contact_time", "max_contact_force")
        }
    for key in ("contact_time", "max_contact_force"):
        a, b = refs["redistributed"][key], refs["redistributed_newmark"][key]
        print(f"{key}: dt -> 0 limits {a:.8g} (redistributed), {b:.8g} (newmark)")
        assert math.isclose(a, b, rel_tol=5e-4)


# ------------------------------------------------------------------------------------ the block part


def test_block_part_is_selectable_and_has_its_own_runs():
    full = build_cases(Plan())
    block = [c for c in full if c.study == "block"]
    assert [c.size for c in block] == [160e-6, 80e-6, 40e-6, 20e-6]  # the ladder of issue 13, coarsest first
    assert all(c.scheme == "redistributed" and c.cfl == 1.0 for c in block)
    assert all(set(BLOCK_FLOOR) <= set(c.overrides()) for c in block)
    assert not any(set(BLOCK_FLOOR) & set(c.overrides()) for c in full if c.study != "block")
    assert not any(c.study == "block" for c in build_cases(replace(Plan(), parts=("time", "space"))))
    # the block run and the rigid-floor space run of the same scheme, mesh and step are different scenes
    space = Case("space", "redistributed", "lu", "tron", 40e-6, 1.0)
    assert _run_key(replace(space, study="block")) != _run_key(space)


def _hertz_combined_modulus(radius, density, lame_lambda, lame_mu, speed, rigid=False):
    """Hertz impact of a sphere on a clamped block of the same material (Johnson sec. 11.4, by hand).

    1/E* = 2 (1 - nu^2)/E for two equal materials (1/E* = (1 - nu^2)/E on a rigid floor, `rigid`); the
    clamped block does not move, so m* = m and R* = R.
    delta_max = (15 m v^2 / (16 E* R^(1/2)))^(2/5), t_c = 2.9432 delta_max / v (Johnson's 2.94, i.e.
    2.868 (m^2 / (R E*^2 v))^(1/5)), F_max = 4/3 E* R^(1/2) delta_max^(3/2), a_max = (R delta_max)^(1/2).
    """
    e = lame_mu * (3 * lame_lambda + 2 * lame_mu) / (lame_lambda + lame_mu)
    nu = lame_lambda / (2 * (lame_lambda + lame_mu))
    e_star = 1.0 / ((1 if rigid else 2) * (1 - nu**2) / e)
    m = 4.0 / 3.0 * math.pi * radius**3 * density
    delta = (15 * m * speed**2 / (16 * e_star * math.sqrt(radius))) ** 0.4
    return {
        "contact_time": 2.9432 * delta / speed,
        "max_contact_force": 4.0 / 3.0 * e_star * math.sqrt(radius) * delta**1.5,
        "max_contact_radius": math.sqrt(radius * delta),
    }


@pytest.fixture(scope="module")
def block(tmp_path_factory):
    """The block part of the quick plan: 160 and 80 um at cfl 1 (about 3 s)."""
    comm = MPI.COMM_WORLD
    out = comm.bcast(str(tmp_path_factory.mktemp("block")) if comm.rank == 0 else None, root=0)
    plan = Plan(**{**asdict(Plan.quick()), "parts": ("block",)})
    rows, analysis = run_study(plan, Path(out), comm, warm_up=False)
    assert [r["status"] for r in rows] == ["ok", "ok"], [r["status"] for r in rows]
    return {round(r["size"] * 1e6): r for r in rows}, analysis, Path(out)


def test_block_hertz_is_the_combined_modulus(block):
    """Hertz of the thesis ball on the same steel: 60.16 us (docs/floor.md), 4.022 kN, 0.6394 mm.

    Tolerance 1e-4: Johnson's constant 2.9432 has five digits (the exact 0.8 sqrt(pi) Gamma(2/5)/Gamma(9/10) =
    2.94328, 3e-5 away). The rigid-floor modulus would give 45.59 us, 24 % off.
    """
    rows, _, _ = block
    hz = _hertz_combined_modulus(0.01, 7850.0, 121e9, 80.8e9, 2.0)
    assert hz["contact_time"] == pytest.approx(60.16e-6, abs=0.005e-6)
    for r in rows.values():
        for key, value in hz.items():
            assert r["hertz"][key] == pytest.approx(value, rel=1e-4), key


def test_block_error_against_hertz_under_refinement(block):
    """The block's Hertz errors at 160 and 80 um, and the ladder's h -> 0 limit.

    Bands: the dynamic contact is shorter and harder than quasi-static Hertz by 1-2.5 % because of the waves
    (rigid floor: -2.0 % / +2.6 % at 40 um, docs/study.md; block: -1.3 % / +1.8 % at 20 um, docs/floor.md),
    so contact time in (-3 %, 0) and peak force in (0, +4 %); measured -1.79 / +2.20 % at 160 um. Both move
    towards Hertz from 160 to 80 um. The contact radius is read off the outermost loaded node plus half a
    spacing, a first-order over-estimate: halving h about halves it (ratio 0.5; [0.25, 0.75] leaves room for
    the jumps of a node; measured +12.3 % -> +5.4 %).
    """
    rows, analysis, _ = block
    coarse, fine = rows[160], rows[80]
    for r in (coarse, fine):
        assert -0.03 < r["hertz_errors"]["contact_time"] < 0.0
        assert 0.0 < r["hertz_errors"]["max_contact_force"] < 0.04
    for key in ("contact_time", "max_contact_force"):
        assert abs(fine["hertz_errors"][key]) < abs(coarse["hertz_errors"][key]), key
    ratio = fine["hertz_errors"]["max_contact_radius"] / coarse["hertz_errors"]["max_contact_radius"]
    assert coarse["hertz_errors"]["max_contact_radius"] > 0 and 0.25 <= ratio <= 0.75
    # two levels: the theoretical order 1, limit 2 q(80) - q(160), and each run's error against it
    (entry,) = [e for e in analysis["ladders"] if e["study"] == "block"]
    for key in ("contact_time", "max_contact_force", "max_contact_radius", "restitution"):
        ref = 2 * fine[key] - coarse[key]
        assert entry["quantities"][key]["reference"] == pytest.approx(ref, rel=1e-12), key
        assert fine["errors"][key] == pytest.approx(fine[key] / ref - 1, abs=1e-12), key
    assert fine["total_errors"]["contact_time"] is None  # the rigid-floor limit is not the block's


def test_block_energy_counts_the_floor(block):
    """The block keeps 2.6e-4 to 3.4e-4 of E_0 at the end; with it counted the energy drift is only the
    impulse scheme's contact loss (at most about 1e-6 at cfl 1: -1e-7 on the rigid floor at 40 um), never a
    gain. 1e-4 lies between the two: leaving the floor's energy out would fail it."""
    rows, _, _ = block
    for r in rows.values():
        assert 0 < r["floor_ndofs"] < r["ndofs"]
        assert 1e-4 < r["floor_energy_fraction"] < 1e-3
        assert -1e-4 < r["energy_drift"] <= 0.0


def test_block_outputs(block, tmp_path):
    rows, analysis, out = block
    assert (out / "block.png").exists()
    # what block.png shows, drawn again from the same rows: per quantity, log-log |error| against wall time of
    # the 160 and 80 um runs, against Hertz (recomputed here from each run's value and its Hertz value) and
    # against the ladder's two-level limit 2 q(80) - q(160); to rounding
    shown = {}
    plot(list(rows.values()), analysis, tmp_path, shown)
    panels = shown["block.png"]
    assert [p["title"] for p in panels] == ["contact time", "peak force", "contact radius",
                                            "restitution (against Hertz: 1 - e)"]
    assert all((p["xscale"], p["yscale"], p["ylabel"]) == ("log", "log", "|relative error|") for p in panels)
    runs = sorted(rows.values(), key=lambda r: r["wall_time"])
    for panel, key in zip(panels[:3], ("contact_time", "max_contact_force", "max_contact_radius"), strict=True):
        (hertz_line,) = [v for k, v in panel["lines"].items() if "against Hertz" in k]
        (limit_line,) = [v for k, v in panel["lines"].items() if "against h -> 0" in k]
        ref = 2 * rows[80][key] - rows[160][key]
        np.testing.assert_array_equal(hertz_line[0], [r["wall_time"] for r in runs])
        np.testing.assert_allclose(hertz_line[1], [abs(r[key] / r["hertz"][key] - 1) for r in runs], rtol=1e-12)
        np.testing.assert_allclose(limit_line[1], [abs(r[key] / ref - 1) for r in runs], rtol=1e-9)
    md = (out / "study.md").read_text()
    assert "## The thesis ball on a 3 cm steel block: Hertz error under refinement" in md
    with open(out / "study.csv", newline="") as fh:
        csv_rows = [r for r in csv.DictReader(fh) if r["study"] == "block"]
    assert [float(r["size"]) for r in csv_rows] == [160e-6, 80e-6]
    assert all(int(r["floor_ndofs"]) > 0 for r in csv_rows)


# ------------------------------------------------------------------------------------ the plastic part

# Thornton 1997 for the thesis ball at 2 m/s with p_y = 1.6 Y (analysis/thornton.py, docs/plasticity.md)
THORNTON_E, THORNTON_DENT = 0.6518, 18.50e-6


def test_plastic_part_ladders_and_steps():
    """The j2 ball's ladders: P1 160 ... 20 um at the default step, 107 ... 856 steps per t_H on 40 um.

    dt = t_H / n with t_H Hertz's contact time on the rigid floor (45.59 us), by hand; tolerance 1e-4: Johnson's
    constant 2.9432 has five digits. The mesh ladder's step is the scene's own default (t_H / 214), bit for bit.
    """
    full = build_cases(Plan())
    mesh = [c for c in full if c.study == "plastic_mesh"]
    step = [c for c in full if c.study == "plastic_step"]
    assert [c.size for c in mesh] == [160e-6, 80e-6, 40e-6, 20e-6] and all(c.steps == 214 for c in mesh)
    assert [c.steps for c in step] == [107, 214, 428, 856] and all(c.size == 40e-6 for c in step)
    assert not any(c.study in PLASTIC_STUDIES for c in build_cases(replace(Plan(), parts=("time", "block"))))
    quick = [(c.study, c.size) for c in build_cases(Plan.quick()) if c.study in PLASTIC_STUDIES]
    assert quick == [("plastic_mesh", 160e-6), ("plastic_mesh", 80e-6)]
    # the run both ladders share is one run folder, and not an elastic ball's
    shared = [c for c in mesh + step if c.size == 40e-6 and c.steps == 214]
    assert len(shared) == 2 and _run_key(shared[0]) == _run_key(shared[1])
    assert _run_key(shared[0]) != _run_key(Case("space", "redistributed", "lu", "tron", 40e-6, 1.0))
    t_h = _hertz_combined_modulus(0.01, 7850.0, 121e9, 80.8e9, 2.0, rigid=True)["contact_time"]
    assert t_h == pytest.approx(45.59e-6, abs=0.005e-6)
    for c in mesh + step:
        (dt,) = [float(o.split("=", 1)[1]) for o in c.overrides() if o.startswith("time.dt=")]
        assert dt == pytest.approx(t_h / c.steps, rel=1e-4)
        assert load_scene(PLASTIC_SCENE, c.overrides()).ball.model == "j2"
    assert plastic_time_step(214) == load_scene(PLASTIC_SCENE).time_step


@pytest.fixture(scope="module")
def plastic(tmp_path_factory):
    """The plastic part of the quick plan: the j2 ball at 160 and 80 um, the default step (about 8 s)."""
    comm = MPI.COMM_WORLD
    out = comm.bcast(str(tmp_path_factory.mktemp("plastic")) if comm.rank == 0 else None, root=0)
    plan = Plan(**{**asdict(Plan.quick()), "parts": ("plastic",)})
    rows, analysis = run_study(plan, Path(out), comm, warm_up=False)
    assert [r["status"] for r in rows] == ["ok", "ok"], [r["status"] for r in rows]
    return {round(r["size"] * 1e6): r for r in rows}, analysis, Path(out)


def test_plastic_restitution_dent_and_work_under_refinement(plastic):
    """Restitution, dent and plastic work of the j2 ball at 160 and 80 um.

    * Thornton's model (2 m/s, p_y = 1.6 Y): e = 0.6518, dent 18.50 um (docs/plasticity.md, 4 digits), plastic
      work (1 - e^2) m v^2 / 2 with m by hand (rel 1e-3: the rounding of e).
    * The finite element ball lies between the elastic bounce (1) and Thornton (measured 0.837, 0.827), and
      converges from above: refining lowers e (docs/plasticity.md, P1: 0.83686, 0.82687, ..., limit 0.82295).
    * The dent is positive, grows under refinement (9.59, 10.04 um, from below) and lies within 10 % of the
      mesh limit 10.20 um (160 um is 6 % below it).
    * The energy: the impact energy not returned, (1 - e^2) E_0, is the plastic work plus the vibration left in
      the ball plus the scheme's contact loss, so W_p <= (1 - e^2) E_0; the vibration is about 3 % of E_0
      against 29 % plastic work (docs/plasticity.md), so W_p > 0.8 (1 - e^2) E_0. With the plastic work counted
      the energy drift is the contact loss only (-1e-4 of E_0 at 160 um), never a gain beyond the ledger's
      round-off (1e-9); without it the drift would be -0.27.
    """
    rows, analysis, _ = plastic
    th = analysis["thornton"]
    mass = 4.0 / 3.0 * math.pi * 0.01**3 * 7850.0
    assert th["restitution"] == pytest.approx(THORNTON_E, abs=1e-4)
    assert th["permanent_dent"] == pytest.approx(THORNTON_DENT, abs=0.01e-6)
    assert th["plastic_dissipation"] == pytest.approx((1 - THORNTON_E**2) * 0.5 * mass * 2.0**2, rel=1e-3)
    coarse, fine = rows[160], rows[80]
    for r in (coarse, fine):
        print(f"\nj2 ball, {r['size'] * 1e6:g} um: e {r['restitution']:.5f}, dent {r['permanent_dent'] * 1e6:.3f} um, "
              f"W_p {r['plastic_dissipation'] * 1e3:.3f} mJ, {r['newton_per_step']:.2f} Newton it/step, "
              f"drift {r['energy_drift']:+.2e}, {r['wall_time']:.1f} s")
        assert THORNTON_E < r["restitution"] < 1.0
        assert 0.9 * 10.20e-6 < r["permanent_dent"] < 1.1 * 10.20e-6
        lost = (1.0 - r["restitution"] ** 2) * r["energy_initial"]
        assert 0.8 * lost < r["plastic_dissipation"] < lost
        assert -1e-3 < r["energy_drift"] < 1e-9
        assert r["newton_per_step"] >= 1.0 and r["max_plastic_strain"] > 0.0
        assert r["thornton_errors"]["restitution"] == pytest.approx(r["restitution"] / th["restitution"] - 1)
        assert r["total_errors"]["restitution"] is None  # the elastic ball's limit is not this ball's
    assert fine["restitution"] < coarse["restitution"]
    assert fine["permanent_dent"] > coarse["permanent_dent"]
    assert fine["plastic_dissipation"] > coarse["plastic_dissipation"]


def test_plastic_two_level_limit(plastic):
    """Two meshes: the limit is Richardson with the theoretical order 1, 2 q(80) - q(160), flagged as such."""
    rows, analysis, _ = plastic
    coarse, fine = rows[160], rows[80]
    (entry,) = [e for e in analysis["ladders"] if e["study"] == "plastic_mesh"]
    assert entry["fixed"] == 214
    for key in ("restitution", "permanent_dent", "plastic_dissipation", "max_plastic_strain"):
        q = entry["quantities"][key]
        ref = 2 * fine[key] - coarse[key]
        assert q["reference"] == pytest.approx(ref, rel=1e-12), key
        assert q["order_used"] == 1.0 and "two levels" in q["note"], key
        assert coarse["errors"][key] == pytest.approx(coarse[key] / ref - 1, abs=1e-12), key


def test_plastic_outputs(plastic, tmp_path):
    rows, analysis, out = plastic
    assert (out / "plastic.png").exists()
    # what plastic.png shows, drawn again from the same rows: restitution, dent and plastic work, log-log
    # |error| against wall time of the mesh ladder against its two-level limit and against Thornton 1997
    # (recomputed here from each run's value and Thornton's); to rounding
    shown = {}
    plot(list(rows.values()), analysis, tmp_path, shown)
    panels = shown["plastic.png"]
    assert len(panels) == 3 and all((p["xscale"], p["yscale"]) == ("log", "log") for p in panels)
    runs = sorted(rows.values(), key=lambda r: r["wall_time"])
    for panel, key in zip(panels, ("restitution", "permanent_dent", "plastic_dissipation"), strict=True):
        (limit_line,) = [v for k, v in panel["lines"].items() if "h -> 0 limit" in k]
        (thornton_line,) = [v for k, v in panel["lines"].items() if "Thornton" in k]
        ref = 2 * rows[80][key] - rows[160][key]
        np.testing.assert_array_equal(limit_line[0], [r["wall_time"] for r in runs])
        np.testing.assert_allclose(limit_line[1], [abs(r[key] / ref - 1) for r in runs], rtol=1e-9)
        th = analysis["thornton"][key]
        np.testing.assert_allclose(thornton_line[1], [abs(r[key] / th - 1) for r in runs], rtol=1e-12)
    md = (out / "study.md").read_text()
    assert "## The elastoplastic ball (scenes/plastic.toml): restitution, dent and plastic work under refinement" in md
    assert "| Thornton 1997 (model, not a limit) |" in md
    assert "| plastic_mesh |" not in md  # the j2 runs are not in the elastic runs' table
    with open(out / "study.csv", newline="") as fh:
        csv_rows = [r for r in csv.DictReader(fh) if r["study"] == "plastic_mesh"]
    assert [float(r["size"]) for r in csv_rows] == [160e-6, 80e-6]
    assert all(float(r["permanent_dent"]) > 0 and float(r["thornton_err_restitution"]) > 0 for r in csv_rows)
