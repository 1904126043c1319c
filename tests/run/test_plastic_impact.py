"""The elastoplastic impact (issue 11) against independent references: the elastic model below the yield
velocity, the first yield of Hertz's field (Johnson, Contact Mechanics sec. 6.2), the energy identity of an
impact, Perzyna's rate dependence, repeated impacts, 1 against 2 ranks and an exact resume.

All on the coarse drop (160 um, 768 dofs, about 2-4 s a run): the checks here are identities and limits that
hold on any mesh; the mesh and step convergence and the comparison with Thornton (1997) are in
benchmarks/plastic_study.py and docs/plasticity.md.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import REPO, resumed_summary, run_python
from mpi4py import MPI

from impact_fenicsx.analysis import hertz, thornton
from impact_fenicsx.config.scene import load_scene
from impact_fenicsx.run.simulation import ImpactSimulation

COARSE = REPO / "scenes" / "coarse.toml"
J2 = ["ball.model=j2"]


def _run(overrides, observe=None):
    sim = ImpactSimulation(load_scene(COARSE, list(overrides)), MPI.COMM_WORLD)
    try:
        for rep in sim.steps():
            if observe is not None:
                observe(sim, rep)
        return sim.summary(), np.array(sim.history), sim.history_columns
    finally:
        sim.destroy()


@pytest.fixture(scope="module")
def plastic_drop():
    """The thesis ball at 2 m/s, perfectly plastic, Y = 2 GPa, on the coarse mesh."""
    return _run(J2)


def test_below_the_yield_velocity_is_the_elastic_impact():
    """At 0.1 m/s (Thornton's yield velocity for p_y = 1.6 Y is 0.19 m/s) nothing yields and the j2 ball is the
    elastic one: the same equations solved by Newton instead of the precomputed responses, so the results agree
    to the solvers' tolerances (1e-10 relative), far below any discretisation error. On the 40 um mesh, which
    resolves the contact (a = 0.17 mm at 0.1 m/s), the elastic restitution is 0.99994."""
    slow = ["ball.speed=0.1", "mesh.size_contact=40e-6"]
    e, _, _ = _run(slow)
    p, hist, cols = _run([*slow, *J2])
    assert p["max_plastic_strain"] == 0.0 and p["plastic_dissipation"] == 0.0 and p["plastic_zone_volume"] == 0.0
    assert p["restitution"] >= 0.9999
    for key in ("contact_time", "max_contact_force", "max_indentation", "restitution", "energy_final"):
        assert p[key] == pytest.approx(e[key], rel=1e-9, abs=0), key


def test_first_yield_matches_the_hertz_field():
    """The first step at which a quadrature point yields: its contact force lies at Johnson's first yield of the
    Hertz field (von Mises on the axis at about 0.48 a, p0 = 1.61 Y for nu = 0.3), within the coarse mesh's
    resolution of the peak stress (the sampled maximum lies below the true one, so yield comes late) and one
    step's force increment."""
    seen = []

    def watch(sim, rep):
        if not seen and sim.ball.plastic.alpha.max() > 0.0:
            seen.append((rep.contact_force, sim.state.max_indentation, rep.step))

    s, hist, _ = _run(J2, watch)
    b = load_scene(COARSE).ball
    fy = thornton.first_yield_contact(b.radius, b.mass, hertz.effective_modulus(b.youngs_modulus, b.poisson_ratio),
                                      b.poisson_ratio, b.yield_strength)
    force, _, step = seen[0]
    # the force one step earlier (nothing yielded yet) bounds it from below
    assert force > fy.force
    assert force < 1.6 * fy.force  # 160 um against a yield depth of 0.48 a = 0.06 mm: the peak is smeared


def test_plastic_work_and_vibration_account_for_the_lost_rebound(plastic_drop):
    """(1 - e^2) of the impact energy is the plastic work, the vibration left in the ball (its energy minus the
    rigid-body part 1/2 m v_rebound^2), the viscous loss and the (small, negative) contact work of the scheme:
    an identity of the ledger, closed to the Newton tolerance."""
    s, hist, cols = plastic_drop
    e0, e = s["energy_initial"], s["restitution"]
    vibration = s["energy_final"] - 0.5 * s["mass"] * s["rebound_speed"] ** 2
    assert vibration > 0.0
    lost = (1.0 - e**2) * e0
    accounted = s["energy_plastic"] + vibration + s["energy_dissipated_viscous"] - s["energy_contact_work"]
    assert accounted == pytest.approx(lost, rel=1e-8, abs=0)
    assert np.abs(hist[:, cols.index("ledger_residual")]).max() < 1e-9
    assert s["plastic_dissipation"] > 0.2 * e0  # most of the loss is plastic (the thesis's Perzyna argument)
    assert 0.5 < e < 0.95 and s["permanent_dent"] > 0.0


def test_the_plastic_ball_is_softer_than_the_elastic_one(plastic_drop):
    s, _, _ = plastic_drop
    el, _, _ = _run([])
    assert s["max_contact_force"] < el["max_contact_force"]
    assert s["max_indentation"] > el["max_indentation"]
    assert s["restitution"] < el["restitution"]


def test_perzyna_viscosity_delays_the_flow(plastic_drop):
    """The viscoplastic ball flows less as mu grows (the overstress delays the flow): the peak plastic strain
    falls monotonically, and the restitution rises towards 1 once mu is large (mu = 1e6, 1e7 Pa s); mu -> 0 is
    the rate-independent ball (backward Euler: the difference is of order mu / (dt 2 G) = 1e-8 at 1e2 Pa s).
    Between (about 1e4 to 3e5 Pa s, the low end of the thesis's range) the restitution dips by up to 0.3 % below
    the rate-independent one: the viscous overstress dissipates more per unit of plastic strain than the
    reduced flow saves (measured, docs/plasticity.md), so the test does not ask for monotony there."""
    rate_independent = plastic_drop[0]
    runs = {mu: _run([*J2, f"ball.viscoplastic_viscosity={mu}"])[0] for mu in (1e2, 1e5, 1e6, 1e7)}
    assert runs[1e2]["restitution"] == pytest.approx(rate_independent["restitution"], abs=1e-4)
    strains = [rate_independent["max_plastic_strain"], *(runs[mu]["max_plastic_strain"] for mu in (1e5, 1e6, 1e7))]
    assert all(a > b for a, b in zip(strains, strains[1:], strict=False))
    assert rate_independent["restitution"] < runs[1e6]["restitution"] < runs[1e7]["restitution"] < 1.0


def test_hardening_stiffens_the_ball(plastic_drop):
    s, _, _ = _run([*J2, "ball.hardening_modulus=21e9"])
    assert s["restitution"] > plastic_drop[0]["restitution"]
    assert s["plastic_dissipation"] < plastic_drop[0]["plastic_dissipation"]


@pytest.mark.slow
def test_repeated_impacts_shake_down():
    """Three impacts on the same spot: the dent grows less each time and the ball rebounds better (shakedown
    towards an elastic response); the ledger, with the energy given at each relaunch, stays closed."""
    s, hist, cols = _run([*J2, "ball.impacts=3"])
    imp = s["impacts"]
    assert len(imp) == 3
    assert s["restitution"] == imp[0]["restitution"]
    e = [i["restitution"] for i in imp]
    dent = [i["permanent_dent"] for i in imp]
    work = [i["plastic_dissipation"] for i in imp]
    assert e[0] < e[1] <= e[2] + 1e-3
    assert dent[0] < dent[1] < dent[2] and (dent[2] - dent[1]) < (dent[1] - dent[0])
    assert work[1] < work[0]
    assert np.abs(hist[:, cols.index("ledger_residual")]).max() < 1e-9


def test_a_newton_that_cannot_converge_says_so():
    from impact_fenicsx.errors import SolverError

    with pytest.raises(SolverError, match=r"Newton .* did not converge at step \d+ .*residual .*Likely cure"):
        _run([*J2, "newton.max_it=1"])


@pytest.mark.mpi
def test_two_ranks_give_the_one_rank_plastic_impact(tmp_path):
    out = {}
    for n in (1, 2):
        proc = run_python(["run.py", str(COARSE), "--out", str(tmp_path / f"n{n}"), "--quiet", "--set",
                           "ball.model=j2"], ranks=n, timeout=300)
        assert proc.returncode == 0, proc.stderr
        out[n] = json.loads((tmp_path / f"n{n}" / "summary.json").read_text())
    for key in ("contact_time", "max_contact_force", "restitution", "permanent_dent", "plastic_dissipation",
                "max_plastic_strain", "plastic_zone_volume", "nsteps"):
        # the same equations on two partitions: round-off in the sums, then Newton's tolerance (1e-10)
        assert out[2][key] == pytest.approx(out[1][key], rel=1e-7, abs=0), key


def test_a_resumed_plastic_run_equals_the_uninterrupted_one(tmp_path):
    """Checkpoint at step 80 (mid-impact: the plastic zone is growing), a new simulation resumes from it."""
    full, _, _ = _run(J2)
    resumed = resumed_summary(load_scene(COARSE, J2), tmp_path, 80)
    for key in ("contact_time", "max_contact_force", "restitution", "permanent_dent", "plastic_dissipation",
                "max_plastic_strain", "energy_final", "nsteps"):
        assert resumed[key] == pytest.approx(full[key], rel=1e-12, abs=0), key
