"""The report's matplotlib figures (off screen, Agg): energies, force, pressure, stresses, Perzyna, the
hysteresis loop, the energy partition, the plastic zone and the residual stress (thesis ch. 4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import hertz
from .run_data import PLASTIC_OUTLINE, PRESSURE_TIMES, US, ReportError, RunData
from .tables import _fmt, permanent_approach
from .theory import hertz_p0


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
    if "friction_work" in h:
        ax.plot(t, h["friction_work"], "-.", label="friction work")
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
        from ..stress_measures import hertz_max_shear_ratio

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
    from ..stress_measures import max_shear

    pts = run.snapshots["sample_points"]
    return pts[:, 0], pts[:, 1] + run.radius, max_shear(sigma)


def fig_contours(run: RunData, path: Path) -> None:
    """Four panels: simulated max shear mirrored to r < 0, Hertz's at the simulated a and F for r > 0."""
    import matplotlib.tri as mtri
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.patches import Rectangle

    from ..stress_measures import CONTOUR_TIMES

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
#: elastic + potential (+ the floor's) + viscous + plastic (+ floor plastic) + absorbed + friction - contact work.
PARTITION_TERMS = (
    ("kinetic_energy", "kinetic (ball)", 1.0),
    ("elastic_energy", "stored elastic (ball)", 1.0),
    ("floor_kinetic_energy", "kinetic (floor)", 1.0),
    ("floor_elastic_energy", "stored elastic (floor)", 1.0),
    ("plastic_work", "plastic work (ball)", 1.0),
    ("floor_plastic_work", "plastic work (floor)", 1.0),
    ("dissipated_energy", "viscous (Kelvin-Voigt)", 1.0),
    ("absorbed_energy", "absorbed (floor dashpots)", 1.0),
    ("friction_work", "friction work (Coulomb)", 1.0),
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


def meridian_points(run: RunData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The quadrature points of plastic_snapshots.npz on the meridian plane: (r, z, index of the points kept).
    On the axisymmetric model every point; on a 3D quarter ball (a normal impact, whose fields are
    axisymmetric) every point at r = sqrt(x^2 + y^2); on a half or full 3D ball the slab |y| < half the contact
    mesh size about the plane of incidence y = 0, at r = x (signed: the plane's two sides)."""
    c = run.plastic["coordinates"]
    if c.shape[1] == 2:
        return c[:, 0], c[:, 1], np.arange(c.shape[0])
    if run.summary.get("symmetry") == "quarter":
        return np.hypot(c[:, 0], c[:, 1]), c[:, 2], np.arange(c.shape[0])
    slab = 0.5 * float((run.scene.get("mesh") or {}).get("size_contact") or 1e-3 * run.radius)
    keep = np.flatnonzero(np.abs(c[:, 1]) < slab)
    return c[keep, 0], c[keep, 2], keep


def meridian_stress(run: RunData, sigma: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The residual stress (tensor components) of the points `keep` as the meridian plane's (rr, zz, tt, rz), Pa:
    as stored on the axisymmetric model; from the 3D (xx, yy, zz, yz, xz, xy) rotated to the cylindrical axes at
    each point's azimuth (sigma_rr = n.sigma.n with n = (cos, sin, 0), sigma_tt with (-sin, cos, 0))."""
    sigma = sigma[keep]
    if sigma.shape[1] == 4:
        return sigma
    c = run.plastic["coordinates"][keep]
    phi = np.arctan2(c[:, 1], c[:, 0])
    cs, sn = np.cos(phi), np.sin(phi)
    xx, yy, zz, yz, xz, xy = sigma.T
    rr = xx * cs**2 + yy * sn**2 + 2.0 * xy * sn * cs
    tt = xx * sn**2 + yy * cs**2 - 2.0 * xy * sn * cs
    rz = xz * cs + yz * sn
    return np.column_stack([rr, zz, tt, rz])


def _mirrored(run: RunData, window: float):
    """Quadrature points within 1.3 window of the contact point, mirrored to r < 0 so that the triangulation
    spans the axis (a 3D half or full ball's plane of incidence has both sides already): (Triangulation in mm,
    index of the points kept)."""
    import matplotlib.tri as mtri

    r_all, z, keep = meridian_points(run)
    depth_all = z + run.radius  # the ball's centre at the origin, its pole at z = -R
    if run.plastic["coordinates"].shape[1] == 3 and run.summary.get("symmetry") != "quarter":
        near = np.flatnonzero((np.abs(r_all) < 1.3 * window) & (depth_all < 1.3 * window))
        return mtri.Triangulation(r_all[near] * 1e3, depth_all[near] * 1e3), keep[near]
    r, depth = r_all, depth_all
    near = np.flatnonzero((r < 1.3 * window) & (depth < 1.3 * window))
    tri = mtri.Triangulation(np.concatenate([-r[near], r[near]]) * 1e3,
                             np.concatenate([depth[near], depth[near]]) * 1e3)
    return tri, np.concatenate([keep[near], keep[near]])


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
    from ..stress_measures import von_mises

    plt = _plt()
    p = run.plastic
    win = _plastic_window(run)
    tri, idx = _mirrored(run, win)
    sig = meridian_stress(run, p["residual_stress"], idx)  # (rr, zz, tt, rz), Pa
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
