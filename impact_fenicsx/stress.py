"""Stresses of the elastic ball: recovery from the displacement, yield criteria, and the run's stress monitor.

The stress of a displacement is Hooke's law of its axisymmetric strain (thesis eq. 2.29 with 2.28, see
`axisymmetric.py`). For P1 elements the gradient is constant in each cell, so a "stress at a point" needs a
recovery rule (`RECOVERY_METHODS`):

* ``nodal_average``: the thesis's rule (sec. 3.4.3): the cell values (at the cell midpoint) averaged over
  the cells around each vertex, unweighted; a P1 field.
* ``l2_projection``: the L2 projection into P1 in the axisymmetric measure 2 pi r dr dz, with the lumped
  (default) or consistent mass; a P1 field.
* ``quadrature``: the values at the cell midpoint (P1; the gradient is constant there) or at the points of the
  degree 2 rule (P2); no smoothing. The default, and what the summary uses unless the scene says otherwise.

Every method samples the stress at points with volume weights (quadrature: w_q |det J| 2 pi r_q; nodal fields:
the lumped 2 pi int phi_i r dx), so maxima, the volume above yield and the Perzyna integral (4.8) are sums
over points whatever the method.

Yield (thesis sec. 1.2.3): von Mises, sigma_vM >= sigma_y (eq. 1.35), is the criterion of `first_yield_time`
and the yield volume, the one the Perzyna projection (1.37) uses; Tresca (eq. 1.34) is max shear >= sigma_y/2
and is reported beside it, as is the thesis's Fig. 4.5 comparison of the max shear with sigma_y itself.

Stress components are ordered (rr, zz, thetatheta, rz) in the last axis of every array, tension positive, Pa.
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np
import numpy.typing as npt

from . import perzyna
from .output import has_frames_after

log = logging.getLogger(__name__)

RECOVERY_METHODS = ("nodal_average", "l2_projection", "quadrature")
COMPONENTS = ("rr", "zz", "thetatheta", "rz")
#: Times after first contact (s) of the field snapshots: the stress wave (thesis Fig. 4.2) and the max shear
#: contours (Figs. 4.6-4.7).
WAVE_TIMES = (0.2e-6, 1.2e-6, 2.2e-6, 3.2e-6)
CONTOUR_TIMES = (2.6e-6, 5e-6, 10e-6, 15e-6)
HISTORY_COLUMNS = (
    "time", "max_shear", "max_shear_r", "max_shear_z", "max_von_mises", "max_von_mises_r", "max_von_mises_z",
    "yield_volume", "perzyna_rate_times_mu", "contact_radius", "contact_force", "yield_volume_tresca",
    "contact_nodes",
)
COMPARISON_COLUMNS = ("time", "method", "max_shear", "max_shear_r", "max_shear_z", "max_von_mises",
                      "yield_volume", "perzyna_rate_times_mu")
XDMF_FIELDS = ("stress", "max_shear", "von_mises", "contact_pressure")
#: Version of `StressMonitor.state()`, checked by `restore`.
STATE_VERSION = 1
#: Wave front level, as a fraction of the far-field P-wave amplitude d |sigma| = dF/dt / (4 pi c_L) of a
#: contact force rising at the mean Hertz loading rate dF/dt = 2 F_max / t_c (see `wave_front_distance`).
WAVE_LEVEL = 0.3
#: The levels over which the spread of the measured speed is reported.
WAVE_LEVEL_SPREAD = (0.1, 1.0)
#: Half-angle of the cone about the axis, at the south pole, in which the wave front is tracked.
WAVE_CONE = math.radians(30.0)


# ---------------------------------------------------------------------------------------- pointwise measures
def principal_stresses(sigma: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Principal stresses (..., 3) in Pa, in descending order.

    Two are the eigenvalues of the (r, z) block, the third is sigma_thetatheta (tau_rt = tau_zt = 0).
    """
    s = np.asarray(sigma, dtype=float)
    mean = 0.5 * (s[..., 0] + s[..., 1])
    rad = np.hypot(0.5 * (s[..., 0] - s[..., 1]), s[..., 3])
    return -np.sort(-np.stack([mean + rad, mean - rad, s[..., 2]], axis=-1), axis=-1)


def max_shear(sigma: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Tresca maximum shear stress 1/2 max |sigma_i - sigma_j| in Pa (thesis eq. 1.34)."""
    p = principal_stresses(sigma)
    return 0.5 * (p[..., 0] - p[..., 2])


def von_mises(sigma: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Von Mises stress sqrt(1/2 [(s1-s2)^2 + (s2-s3)^2 + (s3-s1)^2]) in Pa (thesis eq. 1.35).

    From the components: sqrt(1/2 [(rr-zz)^2 + (zz-tt)^2 + (tt-rr)^2] + 3 rz^2), no eigenvalues needed.
    """
    s = np.asarray(sigma, dtype=float)
    rr, zz, tt, rz = s[..., 0], s[..., 1], s[..., 2], s[..., 3]
    return np.sqrt(0.5 * ((rr - zz) ** 2 + (zz - tt) ** 2 + (tt - rr) ** 2) + 3.0 * rz**2)


# ---------------------------------------------------------------------------------------- recovery
class StressRecovery:
    """The stress of a displacement by one of `RECOVERY_METHODS`, at the method's sample points. Collective.

    Attributes (owned points of this rank): points (n, 2) as (r, z) in m, weights (n,) volumes in m^3 (their
    sum is the ball's volume), point_cells (n,) the local cell of each quadrature point (-1 for nodal
    fields); `nodal` is True for the P1 methods.
    """

    def __init__(self, V, lmbda: float, mu: float, method: str = "quadrature", mass: str = "lumped"):
        import basix
        import ufl
        from dolfinx import fem

        from .axisymmetric import TWO_PI, radial_coordinate, strain, stress, volume_measure

        if method not in RECOVERY_METHODS:
            raise ValueError(f"stress recovery {method!r}: allowed {', '.join(RECOVERY_METHODS)}")
        if mass not in ("lumped", "consistent"):
            raise ValueError(f"projection mass {mass!r}: allowed 'lumped', 'consistent'")
        msh = V.mesh
        self.method, self.mass = method, mass
        self.msh = msh
        self.comm = msh.comm
        self.nodal = method != "quadrature"
        self.u = fem.Function(V, name="displacement")
        r = radial_coordinate(msh)
        sig = stress(strain(self.u, r), lmbda, mu)
        sigma_vec = ufl.as_vector([sig[0, 0], sig[1, 1], sig[2, 2], sig[0, 1]])
        tdim = msh.topology.dim
        self.cells = np.arange(msh.topology.index_map(tdim).size_local, dtype=np.int32)
        nc = self.cells.size
        x = ufl.SpatialCoordinate(msh)
        degree = V.element.basix_element.degree
        self._ksp = self._M = self._b = self._x = None

        if method == "quadrature":
            # P1: the gradient is constant in a cell, so its midpoint (degree 1 rule) holds the cell's value;
            # P2: a linear gradient, sampled at the 3 points of the degree 2 rule.
            pts, wts = basix.make_quadrature(basix.CellType.triangle, 1 if degree == 1 else 2)
            self._expr = fem.Expression(sigma_vec, pts)
            geo = fem.Expression(ufl.as_vector([x[0], x[1], abs(ufl.JacobianDeterminant(msh))]), pts)
            g = geo.eval(msh, self.cells).reshape(nc, len(wts), 3)
            self.points = g[..., :2].reshape(-1, 2).copy()
            self.weights = (TWO_PI * g[..., 0] * g[..., 2] * wts).reshape(-1)
            self.point_cells = np.repeat(self.cells, len(wts))
            self._values = np.zeros((nc, 4 * len(wts)))
            return

        from dolfinx import la

        Q1 = self.Q1 = fem.functionspace(msh, ("Lagrange", 1))
        Q4 = fem.functionspace(msh, ("Lagrange", 1, (4,)))
        imap = Q1.dofmap.index_map
        self.n_owned = imap.size_local
        self.points = Q1.tabulate_dof_coordinates()[: self.n_owned, :2].copy()
        self.point_cells = np.full(self.n_owned, -1, dtype=np.int32)
        dx = volume_measure(msh, 2 * degree + 1)
        q1 = ufl.TestFunction(Q1)
        lumped = fem.assemble_vector(fem.form(TWO_PI * q1 * r * dx))
        lumped.scatter_reverse(la.InsertMode.add)
        self.weights = lumped.array[: self.n_owned].copy()
        self.field = fem.Function(Q4, name="stress")

        if method == "nodal_average":
            import scipy.sparse as sp

            mid = basix.make_quadrature(basix.CellType.triangle, 1)[0]
            self._expr = fem.Expression(sigma_vec, mid)
            self._values = np.zeros((nc, 4))
            dofs = Q1.dofmap.list[:nc]
            n_local = imap.size_local + imap.num_ghosts
            # sums at the vertices of the owned cells (ghost vertices included, added to their owners)
            self._gather = sp.csr_matrix((np.ones(dofs.size), (dofs.ravel(), np.repeat(np.arange(nc), 3))),
                                         shape=(n_local, nc))
            count = la.vector(imap, 1)
            count.array[:] = np.asarray(self._gather.sum(axis=1)).ravel()
            count.scatter_reverse(la.InsertMode.add)
            self._count = count.array[: self.n_owned].copy()
            self._sum = la.vector(imap, 4)
            return

        # l2_projection
        from dolfinx.fem import petsc as fem_petsc
        from petsc4py import PETSc

        w4 = ufl.TestFunction(Q4)
        self._rhs_form = fem.form(TWO_PI * ufl.inner(sigma_vec, w4) * r * dx)
        self._b = fem_petsc.create_vector(self._rhs_form)
        if mass == "lumped":
            self._inv_mass = np.repeat(1.0 / self.weights, 4)
        else:
            p4 = ufl.TrialFunction(Q4)
            self._M = fem_petsc.assemble_matrix(fem.form(TWO_PI * ufl.inner(p4, w4) * r * dx))
            self._M.assemble()
            self._x = self._M.createVecRight()
            ksp = self._ksp = PETSc.KSP().create(self.comm)
            ksp.setOptionsPrefix("stress_")
            ksp.setOperators(self._M)
            ksp.setType("cg")
            ksp.getPC().setType("jacobi")
            # The mass matrix is well conditioned (condition number independent of h for a graded mesh
            # up to the size ratio): 1e-12 is near rounding of the recovered field.
            ksp.setTolerances(rtol=1e-12, atol=0.0, max_it=1000)
            ksp.setErrorIfNotConverged(True)
            ksp.setFromOptions()
            ksp.setUp()

    def compute(self, u_vec) -> npt.NDArray[np.float64]:
        """Stress (n, 4) in Pa at this rank's points, for the displacement `u_vec`. Collective.

        Args:
            u_vec: a PETSc Vec of the displacement space (owned values) or an array of owned values.
        """
        arr = u_vec.array_r if hasattr(u_vec, "array_r") else np.asarray(u_vec)
        self.u.x.array[: arr.size] = arr
        self.u.x.scatter_forward()
        return self.evaluate()

    def evaluate(self) -> npt.NDArray[np.float64]:
        """Stress (n, 4) in Pa of the current `u` (ghosts up to date). Collective for the P1 methods."""
        if self.method == "quadrature":
            self._expr.eval(self.msh, self.cells, values=self._values)
            return self._values.reshape(-1, 4)
        if self.method == "nodal_average":
            from dolfinx import la

            self._expr.eval(self.msh, self.cells, values=self._values)
            s = self._sum.array.reshape(-1, 4)
            s[:] = self._gather @ self._values
            self._sum.scatter_reverse(la.InsertMode.add)
            vals = s[: self.n_owned] / self._count[:, None]
        else:
            from dolfinx.fem import petsc as fem_petsc
            from petsc4py import PETSc

            with self._b.localForm() as bl:
                bl.set(0.0)
            fem_petsc.assemble_vector(self._b, self._rhs_form)
            self._b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            if self.mass == "lumped":
                vals = (self._b.array_r * self._inv_mass).reshape(-1, 4)
            else:
                self._ksp.solve(self._b, self._x)
                vals = self._x.array_r.reshape(-1, 4).copy()
        self.field.x.array[: 4 * self.n_owned] = vals.ravel()
        self.field.x.scatter_forward()
        return vals

    def destroy(self) -> None:
        """Free the PETSc objects (L2 projection only). Collective."""
        for obj in (self._ksp, self._M, self._b, self._x):
            if obj is not None:
                obj.destroy()
        self._ksp = self._M = self._b = self._x = None


# ---------------------------------------------------------------------------------------- reductions
def global_max_at(values: npt.NDArray[np.float64], points: npt.NDArray[np.float64], comm) -> tuple:
    """(max, r, z) of `values` over all ranks, with the position of the (first) maximum. Collective.

    The result is identical on all ranks (ties go to the lowest rank).
    """
    if values.size:
        i = int(np.argmax(values))
        mine = (float(values[i]), float(points[i, 0]), float(points[i, 1]))
    else:
        mine = (-math.inf, math.nan, math.nan)
    return max(comm.allgather(mine), key=lambda t: t[0])


def contact_radius(forces: npt.NDArray[np.float64], r: npt.NDArray[np.float64]) -> float:
    """Contact radius (m): halfway from the outermost loaded candidate to the next (as history.csv)."""
    active = np.flatnonzero(forces > 0.0)
    if active.size == 0:
        return 0.0
    i = active[-1]
    return float(0.5 * (r[i] + r[i + 1])) if i + 1 < r.size else float(r[i])


# ---------------------------------------------------------------------------------------- wave front
def wave_front_distance(points: npt.NDArray[np.float64], sigma: npt.NDArray[np.float64], radius: float,
                        level: float, cone: float = WAVE_CONE) -> float:
    """Distance (m) of the stress-wave front from the south pole (0, -R), or NaN if nothing reaches `level`.

    The front is the farthest sample point within the cone of half-angle `cone` about the axis whose
    spreading-corrected stress d |sigma| (Pa m; |sigma| = sqrt(sigma : sigma), d the distance from the pole)
    reaches `level`. Behind a spherical P front the far field is d |sigma| = g(t - d/c) (amplitude falls as
    1/d), so a fixed level moves at the wave speed whatever the level, as long as it clears the numerical
    precursor ahead of the front (the consistent mass couples all nodes instantly, decaying by about 0.27
    per element). Points within one far-field element of the opposite pole, d >= 2R - h, are left out by
    `fit_wave_speed`'s caller (the front has arrived there).
    """
    d = np.hypot(points[:, 0], points[:, 1] + radius)
    inside = points[:, 0] <= d * math.sin(cone)
    s = np.asarray(sigma)
    norm = np.sqrt(s[:, 0] ** 2 + s[:, 1] ** 2 + s[:, 2] ** 2 + 2.0 * s[:, 3] ** 2)
    hit = inside & (d * norm >= level)
    return float(d[hit].max()) if hit.any() else math.nan


def measure_wave_speed(points, times, sigmas, radius: float, levels, far_cut: float) -> dict:
    """Wave speed from field snapshots: front distances at levels[0], a line fit, and the speed range over
    all `levels` (Pa m). Fronts at or beyond `far_cut` (m from the pole: the front has reached the opposite
    side) are left out of the fits."""
    out = {}
    speeds = []
    for i, level in enumerate(levels):
        dist = [wave_front_distance(points, s, radius, level) for s in sigmas]
        dist = [d if d < far_cut else math.nan for d in dist]
        c, d0 = fit_wave_speed(times, dist)
        speeds.append(c)
        if i == 0:
            out = {"times": [float(t) for t in times], "distances": dist, "speed": c, "offset": d0}
    ok = [c for c in speeds if math.isfinite(c)]
    out["spread"] = [min(ok), max(ok)] if ok else None
    return out


def wave_level(max_force: float, contact_time: float, wave_speed: float,
               fraction: float = WAVE_LEVEL) -> float:
    """Front level (Pa m): `fraction` of dF/dt / (4 pi c) with the mean Hertz loading rate 2 F_max / t_c.

    dF/dt / (4 pi c) is the far-field P amplitude d |sigma| of a point force on a half space (Lamb's
    problem; the sphere is one near the pole), so the level scales with the impact.
    """
    return fraction * 2.0 * max_force / contact_time / (4.0 * math.pi * wave_speed)


def fit_wave_speed(times: npt.ArrayLike, distances: npt.ArrayLike) -> tuple[float, float]:
    """Least-squares line d = d0 + c t through the front positions: (c in m/s, d0 in m); NaN below 2."""
    t = np.asarray(times, dtype=float)
    d = np.asarray(distances, dtype=float)
    ok = np.isfinite(d)
    if ok.sum() < 2:
        return math.nan, math.nan
    c, d0 = np.polyfit(t[ok], d[ok], 1)
    return float(c), float(d0)


# ---------------------------------------------------------------------------------------- monitor
class StressMonitor:
    """Stresses during a run: maxima, yield, Perzyna rate, snapshots and XDMF fields. Collective on sim.comm.

    `observe(rep)` after every step samples every `stress.every` steps, at the snapshot times
    (`WAVE_TIMES`, `CONTOUR_TIMES`) and at the XDMF steps; `finish()` writes stress_history.csv and
    stress_snapshots.npz and returns the summary fields. `wall_time` is the time spent here (s).

    For checkpoints, `state()` is what the run has accumulated so far and `restore(state)` puts it back into
    a monitor constructed on the resumed simulation, so that the resumed run ends as the uninterrupted one.
    """

    def __init__(self, sim, out: Path):
        t0 = time.perf_counter()
        self.sim, self.out, self.comm = sim, Path(out), sim.comm
        sc = sim.scene
        b = sc.ball
        self.radius = b.radius
        self.yield_strength = b.yield_strength
        self.every = sc.stress.every
        self.dt = sim.plan.dt
        self.recovery = StressRecovery(sim.V, b.lame_lambda, b.lame_mu, sc.stress.recovery)
        # the other methods, evaluated at the snapshot times only (a few evaluations): how they differ
        self.others = [StressRecovery(sim.V, b.lame_lambda, b.lame_mu, m)
                       for m in RECOVERY_METHODS if m != sc.stress.recovery]
        self.comparison: list[tuple] = []
        self.rows: list[tuple] = []
        self.pressure: list[npt.NDArray[np.float64]] = []
        self.pending = sorted(set(WAVE_TIMES) | set(CONTOUR_TIMES))
        if sim.plan.hertz:  # Hertz's maximum compression, for the recovery comparison
            self.pending = sorted({*self.pending, round(0.5 * sim.plan.hertz["contact_time"], 9)})
        self.snapshots: dict[float, dict] = {}
        self.peak = (-math.inf, 0.0, None, 0.0, 0.0)  # (max shear, time, local field, force, radius)
        self.cand_r = np.asarray(sim.cand.r, dtype=float)
        self.cand_w = np.asarray(sim.weights, dtype=float)
        self.wave_speed = b.wave_speed
        self.far_size = sc.mesh.size_far
        h = sim.plan.hertz
        self.wave_levels = None  # (main, low, high) in Pa m; no impact, no wave
        if h:
            self.wave_levels = tuple(wave_level(h["max_contact_force"], h["contact_time"], b.wave_speed, f)
                                     for f in (WAVE_LEVEL, *WAVE_LEVEL_SPREAD))
        self._geometry = self._gather_geometry()
        fields = [f for f in sc.output.fields if f in XDMF_FIELDS]
        self.writer = _StressWriter(self.out / "stress.xdmf", self.recovery, sim, fields) if fields else None
        self.xdmf_every = sc.output.every
        self._step = 0
        self.max_force = 0.0  # N and m, over every step (for Hertz at the simulated peak)
        self.max_radius = 0.0
        self.wall_time = 0.0
        self._sample(0.0, np.zeros(sim.cand.n))
        self.wall_time = time.perf_counter() - t0

    # -- sampling --------------------------------------------------------------------------------------
    def observe(self, rep) -> None:
        """Called after every step: sample when due. Collective (all ranks see the same steps)."""
        self.max_force = max(self.max_force, rep.contact_force)
        forces = getattr(self.sim, "contact_forces", None)
        if forces is not None and rep.contact_force > 0:
            self.max_radius = max(self.max_radius, contact_radius(forces, self.cand_r))
        due = rep.step % self.every == 0
        snaps = [t for t in self.pending if rep.time >= t - 0.5 * self.dt]
        xdmf = self.writer is not None and rep.step % self.xdmf_every == 0
        if due or snaps or xdmf:
            self.sample(rep, snaps, xdmf)

    def sample(self, rep, snaps=(), xdmf: bool = False) -> None:
        """Recover the stress now and record its measures (and the given snapshots). Collective."""
        t0 = time.perf_counter()
        forces = np.asarray(getattr(self.sim, "contact_forces", np.zeros(self.sim.cand.n)), dtype=float)
        self._step = rep.step
        self._sample(rep.time, forces, snaps, xdmf)
        self.wall_time += time.perf_counter() - t0

    def _sample(self, t: float, forces, snaps=(), xdmf: bool = False) -> None:
        rec, comm, ys = self.recovery, self.comm, self.yield_strength
        sigma = rec.compute(self.sim.scheme.u)
        tau = max_shear(sigma)
        vm = von_mises(sigma)
        tau_max = global_max_at(tau, rec.points, comm)
        vm_max = global_max_at(vm, rec.points, comm)
        w = rec.weights
        local = np.array([w[vm >= ys].sum(), w[tau >= 0.5 * ys].sum(),
                          0.5 * np.dot(w, perzyna.plastic_power_density(sigma, ys))])
        total = np.zeros(3)
        comm.Allreduce(local, total)
        force = float(forces.sum())
        a = contact_radius(forces, self.cand_r)
        self.rows.append((t, tau_max[0], tau_max[1], tau_max[2], vm_max[0], vm_max[1], vm_max[2],
                          float(total[0]), float(total[2]), a, force, float(total[1]),
                          int(np.count_nonzero(forces > 0.0))))
        self.pressure.append(forces / self.cand_w)
        if tau_max[0] > self.peak[0]:
            self.peak = (tau_max[0], t, sigma.copy(), force, a)
        if snaps:
            self.comparison.append((t, rec.method, *tau_max, vm_max[0], float(total[0]), float(total[2])))
            for other in self.others:
                sig = other.compute(self.sim.scheme.u)
                o_tau = global_max_at(max_shear(sig), other.points, comm)
                o_vm = global_max_at(von_mises(sig), other.points, comm)
                o_loc = np.array([other.weights[von_mises(sig) >= ys].sum(),
                                  0.5 * np.dot(other.weights, perzyna.plastic_power_density(sig, ys))])
                o_tot = np.zeros(2)
                comm.Allreduce(o_loc, o_tot)
                self.comparison.append((t, other.method, *o_tau, o_vm[0], float(o_tot[0]), float(o_tot[1])))
        for target in snaps:
            self.pending.remove(target)
            self.snapshots[target] = {"time": t, "contact_force": force, "contact_radius": a,
                                      "sigma": self._gather(sigma)}
        if xdmf:
            self.writer.write(t, sigma, forces / self.cand_w)

    # -- checkpoints -------------------------------------------------------------------------------------
    def state(self) -> dict:
        """What the run has accumulated, for a checkpoint: picklable; complete on rank 0, {} elsewhere.

        Collective: the field of the peak max shear is each rank's own, so its parts are gathered (in rank
        order) to rank 0. Everything else (history rows, recovery comparison, pending snapshot times, maxima)
        is identical on all ranks, or, as the snapshot fields and the pressure history, held by rank 0 only.
        Closes stress.xdmf if it is open, so that the file on disk is complete up to the checkpoint; the next
        frame reopens it in append mode.
        """
        peak_parts = self.comm.gather(self.peak[2], root=0)
        opened = self.writer is not None and self.writer.opened
        if self.writer is not None:
            self.writer.close()
        if self.comm.rank != 0:
            return {}
        tau, t, _, force, a = self.peak
        return {"version": STATE_VERSION, "ranks": self.comm.size, "method": self.recovery.method,
                "rows": list(self.rows), "comparison": list(self.comparison), "pending": list(self.pending),
                "snapshots": {k: dict(v) for k, v in self.snapshots.items()},
                "pressure": list(self.pressure), "peak": (tau, t, force, a), "peak_sigma": peak_parts,
                "max_force": self.max_force, "max_radius": self.max_radius, "step": self._step,
                "wall_time": self.wall_time, "xdmf_opened": opened}

    def restore(self, state: dict | None) -> None:
        """Put back what `state()` returned, in a monitor constructed on the resumed simulation. Collective.

        `state` is read on rank 0 only (other ranks may pass None) and broadcast; the peak field is scattered
        back to the ranks that own its points. Replaces the initial sample of the constructor. Raises
        CheckpointError on all ranks if rank 0 has no usable state.
        """
        from .simulation import CheckpointError

        comm = self.comm
        shared, problem, parts = None, None, None
        if comm.rank == 0:
            if not isinstance(state, dict) or state.get("version") != STATE_VERSION:
                problem = "the checkpoint holds no stress monitor state of this version"
            elif state["ranks"] != comm.size or len(state["peak_sigma"]) != comm.size:
                problem = (f"the stress monitor state was written by {state['ranks']} ranks, this run has "
                           f"{comm.size}")
            elif state["method"] != self.recovery.method:
                problem = (f"the stress monitor state is of recovery {state['method']!r}, this run uses "
                           f"{self.recovery.method!r}")
            else:
                shared = {k: state[k] for k in ("rows", "comparison", "pending", "peak", "max_force",
                                                "max_radius", "step", "wall_time", "xdmf_opened")}
                # the snapshot fields are rank 0's only (None elsewhere, as `_gather` leaves them)
                shared["snapshots"] = {k: {**v, "sigma": None} for k, v in state["snapshots"].items()}
                parts = state["peak_sigma"]
        problem, shared = comm.bcast((problem, shared), root=0)
        if problem is not None:
            raise CheckpointError(f"cannot resume the stress monitor: {problem}")
        sig_peak = comm.scatter(parts, root=0)
        if sig_peak is not None and sig_peak.shape[0] != self.recovery.points.shape[0]:
            raise CheckpointError("cannot resume the stress monitor: its peak field does not fit this rank's "
                                  "sample points")
        self.rows = [tuple(r) for r in shared["rows"]]
        self.comparison = [tuple(r) for r in shared["comparison"]]
        self.pending = list(shared["pending"])
        if comm.rank == 0:
            self.snapshots = {k: dict(v) for k, v in state["snapshots"].items()}
            self.pressure = list(state["pressure"])
        else:  # only rank 0 writes them
            self.snapshots = shared["snapshots"]
            self.pressure = []
        tau, t, force, a = shared["peak"]
        self.peak = (tau, t, sig_peak, force, a)
        self.max_force, self.max_radius = shared["max_force"], shared["max_radius"]
        self._step = shared["step"]
        self.wall_time += shared["wall_time"]
        if self.writer is not None:
            self.writer.opened = bool(shared["xdmf_opened"])  # then append to the frames already written
            if self.writer.opened and has_frames_after(self.writer.path, self.sim.state.t, self.comm):
                # the run died after its last checkpoint: continue in a new file, not clash with the frames
                # written past it
                self.writer.path = self.out / f"stress.resumed-{self.sim.state.k}.xdmf"
                self.writer.opened = False
                self.sim.warnings.append(f"stress.xdmf has frames after the checkpoint; the stress fields "
                                         f"continue in {self.writer.path.name}")

    # -- gathering for the report (rank 0) ---------------------------------------------------------------
    def _gather(self, arr: npt.NDArray[np.float64]) -> npt.NDArray[np.float64] | None:
        """Concatenate the ranks' owned arrays on rank 0 (global order), None elsewhere. Collective."""
        parts = self.comm.gather(np.ascontiguousarray(arr), root=0)
        return np.concatenate(parts) if self.comm.rank == 0 else None

    def _gather_geometry(self) -> dict | None:
        """Mesh vertices and triangles and the sample points, on rank 0 (for the report). Collective."""
        from dolfinx import fem

        msh = self.recovery.msh
        Q1 = fem.functionspace(msh, ("Lagrange", 1))
        imap = Q1.dofmap.index_map
        nv = imap.size_local
        nc = self.recovery.cells.size
        verts = Q1.tabulate_dof_coordinates()[:nv, :2]
        tri = imap.local_to_global(Q1.dofmap.list[:nc].ravel()).reshape(nc, 3)
        cell_offset = self.comm.exscan(nc) or 0
        pc = self.recovery.point_cells
        point_cells = np.where(pc >= 0, pc + cell_offset, -1)
        out = {"mesh_points": self._gather(verts), "mesh_cells": self._gather(tri),
               "sample_points": self._gather(self.recovery.points),
               "sample_weights": self._gather(self.recovery.weights),
               "sample_cells": self._gather(point_cells)}
        return out if self.comm.rank == 0 else None

    # -- the end ---------------------------------------------------------------------------------------
    def finish(self) -> dict:
        """Write stress_history.csv, stress_snapshots.npz (rank 0); return the summary fields. Collective."""
        t0 = time.perf_counter()
        comm = self.comm
        _, t_peak, sig_peak, f_peak, a_peak = self.peak
        peak_field = self._gather(sig_peak) if sig_peak is not None else None
        if self.writer is not None:
            self.writer.close()
        rows = np.array(self.rows, dtype=float)
        col = {name: rows[:, i] for i, name in enumerate(HISTORY_COLUMNS)}
        t = col["time"]
        ys = self.yield_strength

        wave = {"times": [], "distances": [], "speed": math.nan, "offset": math.nan, "spread": None}
        if comm.rank == 0:
            from .output import write_csv

            write_csv(self.out / "stress_recovery_comparison.csv", COMPARISON_COLUMNS, self.comparison)
            write_csv(self.out / "stress_history.csv", HISTORY_COLUMNS,
                      [tuple(r[:-1]) + (int(r[-1]),) for r in self.rows])
            snaps = [self.snapshots[t] for t in WAVE_TIMES if t in self.snapshots]
            if self.wave_levels is not None and snaps:
                wave = measure_wave_speed(self._geometry["sample_points"], [s["time"] for s in snaps],
                                          [s["sigma"] for s in snaps], self.radius, self.wave_levels,
                                          far_cut=2.0 * self.radius - self.far_size)
            self._write_snapshots(peak_field, t_peak, f_peak, a_peak, wave)
        wave = comm.bcast(wave, root=0)

        i_tau = int(np.argmax(col["max_shear"]))
        i_vm = int(np.argmax(col["max_von_mises"]))
        i_vol = int(np.argmax(col["yield_volume"]))

        def first(values, level):
            """First time `values` reaches `level`, linear between samples (None: never)."""
            idx = np.flatnonzero(values >= level)
            if idx.size == 0:
                return None
            i = int(idx[0])
            if i == 0:
                return float(t[0])
            v0, v1 = values[i - 1], values[i]
            return float(t[i - 1] + (level - v0) / (v1 - v0) * (t[i] - t[i - 1]))

        rate_integral = perzyna.trapezoid(col["perzyna_rate_times_mu"], t)
        mu_lo, mu_hi = perzyna.MU_RANGE
        e0 = float(getattr(self.sim, "energy_initial", 0.0))
        energies = [rate_integral / mu_lo, rate_integral / mu_hi]
        f_max, a_max = self.max_force, self.max_radius
        hertz_tau = None
        if f_max > 0 and a_max > 0:
            p0 = 3.0 * f_max / (2.0 * math.pi * a_max**2)
            hertz_tau = hertz_max_shear_ratio(self.sim.scene.ball.poisson_ratio) * p0
        out = {
            "stress_recovery": self.recovery.method,
            "stress_samples": len(self.rows),
            "max_shear_stress": float(col["max_shear"][i_tau]),
            "max_shear_stress_time": float(t[i_tau]),
            "max_shear_stress_position": [float(col["max_shear_r"][i_tau]), float(col["max_shear_z"][i_tau])],
            "max_shear_stress_depth": float(col["max_shear_z"][i_tau] + self.radius),
            "max_von_mises_stress": float(col["max_von_mises"][i_vm]),
            "max_von_mises_stress_time": float(t[i_vm]),
            "max_von_mises_stress_position": [float(col["max_von_mises_r"][i_vm]),
                                              float(col["max_von_mises_z"][i_vm])],
            "yield_strength": ys,
            "yield_criterion": "von_mises",
            "first_yield_time": first(col["max_von_mises"], ys),
            "first_yield_time_tresca": first(col["max_shear"], 0.5 * ys),
            "max_shear_exceeds_yield_strength_time": first(col["max_shear"], ys),
            "yield_volume_max": float(col["yield_volume"][i_vol]),
            "yield_volume_max_time": float(t[i_vol]),
            "yield_volume_tresca_max": float(col["yield_volume_tresca"].max()),
            "plastic_energy_rate_integral": rate_integral,
            "plastic_energy_mu_range": [mu_lo, mu_hi],
            "plastic_energy_range": energies,
            "plastic_energy_fraction_of_initial": [e / e0 for e in energies] if e0 > 0 else None,
            "hertz_max_shear_stress_at_peak": hertz_tau,
            "wave_speed_measured": wave["speed"] if math.isfinite(wave["speed"]) else None,
            "wave_front_times": wave["times"],
            "wave_front_distances": wave["distances"],
            "wave_speed_spread": wave["spread"],
            "stress_wall_time": self.wall_time + time.perf_counter() - t0,
        }
        self.recovery.destroy()
        for other in self.others:
            other.destroy()
        self.wall_time += time.perf_counter() - t0
        log.info("stress (%s): max shear %.4e Pa at t = %.3e s, von Mises %.4e Pa, first yield %s, "
                 "Perzyna int %.4e J Pa s, wave speed %s m/s", self.recovery.method, out["max_shear_stress"],
                 out["max_shear_stress_time"], out["max_von_mises_stress"],
                 "never" if out["first_yield_time"] is None else f"{out['first_yield_time']:.3e} s",
                 rate_integral, "n/a" if out["wave_speed_measured"] is None else f"{wave['speed']:.0f}")
        return out

    def _write_snapshots(self, peak_field, t_peak, f_peak, a_peak, wave) -> None:
        """stress_snapshots.npz: geometry, field snapshots, pressure history (rank 0)."""
        data = dict(self._geometry)
        keys = sorted(self.snapshots)
        data["snapshot_targets"] = np.array(keys)
        data["snapshot_times"] = np.array([self.snapshots[k]["time"] for k in keys])
        data["snapshot_contact_force"] = np.array([self.snapshots[k]["contact_force"] for k in keys])
        data["snapshot_contact_radius"] = np.array([self.snapshots[k]["contact_radius"] for k in keys])
        for i, k in enumerate(keys):
            data[f"snapshot_{i}"] = self.snapshots[k]["sigma"]
        if peak_field is not None:
            data["peak_sigma"] = peak_field
            data["peak_time"] = np.array(t_peak)
            data["peak_contact_force"] = np.array(f_peak)
            data["peak_contact_radius"] = np.array(a_peak)
        data["pressure_times"] = np.array([r[0] for r in self.rows])
        data["pressure"] = np.array(self.pressure)
        data["candidate_r"] = self.cand_r
        data["candidate_weights"] = self.cand_w
        data["wave_times"] = np.array(wave["times"])
        data["wave_distances"] = np.array(wave["distances"])
        data["wave_level"] = np.array(self.wave_levels[0] if self.wave_levels else np.nan)
        data["wave_speed"] = np.array(wave["speed"])
        data["wave_offset"] = np.array(wave["offset"])
        data["recovery"] = np.array(self.recovery.method)
        data["radius"] = np.array(self.radius)
        data["yield_strength"] = np.array(self.yield_strength)
        np.savez_compressed(self.out / "stress_snapshots.npz", **data)


def hertz_max_shear_ratio(poisson_ratio: float) -> float:
    """max over depth of the Hertz max shear on the axis, over p0 (0.3100 at nu = 0.3, Johnson eq. 3.46)."""
    from . import hertz

    zeta = np.linspace(0.0, 3.0, 30001)  # in units of a; the maximum sits near 0.48 a
    s = hertz.stress_field(0.0, zeta, 1.0, 1.0, poisson_ratio)
    return float(hertz.max_shear(*s).max())


class _StressWriter:
    """stress.xdmf: stress components, max shear, von Mises and the contact pressure. Collective.

    Nodal recoveries are written as P1 fields, the quadrature one as cell (DG0) fields (the cell mean of its
    points for P2); the contact pressure lambda_i / w_i (Pa) is a P1 field, zero off the contact candidates.

    The file is opened at the first frame: new (mode "w", with the mesh) if `opened` is False, else appended
    to (mode "a", the mesh already there). Opening sets `opened`, so a closed writer reopens in append mode;
    a resumed run sets `opened` from its checkpoint (see `StressMonitor.restore`).
    """

    def __init__(self, path: Path, rec: StressRecovery, sim, fields):
        from dolfinx import fem

        msh = rec.msh
        self.path = path
        self.rec = rec
        self.fields = fields
        self.file = None
        self.opened = False
        space = fem.functionspace(msh, ("Lagrange", 1) if rec.nodal else ("DG", 0))
        self.n = space.dofmap.index_map.size_local
        self.cell_dofs = None if rec.nodal else space.dofmap.list[: rec.cells.size, 0]
        names = []
        if "stress" in fields:
            names += [f"stress_{c}" for c in COMPONENTS]
        names += [f for f in ("max_shear", "von_mises") if f in fields]
        self.functions = {name: fem.Function(space, name=name) for name in names}
        self.pressure = None
        if "contact_pressure" in fields:
            V = sim.V
            self.cand = sim.cand
            self._pv = fem.Function(V)
            self.pressure = fem.Function(fem.functionspace(msh, ("Lagrange", 1)), name="contact_pressure")

    def _open(self) -> None:
        from dolfinx import io

        from .output import OutputError

        try:
            self.file = io.XDMFFile(self.rec.msh.comm, str(self.path), "a" if self.opened else "w")
        except RuntimeError as exc:
            raise OutputError(f"cannot open {self.path} for writing: {exc}") from exc
        if not self.opened:
            self.file.write_mesh(self.rec.msh)
        self.opened = True

    def write(self, t: float, sigma, pressure) -> None:
        if self.file is None:
            self._open()
        values = {f"stress_{c}": sigma[:, i] for i, c in enumerate(COMPONENTS)}
        if "max_shear" in self.functions:
            values["max_shear"] = max_shear(sigma)
        if "von_mises" in self.functions:
            values["von_mises"] = von_mises(sigma)
        for name, fn in self.functions.items():
            v = values[name]
            if self.rec.nodal:
                fn.x.array[: self.n] = v
            else:
                nq = v.size // self.rec.cells.size
                fn.x.array[self.cell_dofs] = v.reshape(-1, nq).mean(axis=1)
            fn.x.scatter_forward()
            self.file.write_function(fn, t)
        if self.pressure is not None:
            self._pv.x.array[:] = 0.0
            self._pv.x.array[self.cand.local_dofs] = pressure[self.cand.slots]
            self._pv.x.scatter_forward()
            self.pressure.interpolate(self._pv.sub(1))
            self.file.write_function(self.pressure, t)

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None
