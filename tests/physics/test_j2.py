"""Tests of impact_fenicsx.physics.j2 (von Mises plasticity, linear isotropic hardening, Perzyna viscosity).

Checked against closed forms written here in tensor components (uniaxial stress and pure shear, rate
independent and Perzyna), the thesis's own projection P_K (analysis/perzyna.py, eq. 1.37), central finite
differences (tangent, incremental potential) and invariances (rotation in the r-z plane, pressure).
Material: the thesis's steel (lambda = 121 GPa, mu = 80.8 GPa, yield 2 GPa).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from impact_fenicsx.analysis import perzyna
from impact_fenicsx.physics import j2

LAMBDA, MU, YIELD = 121e9, 80.8e9, 2e9
YOUNG = MU * (3 * LAMBDA + 2 * MU) / (LAMBDA + MU)
NU = LAMBDA / (2 * (LAMBDA + MU))
HARDENINGS = [0.0, 20e9]  # Pa: perfectly plastic, and about E/10
VISCOSITIES = [0.0, 1e4, 1e5, 1e6]  # Pa s: rate independent, and the thesis's range 1e5-1e6 with one below
EPS_Y = YIELD / YOUNG  # uniaxial yield strain
# Lateral stress-free Newton: stop at 1e-11 Y; stress round-off is ~1e-16 * |C| * |eps| ~ 1e-15 Y, so it is
# reached in 1-3 iterations (the problem is piecewise linear for constant flow direction).
NEWTON_TOL = 1e-11


def material(h: float = 0.0, eta: float = 0.0) -> j2.J2Material:
    return j2.J2Material(LAMBDA, MU, YIELD, h, eta)


def random_states(n: int, seed: int, scale: float = 3.0, h: float = 0.0):
    """Random strains (up to `scale` yield strains), deviatoric old plastic strains inside the old yield surface
    (not necessarily: the update does not need it) and alpha_old >= 0; Mandel."""
    rng = np.random.default_rng(seed)
    eps_y = YIELD / (2 * MU)
    eps = rng.normal(size=(n, 4)) * eps_y * rng.uniform(0.1, scale, size=(n, 1))
    ep = rng.normal(size=(n, 4)) * 0.5 * eps_y
    ep[:, :3] -= ep[:, :3].mean(axis=1, keepdims=True)
    alpha = rng.uniform(0.0, 0.02, size=n)
    return eps, ep, alpha


def drive_uniaxial(mat: j2.J2Material, eps_zz: np.ndarray, dt: float):
    """Prescribe eps_zz (K+1,) at the times k dt with sigma_rr = sigma_tt = 0 (a Newton on e_rr, e_tt at the
    point, Jacobian from the consistent tangent) and e_rz = 0. Returns sigma_zz, alpha, eps_p (K+1, ...)."""
    lateral = np.zeros(2)
    ep, al = np.zeros((1, 4)), np.zeros(1)
    out_s, out_a, out_ep = [0.0], [0.0], [np.zeros(4)]
    for ezz in eps_zz[1:]:
        for _ in range(30):
            eps = np.array([[lateral[0], ezz, lateral[1], 0.0]])
            r = j2.update(eps, ep, al, mat, dt)
            res = r.stress[0, [0, 2]]
            if np.max(np.abs(res)) <= NEWTON_TOL * YIELD:
                break
            jac = r.tangent[0][np.ix_([0, 2], [0, 2])]
            lateral -= np.linalg.solve(jac, res)
        else:
            raise AssertionError("lateral Newton did not converge")
        assert abs(r.stress[0, 3]) == 0.0  # no shear appears
        ep, al = r.eps_p, r.alpha
        out_s.append(r.stress[0, 1])
        out_a.append(al[0])
        out_ep.append(ep[0])
    return np.array(out_s), np.array(out_a), np.array(out_ep)


def drive_shear(mat: j2.J2Material, e_rz: np.ndarray, dt: float):
    """Prescribe the tensor shear strain e_rz (K+1,), other strains 0. Returns tau_rz (tensor) and alpha."""
    ep, al = np.zeros((1, 4)), np.zeros(1)
    tau, alpha = [0.0], [0.0]
    for e in e_rz[1:]:
        r = j2.update(j2.to_mandel(np.array([[0.0, 0.0, 0.0, e]])), ep, al, mat, dt)
        assert np.all(r.stress[0, :3] == 0.0)  # pure shear stays pure shear
        ep, al = r.eps_p, r.alpha
        tau.append(j2.from_mandel(r.stress)[0, 3])
        alpha.append(al[0])
    return np.array(tau), np.array(alpha)


# --- closed forms (tensor components, independent of the Mandel bookkeeping) ---------------------------------

def uniaxial_cycle_closed_form(eps: np.ndarray, down: np.ndarray, eps_turn: float, h: float):
    """sigma_zz and alpha of uniaxial stress, rate independent, loading 0 -> eps_turn, then reversing (`down`).

    Tangent modulus E_t = E H / (E + H): yield stress Y + H alpha with alpha = |eps_p| accumulated
    (sqrt(2/3) |eps_p| of the deviatoric eps_p = eps_p,zz (-1/2, 1, -1/2) is |eps_p,zz|), and
    d eps = d sigma / E + d eps_p. Isotropic hardening: reverse yield at -sigma(eps_turn).
    """
    et = YOUNG * h / (YOUNG + h)
    up = ~down
    s1 = np.where(eps <= EPS_Y, YOUNG * eps, YIELD + et * (eps - EPS_Y))
    sig_turn = YIELD + et * (eps_turn - EPS_Y)
    ep_turn = eps_turn - sig_turn / YOUNG
    eps_rev = eps_turn - 2 * sig_turn / YOUNG  # where reverse yield starts
    s2 = np.where(eps >= eps_rev, sig_turn + YOUNG * (eps - eps_turn), -sig_turn - et * (eps_rev - eps))
    sig = np.where(up, s1, s2)
    ep = eps - sig / YOUNG
    alpha = np.where(up, ep, 2 * ep_turn - ep)
    return sig, alpha


def shear_cycle_closed_form(gamma: np.ndarray, down: np.ndarray, gamma_turn: float, h: float):
    """tau_rz and alpha of pure shear (gamma = 2 e_rz), rate independent, 0 -> gamma_turn then reversing (`down`).

    Von Mises in pure shear: sigma_vM = sqrt(3) tau, so yield at tau = (Y + H alpha)/sqrt(3); alpha =
    sqrt(2/3) |eps_p| = gamma_p / sqrt(3); hence tau = Y/sqrt(3) + H gamma_p / 3 and the tangent modulus
    G_t = mu H / (3 mu + H).
    """
    tau_y = YIELD / math.sqrt(3)
    gt = MU * h / (3 * MU + h)
    g_y = tau_y / MU
    up = ~down
    t1 = np.where(gamma <= g_y, MU * gamma, tau_y + gt * (gamma - g_y))
    tau_turn = tau_y + gt * (gamma_turn - g_y)
    gp_turn = gamma_turn - tau_turn / MU
    g_rev = gamma_turn - 2 * tau_turn / MU
    t2 = np.where(gamma >= g_rev, tau_turn + MU * (gamma - gamma_turn), -tau_turn - gt * (g_rev - gamma))
    tau = np.where(up, t1, t2)
    gp = gamma - tau / MU
    alpha = np.where(up, gp, 2 * gp_turn - gp) / math.sqrt(3)
    return tau, alpha


def perzyna_uniaxial_closed_form(t: np.ndarray, rate: float, h: float, eta: float) -> np.ndarray:
    """sigma_zz(t) of uniaxial stress at d(eps_zz)/dt = rate, Perzyna (thesis 1.32).

    Uniaxial: |dev sigma| = sqrt(2/3) sigma, so 1.32 gives d(eps_p,zz)/dt = (2/(3 eta)) (sigma - Y - H eps_p)_+.
    With x = sigma - Y - H eps_p: dx/dt = E rate - x / tau, tau = 3 eta / (2 (E + H)), x(t0) = 0 at the yield
    time t0 = Y / (E rate): x = E rate tau (1 - exp(-(t - t0)/tau)); sigma = E (rate t - eps_p). Steady state
    for H = 0: sigma -> Y + (3/2) eta rate.
    """
    tau = 1.5 * eta / (YOUNG + h)
    t0 = YIELD / (YOUNG * rate)
    s = np.maximum(t - t0, 0.0)
    x_ss = YOUNG * rate * tau
    ep = 2.0 / (3.0 * eta) * x_ss * (s - tau * (-np.expm1(-s / tau)))
    return YOUNG * (rate * t - ep)


def perzyna_shear_closed_form(t: np.ndarray, rate: float, h: float, eta: float) -> np.ndarray:
    """tau_rz(t) at d(e_rz)/dt = rate (tensor shear strain), Perzyna (thesis 1.32).

    Pure shear: (sigma - P_K sigma)_rz = tau - (Y + H alpha)/sqrt(3), so d(eps_p,rz)/dt = y / eta with
    y = tau - (Y + H alpha)/sqrt(3), alpha = (2/sqrt(3)) eps_p,rz: dy/dt = 2 mu rate - y / tau_s,
    tau_s = eta / (2 mu + 2H/3). Steady state for H = 0: tau -> Y/sqrt(3) + eta rate.
    """
    tau_s = eta / (2 * MU + 2 * h / 3)
    t0 = YIELD / (math.sqrt(3) * 2 * MU * rate)
    s = np.maximum(t - t0, 0.0)
    y_ss = 2 * MU * rate * tau_s
    ep = y_ss / eta * (s - tau_s * (-np.expm1(-s / tau_s)))
    return 2 * MU * (rate * t - ep)


# --- conventions ---------------------------------------------------------------------------------------------

def test_mandel_round_trip_and_double_contraction():
    rng = np.random.default_rng(0)
    sig, eps = rng.normal(size=(5, 4)), rng.normal(size=(5, 4))

    def full(t):  # 3x3 tensor in the (r, z, theta) basis
        z = np.zeros(len(t))
        return np.stack([np.stack([t[:, 0], t[:, 3], z], -1), np.stack([t[:, 3], t[:, 1], z], -1),
                         np.stack([z, z, t[:, 2]], -1)], -2)

    # Identities up to a few ulp of O(1) numbers.
    np.testing.assert_allclose(j2.from_mandel(j2.to_mandel(sig)), sig, rtol=1e-15)
    np.testing.assert_allclose(np.einsum("ni,ni->n", j2.to_mandel(sig), j2.to_mandel(eps)),
                               np.einsum("nij,nij->n", full(sig), full(eps)), rtol=1e-13, atol=1e-14)


def test_material_from_youngs_and_elastic_tangent():
    m = j2.J2Material.from_youngs(YOUNG, NU, YIELD)
    assert m.lame_lambda == pytest.approx(LAMBDA, rel=1e-13)  # round trip: round-off only
    assert m.lame_mu == pytest.approx(MU, rel=1e-13)
    c = j2.elastic_tangent(material())
    # Uniaxial stress compliance: C^-1 e_zz = (-nu, 1, -nu, 0) / E; exact up to the 4x4 solve's round-off.
    np.testing.assert_allclose(np.linalg.solve(c, [0, 1, 0, 0]), np.array([-NU, 1, -NU, 0]) / YOUNG,
                               rtol=1e-13, atol=1e-28)
    with pytest.raises(ValueError):
        j2.J2Material(LAMBDA, MU, -1.0)
    with pytest.raises(ValueError):
        j2.update(np.zeros((1, 4)), np.zeros((1, 4)), np.zeros(1), material(eta=1e5), dt=0.0)


# --- rate independent closed forms -----------------------------------------------------------------------------

@pytest.mark.parametrize("h", HARDENINGS)
def test_uniaxial_cycle_rate_independent(h):
    # Up to 4 yield strains and back to -4 in steps that straddle the yield points (not on them).
    eps_turn = 4 * EPS_Y
    path = np.concatenate([np.linspace(0, eps_turn, 38), np.linspace(eps_turn, -eps_turn, 60)[1:]])
    sig, alpha, ep = drive_uniaxial(material(h), path, dt=0.0)
    sig_cf, alpha_cf = uniaxial_cycle_closed_form(path, np.arange(len(path)) >= 38, eps_turn, h)
    # With a constant flow direction per branch the radial return is exact, so only the Newton tolerance
    # (1e-11 Y on the lateral stresses) and round-off remain: 1e-9 Y, 1e-9 eps_y.
    np.testing.assert_allclose(sig, sig_cf, rtol=0, atol=1e-9 * YIELD)
    np.testing.assert_allclose(alpha, alpha_cf, rtol=0, atol=1e-9 * EPS_Y)
    assert alpha[-1] > 2 * EPS_Y  # the path did go plastic both ways (the test can see hardening)
    # Uniaxial plastic strain is eps_p,zz (-1/2, 1, -1/2, 0): deviatoric with the lateral halves.
    np.testing.assert_allclose(ep[:, 0], -0.5 * ep[:, 1], rtol=0, atol=1e-12 * EPS_Y)
    if h == 0.0:
        assert np.max(np.abs(sig)) == pytest.approx(YIELD, rel=1e-10)  # plateau at Y


@pytest.mark.parametrize("h", HARDENINGS)
def test_pure_shear_cycle_rate_independent(h):
    g_y = YIELD / (math.sqrt(3) * MU)
    g_turn = 5 * g_y
    gamma = np.concatenate([np.linspace(0, g_turn, 44), np.linspace(g_turn, -g_turn, 71)[1:]])
    tau, alpha = drive_shear(material(h), gamma / 2, dt=0.0)
    tau_cf, alpha_cf = shear_cycle_closed_form(gamma, np.arange(len(gamma)) >= 44, g_turn, h)
    # Exact return (constant flow direction per branch): round-off only, ~1e-15 Y per step.
    np.testing.assert_allclose(tau, tau_cf, rtol=0, atol=1e-12 * YIELD)
    np.testing.assert_allclose(alpha, alpha_cf, rtol=0, atol=1e-12 * g_y)
    if h == 0.0:
        assert np.max(np.abs(tau)) == pytest.approx(YIELD / math.sqrt(3), rel=1e-13)


def test_single_large_step_equals_stepped_path():
    """Proportional shear loading: one step to 10 yield strains gives the stepped result (rate independent)."""
    h = 20e9
    e_end = 10 * YIELD / (2 * math.sqrt(3) * MU)
    tau_stepped, _ = drive_shear(material(h), np.linspace(0, e_end, 50), 0.0)
    tau_one, _ = drive_shear(material(h), np.array([0.0, e_end]), 0.0)
    assert tau_one[-1] == pytest.approx(tau_stepped[-1], rel=1e-13)  # round-off over 50 steps


@pytest.mark.parametrize("h", HARDENINGS)
def test_hydrostatic_never_yields(h):
    e = np.array([-0.5, -0.1, -1e-3, 1e-3, 0.1, 0.5])  # up to 40 times the yield strain, either sign
    eps = e[:, None] * j2.IDENTITY
    r = j2.update(eps, np.zeros((6, 4)), np.zeros(6), material(h))
    assert not r.plastic.any()
    assert np.all(r.eps_p == 0.0) and np.all(r.alpha == 0.0)
    kappa = LAMBDA + 2 * MU / 3
    np.testing.assert_allclose(r.stress, 3 * kappa * eps, rtol=1e-14)  # Hooke's law, round-off only
    # Pressure insensitivity of a plastic state: adding a hydrostatic strain changes only the mean stress.
    eps2, ep2, al2 = random_states(200, seed=3, h=h)
    r0 = j2.update(eps2, ep2, al2, material(h))
    r1 = j2.update(eps2 + 0.01 * j2.IDENTITY, ep2, al2, material(h))
    assert np.array_equal(r0.plastic, r1.plastic) and r0.plastic.any()
    # Deviators agree to the round-off of subtracting the added mean strain (1e-2 vs eps ~ 1e-2): 1e-13.
    np.testing.assert_allclose(r1.eps_p, r0.eps_p, rtol=0, atol=1e-13)
    np.testing.assert_allclose(r1.stress - r0.stress, np.outer(np.ones(200), 3 * kappa * 0.01 * j2.IDENTITY),
                               rtol=0, atol=1e-12 * 3 * kappa * 0.01)


# --- Perzyna ---------------------------------------------------------------------------------------------------

RATE = 1e4  # 1/s, an impact strain rate; with eta 1e4-1e6 Pa s the overstress 1.5 eta rate is 0.075-7.5 Y


@pytest.mark.parametrize("h", HARDENINGS)
@pytest.mark.parametrize("eta", VISCOSITIES[1:])
def test_perzyna_uniaxial_constant_rate_first_order(h, eta):
    t0 = YIELD / (YOUNG * RATE)
    t_end = 4 * t0
    errors = []
    for n in (128, 256, 512):
        t = np.linspace(0, t_end, n + 1)
        sig, _, _ = drive_uniaxial(material(h, eta), RATE * t, dt=t[1] - t[0])
        errors.append(np.max(np.abs(sig - perzyna_uniaxial_closed_form(t, RATE, h, eta))))
    scale = 1.5 * eta * RATE  # the steady overstress
    order = math.log2(errors[-2] / errors[-1])
    # Backward Euler is first order: halving dt halves the error, asymptotically. At 256-512 steps the
    # observed order is 0.94-1.0 for these relaxation times (0.07-7 of t0); 0.8-1.2 excludes order 0 or 2.
    assert 0.8 < order < 1.2, (errors, order)
    # ... and small against the overstress: 0.02 of it at worst (eta = 1e4, dt = 0.1 relaxation time).
    assert errors[-1] < 0.05 * scale + 1e-3 * YIELD, errors


@pytest.mark.parametrize("h", HARDENINGS)
@pytest.mark.parametrize("eta", VISCOSITIES[1:])
def test_perzyna_shear_constant_rate_first_order(h, eta):
    t0 = YIELD / (math.sqrt(3) * 2 * MU * RATE)
    t_end = 4 * t0
    errors = []
    for n in (128, 256, 512):
        t = np.linspace(0, t_end, n + 1)
        tau, _ = drive_shear(material(h, eta), RATE * t, dt=t[1] - t[0])
        errors.append(np.max(np.abs(tau - perzyna_shear_closed_form(t, RATE, h, eta))))
    order = math.log2(errors[-2] / errors[-1])
    assert 0.8 < order < 1.2, (errors, order)  # first order, as in the uniaxial test
    assert errors[-1] < 0.05 * eta * RATE + 1e-3 * YIELD, errors


@pytest.mark.parametrize("eta", [1e3, 1e4, 1e5])
def test_perzyna_steady_overstress(eta):
    """H = 0, long after yield: sigma = Y + 3/2 eta rate, tau = Y/sqrt(3) + eta rate."""
    relax = max(1.5 * eta / YOUNG, eta / (2 * MU))  # relaxation times of the uniaxial and shear ODEs
    t_end = YIELD / (YOUNG * RATE) + 60 * relax
    t = np.linspace(0, t_end, 2001)
    sig, _, _ = drive_uniaxial(material(0.0, eta), RATE * t, dt=t[1] - t[0])
    tau, _ = drive_shear(material(0.0, eta), RATE * t, dt=t[1] - t[0])
    # Backward Euler keeps the exact steady state of this linear ODE; its transient decays by 1/(1 + dt/relax)
    # per step, below exp(-55) after 60 relaxation times at dt < relax/25: round-off only, 1e-10 of the stress.
    assert sig[-1] == pytest.approx(YIELD + 1.5 * eta * RATE, rel=1e-10)
    assert tau[-1] == pytest.approx(YIELD / math.sqrt(3) + eta * RATE, rel=1e-10)


@pytest.mark.parametrize("h", HARDENINGS)
def test_backward_euler_of_thesis_law(h):
    """d eps_p = dt (sigma - P_K sigma) / eta at the end of the step, with the thesis's P_K (eq. 1.37)."""
    eta, dt = 1e5, 2e-8
    eps, ep, al = random_states(60, seed=5, h=h)
    r = j2.update(eps, ep, al, material(h, eta), dt)
    assert r.plastic.sum() > 20
    sig = j2.from_mandel(r.stress)
    proj = np.array([perzyna.project_von_mises(sig[i], YIELD + h * r.alpha[i]) for i in range(60)])
    rhs = dt / eta * j2.to_mandel(sig - proj)
    # The difference sigma - P_K sigma cancels the mean and radius: round-off 1e-16 |sigma| relative to the
    # overstress; 1e-11 of |sigma| dt / eta covers it.
    atol = 1e-11 * np.max(np.abs(r.stress)) * dt / eta
    np.testing.assert_allclose(r.eps_p - ep, rhs, rtol=0, atol=atol)


def test_large_viscosity_limit_is_thesis_estimate():
    """eta/dt >> 2 mu: d eps_p -> dt (sigma_tr - P_K sigma_tr)/eta, the thesis's a-posteriori estimate on the
    elastic stress (sec. 4.3), with relative deficit D0 / (D0 + eta/dt), D0 = 2 mu + 2H/3."""
    eps, ep, al = random_states(40, seed=6)
    sig_tr = j2.from_mandel(j2.update(eps, ep, al, j2.J2Material(LAMBDA, MU, 1e30)).stress)  # never yields
    estimate_per_dt_over_eta = j2.to_mandel(sig_tr - perzyna.project_von_mises(sig_tr, YIELD))
    dt = 1e-8
    rel = []
    for eta in (1e3, 1e5, 1e7):  # eta/dt = 1e11, 1e13, 1e15 Pa against D0 = 2 mu = 1.6e11 Pa
        r = j2.update(eps, ep, np.zeros(40), material(0.0, eta), dt)
        assert r.plastic.sum() > 10
        est = dt / eta * estimate_per_dt_over_eta
        rel.append(np.max(np.abs(r.eps_p - ep - est)) / np.max(np.abs(est)))
        d0 = 2 * MU
        # The deficit is exactly D0/(D0 + eta/dt) (same direction, one scalar factor); the relative
        # deficit is computed from a difference, 1e-16 / 1.6e-4 at worst: 1e-9.
        assert rel[-1] == pytest.approx(d0 / (d0 + eta / dt), rel=1e-9)
    assert rel[0] > rel[1] > rel[2] and rel[2] < 2e-4  # first order in D0 dt / eta


def test_rate_independent_limit():
    eps, ep, al = random_states(100, seed=7, h=20e9)
    ref = j2.update(eps, ep, al, material(20e9, 0.0))
    dt = 1e-8
    diffs = []
    for eta in (1e0, 1e-1, 1e-2):  # eta/dt = 1e8..1e6 Pa, against D0 ~ 1.8e11 Pa
        r = j2.update(eps, ep, al, material(20e9, eta), dt)
        assert np.array_equal(r.plastic, ref.plastic)
        diffs.append(np.max(np.abs(r.stress - ref.stress)))
    # The difference is linear in eta to first order: eta / dt / D0 ~ 5e-4 at the largest, so successive
    # ratios are 10 to within 0.1 %; 1 % tolerance.
    assert diffs[0] / diffs[1] == pytest.approx(10, rel=1e-2)
    assert diffs[1] / diffs[2] == pytest.approx(10, rel=1e-2)
    # Exactly: |d sigma| = 2 mu dgamma_0 (eta/dt) / (D0 + eta/dt) along n, bounded by 2 mu dgamma_0 eta/(dt D0).
    d0 = 2 * MU + 2 * 20e9 / 3
    assert diffs[2] <= 2 * MU * np.max(ref.dgamma) * 1e-2 / dt / d0 * (1 + 1e-6)


# --- tangent, potential, invariants ------------------------------------------------------------------------------

MATERIALS = [(0.0, 0.0), (20e9, 0.0), (0.0, 1e5), (20e9, 1e5)]
DT = 2e-8  # s: eta/dt = 5e12 Pa for eta = 1e5, against 2 mu = 1.6e11 Pa


def fd_states(h: float, eta: float, n: int, seed: int):
    """Random states, keeping the points whose trial stress is at least 1e-3 R away from the yield surface,
    so that a strain perturbation of 1e-8 (|d s_tr| < 4e3 Pa vs 1e-3 R > 1.6e6 Pa) does not cross it."""
    eps, ep, al = random_states(n, seed, scale=2.0, h=h)
    radius = math.sqrt(2 / 3) * (YIELD + h * al)
    trial = j2.update(eps, ep, al, j2.J2Material(LAMBDA, MU, 1e30), DT).stress  # a material that never yields
    dev_norm = np.linalg.norm(trial @ j2.P_DEV, axis=1)
    keep = np.abs(dev_norm - radius) > 1e-3 * radius
    return eps[keep], ep[keep], al[keep]


def central_difference_tangent(eps, ep, al, mat, step: float = 1e-8):
    """d sigma / d eps (N, m, m) of the return map by central differences of each Mandel strain component
    (step in strain; the yield strain is 1.2e-2)."""
    m = eps.shape[1]
    fd = np.empty((eps.shape[0], m, m))
    for j in range(m):
        d = np.zeros(m)
        d[j] = step
        fd[:, :, j] = (j2.update(eps + d, ep, al, mat, DT).stress - j2.update(eps - d, ep, al, mat, DT).stress) / (
            2 * step)
    return fd


@pytest.mark.parametrize("h,eta", MATERIALS)
@pytest.mark.parametrize("subset", [0.0, 2.0])  # both code paths: all points with masks / gathered subset
def test_consistent_tangent_finite_differences(h, eta, subset, monkeypatch):
    monkeypatch.setattr(j2, "SUBSET_FRACTION", subset)
    eps, ep, al = fd_states(h, eta, 400, seed=11)
    mat = material(h, eta)
    r = j2.update(eps, ep, al, mat, DT)
    assert 50 < r.plastic.sum() < len(eps) - 50  # both kinds of point
    fd = central_difference_tangent(eps, ep, al, mat)
    c_norm = np.linalg.norm(j2.elastic_tangent(mat))
    err = np.max(np.abs(fd - r.tangent)) / c_norm
    # Central differences: round-off 1e-16 |sigma| / step ~ 1e-10 |C|, truncation step^2 |d3 sigma| ~ 1e-12 |C|;
    # 1e-7 leaves margin and is 1e4 below a wrong term (the continuum tangent differs by beta_t ~ 0.1-1).
    assert err < 1e-7, err
    elastic = ~r.plastic
    assert np.all(r.tangent[elastic] == j2.elastic_tangent(mat))  # bit for bit: the constant C
    assert np.all(r.tangent == r.tangent.transpose(0, 2, 1))  # symmetric by construction, bit for bit
    assert np.max(np.abs(r.tangent[r.plastic] - j2.elastic_tangent(mat))) > 1e-3 * c_norm  # FD can tell


def test_code_paths_agree(monkeypatch):
    eps, ep, al = random_states(300, seed=12, h=20e9)
    results = []
    for subset in (0.0, 2.0):
        monkeypatch.setattr(j2, "SUBSET_FRACTION", subset)
        results.append(j2.update(eps, ep, al, material(20e9, 1e5), DT))
    a, b = results
    for name in ("stress", "eps_p", "alpha", "dgamma", "normal", "beta_t", "beta_n", "tangent", "omega"):
        # Same floating point operations in the same order: equal to the last bit.
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    buf = np.full((300, 4, 4), np.nan)
    c = j2.update(eps, ep, al, material(20e9, 1e5), DT, tangent_out=buf)
    assert c.tangent is buf and np.array_equal(buf, a.tangent)


@pytest.mark.parametrize("h,eta", MATERIALS)
def test_incremental_potential(h, eta):
    eps, ep, al = fd_states(h, eta, 300, seed=13)
    mat = material(h, eta)
    r = j2.update(eps, ep, al, mat, DT)
    step = 1e-8
    grad = np.empty_like(eps)
    for j in range(4):
        d = np.zeros(4)
        d[j] = step
        grad[:, j] = (j2.update(eps + d, ep, al, mat, DT).omega - j2.update(eps - d, ep, al, mat, DT).omega) / (
            2 * step)
    # omega ~ |sigma| |eps| ~ 1e8 J/m^3: round-off 1e-16 omega / step ~ 1 Pa, truncation ~ step^2 |d C| tiny;
    # 1e-7 of max |sigma| (~ 1e2 Pa) leaves margin. A psi or dissipation term off by a factor shows at 1e-2.
    err = np.max(np.abs(grad - r.stress)) / np.max(np.abs(r.stress))
    assert err < 1e-7, err
    # psi is 1/2 (eps - eps_p) . sigma with the new plastic strain (round-off only).
    np.testing.assert_allclose(r.psi, 0.5 * np.einsum("ni,ni->n", eps - r.eps_p, r.stress), rtol=1e-12)
    np.testing.assert_allclose(r.hardening_energy, 0.5 * h * r.alpha**2, rtol=1e-15)
    # Convexity: the tangent (Hessian of omega) is positive semi-definite, and omega is midpoint convex.
    eig = np.linalg.eigvalsh(r.tangent)
    assert eig.min() > -1e-12 * eig.max()  # zero eigenvalue for perfect plasticity, up to round-off
    other = np.roll(eps, 1, axis=0)
    mid = j2.update(0.5 * (eps + other), ep, al, mat, DT).omega
    ends = 0.5 * (r.omega + j2.update(other, ep, al, mat, DT).omega)
    assert np.all(mid <= ends + 1e-12 * np.abs(ends))


@pytest.mark.parametrize("h,eta", MATERIALS)
def test_invariants(h, eta):
    eps, ep, al = random_states(500, seed=17, h=h)
    mat = material(h, eta)
    r = j2.update(eps, ep, al, mat, DT)
    assert r.plastic.sum() > 100
    p = r.plastic
    # Plastic strain stays deviatoric: trace at round-off of its entries (~1e-16 * 1e-2).
    assert np.max(np.abs(r.eps_p[:, :3].sum(axis=1))) < 1e-15 * np.max(np.abs(r.eps_p)) * 10
    # On the yield surface (rate independent), or above it by the Perzyna overstress sqrt(3/2) eta dgamma / dt.
    over = j2.yield_function(r.stress, r.alpha, mat)
    expected = math.sqrt(1.5) * eta / DT * r.dgamma[p]
    # von_mises recomputes the deviator from the full stress: round-off ~1e-16 |sigma| ~ 1e-5 Pa times a few.
    np.testing.assert_allclose(over[p], expected, rtol=0, atol=1e-13 * np.max(np.abs(r.stress)))
    assert np.all(over[~p] <= 1e-13 * np.max(np.abs(r.stress)))
    # alpha increment and flow direction.
    # (alpha ~ 2e-2 has an ulp of 3.5e-18, which the difference alpha - alpha_old carries: atol 1e-16.)
    np.testing.assert_allclose(r.alpha - al, math.sqrt(2 / 3) * np.linalg.norm(r.eps_p - ep, axis=1),
                               rtol=1e-13, atol=1e-16)
    # Dissipation: s_new . d eps_p = |dev s_new| dgamma >= 0.
    work = np.einsum("ni,ni->n", r.stress, r.eps_p - ep)
    assert np.all(work >= 0.0) and np.all(work[p] > 0.0)


@pytest.mark.parametrize("h,eta", MATERIALS)
def test_rotation_in_rz_plane(h, eta):
    """Isotropy: rotating (rr, zz, rz) by an angle about the theta axis commutes with the update."""
    eps, ep, al = random_states(200, seed=19, h=h)
    mat = material(h, eta)

    def rotate(m, phi):
        t = j2.from_mandel(m)
        c, s = math.cos(phi), math.sin(phi)
        q = np.array([[c, -s], [s, c]])
        a = np.stack([np.stack([t[:, 0], t[:, 3]], -1), np.stack([t[:, 3], t[:, 1]], -1)], -2)
        b = q @ a @ q.T
        return j2.to_mandel(np.stack([b[:, 0, 0], b[:, 1, 1], t[:, 2], b[:, 0, 1]], -1))

    phi = 0.7
    rot = rotate(np.eye(4), phi).T  # Mandel rotation matrix: columns are rotated basis vectors
    np.testing.assert_allclose(rot @ rot.T, np.eye(4), atol=1e-15)  # orthogonal in Mandel form
    r0 = j2.update(eps, ep, al, mat, DT)
    r1 = j2.update(rotate(eps, phi), rotate(ep, phi), al, mat, DT)
    assert np.array_equal(r0.plastic, r1.plastic)
    s_scale = np.max(np.abs(r0.stress))
    # Rounding in the rotation and the update: a few ulp of the largest entries.
    np.testing.assert_allclose(r1.stress, rotate(r0.stress, phi), rtol=0, atol=1e-14 * s_scale)
    np.testing.assert_allclose(r1.eps_p, rotate(r0.eps_p, phi), rtol=0, atol=1e-14 * np.max(np.abs(r0.eps_p)))
    np.testing.assert_allclose(r1.alpha, r0.alpha, rtol=1e-13)
    np.testing.assert_allclose(r1.tangent, rot @ r0.tangent @ rot.T, rtol=0,
                               atol=1e-13 * np.linalg.norm(j2.elastic_tangent(mat)))


@pytest.mark.parametrize("h,eta", MATERIALS)
def test_trapezoidal_energy_ledger(h, eta):
    """1/2 (s0 + s1) . (e1 - e0) = psi1 - psi0 + plastic_work_increment, step by step (the identity that closes
    the lead's energy balance), along random paths with elastic and plastic steps."""
    n, steps = 100, 30
    rng = np.random.default_rng(23)
    eps_y = YIELD / (2 * MU)
    mat = material(h, eta)
    eps = np.zeros((n, 4))
    ep, al = np.zeros((n, 4)), np.zeros(n)
    s_old, psi_old = np.zeros((n, 4)), np.zeros(n)
    n_plastic = 0
    for _ in range(steps):
        eps_new = eps + rng.normal(size=(n, 4)) * 0.4 * eps_y
        r = j2.update(eps_new, ep, al, mat, DT)
        n_plastic += r.plastic.sum()
        lhs = 0.5 * np.einsum("ni,ni->n", s_old + r.stress, eps_new - eps)
        rhs = r.psi - psi_old + j2.plastic_work_increment(s_old, r.stress, ep, r.eps_p)
        # Each term ~ |sigma| |eps| ~ 1e8 J/m^3; cancellation in psi1 - psi0 leaves ~1e-16 of that: 1e-12 margin.
        scale = np.max(np.abs(r.stress)) * np.max(np.abs(eps_new))
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-12 * scale)
        eps, ep, al, s_old, psi_old = eps_new, r.eps_p, r.alpha, r.stress, r.psi
    assert n_plastic > n * steps // 10  # plastic steps were exercised


# --- the 3D (Mandel 6-vector) return map ---------------------------------------------------------------------------


def random_states_3d(n: int, seed: int, scale: float = 3.0):
    """Random 3D strains (xx, yy, zz, sqrt2 yz, sqrt2 xz, sqrt2 xy) up to `scale` shear yield strains,
    deviatoric old plastic strains and alpha_old >= 0."""
    rng = np.random.default_rng(seed)
    eps_y = YIELD / (2 * MU)
    eps = rng.normal(size=(n, 6)) * eps_y * rng.uniform(0.1, scale, size=(n, 1))
    ep = rng.normal(size=(n, 6)) * 0.5 * eps_y
    ep[:, :3] -= ep[:, :3].mean(axis=1, keepdims=True)
    return eps, ep, rng.uniform(0.0, 0.01, size=n)


def _embed(m4: np.ndarray) -> np.ndarray:
    """An axisymmetric Mandel 4-vector (rr, zz, tt, rz) as the 3D one on the meridian plane y = 0, x = r:
    xx = rr, yy = tt, zz = zz, xz = rz, yz = xy = 0."""
    out = np.zeros((m4.shape[0], 6))
    out[:, 0], out[:, 1], out[:, 2], out[:, 4] = m4[:, 0], m4[:, 2], m4[:, 1], m4[:, 3]
    return out


@pytest.mark.parametrize("h,eta", MATERIALS)
def test_the_3d_return_map_is_the_axisymmetric_one_on_the_meridian_plane(h, eta):
    """The same tensors written as 4- and 6-vectors give the same stress, plastic strain and alpha: the return
    map works in invariants, not in a layout. Same operations up to the order of a sum: 1e-15 relative."""
    eps, ep, al = random_states(300, seed=21, scale=2.0, h=h)
    ep[:, :3] -= ep[:, :3].mean(axis=1, keepdims=True)  # deviatoric, as the update keeps it
    mat = material(h, eta)
    r4 = j2.update(eps, ep, al, mat, DT)
    r6 = j2.update(_embed(eps), _embed(ep), al, mat, DT)
    assert 20 < r4.plastic.sum() < 290 and np.array_equal(r4.plastic, r6.plastic)  # both kinds of point
    scale = np.abs(r4.stress).max()
    np.testing.assert_allclose(r6.stress, _embed(r4.stress), rtol=0, atol=1e-15 * scale)
    np.testing.assert_allclose(r6.eps_p, _embed(r4.eps_p), rtol=0, atol=1e-15 * np.abs(r4.eps_p).max())
    np.testing.assert_allclose(r6.alpha, r4.alpha, rtol=1e-14, atol=0)
    np.testing.assert_allclose(r6.omega, r4.omega, rtol=1e-13)
    np.testing.assert_allclose(j2.von_mises(r6.stress), j2.von_mises(r4.stress), rtol=1e-13)


def _rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _tensors(m6: np.ndarray) -> np.ndarray:
    """(N, 3, 3) tensors of Mandel 6-vectors."""
    t = j2.from_mandel(m6)
    xx, yy, zz, yz, xz, xy = t.T
    return np.stack([np.stack([xx, xy, xz], -1), np.stack([xy, yy, yz], -1), np.stack([xz, yz, zz], -1)], -2)


def _mandel6(t: np.ndarray) -> np.ndarray:
    return j2.to_mandel(np.stack([t[:, 0, 0], t[:, 1, 1], t[:, 2, 2], t[:, 1, 2], t[:, 0, 2], t[:, 0, 1]], -1))


def test_the_3d_return_map_is_objective():
    """Isotropy: rotating the strain and the old plastic strain by Q rotates the stress, sigma(Q e Q^T) =
    Q sigma(e) Q^T, and keeps alpha (1e-13 of the stress scale: round-off of the rotations)."""
    eps, ep, al = random_states_3d(300, seed=22, scale=0.5)
    mat = material(20e9, 1e5)
    q = _rotation(5)
    rot = lambda m6: _mandel6(q @ _tensors(m6) @ q.T)  # noqa: E731
    a = j2.update(eps, ep, al, mat, DT)
    b = j2.update(rot(eps), rot(ep), al, mat, DT)
    assert 20 < a.plastic.sum() < 290
    np.testing.assert_allclose(b.stress, rot(a.stress), rtol=0, atol=1e-13 * np.abs(a.stress).max())
    np.testing.assert_allclose(b.alpha, a.alpha, rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("h,eta", MATERIALS)
def test_the_3d_consistent_tangent_is_the_derivative_of_the_stress(h, eta):
    """Central differences of the 6-vector stress (step 1e-8 strain, as the 4-vector test argues: round-off
    1e-10 |C|, truncation 1e-12 |C|), points kept 1e-3 R from the yield surface; 1e-7 of |C|."""
    eps, ep, al = random_states_3d(400, seed=23, scale=0.5)
    radius = math.sqrt(2 / 3) * (YIELD + h * al)
    trial = j2.update(eps, ep, al, j2.J2Material(LAMBDA, MU, 1e30), DT).stress
    keep = np.abs(np.linalg.norm(trial @ j2.deviatoric_projector(6), axis=1) - radius) > 1e-3 * radius
    eps, ep, al = eps[keep], ep[keep], al[keep]
    mat = material(h, eta)
    r = j2.update(eps, ep, al, mat, DT)
    assert r.tangent.shape == (len(eps), 6, 6) and 20 < r.plastic.sum() < len(eps) - 20  # both kinds
    fd = central_difference_tangent(eps, ep, al, mat)
    c = j2.elastic_tangent(mat, 6)
    assert np.max(np.abs(fd - r.tangent)) / np.linalg.norm(c) < 1e-7
    assert np.all(r.tangent[~r.plastic] == c) and np.all(r.tangent == r.tangent.transpose(0, 2, 1))


def test_a_mandel_vector_of_another_length_is_refused():
    with pytest.raises(ValueError, match=r"\(N, 4\) or \(N, 6\)"):
        j2.update(np.zeros((3, 5)), np.zeros((3, 5)), np.zeros(3), material())
    with pytest.raises(ValueError, match="4 \\(axisymmetric\\) or 6 \\(3D\\)"):
        j2.elastic_tangent(material(), 5)
