"""The sweep's oblique-impact plots (issue 18): e_t, the spin, the rebound angles against ball.angle, and psi2
against psi1, beside the rigid body and the references.

Drawn when a sweep varies `ball.angle` and its finished rows have `restitution_tangential` and `psi1` (a run with
friction; psi1 is null without it): DIR/sweep_oblique.png (every panel) and one PNG per panel (OBLIQUE_PANELS).

Rigid body (a point contact; per row, from the row's own normal restitution e = `restitution` and inertia ratio
k = J / (m R^2) = `inertia_ratio`, and its scene's mu = contact.friction, R, V_n = speed cos(angle) (the scene's
impact_speed), V_t = speed sin(angle), w0 = ball.spin[1]; Brach, Mechanical Impact Dynamics, ch. 4). The contact
point's velocity is v_c = v_x - R w_y (r_c = (0, 0, -R)); a tangential impulse -P along x (P > 0 against v_c > 0)
gives

    v_x' = V_t - P / m,   w_y' = w0 + P / (k m R)   (its moment about the centre, R P about +y),
    v_c' = v_c - (1 + 1/k) P / m.

Gross sliding (Coulomb, the contact point slides throughout): P = s mu m (1 + e) V_n with s = sign(v_c), so

    e_t = 1 - s mu (1 + e) V_n / V_t,   w_y' = w0 + s mu (1 + e) V_n / (k R),
    tan(theta2) = (v_c - s (1 + 1/k) mu (1 + e) V_n) / (e V_n)   (the contact point; the centre: v_x' / (e V_n));

it holds while s v_c' >= 0, i.e. (1 + 1/k) mu (1 + e) V_n <= |v_c|. Below that the contact point stops (the
rolling limit): v_c' = 0 gives P = m k v_c / (1 + k), so

    e_t = 1 - k v_c / ((1 + k) V_t),   w_y' = w0 + v_c / ((1 + k) R),   theta2 = 0 (contact point).

The gross-sliding curve is drawn where it holds (NaN elsewhere, where it would overshoot the rolling limit), the
rolling limit at every row (the rigid body is the one of them that holds).

References, kept here with their citations:
- Maw, Barber and Fawcett 1976 (Wear 38:101) and 1981 (J. Lubr. Technol. 103:74), an elastic solid sphere on a
  rigid plane, nu = 0.3: psi2 = -0.06, -0.84, -1.38, -1.44, -0.77 at psi1 = 1 .. 5 (issue 18's table), and gross
  sliding psi2 = psi1 - 4 chi with chi = (1 - nu)(1 + 1/k) / (2 - nu) (e = 1); psi = kappa v_c / (mu V_n),
  kappa = 2 (1 - nu) / (2 - nu).
- Chung and Ooi 2011 (Granular Matter 13:643), test 4, the aluminium oxide sphere (R 2.5 mm, E 380 GPa, nu 0.23,
  3.9 m/s, mu 0.092): their finite-element rebound angle of the contact point, drawn only for a scene that is
  that one (each within 1 %).

Values come from the table rows (sweep.csv's strings after a re-read, or numbers): `number` and `vector` parse
both. matplotlib (Agg), rank 0 (or the rank given the figure).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis.figure_data import figure_data
from .cases import Case, Vary

__all__ = ["ANGLE_KEY", "CHUNG_OOI_ANGLE", "CHUNG_OOI_CONTACT_ANGLE", "CHUNG_OOI_SCENE", "MAW_NU", "MAW_PSI1",
           "MAW_PSI2", "OBLIQUE_PANELS", "chi", "chung_ooi_matches", "is_oblique_sweep", "number", "oblique_names",
           "plot_oblique", "rigid_body", "vector"]

ANGLE_KEY = "ball.angle"
#: Maw, Barber and Fawcett 1976/1981, nu = 0.3: psi2 at psi1.
MAW_PSI1 = (1.0, 2.0, 3.0, 4.0, 5.0)
MAW_PSI2 = (-0.06, -0.84, -1.38, -1.44, -0.77)
MAW_NU = 0.3
#: Chung and Ooi 2011, test 4, Al2O3 sphere: the finite-element rebound angle of the contact point (deg) at the
#: incidence angles (deg).
CHUNG_OOI_ANGLE = (10.0, 20.0, 30.0, 40.0, 50.0, 60.0)
CHUNG_OOI_CONTACT_ANGLE = (-1.6, -7.5, -3.6, 11.6, 29.4, 47.8)
#: Their scene: R (m), E (Pa), nu, speed (m/s), mu; a sweep's scene matches within CHUNG_OOI_TOLERANCE.
CHUNG_OOI_SCENE = {"radius": 2.5e-3, "youngs_modulus": 380e9, "poisson_ratio": 0.23, "speed": 3.9, "friction": 0.092}
CHUNG_OOI_TOLERANCE = 0.01
SOLID_SPHERE = 0.4  # k of a rigid solid sphere, where a row has no inertia_ratio
#: (figure name, row column, y label): the panels against the angle; "sweep_psi" (psi2 against psi1) is last.
OBLIQUE_PANELS = (
    ("sweep_restitution_tangential", "restitution_tangential", "tangential restitution e_t = v_x' / V_t"),
    ("sweep_spin", "angular_velocity_final", "spin w_y' (rad/s)"),
    ("sweep_rebound_angle", "rebound_angle", "rebound angle, centre (deg)"),
    ("sweep_rebound_angle_contact", "rebound_angle_contact", "rebound angle, contact point (deg)"),
)
PSI_PANEL = "sweep_psi"
COMBINED = "sweep_oblique"
RUN, SLIDING, ROLLING = "run", "rigid body, gross sliding", "rigid body, rolling limit (v_c' = 0)"
MAW_LABEL = "Maw et al. 1976/1981 (nu = 0.3)"
MAW_LINE = "gross sliding psi2 = psi1 - 4 chi"
CHUNG_OOI_LABEL = "Chung & Ooi 2011 FE (test 4, Al2O3)"


# ------------------------------------------------------------------------------------------ values of a row
def number(value: Any) -> float | None:
    """A finite float from a row's cell (a number or sweep.csv's text), else None ("", None, "nan", text)."""
    if isinstance(value, bool) or value is None:
        return None
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


_SEPARATORS = re.compile(r"[\s,;]+")


def vector(value: Any) -> list[float] | None:
    """A vector from a row's cell: a list / tuple / array of numbers, or sweep.csv's text of one ("[0.0, 49.3,
    0.0]", "(0 49.3 0)", "0.0;49.3;0.0"); None when empty or when any component is not a finite number."""
    if value is None or isinstance(value, bool):
        return None
    if isinstance(value, str):
        text = value.strip().strip("[]()").strip()
        parts = [p for p in _SEPARATORS.split(text) if p]
    else:
        try:
            parts = list(np.asarray(value, dtype=float).ravel())
        except (TypeError, ValueError):
            return None
    out = [number(p) for p in parts]
    return out if out and all(x is not None for x in out) else None  # type: ignore[return-value]


def _spin_y(value: Any) -> float | None:
    v = vector(value)
    return v[1] if v is not None and len(v) >= 2 else None


def _value(row: Mapping[str, Any], column: str) -> float | None:
    """The plotted value of a row: the y spin of angular_velocity_final, the number of any other column."""
    if row.get("status") != "done":
        return None
    return _spin_y(row.get(column)) if column == "angular_velocity_final" else number(row.get(column))


# ------------------------------------------------------------------------------------------ the rigid body
def chi(nu: float, k: float) -> float:
    """Maw, Barber and Fawcett's chi = (1 - nu)(1 + 1/k) / (2 - nu) (1.441 for a solid sphere, nu = 0.3)."""
    return (1.0 - nu) * (1.0 + 1.0 / k) / (2.0 - nu)


def rigid_body(e, mu, V_n, V_t, w0, R, k) -> dict[str, np.ndarray]:
    """The rigid-body rebound of the module docstring, vectorised over rows (numpy broadcasting).

    Returns arrays under the summary names ("restitution_tangential", "angular_velocity_final" (w_y'),
    "rebound_angle", "rebound_angle_contact", degrees) for "sliding" (gross sliding, NaN where it does not hold)
    and "rolling" (the rolling limit v_c' = 0), and "holds" (True where gross sliding holds)."""
    e, mu, V_n, V_t, w0, R, k = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (e, mu, V_n, V_t, w0, R, k)))
    v_c = V_t - R * w0
    s = np.sign(v_c)
    p = mu * (1.0 + e) * V_n  # the Coulomb impulse over m
    holds = (1.0 + 1.0 / k) * p <= np.abs(v_c)
    v_z = e * V_n
    with np.errstate(divide="ignore", invalid="ignore"):
        def rebound(v_x, w):
            return {"restitution_tangential": np.where(V_t > 0.0, v_x / V_t, np.nan), "angular_velocity_final": w,
                    "rebound_angle": np.degrees(np.arctan2(v_x, v_z)),
                    "rebound_angle_contact": np.degrees(np.arctan2(v_x - R * w, v_z))}

        sliding = rebound(V_t - s * p, w0 + s * p / (k * R))
        rolling = rebound(V_t - k * v_c / (1.0 + k), w0 + v_c / ((1.0 + k) * R))
    sliding = {key: np.where(holds, val, np.nan) for key, val in sliding.items()}
    return {"sliding": sliding, "rolling": rolling, "holds": holds}


def chung_ooi_matches(scene) -> bool:
    """Whether a scene is Chung and Ooi's test 4 Al2O3 sphere (R, E, nu, speed, mu each within 1 %)."""
    b = scene.ball
    have = {"radius": b.radius, "youngs_modulus": b.youngs_modulus, "poisson_ratio": b.poisson_ratio,
            "speed": b.speed, "friction": scene.contact.friction}
    return all(v is not None and abs(v - ref) <= CHUNG_OOI_TOLERANCE * abs(ref) for v, ref in
               ((have[key], ref) for key, ref in CHUNG_OOI_SCENE.items()))


# ------------------------------------------------------------------------------------------ which figures
def _angle_vary(varies: Sequence[Vary]) -> Vary | None:
    return next((v for v in varies if v.key == ANGLE_KEY), None)


def is_oblique_sweep(varies: Sequence[Vary], rows: Sequence[Mapping[str, Any]]) -> bool:
    """A sweep over ball.angle with a finished row that has restitution_tangential and psi1 (friction)."""
    return _angle_vary(varies) is not None and any(
        r.get("status") == "done" and number(r.get("restitution_tangential")) is not None
        and number(r.get("psi1")) is not None for r in rows)


def oblique_names(varies: Sequence[Vary], rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The PNG files (without .png) `plot_oblique` draws: sweep_oblique and the panels with a finished value
    (sweep_psi where rows have psi2); [] for a sweep that is not an oblique one with friction."""
    if not is_oblique_sweep(varies, rows):
        return []
    panels = [name for name, col, _ in OBLIQUE_PANELS if any(_value(r, col) is not None for r in rows)]
    if any(_value(r, "psi1") is not None and _value(r, "psi2") is not None for r in rows):
        panels.append(PSI_PANEL)
    return [COMBINED, *panels]


# ------------------------------------------------------------------------------------------ the plots
def _groups(cases: Sequence[Case], angle: Vary) -> dict[tuple, list[Case]]:
    """Cases grouped by the values of the varied keys other than ball.angle (one line each), by angle."""
    groups: dict[tuple, list[Case]] = {}
    for c in cases:
        groups.setdefault(tuple(kv for kv in c.values if kv[0] != angle.key), []).append(c)
    return {key: sorted(m, key=lambda c: float(c.value(angle.key))) for key, m in groups.items()}


def _group_data(members: Sequence[Case], angle: Vary, by_name: Mapping[str, Mapping[str, Any]]) -> dict:
    """For one line: the finished rows' angles, values and rigid body (per row), the failed cases' angles."""
    done = [c for c in members if by_name[c.name].get("status") == "done"
            and number(by_name[c.name].get("restitution")) is not None]
    rows = [by_name[c.name] for c in done]
    x = np.array([float(c.value(angle.key)) for c in done])
    sc = [c.scene for c in done]
    k = [number(r.get("inertia_ratio")) or SOLID_SPHERE for r in rows]
    rb = rigid_body([number(r["restitution"]) for r in rows], [s.contact.friction for s in sc],
                    [s.impact_speed for s in sc], [s.tangential_speed for s in sc], [s.ball.spin[1] for s in sc],
                    [s.ball.radius for s in sc], k)
    values = {col: np.array([np.nan if (v := _value(r, col)) is None else v for r in rows])
              for col in (*(p[1] for p in OBLIQUE_PANELS), "psi1", "psi2")}
    failed = [float(c.value(angle.key)) for c in members if by_name[c.name].get("status") == "failed"]
    scene = members[0].scene
    return {"x": x, "values": values, "rigid": rb, "failed": failed, "k": float(np.median(k)) if k else SOLID_SPHERE,
            "nu": scene.ball.poisson_ratio, "chung_ooi": chung_ooi_matches(scene)}


def _finite(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    keep = np.isfinite(x) & np.isfinite(y)
    return x[keep], y[keep]


def _draw_angle_panel(ax, column: str, ylabel: str, lines: dict, angle: Vary, colors) -> None:
    from matplotlib import ticker

    for n, (key, d) in enumerate(lines.items()):
        color = colors[n % len(colors)]
        tag = ", ".join(f"{k.rpartition('.')[2]}={v}" for k, v in key)
        tag = f" {tag}" if tag else ""
        ax.plot(*_finite(d["x"], d["values"][column]), "o-", color=color, ms=5, lw=1.2, label=f"{RUN}{tag}")
        dark, grey = ("black", "0.45") if len(lines) == 1 else (color, color)  # one line: references in grey
        ax.plot(d["x"], d["rigid"]["sliding"][column], "--^", color=dark, mfc="none", ms=7, lw=1.2,
                label=f"{SLIDING}{tag}")
        ax.plot(d["x"], d["rigid"]["rolling"][column], ":", color=grey, lw=1.4, label=f"{ROLLING}{tag}")
        if d["failed"]:
            ax.plot(d["failed"], [0.0] * len(d["failed"]), "x", color="red", ms=9, mew=2, clip_on=False,
                    transform=ax.get_xaxis_transform(), label="failed" if n == 0 else None)
        if column == "rebound_angle_contact" and d["chung_ooi"]:
            ax.plot(CHUNG_OOI_ANGLE, CHUNG_OOI_CONTACT_ANGLE, "s", color="black", mfc="none", ms=6,
                    label=f"{CHUNG_OOI_LABEL}{tag}")
    if column in ("rebound_angle", "rebound_angle_contact"):
        ax.axhline(0.0, color="0.6", lw=0.6)
    span = np.ptp([float(t) for t in angle.texts])
    ax.xaxis.set_major_locator(ticker.MultipleLocator(10.0 if span <= 60.0 else 15.0))
    ax.set_xlabel("ball.angle (deg)")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)


def _draw_psi_panel(ax, lines: dict, colors) -> None:
    top = 8.0
    for n, (key, d) in enumerate(lines.items()):
        color = colors[n % len(colors)]
        tag = ", ".join(f"{k.rpartition('.')[2]}={v}" for k, v in key)
        tag = f" {tag}" if tag else ""
        px, py = _finite(d["values"]["psi1"], d["values"]["psi2"])
        ax.plot(px, py, "o-", color=color, ms=5, lw=1.2, label=f"{RUN}{tag}")
        top = max(top, float(px.max()) * 1.05 if px.size else top)
        start = 4.0 * chi(d["nu"], d["k"])
        gx = np.linspace(start, max(top, start + 1.0), 2)
        ax.plot(gx, gx - start, "--", color="black" if len(lines) == 1 else color, lw=1.2,
                label=f"{MAW_LINE}{tag} (chi = {start / 4:.4g})")
    ax.plot(MAW_PSI1, MAW_PSI2, "s", color="black", mfc="none", ms=6, label=MAW_LABEL)
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel("psi1 = kappa v_c / (mu V_n)")
    ax.set_ylabel("psi2 = kappa v_c' / (mu V_n)")
    ax.grid(True, alpha=0.3)


def plot_oblique(out: Path, cases: Sequence[Case], varies: Sequence[Vary], rows: Sequence[Mapping[str, Any]],
                 only: Sequence[str] | None = None, shown: dict[str, list[dict[str, Any]]] | None = None) -> list[Path]:
    """Draw the `oblique_names` figures (`only` those listed); returns the files written, and puts each one's
    `figure_data` into `shown` (a dict) by file name."""
    names = oblique_names(varies, rows)
    wanted = [n for n in names if only is None or n in only]
    if not wanted:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    angle = _angle_vary(varies)
    by_name = {r["case"]: r for r in rows}
    lines = {key: _group_data(members, angle, by_name) for key, members in _groups(cases, angle).items()}
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    panels = [p for p in OBLIQUE_PANELS if p[0] in names]

    def draw(ax, name):
        if name == PSI_PANEL:
            _draw_psi_panel(ax, lines, colors)
        else:
            _, column, ylabel = next(p for p in panels if p[0] == name)
            _draw_angle_panel(ax, column, ylabel, lines, angle, colors)

    def save(fig, name):
        path = out / f"{name}.png"
        fig.savefig(path, dpi=100)
        if shown is not None:
            shown[path.name] = figure_data(fig)
        plt.close(fig)
        return path

    written = []
    singles = [p[0] for p in panels] + ([PSI_PANEL] if PSI_PANEL in names else [])
    for name in singles:
        if name in wanted:
            fig, ax = plt.subplots(figsize=(5.0, 3.6), gridspec_kw={"left": 0.16, "right": 0.97, "bottom": 0.14,
                                                                   "top": 0.96})
            draw(ax, name)
            ax.legend(fontsize=6)
            written.append(save(fig, name))
    if COMBINED in wanted:
        ncols = min(3, len(singles))
        nrows = math.ceil(len(singles) / ncols)
        fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 3.6 * nrows), squeeze=False,
                                 gridspec_kw={"left": 1.0 / (4.6 * ncols), "right": 1 - 0.15 / (4.6 * ncols),
                                              "bottom": 0.5 / (3.6 * nrows), "top": 1 - 0.4 / (3.6 * nrows),
                                              "wspace": 0.4, "hspace": 0.35})
        for ax, name in zip(axes.flat, singles, strict=False):
            draw(ax, name)
            ax.legend(fontsize=6)
        for ax in list(axes.flat)[len(singles):]:
            ax.set_visible(False)
        fig.suptitle(f"sweep {cases[0].scene.name}: oblique impact, runs beside the rigid body, Maw et al. "
                     "and Chung & Ooi", fontsize=10)
        written.insert(0, save(fig, COMBINED))
    return written
