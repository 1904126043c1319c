"""Coulomb friction in the normal impact on the axisymmetric model (issue 18): the radial micro-slip of an elastic
ball on the rigid floor, solved by the same active-set step as the 3D model (solve/active_set.py, one tangential
direction). docs/friction.md has the tables.

Spence (1975, "The Hertz contact problem with finite friction"; Johnson, Contact Mechanics sec. 5.5): while the
load grows, a central stick disk of radius c and an annulus of slip c < r < a, c/a constant during loading and
set by mu / beta, beta = (1 - 2 nu) / (2 (1 - nu)) the Dundurs constant of an elastic body on a rigid one (0.286 for
nu = 0.3). A ball of nu -> 0.5 (beta -> 0) sticks everywhere; mu -> 0 is frictionless; mu large sticks everywhere.
c/a is read over the middle half of the loading (t from 0.25 to 0.75 of the peak force's time) as the median of
history.csv's stick_radius / contact_radius."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from conftest import run_python
from mpi4py import MPI

from impact_fenicsx.config.scene import load_scene
from impact_fenicsx.run.simulation import ImpactSimulation

STEEL = ["ball.youngs_modulus=210e9", "ball.poisson_ratio=0.3", "mesh.size_far=1.5e-3"]
FINE = ["mesh.size_contact=30e-6"]  # 18 nodes across the peak contact radius 0.55 mm: about 2.5 s a run
COARSE = ["mesh.size_contact=40e-6"]  # about 1.7 s


def _run(overrides, kinematics=None, base=STEEL):
    sets = base + overrides + ([f'geometry.kinematics="{kinematics}"'] if kinematics else [])
    scene = load_scene("scenes/coarse.toml", sets)
    sim = ImpactSimulation(scene, MPI.COMM_WORLD)
    friction_total = 0.0  # N, the peak of sum_i |t_i| over the steps (the whole ball's)
    try:
        for rep in sim.steps():
            if rep.tangential_forces is not None:
                friction_total = max(friction_total,
                                     sim.copies * float(np.linalg.norm(rep.tangential_forces, axis=1).sum()))
        hist = dict(zip(sim.history_columns, np.array(sim.history).T, strict=True))
        return scene, sim.summary(), hist, friction_total
    finally:
        sim.destroy()


def _loading(s, hist):
    """The rows of the middle half of the loading."""
    t, tp = hist["time"], s["max_contact_force_time"]
    return (t > 0.25 * tp) & (t < 0.75 * tp)


def _stick_ratio(s, hist) -> float:
    """c/a over the middle of the loading (median)."""
    win = _loading(s, hist)
    return float(np.median(hist["stick_radius"][win] / hist["contact_radius"][win]))


def test_a_normal_impact_with_friction_stays_axisymmetric_and_reports_the_tangential_keys():
    scene, s, hist, _ = _run(COARSE + ["contact.friction=0.2"])
    assert s["kinematics"] == "axisymmetric" and s["step_solver"] == "active_set"
    assert "stays axisymmetric" in s["kinematics_reason"]
    # the 3D run's tangential keys, zero by symmetry (rings of radial force cancel), not missing
    assert s["tangential_impulse"] == 0.0 and s["rebound_angle"] == 0.0 and s["rebound_angle_contact"] == 0.0
    assert s["psi1"] == 0.0 and s["psi2"] == 0.0 and s["restitution_tangential"] is None
    assert s["angular_velocity_final"] == [0.0, 0.0, 0.0]
    assert np.all(hist["tangential_force"] == 0.0)
    # the inertia of the model's own mass matrix: 0.4 m R^2 for a solid sphere, 0.4024 on this mesh
    assert s["inertia_ratio"] == pytest.approx(0.4, abs=5e-3)
    assert s["friction_dissipation"] > 0.0 and s["friction_uzawa_steps"] >= 0
    assert set(hist) >= {"stick_fraction", "stick_radius", "friction_work"}


@pytest.mark.parallel
def test_the_ledger_closes_and_friction_takes_energy():
    """Measured (40 um, mu 0.2): the ledger residual within 5.4e-11 of the initial energy, the friction work rising
    from 0 to 1.66e-4 J (0.25 % of the 0.0655 J of the impact). Bound 1e-9 (the CG's rtol 1e-8 on each solve)."""
    scene, s, hist, _ = _run(COARSE + ["contact.friction=0.2"])
    assert float(np.abs(hist["ledger_residual"]).max()) < 1e-9
    assert np.all(hist["friction_work"] >= 0.0)
    assert np.all(np.diff(hist["friction_work"]) >= -1e-15 * s["energy_initial"])  # friction never gives energy
    assert s["friction_dissipation"] == pytest.approx(hist["friction_work"][-1], rel=1e-12)
    assert s["energy_max_rel_increase"] < 1e-9


def test_mu_large_sticks_everywhere_and_mu_tiny_is_frictionless():
    """mu = 10: every loaded node sticks through the loading (c/a = 1 on every row of its middle half, measured).
    mu -> 0: everything slips, the friction work mu sum lambda |slip| falls linearly with mu and the run tends to
    the frictionless one (the linear step). Measured (40 um): 1 - e / e_0 = 6.6e-8, 6.6e-6, 6.5e-5 at mu = 1e-6,
    1e-4, 1e-3 (0.066 mu), the friction work 8.66e-7 and 8.57e-6 J (ratio 9.89 for a factor 10 in mu), the peak
    force within 4e-6 relative at mu = 1e-4. Bounds: e within 1e-5 at mu = 1e-4, the work's ratio 10 within 3 %,
    the force within 1e-5."""
    _, s10, h10, _ = _run(COARSE + ["contact.friction=10"])
    win = _loading(s10, h10)
    assert np.all(h10["stick_radius"][win] == h10["contact_radius"][win])
    assert np.all(h10["stick_fraction"][win] == 1.0)
    _, s4, _, _ = _run(COARSE + ["contact.friction=1e-4"])
    _, s3, _, _ = _run(COARSE + ["contact.friction=1e-3"])
    _, s0, _, _ = _run(COARSE)
    assert s0["step_solver"] == "linear"  # the frictionless run keeps the precomputed linear step
    assert s4["restitution"] == pytest.approx(s0["restitution"], abs=1e-5)
    assert s4["max_contact_force"] == pytest.approx(s0["max_contact_force"], rel=1e-5)
    assert s3["friction_dissipation"] / s4["friction_dissipation"] == pytest.approx(10.0, rel=0.03)


# c/a over the middle of the loading, nu = 0.3 (beta = 0.2857): the mean of 40, 30 and 20 um (docs/friction.md)
STICK_RATIO = {0.1: 0.26, 0.2: 0.72, 0.3: 0.89}
# Spence's problem (the elastic half-space under a rigid paraboloid, quasi-static, shear and pressure coupled),
# solved independently by rings: benchmarks/spence_bem.py, 200 rings, 80 load steps (Goodman's uncoupled
# approximation: 0.222, 0.724, 0.906)
SPENCE_BEM = {0.1: 0.200, 0.2: 0.690, 0.3: 0.886}


@pytest.mark.parametrize("mu", [pytest.param(0.1, marks=pytest.mark.parallel), 0.2, 0.3])
def test_the_stick_zone_is_a_constant_share_of_the_contact_while_loading(mu):
    """Spence's self-similarity: c/a holds during the loading. Measured (median over the middle half of the
    loading, mu / beta = 0.35, 0.70, 1.05): at mu = 0.1 0.263, 0.257, 0.255 on 40, 30, 20 um; at mu = 0.2 0.714,
    0.714, 0.733; at mu = 0.3 0.905, 0.871, 0.897; on 30 um 94 to 100 % of the rows within 0.1 of the median.
    Bounds: the median within 0.05 of the table (a node spacing over a is 0.055 on 30 um), 80 % of the rows within
    0.1 of it (the edge jumps by a node as a grows). Against Spence's half-space (SPENCE_BEM): +0.057, +0.024,
    -0.015 on 30 um, not a mesh error (20 um gives the same) but the sphere's a / R = 0.055, which the half-space
    drops: at mu = 0.1 c/a is 0.238, 0.255, 0.318 at a / R = 0.032, 0.055, 0.096 (ball.speed 0.5, 2, 8 m/s on 20
    um), towards 0.20 as a / R -> 0; bound 0.08."""
    scene, s, hist, _ = _run(FINE + [f"contact.friction={mu}"])
    win = _loading(s, hist)
    ratio = hist["stick_radius"][win] / hist["contact_radius"][win]
    assert float(np.median(ratio)) == pytest.approx(STICK_RATIO[mu], abs=0.05)
    assert np.mean(np.abs(ratio - STICK_RATIO[mu]) < 0.1) >= 0.8
    assert float(np.median(ratio)) == pytest.approx(SPENCE_BEM[mu], abs=0.08)
    # the stick fraction is the stick disk's share of the area: (c/a)^2, to the half-spacing of the two radii
    assert float(np.median(np.sqrt(hist["stick_fraction"][win]))) == pytest.approx(float(np.median(ratio)), abs=0.03)


def test_a_nearly_incompressible_ball_sticks_everywhere():
    """beta -> 0 (nu -> 0.5): the normal pressure moves the surface no more radially than the floor, and nothing
    slips. nu = 0.49 (beta = 0.0196; nu = 0.5 itself is outside ball.poisson_ratio's range, and P1 triangles lock
    towards it: at 0.499 the peak force is 16 % above Hertz's, at 0.49 8 %): mu = 0.3 (mu / beta = 15) measured c/a
    1.0 on the loading's median and the friction work 3.5e-7 of the impact's energy, against 1.0e-3 at nu = 0.3.
    Bounds: median c/a >= 0.95 and the friction work below 1e-5 of the energy."""
    scene, s, hist, _ = _run(COARSE + ["contact.friction=0.3", "ball.poisson_ratio=0.49"])
    assert _stick_ratio(s, hist) >= 0.95
    assert s["friction_dissipation"] < 1e-5 * s["energy_initial"]


def test_the_3d_quarter_agrees_with_the_axisymmetric_model():
    """The same normal impact (mu = 0.3) on the 3D quarter ball (100 um, about 15 s) and the axisymmetric model
    (30 um). Measured: restitution 0.99966 against 0.99944 (frictionless on the same meshes 0.999896 and 0.999906:
    the models agree to 1e-5 without friction; friction takes 2.3e-4 in 3D and 4.7e-4 in the axisymmetric model,
    whose slip annulus, 0.1 a = 55 um wide, is narrower than a 3D element: the coarse 3D ball slips less);
    the stick share sqrt(stick_fraction) over the loading 0.867 against 0.879; the peak of sum |t_i| 1106 N against
    1026 N (8 %: the sticking nodes' forces, reactions of the constraint, follow the mesh). Bounds: restitution
    within 4e-4, the stick share within 0.05, the friction force within 15 %. The material is the coarse scene's
    (lambda 121 GPa, mu 80.8 GPa: nu 0.2998): with E = 210 GPa, nu = 0.3 the 3D step's friction does not settle
    at step 80 on this mesh (500 iterations, 35 nodes slipping; the same before the axisymmetric generalisation)."""
    base = ["mesh.size_far=1.5e-3"]
    _, s3, h3, f3 = _run(["mesh.size_contact=100e-6", "contact.friction=0.3"], kinematics="3d", base=base)
    _, s2, h2, f2 = _run(FINE + ["contact.friction=0.3"], base=base)
    assert s3["kinematics"] == "3d" and s3["symmetry"] == "quarter" and s2["kinematics"] == "axisymmetric"
    assert s3["restitution"] == pytest.approx(s2["restitution"], abs=4e-4)
    share3 = float(np.median(np.sqrt(h3["stick_fraction"][_loading(s3, h3)])))
    share2 = float(np.median(np.sqrt(h2["stick_fraction"][_loading(s2, h2)])))
    assert share3 == pytest.approx(share2, abs=0.05)
    assert f3 == pytest.approx(f2, rel=0.15)


@pytest.mark.mpi
@pytest.mark.subprocess
def test_axisymmetric_friction_two_ranks_equal_one(tmp_path):
    """The same partial-slip case (40 um, mu = 0.2) as `run.py` on 1 and 2 ranks (on 2 the LU of S is made whole on
    each rank, PCREDUNDANT; the CG runs distributed). Measured: restitution 4.1e-15, peak force 2.6e-13, friction
    dissipation 1.6e-12 relative; on the history the friction work 2.6e-12 and the contact force 1.7e-12 of their
    largest; the stick radius and the active-set iterations (1279) equal (with MUMPS instead: 9.5e-12 at most).
    Bounds: 1e-8 relative (the CG's rtol 1e-8 of each solve), the stick radius equal."""
    out = {}
    for ranks in (1, 2):
        folder = tmp_path / f"n{ranks}"
        sets = [a for o in STEEL + COARSE + ["contact.friction=0.2"] for a in ("--set", o)]
        proc = run_python(["run.py", "scenes/coarse.toml", *sets, "--out", str(folder), "--force", "--quiet"],
                          ranks=ranks, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        summary = json.loads((folder / "summary.json").read_text())
        with open(folder / "history.csv", newline="") as f:
            rows = list(csv.reader(f))
        hist = {k: np.array([float(r[i]) for r in rows[1:]]) for i, k in enumerate(rows[0])}
        out[ranks] = (summary, hist)
    (a, ha), (b, hb) = out[1], out[2]
    assert b["ranks"] == 2 and a["kinematics"] == b["kinematics"] == "axisymmetric" and b["nsteps"] == a["nsteps"]
    for key in ("restitution", "max_contact_force", "friction_dissipation", "contact_time", "max_indentation",
                "max_contact_radius"):
        assert b[key] == pytest.approx(a[key], rel=1e-8), key
    np.testing.assert_array_equal(hb["stick_radius"], ha["stick_radius"])
    assert 0.0 < ha["stick_radius"].max() and (ha["stick_radius"] < ha["contact_radius"]).any()  # partial slip
    for key in ("friction_work", "contact_force"):
        assert np.abs(hb[key] - ha[key]).max() <= 1e-8 * np.abs(ha[key]).max(), key


def test_a_resumed_axisymmetric_frictional_run_equals_the_uninterrupted_one(tmp_path):
    """A checkpoint in mid-contact (step 150 of the 221 of the 40 um, mu = 0.2 run, unloading) and run.py
    --resume from it: the friction state the active set starts from (the stick flags, the radial friction forces,
    n x 1, in LoopState) comes back. The rows before the checkpoint come back bitwise; after it each CG stops at
    another point within its rtol 1e-8 (its first guess, the increment extrapolated from the last two steps, is
    not saved) and the friction fixed point at another iterate within FRICTION_TOL = 1e-8. Measured: restitution
    7.3e-12, contact time 1.5e-10, friction dissipation 9.0e-9 relative; on the history the contact force 4.4e-9,
    the energies 2.0e-10, the friction work 6.9e-8 of their largest (the work sums force x slip over the steps),
    the stick radius and stick fraction equal. Bounds: 1e-7 relative, the friction work 5e-7."""
    import csv
    import shutil

    from impact_fenicsx.run.runner import run_scene

    scene = load_scene("scenes/coarse.toml", STEEL + COARSE + ["contact.friction=0.2", "output.checkpoint_every=150",
                                                             "output.xdmf=false"])
    full, copy = tmp_path / "full", tmp_path / "resumed"
    a = run_scene(scene, full, MPI.COMM_SELF, force=True, quiet=True)
    shutil.copytree(full, copy)
    for name in ("summary.json", "history.csv"):
        (copy / name).unlink()
    k = json.loads((copy / "checkpoint" / "meta.json").read_text())["state"]["k"]
    assert k == 150
    b = run_scene(load_scene(copy / "scene.toml"), copy, MPI.COMM_SELF, quiet=True, resume=True)
    assert b["resumed"] is True and b["nsteps"] == a["nsteps"]
    for key in ("restitution", "max_contact_force", "friction_dissipation", "contact_time", "max_indentation"):
        assert b[key] == pytest.approx(a[key], rel=1e-7), key

    def table(path):
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        return rows[0], np.array([[float(v) for v in r] for r in rows[1:]])

    names, ha = table(full / "history.csv")
    names_b, hb = table(copy / "history.csv")
    assert names == names_b and ha.shape == hb.shape
    col = {n: i for i, n in enumerate(names)}
    before = np.rint(ha[:, 0] / a["dt"]).astype(int) <= k
    assert np.array_equal(ha[before], hb[before])
    np.testing.assert_array_equal(hb[:, col["stick_radius"]], ha[:, col["stick_radius"]])
    for name, bound in (("contact_force", 1e-7), ("friction_work", 5e-7), ("kinetic_energy", 1e-7),
                        ("elastic_energy", 1e-7), ("stick_fraction", 1e-7)):
        i = col[name]
        assert np.abs(hb[:, i] - ha[:, i]).max() <= bound * np.abs(ha[:, i]).max(), name
