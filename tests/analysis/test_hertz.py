"""Tests of impact_fenicsx.hertz against closed forms of Johnson, Contact Mechanics (sec. 3.4, 11.4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from impact_fenicsx.analysis import hertz

# Stresses are scaled by p0 and evaluated with a few dozen float operations on O(1) numbers, so closed
# forms must agree to a few ulp; 1e-14 (about 50 ulp) leaves room for that and nothing else.
EXACT = 1e-14
NUS = [0.0, 0.25, 0.3, 0.5]
# A physical scale (thesis case at maximum compression) besides the unit one, to catch a missing a or p0.
SCALES = [(1.0, 1.0), (5.566e-4, 8.178e9)]


@pytest.fixture(scope="module")
def thesis():
    return hertz.HertzImpact.thesis_case()


def test_lame_to_young_poisson_round_trip():
    e, nu = hertz.lame_to_young_poisson(121e9, 80.8e9)
    # Inverse relations; only rounding error, hence 1e-12.
    assert e / (2 * (1 + nu)) == pytest.approx(80.8e9, rel=1e-12)
    assert e * nu / ((1 + nu) * (1 - 2 * nu)) == pytest.approx(121e9, rel=1e-12)
    assert hertz.effective_modulus(e, nu) == pytest.approx(e / (1 - nu**2), rel=1e-15)


@pytest.mark.parametrize(
    ("key", "printed", "half_digit"),
    [
        # Tolerance: half a unit in the last printed digit of the value quoted in the brief.
        ("contact_time", 45.6e-6, 0.05e-6),
        ("max_contact_force", 5.31e3, 0.005e3),
        ("max_contact_radius", 0.557e-3, 0.0005e-3),
        ("max_indentation", 31.0e-6, 0.05e-6),
    ],
)
def test_thesis_case_impact_numbers(thesis, key, printed, half_digit):
    assert thesis.as_dict()[key] == pytest.approx(printed, abs=half_digit)


def test_as_dict_keys_and_pressure(thesis):
    d = thesis.as_dict()
    assert set(d) == {"contact_time", "max_contact_force", "max_contact_radius", "max_indentation",
                      "max_pressure"}
    # p0 = 2 a E*/(pi R) is the same Hertz relation written differently: rounding only.
    assert d["max_pressure"] == pytest.approx(2 * d["max_contact_radius"] * thesis.e_star
                                              / (math.pi * thesis.radius), rel=1e-12)


def test_contact_time_constant():
    # tau_c = 2 int_0^1 (1 - x^(5/2))^(-1/2) dx; x = 1 - w^2 removes the end singularity, the integrand
    # is then smooth and 60-point Gauss-Legendre converges to rounding, hence 1e-12.
    w, wt = np.polynomial.legendre.leggauss(60)
    w = 0.5 * (w + 1.0)
    tau_c = 2.0 * np.sum(0.5 * wt * 2.0 * w / np.sqrt(1.0 - (1.0 - w**2) ** 2.5))
    assert hertz.CONTACT_TIME_CONSTANT == pytest.approx(tau_c, rel=1e-12)


def test_contact_time_matches_johnson_rounded_form(thesis):
    m, r, e, v = thesis.mass, thesis.radius, thesis.e_star, thesis.speed
    # 2.868 is the exact 2.86827 rounded to 4 digits: relative rounding error 1e-4, bound 2e-4.
    assert thesis.contact_time == pytest.approx(2.868 * (m**2 / (r * e**2 * v)) ** 0.2, rel=2e-4)


@pytest.mark.parametrize("v2", [0.1, 0.5, 4.0, 10.0])
def test_speed_scaling(v2):
    base = hertz.HertzImpact.thesis_case(speed=2.0)
    other = hertz.HertzImpact.thesis_case(speed=v2)
    # Pure power laws of the closed forms: rounding only, hence 1e-12.
    assert other.max_indentation / base.max_indentation == pytest.approx((v2 / 2.0) ** 0.8, rel=1e-12)
    assert other.contact_time / base.contact_time == pytest.approx((v2 / 2.0) ** -0.2, rel=1e-12)


def test_force_time_history(thesis):
    tc = thesis.contact_time
    t = np.linspace(0.0, tc, 100_001)  # odd count: t_c/2 is a grid point
    f = thesis.force_time_history(t)
    assert f.shape == t.shape
    # The peak is F_max (delta/delta_max)^(3/2) at the RK4 turning point; RK4 with 20000 steps per
    # half has an error far below 1e-6, which is the bound.
    assert f.max() == pytest.approx(thesis.max_contact_force, rel=1e-6)
    assert np.argmax(f) == 50_000
    # Elastic rebound reverses the momentum: impulse 2 m v. Trapezoid error at 1e5 steps ~1e-9; 1e-4
    # is the tolerance asked for.
    assert np.trapezoid(f, t) == pytest.approx(2 * thesis.mass * thesis.speed, rel=1e-4)
    after = thesis.force_time_history(np.array([-1e-9, tc * (1 + 1e-9), 2 * tc, 1.0]))
    assert np.all(after == 0.0)
    assert f[0] == 0.0 and f[-1] == 0.0
    # Symmetric loading/unloading (mirror construction): exact up to interpolation rounding.
    np.testing.assert_allclose(f, f[::-1], rtol=0, atol=1e-9 * thesis.max_contact_force)


@pytest.mark.parametrize("force", [1.0, 100.0, 5306.65])
def test_static_contact_consistency(thesis, force):
    a, delta, p0 = hertz.static_contact(force, thesis.radius, thesis.e_star)
    # F = int_0^a p(r) 2 pi r dr; r = a sin(theta) makes the integrand smooth, 20-point Gauss-Legendre
    # is then exact to rounding, hence 1e-12.
    x, wt = np.polynomial.legendre.leggauss(20)
    theta = 0.25 * np.pi * (x + 1.0)
    r = a * np.sin(theta)
    integral = np.sum(0.25 * np.pi * wt * hertz.pressure(r, a, p0) * 2 * np.pi * r * a * np.cos(theta))
    assert integral == pytest.approx(force, rel=1e-12)
    # Rounding-only identities (1e-12): F = 4/3 E* sqrt(R) delta^(3/2) and the thesis forms 1.52, 1.54
    # with A = (1 - nu)/mu (rigid floor) and k = 1/R.
    assert thesis.stiffness * delta**1.5 == pytest.approx(force, rel=1e-12)
    mu = thesis.youngs_modulus / (2 * (1 + thesis.poisson_ratio))
    big_a, k = (1 - thesis.poisson_ratio) / mu, 1 / thesis.radius
    assert a**3 == pytest.approx(3 * force * big_a / (8 * k), rel=1e-12)
    assert p0 == pytest.approx(4 * k * a / (np.pi * big_a), rel=1e-12)


def test_pressure_profile():
    r = np.array([0.0, 0.6, 1.0, 1.5])
    # Closed form values, rounding only.
    np.testing.assert_allclose(hertz.pressure(r, 1.0, 2.0), [2.0, 1.6, 0.0, 0.0], rtol=0, atol=1e-15)


@pytest.mark.parametrize(("a", "p0"), SCALES)
@pytest.mark.parametrize("nu", NUS)
def test_surface_centre(nu, a, p0):
    srr, stt, szz, trz = hertz.stress_field(0.0, 0.0, a, p0, nu)
    assert srr == pytest.approx(-(1 + 2 * nu) / 2 * p0, abs=EXACT * p0)
    assert stt == pytest.approx(-(1 + 2 * nu) / 2 * p0, abs=EXACT * p0)
    assert szz == pytest.approx(-p0, abs=EXACT * p0)
    assert trz == pytest.approx(0.0, abs=EXACT * p0)


@pytest.mark.parametrize(("a", "p0"), SCALES)
@pytest.mark.parametrize("nu", NUS)
def test_contact_edge(nu, a, p0):
    srr, stt, szz, trz = hertz.stress_field(a, 0.0, a, p0, nu)
    assert srr == pytest.approx((1 - 2 * nu) / 3 * p0, abs=EXACT * p0)
    assert stt == pytest.approx(-(1 - 2 * nu) / 3 * p0, abs=EXACT * p0)
    assert szz == pytest.approx(0.0, abs=EXACT * p0)
    assert trz == pytest.approx(0.0, abs=EXACT * p0)


@pytest.mark.parametrize(("a", "p0"), SCALES)
@pytest.mark.parametrize("nu", NUS)
def test_surface_outside(nu, a, p0):
    r = a * np.array([1.0001, 1.2, 2.0, 5.0, 30.0])
    srr, stt, szz, trz = hertz.stress_field(r, 0.0, a, p0, nu)
    expected = (1 - 2 * nu) / 3 * p0 * a**2 / r**2
    np.testing.assert_allclose(srr, expected, rtol=0, atol=EXACT * p0)
    np.testing.assert_allclose(stt, -expected, rtol=0, atol=EXACT * p0)
    np.testing.assert_allclose(szz, 0.0, rtol=0, atol=EXACT * p0)
    np.testing.assert_allclose(trz, 0.0, rtol=0, atol=EXACT * p0)


@pytest.mark.parametrize("nu", NUS)
def test_surface_inside(nu):
    # Johnson's surface stresses inside the contact; this fixes the sign of the 2 nu term of sigma_tt.
    rho = np.array([0.1, 0.3, 0.7, 0.95, 0.999])
    srr, stt, szz, _ = hertz.stress_field(rho, 0.0, 1.0, 1.0, nu)
    c = np.sqrt(1 - rho**2)
    term = (1 - 2 * nu) / (3 * rho**2) * (1 - c**3)
    # The reference itself cancels 1 - c^3 at rho = 0.1: error ~ eps/rho^2 ~ 1e-14, bound 1e-12.
    np.testing.assert_allclose(srr, term - c, rtol=0, atol=1e-12)
    np.testing.assert_allclose(stt, -term - 2 * nu * c, rtol=0, atol=1e-12)
    np.testing.assert_allclose(szz, -c, rtol=0, atol=EXACT)


def _axis(z, nu):
    """Johnson eq. 3.46: stresses on the axis r = 0 in units of p0, z in units of a."""
    szz = -1.0 / (1.0 + z**2)
    srr = -((1 + nu) * (1 - z * np.arctan2(1.0, z)) - 0.5 / (1 + z**2))
    return srr, szz


@pytest.mark.parametrize("nu", NUS)
def test_axis(nu):
    z = np.concatenate([[0.0, 1e-12, 1e-6], np.linspace(0.01, 10.0, 1000)])
    srr, stt, szz, trz = hertz.stress_field(0.0, z, 1.0, 1.0, nu)
    ref_rr, ref_zz = _axis(z, nu)
    np.testing.assert_allclose(szz, ref_zz, rtol=0, atol=EXACT)
    np.testing.assert_allclose(srr, ref_rr, rtol=0, atol=EXACT)
    np.testing.assert_allclose(stt, ref_rr, rtol=0, atol=EXACT)
    assert np.all(trz == 0.0)


def test_max_shear_on_axis_nu_03():
    z = np.linspace(0.0, 3.0, 30_001)
    tau = hertz.max_shear(*hertz.stress_field(0.0, z, 1.0, 1.0, 0.3))
    i = np.argmax(tau)
    # Published to two digits (Johnson: 0.31 p0 at 0.48 a): half a unit in the last digit.
    assert tau[i] == pytest.approx(0.31, abs=0.005)
    assert z[i] == pytest.approx(0.48, abs=0.01)


@pytest.mark.parametrize("rho", [1e-8, 1e-6, 1e-4, 1e-3])
@pytest.mark.parametrize("nu", [0.3, 0.5])
def test_continuity_towards_axis(rho, nu):
    z = np.concatenate([[0.0], np.geomspace(1e-6, 10.0, 200)])
    near = hertz.stress_field(rho, z, 1.0, 1.0, nu)
    axis = hertz.stress_field(0.0, z, 1.0, 1.0, nu)
    # The field is smooth in r^2 near the axis (tau_rz odd in r), so the gap is O(rho^2) for the normal
    # stresses and O(rho) for tau_rz; a factor 2 covers the O(1) coefficients, 1e-14 the rounding.
    for k, (s_near, s_axis) in enumerate(zip(near, axis, strict=True)):
        bound = 2 * (rho if k == 3 else rho**2) + EXACT
        np.testing.assert_allclose(s_near, s_axis, rtol=0, atol=bound)


def test_no_nan_on_grid_with_axis_surface_and_edge():
    a = 5.566e-4
    r = np.unique(np.concatenate([np.linspace(0.0, 3 * a, 301), [a]]))
    z = np.linspace(0.0, 3 * a, 301)
    sig = hertz.stress_field(r[:, None], z[None, :], a, 8.178e9, 0.3)
    for s in sig:
        assert s.shape == (r.size, z.size)
        assert np.all(np.isfinite(s))
    assert np.all(np.isfinite(hertz.max_shear(*sig)))
    assert np.all(np.isfinite(hertz.von_mises(*sig)))


def _johnson_344(r, z, nu):
    """Johnson eq. 3.44 as printed with dimensional u (a = p0 = 1), at points off the axis and surface."""
    u = 0.5 * ((r**2 + z**2 - 1) + np.sqrt((r**2 + z**2 - 1) ** 2 + 4 * z**2))
    s = z / np.sqrt(u)
    at = np.sqrt(u) * np.arctan(1 / np.sqrt(u))
    srr = ((1 - 2 * nu) / 3 / r**2 * (1 - s**3) + s**3 * u / (u**2 + z**2)
           + s * ((1 - nu) * u / (1 + u) + (1 + nu) * at - 2))
    stt = -(1 - 2 * nu) / 3 / r**2 * (1 - s**3) - s * (2 * nu + (1 - nu) * u / (1 + u) - (1 + nu) * at)
    szz = -(s**3) * u / (u**2 + z**2)
    trz = -r * z**2 / (u**2 + z**2) * np.sqrt(u) / (1 + u)
    return srr, stt, szz, trz


@pytest.mark.parametrize("nu", [0.3, 0.5])
def test_matches_direct_formula_away_from_singular_lines(nu):
    rng = np.random.default_rng(1)
    r, z = rng.uniform(0.1, 3.0, 500), rng.uniform(0.1, 3.0, 500)
    # Well conditioned there (no 0/0, 1 - s^3 not small relative to r^2): rounding only, 1e-12.
    for got, ref in zip(hertz.stress_field(r, z, 1.0, 1.0, nu), _johnson_344(r, z, nu), strict=True):
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("nu", [0.0, 0.3, 0.5])
def test_equilibrium(nu):
    # div sigma = 0 in cylindrical coordinates, by central differences with step h: truncation
    # ~h^2 ~ 1e-10 and rounding ~eps/h ~ 1e-11 (in p0/a); 1e-7 is far above both and far below O(1).
    rng = np.random.default_rng(2)
    r, z = rng.uniform(0.05, 2.5, 200), rng.uniform(0.1, 2.5, 200)
    h = 1e-5

    def f(rr, zz):
        return hertz.stress_field(rr, zz, 1.0, 1.0, nu)

    srr, stt, _, trz = f(r, z)
    d_dr = [(p - m) / (2 * h) for p, m in zip(f(r + h, z), f(r - h, z), strict=True)]
    d_dz = [(p - m) / (2 * h) for p, m in zip(f(r, z + h), f(r, z - h), strict=True)]
    radial = d_dr[0] + d_dz[3] + (srr - stt) / r
    axial = d_dr[3] + d_dz[2] + trz / r
    np.testing.assert_allclose(radial, 0.0, rtol=0, atol=1e-7)
    np.testing.assert_allclose(axial, 0.0, rtol=0, atol=1e-7)


def test_max_shear_and_von_mises_against_eigenvalues():
    rng = np.random.default_rng(3)
    srr, stt, szz, trz = rng.normal(size=(4, 100)) * 1e9
    tensors = np.zeros((100, 3, 3))
    tensors[:, 0, 0], tensors[:, 1, 1], tensors[:, 2, 2] = srr, stt, szz
    tensors[:, 0, 2] = tensors[:, 2, 0] = trz
    ev = np.linalg.eigvalsh(tensors)
    # Two independent computations of the same quantity: rounding only, rel 1e-12 of the 1e9 scale.
    np.testing.assert_allclose(hertz.max_shear(srr, stt, szz, trz), 0.5 * (ev[:, 2] - ev[:, 0]),
                               rtol=0, atol=1e-3)
    vm = np.sqrt(0.5 * ((srr - stt) ** 2 + (stt - szz) ** 2 + (szz - srr) ** 2) + 3 * trz**2)
    np.testing.assert_allclose(hertz.von_mises(srr, stt, szz, trz), vm, rtol=1e-12)


def test_thesis_eq161_eq162(thesis):
    args = (thesis.radius, thesis.density, thesis.youngs_modulus, thesis.poisson_ratio, thesis.speed)
    tc = hertz.thesis_contact_time_eq161(*args)
    amax = hertz.thesis_contact_radius_eq162(*args)
    # The thesis prints 38 us and .7 mm: half a unit in the last printed digit.
    assert tc == pytest.approx(38e-6, abs=0.5e-6)
    assert amax == pytest.approx(0.7e-3, abs=0.05e-3)
    # Explanation (module docstring). Eq. 1.62 carries an extra pi inside the 1/5 power: exact ratio.
    assert amax / thesis.max_contact_radius == pytest.approx(math.pi**0.2, rel=1e-12)
    # Eq. 1.61 with v^(-1/5) is the Hertz form with 3.21 for 5.087 = 3.21 pi^(2/5) (to 0.25 %: 3.21 is
    # 3 digits, from the rounded 2.94), and the thesis value differs from it by v^(2/5) exactly.
    consistent = hertz.thesis_contact_time_eq161(*args, speed_exponent=-0.2)
    assert consistent * math.pi**0.4 == pytest.approx(thesis.contact_time, rel=3e-3)
    assert tc / consistent == pytest.approx(thesis.speed**0.4, rel=1e-12)


# -- two-body impact: the floor's modulus and two equal spheres ------------------------------------------------


def test_rigid_floor_defaults_unchanged(thesis):
    # None and inf both mean a rigid floor and give the same numbers as before (identical arithmetic).
    rigid = hertz.HertzImpact.thesis_case(floor_youngs_modulus=math.inf, floor_poisson_ratio=0.3)
    assert rigid.as_dict() == thesis.as_dict()
    assert thesis.e_star == hertz.effective_modulus(thesis.youngs_modulus, thesis.poisson_ratio)
    assert thesis.as_dict() == hertz.HertzCollision(thesis.radius, thesis.mass, thesis.e_star, 2.0).as_dict()


def test_floor_needs_both_constants():
    with pytest.raises(ValueError, match="floor_poisson_ratio"):
        hertz.HertzImpact(0.01, 7850.0, 210e9, 0.3, 2.0, floor_youngs_modulus=210e9)


@pytest.mark.parametrize(
    ("key", "printed", "half_digit"),
    [
        # The numbers for the thesis ball on a thick block of the same steel at 2 m/s; tolerance half a
        # unit in the last printed digit.
        ("contact_time", 60.2e-6, 0.05e-6),
        ("max_contact_force", 4.02e3, 0.005e3),
        ("max_contact_radius", 0.639e-3, 0.0005e-3),
    ],
)
def test_thesis_ball_on_steel_block(thesis, key, printed, half_digit):
    block = hertz.HertzImpact.thesis_case(floor_youngs_modulus=thesis.youngs_modulus,
                                          floor_poisson_ratio=thesis.poisson_ratio)
    assert block.as_dict()[key] == pytest.approx(printed, abs=half_digit)


def test_same_material_floor_halves_e_star(thesis):
    block = hertz.HertzImpact.thesis_case(floor_youngs_modulus=thesis.youngs_modulus,
                                          floor_poisson_ratio=thesis.poisson_ratio)
    # E* -> E*/2: t_c ~ E*^(-2/5), F ~ E*^(2/5), a ~ E*^(-1/5), delta ~ E*^(-2/5); power laws, rounding only.
    assert block.e_star == pytest.approx(thesis.e_star / 2, rel=1e-15)
    assert block.contact_time / thesis.contact_time == pytest.approx(2**0.4, rel=1e-12)
    assert block.max_contact_force / thesis.max_contact_force == pytest.approx(2**-0.4, rel=1e-12)
    assert block.max_contact_radius / thesis.max_contact_radius == pytest.approx(2**0.2, rel=1e-12)
    # The combined modulus is symmetric in the two bodies.
    assert hertz.combined_modulus(210e9, 0.3, 70e9, 0.22) == pytest.approx(
        hertz.combined_modulus(70e9, 0.22, 210e9, 0.3), rel=1e-15)


@pytest.mark.parametrize("speed", [0.5, 2.0, 7.0])
def test_equal_spheres_head_on_is_a_rigid_plane(thesis, speed):
    one = hertz.HertzImpact.thesis_case(speed=speed)
    pair = hertz.equal_spheres_head_on(one.radius, one.density, one.youngs_modulus, one.poisson_ratio, speed)
    # Symmetry: the mid-plane is a rigid frictionless plane for each sphere; same contact time, force, radius
    # and pressure, and twice the approach (both spheres deform). Rounding only, 1e-12.
    assert pair.radius == pytest.approx(one.radius / 2, rel=1e-15)
    assert pair.mass == pytest.approx(one.mass / 2, rel=1e-15)
    assert pair.speed == 2 * speed
    for key in ("contact_time", "max_contact_force", "max_contact_radius", "max_pressure"):
        assert pair.as_dict()[key] == pytest.approx(one.as_dict()[key], rel=1e-12)
    assert pair.max_indentation == pytest.approx(2 * one.max_indentation, rel=1e-12)
    t = np.linspace(0.0, one.contact_time, 1001)
    np.testing.assert_allclose(pair.force_time_history(t), one.force_time_history(t), rtol=1e-9,
                               atol=1e-9 * one.max_contact_force)  # interpolation in the same table


def test_two_spheres_with_a_flat_is_the_floor_case(thesis):
    # radius2 = inf: a flat of infinite mass; the same as HertzImpact with that floor (rounding only).
    flat = hertz.HertzCollision.two_spheres(thesis.radius, thesis.density, thesis.youngs_modulus,
                                            thesis.poisson_ratio, math.inf, 2700.0, 70e9, 0.33, 2.0)
    floor = hertz.HertzImpact.thesis_case(floor_youngs_modulus=70e9, floor_poisson_ratio=0.33)
    for key, value in floor.as_dict().items():
        assert flat.as_dict()[key] == pytest.approx(value, rel=1e-14)
    # Unequal spheres: effective radius and mass are the harmonic combinations (rounding only).
    pair = hertz.HertzCollision.two_spheres(0.01, 7850.0, 210e9, 0.3, 0.02, 2500.0, 70e9, 0.22, 3.0)
    m1, m2 = hertz.sphere_mass(0.01, 7850.0), hertz.sphere_mass(0.02, 2500.0)
    assert pair.radius == pytest.approx(0.01 * 0.02 / 0.03, rel=1e-15)
    assert pair.mass == pytest.approx(m1 * m2 / (m1 + m2), rel=1e-15)


@pytest.mark.parametrize("mass_ratio", [0.5, 1.0, 20.0])
def test_a_free_floor_enters_through_the_effective_mass(thesis, mass_ratio):
    """A floor of mass M free to move: the relative motion is a sphere of mass m M / (m + M) on a fixed flat
    (Johnson sec. 11.4), so t_c ~ m*^(2/5) and F_max ~ m*^(3/5) against the fixed floor; infinite M is it."""
    M = mass_ratio * thesis.mass
    free = hertz.HertzImpact.thesis_case(floor_mass=M)
    ratio = M / (thesis.mass + M)
    assert free.effective_mass == pytest.approx(thesis.mass * ratio, rel=1e-15)
    assert free.contact_time == pytest.approx(thesis.contact_time * ratio**0.4, rel=1e-12)
    assert free.max_contact_force == pytest.approx(thesis.max_contact_force * ratio**0.6, rel=1e-12)
    assert free.max_indentation == pytest.approx(thesis.max_indentation * ratio**0.4, rel=1e-12)
    assert hertz.HertzImpact.thesis_case(floor_mass=math.inf).as_dict() == thesis.as_dict()
