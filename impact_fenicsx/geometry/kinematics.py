"""Axisymmetric kinematics on the meridian plane (thesis section 2.3): what "a displacement" means here.

Coordinates x[0] = r (radial, >= 0) and x[1] = z (axial, the floor normal); the displacement is u = (u_r, u_z)
with no hoop component, so a node carries a block of 2 dofs and the vertical one is component 1. Tensors are
3x3 in the order (r, z, theta); the Mandel 4-vector of a symmetric tensor is (rr, zz, thetatheta, sqrt(2) rz),
so that A : B = a . b. Volume integrals carry the weight 2 pi r: the forms are those of the 3-D body.

Everything that depends on the kinematics (block size, vertical component, strain with its hoop term, the
measure and its weight, the axis condition) is here. `Solid3D` is the 3D body: x = (x, y, z), z the floor
normal, u = (u_x, u_y, u_z), block size 3, the full 3x3 strain, Mandel 6-vectors, weight 1.
`kinematics_for(msh)` picks the one of a mesh (a 2D meridian mesh or a 3D mesh).
"""

from __future__ import annotations

import math

import numpy as np
import ufl

TWO_PI = 2.0 * np.pi
SQRT2 = math.sqrt(2.0)


def radial_coordinate(msh) -> ufl.core.expr.Expr:
    """r = x[0] (m)."""
    return ufl.SpatialCoordinate(msh)[0]


def strain(u, r) -> ufl.core.expr.Expr:
    """Small strain with the hoop term eps_thetatheta = u_r / r (thesis eq. 2.28)."""
    e_rr = u[0].dx(0)
    e_zz = u[1].dx(1)
    e_rz = 0.5 * (u[0].dx(1) + u[1].dx(0))
    return ufl.as_tensor([[e_rr, e_rz, 0.0], [e_rz, e_zz, 0.0], [0.0, 0.0, u[0] / r]])


def mandel(t) -> ufl.core.expr.Expr:
    """The Mandel 4-vector (rr, zz, thetatheta, sqrt(2) rz) of a symmetric 3x3 tensor in (r, z, theta)."""
    return ufl.as_vector([t[0, 0], t[1, 1], t[2, 2], SQRT2 * t[0, 1]])


def stress(eps, lmbda, mu) -> ufl.core.expr.Expr:
    """Isotropic Hooke's law sigma = lambda tr(eps) I + 2 mu eps (thesis eq. 1.23 / 2.29), in Pa."""
    return lmbda * ufl.tr(eps) * ufl.Identity(3) + 2.0 * mu * eps


def volume_measure(msh, degree: int, scheme: str | None = None) -> ufl.Measure:
    """Cell measure of the volume integrals; the 2 pi r weight is written into each form (thesis eq. 3.1)."""
    metadata = {"quadrature_degree": degree}
    if scheme is not None:
        metadata["quadrature_rule"] = scheme
    return ufl.Measure("dx", domain=msh, metadata=metadata)


def quadrature_degree(element_degree: int) -> int:
    """Exact for the mass form rho phi_i phi_j r (degree 2p + 1) and over-integrates the stiffness."""
    return 2 * element_degree + 1


class Axisymmetric:
    """The kinematics of a body of revolution about the z axis, on its meridian mesh.

    Attributes: msh, block_size (dofs per node, 2), vertical (the component along the floor normal, 1),
    radial (0), r (the UFL radial coordinate).
    """

    block_size = 2
    vertical = 1
    radial = 0
    strain_components = ("rr", "zz", "thetatheta", "rz")

    def __init__(self, msh):
        self.msh = msh
        self.r = radial_coordinate(msh)

    def strain(self, u) -> ufl.core.expr.Expr:
        """The 3x3 small strain of u (eq. 2.28)."""
        return strain(u, self.r)

    def strain_vector(self, u) -> ufl.core.expr.Expr:
        """The Mandel 4-vector of the strain of u."""
        return mandel(self.strain(u))

    def measure(self, degree: int, scheme: str | None = None) -> ufl.Measure:
        """dx of the volume integrals with a quadrature degree (and rule); multiply by `weight`."""
        return volume_measure(self.msh, degree, scheme)

    @property
    def weight(self) -> ufl.core.expr.Expr:
        """2 pi r: the volume of revolution per unit meridian area (m)."""
        return TWO_PI * self.r

    def vertical_dofs(self, n: int) -> slice:
        """The vertical (u_z) entries of a flat array of n nodal values."""
        return slice(self.vertical, n, self.block_size)


class Solid3D:
    """The kinematics of a 3D body: coordinates (x, y, z) with z along the floor normal, u = (u_x, u_y, u_z).

    Small strain eps = sym(grad u) (the 3D form of thesis eq. 2.28, no hoop term); the Mandel 6-vector is (xx,
    yy, zz, sqrt2 yz, sqrt2 xz, sqrt2 xy); the volume weight is 1. Attributes as `Axisymmetric`: msh,
    block_size (3), vertical (2).
    """

    block_size = 3
    vertical = 2
    strain_components = ("xx", "yy", "zz", "yz", "xz", "xy")

    def __init__(self, msh):
        self.msh = msh

    def strain(self, u) -> ufl.core.expr.Expr:
        """eps = (grad u + grad u^T) / 2."""
        return ufl.sym(ufl.grad(u))

    def strain_vector(self, u) -> ufl.core.expr.Expr:
        t = self.strain(u)
        return ufl.as_vector([t[0, 0], t[1, 1], t[2, 2], SQRT2 * t[1, 2], SQRT2 * t[0, 2], SQRT2 * t[0, 1]])

    def measure(self, degree: int, scheme: str | None = None) -> ufl.Measure:
        return volume_measure(self.msh, degree, scheme)

    @property
    def weight(self) -> float:
        """1: a 3D volume integral needs no weight."""
        return 1.0

    def vertical_dofs(self, n: int) -> slice:
        """The vertical (u_z) entries of a flat array of n nodal values."""
        return slice(self.vertical, n, self.block_size)


def kinematics_for(msh):
    """The kinematics of a mesh: `Axisymmetric` for a 2D meridian mesh, `Solid3D` for a 3D one."""
    return Solid3D(msh) if msh.topology.dim == 3 else Axisymmetric(msh)


def mirror_images(symmetry: str | None) -> list[np.ndarray]:
    """The reflections that make the whole ball from the modelled part of a 3D symmetric model, as 3x3
    matrices (the identity first): "none" [I], "half" (the plane y = 0) [I, R_y], "quarter" (x = 0 and y = 0)
    [I, R_y, R_x, R_x R_y]. A vector field mirrors as v -> R v at R x; an axial vector (angular momentum)
    as L -> det(R) R L."""
    eye = np.eye(3)
    ry, rx = np.diag([1.0, -1.0, 1.0]), np.diag([-1.0, 1.0, 1.0])
    return {None: [eye], "none": [eye], "half": [eye, ry], "quarter": [eye, ry, rx, rx @ ry]}[symmetry]


def rigid_body_motion(pos: np.ndarray, p: np.ndarray, m: np.ndarray) -> dict:
    """The partial sums over this rank's owned nodes of the modelled part that give the whole ball's rigid
    motion (`finish_rigid_body_motion`, after an Allreduce): pos the nodal positions (n, 3) in m (the reference
    ones in the linear theory, whose conserved angular momentum is sum_i X_i x (M v)_i), p the
    nodal momenta M v (n, 3) in kg m/s (exact for the interpolated P1 fields: int rho x x v dV = sum_i x_i x
    (M v)_i), m the lumped nodal masses (n,) in kg (for the centre of mass and the inertia)."""
    return {"mass": float(m.sum()), "first_moment": (m[:, None] * pos).sum(axis=0), "momentum": p.sum(axis=0),
            "angular_momentum_origin": np.cross(pos, p).sum(axis=0),
            "second_moment": np.einsum("i,ij,ik->jk", m, pos, pos)}


def finish_rigid_body_motion(parts: dict, images: list[np.ndarray]) -> dict:
    """Velocity (m/s) and angular velocity (rad/s) of the whole ball from the reduced partial sums of
    `rigid_body_motion` over the modelled part, mirrored by `images`:

        P = sum_R R P_part,  L = sum_R det(R) R L_part - c x P,  J = sum_R R J_part R^T - m c c^T,
        I = tr(J) 1 - J,  omega = I^-1 L   (Goldstein, Classical Mechanics, ch. 5),

    c the centre of mass (on the symmetry planes)."""
    mass = parts["mass"] * len(images)
    first = sum(R @ parts["first_moment"] for R in images)
    c = first / mass
    momentum = sum(R @ parts["momentum"] for R in images)
    L0 = sum(np.linalg.det(R) * (R @ parts["angular_momentum_origin"]) for R in images)
    L = L0 - np.cross(c, momentum)  # about the centre of mass
    J = sum(R @ parts["second_moment"] @ R.T for R in images) - mass * np.outer(c, c)
    inertia = np.trace(J) * np.eye(3) - J
    omega = np.linalg.solve(inertia, L)
    return {"mass": mass, "centre": c, "velocity": momentum / mass, "momentum": momentum,
            "angular_momentum": L, "inertia": inertia, "angular_velocity": omega}
