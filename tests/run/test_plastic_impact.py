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
    Hertz field (von Mises on the axis at about 0.48 a, p0 = 1.61 Y for nu = 0.3: 325.5 N for this ball), within
    the coarse mesh's resolution of the peak stress (the sampled maximum lies below the true one, so yield comes
    late) and one step's force increment."""
    seen = []
    previous = [0.0]

    def watch(sim, rep):
        if not seen and sim.ball.plastic.alpha.max() > 0.0:
            seen.append((rep.contact_force, previous[0], rep.step))
        previous[0] = rep.contact_force

    s, hist, _ = _run(J2, watch)
    b = load_scene(COARSE).ball
    fy = thornton.first_yield_contact(b.radius, b.mass, hertz.effective_modulus(b.youngs_modulus, b.poisson_ratio),
                                      b.poisson_ratio, b.yield_strength)
    force, before, step = seen[0]
    # Measured F / F_y (and the step before, nothing yielded yet): 1.211 (1.094) at this mesh and step, 1.247
    # (1.234) at dt = h/c_L (8 times smaller), 1.218 and 1.170 on 80 um, 0.93 (0.80) on 40 um. On 160 um
    # cells (yield depth 0.48 a_y = 0.13 mm) the sampled peak lies 7-8 % below Hertz's (F ~ p0^3: 1.21-1.25),
    # so yield comes late; 1.3, a 9 % deficit in p0, is the bound, and it must not come before Johnson's.
    assert before < force
    assert 1.0 < force / fy.force < 1.3, force / fy.force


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
    # Against the mesh limit of P1 (Richardson over 80, 40, 20 um, docs/plasticity.md "Convergence": e =
    # 0.82295, dent 10.20 um, plastic work 0.01925 J): this 160 um mesh is measured at +1.69 %, -6.0 % and
    # -8.2 % from it, converging from above in e and from below in dent and work (160, 80, 40 um: e 0.83686,
    # 0.82687, 0.82326). One-sided bounds at 1.5 times the measured error; Thornton's 0.652 and 18.5 um (a
    # model that caps the pressure, docs/plasticity.md) would fail them.
    assert 0.82295 < e < 0.82295 * (1 + 0.025), e
    assert 10.20e-6 * (1 - 0.09) < s["permanent_dent"] < 10.20e-6, s["permanent_dent"]
    assert 0.01925 * (1 - 0.12) < s["plastic_dissipation"] < 0.01925, s["plastic_dissipation"]


def test_the_plastic_ball_is_softer_than_the_elastic_one(plastic_drop):
    """Plastic over elastic peak force and approach against the same ratios on the 40 um mesh (0.9098 and
    1.0426; 160, 80, 40 um give 0.9535, 0.9139, 0.9098 and 1.0402, 1.0420, 1.0426: the 40 um values are
    within about 0.05 % of the limit). Measured here: force ratio +4.8 % (the coarse mesh smears the plastic
    zone, which then flows less), approach ratio -0.23 %; bounds one-sided, at 1.25 and 2 times those."""
    s, _, _ = plastic_drop
    el, _, _ = _run([])
    force_ratio = s["max_contact_force"] / el["max_contact_force"]
    approach_ratio = s["max_indentation"] / el["max_indentation"]
    assert 0.9098 < force_ratio < 0.9098 * (1 + 0.06), force_ratio
    assert 1.0426 * (1 - 0.005) < approach_ratio < 1.0426, approach_ratio


def hertz_perzyna_integral(n_times: int = 41, n: int = 160) -> float:
    """int mu dE_p/dt dt (J Pa s, thesis eq. 4.8) of the quasi-static Hertz field of the coarse scene's impact,
    from the report's grid integral (analysis/report/theory.py): -2.2847e4 at 41 x 160^2, -2.2845e4 at 81 x
    320^2 (converged to 1e-4)."""
    from impact_fenicsx.analysis import perzyna
    from impact_fenicsx.analysis.report import hertz_p0, hertz_volume_integrals

    sc = load_scene(COARSE)
    b, imp = sc.ball, sc.hertz_impact()
    e_star = hertz.effective_modulus(b.youngs_modulus, b.poisson_ratio)
    t = np.linspace(0.0, imp.contact_time, n_times)
    f = imp.force_time_history(t)
    a = np.cbrt(3.0 * f * b.radius / (4.0 * e_star))
    rates = [hertz_volume_integrals(ai, float(hertz_p0(fi, ai)), b.poisson_ratio, b.yield_strength, n=n)[3]
             for fi, ai in zip(f, a, strict=True)]
    return perzyna.trapezoid(rates, t)


def test_perzyna_viscosity_delays_the_flow(plastic_drop):
    """The viscoplastic ball flows less as mu grows (the overstress delays the flow): the peak plastic strain
    falls monotonically, and the restitution rises towards 1 once mu is large; mu -> 0 is the rate-independent
    ball. Between (about 1e4 to 3e5 Pa s, the low end of the thesis's range) the restitution dips by up to
    0.3 % below the rate-independent one: the viscous overstress dissipates more per unit of plastic strain than
    the reduced flow saves (measured, docs/plasticity.md), so the test does not ask for monotony there.

    For large mu the flow no longer relaxes the stress, and the plastic work tends to sigma : eps_p_dot of the
    elastic field, twice the thesis's estimate (eq. 4.8, docs/plasticity.md): -2 int mu dE_p/dt dt / mu, with
    the integral of the quasi-static Hertz field (an analytic reference, -2.2845e4 J Pa s)."""
    rate_independent = plastic_drop[0]
    runs = {mu: _run([*J2, f"ball.viscoplastic_viscosity={mu}"])[0] for mu in (1e2, 1e5, 1e6, 1e7, 1e8)}
    # mu = 1e2: measured 3.1e-7 below the rate-independent e; the 1e5 run's -2.4e-3, scaled linearly in mu
    # to 1e2, is 2.4e-6: 3e-6
    assert runs[1e2]["restitution"] == pytest.approx(rate_independent["restitution"], abs=3e-6)
    strains = [rate_independent["max_plastic_strain"],
               *(runs[mu]["max_plastic_strain"] for mu in (1e5, 1e6, 1e7, 1e8))]
    assert all(a > b for a, b in zip(strains, strains[1:], strict=False))
    # e at 1e6 and 1e7 Pa s against the 40 um runs (docs/plasticity.md, Perzyna table: 0.8614, 0.9694; 40 um
    # is 0.04 % from the mesh limit at mu = 0): measured +0.22 % and -0.11 % here; 0.5 %
    assert runs[1e6]["restitution"] == pytest.approx(0.8614, rel=5e-3)
    assert runs[1e7]["restitution"] == pytest.approx(0.9694, rel=5e-3)
    # the large-mu limit: measured 1.017 of it at 1e8 on this mesh, 0.979 on 80 um (the mesh's stress), and
    # 0.878 at 1e7 (the relaxation, first order in 1/mu: about 1.2 % at 1e8); 4 %
    limit = -2.0 * hertz_perzyna_integral() / 1e8
    assert runs[1e8]["plastic_dissipation"] == pytest.approx(limit, rel=0.04)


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
