"""Small-strain von Mises (J2) plasticity with linear isotropic hardening and Perzyna viscoplasticity.

The pointwise constitutive update (return map) at N quadrature points, pure numpy, vectorised over the points.
The finite element code evaluates the total strain at the quadrature points, calls `update` every Newton
iteration and assembles the residual from `J2Result.stress` and the Jacobian from `J2Result.tangent`.

Conventions
-----------
Axisymmetric components in the order (rr, zz, thetatheta, rz), stored as Mandel 4-vectors

    e = (e_rr, e_zz, e_tt, sqrt(2) e_rz),   s = (s_rr, s_zz, s_tt, sqrt(2) s_rz),

with e_rz the tensor shear strain (du_r/dz + du_z/dr) / 2, not the engineering one, so that sigma : eps = s . e
and |dev sigma| is the Euclidean norm of the Mandel deviator. Tangents are 4x4 Mandel matrices, ds = C de;
`to_mandel` / `from_mandel` convert from / to tensor components (the convention of
analysis/stress_measures.py). SI units: Pa, Pa s, s, J/m^3. Tension positive.

The 3D body (geometry/kinematics.py Solid3D) uses Mandel 6-vectors (xx, yy, zz, sqrt2 yz, sqrt2 xz, sqrt2 xy)
with 6x6 tangents: every function here takes either, by the length m of the last axis (4 or 6). In both the
normal components come first, so the trace is the sum of the first three entries and the algebra below is the
same (the return map is written in tensor invariants: it does not know the layout).

Model (thesis sec. 1.2.2-1.2.3)
-------------------------------
sigma = C : (eps - eps_p), C = lambda I (x) I + 2 mu I_4 (isotropic Hooke's law);
yield set K(alpha) = {sigma_vM <= Y + H alpha}, sigma_vM = sqrt(3/2) |dev sigma| (eq. 1.35), i.e. the cylinder
|dev sigma| <= R(alpha) = sqrt(2/3) (Y + H alpha);
Perzyna's law (eq. 1.32): d(eps_p)/dt = (sigma - P_K(sigma)) / eta, P_K the closest point projection onto
K(alpha) (eq. 1.37), so the flow is along n = dev sigma / |dev sigma| with rate (|dev sigma| - R)_+ / eta;
hardening: d(alpha)/dt = sqrt(2/3) |d(eps_p)/dt| (alpha the equivalent plastic strain; in uniaxial stress
alpha = |eps_p,zz| and the yield stress is Y + H alpha).

Backward Euler over a step dt (the closed form)
-----------------------------------------------
With the trial deviator s_tr = 2 mu dev(eps - eps_p_old) and the increment d_eps_p = dgamma n (dgamma >= 0),
the new deviator is s = s_tr - 2 mu dgamma n, so n = s_tr / |s_tr| (radial return) and |s| = |s_tr| - 2 mu dgamma;
R_new = R(alpha_old) + (2/3) H dgamma. Backward Euler of Perzyna's law, eta dgamma / dt = |s| - R_new, gives

    dgamma = (|s_tr| - R(alpha_old))_+ / (2 mu + 2H/3 + eta/dt)        (|dev| norm, thesis eta),

and eta -> 0 is the rate-independent radial return (|s| = R_new). In the von Mises form, with the equivalent
plastic strain increment dp = sqrt(2/3) dgamma, this reads dp = (sigma_vM,tr - Y - H alpha_old)
/ (3 mu + H + (3/2) eta / dt): the thesis's eta is 2/3 of the viscosity of the often used law
dp/dt = (sigma_vM - sigma_y) / eta' (so eta' = 3 eta / 2). Steady overstresses at a constant strain rate,
perfect plasticity: uniaxial sigma -> Y + (3/2) eta d(eps_zz)/dt, shear tau_rz -> Y/sqrt(3) + eta d(e_rz)/dt.

Consistent (algorithmic) tangent, differentiating the closed form above:

    C_alg = C - 2 mu [beta_t (P_dev - n n) + beta_n n n],  beta_t = 2 mu dgamma / |s_tr|,  beta_n = 2 mu / D,

D = 2 mu + 2H/3 + eta/dt; symmetric; beta_t = beta_n = 0 (C_alg = C) at elastic points. beta_n = 1 for
rate-independent perfect plasticity (no stiffness along n).

Incremental potential: the update minimises over d_eps_p (deviatoric) the convex function
psi(eps - eps_p) + H/2 alpha^2 + sqrt(2/3) Y |d_eps_p| + eta |d_eps_p|^2 / (2 dt), alpha = alpha_old
+ sqrt(2/3) |d_eps_p| (its stationarity condition is the backward Euler equation above), so its minimum

    omega(eps) = psi + H/2 alpha^2 + sqrt(2/3) Y dgamma + eta dgamma^2 / (2 dt)

is convex in eps with d omega / d eps = sigma (envelope theorem) and d^2 omega / d eps^2 = C_alg: an objective
for an energy minimisation of the step (TAO).

References: thesis eqs. 1.32, 1.35, 1.37; Simo & Hughes, Computational Inelasticity (1998), ch. 2-3
(radial return, consistent tangent, viscoplastic regularisation); Ortiz & Stainier, CMAME 171 (1999) 419-444
(variational constitutive updates).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..elastic_constants import bulk_modulus, lame_from_young, young_from_lame

SQRT2 = math.sqrt(2.0)
SQRT_2_3 = math.sqrt(2.0 / 3.0)
#: The Mandel vector lengths: 4 (axisymmetric: rr, zz, tt, rz) and 6 (3D: xx, yy, zz, yz, xz, xy).
COMPONENTS = (4, 6)


def identity(m: int = 4) -> npt.NDArray[np.float64]:
    """The identity tensor as a Mandel m-vector (ones on the three normal components)."""
    _check_components(m)
    return np.concatenate([np.ones(3), np.zeros(m - 3)])


def deviatoric_projector(m: int = 4) -> npt.NDArray[np.float64]:
    """P_dev = I - I (x) I / 3 as an m x m Mandel matrix (symmetric, idempotent)."""
    one = identity(m)
    return np.eye(m) - np.outer(one, one) / 3.0


def _mandel_scale(m: int) -> npt.NDArray[np.float64]:
    _check_components(m)
    return np.concatenate([np.ones(3), np.full(m - 3, SQRT2)])


def _check_components(m: int) -> None:
    if m not in COMPONENTS:
        raise ValueError(f"a Mandel vector has 4 (axisymmetric) or 6 (3D) components, got {m}")


#: The identity tensor as a Mandel 4-vector (axisymmetric).
IDENTITY = identity(4)
#: The deviatoric projector as a 4x4 Mandel matrix (axisymmetric); `deviatoric_projector(6)` in 3D.
P_DEV = deviatoric_projector(4)
_P_DEV = {m: deviatoric_projector(m) for m in COMPONENTS}
#: Below this fraction of plastic points `update` gathers them and works on the subset, above it on all points.
SUBSET_FRACTION = 0.125


@dataclass(frozen=True)
class J2Material:
    """Isotropic elasticity, von Mises yield, linear isotropic hardening, Perzyna viscosity (SI units)."""

    lame_lambda: float  # Pa
    lame_mu: float  # Pa (shear modulus)
    yield_strength: float  # Pa, initial uniaxial yield stress Y
    hardening_modulus: float = 0.0  # Pa, H: yield stress Y + H alpha
    viscoplastic_viscosity: float = 0.0  # Pa s, Perzyna's eta of thesis eq. 1.32; 0 = rate independent

    def __post_init__(self) -> None:
        if not self.lame_mu > 0.0:
            raise ValueError(f"lame_mu must be > 0, got {self.lame_mu}")
        if not self.lame_lambda > -2.0 / 3.0 * self.lame_mu:
            raise ValueError(f"lame_lambda must be > -2/3 lame_mu (positive bulk modulus), got {self.lame_lambda}")
        if not self.yield_strength > 0.0:
            raise ValueError(f"yield_strength must be > 0, got {self.yield_strength}")
        if not self.hardening_modulus >= 0.0:
            raise ValueError(f"hardening_modulus must be >= 0, got {self.hardening_modulus}")
        if not self.viscoplastic_viscosity >= 0.0:
            raise ValueError(f"viscoplastic_viscosity must be >= 0, got {self.viscoplastic_viscosity}")

    @classmethod
    def from_youngs(cls, youngs_modulus: float, poisson_ratio: float, yield_strength: float,
                    hardening_modulus: float = 0.0, viscoplastic_viscosity: float = 0.0) -> J2Material:
        """The material from Young's modulus E (Pa) and Poisson's ratio nu instead of the Lame constants."""
        return cls(*lame_from_young(youngs_modulus, poisson_ratio), yield_strength, hardening_modulus,
                   viscoplastic_viscosity)

    @property
    def bulk_modulus(self) -> float:
        """K = lambda + 2 mu / 3, Pa."""
        return bulk_modulus(self.lame_lambda, self.lame_mu)

    @property
    def youngs_modulus(self) -> float:
        """E, Pa."""
        return young_from_lame(self.lame_lambda, self.lame_mu)[0]

    @property
    def poisson_ratio(self) -> float:
        return young_from_lame(self.lame_lambda, self.lame_mu)[1]


@dataclass
class J2Result:
    """What `update` returns; arrays over the N points, Mandel components (m = 4: rr, zz, tt, sqrt(2) rz;
    m = 6 in 3D: xx, yy, zz, sqrt2 yz, sqrt2 xz, sqrt2 xy)."""

    stress: npt.NDArray[np.float64]  # (N, m) Pa, sigma at the end of the step
    eps_p: npt.NDArray[np.float64]  # (N, m) plastic strain at the end of the step (deviatoric)
    alpha: npt.NDArray[np.float64]  # (N,) equivalent plastic strain at the end of the step
    plastic: npt.NDArray[np.bool_]  # (N,) True where the trial stress is outside K(alpha_old)
    dgamma: npt.NDArray[np.float64]  # (N,) |eps_p - eps_p_old| (Mandel norm), 0 at elastic points
    normal: npt.NDArray[np.float64]  # (N, m) flow direction n = dev sigma / |dev sigma|, 0 at elastic points
    beta_t: npt.NDArray[np.float64]  # (N,) tangent factors: C_alg = C - 2 mu [beta_t (P_dev - n n) + beta_n n n]
    beta_n: npt.NDArray[np.float64]  # (N,)
    tangent: npt.NDArray[np.float64] | None = None  # (N, m, m) Pa, consistent tangent C_alg (ds = C_alg de)
    psi: npt.NDArray[np.float64] | None = None  # (N,) J/m^3, elastic energy 1/2 (eps - eps_p) : C : (eps - eps_p)
    hardening_energy: npt.NDArray[np.float64] | None = None  # (N,) J/m^3, 1/2 H alpha^2
    omega: npt.NDArray[np.float64] | None = None  # (N,) J/m^3, incremental potential, d omega / d eps = stress


def to_mandel(t: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Tensor components (rr, zz, tt, rz), or (xx, yy, zz, yz, xz, xy), in the last axis (strain or stress) to
    Mandel (the shears times sqrt 2)."""
    t = np.asarray(t, dtype=float)
    return t * _mandel_scale(t.shape[-1])


def from_mandel(m: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Mandel components (the shears times sqrt 2) in the last axis to tensor components."""
    m = np.asarray(m, dtype=float)
    return m / _mandel_scale(m.shape[-1])


def elastic_tangent(material: J2Material, m: int = 4) -> npt.NDArray[np.float64]:
    """Hooke's law C = lambda I (x) I + 2 mu I_4 as an m x m Mandel matrix (m = 4 axisymmetric, 6 in 3D), Pa."""
    one = identity(m)
    return material.lame_lambda * np.outer(one, one) + 2.0 * material.lame_mu * np.eye(m)


def von_mises(stress: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """sigma_vM = sqrt(3/2) |dev sigma| (thesis eq. 1.35) of Mandel stresses (..., m), Pa."""
    s = np.asarray(stress, dtype=float)
    d = s @ _P_DEV[s.shape[-1]]
    return np.sqrt(1.5 * np.einsum("...i,...i->...", d, d))


def yield_function(stress: npt.ArrayLike, alpha: npt.ArrayLike, material: J2Material) -> npt.NDArray[np.float64]:
    """f = sigma_vM - (Y + H alpha), Pa: <= 0 inside the yield set K(alpha)."""
    return von_mises(stress) - (material.yield_strength + material.hardening_modulus * np.asarray(alpha, float))


def plastic_work_increment(stress_old: npt.ArrayLike, stress_new: npt.ArrayLike, eps_p_old: npt.ArrayLike,
                           eps_p_new: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Plastic work density of a step by the trapezoidal rule, 1/2 (s_old + s_new) . (eps_p_new - eps_p_old), J/m^3.

    Why this form: the time scheme averages the internal force over the step, M (v1 - v0) = -dt/2 (f(u0) + f(u1))
    + dt f_ext with u1 - u0 = dt/2 (v0 + v1) and f(u) = int B^T sigma(u) dV. Multiplying by (v0 + v1)/2 gives
    KE1 - KE0 = -int 1/2 (sigma0 + sigma1) : (eps1 - eps0) dV + W_ext exactly. Split eps = eps_e + eps_p with
    sigma = C : eps_e: 1/2 (sigma0 + sigma1) : (eps_e1 - eps_e0) = 1/2 (eps_e0 + eps_e1) : C : (eps_e1 - eps_e0)
    = psi1 - psi0, since C is symmetric (the cross terms cancel). What is left is this increment, so

        KE1 + int psi1 dV + W_p1 = KE0 + int psi0 dV + W_p0 + W_ext

    holds to round-off and the linear solver's tolerance (with the same quadrature as the internal force).
    W_p holds the stored hardening energy 1/2 H alpha^2 and the dissipation; s_new . d_eps_p alone (backward
    Euler's work) would not close the identity. Unlike that, this increment is not sign definite in general
    (a large change of stress direction within one step).
    """
    so = np.asarray(stress_old, dtype=float)
    sn = np.asarray(stress_new, dtype=float)
    dp = np.asarray(eps_p_new, dtype=float) - np.asarray(eps_p_old, dtype=float)
    return 0.5 * np.einsum("...i,...i->...", so + sn, dp)


def update(eps: npt.ArrayLike, eps_p_old: npt.ArrayLike, alpha_old: npt.ArrayLike, material: J2Material,
           dt: float = 0.0, *, tangent: bool = True, energies: bool = True,
           tangent_out: npt.NDArray[np.float64] | None = None) -> J2Result:
    """Backward-Euler return map of Perzyna J2 viscoplasticity (thesis eq. 1.32 with 1.37) at N points.

    Args:
        eps: total strain at the end of the step, (N, m) Mandel, m = 4 (axisymmetric) or 6 (3D).
        eps_p_old: plastic strain at the start of the step, (N, m) Mandel, deviatoric (as this function
            returns it).
        alpha_old: equivalent plastic strain at the start of the step, (N,), >= 0.
        material: the material.
        dt: step, s; needed (> 0) only if material.viscoplastic_viscosity > 0.
        tangent: also return the consistent tangent (N, m, m): C at elastic points, C_alg (module docstring)
            at plastic ones.
        energies: also return psi, hardening_energy and omega (N,), J/m^3.
        tangent_out: an optional (N, m, m) float64 C-contiguous array the tangent is written into (and
            returned), to save a 16 N-double allocation per call.

    Returns:
        J2Result. The inputs are not modified. A point is plastic where |s_tr| > R(alpha_old) strictly.

    Cost: a few passes over (N, 4) arrays, plus one over (N, 4, 4) to write C if a tangent is asked for; the
    plastic points are gathered and their work done on the subset while they are few (below
    `SUBSET_FRACTION` of N), else on all points with masks (numpy's fancy indexing costs more than the
    arithmetic then).
    """
    eps = np.asarray(eps, dtype=float)
    eps_p_old = np.asarray(eps_p_old, dtype=float)
    alpha_old = np.asarray(alpha_old, dtype=float)
    if eps.ndim != 2 or eps.shape[1] not in COMPONENTS:
        raise ValueError(f"eps must have shape (N, 4) or (N, 6), got {eps.shape}")
    n_pts, m = eps.shape
    if eps_p_old.shape != eps.shape or alpha_old.shape != (n_pts,):
        raise ValueError(f"eps_p_old must be {eps.shape} and alpha_old ({n_pts},), got {eps_p_old.shape} and "
                         f"{alpha_old.shape}")
    if tangent_out is not None and (tangent_out.shape != (n_pts, m, m) or tangent_out.dtype != np.float64):
        raise ValueError(f"tangent_out must be float64 of shape {(n_pts, m, m)}, got {tangent_out.dtype} "
                         f"{tangent_out.shape}")
    mu, kappa = material.lame_mu, material.bulk_modulus
    h, eta = material.hardening_modulus, material.viscoplastic_viscosity
    if eta > 0.0 and not dt > 0.0:
        raise ValueError(f"a Perzyna viscosity {eta} Pa s needs a step dt > 0, got {dt}")
    denom = 2.0 * mu + 2.0 / 3.0 * h + (eta / dt if eta > 0.0 else 0.0)  # D of the module docstring

    # Trial state; `s` is the one (N, m) work array: the trial deviator, then the new deviator, then the stress.
    s = eps - eps_p_old
    tr = s[:, 0] + s[:, 1] + s[:, 2]  # tr(eps - eps_p) = tr(eps - eps_p_new): eps_p is deviatoric
    s *= 2.0 * mu
    mean = (2.0 * mu / 3.0) * tr
    for i in range(3):  # column by column: numpy is slow on broadcasts with an inner length of 3 or 4
        s[:, i] -= mean
    norm = np.sqrt(np.einsum("ij,ij->i", s, s))
    over = norm - SQRT_2_3 * (material.yield_strength + h * alpha_old)
    plastic = over > 0.0
    idx = np.flatnonzero(plastic)

    dgamma = np.zeros(n_pts)
    beta_t = np.zeros(n_pts)
    beta_n = np.zeros(n_pts)
    if idx.size == 0:
        eps_p, alpha, normal = eps_p_old.copy(), alpha_old.copy(), np.zeros((n_pts, m))
    elif idx.size < SUBSET_FRACTION * n_pts:  # few plastic points: work on the gathered subset
        inv = 1.0 / norm[idx]
        dg = over[idx] / denom
        n = s[idx] * inv[:, None]
        bt = (2.0 * mu) * dg * inv
        s[idx] *= (1.0 - bt)[:, None]
        eps_p, alpha, normal = eps_p_old.copy(), alpha_old.copy(), np.zeros((n_pts, m))
        eps_p[idx] += dg[:, None] * n
        alpha[idx] += SQRT_2_3 * dg
        dgamma[idx], beta_t[idx], beta_n[idx], normal[idx] = dg, bt, 2.0 * mu / denom, n
    else:  # many: on all points, with factors that vanish at the elastic ones
        inv = np.divide(1.0, norm, out=np.zeros(n_pts), where=plastic)
        np.divide(over, denom, out=dgamma, where=plastic)
        normal = s * inv[:, None]
        np.multiply((2.0 * mu) * dgamma, inv, out=beta_t)
        beta_n[idx] = 2.0 * mu / denom
        s *= (1.0 - beta_t)[:, None]
        eps_p = eps_p_old + dgamma[:, None] * normal
        alpha = alpha_old + SQRT_2_3 * dgamma
    psi = 0.5 * kappa * tr**2 + (norm - (2.0 * mu) * dgamma) ** 2 / (4.0 * mu) if energies else None
    np.multiply(kappa, tr, out=mean)
    for i in range(3):
        s[:, i] += mean
    result = J2Result(stress=s, eps_p=eps_p, alpha=alpha, plastic=plastic, dgamma=dgamma, normal=normal,
                      beta_t=beta_t, beta_n=beta_n)

    if tangent:
        result.tangent = consistent_tangent(result, material, tangent_out)
    if energies:
        result.psi = psi
        result.hardening_energy = 0.5 * h * alpha**2
        dissip = SQRT_2_3 * material.yield_strength * dgamma
        if eta > 0.0:
            dissip += eta / (2.0 * dt) * dgamma**2
        result.omega = psi + result.hardening_energy + dissip
    return result


def consistent_tangent(result: J2Result, material: J2Material,
                       out: npt.NDArray[np.float64] | None = None) -> npt.NDArray[np.float64]:
    """The consistent tangent (N, m, m) of an update (`update(..., tangent=False)` then this gives the same
    array as `update(..., tangent=True)`): C at the elastic points, C - 2 mu [beta_t (P_dev - n n) + beta_n n n]
    at the plastic ones. `out` is reused when given."""
    mu = material.lame_mu
    n_pts, m = result.stress.shape
    c_el = elastic_tangent(material, m)
    tan = np.empty((n_pts, m, m)) if out is None else out
    idx = np.flatnonzero(result.plastic)
    beta_t, beta_n, normal = result.beta_t, result.beta_n, result.normal
    if idx.size == 0:
        tan[...] = c_el
    elif idx.size < SUBSET_FRACTION * n_pts:
        tan[...] = c_el
        tan[idx] = _plastic_tangent(c_el, normal[idx], (2.0 * mu) * beta_t[idx],
                                    (2.0 * mu) * (beta_n[idx] - beta_t[idx]))
    else:
        _plastic_tangent(c_el, normal, (2.0 * mu) * beta_t, (2.0 * mu) * (beta_n - beta_t), out=tan)
    return tan


def _plastic_tangent(c_el: npt.NDArray[np.float64], n: npt.NDArray[np.float64], a: npt.NDArray[np.float64],
                     b: npt.NDArray[np.float64], out: npt.NDArray[np.float64] | None = None
                     ) -> npt.NDArray[np.float64]:
    """c_el - a_k P_dev - b_k n_k n_k^T for M points, (M, m, m); exactly symmetric, exactly c_el where a = b = 0.

    Built one component at a time on contiguous length-M rows (numpy is slow on (M, m, m) broadcasts with
    inner length m), then transposed into the point-major layout in one copy.
    """
    npts, m = n.shape
    p_dev = _P_DEV[m]
    nt = np.ascontiguousarray(n.T)
    bnt = nt * b
    comp = np.empty((m, m, npts))
    for i in range(m):
        for j in range(i, m):
            x = comp[i, j]
            np.multiply(bnt[i], nt[j], out=x)
            np.negative(x, out=x)
            if p_dev[i, j] != 0.0:
                x -= p_dev[i, j] * a
            x += c_el[i, j]
            if j != i:
                comp[j, i] = x
    if out is None:
        out = np.empty((npts, m, m))
    out[...] = comp.transpose(2, 0, 1)
    return out
