"""Coulomb friction, oblique impact and spin (issue 18) on the 3D half ball against the rigid-body impulse
relations, which are exact in gross sliding, and the energy ledger (docs/friction.md has the numbers).

Gross sliding: every contact node slips the same way through the whole contact, so the tangential impulse is mu
times the normal one, m V_n (1 + e), with e the run's own normal restitution (Brach, Mechanical Impact Dynamics,
ch. 4; Maw, Barber and Fawcett 1976 at large psi1):

    v_x' = V_t - s mu (1 + e) V_n,   w_y' = w_y + s mu (1 + e) V_n / (k R),
    v_c' = v_c - s (1 + 1/k) mu (1 + e) V_n,   v_c = v_x - R w_y the contact point's velocity,

s = sign(v_c) and k = J / (m R^2) the model's own inertia ratio (summary.json inertia_ratio: 0.4054 for the lumped
mass of this coarse mesh, 0.4 for a solid sphere)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import run_python
from mpi4py import MPI

from impact_fenicsx.config.scene import load_scene
from impact_fenicsx.run.simulation import ImpactSimulation

# the coarse scene on a coarser mesh: about 10 s a run on one core
COARSE = ["mesh.size_contact=300e-6", "mesh.size_far=1.5e-3"]


def _run(overrides):
    scene = load_scene("scenes/coarse.toml", COARSE + overrides)
    sim = ImpactSimulation(scene, MPI.COMM_WORLD)
    try:
        for _ in sim.steps():
            pass
        return scene, sim.summary(), dict(zip(sim.history_columns, np.array(sim.history).T, strict=True))
    finally:
        sim.destroy()


def _rigid(scene, s):
    """The gross-sliding rebound of the rigid-body relations (module docstring) for the run's e and k."""
    R, mu = scene.ball.radius, scene.contact.friction
    V_n, V_t, w0 = scene.impact_speed, scene.tangential_speed, scene.ball.spin[1]
    e, k = s["restitution"], s["inertia_ratio"]
    v_c = V_t - R * w0
    sign = math.copysign(1.0, v_c)
    p = mu * (1.0 + e) * V_n
    return {"v_x": V_t - sign * p, "w_y": w0 + sign * p / (k * R), "v_c": v_c - sign * (1.0 + 1.0 / k) * p,
            "v_z": e * V_n, "sliding_through": sign * (v_c - sign * (1.0 + 1.0 / k) * p) > 0.0}


GROSS = {  # angle (deg), mu, spin about y (rad/s)
    "60deg": (60.0, 0.1, 0.0),
    "80deg-backspin": (80.0, 0.3, -50.0),
}


@pytest.mark.parametrize("case", [pytest.param("60deg", marks=pytest.mark.parallel), "80deg-backspin"])
def test_gross_sliding_against_the_rigid_body_relations(case):
    """Measured (1 rank): e_t +3.6e-5 and +1.1e-6, the spin gained +0.6 % (80 deg) and -0.52 % (60 deg) off the
    relations with k, the contact point's rebound angle +0.16 % and -0.02 %. The rest of the spin is the
    pressure centre moving off the pole under the tangential load and the spin (a torque x_p F_z that the point
    contact of the rigid relations leaves out, relatively larger the smaller mu). Tolerances: e_t 1e-3 (the
    impulse ratio is exact in gross sliding up to the CG tolerance), the spin gained and the angle 1 %."""
    angle, mu, spin = GROSS[case]
    scene, s, hist = _run([f"ball.angle={angle}", f"contact.friction={mu}", f"ball.spin=[0.0, {spin}, 0.0]"])
    assert s["kinematics"] == "3d" and s["symmetry"] == "half"
    ref = _rigid(scene, s)
    assert ref["sliding_through"], "the case must slide all through the contact for the relations to hold"
    v, w = s["velocity_final"], s["angular_velocity_final"]
    assert s["restitution_tangential"] == pytest.approx(ref["v_x"] / scene.tangential_speed, rel=1e-3)
    assert w[1] - spin == pytest.approx(ref["w_y"] - spin, rel=1e-2)
    assert v[1] == pytest.approx(0.0, abs=1e-9) and w[0] == pytest.approx(0.0, abs=1e-6)
    assert s["rebound_angle_contact"] == pytest.approx(math.degrees(math.atan2(ref["v_c"], ref["v_z"])), rel=1e-2)
    assert s["rebound_angle"] == pytest.approx(math.degrees(math.atan2(v[0], v[2])), rel=1e-12)
    # the impulse is mu times the normal impulse, against the contact point's sliding
    normal_impulse = s["mass"] * (1.0 + s["restitution"]) * scene.impact_speed
    assert s["tangential_impulse"] == pytest.approx(-mu * normal_impulse, rel=1e-3)
    # psi of Maw, Barber and Fawcett: kappa v_c / (mu V_n)
    nu = scene.ball.poisson_ratio
    kappa = 2.0 * (1.0 - nu) / (2.0 - nu)
    v_c = scene.tangential_speed - scene.ball.radius * spin
    assert s["psi1"] == pytest.approx(kappa * v_c / (mu * scene.impact_speed), rel=1e-12)
    # friction takes energy and never gives it; the ledger closes to the CG tolerance (3D: about 1e-9 E0)
    assert s["friction_dissipation"] > 0.0
    assert s["energy_max_rel_increase"] <= 1e-9
    assert np.abs(hist["ledger_residual"]).max() <= 1e-8
    assert np.all(np.diff(hist["friction_work"]) >= -1e-15 * s["energy_initial"])
    assert hist["friction_work"][-1] == pytest.approx(s["friction_dissipation"], rel=1e-12)
    # gross sliding: no node sticks, and the friction force is mu times the normal force up to the spread of
    # the nodes' sliding directions (the radial micro-slip of the patch; measured 0.9987 at least)
    assert np.all(hist["stick_fraction"] == 0.0)
    loaded = hist["contact_force"] > 0.05 * hist["contact_force"].max()
    ratio = hist["tangential_force"][loaded] / (mu * hist["contact_force"][loaded])
    assert ratio.max() <= 1.0 + 1e-6 and ratio.min() >= 0.99
    # gross sliding settles by the Anderson-accelerated fixed point: the projection is for the stick-slip edge
    # (measured: no step on 1 rank, 1 of 216 on 2, where a step's convergence crawled at the contact's start)
    assert s["friction_uzawa_steps"] <= 0.02 * s["nsteps"]


def test_top_spin_turns_the_friction_forwards():
    """A top spin faster than rolling (w_y R > V_t: the contact point moves backwards) makes the friction push
    the ball forwards (e_t > 1) and brakes the spin, the signs a discrete element code gets wrong with the wrong
    r in v + w x r. Measured against the rigid relations: e_t -0.22 %, the spin lost +9.4 %: at this small mu
    and contact-point speed (-0.42 to -0.16 m/s) the patch's radial micro-slip spreads the sliding directions
    (the friction force's sum down to 0.63 mu F early and late in the contact), which the relations leave out;
    the small-strain rotation (R theta^2 / 2 = 0.5 % of the indentation) raises e by 0.2 %. Tolerances: e_t 1 %,
    the spin 15 %."""
    scene, s, _ = _run(["ball.angle=20", "contact.friction=0.02", "ball.spin=[0.0, 110.0, 0.0]"])
    ref = _rigid(scene, s)
    assert scene.tangential_speed - scene.ball.radius * 110.0 < 0.0 and ref["sliding_through"]
    assert s["restitution_tangential"] > 1.0 and s["tangential_impulse"] > 0.0
    assert s["angular_velocity_final"][1] < 110.0
    assert s["restitution_tangential"] == pytest.approx(ref["v_x"] / scene.tangential_speed, rel=1e-2)
    assert s["angular_velocity_final"][1] - 110.0 == pytest.approx(ref["w_y"] - 110.0, rel=0.15)
    assert s["psi1"] < 0.0 and s["rebound_angle_contact"] < 0.0
    assert s["energy_max_rel_increase"] <= 1e-9


def test_frictionless_oblique_impact_keeps_the_tangential_velocity():
    """mu = 0: no tangential force at all, so v_x and w stay what they were to the CG tolerance; the normal
    rebound is the normal impact's (the tangential motion is a rigid translation in the linear theory)."""
    scene, s, hist = _run(["ball.angle=60"])
    assert s["restitution_tangential"] == pytest.approx(1.0, abs=1e-9)
    assert np.abs(s["angular_velocity_final"]).max() <= 1e-6
    assert s["psi1"] is None and s["psi2"] is None and s["tangential_impulse"] == 0.0
    assert "tangential_force" not in hist
    _, normal, _ = _run(["ball.speed=1.0", 'geometry.kinematics="3d"', 'geometry.symmetry="half"'])
    assert s["restitution"] == pytest.approx(normal["restitution"], abs=1e-8)
    assert s["contact_time"] == pytest.approx(normal["contact_time"], rel=1e-8)


def test_the_onset_of_sliding_settles():
    """A small angle with high friction (psi1 = 0.48): the pole sticks at first contact, the stick zone shrinks
    and the contact point's velocity reverses (Maw et al.'s small-angle regime). Users of other codes report
    active-set ping-pong at this onset: the step must settle every time (it finishes by the Tresca projection
    where the stick-slip sets cycle), friction never adds energy, and the contact point leaves at about zero
    tangential velocity (measured psi2 -0.007 at 160 um)."""
    scene, s, hist = _run(["ball.angle=10", "contact.friction=0.3"])
    assert s["psi1"] == pytest.approx(0.484, abs=1e-3)
    touching = hist["contact_force"] > 0.0
    assert hist["stick_fraction"][touching][0] > 0.5  # sticking when the contact begins
    assert hist["stick_fraction"][touching].min() < 0.2  # and sliding where it ends
    assert s["energy_max_rel_increase"] <= 1e-9
    assert np.all(np.diff(hist["friction_work"]) >= -1e-15 * s["energy_initial"])
    assert np.abs(hist["ledger_residual"]).max() <= 1e-8
    # the friction force stays inside the Coulomb disk of the whole ball
    assert np.all(hist["tangential_force"] <= scene.contact.friction * hist["contact_force"] * (1 + 1e-6) + 1e-9)
    assert -0.3 < s["psi2"] < 0.3 and s["psi2"] < s["psi1"]


FRICTION_KEYS = ("restitution", "restitution_tangential", "rebound_angle_contact", "tangential_impulse",
                 "friction_dissipation", "max_contact_force")


def test_the_newton_step_with_friction_is_the_active_set_step():
    """The Newton step's friction (solve/newton.py: Newton for fixed stick/slip sets, the frictional active set
    around it) and the active-set step's (solve/active_set.py: the sets classified inside one loop of linear
    solves) solve the same discrete problem: on an elastic ball in partial slip (20 deg, mu 0.3) they agree to
    the solvers' tolerances. Measured: 1.3e-10 (the force) to 1.2e-8 (the contact-point angle, a small
    difference of two velocities) relative over the whole contact; here over its first 30 us (past the peak
    force, the stick zone shrinking), the history rows: the contact force 4.1e-10, the tangential force 3.5e-9,
    the friction work 2.6e-8 of their largest, the stick fraction equal (bound 1e-6)."""
    case = ["ball.angle=20", "contact.friction=0.3", "time.end=3e-5"]
    _, a, ha = _run(case)
    _, b, hb = _run([*case, 'solver.step="newton"'])
    assert a["step_solver"] == "active_set" and b["step_solver"] == "newton"
    touching = hb["contact_force"] > 0.0
    stick = hb["stick_fraction"][touching]
    assert stick.max() > 0.5 and 0.0 < np.median(stick) < 1.0  # sticking and slipping nodes in the contact
    for key in ("contact_force", "tangential_force", "friction_work", "kinetic_energy", "stick_fraction"):
        assert np.abs(hb[key] - ha[key]).max() <= 1e-6 * np.abs(ha[key]).max(), key
    assert b["max_contact_force"] == pytest.approx(a["max_contact_force"], rel=1e-6)


def test_a_j2_ball_slides_by_the_rigid_body_relations():
    """A yielding ball (j2, Y = 2 GPa: e = 0.904 at V_n = 1 m/s) in gross sliding (60 deg, mu 0.1): the impulse
    relations hold with the run's own e, whatever the normal contact's history. Measured (time.cfl = 16): e_t
    +2.0e-5, the tangential impulse -1.6e-4 and the spin gained -0.81 % off them (the elastic ball's -0.52 %:
    the pressure centre's torque), plastic work 2.65 mJ, the ledger closed to 1.5e-10 of E0. Tolerances: e_t
    and the impulse 1e-3, the spin 2 %."""
    scene, s, hist = _run(["ball.angle=60", "contact.friction=0.1", 'ball.model="j2"', "ball.yield_strength=2e9",
                           "time.cfl=16"])
    assert s["step_solver"] == "newton" and s["symmetry"] == "half"
    assert s["restitution"] < 0.95 and s["plastic_dissipation"] > 0.02 * s["energy_initial"]
    ref = _rigid(scene, s)
    assert ref["sliding_through"]
    assert s["restitution_tangential"] == pytest.approx(ref["v_x"] / scene.tangential_speed, rel=1e-3)
    normal_impulse = s["mass"] * (1.0 + s["restitution"]) * scene.impact_speed
    assert s["tangential_impulse"] == pytest.approx(-scene.contact.friction * normal_impulse, rel=1e-3)
    assert s["angular_velocity_final"][1] == pytest.approx(ref["w_y"], rel=2e-2)
    assert np.abs(hist["ledger_residual"]).max() <= 1e-8 * s["energy_initial"]
    assert s["energy_max_rel_increase"] <= 1e-9 and s["friction_dissipation"] > 0.0


#: The summary keys of an oblique frictional impact that two partitions must give alike.
RANK_KEYS = ("restitution", "restitution_tangential", "angular_velocity_final", "psi2", "rebound_angle_contact",
             "friction_dissipation", "tangential_impulse", "contact_time", "max_contact_force", "max_indentation")


@pytest.mark.mpi
@pytest.mark.subprocess
def test_partial_slip_two_ranks_equal_one(tmp_path):
    """The partial-slip impact (20 degrees, mu = 0.3, psi1 = 1.0: a stick zone that grows and vanishes, three
    steps through the Tresca projection) as `run.py` on 1 and 2 ranks. The partition changes GAMG's aggregates
    (13395 CG iterations on 1 rank, 2.7 % more or fewer on 2), so each CG stops at another point within its rtol
    1e-8 and the friction fixed point at another iterate within FRICTION_TOL = 1e-8. Measured with GAMG's one
    smoothing sweep a level: the summary keys differ by 3.1e-11 (max_indentation) to 3.7e-8 (the friction work)
    relative, psi2 (-0.189, a difference v_x - R w_y over mu V_n) by 2.9e-8 of psi1 (1.5e-7 of itself) and the
    contact point's rebound angle (-3.93 deg) by 6e-7 deg, 3e-8 of the incidence angle (with two sweeps: at most
    1.8e-9); the stick flags of contact_patch.npz, matched by node coordinates (the
    candidate order follows the partition), are the same at every record, the nodal friction forces within
    2.6e-7 of the largest (a sticking node's force is a reaction, S x - b, of the CG's solution). Bounds: 1e-7 relative on the summary (psi2 and the angle relative to psi1 and the incidence angle: 3.5 times the largest measured), 1e-5 on the nodal friction forces."""
    out = {}
    for ranks in (1, 2):
        folder = tmp_path / f"n{ranks}"
        proc = run_python(["run.py", "scenes/coarse.toml", *[a for o in COARSE for a in ("--set", o)], "--set",
                           "ball.angle=20", "--set", "contact.friction=0.3", "--out", str(folder), "--force",
                           "--quiet"], ranks=ranks, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        out[ranks] = (json.loads((folder / "summary.json").read_text()), np.load(folder / "contact_patch.npz"))
    (a, pa), (b, pb) = out[1], out[2]
    assert b["ranks"] == 2 and b["symmetry"] == "half" and b["nsteps"] == a["nsteps"]
    # the Tresca-finished steps are not compared: a stall test on convergence rates decides them, which the
    # partition's round-off moves (measured 11 and 13); the results below are what agree
    # psi2 and the contact point's angle are small differences (v_x - R w_y): their round-off is relative to the
    # incident contact point's (psi1, the incidence angle), not to themselves
    scale = {"psi2": abs(a["psi1"]), "rebound_angle_contact": 20.0}
    for key in RANK_KEYS:
        va, vb = np.atleast_1d(np.asarray(a[key], dtype=float)), np.atleast_1d(np.asarray(b[key], dtype=float))
        assert np.abs(vb - va).max() <= 1e-7 * max(np.abs(va).max(), scale.get(key, 0.0)), (key, va, vb)
    # the same candidates in another order: match them by their reference x, y, z (the nearest node)
    xa, xb = (np.column_stack([p["x"], p["y"], p["z"]]) for p in (pa, pb))
    dist = np.linalg.norm(xa[:, None, :] - xb[None, :, :], axis=2)
    order_a, order_b = np.arange(xa.shape[0]), dist.argmin(axis=1)
    assert dist[order_a, order_b].max() <= 1e-12 * float(pa["radius"])
    assert np.unique(order_b).size == order_b.size
    assert np.array_equal(pa["steps"], pb["steps"])
    assert pa["stick"].any() and not pa["stick"].all()
    np.testing.assert_array_equal(pb["stick"][:, order_b], pa["stick"][:, order_a])
    np.testing.assert_array_equal(pb["peak_stick"][order_b], pa["peak_stick"][order_a])
    ta, tb = pa["tangential_forces"][:, order_a], pb["tangential_forces"][:, order_b]
    assert np.abs(tb - ta).max() <= 1e-5 * np.abs(ta).max()
