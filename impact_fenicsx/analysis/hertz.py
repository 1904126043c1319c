"""Hertz theory for an elastic sphere on a flat: static contact, subsurface stresses and impact.

The flat is rigid unless a floor modulus is given; two elastic bodies enter through the combined modulus
1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2, the effective radius 1/R = 1/R1 + 1/R2 and the effective mass
1/m = 1/m1 + 1/m2 (Johnson secs. 4.2 and 11.4), see `HertzCollision`.

References: K. L. Johnson, Contact Mechanics (1985), sec. 3.4 (pressure, surface stresses, subsurface
field eqs. 3.44-3.45, axis eq. 3.46) and sec. 11.4 (quasi-static impact of spheres); Dill 2016 thesis,
sec. 1.2.7, eqs. 1.50-1.62.
SI units throughout (m, kg, s, Pa, N). Stresses are returned with tension positive, so the contact
stresses are mostly negative; z is the depth below the contact plane (z >= 0), r >= 0 the distance
from the axis.

The thesis writes the stress field (1.55-1.60) with a dimensionless u = u_J / a^2, where u_J is
Johnson's u (a length squared). Checked against Johnson 3.44 and the surface/axis limits
(Johnson sec. 3.4, eq. 3.46), the text copy of the thesis has these misprints:

* Eq. 1.58 (tau_rz): printed as r z^2 / (a^2 u^2 + z^2) * sqrt(u)/(1+u), which has the dimension of a
  length. The correct factor is (r/a) (z/a)^2 / (u^2 + z^2/a^2) * sqrt(u)/(1+u) (a factor 1/a is missing).
* Eq. 1.56 (sigma_zz): the text copy is garbled and reads most naturally as u^2 / (u + z^2/a^2), which
  on the axis (u = z^2/a^2) would give sigma_zz ~ z^2, growing with depth. The correct factor is
  u / (u^2 + z^2/a^2), giving Johnson's axis value -p0 / (1 + z^2/a^2).
* After eq. 1.61, nu_s and nu_p are called shear moduli; they are Poisson's ratios.
* Eqs. 1.55 and 1.57 are right, including the sign of the bracket [2 nu + (1-nu)u/(1+u) - ...] in
  sigma_tt (it gives sigma_tt = -2 nu p0 sqrt(1 - r^2/a^2) + ... on the surface, as in Johnson), and
  (1-nu)u/(1+u) is Johnson's (1-nu)u_J/(a^2+u_J) made dimensionless. Eqs. 1.50-1.54 agree with
  Johnson: A = (1-nu1)/mu1 + (1-nu2)/mu2 = 2/E*, so a^3 = 3FA/(8k) = 3FR/(4E*).

Impact estimates of eqs. 1.61-1.62 (thesis: 38 us, 0.7 mm) versus Johnson (t_c = 45.6 us, a_max =
0.557 mm for R = 1 cm, lambda = 121 GPa, mu = 80.8 GPa, rho = 7850 kg/m^3, v = 2 m/s): eq. 1.62 is
Goldsmith's form, written for k = (1-nu^2)/(pi E), but used with K = (1-nu^2)/E, so its pi is one
too many and a_max comes out pi^(1/5) = 1.257 times too large (0.700 mm). In eq. 1.61, t_c = C R
(rho/E*)^(2/5) v^(-1/5) needs C = 2.868 (16 pi^2/9)^(1/5) = 5.087; the printed 3.21 is about 5.087 /
pi^(2/5) = 3.218 (a pi^(2/5) = 1.581 off the other way), which gives 28.8 us. The thesis's 38 us is
then reproduced (37.96 us) only by evaluating v^(+1/5), as the text copy's layout "r v^(1/5)" suggests,
a further factor 2^(2/5) = 1.32.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from ..elastic_constants import young_from_lame

#: Lame parameters in Pa to (E in Pa, nu): the one conversion of elastic_constants.py, under Hertz's name.
lame_to_young_poisson = young_from_lame

#: tau_c = 2 int_0^1 (1 - x^(5/2))^(-1/2) dx = (4/5) B(2/5, 1/2) = 2.94328: t_c = tau_c delta_max / v
#: (Johnson sec. 11.4 quotes 2.94; with delta_max inserted it becomes 2.868 (m^2/(R E*^2 v))^(1/5)).
CONTACT_TIME_CONSTANT = 0.8 * math.sqrt(math.pi) * math.gamma(0.4) / math.gamma(0.9)


def effective_modulus(youngs_modulus, poisson_ratio):
    """Contact modulus E* = E / (1 - nu^2) in Pa for a body on a rigid flat (Johnson sec. 3.4)."""
    return youngs_modulus / (1.0 - poisson_ratio**2)


def combined_modulus(youngs_modulus: float, poisson_ratio: float, floor_youngs_modulus: float | None = None,
                     floor_poisson_ratio: float | None = None) -> float:
    """Contact modulus in Pa of two bodies, 1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2 (Johnson sec. 4.2).

    A floor modulus of None or inf is a rigid floor, which gives `effective_modulus` exactly.
    """
    if floor_youngs_modulus is None or math.isinf(floor_youngs_modulus):
        return effective_modulus(youngs_modulus, poisson_ratio)
    if floor_poisson_ratio is None:
        raise ValueError("an elastic floor needs floor_poisson_ratio as well as floor_youngs_modulus")
    return 1.0 / ((1.0 - poisson_ratio**2) / youngs_modulus + (1.0 - floor_poisson_ratio**2) / floor_youngs_modulus)


def sphere_mass(radius: float, density: float) -> float:
    """Mass m = 4/3 pi R^3 rho in kg."""
    return 4.0 / 3.0 * math.pi * radius**3 * density


@lru_cache(maxsize=1)
def _unit_impact(steps=20000):
    """Dimensionless impact x(tau) for x'' = -(5/4) x^(3/2), x(0) = 0, x'(0) = 1, tau in [0, tau_c].

    x = delta/delta_max and tau = t v/delta_max. The loading half is integrated with RK4, the rebound
    is its mirror image (the equation is time reversible), so x(tau_c) = 0 exactly.
    """
    h = 0.5 * CONTACT_TIME_CONSTANT / steps

    def rhs(x, v):
        return v, -1.25 * max(x, 0.0) ** 1.5

    x, v = 0.0, 1.0
    xs = [x]
    for _ in range(steps):
        k1 = rhs(x, v)
        k2 = rhs(x + 0.5 * h * k1[0], v + 0.5 * h * k1[1])
        k3 = rhs(x + 0.5 * h * k2[0], v + 0.5 * h * k2[1])
        k4 = rhs(x + h * k3[0], v + h * k3[1])
        x += h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
        v += h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        xs.append(x)
    half = np.array(xs)
    tau = np.linspace(0.0, CONTACT_TIME_CONSTANT, 2 * steps + 1)
    return tau, np.concatenate([half, half[-2::-1]])


@dataclass(frozen=True)
class HertzCollision:
    """Quasi-static Hertz collision of two elastic bodies in their relative coordinates (Johnson sec. 11.4).

    m delta'' = -4/3 E* sqrt(R) delta^(3/2) for the approach delta, with the effective radius, mass and
    contact modulus of the pair; a sphere on a rigid flat is R = R1, m = m1, E* = E1/(1 - nu1^2).

    Attributes:
        radius: Effective radius R in m, 1/R = 1/R1 + 1/R2 (R2 = inf for a flat).
        mass: Effective mass m in kg, 1/m = 1/m1 + 1/m2 (m2 = inf for a fixed floor).
        e_star: Contact modulus E* in Pa (`combined_modulus`).
        speed: Approach (relative) speed v in m/s.
    """

    radius: float
    mass: float
    e_star: float
    speed: float

    @classmethod
    def two_spheres(cls, radius1: float, density1: float, youngs_modulus1: float, poisson_ratio1: float,
                    radius2: float, density2: float, youngs_modulus2: float, poisson_ratio2: float,
                    relative_speed: float) -> HertzCollision:
        """Head-on impact of two spheres (Johnson sec. 11.4); radius2 = inf is a flat of infinite mass."""
        radius = 1.0 / (1.0 / radius1 + 1.0 / radius2)
        m2 = sphere_mass(radius2, density2) if math.isfinite(radius2) else math.inf
        mass = 1.0 / (1.0 / sphere_mass(radius1, density1) + 1.0 / m2)
        e_star = combined_modulus(youngs_modulus1, poisson_ratio1, youngs_modulus2, poisson_ratio2)
        return cls(radius, mass, e_star, relative_speed)

    @property
    def stiffness(self) -> float:
        """Hertz constant k = 4/3 E* sqrt(R) in N/m^(3/2), F = k delta^(3/2) (Johnson sec. 3.4)."""
        return 4.0 / 3.0 * self.e_star * math.sqrt(self.radius)

    @property
    def max_indentation(self) -> float:
        """delta_max = (15 m v^2 / (16 E* sqrt(R)))^(2/5) in m (Johnson sec. 11.4): the maximum approach."""
        return (15.0 * self.mass * self.speed**2 / (16.0 * self.e_star * math.sqrt(self.radius))) ** 0.4

    @property
    def max_contact_force(self) -> float:
        """F_max = 4/3 E* sqrt(R) delta_max^(3/2) in N."""
        return self.stiffness * self.max_indentation**1.5

    @property
    def max_contact_radius(self) -> float:
        """a_max = sqrt(R delta_max) in m."""
        return math.sqrt(self.radius * self.max_indentation)

    @property
    def contact_time(self) -> float:
        """t_c = 2.94328 delta_max / v = 2.8683 (m^2 / (R E*^2 v))^(1/5) in s (Johnson sec. 11.4).

        Uses the exact integral constant CONTACT_TIME_CONSTANT, of which 2.94 and 2.868 are roundings.
        """
        return CONTACT_TIME_CONSTANT * self.max_indentation / self.speed

    @property
    def max_pressure(self) -> float:
        """p0 = 3 F_max / (2 pi a_max^2) in Pa at the instant of maximum compression."""
        return 3.0 * self.max_contact_force / (2.0 * math.pi * self.max_contact_radius**2)

    def as_dict(self) -> dict[str, float]:
        """The impact maxima (s, N, m, m, Pa) under their output key names."""
        return {
            "contact_time": self.contact_time,
            "max_contact_force": self.max_contact_force,
            "max_contact_radius": self.max_contact_radius,
            "max_indentation": self.max_indentation,
            "max_pressure": self.max_pressure,
        }

    def force_time_history(self, t: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Contact force F(t) in N for times t in s, from m delta'' = -4/3 E* sqrt(R) delta^(3/2).

        Vectorised over t; F = 0 outside [0, t_c]. Solved once in dimensionless form by RK4 (20000 steps
        per half) and interpolated: F = F_max (delta/delta_max)^(3/2).
        """
        tau, x = _unit_impact()
        t = np.asarray(t, dtype=float)
        xt = np.interp(t * self.speed / self.max_indentation, tau, x, left=0.0, right=0.0)
        return self.max_contact_force * np.clip(xt, 0.0, None) ** 1.5


def equal_spheres_head_on(radius: float, density: float, youngs_modulus: float, poisson_ratio: float,
                          speed: float) -> HertzCollision:
    """Two equal spheres, each at speed v towards the other: R/2, m/2, E*/2 and relative speed 2v.

    By symmetry the mid-plane neither moves nor carries shear, so each sphere sees a rigid frictionless
    plane: the relative approach is twice that of `HertzImpact(radius, ..., speed)` (each sphere
    deforms by the same amount), and the contact time, peak force, contact radius and pressure are the
    same (delta_max scales as (m v^2 / (E* sqrt R))^(2/5) = (4 sqrt 2)^(2/5) = 2, a = sqrt(R delta)).
    """
    return HertzCollision.two_spheres(radius, density, youngs_modulus, poisson_ratio,
                                      radius, density, youngs_modulus, poisson_ratio, 2.0 * speed)


@dataclass(frozen=True)
class HertzImpact:
    """Quasi-static Hertz impact of an elastic sphere on a flat of infinite mass (Johnson sec. 11.4).

    The flat is rigid by default; an elastic floor (a thick block: a half-space) enters through the combined
    modulus 1/E* = (1 - nu^2)/E + (1 - nu_f^2)/E_f, and a floor free to move as a whole (a floating block, its
    waves short against the contact) through the effective mass 1/m* = 1/m + 1/M. The maxima and the force
    history are those of `HertzCollision(R, m*, E*, v)`.

    Attributes:
        radius: Sphere radius R in m.
        density: Density rho in kg/m^3.
        youngs_modulus: Young's modulus E in Pa.
        poisson_ratio: Poisson's ratio nu.
        speed: Impact speed v in m/s.
        floor_youngs_modulus: Young's modulus of the floor in Pa; None (or inf) for a rigid floor.
        floor_poisson_ratio: Poisson's ratio of the floor; needed with floor_youngs_modulus.
        floor_mass: The floor's mass M in kg where it can move as a whole (a free block); None (or inf): fixed.
        floor_radius: The floor's radius of curvature R_f in m (a second sphere): 1/R* = 1/R + 1/R_f; None: flat.
    """

    radius: float
    density: float
    youngs_modulus: float
    poisson_ratio: float
    speed: float
    floor_youngs_modulus: float | None = None
    floor_poisson_ratio: float | None = None
    floor_mass: float | None = None
    floor_radius: float | None = None

    def __post_init__(self):
        combined_modulus(self.youngs_modulus, self.poisson_ratio, self.floor_youngs_modulus,
                         self.floor_poisson_ratio)  # raises on an incomplete floor

    @classmethod
    def from_lame(cls, radius, density, lmbda, mu, speed, **floor):
        """Build from the Lame parameters lambda, mu in Pa (floor keywords as in the class)."""
        youngs_modulus, poisson_ratio = lame_to_young_poisson(lmbda, mu)
        return cls(radius, density, youngs_modulus, poisson_ratio, speed, **floor)

    @classmethod
    def thesis_case(cls, speed=2.0, **floor):
        """Dill 2016 sec. 4.1: R = 1 cm, lambda = 121 GPa, mu = 80.8 GPa, rho = 7850 kg/m^3, v = 2 m/s."""
        return cls.from_lame(0.01, 7850.0, 121e9, 80.8e9, speed, **floor)

    @property
    def mass(self):
        """Mass m = 4/3 pi R^3 rho in kg."""
        return sphere_mass(self.radius, self.density)

    @property
    def e_star(self):
        """Contact modulus in Pa: E/(1 - nu^2) on a rigid floor, else `combined_modulus`."""
        return combined_modulus(self.youngs_modulus, self.poisson_ratio, self.floor_youngs_modulus,
                                self.floor_poisson_ratio)

    @property
    def effective_mass(self):
        """m* = m M / (m + M) in kg (m for a fixed floor)."""
        if self.floor_mass is None or math.isinf(self.floor_mass):
            return self.mass
        return 1.0 / (1.0 / self.mass + 1.0 / self.floor_mass)

    @property
    def collision(self) -> HertzCollision:
        """The same impact as a `HertzCollision` (R, m*, E*, v)."""
        radius = self.radius if self.floor_radius is None else 1.0 / (1.0 / self.radius + 1.0 / self.floor_radius)
        return HertzCollision(radius, self.effective_mass, self.e_star, self.speed)

    @property
    def stiffness(self):
        """Hertz constant k = 4/3 E* sqrt(R) in N/m^(3/2), F = k delta^(3/2) (Johnson sec. 3.4)."""
        return self.collision.stiffness

    @property
    def max_indentation(self):
        """delta_max = (15 m v^2 / (16 E* sqrt(R)))^(2/5) in m (Johnson sec. 11.4)."""
        return self.collision.max_indentation

    @property
    def max_contact_force(self):
        """F_max = 4/3 E* sqrt(R) delta_max^(3/2) in N."""
        return self.collision.max_contact_force

    @property
    def max_contact_radius(self):
        """a_max = sqrt(R delta_max) in m."""
        return self.collision.max_contact_radius

    @property
    def contact_time(self):
        """t_c = 2.94328 delta_max / v = 2.8683 (m^2 / (R E*^2 v))^(1/5) in s (Johnson sec. 11.4)."""
        return self.collision.contact_time

    @property
    def max_pressure(self):
        """p0 = 3 F_max / (2 pi a_max^2) in Pa at the instant of maximum compression."""
        return self.collision.max_pressure

    def as_dict(self):
        """The impact maxima (s, N, m, m, Pa) under their output key names."""
        return self.collision.as_dict()

    def force_time_history(self, t):
        """Contact force F(t) in N for times t in s (`HertzCollision.force_time_history`)."""
        return self.collision.force_time_history(t)


def static_contact(force, radius, e_star):
    """Hertz sphere-on-flat contact: a = (3FR/(4E*))^(1/3), delta = a^2/R, p0 = 3F/(2 pi a^2).

    Johnson sec. 3.4; thesis eqs. 1.52, 1.54 (A = 2/E*, k = 1/R). Returns (a in m, delta in m,
    p0 in Pa) for a force in N, radius in m and e_star in Pa.
    """
    a = np.cbrt(3.0 * force * radius / (4.0 * e_star))
    return a, a**2 / radius, 3.0 * force / (2.0 * np.pi * a**2)


def pressure(r, a, p0):
    """Hertz contact pressure p(r) = p0 sqrt(1 - r^2/a^2) for r < a, else 0, in Pa (positive).

    Johnson sec. 3.4; thesis eq. 1.53 writes the same as the traction -p0 sqrt(1 - r^2/a^2).
    """
    rho2 = (np.asarray(r, dtype=float) / a) ** 2
    return p0 * np.sqrt(np.clip(1.0 - rho2, 0.0, None))


def stress_field(r, z, a, p0, nu):
    """Hertz subsurface stresses (sigma_rr, sigma_tt, sigma_zz, tau_rz) in Pa, tension positive.

    Johnson eq. 3.44 (thesis eqs. 1.55-1.60, with the corrections in the module docstring), for
    broadcastable arrays r >= 0, z >= 0 (depth) in m, contact radius a in m, peak pressure p0 in Pa.
    In units of a: b = rho^2 + zeta^2 - 1, q = sqrt(b^2 + 4 zeta^2), u = (q + b)/2 (thesis 1.60) and
    s^2 = zeta^2/u = (q - b)/2, each evaluated without cancellation. The 0/0 forms are rewritten as
    s^3 u/(u^2 + zeta^2) = s^3/q, zeta^2 sqrt(u)/(u^2 + zeta^2) = s^2 sqrt(u)/q and
    (1 - s^3)/rho^2 = 2 (1 + s + s^2) / ((1 + s)(1 + rho^2 + zeta^2 + q)), so the surface z = 0 and the
    axis r = 0 (where this reduces to Johnson eq. 3.46) need no special cases and give no NaN.
    """
    rho, zeta = np.broadcast_arrays(np.asarray(r, dtype=float) / a, np.asarray(z, dtype=float) / a)
    b = rho**2 + zeta**2 - 1.0
    q = np.hypot(b, 2.0 * zeta)
    pos = b >= 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(pos, 0.5 * (q + b), 2.0 * zeta**2 / (q - b))
        s2 = np.where(pos, 2.0 * zeta**2 / (q + b), 0.5 * (q - b))
    u = np.where(q > 0.0, u, 0.0)  # q = 0 only at the contact edge r = a, z = 0, where u = s = 0
    s2 = np.where(q > 0.0, s2, 0.0)
    s = np.sqrt(s2)
    su = np.sqrt(u)
    safe_q = np.where(q > 0.0, q, 1.0)
    zz = np.where(q > 0.0, s2 * s / safe_q, 0.0)  # (z/(a sqrt u))^3 u/(u^2 + z^2/a^2)
    edge = (1.0 - 2.0 * nu) / 3.0 * 2.0 * (1.0 + s + s2) / ((1.0 + s) * (1.0 + rho**2 + zeta**2 + q))
    atan = su * np.arctan2(1.0, su)  # sqrt(u) arctan(1/sqrt(u)), -> 0 as u -> 0
    sigma_rr = edge + zz + s * ((1.0 - nu) * u / (1.0 + u) + (1.0 + nu) * atan - 2.0)
    sigma_tt = -edge - s * (2.0 * nu + (1.0 - nu) * u / (1.0 + u) - (1.0 + nu) * atan)
    tau_rz = -np.where(q > 0.0, rho * s2 * su / (safe_q * (1.0 + u)), 0.0)
    return p0 * sigma_rr, p0 * sigma_tt, -p0 * zz, p0 * tau_rz


def _principal(sigma_rr, sigma_tt, sigma_zz, tau_rz):
    """Principal stresses: the (r, z) pair of the 2x2 block, and sigma_tt (tau_rt = tau_zt = 0)."""
    mean = 0.5 * (sigma_rr + sigma_zz)
    radius = np.hypot(0.5 * (sigma_rr - sigma_zz), tau_rz)
    return mean + radius, mean - radius, np.asarray(sigma_tt, dtype=float)


def max_shear(sigma_rr, sigma_tt, sigma_zz, tau_rz):
    """Tresca maximum shear stress 1/2 max |sigma_i - sigma_j| in Pa (thesis eq. 1.34)."""
    s1, s2, s3 = _principal(sigma_rr, sigma_tt, sigma_zz, tau_rz)
    return 0.5 * (np.maximum(s1, s3) - np.minimum(s2, s3))


def von_mises(sigma_rr, sigma_tt, sigma_zz, tau_rz):
    """Von Mises stress sqrt(1/2 [(s1-s2)^2 + (s2-s3)^2 + (s3-s1)^2]) in Pa (thesis eq. 1.35)."""
    s1, s2, s3 = _principal(sigma_rr, sigma_tt, sigma_zz, tau_rz)
    return np.sqrt(0.5 * ((s1 - s2) ** 2 + (s2 - s3) ** 2 + (s3 - s1) ** 2))


def thesis_contact_time_eq161(radius, density, youngs_modulus, poisson_ratio, speed,
                              floor_youngs_modulus=math.inf, floor_poisson_ratio=0.0, speed_exponent=0.2):
    """Thesis eq. 1.61: T_c = 3.21 (rho_s [(1-nu_s^2) + (1-nu_p^2) E_s/E_p] / E_s)^(2/5) r v^e in s.

    The default e = +1/5 follows the text copy ("r v^(1/5)") and reproduces the thesis's 38 us;
    e = -1/5 is the dimensionally consistent form (28.8 us). Johnson's constant is 5.087, not 3.21
    (see the module docstring). The floor is rigid by default.
    """
    k = ((1.0 - poisson_ratio**2) + (1.0 - floor_poisson_ratio**2) * youngs_modulus / floor_youngs_modulus)
    return 3.21 * (density * k / youngs_modulus) ** 0.4 * radius * speed**speed_exponent


def thesis_contact_radius_eq162(radius, density, youngs_modulus, poisson_ratio, speed,
                                floor_youngs_modulus=math.inf, floor_poisson_ratio=0.0):
    """Thesis eq. 1.62: a_max = r^(2/5) (15 pi (K_s + K_p) m v^2 / 16)^(1/5) in m, K_i = (1-nu_i^2)/E_i.

    m = 4/3 pi r^3 rho. Gives 0.700 mm for the thesis case, pi^(1/5) times Johnson's sqrt(R delta_max)
    (see the module docstring). The floor is rigid by default.
    """
    k_sum = (1.0 - poisson_ratio**2) / youngs_modulus + (1.0 - floor_poisson_ratio**2) / floor_youngs_modulus
    mass = 4.0 / 3.0 * math.pi * radius**3 * density
    return radius**0.4 * (15.0 * math.pi * k_sum * mass * speed**2 / 16.0) ** 0.2
