"""Chung and Ooi 2011 test 6, spin only (issue 18; docs/friction.md "Chung and Ooi test 6: spin only"): the
aluminium alloy sphere of scenes/friction/chung-ooi-spin.toml (R 0.1 m, V_n 0.2 m/s, mu 0.4) on a coarse mesh,
spinning about +y fast enough to slide through the whole contact. The contact point (at -R e_z) moves at
v_c = -R w0 < 0, so the friction pushes the ball along +x; with P = mu (1 + e) V_n (e, k = J / (m R^2) the run's
own restitution and inertia ratio; Brach, Mechanical Impact Dynamics, ch. 4):

    v_x' = P,   w' = w0 - P / (k R),   while (1 + 1/k) P < R w0 (gross sliding).

The ball is spun about the sphere's centre, the origin, not about the mesh's lumped centre of mass c (c_z < 0:
the graded mesh puts more lumped mass near the pole), so its centre of mass starts at v_x0 = w0 c_z; the impulse
relation is about the velocity change v_x' - v_x0."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mpi4py import MPI

from impact_fenicsx.config.scene import load_scene
from impact_fenicsx.run.simulation import ImpactSimulation

SCENE = "scenes/friction/chung-ooi-spin.toml"
# about a contact radius near the pole (2.2 mm), twice the default step (107 steps a contact): gross sliding
# does not depend on them (the 0.5 mm sweep's numbers are docs/friction.md's); about 10 s on one core
COARSE = ["mesh.size_contact=2.5e-3", "mesh.size_far=40e-3", "time.dt=6.8e-6"]
W0 = 10.0  # rad/s: x = R w0 / (mu (1 + e) V_n) = 6.1 against the rolling limit 1 + 1/k = 3.44


def test_spin_only_gross_sliding_against_the_rigid_body_relations():
    """Measured (1 rank, this mesh, e = 1.0368, k = 0.4094): the velocity change and the impulse -6.9e-6 off
    P, the spin lost +0.30 % more than P / (k R); the centre of mass starts at v_x0 = w0 c_z = -8.1e-3 m/s
    (c_z = -0.81 mm on this mesh, 5 % of P). The extra spin lost is mostly the energy the small-strain rotation
    puts into the normal rebound (e above 1; docs/3d.md): +0.2 % to +1.6 % at w0 = 6 to 21 rad/s on the 0.5 mm
    mesh. Tolerances: the impulse 1e-3 (exact in gross sliding up to the CG tolerance), the spin 1e-2."""
    scene = load_scene(SCENE, [*COARSE, f"ball.spin=[0.0, {W0}, 0.0]"])
    sim = ImpactSimulation(scene, MPI.COMM_WORLD)
    try:
        start = sim.ball.rigid_body_motion(sim.symmetry)
        for _ in sim.steps():
            pass
        s = sim.summary()
        hist = dict(zip(sim.history_columns, np.array(sim.history).T, strict=True))
    finally:
        sim.destroy()
    assert s["kinematics"] == "3d" and s["symmetry"] == "half"
    R, mu, V_n = scene.ball.radius, scene.contact.friction, scene.impact_speed
    e, k, m = s["restitution"], s["inertia_ratio"], s["mass"]
    P = mu * (1.0 + e) * V_n
    assert (1.0 + 1.0 / k) * P < R * W0, "the case must slide through the contact for the relations to hold"
    v, w = s["velocity_final"], s["angular_velocity_final"]
    # the spin is w0 about the centre of mass too; its velocity there (w0 c_z today) is the velocity change's origin
    assert start["angular_velocity"][1] == pytest.approx(W0, rel=1e-12)
    # the impulse relation: the friction pushes the ball forwards by mu times the normal impulse
    assert v[0] - start["velocity"][0] == pytest.approx(P, rel=1e-3)
    assert s["tangential_impulse"] == pytest.approx(m * P, rel=1e-3)
    assert w[1] - W0 == pytest.approx(-P / (k * R), rel=1e-2)
    assert v[1] == pytest.approx(0.0, abs=1e-9) and w[0] == pytest.approx(0.0, abs=1e-6)
    # the contact point still slides backwards at separation, slower by (1 + 1/k) P
    assert v[0] - R * w[1] < 0.0
    assert np.all(hist["stick_fraction"] == 0.0)
    psi = 2.0 * (1.0 - scene.ball.poisson_ratio) / (2.0 - scene.ball.poisson_ratio) / (mu * V_n)
    assert s["psi1"] == pytest.approx(-psi * R * W0, rel=1e-12)
    assert s["friction_dissipation"] > 0.0 and s["energy_max_rel_increase"] <= 1e-9
    assert math.isfinite(s["psi2"]) and s["psi2"] > s["psi1"]
