"""Theory curves and numbers of the report: Hertz's pressure and subsurface field over a contact (Johnson
sec. 3.4, 11.4), the quasi-static first yield and the thesis's Perzyna integral of that field (eq. 4.8)."""

from __future__ import annotations

import numpy as np

from .. import hertz, perzyna
from .run_data import RunData


def hertz_p0(force, a):
    """Hertz peak pressure p0 = 3F/(2 pi a^2) (Pa) for the force F (N) on the contact radius a (m)."""
    a = np.asarray(a, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(a > 0, 3.0 * np.asarray(force) / (2.0 * np.pi * a**2), 0.0)


def hertz_volume_integrals(a: float, p0: float, nu: float, yield_strength: float, n: int = 400):
    """Over the Hertz field of (a, p0): (max shear, von Mises max, volume above von Mises yield (m^3),
    1/2 int (P sigma - sigma) : sigma dV (J Pa)), on an n x n grid of r, depth in [0, 4a] with the 2 pi r
    weight (midpoint rule; the field beyond 4a is below yield for p0 < 10 sigma_y, as 0.31 p0 / (1 + 16)...
    decays like 1/d^2)."""
    from ..stress_measures import max_shear, von_mises

    if a <= 0 or p0 <= 0:
        return 0.0, 0.0, 0.0, 0.0
    h = 4.0 * a / n
    c = (np.arange(n) + 0.5) * h
    r, z = np.meshgrid(c, c, indexing="ij")
    rr, tt, zz, rz = hertz.stress_field(r, z, a, p0, nu)
    sig = np.stack([rr, zz, tt, rz], axis=-1)  # (rr, zz, thetatheta, rz) as in stress.py
    vm = von_mises(sig)
    dv = 2.0 * np.pi * r * h * h
    vol = float(dv[vm >= yield_strength].sum())
    rate = 0.5 * float((perzyna.plastic_power_density(sig, yield_strength) * dv).sum())
    return float(max_shear(sig).max()), float(vm.max()), vol, rate


def hertz_first_yield(run: RunData) -> float | None:
    """Time (s) at which the quasi-static Hertz field first reaches von Mises = sigma_y: of the j2 body that
    yields first, else of the ball at its yield strength (the thesis's level)."""
    if run.impact is None:
        return None
    from ..stress_measures import von_mises

    body = run.yielding_body()
    nu, ys = (body[2], body[1]) if body is not None else (run.nu, run.yield_strength)
    zeta = np.linspace(0, 2, 2001)
    s = hertz.stress_field(0.0, zeta, 1.0, 1.0, nu)
    vm_ratio = float(von_mises(np.stack([s[0], s[2], s[1], s[3]], axis=-1)).max())  # on the axis, / p0
    t = np.linspace(0, run.impact.contact_time / 2, 4001)
    f = run.impact.force_time_history(t)
    a = np.cbrt(3 * f * run.radius / (4 * run.e_star))
    hit = np.flatnonzero(vm_ratio * hertz_p0(f, a) >= ys)
    return float(t[hit[0]]) if hit.size else None


def hertz_perzyna_integral(run: RunData, n_times: int = 41) -> float:
    """int mu dE_p/dt dt (J Pa s) of the quasi-static Hertz field over the Hertz contact (eq. 4.8)."""
    tc = run.impact.contact_time
    t = np.linspace(0, tc, n_times)
    f = run.impact.force_time_history(t)
    a = np.cbrt(3 * f * run.radius / (4 * run.e_star))
    rates = [hertz_volume_integrals(ai, float(hertz_p0(fi, ai)), run.nu, run.yield_strength, n=160)[3]
             for fi, ai in zip(f, a, strict=True)]
    return perzyna.trapezoid(rates, t)
