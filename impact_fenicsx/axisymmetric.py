"""Axisymmetric kinematics on the meridian half disk (thesis section 2.3).

Coordinates x[0] = r (radial, >= 0) and x[1] = z (axial); the displacement is u = (u_r, u_z) with no hoop
component. Tensors are 3x3 in the order (r, z, theta).
"""

from __future__ import annotations

import numpy as np
import ufl


def radial_coordinate(msh) -> ufl.core.expr.Expr:
    """r = x[0] (m)."""
    return ufl.SpatialCoordinate(msh)[0]


def strain(u, r) -> ufl.core.expr.Expr:
    """Small strain with the hoop term eps_thetatheta = u_r / r (thesis eq. 2.28)."""
    e_rr = u[0].dx(0)
    e_zz = u[1].dx(1)
    e_rz = 0.5 * (u[0].dx(1) + u[1].dx(0))
    return ufl.as_tensor([[e_rr, e_rz, 0.0], [e_rz, e_zz, 0.0], [0.0, 0.0, u[0] / r]])


def stress(eps, lmbda, mu) -> ufl.core.expr.Expr:
    """Isotropic Hooke's law sigma = lambda tr(eps) I + 2 mu eps (thesis eq. 1.23 / 2.29), in Pa."""
    return lmbda * ufl.tr(eps) * ufl.Identity(3) + 2.0 * mu * eps


def volume_measure(msh, degree: int) -> ufl.Measure:
    """Cell measure of the volume integrals; the 2 pi r weight is written into each form (thesis eq. 3.1)."""
    return ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": degree})


def quadrature_degree(element_degree: int) -> int:
    """Exact for the mass form rho phi_i phi_j r (degree 2p + 1) and over-integrates the stiffness."""
    return 2 * element_degree + 1


TWO_PI = 2.0 * np.pi
