"""Elastic-perfectly plastic impact of a sphere: Thornton 1997, and first yield of the Hertz field.

References: C. Thornton, "Coefficient of restitution for collinear collisions of elastic-perfectly plastic
spheres", J. Appl. Mech. 64 (1997) 383-386; K. L. Johnson, Contact Mechanics (1985), sec. 6.2 (first
yield under a Hertz pressure) and sec. 11.4 (impact). SI units throughout (m, kg, s, Pa, N).

Thornton's model, for the effective radius R, mass m and contact modulus E* of the pair:

* Hertz, F = 4/3 E* sqrt(R) delta^(3/2), until the peak Hertz pressure reaches the limiting contact pressure
  p_y: a_y = pi p_y R / (2 E*), delta_y = a_y^2 / R, F_y = pi^3 p_y^3 R^2 / (6 E*^2).
* Beyond, the pressure is the Hertz one truncated at p_y, which with a^2 = R delta gives the straight line
  F = F_y + pi p_y R (delta - delta_y); its slope pi p_y R equals the Hertz slope 2 E* a_y at delta_y.
* Unloading from (delta*, F*) is Hertzian with an enlarged radius R_p = 4 E* a*^3 / (3 F*), a*^2 = R delta*
  (so that the unloading curve reproduces the contact radius at F*):
  F = 4/3 E* sqrt(R_p) (delta - delta_r)^(3/2), which leaves the permanent approach (dent) delta_r.
* The yield velocity follows from 1/2 m v_y^2 = 2/5 F_y delta_y: v_y = (pi^4/40)^(1/2) (p_y^5/(E*^4 rho))^(1/2)
  for a sphere on a rigid flat, Thornton's 1.56 (p_y^5/(E*^4 rho))^(1/2).
* Restitution: the rebound energy 2/5 F* (delta* - delta_r) over 1/2 m v^2. Thornton's closed form
  (`restitution_closed_form`) is this same energy ratio written in v_y/v; both agree to rounding, and so do
  they with the time integration of the model (`ThorntonImpact.time_history`).

Thornton's p_y caps the contact pressure (the Hertz distribution is cut off at p_y); it is a model parameter.
The issue takes p_y = 1.6 Y, Johnson's rounded peak pressure at first yield, so the model starts yielding
where the Hertz field first yields. From `hertz.stress_field` (`first_yield_on_axis`): von Mises first yield
on the axis at p0 = 1.6128 Y, z = 0.481 a for nu = 0.3 (Johnson: 0.31 p0 = Y/2 at 0.48 a, p0 = 1.60 Y), and
1.6126 Y, 0.481 a for the thesis ball (nu = 0.2998). With the computed 1.6126 Y the first-yield force and
approach of the thesis ball are 325.5 N and 4.82 um (`first_yield_contact`); the issue's 318 N and 4.74 um
are those of the rounded 1.60 Y (ratios (1.6126/1.6)^3 and ^2).

For the thesis ball (R = 1 cm, steel, E* = 230.8 GPa on a rigid flat) with Y = 2 GPa, p_y = 3.2 GPa:
F_y = 317.9 N, delta_y = 4.74 um, v_y = 0.1915 m/s; e = 0.887, 0.766, 0.652, 0.522, 0.440 at 0.5, 1, 2, 5,
10 m/s and delta_r = 18.50 um at 2 m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

from .hertz import combined_modulus, lame_to_young_poisson, sphere_mass, stress_field, von_mises

#: The issue's ratio of Thornton's limiting contact pressure to the uniaxial yield strength, p_y = 1.6 Y.
LIMITING_PRESSURE_FACTOR = 1.6


def limiting_pressure(yield_strength: float, factor: float = LIMITING_PRESSURE_FACTOR) -> float:
    """Thornton's limiting contact pressure p_y = factor Y in Pa (the issue: factor = 1.6)."""
    return factor * yield_strength


def yield_point(radius: float, e_star: float, pressure: float) -> tuple[float, float, float]:
    """Hertz contact at peak pressure p0: (a, delta, F) = (pi p0 R/(2E*), a^2/R, 2/3 pi a^2 p0) in m, m, N.

    Johnson sec. 3.4 (p0 = 2 E* a/(pi R)); used for Thornton's yield point (p0 = p_y) and for first yield.
    """
    a = math.pi * pressure * radius / (2.0 * e_star)
    return a, a * a / radius, 2.0 / 3.0 * math.pi * a * a * pressure


def restitution_closed_form(speed: npt.ArrayLike, yield_velocity: float) -> npt.NDArray[np.float64]:
    """Thornton 1997's coefficient of restitution for impact speed v and yield velocity v_y.

    e = (6 sqrt(3)/5)^(1/2) [1 - (v_y/v)^2/6]^(1/2) [(v_y/v) / (v_y/v + 2 (6/5 - (v_y/v)^2/5)^(1/2))]^(1/4)
    for v > v_y, and e = 1 for v <= v_y (elastic). Vectorised over v.
    """
    v = np.asarray(speed, dtype=float)
    with np.errstate(divide="ignore"):
        r = np.minimum(yield_velocity / np.abs(v), 1.0)  # v = 0 gives r = 1: elastic
    e = (math.sqrt(6.0 * math.sqrt(3.0) / 5.0) * np.sqrt(1.0 - r**2 / 6.0)
         * (r / (r + 2.0 * np.sqrt(6.0 / 5.0 - r**2 / 5.0))) ** 0.25)
    return np.where(r >= 1.0, 1.0, e)


@dataclass(frozen=True)
class ThorntonImpact:
    """Thornton 1997 elastic-perfectly plastic impact in the relative coordinates of the pair.

    Attributes:
        radius: Effective radius R in m (the ball radius on a flat).
        mass: Effective mass m in kg (the ball mass on a fixed floor).
        e_star: Contact modulus E* in Pa (`hertz.combined_modulus`).
        limiting_pressure: Thornton's limiting contact pressure p_y in Pa.
        speed: Impact (approach) speed v in m/s.
    """

    radius: float
    mass: float
    e_star: float
    limiting_pressure: float
    speed: float

    @classmethod
    def from_ball(cls, radius: float, density: float, youngs_modulus: float, poisson_ratio: float, speed: float,
                  yield_strength: float, pressure_factor: float = LIMITING_PRESSURE_FACTOR,
                  floor_youngs_modulus: float | None = None, floor_poisson_ratio: float | None = None,
                  floor_mass: float | None = None, floor_radius: float | None = None) -> ThorntonImpact:
        """A ball on a flat, rigid unless the floor's E and nu are given, of infinite mass unless floor_mass
        (kg: a free block; the effective mass m M / (m + M) then moves in the relative coordinate), flat unless
        floor_radius (m: a second sphere, 1/R* = 1/R + 1/R_f); p_y = factor Y. With a free floor the restitution
        is that of the relative speeds."""
        e_star = combined_modulus(youngs_modulus, poisson_ratio, floor_youngs_modulus, floor_poisson_ratio)
        m = sphere_mass(radius, density)
        if floor_mass is not None and math.isfinite(floor_mass):
            m = 1.0 / (1.0 / m + 1.0 / floor_mass)
        if floor_radius is not None:
            radius = 1.0 / (1.0 / radius + 1.0 / floor_radius)
        return cls(radius, m, e_star, limiting_pressure(yield_strength, pressure_factor), speed)

    @classmethod
    def thesis_case(cls, speed: float = 2.0, yield_strength: float = 2e9,
                    pressure_factor: float = LIMITING_PRESSURE_FACTOR, **floor) -> ThorntonImpact:
        """The thesis ball (R = 1 cm, lambda = 121 GPa, mu = 80.8 GPa, rho = 7850 kg/m^3), Y = 2 GPa."""
        e, nu = lame_to_young_poisson(121e9, 80.8e9)
        return cls.from_ball(0.01, 7850.0, e, nu, speed, yield_strength, pressure_factor, **floor)

    # -- yield point ----------------------------------------------------------------------------------------
    @property
    def stiffness(self) -> float:
        """Hertz constant k = 4/3 E* sqrt(R) in N/m^(3/2)."""
        return 4.0 / 3.0 * self.e_star * math.sqrt(self.radius)

    @property
    def yield_contact_radius(self) -> float:
        """a_y = pi p_y R / (2 E*) in m."""
        return yield_point(self.radius, self.e_star, self.limiting_pressure)[0]

    @property
    def yield_approach(self) -> float:
        """delta_y = a_y^2 / R in m."""
        return yield_point(self.radius, self.e_star, self.limiting_pressure)[1]

    @property
    def yield_force(self) -> float:
        """F_y = pi^3 p_y^3 R^2 / (6 E*^2) in N."""
        return yield_point(self.radius, self.e_star, self.limiting_pressure)[2]

    @property
    def plastic_slope(self) -> float:
        """dF/d(delta) = pi p_y R in N/m on the plastic branch."""
        return math.pi * self.limiting_pressure * self.radius

    @property
    def yield_velocity(self) -> float:
        """v_y = (4 F_y delta_y / (5 m))^(1/2) in m/s, from 1/2 m v_y^2 = 2/5 F_y delta_y."""
        return math.sqrt(4.0 * self.yield_force * self.yield_approach / (5.0 * self.mass))

    @property
    def is_plastic(self) -> bool:
        """True if the impact speed exceeds the yield velocity."""
        return self.speed > self.yield_velocity

    # -- loading --------------------------------------------------------------------------------------------
    def loading_force(self, delta: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """F(delta) in N on loading: Hertz to delta_y, then F_y + pi p_y R (delta - delta_y). Vectorised."""
        d = np.clip(np.asarray(delta, dtype=float), 0.0, None)
        dy = self.yield_approach
        return np.where(d <= dy, self.stiffness * d**1.5, self.yield_force + self.plastic_slope * (d - dy))

    def loading_work(self, delta: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Work int_0^delta F d(delta) in J of the loading curve. Vectorised."""
        d = np.clip(np.asarray(delta, dtype=float), 0.0, None)
        dy, fy = self.yield_approach, self.yield_force
        x = d - dy
        return np.where(d <= dy, 0.4 * self.stiffness * d**2.5,
                        0.4 * fy * dy + fy * x + 0.5 * self.plastic_slope * x * x)

    @property
    def kinetic_energy(self) -> float:
        """1/2 m v^2 in J."""
        return 0.5 * self.mass * self.speed**2

    @property
    def max_approach(self) -> float:
        """delta* in m, where the loading work equals 1/2 m v^2."""
        if not self.is_plastic:
            return (self.kinetic_energy / (0.4 * self.stiffness)) ** 0.4
        fy, k = self.yield_force, self.plastic_slope
        rest = self.kinetic_energy - 0.4 * fy * self.yield_approach
        # k/2 x^2 + F_y x - rest = 0, written without cancellation
        return self.yield_approach + 2.0 * rest / (fy + math.sqrt(fy * fy + 2.0 * k * rest))

    @property
    def max_force(self) -> float:
        """F* in N at the maximum approach."""
        return float(self.loading_force(self.max_approach))

    @property
    def max_contact_radius(self) -> float:
        """a* = sqrt(R delta*) in m (Thornton's contact radius on the plastic branch too)."""
        return math.sqrt(self.radius * self.max_approach)

    # -- unloading ------------------------------------------------------------------------------------------
    @property
    def unloading_radius(self) -> float:
        """R_p = 4 E* a*^3 / (3 F*) in m; R_p = R for an elastic impact."""
        if not self.is_plastic:
            return self.radius
        return 4.0 * self.e_star * self.max_contact_radius**3 / (3.0 * self.max_force)

    @property
    def residual_approach(self) -> float:
        """Permanent approach (dent) delta_r = delta* - (3 F* / (4 E* sqrt(R_p)))^(2/3) in m; 0 if elastic."""
        if not self.is_plastic:
            return 0.0
        return self.max_approach - self._elastic_recovery

    @property
    def _elastic_recovery(self) -> float:
        return (3.0 * self.max_force / (4.0 * self.e_star * math.sqrt(self.unloading_radius))) ** (2.0 / 3.0)

    def unloading_force(self, delta: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """F(delta) = 4/3 E* sqrt(R_p) (delta - delta_r)^(3/2) in N on unloading, 0 below delta_r. Vectorised."""
        d = np.asarray(delta, dtype=float)
        return (4.0 / 3.0 * self.e_star * math.sqrt(self.unloading_radius)
                * np.clip(d - self.residual_approach, 0.0, None) ** 1.5)

    @property
    def rebound_energy(self) -> float:
        """Elastic energy returned on unloading, 2/5 F* (delta* - delta_r), in J."""
        return 0.4 * self.max_force * (self.max_approach - self.residual_approach)

    @property
    def restitution(self) -> float:
        """e = (rebound energy / (1/2 m v^2))^(1/2) from the force-approach model."""
        if not self.is_plastic:
            return 1.0
        return math.sqrt(self.rebound_energy / self.kinetic_energy)

    @property
    def restitution_closed_form(self) -> float:
        """Thornton's closed form e(v_y/v) (`restitution_closed_form`)."""
        return float(restitution_closed_form(self.speed, self.yield_velocity))

    def force_approach_curve(self, num: int = 200) -> tuple[npt.NDArray[np.float64], ...]:
        """Hysteresis loop for plotting: (delta_load, F_load, delta_unload, F_unload) in m and N.

        Loading from 0 to delta* (with delta_y as a node when the impact is plastic), unloading from delta*
        down to delta_r; `num` points per branch.
        """
        d_load = np.linspace(0.0, self.max_approach, num)
        if self.is_plastic:
            d_load = np.unique(np.append(d_load, self.yield_approach))
        d_unload = np.linspace(self.max_approach, self.residual_approach, num)
        return d_load, self.loading_force(d_load), d_unload, self.unloading_force(d_unload)

    def time_history(self, rtol: float = 1e-10) -> ThorntonHistory:
        """Integrate m delta'' = -F(delta) through loading and unloading (scipy solve_ivp, DOP853).

        Loading follows `loading_force` until delta' = 0, unloading follows `unloading_force` until delta
        returns to delta_r. An independent check of `restitution` and the contact time of the model.
        """
        m = self.mass

        def load(t, y):
            return [y[1], -float(self.loading_force(y[0])) / m]

        def unload(t, y):
            return [y[1], -float(self.unloading_force(y[0])) / m]

        def turn(t, y):
            return y[1]

        def release(t, y):
            return y[0] - self.residual_approach

        turn.terminal, turn.direction = True, -1
        release.terminal, release.direction = True, -1
        t_end = 100.0 * self.max_approach / self.speed
        first = solve_ivp(load, (0.0, t_end), [0.0, self.speed], method="DOP853", events=turn,
                          rtol=rtol, atol=rtol * self.max_approach, dense_output=True)
        t1, y1 = first.t_events[0][0], first.y_events[0][0]
        second = solve_ivp(unload, (t1, t1 + t_end), [y1[0], 0.0], method="DOP853", events=release,
                           rtol=rtol, atol=rtol * self.max_approach, dense_output=True)
        t2, y2 = second.t_events[0][0], second.y_events[0][0]
        return ThorntonHistory(t1, t2, -y2[1] / self.speed, first.sol, second.sol, self)


@dataclass(frozen=True)
class ThorntonHistory:
    """Time integration of a `ThorntonImpact`: turning time, contact time and rebound.

    Attributes:
        max_compression_time: Time of maximum approach in s.
        contact_time: Time at which the approach returns to delta_r (separation) in s.
        restitution: Rebound speed over impact speed from the integration.
    """

    max_compression_time: float
    contact_time: float
    restitution: float
    _loading: object
    _unloading: object
    impact: ThorntonImpact

    def approach(self, t: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """delta(t) in m for 0 <= t <= contact_time (clipped outside)."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.contact_time)
        return np.where(t <= self.max_compression_time, self._loading(np.minimum(t, self.max_compression_time))[0],
                        self._unloading(np.maximum(t, self.max_compression_time))[0])

    def force(self, t: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Contact force F(t) in N; 0 outside [0, contact_time]."""
        t = np.asarray(t, dtype=float)
        d = self.approach(t)
        f = np.where(t <= self.max_compression_time, self.impact.loading_force(d), self.impact.unloading_force(d))
        return np.where((t < 0.0) | (t > self.contact_time), 0.0, f)


# -- first yield of the Hertz field ------------------------------------------------------------------------
@dataclass(frozen=True)
class FirstYield:
    """First yield under a Hertz pressure, von Mises on the axis (Johnson sec. 6.2).

    Attributes:
        pressure_ratio: p0 / Y at first yield.
        depth_ratio: Depth z / a of the yield point.
    """

    pressure_ratio: float
    depth_ratio: float


@lru_cache(maxsize=64)
def first_yield_on_axis(poisson_ratio: float) -> FirstYield:
    """p0/Y and z/a at first yield: the maximum of the von Mises stress on the axis from `hertz.stress_field`.

    On the axis sigma_rr = sigma_tt, so von Mises equals |sigma_zz - sigma_rr| = 2 tau_max (Tresca gives the
    same point). Johnson sec. 6.2: 0.62 p0 at 0.48 a for nu = 0.3, so p0 = 1.60 Y.
    """

    def minus_vm(z):
        return -float(von_mises(*stress_field(0.0, z, 1.0, 1.0, poisson_ratio)))

    res = minimize_scalar(minus_vm, bounds=(0.05, 2.0), method="bounded", options={"xatol": 1e-10})
    return FirstYield(float(-1.0 / res.fun), float(res.x))


@dataclass(frozen=True)
class FirstYieldContact:
    """Hertz contact at first yield (in m, m, N, Pa) and the impact speed that reaches it (m/s)."""

    contact_radius: float
    approach: float
    force: float
    pressure: float
    depth: float
    velocity: float


def first_yield_contact(radius: float, mass: float, e_star: float, poisson_ratio: float,
                        yield_strength: float) -> FirstYieldContact:
    """Contact radius, approach, force and peak pressure at first yield, and the yield velocity.

    p0 = (p0/Y) Y from `first_yield_on_axis(nu)` (nu of the body that yields), then `yield_point`, and
    v = (4 F delta / (5 m))^(1/2) from 1/2 m v^2 = 2/5 F delta (Johnson sec. 11.4 with p0 = 1.60 Y).
    """
    fy = first_yield_on_axis(poisson_ratio)
    p0 = fy.pressure_ratio * yield_strength
    a, delta, force = yield_point(radius, e_star, p0)
    return FirstYieldContact(a, delta, force, p0, fy.depth_ratio * a, math.sqrt(4.0 * force * delta / (5.0 * mass)))
