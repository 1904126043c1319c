"""benchmarks/spence_bem.py, the ring boundary-element solution of Spence's problem (the elastic half-space under a
rigid paraboloid with Coulomb friction) that tests/run/test_friction_axisymmetric.py compares the axisymmetric
finite element run with: its kernels against closed forms and Hertz, and c/a against the table there."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest
from conftest import REPO

spec = importlib.util.spec_from_file_location("spence_bem", REPO / "benchmarks" / "spence_bem.py")
bem = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bem)

NU = 0.3


@pytest.fixture(scope="module")
def kernels():
    return bem.influence(np.linspace(0.0, 1.25, 101), NU)  # 100 rings, about 2.5 s


def test_the_ring_integrals_are_the_elliptic_forms_and_cerruti_s_nu_term_vanishes():
    """The phi integrals against the trapezoidal rule on 2e5 points (1e-8), and Cerruti's 2 nu (e . d) d_x / rho^3
    term round a ring: 3.4e-16 of its absolute integral measured (zero: what makes the problem depend on mu /
    beta); bound 1e-10."""
    assert bem.check_cerruti_ring(NU) < 1e-10


def test_frictionless_loading_is_hertz(kernels):
    """mu = 0 to a = 1 (R = E = 1): p(0) = p0 = 2 a E* / (pi R) within 2.1e-6 relative, p within 7e-6 p0 inside
    r < 0.9, F = 4/3 E* R^(1/2) delta^(3/2) within 2.2e-5 (measured, 100 rings); bounds 1e-4 and 1e-3."""
    out = bem.spence(0.0, NU, 100, 20, kernels=kernels)
    r, p = out["r"], out["p"]
    e_star = 1.0 / (1.0 - NU**2)
    p0 = 2.0 * e_star / math.pi
    assert out["a"][-1] == pytest.approx(1.0, abs=0.0125)
    assert np.abs(p - p0 * np.sqrt(np.clip(1.0 - r**2, 0.0, None)))[r < 0.9].max() < 1e-4 * p0
    edges = np.linspace(0.0, 1.25, 101)
    force = float((p * math.pi * (edges[1:] ** 2 - edges[:-1] ** 2)).sum())
    assert force == pytest.approx(4.0 / 3.0 * e_star, rel=1e-3)


@pytest.mark.parametrize(("mu", "ratio"), [(0.1, 0.200), (0.3, 0.886)])
def test_the_stick_share_holds_while_loading(kernels, mu, ratio):
    """c/a over the middle half of the loading (100 rings, 40 steps): 0.200 and 0.870 measured at mu = 0.1 and 0.3,
    nu = 0.3, against 0.200 and 0.886 on 200 rings and 80 steps (the values the finite element test takes); the
    spread over the half 0.18 .. 0.21 and 0.85 .. 0.88. Bounds: 0.025 (a ring is 0.025 of a at mid-loading,
    a = 0.5) and every row within 0.04 of the median."""
    out = bem.spence(mu, NU, 100, 40, kernels=kernels)
    mid = out["c_over_a"][10:30]
    assert float(np.median(mid)) == pytest.approx(ratio, abs=0.025)
    assert np.abs(mid - np.median(mid)).max() < 0.04
