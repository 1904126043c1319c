"""The report of a run with Coulomb friction, oblique incidence or spin (issue 18): the tangential force beside
mu times the normal force with the stick fraction and the energies (fig_friction.png), the stick and slip zones
on the contact patch where contact_patch.npz holds per-node stick flags (fig_stick_slip.png; for the
axisymmetric run the stick radius c against the contact radius a over time, fig_stick_radius.png, from
history.csv's stick_radius), and the rebound's numbers beside the rigid-body impulse relations and Maw, Barber and
Fawcett 1976.

Rigid body (a point contact, the run's own normal restitution e and inertia ratio k = J / (m R^2); Brach,
Mechanical Impact Dynamics, ch. 4), with the contact point's velocity v_c = V_t - R w_y, s = sign(v_c) and the
normal impulse P = m (1 + e) V_n:

    gross sliding (s v_c' > 0):  T = -s mu P,  v_x' = V_t - s mu (1 + e) V_n,  w_y' = w_y + s mu (1 + e) V_n / (k R),
                                 v_c' = v_c - s (1 + 1/k) mu (1 + e) V_n;
    rolling off otherwise:       v_c' = 0,  T = -m k v_c / (1 + k),  v_x' = V_t - k v_c / (1 + k),
                                 w_y' = w_y + v_c / ((1 + k) R);

rebound angles atan(v_x' / v_z') and atan(v_c' / v_z') with v_z' = e V_n, friction loss 1/2 m (V_t^2 - v_x'^2)
+ 1/2 k m R^2 (w_y^2 - w_y'^2). Maw, Barber and Fawcett: psi = kappa v_c / (mu V_n), kappa = 2 (1 - nu) / (2 - nu),
chi = (1 - nu)(1 + 1/k) / (2 - nu) (solid sphere k = 0.4), gross sliding for psi1 >= 4 chi with psi2 = psi1 - 4 chi
(e = 1), and for nu = 0.3 their Cattaneo-Mindlin psi2 = -0.06, -0.84, -1.38, -1.44, -0.77 at psi1 = 1 .. 5 (the
issue's table), linear between (and from psi2(0) = 0).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .figures import _plt, _save
from .run_data import US, ReportError, RunData
from .tables import _fmt

#: Maw, Barber and Fawcett's elastic sphere (nu = 0.3, solid): psi2 at psi1 = 1 .. 5 (issue 18's table).
MAW_PSI1 = (1.0, 2.0, 3.0, 4.0, 5.0)
MAW_PSI2 = (-0.06, -0.84, -1.38, -1.44, -0.77)
MAW_NU = 0.3
SOLID_SPHERE = 0.4  # J / (m R^2)
FRICTION_HEADER = ("quantity", "simulation", "rigid body (the run's e, k)", "Maw, Barber & Fawcett 1976")
#: Fractions of the contact time of the stick/slip map's panels (the peak force's panel is added).
STICK_FRACTIONS = (0.15, 0.3, 0.5, 0.75, 0.9)
#: The loading window over which c/a is read (fractions of the peak force's time): Spence's c/a is constant there.
LOADING_WINDOW = (0.25, 0.75)


def friction_coefficient(run: RunData) -> float:
    """Coulomb's mu of the run (scene contact.friction, 0 if absent)."""
    return float((run.scene.get("contact") or {}).get("friction") or 0.0)


def has_friction(run: RunData) -> bool:
    """True when history.csv carries the friction columns (a run with contact.friction > 0)."""
    return "tangential_force" in run.history


def is_oblique(run: RunData) -> bool:
    """True for a run with friction, a non-zero incidence angle or a spin."""
    ball = run.scene.get("ball") or {}
    spin = ball.get("spin") or [0.0, 0.0, 0.0]
    return has_friction(run) or float(ball.get("angle") or 0.0) != 0.0 or any(float(w) != 0.0 for w in spin)


def rigid_body_rebound(run: RunData) -> dict | None:
    """The rigid-body rebound of the module docstring for the run's e (summary restitution), k (summary
    inertia_ratio, else 0.4), V_n (impact_speed), V_t = speed sin(angle) and w_y (ball.spin[1]); None without
    a normal speed or a restitution. Angles in degrees."""
    s, ball = run.summary, run.scene.get("ball") or {}
    e, V_n = s.get("restitution"), run.speed
    if e is None or V_n <= 0.0:
        return None
    mu = friction_coefficient(run)
    k = float(s.get("inertia_ratio") or SOLID_SPHERE)
    m, R = float(s.get("mass") or run.mass), run.radius
    V_t = float(ball.get("speed", 0.0)) * math.sin(math.radians(float(ball.get("angle") or 0.0)))
    w0 = float((ball.get("spin") or [0.0, 0.0, 0.0])[1])
    v_c = V_t - R * w0
    sign = math.copysign(1.0, v_c) if v_c != 0.0 else 0.0
    p = mu * (1.0 + e) * V_n
    sliding = sign * (v_c - sign * (1.0 + 1.0 / k) * p) > 0.0
    if sliding:
        impulse, v_x, w = -sign * p * m, V_t - sign * p, w0 + sign * p / (k * R)
    else:  # the contact point stops: rolling off
        impulse, v_x, w = -m * k * v_c / (1.0 + k), V_t - k * v_c / (1.0 + k), w0 + v_c / ((1.0 + k) * R)
    v_c1, v_z = v_x - R * w, e * V_n
    nu = run.nu
    kappa = 2.0 * (1.0 - nu) / (2.0 - nu)
    return {
        "regime": "gross sliding" if sliding else "rolls off (v_c' = 0)",
        "restitution_tangential": v_x / V_t if V_t > 0.0 else None,
        "rebound_angle": math.degrees(math.atan2(v_x, v_z)),
        "rebound_angle_contact": math.degrees(math.atan2(v_c1, v_z)),
        "velocity_x": v_x,
        "velocity_z": v_z,
        "angular_velocity_y": w,
        "tangential_impulse": impulse,
        "friction_dissipation": 0.5 * m * (V_t**2 - v_x**2) + 0.5 * k * m * R**2 * (w0**2 - w**2),
        "psi1": kappa * v_c / (mu * V_n) if mu > 0.0 else None,
        "psi2": kappa * v_c1 / (mu * V_n) if mu > 0.0 else None,
        "inertia_ratio": k,
    }


def maw_psi2(psi1: float, nu: float) -> float | None:
    """Maw, Barber and Fawcett's psi2(psi1) for an elastic solid sphere (e = 1): psi1 - 4 chi in gross sliding
    (psi1 >= 4 chi, any nu), and for nu = 0.3 (within 0.005) the issue's table from psi1 = 1 to 5, linear
    between its points, from (0, 0) (no tangential motion, none after) and on to (4 chi, 0); None elsewhere."""
    chi = (1.0 - nu) * (1.0 + 1.0 / SOLID_SPHERE) / (2.0 - nu)
    if psi1 >= 4.0 * chi:
        return psi1 - 4.0 * chi
    if abs(nu - MAW_NU) <= 0.005 and psi1 >= 0.0:
        return float(np.interp(psi1, [0.0, *MAW_PSI1, 4.0 * chi], [0.0, *MAW_PSI2, 0.0]))
    return None


def loading_stick_ratio(run: RunData) -> tuple[float | None, np.ndarray]:
    """(median c/a over LOADING_WINDOW of the peak force's time, the window's rows) of an axisymmetric frictional
    run (history.csv stick_radius / contact_radius); (None, no rows) without a stick radius or a peak."""
    h = run.history
    tp = run.summary.get("max_contact_force_time")
    if "stick_radius" not in h or not tp:
        return None, np.zeros(0, dtype=bool)
    t = h["time"]
    rows = (t > LOADING_WINDOW[0] * tp) & (t < LOADING_WINDOW[1] * tp) & (h["contact_radius"] > 0.0)
    if not rows.any():
        return None, rows
    return float(np.median(h["stick_radius"][rows] / h["contact_radius"][rows])), rows


def friction_rows(run: RunData) -> list[tuple[str, str, str, str]]:
    """Rows (FRICTION_HEADER) of an oblique or frictional 3D run: e_t, the rebound angles, the spin, the impulse,
    the friction loss and psi1 / psi2 beside the rigid body and Maw et al.; the peak |T| / (mu F) and the stick
    fraction of history.csv. [] for a frictionless normal impact or the axisymmetric model without friction."""
    if not is_oblique(run) or not (run.is_3d or has_friction(run)):
        return []
    s, ref = run.summary, rigid_body_rebound(run) or {}
    mu = friction_coefficient(run)
    e0 = float(s.get("energy_initial") or 0.0)
    w = s.get("angular_velocity_final") or [None, None, None]
    psi1 = s.get("psi1")
    maw = maw_psi2(float(psi1), run.nu) if psi1 is not None else None
    chi = (1.0 - run.nu) * (1.0 + 1.0 / SOLID_SPHERE) / (2.0 - run.nu)
    wf = s.get("friction_dissipation")
    rows = [
        ("regime", "", ref.get("regime", "n/a"),
         f"gross sliding from psi1 = 4 chi = {4 * chi:.4g}" if mu > 0 else ""),
        ("restitution_tangential", _fmt(s.get("restitution_tangential"), digits=5),
         _fmt(ref.get("restitution_tangential"), digits=5), ""),
        ("rebound_angle", _fmt(s.get("rebound_angle"), "deg"), _fmt(ref.get("rebound_angle"), "deg"), ""),
        ("rebound_angle_contact", _fmt(s.get("rebound_angle_contact"), "deg"),
         _fmt(ref.get("rebound_angle_contact"), "deg"), ""),
        ("angular velocity w_y'", _fmt(w[1], "rad/s"), _fmt(ref.get("angular_velocity_y"), "rad/s"), ""),
        ("tangential_impulse", _fmt(s.get("tangential_impulse"), "N s"), _fmt(ref.get("tangential_impulse"), "N s"),
         ""),
        ("friction_dissipation", _fmt(wf, "J") + (f" ({wf / e0:.3g} E0)" if wf is not None and e0 > 0 else ""),
         _fmt(ref.get("friction_dissipation"), "J"), ""),
        ("psi1", _fmt(psi1), _fmt(ref.get("psi1")), ""),
        ("psi2", _fmt(s.get("psi2")), _fmt(ref.get("psi2")), _fmt(maw)),
        ("inertia_ratio", _fmt(s.get("inertia_ratio")), "", f"{SOLID_SPHERE:g} (solid sphere)"),
    ]
    if has_friction(run):
        h = run.history
        loaded = h["contact_force"] > 0.0
        ratio = h["tangential_force"][loaded] / (mu * h["contact_force"][loaded]) if mu > 0 else np.zeros(0)
        rows += [
            ("max T / (mu F) over the contact", _fmt(float(ratio.max()) if ratio.size else None, digits=5),
             "1 (sliding), < 1 (sticking)", ""),
            ("max stick fraction (area)", _fmt(float(h["stick_fraction"].max()), digits=4), "", ""),
            ("friction_uzawa_steps", str(s.get("friction_uzawa_steps", "n/a")), "", ""),
        ]
        ratio_c, _ = loading_stick_ratio(run)
        if ratio_c is not None:
            beta = (1.0 - 2.0 * run.nu) / (2.0 * (1.0 - run.nu))
            rows.append(("stick radius c/a over the loading (median)", _fmt(ratio_c, digits=3),
                         "", f"Spence 1975: a function of mu / beta = {mu / beta:.3g} (beta = {beta:.4g})"
                         if beta > 0 else "Spence 1975: 1 (beta = 0)"))
    return rows


FRICTION_NOTE = ("Rigid body: the impulse relations of a point contact with the run's own normal restitution e "
                 "and inertia ratio k = J / (m R^2) (exact in gross sliding; otherwise the contact point stops, "
                 "v_c' = 0); v_c = v_x - R w_y is the contact point's velocity. Maw, Barber & Fawcett 1976: psi = "
                 "kappa v_c / (mu V_n), kappa = 2 (1 - nu) / (2 - nu), for an elastic solid sphere with e = 1: "
                 "psi2 = psi1 - 4 chi in gross sliding and, for nu = 0.3, the Cattaneo-Mindlin curve of the issue's "
                 "table (psi1 = 1 .. 5, linear between and from psi2(0) = 0). T is history.csv's tangential_force "
                 "(the whole ball's), F its contact_force: T / (mu F) = 1 where every node slides.")


# ------------------------------------------------------------------------------------------------ figures
def fig_friction(run: RunData, path: Path) -> list[dict]:
    """Three panels over time: the tangential force |T| beside mu F (history's tangential_force and
    contact_force, mu = contact.friction), the stick fraction of the contact area, and the energies kinetic,
    elastic, friction work, total (total_energy: kinetic + elastic (+ potential)) and total + friction work
    (= E0 + contact work: the ledger). Returns what it draws (`analysis.figure_data`)."""
    from ..figure_data import figure_data

    if not has_friction(run):
        raise ReportError("history.csv has no tangential_force (a run without friction)")
    plt = _plt()
    h, mu = run.history, friction_coefficient(run)
    t = h["time"] * US
    fig, (ax, ax2, ax3) = plt.subplots(3, 1, figsize=(7.5, 8.6), sharex=True,
                                       gridspec_kw={"height_ratios": [2, 1, 2]})
    ax.plot(t, h["tangential_force"], "C0-", lw=1.6, label="tangential force |T|")
    ax.plot(t, mu * h["contact_force"], "k--", lw=1.0, label=f"mu F (mu = {mu:g})")
    ax.set_ylabel("force (N)")
    ax.set_title("Friction force against Coulomb's bound (whole ball)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax2.plot(t, h["stick_fraction"], "C2-", label="stick fraction (of the contact area)")
    ax2.set_ylim(-0.05, 1.05)
    ax2.set_ylabel("stick fraction")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    ax3.plot(t, h["kinetic_energy"], "C0-", label="kinetic")
    ax3.plot(t, h["elastic_energy"], "C1-", label="elastic")
    ax3.plot(t, h["friction_work"], "C3-", label="friction work")
    ax3.plot(t, h["total_energy"], "k-", lw=1.0, label="total mechanical (total_energy)")
    ax3.plot(t, h["total_energy"] + h["friction_work"], "k:", lw=1.2, label="total + friction work")
    e0 = run.summary.get("energy_initial")
    ax3.set_title(f"Energy partition (E0 = {e0:.4g} J)" if e0 else "Energy partition", fontsize=10)
    ax3.set_xlabel("time after impact (us)")
    ax3.set_ylabel("energy (J)")
    ax3.grid(alpha=0.3)
    ax3.legend(fontsize=8, ncol=2)
    data = figure_data(fig)
    _save(plt, fig, path)
    return data


def stick_panels(run: RunData) -> list[tuple[str, float, int | None]]:
    """(label, time s, record index or None for the peak) of the stick/slip map: the records of
    contact_patch.npz nearest STICK_FRACTIONS of the contact time, and the peak force."""
    patch = run.patch
    times = patch["times"]
    t_c = run.summary.get("contact_time") or (float(times[-1]) if times.size else 0.0)
    out: list[tuple[str, float, int | None]] = []
    if "peak_stick" in patch:
        out.append(("peak force", float(patch["peak_time"]), None))
    seen = set()
    for frac in STICK_FRACTIONS:
        if not times.size:
            break
        i = int(np.argmin(np.abs(times - frac * t_c)))
        if i not in seen:
            seen.add(i)
            out.append((f"{frac:g} t_c", float(times[i]), i))
    return sorted(out, key=lambda p: p[1])


def stick_state(patch: dict, i: int | None) -> tuple[np.ndarray, np.ndarray]:
    """(in contact, sticking) per candidate of record i (None: the peak force), from contact_patch.npz's forces
    (> 0: in contact) and stick flags."""
    forces = patch["peak_forces"] if i is None else patch["forces"][i]
    stick = patch["peak_stick"] if i is None else patch["stick"][i]
    touching = forces > 0.0
    return touching, touching & stick.astype(bool)


def fig_stick_slip(run: RunData, path: Path) -> list[dict]:
    """The stick (blue) and slip (red) nodes of the contact patch at several times, mirrored to the whole floor
    plane, with the stick share of the loaded area sum_stick w_i / sum_contact w_i in each title. Needs
    contact_patch.npz's per-node flags `stick` (records x candidates) and, for the peak panel, `peak_stick`.
    Returns what it draws (`analysis.figure_data`)."""
    from ..figure_data import figure_data
    from .view3d import mirrored

    patch = run.patch
    if patch is None or "stick" not in patch:
        raise ReportError("contact_patch.npz holds no per-node stick flags (`stick`)")
    plt = _plt()
    panels = stick_panels(run)
    a_max = float(run.summary.get("max_contact_radius") or 0.0)
    win = 1.3 * max(a_max, 1e-9)
    ncol = min(3, len(panels))
    nrow = -(-len(panels) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 3.5 * nrow + 0.5), squeeze=False)
    w = patch["weights"]
    th = np.linspace(0, 2 * np.pi, 200)
    for k, ax in enumerate(axes.ravel()):
        if k >= len(panels):
            ax.set_visible(False)
            continue
        label, t, i = panels[k]
        touching, stick = stick_state(patch, i)
        x, y, v = mirrored(patch, np.where(stick, 2.0, np.where(touching, 1.0, 0.0)))
        ax.plot(x[v == 0] * 1e3, y[v == 0] * 1e3, ".", color="0.8", ms=2, label="_free")
        ax.plot(x[v == 2] * 1e3, y[v == 2] * 1e3, "o", color="C0", ms=4, label="stick")
        ax.plot(x[v == 1] * 1e3, y[v == 1] * 1e3, "o", color="C3", ms=4, label="slip")
        area = float(w[touching].sum())
        share = float(w[stick].sum()) / area if area > 0 else 0.0
        a = math.sqrt(int(patch["copies"]) * area / math.pi)
        if a > 0:
            ax.plot(a * np.cos(th) * 1e3, a * np.sin(th) * 1e3, "k--", lw=0.7, label="_a")
        ax.set_xlim(-win * 1e3, win * 1e3)
        ax.set_ylim(-win * 1e3, win * 1e3)
        ax.set_aspect("equal")
        ax.set_title(f"{t * US:.2f} us ({label}): stick {share:.2f} of the area", fontsize=8.5)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
    axes.ravel()[0].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"Stick (blue) and slip (red) nodes on the floor plane ({patch['symmetry']} model mirrored); "
                 "dashed: the loaded area's radius", fontsize=9)
    data = figure_data(fig)
    _save(plt, fig, path)
    return data


def fig_stick_radius(run: RunData, path: Path) -> list[dict]:
    """The axisymmetric run's stick zone over time: the stick radius c (history.csv stick_radius) beside the
    contact radius a (contact_radius), and their ratio c/a with its median over the loading (LOADING_WINDOW of
    the peak force's time, shaded), where Spence (1975) has it constant. Returns what it draws."""
    from ..figure_data import figure_data

    h = run.history
    if "stick_radius" not in h:
        raise ReportError("history.csv has no stick_radius (an axisymmetric run with friction writes it)")
    plt = _plt()
    t = h["time"] * US
    touching = h["contact_radius"] > 0.0
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7.5, 6.4), sharex=True)
    ax.plot(t, h["contact_radius"] * 1e3, "k-", lw=1.2, label="contact radius a")
    ax.plot(t, h["stick_radius"] * 1e3, "C0-", lw=1.6, label="stick radius c")
    ax.set_ylabel("radius (mm)")
    ax.set_title(f"Stick zone of the axisymmetric contact (mu = {friction_coefficient(run):g})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ratio = np.where(touching, h["stick_radius"] / np.where(touching, h["contact_radius"], 1.0), np.nan)
    ax2.plot(t[touching], ratio[touching], "C0.-", ms=3, lw=0.8, label="c / a")
    median, rows = loading_stick_ratio(run)
    if median is not None:
        ax2.axvspan(t[rows].min(), t[rows].max(), color="0.9", label="loading window")
        ax2.axhline(median, color="C3", ls="--", lw=1.0, label=f"median over the loading {median:.3f}")
    ax2.set_ylim(-0.05, 1.05)
    ax2.set_xlabel("time after impact (us)")
    ax2.set_ylabel("c / a")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    data = figure_data(fig)
    _save(plt, fig, path)
    return data
