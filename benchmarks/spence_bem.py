"""Spence's problem (1975, "The Hertz contact problem with finite friction"; Johnson, Contact Mechanics sec. 5.5)
solved independently of the finite element model: an elastic half-space (E, nu) indented by a rigid paraboloid
z = r^2 / (2 R) under a growing load, with Coulomb friction mu on the interface, by a boundary element method on
rings. The elastic ball on the rigid floor is the same problem (Hertz's half-space approximation, a / R << 1).

    python3 benchmarks/spence_bem.py                        # c/a against mu / beta, nu = 0.3, and nu at fixed mu / beta
    python3 benchmarks/spence_bem.py --mu 0.1 0.2 0.3 --nu 0.3 --elements 200

Surface displacements of the half-space (Johnson ch. 3; u_z positive into the solid, u_r outward) under ring loads
of unit total force on the ring of radius s, at radius r, from Boussinesq's and Cerruti's point solutions integrated
round the ring (rho^2 = r^2 + s^2 - 2 r s cos(phi)):

    normal ring -> u_z:  (1 - nu^2) / (pi E) (1 / 2 pi) int dphi / rho
    normal ring -> u_r:  -(1 - 2 nu)(1 + nu) / (2 pi E r)   for s < r, 0 for s > r (the enclosed load)
    radial ring -> u_r:  (1 + nu) / (2 pi E) (1 / 2 pi) int [2 (1 - nu) cos(phi) / rho + 2 nu (e . d)(d_x) / rho^3]
                         dphi, where the second term integrates to zero round the ring (checked below)
    radial ring -> u_z:  by Betti's reciprocity, the normal ring's u_r with r and s exchanged:
                         -(1 - 2 nu)(1 + nu) / (2 pi E s) for r < s, 0 for r > s

so every coupling term is 2 beta = (1 - 2 nu) / (1 - nu) times the direct compliance's factor (1 - nu^2) / E: the
problem depends on mu / beta, and on beta itself only through the effect of the shear on the normal pressure
(dropped in Goodman's approximation, --goodman). The phi integrals are complete elliptic integrals (m = 4 r s /
(r + s)^2): int dphi / rho = 4 K(m) / (r + s), int cos(phi) / rho dphi = 4 [(r^2 + s^2) K(m) - (r + s)^2 E(m)] /
(2 r s (r + s)).

Piecewise-constant tractions p_j (normal) and q_j (radial, outward on the half-space) on N equal annuli, displacements
at their mid-radii; the load grows by the indentation delta in equal increments. Each increment solves, on the
contact set (p > 0), u_z = delta - r^2 / (2 R), and for the shear: stick where the increment of u_r vanishes, slip
where |q| = mu p against the increment's slip, by an active set on the normal contact and a fixed point on the slip
forces (as the finite element step does, solve/active_set.py), until the sets repeat. c is the outer edge of the
outermost sticking ring, a that of the outermost loaded one: with Spence's self-similarity c/a holds while the load
grows. Dimensionless (E = R = 1). Serial numpy/scipy; about a second for 200 rings.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from scipy import integrate, special


def _phi_integrals(r: float, s: float) -> tuple[float, float]:
    """(int dphi / rho, int cos(phi) / rho dphi) over 0 .. 2 pi, by the complete elliptic integrals."""
    m = 4.0 * r * s / (r + s) ** 2
    m1 = ((r - s) / (r + s)) ** 2  # 1 - m, exact near the ring (K ~ log(4 / sqrt(1 - m)))
    K, E = special.ellipkm1(m1), special.ellipe(m)
    i0 = 4.0 * K / (r + s)
    if m < 1e-4:  # far from the ring: 1 / rho = A^(-1/2) (1 + (B / 2A) cos(phi) + ...), A = r^2 + s^2, B = 2 r s
        return i0, math.pi * r * s / (r * r + s * s) ** 1.5
    i1 = 4.0 * ((r * r + s * s) * K - (r + s) ** 2 * E) / (2.0 * r * s * (r + s))
    return i0, i1


def _ring_integral(f, r: float, s1: float, s2: float) -> float:
    """int_s1^s2 f(r, s) s ds, the log singularity at s = r (if inside) split off."""
    parts = [(s1, r), (r, s2)] if s1 < r < s2 else [(s1, s2)]
    return sum(integrate.quad(lambda s: f(r, s) * s, lo, hi, limit=200, epsabs=0.0, epsrel=1e-10)[0]
               for lo, hi in parts)


def influence(edges: np.ndarray, nu: float) -> dict[str, np.ndarray]:
    """The displacements at the mid-radii of unit uniform tractions on the annuli (E = 1): zp (u_z from p),
    rp (u_r from p), rq (u_r from q), zq (u_z from q)."""
    r = 0.5 * (edges[:-1] + edges[1:])
    n = r.size
    zp, rq = np.zeros((n, n)), np.zeros((n, n))
    for i, ri in enumerate(r):
        for j in range(n):
            s1, s2 = edges[j], edges[j + 1]
            zp[i, j] = (1 - nu * nu) / math.pi * _ring_integral(lambda a, b: _phi_integrals(a, b)[0], ri, s1, s2)
            rq[i, j] = (1 + nu) / (2 * math.pi) * 2 * (1 - nu) * _ring_integral(
                lambda a, b: _phi_integrals(a, b)[1], ri, s1, s2)
    c = (1 - 2 * nu) * (1 + nu)
    lo, hi = edges[:-1][None, :], edges[1:][None, :]
    rr = r[:, None]
    # u_r at r of a uniform p on [s1, s2]: -(c / (2 pi r)) times the enclosed load p pi (clip(r)^2 - s1^2)
    rp = -c / (2.0 * rr) * (np.clip(rr, lo, hi) ** 2 - lo**2)
    # u_z at r of a uniform q on [s1, s2]: int -(c / (2 pi s)) H(s - r) 2 pi s ds = -c (s2 - clip(r))
    zq = -c * (hi - np.clip(rr, lo, hi))
    return {"zp": zp, "rp": rp, "rq": rq, "zq": zq, "r": r}


def check_cerruti_ring(nu: float = 0.3) -> float:
    """The largest |int 2 nu (e . d) d_x / rho^3 dphi| over some (r, s) against int |...| (zero round the ring)."""
    worst = 0.0
    for r, s in ((0.3, 0.7), (1.0, 0.5), (0.9, 1.1)):
        phi = np.linspace(0.0, 2.0 * np.pi, 200001)
        d = np.array([r - s * np.cos(phi), -s * np.sin(phi)])
        rho = np.hypot(d[0], d[1])
        f = (r * np.cos(phi) - s) * d[0] / rho**3
        worst = max(worst, abs(np.trapezoid(f, phi)) / np.trapezoid(np.abs(f), phi))
        i0, i1 = _phi_integrals(r, s)
        assert abs(np.trapezoid(1.0 / rho, phi) - i0) < 1e-8 * i0
        assert abs(np.trapezoid(np.cos(phi) / rho, phi) - i1) < 1e-8 * abs(i1)
    return worst


def spence(mu: float, nu: float, elements: int = 200, steps: int = 60, goodman: bool = False,
           kernels: dict | None = None) -> dict:
    """Load the half-space from delta = 0 to a contact radius of 0.8 of the mesh, return c/a per increment."""
    a_max = 1.0  # the last contact radius (R = 1: a = sqrt(R delta) for Hertz)
    edges = np.linspace(0.0, 1.25 * a_max, elements + 1)
    ker = kernels if kernels is not None else influence(edges, nu)
    zp, rp, rq, zq, r = ker["zp"], ker["rp"], ker["rq"], ker["zq"], ker["r"]
    if goodman:
        zq = np.zeros_like(zq)
    n = r.size
    p, q = np.zeros(n), np.zeros(n)
    stick = np.zeros(n, dtype=bool)
    ratios, radii = [], []
    for k in range(1, steps + 1):
        delta = (a_max * k / steps) ** 2  # a grows linearly in k (Hertz)
        target = delta - 0.5 * r * r
        ur_old = rp @ p + rq @ q
        active = p > 0.0
        if not active.any():
            active[0] = True
        slip_force = q.copy()
        for _ in range(500):
            # unknowns: p on the active set, q on the sticking set; slip rings carry q = slip_force
            A_ = np.flatnonzero(active)
            S_ = np.flatnonzero(active & stick)
            L_ = np.flatnonzero(active & ~stick)
            qq = np.where(active & ~stick, slip_force, 0.0)
            # u_z(A) = zp[A, A] p_A + zq[A, S] q_S + zq[A, L] q_L = target_A
            # u_r(S) - ur_old(S) = rp[S, A] p_A + rq[S, S] q_S + rq[S, L] q_L - ur_old(S) = 0
            na, ns = A_.size, S_.size
            M = np.zeros((na + ns, na + ns))
            rhs = np.zeros(na + ns)
            M[:na, :na] = zp[np.ix_(A_, A_)]
            M[:na, na:] = zq[np.ix_(A_, S_)]
            rhs[:na] = target[A_] - zq[np.ix_(A_, L_)] @ qq[L_]
            M[na:, :na] = rp[np.ix_(S_, A_)]
            M[na:, na:] = rq[np.ix_(S_, S_)]
            rhs[na:] = ur_old[S_] - rq[np.ix_(S_, L_)] @ qq[L_]
            sol = np.linalg.solve(M, rhs)
            p_new = np.zeros(n)
            p_new[A_] = sol[:na]
            q_new = qq.copy()
            q_new[S_] = sol[na:]
            uz = zp @ p_new + zq @ q_new
            ur = rp @ p_new + rq @ q_new
            slip = ur - ur_old
            new_active = np.where(active, p_new > 0.0, uz < target - 1e-14)
            bound = mu * np.maximum(p_new, 0.0)
            # stick while |q| <= mu p; a slipping ring stays slipping while its slip opposes its force
            new_stick = new_active & np.where(stick, np.abs(q_new) <= bound, q_new * slip > 0.0)
            new_stick &= new_active
            new_slip_force = np.where(new_active & ~new_stick,
                                      np.where(stick, np.sign(q_new), -np.sign(slip)) * bound, 0.0)
            change = np.abs(new_slip_force - slip_force).max(initial=0.0)
            settled = (np.array_equal(new_active, active) and np.array_equal(new_stick, stick)
                       and change <= 1e-12 * max(bound.max(initial=0.0), 1e-300))
            active, stick, slip_force = new_active, new_stick, new_slip_force
            if settled:
                break
        else:
            raise RuntimeError(f"increment {k}: the sets did not settle")
        p, q = p_new, np.where(active, q_new, 0.0)
        a = edges[1:][active].max() if active.any() else 0.0
        c = edges[1:][stick & active].max() if (stick & active).any() else 0.0
        radii.append(a)
        ratios.append(c / a if a > 0 else 0.0)
    return {"c_over_a": np.array(ratios), "a": np.array(radii), "p": p, "q": q, "r": r}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--nu", type=float, nargs="*", default=[0.3])
    ap.add_argument("--mu-over-beta", type=float, nargs="*", default=[0.175, 0.35, 0.7, 1.05, 1.75])
    ap.add_argument("--elements", type=int, default=200)
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--goodman", action="store_true")
    args = ap.parse_args()
    print(f"Cerruti's nu term round a ring: {check_cerruti_ring():.1e} of its absolute integral (zero)")
    for nu in args.nu:
        beta = (1 - 2 * nu) / (2 * (1 - nu))
        edges = np.linspace(0.0, 1.25, args.elements + 1)
        ker = influence(edges, nu)
        for mb in args.mu_over_beta:
            out = spence(mb * beta, nu, args.elements, args.steps, args.goodman, ker)
            ca = out["c_over_a"]
            mid = ca[args.steps // 4: 3 * args.steps // 4]
            print(f"nu {nu:.3f} beta {beta:.4f} mu {mb * beta:.4f} mu/beta {mb:.3f}: c/a median {np.median(mid):.4f} "
                  f"(range {mid.min():.4f} .. {mid.max():.4f} over the middle half of the loading)", flush=True)


if __name__ == "__main__":
    main()
