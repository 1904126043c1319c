"""Isotropic elastic constants: the conversions between Young's and Lame's pairs, the bulk modulus and the wave
speeds (pure Python, no finite elements: imported by config/, analysis/ and physics/ alike).

SI units: Pa, kg/m^3, m/s. Formulas from any elasticity text (e.g. Johnson, Contact Mechanics, sec. 2.1 and
ch. 11; Achenbach, Wave Propagation in Elastic Solids, sec. 4.2).
"""

from __future__ import annotations

import math

__all__ = ["bulk_modulus", "lame_from_young", "p_wave_speed", "s_wave_speed", "young_from_lame"]


def lame_from_young(youngs_modulus: float, poisson_ratio: float) -> tuple[float, float]:
    """(lambda, mu) in Pa from E (Pa) and nu: lambda = E nu / ((1 + nu)(1 - 2 nu)), mu = E / (2 (1 + nu))."""
    e, nu = youngs_modulus, poisson_ratio
    return e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)), e / (2.0 * (1.0 + nu))


def young_from_lame(lame_lambda: float, lame_mu: float) -> tuple[float, float]:
    """(E in Pa, nu) from Lame's constants: E = mu (3 lambda + 2 mu) / (lambda + mu), nu = lambda / (2 (lambda
    + mu))."""
    lam, mu = lame_lambda, lame_mu
    return mu * (3.0 * lam + 2.0 * mu) / (lam + mu), lam / (2.0 * (lam + mu))


def bulk_modulus(lame_lambda: float, lame_mu: float) -> float:
    """K = lambda + 2 mu / 3, Pa."""
    return lame_lambda + 2.0 * lame_mu / 3.0


def p_wave_speed(lame_lambda: float, lame_mu: float, density: float) -> float:
    """Longitudinal (P) wave speed c_L = sqrt((lambda + 2 mu) / rho), m/s."""
    return math.sqrt((lame_lambda + 2.0 * lame_mu) / density)


def s_wave_speed(lame_mu: float, density: float) -> float:
    """Shear (S) wave speed c_T = sqrt(mu / rho), m/s."""
    return math.sqrt(lame_mu / density)
