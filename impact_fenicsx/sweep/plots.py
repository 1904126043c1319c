"""The sweep's plots: the summary scalars a user looks at against the first varied key, theory beside them.

Restitution, contact time, peak force, contact radius and indentation (and, for a plastic ball, the dent and
the plastic work) of the finished cases, one line per combination of the other varied keys; beside them the
quasi-static theory of the same scene: Hertz (Johnson, Contact Mechanics, sec. 11.4: `HertzImpact`) for an
elastic ball, Thornton 1997 (`ThorntonImpact`, limiting pressure 1.6 Y) for a j2 ball. The theory is drawn as
a curve through the key's range when the key is a float of the scene (each point a validated scene,
`Scene.with_overrides`), else at the cases' values. The x axis is logarithmic where the key spans a decade
or more, and so are the power-law quantities then (Hertz: t_c ~ v^(-1/5), F ~ v^(6/5), a, delta ~ v^(2/5)).
Failed cases are marked with a red x on the x axis. A sweep over ball.angle with friction also gets the oblique
impact's figures (oblique.py: e_t, spin, rebound angles beside the rigid body, psi2(psi1) beside Maw et al.).

DIR/sweep.png holds every panel, DIR/sweep_<quantity>.png each one. matplotlib (Agg), rank 0 only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..config.scene import SCHEMA, Scene, SceneError
from ..analysis.figure_data import figure_data  # noqa: F401  (re-exported: sweep.plots.figure_data)
from .cases import Case, Vary, is_numeric
from .oblique import oblique_names, plot_oblique
from .table import present_quantities

__all__ = ["LOG_SPAN", "POWER_LAWS", "figure_names", "plot_sweep", "theory", "theory_name", "uses_log_axis"]

#: The x axis is logarithmic when max/min of a positive key is at least this (a decade).
LOG_SPAN = 10.0
#: Quantities drawn on a log y axis with a log x axis (power laws of Hertz and Thornton).
POWER_LAWS = ("contact_time", "max_contact_force", "max_contact_radius", "max_indentation", "dent", "plastic_work")
CURVE_POINTS = 60  # points of a theory curve


def ball_model(scene: Scene) -> str:
    """"elastic" or "j2" (`ball.model`, elastic where the scene has no such key)."""
    return getattr(scene.ball, "model", "elastic")


def theory_name(scene: Scene) -> str:
    return "Thornton 1997" if ball_model(scene) == "j2" else "Hertz"


def theory(scene: Scene) -> dict[str, float]:
    """Quasi-static theory of the scene's impact under the summary.json names (s, N, m, J); {} at rest.

    Elastic: Hertz (restitution 1). j2: Thornton 1997 with p_y = 1.6 Y, contact time from its time
    integration (rtol 1e-6: a curve to look at), the dent delta_r, and the plastic work 1/2 m v^2 - rebound energy.
    Both with the floor's modulus, and for a free floor (mass M) its effective mass; the ball's own restitution
    is then (e M - m) / (m + M) of the relative one e (momentum).
    """
    b, v = scene.ball, scene.impact_speed
    if v <= 0:
        return {}
    floor, M = scene.floor_material, scene.floor_mass

    def own(e: float) -> float:
        return e if M is None else (e * M - b.mass) / (b.mass + M)

    if ball_model(scene) == "j2":
        from ..analysis.thornton import ThorntonImpact  # scipy: imported only for plastic balls

        t = ThorntonImpact.from_ball(b.radius, b.density, b.youngs_modulus, b.poisson_ratio, v, b.yield_strength,
                                     floor_youngs_modulus=floor["youngs_modulus"] if floor else None,
                                     floor_poisson_ratio=floor["poisson_ratio"] if floor else None, floor_mass=M,
                                     floor_radius=scene.floor.radius if scene.floor.shape == "sphere" else None)
        return {"restitution": own(t.restitution), "contact_time": float(t.time_history(rtol=1e-6).contact_time),
                "max_contact_force": t.max_force, "max_contact_radius": t.max_contact_radius,
                "max_indentation": t.max_approach, "dent": t.residual_approach,
                "plastic_work": t.kinetic_energy - t.rebound_energy}
    h = scene.hertz_impact()
    return {"restitution": own(1.0), "contact_time": h.contact_time, "max_contact_force": h.max_contact_force,
            "max_contact_radius": h.max_contact_radius, "max_indentation": h.max_indentation}


def uses_log_axis(values: Sequence[Any]) -> bool:
    """Whether numeric, positive values span a decade or more (LOG_SPAN)."""
    if not values or not is_numeric(values):
        return False
    lo, hi = min(values), max(values)
    return lo > 0 and hi / lo >= LOG_SPAN


def _float(v: Any) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _lines(cases: Sequence[Case], varies: Sequence[Vary]) -> dict[tuple, list[Case]]:
    """Cases grouped by the values of the varied keys other than the first: one line each."""
    groups: dict[tuple, list[Case]] = {}
    for c in cases:
        groups.setdefault(c.values[1:], []).append(c)
    return groups


def _theory_curve(case: Case, vary: Vary, xs: np.ndarray) -> dict[str, np.ndarray]:
    """Theory at each x of the first varied key, the other values those of `case` (NaN where invalid)."""
    out: dict[str, list[float]] = {}
    for i, x in enumerate(xs):
        try:
            values = theory(case.scene.with_overrides([f"{vary.key}={float(x)!r}"]))
        except (SceneError, ValueError):
            values = {}
        for k, val in values.items():
            out.setdefault(k, [math.nan] * len(xs))[i] = val
    return {k: np.array(v) for k, v in out.items()}


def _log_axis(axis, set_scale) -> None:
    """A log axis labelled in plain numbers at 1, 2, 3, 5 x 10^k (1, 2, 5 over two decades, 1 beyond), no minor
    ticks (mathtext labels and the minor ticks' artists cost seconds to set up). Call it after the data."""
    from matplotlib import ticker

    set_scale("log")
    lo, hi = axis.get_view_interval()
    decades = math.log10(hi / lo) if lo > 0 and hi > lo else 1.0
    subs = (1.0, 2.0, 3.0, 5.0) if decades <= 1.5 else (1.0, 2.0, 5.0) if decades <= 2.5 else (1.0,)
    axis.set_major_locator(ticker.LogLocator(base=10.0, subs=subs))
    axis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_locator(ticker.NullLocator())  # minor log ticks: hundreds of artists, most of the time


def figure_names(varies: Sequence[Vary], rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The PNG files (without .png) `plot_sweep` draws for these rows: "sweep" (every panel) and "sweep_<key>"
    for each quantity with a finished value, then for a sweep over ball.angle with friction the oblique ones
    (oblique.py: sweep_oblique, sweep_restitution_tangential, sweep_spin, sweep_rebound_angle,
    sweep_rebound_angle_contact, sweep_psi); [] when there is nothing to plot."""
    columns = list(rows[0]) if rows else []
    keys = [q[0] for q in present_quantities(columns)
            if any(_float(r[q[1]]) is not None for r in rows if r["status"] == "done")]
    names = ["sweep", *(f"sweep_{k}" for k in keys)] if keys and varies else []
    return names + oblique_names(varies, rows)


def plot_sweep(out: Path, cases: Sequence[Case], varies: Sequence[Vary], rows: Sequence[Mapping[str, Any]],
               only: Sequence[str] | None = None, shown: dict[str, list[dict[str, Any]]] | None = None) -> list[Path]:
    """Draw DIR/sweep.png (every panel) and DIR/sweep_<quantity>.png from the table rows (`only` those of
    `figure_names` listed, e.g. a rank's share); returns the files written. If `shown` is a dict, it receives
    the `figure_data` of each file, by file name."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    names = figure_names(varies, rows)
    wanted = [n for n in names if only is None or n in only]
    if not wanted:
        return []
    oblique = plot_oblique(out, cases, varies, rows, only=wanted, shown=shown)
    wanted = [n for n in wanted if n not in oblique_names(varies, rows)]
    if not wanted:
        return oblique
    first = varies[0]
    quantities = [q for q in present_quantities(list(rows[0])) if f"sweep_{q[0]}" in names]
    numeric = is_numeric(first.values)
    log_x = uses_log_axis(first.values)
    dense = numeric and SCHEMA.keys[first.key].kind == "float"
    position = {t: (float(v) if numeric else float(i)) for i, (t, v) in enumerate(zip(first.texts, first.values,
                                                                                      strict=True))}
    by_name = {r["case"]: r for r in rows}
    lines = _lines(cases, varies)
    curves = {}
    for key, members in lines.items():
        if dense:
            lo, hi = min(position.values()), max(position.values())
            xs = np.geomspace(lo, hi, CURVE_POINTS) if log_x else np.linspace(lo, hi, CURVE_POINTS)
            curves[key] = (xs, _theory_curve(members[0], first, xs))
        else:
            xs = np.array([position[c.value(first.key)] for c in members])
            th = [theory(c.scene) for c in members]
            curves[key] = (xs, {k: np.array([t.get(k, math.nan) for t in th]) for k in (th[0] if th else {})})
    name = theory_name(cases[0].scene)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]

    def draw(ax, q):
        tkey, col, label, unit, scale = q
        for n, (key, members) in enumerate(lines.items()):
            color = colors[n % len(colors)]
            tag = ", ".join(f"{k.rpartition('.')[2]}={v}" for k, v in key)
            xs, ys, fx = [], [], []
            for c in members:
                r = by_name[c.name]
                x = position[c.value(first.key)]
                y = _float(r[col]) if r["status"] == "done" else None
                if y is not None:
                    xs.append(x)
                    ys.append(y * scale)
                elif r["status"] == "failed":
                    fx.append(x)
            ax.plot(xs, ys, "o-" if numeric else "o", color=color, ms=5, lw=1.2,
                    label=f"run{' ' + tag if tag else ''}")
            if fx:
                ax.plot(fx, [0.0] * len(fx), "x", color="red", ms=9, mew=2, clip_on=False,
                        transform=ax.get_xaxis_transform(), label="failed" if n == 0 else None)
            cx, th = curves[key]
            if tkey in th and np.isfinite(th[tkey]).any():
                style = "--" if dense else "_"
                ax.plot(cx, th[tkey] * scale, style, color=color, lw=1.2, ms=14, mew=1.5,
                        label=f"{name}{' ' + tag if tag else ''}")
        if log_x:
            _log_axis(ax.xaxis, ax.set_xscale)
            if tkey in POWER_LAWS and all(_float(r[col]) is None or _float(r[col]) > 0 for r in rows):
                _log_axis(ax.yaxis, ax.set_yscale)
        if not numeric or len(position) <= 10:  # the cases' values as given, where they fit
            from matplotlib import ticker

            ax.xaxis.set_major_locator(ticker.FixedLocator(list(position.values())))
            ax.xaxis.set_major_formatter(ticker.FixedFormatter(list(position)))
            ax.xaxis.set_minor_locator(ticker.NullLocator())
        ax.set_xlabel(first.key)
        ax.set_ylabel(f"{label} ({unit})" if unit != "1" else label)
        ax.grid(True, alpha=0.3)

    written = []
    for q in quantities:
        if f"sweep_{q[0]}" not in wanted:
            continue
        fig, ax = plt.subplots(figsize=(5.0, 3.6), gridspec_kw={"left": 0.16, "right": 0.97, "bottom": 0.14,
                                                               "top": 0.96})
        draw(ax, q)
        ax.legend(fontsize=7)
        path = out / f"sweep_{q[0]}.png"
        fig.savefig(path, dpi=100)
        if shown is not None:
            shown[path.name] = figure_data(fig)
        plt.close(fig)
        written.append(path)
    if "sweep" not in wanted:
        return written + oblique
    ncols = min(3, len(quantities))
    nrows = math.ceil(len(quantities) / ncols)
    # fixed margins instead of tight_layout, which draws the figure once more to measure it
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.3 * ncols, 3.4 * nrows), squeeze=False,
                             gridspec_kw={"left": 1.0 / (4.3 * ncols), "right": 1 - 0.15 / (4.3 * ncols),
                                          "bottom": 0.5 / (3.4 * nrows), "top": 1 - 0.4 / (3.4 * nrows),
                                          "wspace": 0.45, "hspace": 0.35})
    for ax, q in zip(axes.flat, quantities, strict=False):
        draw(ax, q)
    for ax in list(axes.flat)[len(quantities):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"sweep {cases[0].scene.name}: runs and {name}", fontsize=10)
    path = out / "sweep.png"
    fig.savefig(path, dpi=100)
    if shown is not None:
        shown[path.name] = figure_data(fig)
    plt.close(fig)
    written.insert(0, path)
    return written + oblique
