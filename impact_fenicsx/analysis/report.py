"""The run report: PNG figures of the thesis's chapter 4 and report.md / report.html in the run folder.

Built from the files a run leaves (summary.json, history.csv and, when stresses were computed,
stress_history.csv and stress_snapshots.npz), so `python3 run.py report DIR` rebuilds it without rerunning.
Curves are drawn off screen with matplotlib (Agg); the stress wave on the (mirrored) half disk with pyvista,
which needs an X server, so it runs in a subprocess under `xvfb-run -a`; if that fails the figure is drawn
with matplotlib instead and the report says so. Plain side effects on rank 0 only.

Hertz values come from `hertz.py`: the impact (Johnson sec. 11.4, with the combined modulus of ball and
floor when the floor deforms) and, at the simulated contact radius and force of each moment (thesis
sec. 3.5), the pressure (1.53) and the subsurface field (1.55-1.60).

For a j2 (elastoplastic) ball or floor (issue 11) the report adds, from history.csv and plastic_snapshots.npz:
the force-approach hysteresis loop beside Hertz and Thornton 1997 (J. Appl. Mech. 64:383, `thornton.py`)
with Johnson's first yield (sec. 6.2); the equivalent plastic strain at the snapshot times; the residual
stress after separation; restitution, dent and first yield against Thornton and Johnson; and the plastic
work of the coupled model beside the thesis's Perzyna estimate (sec. 4.3, eq. 4.8 on the Hertz field over
mu). Every run gets the energy partition over time (the ledger's terms over the initial energy), which
for a deformable floor (issue 13) shows the floor's kinetic and elastic energy and the absorbed energy.
"""

from __future__ import annotations

import html
import json
import logging
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ..files import atomic_write_text, read_csv
from . import hertz, perzyna, thornton

log = logging.getLogger(__name__)

#: What the thesis reports for its run (Dill 2016, ch. 4).
THESIS = {
    "contact_time": 45e-6,  # s, "about 45 us" (sec. 4.2)
    "wave_speed": 5625.0,  # m/s (sec. 4.2, Fig. 4.2)
    "plastic_energy_rate_integral": -1.25e4,  # J Pa s: "-1.25e4 / mu joules" (sec. 4.3)
    "plastic_energy_range": (-0.125, -0.0125),  # J for mu in [1e5, 1e6] Pa s
    "energy_initial": 0.068,  # J
    "yield": "exceeded at 2 m/s (Fig. 4.5)",
}
PRESSURE_TIMES = (2.6e-6, 5e-6, 10e-6, 15e-6, 22e-6, 30e-6, 38e-6)  # s, Fig. 4.3 profiles
FIGURES = {
    "energy": ("fig_energy.png", "Energies over time (thesis Fig. 4.1)"),
    "force": ("fig_force.png", "Contact force against Hertz's force-time history"),
    "wave": ("fig_stress_wave.png", "Stress wave after impact (thesis Fig. 4.2)"),
    "pressure": ("fig_pressure_profiles.png",
                 "Contact pressure against Hertz at the simulated radius (Fig. 4.3)"),
    "pressure_rt": ("fig_pressure_rt.png", "Contact pressure over r and t (thesis Fig. 4.4)"),
    "max_shear": ("fig_max_shear.png", "Maximum shear stress against the yield level (thesis Fig. 4.5)"),
    "contours": ("fig_max_shear_contours.png", "Max shear contours, simulation beside Hertz (Figs. 4.6-4.7)"),
    "perzyna": ("fig_perzyna.png", "Perzyna plastic energy rate times mu (thesis Fig. 4.8)"),
    "hysteresis": ("fig_hysteresis.png", "Contact force against approach beside Hertz and Thornton 1997"),
    "energy_partition": ("fig_energy_partition.png", "Energy partition over time, fractions of the initial energy"),
    "plastic_zone": ("fig_plastic_zone.png", "Equivalent plastic strain near the contact at the snapshot times"),
    "residual": ("fig_residual_stress.png", "Residual stress after separation"),
}
#: Plastic strain at the outline of the plastic zone drawn in the figures (or half the maximum, if smaller).
PLASTIC_OUTLINE = 1e-4
US = 1e6  # s -> us for axes


class ReportError(RuntimeError):
    """The run folder lacks what the report needs."""


# ---------------------------------------------------------------------------------------------- data
class RunData:
    """The files of one run folder, loaded."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        summary = self.folder / "summary.json"
        hist = self.folder / "history.csv"
        if not summary.exists() or not hist.exists():
            raise ReportError(f"{self.folder} is not a finished run folder "
                              "(needs summary.json and history.csv)")
        self.summary = json.loads(summary.read_text())
        self.history = read_csv(hist)
        self.scene = self.summary.get("scene", {})
        ball = self.scene.get("ball", {})
        self.radius = float(ball.get("radius", 0.01))
        self.density = float(ball.get("density", 7850.0))
        if "lame_lambda" in ball:
            self.youngs, self.nu = hertz.lame_to_young_poisson(ball["lame_lambda"], ball["lame_mu"])
        else:
            self.youngs, self.nu = float(ball["youngs_modulus"]), float(ball["poisson_ratio"])
        lam = self.youngs * self.nu / ((1 + self.nu) * (1 - 2 * self.nu))
        mu = self.youngs / (2 * (1 + self.nu))
        self.wave_speed = math.sqrt((lam + 2 * mu) / self.density)
        self.yield_strength = float(ball.get("yield_strength", 2e9))
        self.model = str(ball.get("model", "elastic"))
        self.viscosity = float(ball.get("viscoplastic_viscosity") or 0.0)  # Pa s, Perzyna's mu
        floor = self.scene.get("floor") or {}
        self.floor = floor if floor.get("model", "rigid") != "rigid" else None  # the [floor] section, if it deforms
        self.floor_youngs = self.floor_nu = None
        if self.floor is not None:  # material keys left out take the ball's values (config/scene.py)
            if floor.get("youngs_modulus") is not None:
                self.floor_youngs, self.floor_nu = float(floor["youngs_modulus"]), float(floor["poisson_ratio"])
            elif floor.get("lame_lambda") is not None:
                self.floor_youngs, self.floor_nu = hertz.lame_to_young_poisson(floor["lame_lambda"],
                                                                               floor["lame_mu"])
            else:
                self.floor_youngs, self.floor_nu = self.youngs, self.nu
        self.e_star = hertz.combined_modulus(self.youngs, self.nu, self.floor_youngs, self.floor_nu)
        self.mass = hertz.sphere_mass(self.radius, self.density)
        self.floor_mass = self.floor_radius = None  # a free floor's mass, a spherical one's radius (Scene)
        if self.floor is not None and floor.get("support") == "free":
            rho_f = float(floor.get("density") or self.density)
            if floor.get("shape") == "sphere":
                self.floor_radius = float(floor["radius"])
                self.floor_mass = hertz.sphere_mass(self.floor_radius, rho_f)
            else:
                self.floor_mass = math.pi * float(floor["radius"]) ** 2 * float(floor["thickness"]) * rho_f
        v = float(self.summary.get("impact_speed") or 0.0)
        self.speed = v
        self.impact = hertz.HertzImpact(self.radius, self.density, self.youngs, self.nu, v,
                                        floor_youngs_modulus=self.floor_youngs, floor_poisson_ratio=self.floor_nu,
                                        floor_mass=self.floor_mass, floor_radius=self.floor_radius) if v > 0 else None
        ps = self.folder / "plastic_snapshots.npz"
        self.plastic = dict(np.load(ps, allow_pickle=False)) if ps.exists() else None
        sh = self.folder / "stress_history.csv"
        sn = self.folder / "stress_snapshots.npz"
        self.stress = read_csv(sh) if sh.exists() else None
        self.snapshots = dict(np.load(sn, allow_pickle=False)) if sn.exists() else None
        rc = self.folder / "stress_recovery_comparison.csv"
        self.recoveries = []  # (time, method, max shear, r, z, max von Mises, yield volume, Perzyna rate)
        if rc.exists():
            import csv

            with open(rc, encoding="utf-8") as fh:
                rows = list(csv.reader(fh))[1:]
            self.recoveries = [(float(r[0]), r[1], *map(float, r[2:])) for r in rows]

    @property
    def is_plastic(self) -> bool:
        """True if the ball or the floor is a j2 body."""
        return self.model == "j2" or (self.floor is not None and self.floor.get("model") == "j2")

    def yielding_body(self) -> tuple[str, float, float] | None:
        """(name, yield strength Pa, Poisson's ratio) of the j2 body whose Hertz field yields first (the lower
        p0 = (p0/Y)(nu) Y at first yield, Johnson sec. 6.2), or None if neither body is j2."""
        bodies = []
        if self.model == "j2":
            bodies.append(("ball", self.yield_strength, self.nu))
        if self.floor is not None and self.floor.get("model") == "j2":
            y = self.floor.get("yield_strength")
            bodies.append(("floor", float(y) if y is not None else self.yield_strength, float(self.floor_nu)))
        if not bodies:
            return None
        return min(bodies, key=lambda b: thornton.first_yield_on_axis(b[2]).pressure_ratio * b[1])

    def thornton_model(self) -> thornton.ThorntonImpact | None:
        """Thornton 1997's model of this impact (p_y = 1.6 Y of the yielding body, E* of both bodies)."""
        body = self.yielding_body()
        if body is None or self.speed <= 0:
            return None
        return thornton.ThorntonImpact.from_ball(self.radius, self.density, self.youngs, self.nu, self.speed,
                                                 body[1], floor_youngs_modulus=self.floor_youngs,
                                                 floor_poisson_ratio=self.floor_nu, floor_mass=self.floor_mass,
                                                 floor_radius=self.floor_radius)

    def first_yield(self) -> thornton.FirstYieldContact | None:
        """Johnson's first yield of the Hertz field (`thornton.first_yield_contact`) for the yielding body."""
        body = self.yielding_body()
        if body is None:
            return None
        mass = self.mass if self.floor_mass is None else 1.0 / (1.0 / self.mass + 1.0 / self.floor_mass)
        radius = self.radius if self.floor_radius is None else 1.0 / (1.0 / self.radius + 1.0 / self.floor_radius)
        return thornton.first_yield_contact(radius, mass, self.e_star, body[2], body[1])

    def plastic_work_history(self) -> np.ndarray | None:
        """Plastic work (J) of the ball plus the floor at the history rows, or None if no body is j2."""
        cols = [c for c in ("plastic_work", "floor_plastic_work") if c in self.history]
        if not cols:
            return None
        return np.sum([self.history[c] for c in cols], axis=0)

    def first_plastic_row(self) -> dict[str, float] | None:
        """The run's first yield as history.csv resolves it: time, force and approach of the first row with
        plastic work > 0 (None if no row has any)."""
        wp = self.plastic_work_history()
        if wp is None:
            return None
        hit = np.flatnonzero(wp > 0.0)
        if hit.size == 0:
            return None
        i = int(hit[0])
        h = self.history
        return {"time": float(h["time"][i]), "force": float(h["contact_force"][i]),
                "approach": float(h["indentation"][i])}

    def snapshot(self, target: float):
        """(time, sigma (n, 4), contact force, contact radius) of the snapshot taken for `target`, or None."""
        s = self.snapshots
        if s is None:
            return None
        targets = s["snapshot_targets"]
        hit = np.flatnonzero(np.isclose(targets, target, rtol=0, atol=1e-12))
        if hit.size == 0:
            return None
        i = int(hit[0])
        return (float(s["snapshot_times"][i]), s[f"snapshot_{i}"], float(s["snapshot_contact_force"][i]),
                float(s["snapshot_contact_radius"][i]))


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
    from .stress_measures import max_shear, von_mises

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


# ---------------------------------------------------------------------------------------------- figures
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path) -> None:
    """Lay out, write the PNG (110 dpi) and free the figure."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_energy(run: RunData, path: Path) -> None:
    plt = _plt()
    h = run.history
    fig, ax = plt.subplots(figsize=(7, 4.2))
    t = h["time"] * US
    ax.plot(t, h["kinetic_energy"], label="kinetic")
    ax.plot(t, h["elastic_energy"], label="elastic (1/2 u^T K u)")
    ax.plot(t, h["total_energy"], "k", label="total")
    if np.any(h["dissipated_energy"] > 0):
        ax.plot(t, h["dissipated_energy"], "--", label="dissipated (viscosity)")
    wp = run.plastic_work_history()
    if wp is not None:
        ax.plot(t, wp, "-.", label="plastic work")
    if "floor_kinetic_energy" in h:
        ax.plot(t, h["floor_kinetic_energy"] + h["floor_elastic_energy"], ":", label="floor (kinetic + elastic)")
    ax.set_xlabel("time after impact (us)")
    ax.set_ylabel("energy (J)")
    ax.set_title("Energies (thesis Fig. 4.1); total = kinetic + elastic (+ potential, + floor)")
    ax.grid(alpha=0.3)
    ax.legend()
    _save(plt, fig, path)


def fig_force(run: RunData, path: Path) -> None:
    plt = _plt()
    h = run.history
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(h["time"] * US, h["contact_force"] / 1e3, label="simulation")
    if run.impact is not None:
        t = np.linspace(0, max(h["time"].max(), run.impact.contact_time), 600)
        ax.plot(t * US, run.impact.force_time_history(t) / 1e3, "k--", label="Hertz (quasi-static)")
        th = run.thornton_model()
        if th is not None:
            hist = th.time_history()
            tt = np.linspace(0, hist.contact_time, 600)
            ax.plot(tt * US, hist.force(tt) / 1e3, "C2-.", label="Thornton 1997 (p_y = 1.6 Y)")
    ax.set_xlabel("time after impact (us)")
    ax.set_ylabel("contact force (kN)")
    ax.set_title("Contact force")
    ax.grid(alpha=0.3)
    ax.legend()
    _save(plt, fig, path)


def _pressure_index(run: RunData, t: float) -> int:
    times = run.snapshots["pressure_times"]
    return int(np.argmin(np.abs(times - t)))


def fig_pressure(run: RunData, path: Path) -> None:
    plt = _plt()
    s = run.snapshots
    r = s["candidate_r"]
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    amax = max(float(np.max(run.stress["contact_radius"])), 1e-9)
    rr = np.linspace(0, 1.15 * amax, 300)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    drawn = 0
    for t in PRESSURE_TIMES:
        i = _pressure_index(run, t)
        tt = float(s["pressure_times"][i])
        if abs(tt - t) > 0.1 * t + 1e-7:
            continue
        p = s["pressure"][i]
        force = float(run.stress["contact_force"][i])
        a = float(run.stress["contact_radius"][i])
        if force <= 0:
            continue
        c = colors[drawn % len(colors)]
        ax.plot(r * 1e3, p / 1e9, "o-", ms=3, color=c, label=f"{tt * US:.1f} us")
        ax.plot(rr * 1e3, hertz.pressure(rr, a, hertz_p0(force, a)) / 1e9, "--", color=c)
        drawn += 1
    ax.set_xlim(0, 1.2 * amax * 1e3)
    ax.set_xlabel("r (mm)")
    ax.set_ylabel("contact pressure (GPa)")
    ax.set_title("Pressure: simulation (nodal lambda/w, o) and Hertz at the simulated a, F (--)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    _save(plt, fig, path)


def fig_pressure_rt(run: RunData, path: Path) -> None:
    plt = _plt()
    s = run.snapshots
    r, t, p = s["candidate_r"], s["pressure_times"], s["pressure"]
    amax = max(float(np.max(run.stress["contact_radius"])), 1e-9)
    keep = r <= 1.3 * amax
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    m = ax.pcolormesh(t * US, r[keep] * 1e3, p[:, keep].T / 1e9, shading="nearest", cmap="viridis")
    fig.colorbar(m, ax=ax, label="contact pressure (GPa)")
    if run.impact is not None:
        tt = np.linspace(0, run.impact.contact_time, 400)
        a = np.cbrt(3 * run.impact.force_time_history(tt) * run.radius / (4 * run.e_star))
        ax.plot(tt * US, a * 1e3, "w--", lw=1, label="Hertz contact radius")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel("time after impact (us)")
    ax.set_ylabel("r (mm)")
    ax.set_title("Simulated contact pressure over r and t (Fig. 4.4)")
    _save(plt, fig, path)


def fig_max_shear(run: RunData, path: Path) -> None:
    plt = _plt()
    sh = run.stress
    ys = run.yield_strength
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True,
                                  gridspec_kw={"height_ratios": [2, 1]})
    t = sh["time"] * US
    ax.plot(t, sh["max_shear"] / 1e9, label="max shear (Tresca, 1.34)")
    ax.plot(t, sh["max_von_mises"] / 1e9, label="max von Mises (1.35)", alpha=0.8)
    if run.impact is not None:
        tt = np.linspace(0, run.impact.contact_time, 400)
        f = run.impact.force_time_history(tt)
        a = np.cbrt(3 * f * run.radius / (4 * run.e_star))
        from .stress_measures import hertz_max_shear_ratio

        ax.plot(tt * US, hertz_max_shear_ratio(run.nu) * hertz_p0(f, a) / 1e9, "k--", lw=1,
                label="Hertz 0.31 p0(t)")
    ax.axhline(ys / 1e9, color="r", lw=1, label=f"yield strength {ys / 1e9:g} GPa (thesis level)")
    ax.axhline(0.5 * ys / 1e9, color="r", ls=":", lw=1, label="Tresca shear limit sigma_y/2")
    ax.set_ylabel("stress (GPa)")
    ax.set_title("Maximum shear and von Mises stress over the ball (Fig. 4.5)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax2.plot(t, sh["yield_volume"] * 1e9, label="von Mises >= sigma_y")
    ax2.plot(t, sh["yield_volume_tresca"] * 1e9, "--", label="max shear >= sigma_y/2")
    ax2.set_xlabel("time after impact (us)")
    ax2.set_ylabel("volume above yield (mm^3)")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    _save(plt, fig, path)


def _sample_values(run: RunData, sigma):
    """Max shear at the sample points and the points (r, depth) in m."""
    from .stress_measures import max_shear

    pts = run.snapshots["sample_points"]
    return pts[:, 0], pts[:, 1] + run.radius, max_shear(sigma)


def fig_contours(run: RunData, path: Path) -> None:
    """Four panels: simulated max shear mirrored to r < 0, Hertz's at the simulated a and F for r > 0."""
    import matplotlib.tri as mtri
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.patches import Rectangle

    from .stress_measures import CONTOUR_TIMES

    plt = _plt()
    ys = run.yield_strength
    fig, axes = plt.subplots(2, 2, figsize=(11, 8), layout="constrained")
    amax = float(run.summary.get("max_contact_radius") or np.max(run.stress["contact_radius"]))
    win = 2.0 * amax
    levels = np.array([0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75]) * 1e9
    levels = levels[levels < 1.5 * float(np.max(run.stress["max_shear"]))]
    norm = Normalize(0.0, levels[-1] / 1e9 if levels.size else 1.0)
    for ax, target in zip(axes.ravel(), CONTOUR_TIMES, strict=True):
        snap = run.snapshot(target)
        ax.set_aspect("equal")
        if snap is None:
            ax.set_title(f"{target * US:g} us: not reached")
            ax.axis("off")
            continue
        t, sigma, force, a = snap
        r, depth, tau = _sample_values(run, sigma)
        near = (r < 1.2 * win) & (depth < 1.2 * win)
        # mirrored to both sides so the triangulation spans the axis, then clipped to r < 0
        tri = mtri.Triangulation(np.concatenate([-r[near], r[near]]) * 1e3,
                                 np.concatenate([depth[near], depth[near]]) * 1e3)
        vals = np.concatenate([tau[near], tau[near]]) / 1e9
        clip = Rectangle((-win * 1e3, 0.0), win * 1e3, win * 1e3, transform=ax.transData)
        for cs in (ax.tricontour(tri, vals, levels=levels / 1e9, cmap="viridis", norm=norm),
                   ax.tricontour(tri, vals, levels=[0.5 * ys / 1e9, ys / 1e9], colors="r",
                                 linestyles=[":", "-"], linewidths=1.2)):
            cs.set_clip_path(clip)
        if a > 0 and force > 0:
            g = np.linspace(1e-9, win, 160)
            gr, gz = np.meshgrid(g, g)
            hs = hertz.stress_field(gr, gz, a, hertz_p0(force, a), run.nu)
            ht = hertz.max_shear(*hs)
            ax.contour(gr * 1e3, gz * 1e3, ht / 1e9, levels=levels / 1e9, cmap="viridis", norm=norm)
            ax.contour(gr * 1e3, gz * 1e3, ht / 1e9, levels=[0.5 * ys / 1e9, ys / 1e9], colors="r",
                       linestyles=[":", "-"], linewidths=1.2)
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlim(-win * 1e3, win * 1e3)
        ax.set_ylim(win * 1e3, 0)
        ax.set_title(f"t = {t * US:.2f} us, a = {a * 1e3:.3f} mm, F = {force / 1e3:.2f} kN", fontsize=9)
        ax.set_xlabel("simulation  <-  r (mm)  ->  Hertz")
        ax.set_ylabel("depth below the contact plane (mm)")
    fig.colorbar(ScalarMappable(norm=norm, cmap="viridis"), ax=list(axes.ravel()), shrink=0.8,
                 label="max shear contour level (GPa)")
    fig.suptitle(f"Max shear stress (GPa); red: sigma_y/2 (dotted) and sigma_y = {ys / 1e9:g} GPa (solid)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_perzyna(run: RunData, path: Path) -> None:
    plt = _plt()
    sh = run.stress
    t = sh["time"]
    rate = sh["perzyna_rate_times_mu"]
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    ax.plot(t * US, rate, label="mu dE_p/dt (eq. 4.8)")
    ax.set_xlabel("time after impact (us)")
    ax.set_ylabel("mu dE_p/dt (J Pa = W Pa s)")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(t * US, cum, "k--", label="running integral (J Pa s)")
    ax2.set_ylabel("int mu dE_p/dt dt (J Pa s)")
    ax.set_title("Perzyna estimate of the plastic energy rate (Fig. 4.8)")
    lines = ax.get_lines() + ax2.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], fontsize=8, loc="lower left")
    _save(plt, fig, path)


# ---------------------------------------------------------------------------------------------- j2 and floor
#: The ledger's terms as history.csv holds them (energy.py): (column, label, sign). initial = kinetic +
#: elastic + potential (+ the floor's) + viscous + plastic (+ floor plastic) + absorbed - contact work.
PARTITION_TERMS = (
    ("kinetic_energy", "kinetic (ball)", 1.0),
    ("elastic_energy", "stored elastic (ball)", 1.0),
    ("floor_kinetic_energy", "kinetic (floor)", 1.0),
    ("floor_elastic_energy", "stored elastic (floor)", 1.0),
    ("plastic_work", "plastic work (ball)", 1.0),
    ("floor_plastic_work", "plastic work (floor)", 1.0),
    ("dissipated_energy", "viscous (Kelvin-Voigt)", 1.0),
    ("absorbed_energy", "absorbed (floor dashpots)", 1.0),
    ("contact_work", "taken by the contact (-W_c)", -1.0),
)
STATE_COLUMNS = ("kinetic_energy", "elastic_energy", "floor_kinetic_energy", "floor_elastic_energy")


def energy_partition(run: RunData) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """The energy ledger over time as fractions of the initial energy E0 (J/J).

    Returns (time in s, {label: term / E0}, ledger residual / E0); the terms sum to 1 + the residual. The
    potential energy (gravity) has no history column: it is total_energy minus the other state terms, kept
    when it exceeds 1e-9 E0. With ball.impacts > 1 the energy given at the relaunches (not in history.csv)
    is what the ledger leaves once its residual is taken out, as a negative term.
    """
    e0 = float(run.summary.get("energy_initial") or 0.0)
    if e0 <= 0.0:
        raise ReportError("the ball starts at rest (no initial energy): no partition to normalise")
    h = run.history
    terms = {label: sign * h[col] / e0 for col, label, sign in PARTITION_TERMS if col in h}
    potential = (h["total_energy"] - sum(h[c] for c in STATE_COLUMNS if c in h)) / e0
    if np.max(np.abs(potential)) > 1e-9:
        terms["potential (gravity)"] = potential
    residual = h["ledger_residual"]  # relative to the initial energy when it is > 0 (energy.py)
    if run.summary.get("energy_relaunch_work") is not None:
        terms["given at relaunches (-W_r)"] = 1.0 + residual - sum(terms.values())
    return h["time"], terms, residual


def fig_energy_partition(run: RunData, path: Path) -> None:
    """Stacked areas of the ledger's terms over E0 (negative parts stacked below 0), the residual beside."""
    plt = _plt()
    t, terms, residual = energy_partition(run)
    labels = [k for k, v in terms.items() if np.max(np.abs(v)) > 1e-12]  # terms that stay zero: left out
    order = [lb for _, lb, _ in PARTITION_TERMS] + ["potential (gravity)", "given at relaunches (-W_r)"]
    # each term keeps its colour from run to run: the dark tab20 shades first, then the light ones
    colors = [plt.cm.tab20((2 * i if i < 10 else 2 * (i - 10) + 1) % 20)
              for i in (order.index(k) if k in order else 19 for k in labels)]
    vals = [terms[k] for k in labels]
    fig, ax = plt.subplots(figsize=(8.5, 5.2))
    ax.stackplot(t * US, *[np.clip(v, 0.0, None) for v in vals], colors=colors, labels=labels, alpha=0.85)
    neg = [np.clip(v, None, 0.0) for v in vals]
    if any(np.any(n < 0) for n in neg):
        ax.stackplot(t * US, *neg, colors=colors, alpha=0.85)
    ax.axhline(1.0, color="k", lw=0.6, ls=":")
    ax.set_xlabel("time after impact (us)")
    ax.set_ylabel("fraction of the initial energy E0")
    ax.set_xlim(t[0] * US, t[-1] * US)
    ax.set_ylim(top=1.05)
    final = ", ".join(f"{k.split(' (')[0]} {terms[k][-1]:.3g}" for k in labels if abs(terms[k][-1]) > 5e-4)
    ax.set_title(f"Energy partition, E0 = {run.summary['energy_initial']:.4g} J; at the end: {final}", fontsize=9)
    ax2 = ax.twinx()
    ax2.plot(t * US, residual, "k-", lw=0.6, label="ledger residual (right axis)")
    ax2.set_ylabel("ledger residual (of E0)")
    ax2.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
    handles = ax.get_legend_handles_labels()[0] + ax2.get_lines()
    ax.legend(handles, [hd.get_label() for hd in handles], fontsize=8, ncol=3, loc="upper center",
              bbox_to_anchor=(0.5, -0.13))
    _save(plt, fig, path)


def _contact_rows(run: RunData) -> slice:
    """History rows of the first contact and one row past the last positive force."""
    f = run.history["contact_force"]
    touching = np.flatnonzero(f > 0.0)
    return slice(0, min(int(touching[-1]) + 2, f.size) if touching.size else f.size)


def fig_hysteresis(run: RunData, path: Path) -> None:
    """F against the centre-of-mass approach, loading and unloading, beside Hertz F = 4/3 E* R^1/2 delta^3/2
    (Johnson 11.4) and Thornton 1997's loading / unloading curves, with Johnson's first yield (sec. 6.2)."""
    plt = _plt()
    h = run.history
    rows = _contact_rows(run)
    d, f = h["indentation"][rows], h["contact_force"][rows]
    k = int(np.argmax(d))
    th, fy, first = run.thornton_model(), run.first_yield(), run.first_plastic_row()
    fig, ax = plt.subplots(figsize=(8, 5.4))
    inset = ax.inset_axes([0.07, 0.5, 0.36, 0.44]) if fy is not None else None
    for a in (ax, inset) if inset is not None else (ax,):
        a.plot(d[:k + 1] * US, f[:k + 1] / 1e3, "C0-", lw=1.6, label="simulation, loading")
        a.plot(d[k:] * US, f[k:] / 1e3, "C3-", lw=1.6, label="simulation, unloading")
        if run.impact is not None:
            dh = np.linspace(0.0, run.impact.max_indentation, 300)
            a.plot(dh * US, run.impact.stiffness * dh**1.5 / 1e3, "k--", lw=1,
                   label=f"Hertz (elastic), E* = {run.e_star / 1e9:.4g} GPa")
        if th is not None:
            dl, fl, du, fu = th.force_approach_curve()
            a.plot(dl * US, fl / 1e3, "C2-.", lw=1.2, label="Thornton 1997 loading (p_y = 1.6 Y)")
            a.plot(du * US, fu / 1e3, "C1-.", lw=1.2, label="Thornton 1997 unloading")
        if fy is not None:
            a.plot(fy.approach * US, fy.force / 1e3, "k*", ms=11,
                   label=f"first yield, Johnson (p0 = {fy.pressure / run.yielding_body()[1]:.3g} Y): "
                   f"{fy.force:.0f} N")
        if first is not None:
            a.plot(first["approach"] * US, first["force"] / 1e3, "mx", ms=9, mew=2,
                   label=f"run: first row with plastic work, {first['force']:.0f} N")
    dent = permanent_approach(run)
    if dent is not None:
        ax.plot(dent * US, 0.0, "C3v", ms=9, clip_on=False, label=f"run: permanent dent {dent * US:.2f} um")
    if inset is not None:
        x_max = 3.0 * fy.approach
        near = d <= x_max
        y_max = max(float(np.max(f[near], initial=0.0)), fy.force,
                    float(th.loading_force(x_max)) if th is not None else 0.0)
        inset.set_xlim(0.0, x_max * US)
        inset.set_ylim(0.0, 1.15 * y_max / 1e3)
        inset.tick_params(labelsize=7)
        inset.set_title("near first yield", fontsize=8)
        inset.grid(alpha=0.3)
    ax.set_xlabel("approach: centre-of-mass displacement towards the floor (um)")
    ax.set_ylabel("contact force (kN)")
    ax.set_ylim(bottom=0.0)
    ax.set_title("Force against approach (loading and unloading)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="lower right")
    _save(plt, fig, path)


def _mirrored(run: RunData, window: float):
    """Quadrature points within 1.3 window of the contact point, mirrored to r < 0 so that the triangulation
    spans the axis: (Triangulation in mm, index of the points kept, doubled)."""
    import matplotlib.tri as mtri

    c = run.plastic["coordinates"]
    r, depth = c[:, 0], c[:, 1] + run.radius  # the ball's centre at the origin, its pole at z = -R
    near = np.flatnonzero((r < 1.3 * window) & (depth < 1.3 * window))
    tri = mtri.Triangulation(np.concatenate([-r[near], r[near]]) * 1e3,
                             np.concatenate([depth[near], depth[near]]) * 1e3)
    return tri, np.concatenate([near, near])


def _plastic_window(run: RunData) -> float:
    """Half width (m) of the plastic-zone panels: two maximum contact radii."""
    p = run.plastic
    a = float(run.summary.get("max_contact_radius") or 0.0)
    if p["contact_radius"].size:
        a = max(a, float(np.max(p["contact_radius"])))
    return 2.0 * (a if a > 0 else 0.05 * run.radius)


def _surface_mark(run: RunData, ax, a: float, color: str, label: str | None = None) -> None:
    """The contact radius a on the reference surface depth = r^2/(2R), and dotted lines at r = +-a."""
    if a <= 0:
        return
    x = np.linspace(-a, a, 60)
    ax.plot(x * 1e3, x * x / (2 * run.radius) * 1e3, color=color, lw=3, solid_capstyle="butt", label=label)
    for s in (-a, a):
        ax.axvline(s * 1e3, color=color, lw=0.7, ls=":")


def _panel_axes(ax, win: float) -> None:
    ax.set_aspect("equal")
    ax.set_xlim(-win * 1e3, win * 1e3)
    ax.set_ylim(win * 1e3, -0.04 * win * 1e3)
    ax.set_xlabel("r (mm), mirrored")
    ax.set_ylabel("depth below the pole (mm)")


def fig_plastic_zone(run: RunData, path: Path) -> None:
    """Equivalent plastic strain at the quadrature points at the snapshot times, one panel per time."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    plt = _plt()
    p = run.plastic
    times = p["times"]
    n = int(times.size)
    if n == 0:
        raise ReportError("plastic_snapshots.npz holds no snapshot")
    win = _plastic_window(run)
    tri, idx = _mirrored(run, win)
    top = max([float(np.max(p[f"alpha_{i}"][idx], initial=0.0)) for i in range(n)] + [0.0])
    levels = np.linspace(0.0, top if top > 0 else 1.0, 11)
    norm = Normalize(levels[0], levels[-1])
    ncol = min(3, n)
    nrow = -(-n // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.4 * ncol, 2.5 * nrow + 0.8), layout="constrained",
                             squeeze=False)
    t_c = (run.summary.get("hertz") or {}).get("contact_time") or run.summary.get("contact_time") or 1.0
    for i, ax in enumerate(axes.ravel()):
        if i >= n:
            ax.axis("off")
            continue
        alpha = p[f"alpha_{i}"][idx]
        ax.tricontourf(tri, alpha, levels=levels, cmap="YlOrRd", norm=norm)
        outline = min(PLASTIC_OUTLINE, 0.5 * float(alpha.max()))
        if outline > 0:
            ax.tricontour(tri, alpha, levels=[outline], colors="k", linewidths=0.8)
        a = float(p["contact_radius"][i])
        _surface_mark(run, ax, a, "C0")
        _panel_axes(ax, win)
        ax.set_title(f"t = {times[i] * US:.2f} us ({times[i] / t_c:.2f} t_c Hertz), F = "
                     f"{p['contact_force'][i] / 1e3:.2f} kN\na = {a * 1e3:.3f} mm, max eps_p = {alpha.max():.3g}",
                     fontsize=8.5)
    fig.colorbar(ScalarMappable(norm=norm, cmap="YlOrRd"), ax=list(axes.ravel()), shrink=0.8,
                 label="equivalent plastic strain")
    fig.suptitle(f"Plastic zone (reference configuration): blue bar the contact radius, black line "
                 f"eps_p = {PLASTIC_OUTLINE:g} (or half the maximum)", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_residual_stress(run: RunData, path: Path) -> None:
    """Von Mises, radial and hoop stress at the quadrature points at the end of the run (after separation),
    with the final plastic zone outlined and the largest contact radius (the dent's footprint) marked."""
    from .stress_measures import von_mises

    plt = _plt()
    p = run.plastic
    win = _plastic_window(run)
    tri, idx = _mirrored(run, win)
    sig = p["residual_stress"][idx]  # (rr, zz, tt, rz), Pa
    alpha = p["final_alpha"][idx]
    fields = [("von Mises", von_mises(sig) / 1e9, "viridis"), ("radial sigma_rr", sig[:, 0] / 1e9, "RdBu_r"),
              ("hoop sigma_tt", sig[:, 2] / 1e9, "RdBu_r")]
    lim = max(float(np.max(np.abs(sig[:, [0, 2]]), initial=0.0)) / 1e9, 1e-6)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.3), layout="constrained")
    a_max = float(run.summary.get("max_contact_radius") or 0.0)
    outline = min(PLASTIC_OUTLINE, 0.5 * float(alpha.max(initial=0.0)))
    for ax, (name, v, cmap) in zip(axes, fields, strict=True):
        if cmap == "viridis":
            levels = np.linspace(0.0, max(float(v.max()), 1e-6), 13)
        else:
            levels = np.linspace(-lim, lim, 13)
        m = ax.tricontourf(tri, v, levels=levels, cmap=cmap)
        fig.colorbar(m, ax=ax, shrink=0.8, label=f"{name} (GPa)")
        if outline > 0:
            ax.tricontour(tri, alpha, levels=[outline], colors="k", linewidths=1.0)
        _surface_mark(run, ax, a_max, "m")
        _panel_axes(ax, win)
        ax.set_title(f"{name}: {v.min():.3g} .. {v.max():.3g} GPa", fontsize=9)
    s = run.summary
    dent = permanent_approach(run)
    th = run.thornton_model()
    sep = s.get("contact_time")
    when = (f"t = {s['final_time'] * US:.1f} us, {(s['final_time'] - sep) * US:.1f} us after separation"
            if s.get("final_time") and sep else "the end of the run")
    fig.suptitle(f"Residual stress at {when} (the ball's vibration included); black: plastic zone "
                 f"(eps_p = {PLASTIC_OUTLINE:g}), magenta: the largest contact radius; permanent dent "
                 f"{_fmt(dent, 'um', US)} (Thornton {_fmt(th.residual_approach if th else None, 'um', US)})",
                 fontsize=9.5)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _wave_panels(run: RunData):
    """(time, triangles (n, 3, 2) mirrored, cell values log10 |sigma| (Pa), front distance) per wave time."""
    from .stress_measures import WAVE_TIMES

    s = run.snapshots
    pts, cells, pc = s["mesh_points"], s["mesh_cells"], s["sample_cells"]
    dist = list(s["wave_distances"]) if "wave_distances" in s else []
    out = []
    for k, target in enumerate(WAVE_TIMES):
        snap = run.snapshot(target)
        if snap is None:
            continue
        t, sigma = snap[0], snap[1]
        norm = np.sqrt(sigma[:, 0] ** 2 + sigma[:, 1] ** 2 + sigma[:, 2] ** 2 + 2 * sigma[:, 3] ** 2)
        if pc.size and pc[0] >= 0:  # quadrature points: mean per cell
            vals = np.bincount(pc, weights=norm, minlength=len(cells)) / np.maximum(
                np.bincount(pc, minlength=len(cells)), 1)
        else:  # nodal values: mean of the cell's vertices
            vals = norm[cells].mean(axis=1)
        front = float(dist[k]) if k < len(dist) else math.nan
        out.append((t, pts, cells, np.log10(np.maximum(vals, 1.0)), front))
    return out


def fig_wave_matplotlib(run: RunData, path: Path) -> None:
    import matplotlib.tri as mtri

    plt = _plt()
    panels = _wave_panels(run)
    fig, axes = plt.subplots(1, max(len(panels), 1), figsize=(3.6 * max(len(panels), 1), 4.6))
    axes = np.atleast_1d(axes)
    R = run.radius
    m = None
    for ax, (t, pts, cells, vals, front) in zip(axes, panels, strict=False):
        x = np.concatenate([pts[:, 0], -pts[:, 0]]) * 1e3
        y = np.concatenate([pts[:, 1], pts[:, 1]]) * 1e3
        tri = mtri.Triangulation(x, y, np.vstack([cells, cells + len(pts)]))
        m = ax.tripcolor(tri, np.concatenate([vals, vals]), vmin=3, vmax=9.5, cmap="viridis")
        th = np.linspace(-np.pi / 2, np.pi / 2, 200)
        ct = run.wave_speed * t
        ax.plot(ct * np.sin(th) * 1e3, (-R + ct * np.cos(th)) * 1e3, "w--", lw=0.8)
        if math.isfinite(front):
            ax.plot(front * np.sin(th) * 1e3, (-R + front * np.cos(th)) * 1e3, "r-", lw=0.8)
        ax.set_aspect("equal")
        ax.set_xlim(-R * 1e3, R * 1e3)
        ax.set_ylim(-R * 1e3, R * 1e3)
        ax.set_title(f"{t * US:.2f} us", fontsize=10)
        ax.set_xlabel("r (mm), mirrored")
    axes[0].set_ylabel("z (mm)")
    if m is not None:
        fig.colorbar(m, ax=list(axes), label="log10 |sigma| (Pa)", shrink=0.8)
    fig.suptitle("Stress wave (Fig. 4.2): white -- c_L t, red: measured front", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render_wave_pyvista(npz_path: str, png_path: str) -> None:
    """Draw the wave panels with pyvista (needs an X server or off-screen GL); the subprocess's entry."""
    import pyvista as pv

    pv.OFF_SCREEN = True
    data = np.load(npz_path)
    n = int(data["count"])
    pl = pv.Plotter(shape=(1, n), off_screen=True, window_size=(420 * n, 560), border=False)
    for k in range(n):
        pts, cells, vals = data[f"pts{k}"], data[f"cells{k}"], data[f"vals{k}"]
        xyz = np.column_stack([np.concatenate([pts[:, 0], -pts[:, 0]]),
                               np.concatenate([pts[:, 1], pts[:, 1]]),
                               np.zeros(2 * len(pts))]) * 1e3
        tris = np.vstack([cells, cells + len(pts)])
        faces = np.column_stack([np.full(len(tris), 3), tris]).ravel()
        mesh = pv.PolyData(xyz, faces)
        mesh.cell_data["log10 |sigma| (Pa)"] = np.concatenate([vals, vals])
        pl.subplot(0, k)
        pl.add_mesh(mesh, scalars="log10 |sigma| (Pa)", clim=(3, 9.5), cmap="viridis",
                    show_scalar_bar=(k == n - 1), scalar_bar_args={"title": "log10 |sigma| (Pa)"})
        front = float(data[f"front{k}"])
        ct = float(data[f"ct{k}"])
        R = float(data["radius"])
        th = np.linspace(-np.pi / 2, np.pi / 2, 200)
        for rad, color in ((ct, "white"), (front, "red")):
            if math.isfinite(rad) and rad > 0:
                line = 1e3 * np.column_stack([rad * np.sin(th), -R + rad * np.cos(th),
                                              np.full(th.size, 0.01)])
                inside = np.hypot(line[:, 0], line[:, 1]) <= R * 1e3
                if inside.sum() > 1:
                    pl.add_lines(line[inside], color=color, width=2, connected=True)
        pl.add_text(f"{float(data[f't{k}']) * US:.2f} us", font_size=12, position="upper_edge")
        pl.view_xy()
        pl.camera.zoom(1.3)
    pl.screenshot(png_path)
    pl.close()


def fig_wave(run: RunData, path: Path) -> str:
    """The wave figure with pyvista under xvfb-run (a subprocess), else matplotlib. Returns the tool used."""
    panels = _wave_panels(run)
    if not panels:
        raise ReportError("no stress-wave snapshots (the run sampled none of the wave times)")
    tmp = path.with_name(".wave_panels.npz")
    data = {"count": np.array(len(panels)), "radius": np.array(run.radius)}
    for k, (t, pts, cells, vals, front) in enumerate(panels):
        data.update({f"pts{k}": pts, f"cells{k}": cells, f"vals{k}": vals, f"front{k}": np.array(front),
                     f"t{k}": np.array(t), f"ct{k}": np.array(run.wave_speed * t)})
    np.savez(tmp, **data)
    reason = None
    xvfb = shutil.which("xvfb-run")
    try:
        cmd = [sys.executable, "-c", "from impact_fenicsx.analysis.report import render_wave_pyvista; "
               f"render_wave_pyvista({str(tmp)!r}, {str(path)!r})"]
        if xvfb and not os.environ.get("DISPLAY"):
            cmd = [xvfb, "-a", *cmd]
        env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]), PYVISTA_OFF_SCREEN="true")
        for key in [k for k in env if k.startswith(("OMPI_", "PMIX_", "PRTE_"))]:
            env.pop(key)  # the renderer is not an MPI process
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
        if proc.returncode != 0 or not path.exists() or not _non_blank(path):
            reason = (proc.stderr.strip().splitlines() or [f"exit code {proc.returncode}"])[-1]
    except (OSError, subprocess.TimeoutExpired) as exc:
        reason = str(exc)
    finally:
        tmp.unlink(missing_ok=True)
    if reason is None:
        return "pyvista"
    log.warning("report: pyvista failed (%s); the stress wave is drawn with matplotlib", reason)
    fig_wave_matplotlib(run, path)
    return f"matplotlib (pyvista failed: {reason})"


def _non_blank(path: Path) -> bool:
    """A PNG with more than one colour."""
    import matplotlib.image as mpimg

    img = mpimg.imread(str(path))
    return bool(img.size) and float(np.ptp(img[..., :3])) > 0.0


# ---------------------------------------------------------------------------------------------- report
def _fmt(x, unit="", scale=1.0, digits=4):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x * scale:.{digits}g}{(' ' + unit) if unit else ''}"


def comparison_rows(run: RunData) -> list[tuple[str, str, str, str]]:
    """(quantity, simulation, Hertz, thesis) rows of the report's table."""
    s = run.summary
    hz = s.get("hertz") or {}
    rows = [
        ("contact time", _fmt(s.get("contact_time"), "us", US), _fmt(hz.get("contact_time"), "us", US),
         "about 45 us"),
        ("peak contact force", _fmt(s.get("max_contact_force"), "kN", 1e-3),
         _fmt(hz.get("max_contact_force"), "kN", 1e-3), ""),
        ("max contact radius", _fmt(s.get("max_contact_radius"), "mm", 1e3),
         _fmt(hz.get("max_contact_radius"), "mm", 1e3), "0.7 mm (eq. 1.62)"),
        ("max indentation", _fmt(s.get("max_indentation"), "um", US),
         _fmt(hz.get("max_indentation"), "um", US), ""),
        ("restitution", _fmt(s.get("restitution"), digits=6), "1" if run.floor_mass is None else
         _fmt(_ball_restitution(run, 1.0), digits=6), ""),
        *([("restitution, relative speeds", _fmt(s.get("restitution_relative"), digits=6), "1", "")]
          if run.floor_mass is not None else []),
        ("initial energy", _fmt(s.get("energy_initial"), "J"),
         _fmt(0.5 * run.impact.mass * run.impact.speed**2 if run.impact else None, "J"), "0.068 J"),
    ]
    rows += floor_rows(run)
    if run.stress is None:
        return rows
    ys = run.yield_strength
    p0 = hz.get("max_pressure")
    a_h = hz.get("max_contact_radius")
    h_tau = h_vm = h_vol = h_rate = None
    if p0 and a_h:
        h_tau, h_vm, h_vol, _ = hertz_volume_integrals(a_h, p0, run.nu, ys)
    if run.impact is not None:
        h_rate = hertz_perzyna_integral(run)
    p_max = float(np.max(run.snapshots["pressure"])) if run.snapshots is not None else None
    rows += [
        ("max contact pressure", _fmt(p_max, "GPa", 1e-9), _fmt(p0, "GPa", 1e-9), ""),
        ("max shear stress", _fmt(s.get("max_shear_stress"), "GPa", 1e-9), _fmt(h_tau, "GPa", 1e-9),
         "exceeds sigma_y (Fig. 4.5)"),
        ("  at the simulated peak F, a: 0.31 p0", "",
         _fmt(s.get("hertz_max_shear_stress_at_peak"), "GPa", 1e-9),
         ""),
        ("  its depth below the contact plane", _fmt(s.get("max_shear_stress_depth"), "mm", 1e3),
         _fmt(0.48 * a_h if a_h else None, "mm", 1e3), ""),
        ("max von Mises stress", _fmt(s.get("max_von_mises_stress"), "GPa", 1e-9),
         _fmt(h_vm, "GPa", 1e-9), ""),
        ("first yield (von Mises >= sigma_y)", _fmt(s.get("first_yield_time"), "us", US),
         _fmt(hertz_first_yield(run), "us", US), "soon after contact"),
        ("first yield (Tresca, max shear >= sigma_y/2)", _fmt(s.get("first_yield_time_tresca"), "us", US),
         "", ""),
        ("max shear >= sigma_y (thesis's Fig. 4.5 level)",
         _fmt(s.get("max_shear_exceeds_yield_strength_time"), "us", US), "", "yes"),
        ("max volume above yield (von Mises)", _fmt(s.get("yield_volume_max"), "mm^3", 1e9),
         _fmt(h_vol, "mm^3", 1e9), ""),
        ("int mu dE_p/dt dt (eq. 4.8)", _fmt(s.get("plastic_energy_rate_integral"), "J Pa s"),
         _fmt(h_rate, "J Pa s"), "-1.25e4 J Pa s"),
        ("plastic energy, mu = 1e5 .. 1e6 Pa s",
         " .. ".join(_fmt(e, "J") for e in (s.get("plastic_energy_range") or [None, None])),
         " .. ".join(_fmt(h_rate / m if h_rate else None, "J") for m in perzyna.MU_RANGE),
         "-0.125 .. -0.0125 J"),
        ("  as a fraction of the initial energy",
         " .. ".join(_fmt(e, digits=3)
                     for e in (s.get("plastic_energy_fraction_of_initial") or [None, None])),
         "", "-1.8 .. -0.18"),
        ("wave front speed", _fmt(s.get("wave_speed_measured"), "m/s"),
         f"c_L = {run.wave_speed:.0f} m/s", "5625 m/s"),
    ]
    return rows


def floor_rows(run: RunData) -> list[tuple[str, str, str, str]]:
    """(quantity, simulation, Hertz, thesis) rows of a deformable floor's energy and dent (issue 13)."""
    s = run.summary
    if run.floor is None or s.get("floor_energy_final") is None:
        return []
    e0 = float(s.get("energy_initial") or 0.0)

    def frac(x):
        return f" ({x / e0:.3g} E0)" if e0 > 0 and x is not None else ""

    ef = s["floor_energy_final"]
    if run.floor_mass is None:
        expected = "0 (quasi-static)"
    else:  # the floor's share of the energy in the 1-D elastic collision of the two masses
        m, M, v = run.mass, run.floor_mass, run.speed
        expected = _fmt(0.5 * M * (2.0 * m * v / (m + M)) ** 2, "J") + " (elastic collision)"
    rows = [("floor energy left (kinetic + elastic)", _fmt(ef, "J") + frac(ef), expected, "rigid floor")]
    if s.get("floor_energy_absorbed") is not None:
        ea = s["floor_energy_absorbed"]
        rows.append(("floor energy absorbed (dashpots)", _fmt(ea, "J") + frac(ea), "", ""))
    if s.get("floor_plastic_dissipation") is not None:
        ep = s["floor_plastic_dissipation"]
        rows.append(("floor plastic work", _fmt(ep, "J") + frac(ep), "0", ""))
    if s.get("floor_permanent_dent") is not None:
        rows.append(("floor permanent dent", _fmt(s["floor_permanent_dent"], "um", US), "0", ""))
    return rows


PLASTIC_HEADER = ("quantity", "simulation", "Thornton 1997", "Hertz / Johnson (elastic)")


def _ball_restitution(run: RunData, relative: float) -> float:
    """The ball's own restitution (rebound over impact speed) for a free floor of mass M, from the relative
    one e and momentum: (e M - m) / (m + M)."""
    m, M = run.mass, run.floor_mass
    return (relative * M - m) / (m + M)


def plastic_work(run: RunData) -> float | None:
    """The run's plastic work (J) of the first impact: the ball's plus the floor's."""
    parts = [run.summary.get(k) for k in ("plastic_dissipation", "floor_plastic_dissipation")]
    parts = [float(x) for x in parts if x is not None]
    return sum(parts) if parts else None


def permanent_approach(run: RunData) -> float | None:
    """The approach left after separation (m): the ball's permanent flattening plus the floor's dent (the
    summary measures them apart), Thornton's delta_r; None if neither was measured."""
    parts = [run.summary.get(k) for k in ("permanent_dent", "floor_permanent_dent")]
    parts = [float(x) for x in parts if x is not None]
    return sum(parts) if parts else None


def plasticity_rows(run: RunData) -> list[tuple[str, str, str, str]]:
    """Rows (PLASTIC_HEADER) of a j2 run: restitution, dent, maxima and first yield against Thornton 1997
    and the elastic Hertz impact / Johnson's first yield (sec. 6.2), and the energy left. [] if elastic."""
    th = run.thornton_model()
    if th is None:
        return []
    s, hz = run.summary, run.impact
    fy, first = run.first_yield(), run.first_plastic_row()
    th_hist = th.time_history()
    e0 = float(s.get("energy_initial") or 0.0)
    wp = plastic_work(run)
    e = s.get("restitution") if run.floor_mass is None else s.get("restitution_relative")  # Thornton's: relative
    dent = permanent_approach(run)
    vib = s.get("permanent_dent_vibration")
    dent_txt = _fmt(dent, "um", US) + (f" +- {vib * US:.2g}" if dent is not None and vib is not None else "")
    if s.get("floor_permanent_dent") is not None:
        ball_dent = _fmt(s["permanent_dent"], "um", US) if s.get("permanent_dent") is not None else "elastic"
        dent_txt += (f" (ball {ball_dent}, floor "
                     f"{_fmt(s['floor_permanent_dent'], 'um', US)})")
    vibration = None
    if s.get("energy_final") is not None and s.get("rebound_speed") is not None:
        vibration = s["energy_final"] - 0.5 * s["mass"] * s["rebound_speed"] ** 2
    e_th = th.restitution
    rows = [
        ("restitution", _fmt(e, digits=4), _fmt(e_th, digits=4), "1"),
        ("permanent dent (approach left after separation)", dent_txt, _fmt(th.residual_approach, "um", US), "0"),
        ("max approach", _fmt(s.get("max_indentation"), "um", US), _fmt(th.max_approach, "um", US),
         _fmt(hz.max_indentation, "um", US)),
        ("peak contact force", _fmt(s.get("max_contact_force"), "kN", 1e-3), _fmt(th.max_force, "kN", 1e-3),
         _fmt(hz.max_contact_force, "kN", 1e-3)),
        ("max contact radius", _fmt(s.get("max_contact_radius"), "mm", 1e3), _fmt(th.max_contact_radius, "mm", 1e3),
         _fmt(hz.max_contact_radius, "mm", 1e3)),
        ("contact time", _fmt(s.get("contact_time"), "us", US), _fmt(th_hist.contact_time, "us", US),
         _fmt(hz.contact_time, "us", US)),
        ("first yield: contact force", _fmt(first["force"] if first else None, "N"), _fmt(th.yield_force, "N"),
         _fmt(fy.force, "N")),
        ("first yield: approach", _fmt(first["approach"] if first else None, "um", US),
         _fmt(th.yield_approach, "um", US), _fmt(fy.approach, "um", US)),
        ("first yield: time", _fmt(first["time"] if first else None, "us", US), "",
         _fmt(hertz_first_yield(run), "us", US)),
        ("first yield: peak pressure p0 / Y", "", f"{th.limiting_pressure / run.yielding_body()[1]:.4g}",
         f"{fy.pressure / run.yielding_body()[1]:.4g} (depth {fy.depth * 1e3:.3g} mm)"),
        ("yield velocity", "", _fmt(th.yield_velocity, "m/s"), _fmt(fy.velocity, "m/s")),
        ("plastic work", _fmt(wp, "J"), _fmt(th.kinetic_energy * (1 - e_th**2), "J"), "0"),
        ("  as a fraction of the initial energy", _fmt(wp / e0 if wp is not None and e0 > 0 else None, digits=4),
         _fmt(1 - e_th**2, digits=4), "0"),
        ("vibration left in the ball (E_final - 1/2 m v_rebound^2)", _fmt(vibration, "J"), "0", "0"),
        ("max equivalent plastic strain", _fmt(s.get("max_plastic_strain"), digits=4), "", "0"),
        ("plastic zone volume", _fmt(s.get("plastic_zone_volume"), "mm^3", 1e9), "", "0"),
    ]
    if e is not None and e0 > 0 and wp is not None and vibration is not None:
        losses = wp + vibration + float(s.get("energy_dissipated_viscous") or 0.0) \
            - float(s.get("energy_contact_work") or 0.0) + float(s.get("floor_energy_final") or 0.0) \
            + float(s.get("floor_energy_absorbed") or 0.0)
        rows.append(("(1 - e^2) E0 against plastic + vibration + viscous + contact (+ floor)",
                     f"{_fmt((1 - e**2) * e0, 'J')} against {_fmt(losses, 'J')}", "", ""))
    return rows


PERZYNA_HEADER = ("quantity", "coupled model", "thesis estimate, eq. 4.8 / mu",
                  "sigma : d eps_p/dt of the same law (2 x eq. 4.8)")


def perzyna_rows(run: RunData) -> tuple[list[tuple[str, str, str, str]], str]:
    """The run's plastic work beside the thesis's Perzyna estimate (sec. 4.3): the rate integral of eq. 4.8
    on the quasi-static Hertz field (`hertz_perzyna_integral`, J Pa s, <= 0 in the thesis's sign) over mu.

    Eq. 4.8 writes 1/(2 mu) (P_K sigma - sigma) : sigma; with Perzyna's d eps_p/dt = (sigma - P_K sigma) / mu
    (eq. 1.32, the model's law) the plastic power sigma : d eps_p/dt is twice that, so both are given. On
    the thesis ball at 160 um the coupled plastic work is 0.34, 0.88 and 1.02 times the doubled estimate
    at mu = 1e6, 1e7 and 1e8 Pa s (2 G t_c / mu = 7.4, 0.74, 0.074): the estimate holds once the flow is small.
    Returns (rows, one sentence on why the estimate and the run differ); ([], "") for an elastic ball.
    """
    if run.model != "j2" or run.impact is None:
        return [], ""
    integral = hertz_perzyna_integral(run)
    wp = run.summary.get("plastic_dissipation")
    mu = run.viscosity
    rows = [("int mu dE_p/dt dt on the Hertz field (J Pa s)", "", _fmt(integral, "J Pa s"),
             _fmt(2 * integral, "J Pa s"))]
    if mu > 0:
        est = -integral / mu
        rows.append((f"plastic work at mu = {mu:.3g} Pa s", _fmt(wp, "J"), _fmt(est, "J"), _fmt(2 * est, "J")))
        g = run.youngs / (2.0 * (1.0 + run.nu))
        ratio = (f" (here 2 G t_c / mu = {2 * g * run.impact.contact_time / mu:.3g}, and the coupled model's plastic "
                 f"work is {wp / est:.3g} times the eq. 4.8 column)" if wp else "")
    else:
        rows.append(("plastic work, rate independent (mu = 0)", _fmt(wp, "J"), "infinite (1/mu)", "infinite"))
        lo, hi = (-integral / m for m in perzyna.MU_RANGE)
        rows.append(("  the estimate at the thesis's mu = 1e5 .. 1e6 Pa s", "", f"{_fmt(lo, 'J')} .. {_fmt(hi, 'J')}",
                     f"{_fmt(2 * lo, 'J')} .. {_fmt(2 * hi, 'J')}"))
        ratio = " (here mu = 0, rate independent: the estimate is infinite)"
    p0_y = run.impact.max_pressure / run.yield_strength
    sentence = (f"They differ because the estimate integrates Perzyna's rate over the elastic Hertz stress, which "
                f"overshoots the yield surface (p0 = {p0_y:.3g} Y at maximum compression, against "
                f"{thornton.first_yield_on_axis(run.nu).pressure_ratio:.3g} Y at first yield) and is not relaxed "
                "by the flow it predicts, whereas in the coupled model the flow brings the stress back towards the "
                "surface; the estimate is therefore only meaningful when the plastic flow is small, i.e. mu large "
                f"against 2 G t_c (shear modulus G, contact time t_c){ratio}, and then the coupled plastic work "
                "tends to the right-hand column, since eq. 4.8 carries a factor 1/2 that the power "
                "sigma : d eps_p/dt of Perzyna's law does not.")
    return rows, sentence


def hertz_first_yield(run: RunData) -> float | None:
    """Time (s) at which the quasi-static Hertz field first reaches von Mises = sigma_y: of the j2 body that
    yields first, else of the ball at its yield strength (the thesis's level)."""
    if run.impact is None:
        return None
    from .stress_measures import von_mises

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


def build(folder: Path) -> Path:
    """Make the figures and report.md / report.html of a run folder (serial). Returns report.md's path."""
    t0 = time.perf_counter()
    run = RunData(folder)
    made: dict[str, str] = {}
    notes: list[str] = []
    jobs = [("energy", fig_energy), ("energy_partition", fig_energy_partition), ("force", fig_force),
            ("hysteresis", fig_hysteresis)]
    if run.plastic is not None:
        jobs += [("plastic_zone", fig_plastic_zone), ("residual", fig_residual_stress)]
    elif run.is_plastic:
        notes.append("No plastic_snapshots.npz (only a j2 ball writes it): plastic-zone figures left out.")
    if run.stress is not None and run.snapshots is not None:
        jobs += [("wave", fig_wave), ("pressure", fig_pressure), ("pressure_rt", fig_pressure_rt),
                 ("max_shear", fig_max_shear), ("contours", fig_contours), ("perzyna", fig_perzyna)]
    else:
        notes.append("No stresses in this run (stress.enabled = false): stress figures left out.")
    for key, fn in jobs:
        name, _ = FIGURES[key]
        try:
            tool = fn(run, run.folder / name)
            made[key] = name
            if key == "wave":
                notes.append(f"Stress wave figure drawn with {tool}.")
        except Exception as exc:  # noqa: BLE001 -- one failed figure must not lose the others
            log.warning("report: figure %s failed: %s: %s", name, type(exc).__name__, exc)
            notes.append(f"Figure {name} not made: {type(exc).__name__}: {exc}")
    rows = comparison_rows(run)
    tables = _extra_tables(run)
    md = _markdown(run, rows, made, notes, tables)
    atomic_write_text(run.folder / "report.md", md)
    atomic_write_text(run.folder / "report.html", _html(run, rows, made, notes, tables))
    log.info("report: %s (%d figures, %.1f s)", run.folder / "report.md", len(made), time.perf_counter() - t0)
    return run.folder / "report.md"


def _extra_tables(run: RunData) -> list[tuple[str, tuple[str, ...], list[tuple[str, ...]], list[str]]]:
    """(title, header, rows, paragraphs after it) of the tables beyond "Numbers": plasticity, Perzyna."""
    out = []
    prow = plasticity_rows(run)
    if prow:
        out.append(("Plasticity: against Thornton 1997", PLASTIC_HEADER, prow, [
            "Thornton 1997 (J. Appl. Mech. 64:383): Hertz up to the limiting pressure p_y = 1.6 Y, then a "
            "straight line, unloading Hertzian with the enlarged radius (thornton.py); all its loss is plastic. "
            "Johnson (sec. 6.2): first yield of the Hertz field, von Mises on the axis. The run's first yield "
            "is the first history row with plastic work, its dent the approach left after separation "
            "(vibration averaged out, +- its spread). Finite element results for elastic-perfectly plastic "
            "spheres are known to lie above Thornton's restitution."]))
    perz, sentence = perzyna_rows(run)
    if perz:
        out.append(("Plastic work against the thesis's Perzyna estimate", PERZYNA_HEADER, perz, [sentence]))
    return out


def _header(run: RunData) -> tuple[str, list[str]]:
    s, sc = run.summary, run.scene
    mesh = sc.get("mesh", {})
    title = f"Impact report: {sc.get('name', run.folder.name)}"
    lines = [
        f"Scene: {sc.get('description', '')}",
        f"Mesh {mesh.get('size_contact', float('nan')) * 1e6:.0f} um at the contact (degree "
        f"{mesh.get('degree', 1)}), {s.get('ndofs')} dofs; scheme {s.get('scheme')}, "
        f"dt = {s.get('dt', 0):.4g} s "
        f"({s.get('dt_over_cfl', 0):.3g} h/c_L); {s.get('nsteps')} steps on {s.get('ranks')} rank(s), wall "
        f"{s.get('wall_time', 0):.1f} s.",
    ]
    ball = sc.get("ball", {})
    if run.model == "j2":
        lines.append(f"Ball: j2 (von Mises, small strains), Y = {run.yield_strength / 1e9:g} GPa, hardening "
                     f"{float(ball.get('hardening_modulus') or 0.0) / 1e9:g} GPa, Perzyna viscosity mu = "
                     f"{run.viscosity:g} Pa s.")
    if run.floor is not None:
        fl = run.floor
        shape = (f"sphere, radius {float(fl.get('radius', 0)) * 1e3:g} mm" if fl.get("shape") == "sphere" else
                 f"cylinder, {float(fl.get('thickness', 0)) * 1e3:g} mm thick, radius "
                 f"{float(fl.get('radius', 0)) * 1e3:g} mm")
        lines.append(f"Floor: {fl.get('model')} {shape}, support {fl.get('support')}, E = "
                     f"{run.floor_youngs / 1e9:.4g} GPa, nu = {run.floor_nu:.4g}; Hertz and Thornton with the "
                     f"combined modulus E* = {run.e_star / 1e9:.4g} GPa.")
    if run.stress is not None:
        lines.append(f"Stress recovery: {s.get('stress_recovery')}, {s.get('stress_samples')} samples; yield "
                     f"strength {run.yield_strength / 1e9:g} GPa, criterion von Mises (Tresca beside it).")
        spread = s.get("wave_speed_spread")
        if spread:
            lines.append("Wave front: spreading-corrected level d|sigma| at 0.3 of the far-field P amplitude "
                         f"of the mean Hertz loading rate, line fit over the snapshots; speed over levels "
                         f"0.1-1.0: {spread[0]:.0f}-{spread[1]:.0f} m/s.")
    return title, lines


def recovery_rows(run: RunData) -> list[tuple[str, ...]]:
    """(time, method, max shear, its depth, max von Mises, yield volume, mu dEp/dt) at the compared times."""
    if not run.recoveries:
        return []
    times = sorted({r[0] for r in run.recoveries})
    pick = {times[-1]}  # Hertz's maximum compression (the last compared time)
    pick |= {min(times, key=lambda t: abs(t - 5e-6))}
    out = []
    for t, method, tau, _r, z, vm, vol, rate in run.recoveries:
        if t in pick:
            out.append((f"{t * US:.2f} us", method, _fmt(tau, "GPa", 1e-9), _fmt(z + run.radius, "mm", 1e3),
                        _fmt(vm, "GPa", 1e-9), _fmt(vol, "mm^3", 1e9), _fmt(rate, "J Pa")))
    return out


RECOVERY_HEADER = ("time", "recovery", "max shear", "its depth", "max von Mises", "volume above yield",
                   "mu dE_p/dt")


def _markdown(run, rows, made, notes, tables=()) -> str:
    title, lines = _header(run)
    out = [f"# {title}", "", *[f"{ln}  " for ln in lines], "", "## Numbers", "",
           "| quantity | simulation | Hertz | thesis (Dill 2016) |", "| --- | --- | --- | --- |"]
    out += [f"| {q} | {a} | {b} | {c} |" for q, a, b, c in rows]
    out += ["", "Hertz: the quasi-static impact (Johnson 11.4); field values at its maximum compression "
            "unless stated. Thesis values as printed (sec. 4.2-4.3).", ""]
    for title, header, trows, paras in tables:
        out += [f"## {title}", "", "| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
        out += ["| " + " | ".join(r) + " |" for r in trows]
        out += ["", *[f"{p}\n" for p in paras]]
    rec = recovery_rows(run)
    if rec:
        out += ["## Stress recovery methods at the same instants", "",
                "| " + " | ".join(RECOVERY_HEADER) + " |", "|" + " --- |" * len(RECOVERY_HEADER)]
        out += ["| " + " | ".join(r) + " |" for r in rec]
        out += ["", f"The summary uses `{run.summary.get('stress_recovery')}`.", ""]
    if notes:
        out += ["## Notes", "", *[f"- {n}" for n in notes], ""]
    out += ["## Figures", ""]
    for key, name in made.items():
        out += [f"### {FIGURES[key][1]}", "", f"![{FIGURES[key][1]}]({name})", ""]
    return "\n".join(out)


def _html(run, rows, made, notes, tables=()) -> str:
    title, lines = _header(run)
    e = html.escape
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{e(title)}</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}"
             "td,th{border:1px solid #bbb;padding:3px 8px}img{max-width:100%}</style></head><body>",
             f"<h1>{e(title)}</h1>", *[f"<p>{e(ln)}</p>" for ln in lines], "<h2>Numbers</h2><table>",
             "<tr><th>quantity</th><th>simulation</th><th>Hertz</th><th>thesis (Dill 2016)</th></tr>"]
    parts += [f"<tr><td>{e(q)}</td><td>{e(a)}</td><td>{e(b)}</td><td>{e(c)}</td></tr>" for q, a, b, c in rows]
    parts.append("</table>")
    for title, header, trows, paras in tables:
        parts += [f"<h2>{e(title)}</h2><table>", "<tr>" + "".join(f"<th>{e(h)}</th>" for h in header) + "</tr>"]
        parts += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in trows]
        parts += ["</table>", *[f"<p>{e(p)}</p>" for p in paras]]
    rec = recovery_rows(run)
    if rec:
        parts += ["<h2>Stress recovery methods at the same instants</h2><table>",
                  "<tr>" + "".join(f"<th>{e(h)}</th>" for h in RECOVERY_HEADER) + "</tr>"]
        parts += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in rec]
        parts.append("</table>")
    if notes:
        parts += ["<h2>Notes</h2><ul>", *[f"<li>{e(n)}</li>" for n in notes], "</ul>"]
    parts.append("<h2>Figures</h2>")
    for key, name in made.items():
        parts += [f"<h3>{e(FIGURES[key][1])}</h3>", f"<img src='{e(name)}' alt='{e(FIGURES[key][1])}'>"]
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def build_report(out: Path) -> Path:
    """Build the report of the run folder `out` (rank 0's work: the caller runs it there). Returns its path."""
    return build(Path(out))
