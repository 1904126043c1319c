"""The stress wave on the mirrored half disk (thesis Fig. 4.2): drawn with pyvista in a subprocess under
`xvfb-run -a` (pyvista needs an X server), or with matplotlib if that fails."""

from __future__ import annotations

import logging
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from .figures import _plt
from .run_data import US, ReportError, RunData

log = logging.getLogger(__name__)


def _wave_panels(run: RunData):
    """(time, triangles (n, 3, 2) mirrored, cell values log10 |sigma| (Pa), front distance) per wave time."""
    from ..stress_measures import WAVE_TIMES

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
        cmd = [sys.executable, "-c", "from impact_fenicsx.analysis.report.wave_view import render_wave_pyvista; "
               f"render_wave_pyvista({str(tmp)!r}, {str(path)!r})"]
        if xvfb and not os.environ.get("DISPLAY"):
            cmd = [xvfb, "-a", *cmd]
        env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[3]), PYVISTA_OFF_SCREEN="true")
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
