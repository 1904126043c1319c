"""The deformable floor (issue 13) against independent references: the rigid limit, Hertz with the combined
modulus, momentum conservation of a free block, the two step solvers against each other, the energy ledger
with an absorbing boundary and with a plastic floor, 1 against 2 ranks, an exact resume.

On the coarse drop (160 um at the contact, a 2 cm block unless said): identities and limits that hold on any
mesh. The convergence, the block size, the half-space against Hunter (1957) and the plates against Zener
(1941) are in benchmarks/floor_study.py and docs/floor.md.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import REPO, resumed_summary, run_python
from mpi4py import MPI

from impact_fenicsx.config.scene import load_scene
from impact_fenicsx.run.simulation import ImpactSimulation

COARSE = REPO / "scenes" / "coarse.toml"
ELASTIC = ["floor.model=elastic"]
ALUMINIUM = ["floor.model=j2", "floor.youngs_modulus=70e9", "floor.poisson_ratio=0.33", "floor.density=2700",
             "floor.yield_strength=300e6"]


def _run(overrides, observe=None):
    sim = ImpactSimulation(load_scene(COARSE, list(overrides)), MPI.COMM_WORLD)
    try:
        for rep in sim.steps():
            if observe is not None:
                observe(sim, rep)
        return sim.summary(), np.array(sim.history), sim.history_columns
    finally:
        sim.destroy()


def test_a_very_stiff_floor_is_the_rigid_plane():
    """1000 times the ball's modulus: E* changes by 0.1 %, so Hertz moves by 0.04 % (t ~ E*^-2/5); the finite
    element results must move by as little (the floor's own compliance adds to it at the 1e-4 level)."""
    rigid, _, _ = _run([])
    stiff, _, _ = _run(["floor.model=elastic", "floor.youngs_modulus=210e12", "floor.poisson_ratio=0.3"])
    for key in ("contact_time", "max_contact_force", "max_indentation"):
        assert stiff[key] == pytest.approx(rigid[key], rel=2e-3), key
    assert stiff["restitution"] == pytest.approx(rigid["restitution"], abs=1e-4)


def test_a_steel_block_softens_the_impact_as_hertz_says():
    """Hertz with the combined modulus (E*/2 for the same steel): contact time x 2^(2/5) = 1.32, force x 2^(-2/5);
    the coarse mesh keeps its rigid-floor error (a few per cent) on both bodies."""
    s, hist, cols = _run(ELASTIC)
    h = s["hertz"]
    assert h["contact_time"] == pytest.approx(60.16e-6, rel=1e-3)  # the combined-modulus Hertz value
    assert s["contact_time"] == pytest.approx(h["contact_time"], rel=0.05)
    assert s["max_contact_force"] == pytest.approx(h["max_contact_force"], rel=0.08)
    assert s["floor_energy_final"] > 0.0
    assert np.abs(hist[:, cols.index("ledger_residual")]).max() < 1e-10


def test_a_free_block_takes_the_momentum_the_ball_gives_up():
    """No external force: m_ball v_ball + m_floor v_floor = m_ball v0 at every step, to the solver's round-off;
    the energy left in the block accounts for the ball's lost rebound."""
    seen = []

    def watch(sim, rep):
        seen.append(sim.ball.mass * sim.ball.mean_vertical_velocity()
                    + sim.floor.mass * sim.floor.mean_vertical_velocity())

    s, _, _ = _run([*ELASTIC, "floor.support=free", "floor.thickness=0.01", "floor.radius=0.01"], watch)
    p0 = -s["mass"] * s["impact_speed"]
    assert np.abs(np.array(seen) - p0).max() < 1e-9 * abs(p0)
    assert s["rebound_speed"] < s["impact_speed"]
    # the summary's floor velocity is the one momentum gives; Newton's restitution compares the relative speeds
    m, M, v0 = s["mass"], s["floor_mass"], s["impact_speed"]
    assert s["floor_velocity"] == pytest.approx(-m * (v0 + s["rebound_speed"]) / M, rel=1e-8, abs=0)
    assert s["restitution_relative"] == pytest.approx((s["rebound_speed"] - s["floor_velocity"]) / v0,
                                                      rel=1e-14, abs=0)
    # the rigid-body limit, a 1-D elastic collision of the two masses: the ball goes on at (M - m)/(m + M) v0
    # (the block is the lighter one here: the ball keeps moving down, restitution < 0) and the block leaves at
    # 2 m/(m + M) v0; the vibration keeps 0.03 % of the energy (measured), so the speeds agree to 1e-3 v0
    assert M < m and s["restitution"] < 0.0
    assert s["rebound_speed"] == pytest.approx((M - m) / (m + M) * v0, rel=0, abs=1e-3 * v0)
    assert s["floor_velocity"] == pytest.approx(-2.0 * m / (m + M) * v0, rel=0, abs=1e-3 * v0)
    assert 0.999 < s["restitution_relative"] <= 1.0


def test_a_free_block_enters_hertz_through_the_effective_mass():
    """A floating 1 cm block (0.025 kg, lighter than the ball): Hertz of the relative motion has the effective
    mass m M / (m + M), which shortens the contact by (M / (m + M))^(2/5) = 0.71 and lowers the force by
    0.60. The finite element run keeps, against it, the error the clamped block has against its own Hertz
    (the same mesh and bodies; measured -2.19 / -2.34 % contact time and +3.21 / +3.67 % force, clamped / free),
    where the infinite-mass Hertz would be 29 % and 40 % off."""
    block = [*ELASTIC, "floor.thickness=0.01", "floor.radius=0.01"]
    fixed, _, _ = _run(block)
    free, _, _ = _run([*block, "floor.support=free"])
    m, M = 4.0 / 3.0 * np.pi * 0.01**3 * 7850.0, np.pi * 0.01**2 * 0.01 * 7850.0  # the exact sphere and cylinder
    assert free["floor_mass"] == pytest.approx(M, rel=1e-6)  # the floor's finite element mass: straight edges
    ratio = M / (m + M)
    for key, power in (("contact_time", 0.4), ("max_contact_force", 0.6)):
        assert free["hertz"][key] == pytest.approx(fixed["hertz"][key] * ratio**power, rel=1e-12), key
        err_fixed = fixed[key] / fixed["hertz"][key] - 1.0
        free_err = free[key] / free["hertz"][key] - 1.0
        assert abs(free_err - err_fixed) < 0.01, (key, free_err, err_fixed)


SPHERE = [*ELASTIC, "floor.shape=sphere", "floor.support=free"]


def test_two_equal_balls_head_on_are_the_ball_on_the_rigid_plane():
    """By symmetry the mid-plane of two equal balls is a rigid frictionless plane (docs/floor.md). Shown with
    the model: the ball at 4 m/s on an equal ball at rest (a Galilean shift of +-2 m/s) gives the rigid-floor run
    at 2 m/s: the spherical floor's mesh is the ball's mirrored, so the discrete problems are the same; measured
    to 4e-14 (1e-9 asked). The approach of the two centres is twice the one ball's; the relative restitution is
    the rigid floor's restitution; Hertz of the pair (R/2, m/2, E*/2, 4 m/s) is that of the rigid plane."""
    rigid, _, _ = _run([])
    pair, _, _ = _run([*SPHERE, "floor.radius=0.01", "ball.speed=4"])
    for key in ("contact_time", "max_contact_force", "max_contact_radius", "max_contact_force_time"):
        assert pair[key] == pytest.approx(rigid[key], rel=1e-9, abs=0), key
        if key in rigid["hertz"]:
            assert pair["hertz"][key] == pytest.approx(rigid["hertz"][key], rel=1e-12, abs=0), key
    assert pair["max_indentation"] == pytest.approx(2.0 * rigid["max_indentation"], rel=1e-9, abs=0)
    assert pair["restitution_relative"] == pytest.approx(rigid["restitution"], rel=1e-9, abs=0)
    # the 1-D collision of equal masses: the first ball stops, the second leaves at 4 m/s (less the vibration)
    assert abs(pair["rebound_speed"]) < 1e-3 and pair["floor_velocity"] == pytest.approx(-4.0, rel=1e-3)


def test_a_ball_on_a_larger_free_ball_against_hertz_and_momentum():
    """R_f = 2 R (8 times the mass): Hertz with 1/R* = 1/R + 1/R_f, m* = m M / (m + M), E*/2; the coarse mesh
    keeps its rigid-floor error pattern against it (measured: contact time -1.87 %, force +2.52 %, radius
    +2.07 %; on the rigid plane -1.87 %, +1.00 %). The speeds are the 1-D elastic collision's: the ball back
    at 7/9 v0, the floor away at 2/9 v0."""
    s, _, _ = _run([*SPHERE, "floor.radius=0.02"])
    m = 4.0 / 3.0 * np.pi * 0.01**3 * 7850.0
    from impact_fenicsx.analysis.hertz import HertzCollision, combined_modulus, lame_to_young_poisson

    e, nu = lame_to_young_poisson(121e9, 80.8e9)
    ref = HertzCollision(0.01 * 0.02 / 0.03, m * 8.0 * m / (9.0 * m), combined_modulus(e, nu, e, nu), 2.0)
    for key, value in ref.as_dict().items():
        assert s["hertz"][key] == pytest.approx(value, rel=1e-12, abs=0), key
    for key, tol in (("contact_time", 0.03), ("max_contact_force", 0.04), ("max_contact_radius", 0.04)):
        assert s[key] == pytest.approx(ref.as_dict()[key], rel=tol), key
    assert s["rebound_speed"] == pytest.approx(7.0 / 9.0 * 2.0, rel=0, abs=2e-3)
    assert s["floor_velocity"] == pytest.approx(-2.0 / 9.0 * 2.0, rel=0, abs=2e-3)
    assert 0.999 < s["restitution_relative"] <= 1.0


@pytest.mark.parametrize("floor", [ELASTIC, [*ELASTIC, "floor.support=absorbing"]], ids=["fixed", "absorbing"])
def test_newton_and_the_precomputed_step_agree(floor):
    """The same two-body equations by the precomputed responses and by the Newton step in the gap unknowns."""
    a, _, _ = _run(floor)
    b, _, _ = _run([*floor, "solver.step=newton"])
    for key in ("contact_time", "max_contact_force", "restitution", "floor_energy_final"):
        assert b[key] == pytest.approx(a[key], rel=1e-8, abs=0), key


def test_an_absorbing_boundary_takes_energy_and_the_ledger_closes():
    s, hist, cols = _run([*ELASTIC, "floor.support=absorbing"])
    assert s["floor_energy_absorbed"] > 0.0
    balance = (s["energy_final"] + s["floor_energy_final"] + s["floor_energy_absorbed"]
               + s["energy_dissipated_viscous"] - s["energy_contact_work"])
    assert balance == pytest.approx(s["energy_initial"], rel=1e-9, abs=0)
    assert np.abs(hist[:, cols.index("ledger_residual")]).max() < 1e-10


def test_a_soft_plastic_floor_keeps_a_dent():
    """An elastic steel ball denting an aluminium-like j2 floor (Y = 300 MPa): the floor flows, keeps a dent,
    the ball rebounds far less than from steel, and the ledger (with the floor's plastic work) closes."""
    s, hist, cols = _run(ALUMINIUM)
    # Against the mesh limit, Richardson over 160, 80, 40 um (runs of this scene with mesh.size_contact set:
    # e 0.64380, 0.63299, 0.62852 -> 0.6254 (observed order 1.3); dent 35.88, 36.58, 36.76 um -> 36.82 um
    # (order 2.0); floor plastic work 33.39, 34.54, 34.92 mJ -> 35.11 mJ (order 1.6)). This mesh is measured
    # at +2.95 %, -2.55 %, -4.91 % from them, converging from above in e, from below in the others: one-sided
    # bounds at 1.5 times the measured error. (Thornton 1997 for this pair, p_y = 1.6 Y of the floor: e 0.399,
    # dent 75 um, 55 mJ; finite element balls are known to rebound above it, docs/plasticity.md.)
    assert 0.6254 < s["restitution"] < 0.6254 * (1 + 0.045), s["restitution"]
    assert 36.82e-6 * (1 - 0.04) < s["floor_permanent_dent"] < 36.82e-6, s["floor_permanent_dent"]
    assert 35.11e-3 * (1 - 0.075) < s["floor_plastic_dissipation"] < 35.11e-3, s["floor_plastic_dissipation"]
    assert np.abs(hist[:, cols.index("ledger_residual")]).max() < 1e-9


@pytest.mark.mpi
def test_two_ranks_give_the_one_rank_floor_impact(tmp_path):
    out = {}
    for n in (1, 2):
        proc = run_python(["run.py", str(COARSE), "--out", str(tmp_path / f"n{n}"), "--quiet",
                           "--set", "floor.model=elastic"], ranks=n, timeout=300)
        assert proc.returncode == 0, proc.stderr
        out[n] = json.loads((tmp_path / f"n{n}" / "summary.json").read_text())
    for key in ("contact_time", "max_contact_force", "restitution", "floor_energy_final", "nsteps"):
        assert out[2][key] == pytest.approx(out[1][key], rel=1e-7, abs=0), key


def test_a_resumed_floor_run_equals_the_uninterrupted_one(tmp_path):
    full, _, _ = _run(ALUMINIUM)
    resumed = resumed_summary(load_scene(COARSE, ALUMINIUM), tmp_path, 60)
    for key in ("contact_time", "max_contact_force", "restitution", "floor_permanent_dent",
                "floor_plastic_dissipation", "floor_energy_final", "nsteps"):
        assert resumed[key] == pytest.approx(full[key], rel=1e-12, abs=0), key
