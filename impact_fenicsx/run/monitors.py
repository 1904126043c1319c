"""Monitors of a run: the stresses (maxima, yield, Perzyna rate, snapshots, stress.xdmf) and the progress line.

A monitor reads the StepReports of the time loop (run/simulation.py) and the state of the bodies; it never
changes them. The stress monitor uses the recovery rules of physics/recovery.py and the pure measures of
analysis/stress_measures.py. Collective on the run's communicator; console output on rank 0 only.
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np
import numpy.typing as npt

from ..analysis import perzyna
from ..analysis.stress_measures import (
    COMPONENTS,
    CONTOUR_TIMES,
    WAVE_LEVEL,
    WAVE_LEVEL_SPREAD,
    WAVE_TIMES,
    contact_radius,
    hertz_max_shear_ratio,
    max_shear,
    measure_wave_speed,
    von_mises,
    wave_level,
)
from ..parallel import on_rank0
from ..physics.recovery import RECOVERY_METHODS, StressRecovery
from .outputs import has_frames_after

log = logging.getLogger(__name__)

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
        self.xdmf_every = sim.plan.frame_every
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
        forces = rep.forces
        if rep.contact_force > 0:
            self.max_radius = max(self.max_radius, contact_radius(forces, self.cand_r))
        due = rep.step % self.every == 0
        snaps = [t for t in self.pending if rep.time >= t - 0.5 * self.dt]
        xdmf = self.writer is not None and rep.step % self.xdmf_every == 0
        if due or snaps or xdmf:
            self.sample(rep, snaps, xdmf)

    def sample(self, rep, snaps=(), xdmf: bool = False) -> None:
        """Recover the stress now and record its measures (and the given snapshots). Collective."""
        t0 = time.perf_counter()
        forces = np.asarray(rep.forces, dtype=float)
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
        """What the run has accumulated, for a checkpoint: plain data (numbers, strings, tuples, numeric
        arrays: run/checkpoint.py's `encode`), the same dict on every rank. Changes nothing.

        Collective: the field of the peak max shear is each rank's own, so its parts are gathered (in rank
        order) to every rank, and the snapshot fields, the pressure history (held by rank 0) and rank 0's wall
        time are broadcast. Everything else (history rows, recovery comparison, pending snapshot times,
        maxima) is identical on all ranks. Call `close_files()` first so that stress.xdmf on disk is complete
        up to the checkpoint.
        """
        peak_parts = self.comm.allgather(self.peak[2])
        snapshots, pressure, wall_time = self.comm.bcast(
            (self.snapshots, self.pressure, self.wall_time) if self.comm.rank == 0 else None, root=0)
        tau, t, _, force, a = self.peak
        return {"version": STATE_VERSION, "ranks": self.comm.size, "method": self.recovery.method,
                "rows": list(self.rows), "comparison": list(self.comparison), "pending": list(self.pending),
                "snapshots": {k: dict(v) for k, v in snapshots.items()},
                "pressure": list(pressure), "peak": (tau, t, force, a), "peak_sigma": peak_parts,
                "max_force": self.max_force, "max_radius": self.max_radius, "step": self._step,
                "wall_time": wall_time, "xdmf_opened": self.writer is not None and self.writer.opened}

    def close_files(self) -> None:
        """Close stress.xdmf (if open), so that the file on disk is complete, before a checkpoint; the next
        frame reopens it in append mode. Collective."""
        if self.writer is not None:
            self.writer.close()

    def restore(self, state: dict | None) -> None:
        """Put back what `state()` returned, in a monitor constructed on the resumed simulation. Collective.

        `state` is read on rank 0 only (other ranks may pass None) and broadcast; the peak field is scattered
        back to the ranks that own its points. Replaces the initial sample of the constructor. Raises
        CheckpointError on all ranks if rank 0 has no usable state.
        """
        from ..errors import CheckpointError

        comm = self.comm
        shared, problem, parts = None, None, None
        if comm.rank == 0:
            try:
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
            except (KeyError, TypeError, AttributeError) as exc:  # a malformed state: said on every rank
                problem, shared, parts = f"its state is malformed ({type(exc).__name__}: {exc})", None, None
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

        def write():
            """The files, on rank 0 (a failure there ends every rank alike: parallel.on_rank0)."""
            from ..files import write_csv

            found = {"times": [], "distances": [], "speed": math.nan, "offset": math.nan, "spread": None}
            write_csv(self.out / "stress_recovery_comparison.csv", COMPARISON_COLUMNS, self.comparison)
            write_csv(self.out / "stress_history.csv", HISTORY_COLUMNS,
                      [tuple(r[:-1]) + (int(r[-1]),) for r in self.rows])
            snaps = [self.snapshots[t] for t in WAVE_TIMES if t in self.snapshots]
            if self.wave_levels is not None and snaps:
                found = measure_wave_speed(self._geometry["sample_points"], [s["time"] for s in snaps],
                                           [s["sigma"] for s in snaps], self.radius, self.wave_levels,
                                           far_cut=2.0 * self.radius - self.far_size)
            self._write_snapshots(peak_field, t_peak, f_peak, a_peak, found)
            return found

        wave = comm.bcast(on_rank0(comm, write), root=0)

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

    def destroy(self) -> None:
        """Close stress.xdmf and free the recoveries' PETSc objects (idempotent). Collective."""
        if self.writer is not None:
            self.writer.close()
        self.recovery.destroy()
        for other in self.others:
            other.destroy()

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

        from ..errors import OutputError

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


class Progress:
    """One line on rank 0 every `interval` seconds: simulated time, step rate and ETA."""

    def __init__(self, dt: float, expected_end: float, quiet: bool, interval: float = 5.0):
        self.dt, self.expected_end, self.quiet, self.interval = dt, expected_end, quiet, interval
        self.t0 = self.last = time.perf_counter()

    def observe(self, rep) -> None:
        now = time.perf_counter()
        if self.quiet or now - self.last < self.interval:
            return
        self.last = now
        rate = rep.step / (now - self.t0)
        left = max(0.0, (self.expected_end - rep.time) / self.dt)
        log.info("  t = %9.3f us  step %8d  %7.0f steps/s  ETA %6.0f s", rep.time * 1e6, rep.step, rate, left / rate)


#: Fractions of the Hertz contact time at which the plasticity monitor keeps the plastic zone.
PLASTIC_SNAPSHOT_FRACTIONS = (0.05, 0.1, 0.25, 0.5, 0.75, 1.0)
#: Version of `PlasticityMonitor.state()`.
PLASTIC_STATE_VERSION = 1


class PlasticityMonitor:
    """The plastic zone of a j2 ball: the equivalent plastic strain and the von Mises stress at the quadrature
    points at fixed fractions of the Hertz contact time (`PLASTIC_SNAPSHOT_FRACTIONS`), and the residual
    stress after the run, in plastic_snapshots.npz for the report. Collective on sim.comm; reads the ball's
    J2Field, changes nothing.
    """

    def __init__(self, sim, out: Path):
        self.sim, self.out, self.comm = sim, Path(out), sim.comm
        self.field = sim.ball.plastic
        h = sim.plan.hertz
        t_c = h["contact_time"] if h else sim.plan.expected_end
        self.pending = [f * t_c for f in PLASTIC_SNAPSHOT_FRACTIONS]
        self.dt = sim.plan.dt
        self.snapshots: list[dict] = []  # rank 0: time, force, alpha, von Mises (global point order)
        pts = self.field.points
        self.coordinates = self._gather(pts.coordinates)
        self.volumes = self._gather(pts.volumes)

    def _gather(self, arr):
        """The ranks' point values concatenated on rank 0 (None elsewhere). Collective."""
        parts = self.comm.gather(np.ascontiguousarray(arr), root=0)
        return np.concatenate(parts) if self.comm.rank == 0 else None

    def observe(self, rep) -> None:
        """Keep the plastic zone at the snapshot times. Collective (all ranks see the same steps)."""
        due = [t for t in self.pending if rep.time >= t - 0.5 * self.dt]
        if not due:
            return
        for t in due:
            self.pending.remove(t)
        alpha = self._gather(self.field.alpha)
        vm = self._gather(self.field.von_mises())
        if self.comm.rank == 0:
            self.snapshots.append({"time": rep.time, "contact_force": rep.contact_force,
                                   "contact_radius": rep.contact_radius, "alpha": alpha, "von_mises": vm})

    def state(self) -> dict:
        """For a checkpoint: plain data, the same on every rank (the snapshots, rank 0's, broadcast).
        Collective; changes nothing."""
        snapshots = self.comm.bcast(self.snapshots if self.comm.rank == 0 else None, root=0)
        return {"version": PLASTIC_STATE_VERSION, "pending": list(self.pending), "snapshots": list(snapshots)}

    def close_files(self) -> None:
        """Nothing open between frames (kept for the runner's uniform checkpoint)."""

    def restore(self, state: dict | None) -> None:
        """Put back what `state()` returned (read on rank 0, broadcast). Collective."""
        from ..errors import CheckpointError

        ok = self.comm.bcast(isinstance(state, dict) and state.get("version") == PLASTIC_STATE_VERSION
                             and isinstance(state.get("pending"), list) and isinstance(state.get("snapshots"), list)
                             if self.comm.rank == 0 else None, root=0)
        if not ok:
            raise CheckpointError("cannot resume the plasticity monitor: the checkpoint holds no state of this "
                                  "version")
        pending = self.comm.bcast(state["pending"] if self.comm.rank == 0 else None, root=0)
        self.pending = list(pending)
        if self.comm.rank == 0:
            self.snapshots = list(state["snapshots"])

    def finish(self) -> dict:
        """Write plastic_snapshots.npz (rank 0) with the residual stress; returns nothing for the summary.
        Collective."""
        sigma = self._gather(self.field.stress)
        alpha = self._gather(self.field.alpha)
        on_rank0(self.comm, self._write, sigma, alpha)
        return {}

    def _write(self, sigma, alpha) -> None:
        """plastic_snapshots.npz (rank 0)."""
        from ..physics.j2 import from_mandel

        data = {"coordinates": self.coordinates, "volumes": self.volumes,
                "times": np.array([s["time"] for s in self.snapshots]),
                "contact_force": np.array([s["contact_force"] for s in self.snapshots]),
                "contact_radius": np.array([s["contact_radius"] for s in self.snapshots]),
                "final_alpha": alpha, "residual_stress": from_mandel(sigma),
                "radius": np.array(self.sim.scene.ball.radius),
                "yield_strength": np.array(self.sim.scene.ball.yield_strength)}
        for i, s in enumerate(self.snapshots):
            data[f"alpha_{i}"] = s["alpha"]
            data[f"von_mises_{i}"] = s["von_mises"]
        np.savez_compressed(self.out / "plastic_snapshots.npz", **data)

    def destroy(self) -> None:
        """Nothing to free (kept for the runner's uniform clean-up)."""


#: Records of the contact patch per Hertz contact time (`ContactPatchMonitor`): 20-40 over a contact.
PATCH_RECORDS_PER_CONTACT = 30
#: Version of `ContactPatchMonitor.state()` (2: the friction state, stick flags and tangential forces).
PATCH_STATE_VERSION = 2


class ContactPatchMonitor:
    """The contact patch of a 3D run: the candidates' reference x, y and lumped areas w_i (m^2) once, and the
    nodal contact forces F_i (N, of the modelled part, candidate order) at a cadence of about
    `PATCH_RECORDS_PER_CONTACT` records per Hertz contact time while the ball touches (a multiple of the
    history cadence, so that every record is a history.csv row), and at the step of the peak force; written as
    contact_patch.npz for the report's pressure map p_i = F_i / w_i. With friction (contact.friction > 0) also the
    candidates' stick flags and friction forces t_i (N, x and y, modelled part) of the same steps, from the
    StepReport (the step's settled active set: stick where |t_i| < mu F_i holds the node), for the report's
    stick/slip map; a frictionless run writes none of these. Collective on sim.comm (the forces are identical
    on all ranks; rank 0 writes); reads the StepReports, changes nothing.
    """

    def __init__(self, sim, out: Path):
        self.sim, self.out, self.comm = sim, Path(out), sim.comm
        plan = sim.plan
        t_ref = plan.hertz["contact_time"] if plan.hertz else plan.expected_end
        per = max(1, round(t_ref / (PATCH_RECORDS_PER_CONTACT * plan.dt) / plan.history_every))
        self.every = per * plan.history_every  # steps between records
        cand = sim.cand
        self.x, self.y, self.z = (np.asarray(a, dtype=float).copy() for a in (cand.x, cand.y, cand.z))
        self.weights = np.asarray(sim.weights, dtype=float).copy()
        self.copies = int(sim.copies)
        self.symmetry = sim.symmetry or "none"
        self.steps: list[int] = []
        self.times: list[float] = []
        self.forces: list[npt.NDArray[np.float64]] = []
        self.peak = (0.0, 0.0, 0, np.zeros(cand.n))  # (whole-ball force N, time s, step, nodal forces N)
        self.friction = bool(sim.friction)
        self.stick: list[npt.NDArray[np.bool_]] = []  # per record, candidate order (friction only)
        self.tangential: list[npt.NDArray[np.float64]] = []  # N, per record (n, 2) (friction only)
        self.peak_friction = (np.zeros(cand.n, dtype=bool), np.zeros((cand.n, 2)))  # (stick, t_i N) at the peak

    def observe(self, rep) -> None:
        """Record the nodal forces when due and keep those of the peak force. Collective (no communication)."""
        if rep.contact_force <= 0.0:
            return
        if rep.contact_force > self.peak[0]:
            self.peak = (float(rep.contact_force), float(rep.time), int(rep.step), np.array(rep.forces, dtype=float))
            if self.friction:
                self.peak_friction = self._friction_of(rep)
        if rep.step % self.every == 0:
            self.steps.append(int(rep.step))
            self.times.append(float(rep.time))
            self.forces.append(np.array(rep.forces, dtype=float))
            if self.friction:
                stick, tangential = self._friction_of(rep)
                self.stick.append(stick)
                self.tangential.append(tangential)

    def _friction_of(self, rep) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.float64]]:
        """Copies of the step's stick flags and friction forces (n, 2) N."""
        return (np.array(rep.stick, dtype=bool).reshape(self.x.shape),
                np.array(rep.tangential_forces, dtype=float).reshape(self.x.size, 2))

    def state(self) -> dict:
        """For a checkpoint: plain data, the same on every rank (rank 0's broadcast). Collective; changes
        nothing."""
        steps, times, forces, peak, stick, tangential, peak_friction = self.comm.bcast(
            (self.steps, self.times, self.forces, self.peak, self.stick, self.tangential, self.peak_friction)
            if self.comm.rank == 0 else None, root=0)
        return {"version": PATCH_STATE_VERSION, "n": int(self.x.size), "every": self.every,
                "friction": self.friction, "steps": list(steps), "times": list(times), "forces": list(forces),
                "peak": (peak[0], peak[1], peak[2]), "peak_forces": peak[3], "stick": list(stick),
                "tangential_forces": list(tangential), "peak_stick": peak_friction[0],
                "peak_tangential_forces": peak_friction[1]}

    def close_files(self) -> None:
        """Nothing open between records (kept for the runner's uniform checkpoint)."""

    def restore(self, state: dict | None) -> None:
        """Put back what `state()` returned (read on rank 0, broadcast). Raises CheckpointError on every rank
        if rank 0 has no usable state. Collective."""
        from ..errors import CheckpointError

        problem, shared = None, None
        if self.comm.rank == 0:
            try:
                if not isinstance(state, dict) or state.get("version") != PATCH_STATE_VERSION:
                    problem = "the checkpoint holds no contact patch state of this version"
                elif (state["n"] != self.x.size or state["every"] != self.every
                      or bool(state["friction"]) != self.friction):
                    problem = (f"the contact patch state has {state['n']} candidates every {state['every']} "
                               f"steps (friction {bool(state['friction'])}), this run {self.x.size} every "
                               f"{self.every} (friction {self.friction})")
                else:
                    n = self.x.size
                    forces = [np.asarray(f, dtype=float) for f in state["forces"]]
                    peak_forces = np.asarray(state["peak_forces"], dtype=float)
                    stick = [np.asarray(a, dtype=bool) for a in state["stick"]]
                    tangential = [np.asarray(a, dtype=float) for a in state["tangential_forces"]]
                    peak_friction = (np.asarray(state["peak_stick"], dtype=bool),
                                     np.asarray(state["peak_tangential_forces"], dtype=float))
                    expected = len(forces) if self.friction else 0
                    if (any(f.shape != self.x.shape for f in forces) or peak_forces.shape != self.x.shape
                            or len(stick) != expected or len(tangential) != expected
                            or any(a.shape != (n,) for a in stick) or any(a.shape != (n, 2) for a in tangential)
                            or peak_friction[0].shape != (n,) or peak_friction[1].shape != (n, 2)):
                        problem = "the contact patch state's forces do not fit this run's candidates"
                    else:
                        f, t, k = state["peak"]
                        shared = ([int(s) for s in state["steps"]], [float(s) for s in state["times"]], forces,
                                  (float(f), float(t), int(k), peak_forces), stick, tangential, peak_friction)
            except (KeyError, TypeError, ValueError) as exc:
                problem = f"its state is malformed ({type(exc).__name__}: {exc})"
        problem, shared = self.comm.bcast((problem, shared), root=0)
        if problem is not None:
            raise CheckpointError(f"cannot resume the contact patch monitor: {problem}")
        self.steps, self.times, self.forces, self.peak = list(shared[0]), list(shared[1]), list(shared[2]), shared[3]
        self.stick, self.tangential, self.peak_friction = list(shared[4]), list(shared[5]), shared[6]

    def finish(self) -> dict:
        """Write contact_patch.npz (rank 0); returns nothing for the summary. Collective."""
        on_rank0(self.comm, self._write)
        return {}

    def _write(self) -> None:
        """contact_patch.npz (rank 0): see docs/outputs.md."""
        n = self.x.size
        forces = np.array(self.forces, dtype=float).reshape(-1, n)
        f_peak, t_peak, k_peak, peak_forces = self.peak
        friction = {}
        if self.friction:
            friction = {"stick": np.array(self.stick, dtype=bool).reshape(-1, n),
                        "tangential_forces": np.array(self.tangential, dtype=float).reshape(-1, n, 2),
                        "peak_stick": self.peak_friction[0], "peak_tangential_forces": self.peak_friction[1]}
        np.savez_compressed(
            self.out / "contact_patch.npz", x=self.x, y=self.y, z=self.z, weights=self.weights,
            copies=np.array(self.copies), symmetry=np.array(self.symmetry),
            radius=np.array(self.sim.scene.ball.radius), every=np.array(self.every),
            steps=np.array(self.steps, dtype=np.int64), times=np.array(self.times, dtype=float), forces=forces,
            contact_force=self.copies * forces.sum(axis=1), peak_time=np.array(t_peak), peak_step=np.array(k_peak),
            peak_contact_force=np.array(f_peak), peak_forces=peak_forces, **friction)

    def destroy(self) -> None:
        """Nothing to free (kept for the runner's uniform clean-up)."""
