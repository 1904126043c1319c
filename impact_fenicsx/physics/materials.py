"""Materials of the bodies behind one interface: the elastic solid of the thesis, and what replaces it.

A material gives, at a point, the stress of a strain (Mandel 4-vectors (rr, zz, thetatheta, sqrt(2) rz), see
geometry/kinematics.py), its tangent, the internal state it carries from step to step, the stored energy
and the dissipation. `linear` is True when the stress is a fixed linear map of the strain: the body's
stiffness K is then assembled once and the linear step solver (solve/linear.py) applies; otherwise the
Newton step (solve/newton.py) asks the material for stress and tangent at every iteration.

Kelvin-Voigt viscosity (thesis eq. 1.25 / 4.3) is part of the material: sigma_v = lambda_v tr(eps_dot) I +
2 mu_v eps_dot, a linear damping D assembled once with the viscosity parameters in place of Lame's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from ..elastic_constants import lame_from_young, p_wave_speed, s_wave_speed, young_from_lame
from .j2 import J2Material

__all__ = ["ElasticMaterial", "PlasticMaterial", "elastic_tangent", "lame_from_young", "young_from_lame"]


def elastic_tangent(lmbda: float, mu: float) -> npt.NDArray[np.float64]:
    """Hooke's law in Mandel form (4x4): s = C e with C = lambda 1 (x) 1 + 2 mu I on (rr, zz, tt, sqrt2 rz)."""
    C = np.zeros((4, 4))
    C[:3, :3] = lmbda
    C[np.arange(4), np.arange(4)] += 2.0 * mu
    return C


@dataclass(frozen=True)
class ElasticMaterial:
    """Linear isotropic elasticity with Kelvin-Voigt viscosity (SI units: kg/m^3, Pa, Pa s)."""

    density: float
    lame_lambda: float
    lame_mu: float
    viscosity_lambda: float = 0.0
    viscosity_mu: float = 0.0

    linear: ClassVar[bool] = True
    state_names: ClassVar[tuple[str, ...]] = ()  # no internal state

    @property
    def youngs_modulus(self) -> float:
        return young_from_lame(self.lame_lambda, self.lame_mu)[0]

    @property
    def poisson_ratio(self) -> float:
        return young_from_lame(self.lame_lambda, self.lame_mu)[1]

    @property
    def p_wave_speed(self) -> float:
        """c_L = sqrt((lambda + 2 mu) / rho), m/s."""
        return p_wave_speed(self.lame_lambda, self.lame_mu, self.density)

    @property
    def s_wave_speed(self) -> float:
        """c_T = sqrt(mu / rho), m/s."""
        return s_wave_speed(self.lame_mu, self.density)

    @property
    def viscous(self) -> bool:
        return self.viscosity_lambda > 0.0 or self.viscosity_mu > 0.0

    def combination(self, c_k: float, c_d: float) -> tuple[float, float]:
        """(lambda, mu) of the form c_k K + c_d D (K and D differ only in their two coefficients)."""
        return (c_k * self.lame_lambda + c_d * self.viscosity_lambda,
                c_k * self.lame_mu + c_d * self.viscosity_mu)

    def tangent(self) -> npt.NDArray[np.float64]:
        """The constant 4x4 Mandel stiffness."""
        return elastic_tangent(self.lame_lambda, self.lame_mu)

    def stress(self, eps: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Stress (..., 4) of the strain (..., 4), Mandel, Pa."""
        return eps @ self.tangent()

    def stored_energy_density(self, eps: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """1/2 eps : C : eps (J/m^3)."""
        return 0.5 * np.einsum("...i,...i->...", eps, self.stress(eps))


@dataclass(frozen=True)
class PlasticMaterial(ElasticMaterial):
    """Von Mises (J2) elastic-plastic material with linear isotropic hardening and the thesis's Perzyna law
    (eqs. 1.32, 1.37), plus the Kelvin-Voigt viscosity of ElasticMaterial. SI units: Pa, Pa s."""

    yield_strength: float = 2e9  # Pa, initial uniaxial yield stress Y
    hardening_modulus: float = 0.0  # Pa, H: yield stress Y + H alpha
    # Pa s, Perzyna's eta (the scene key ball/floor.viscoplastic_viscosity): plastic strain rate
    # (sigma - P_K sigma) / eta; 0: rate independent
    viscoplastic_viscosity: float = 0.0

    linear: ClassVar[bool] = False
    state_names: ClassVar[tuple[str, ...]] = ("eps_p", "alpha")

    @property
    def j2(self) -> J2Material:
        return J2Material(self.lame_lambda, self.lame_mu, self.yield_strength, self.hardening_modulus,
                          self.viscoplastic_viscosity)
