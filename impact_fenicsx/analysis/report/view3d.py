"""The 3D run's figures (issue 17): the contact pressure map on the floor plane from contact_patch.npz beside
Hertz, and the ball's von Mises stress near the south pole at the peak force from fields.xdmf / fields.h5,
drawn with pyvista off screen in a subprocess (as wave_view.py), or with matplotlib if that fails.

The pressure of candidate i is p_i = F_i / w_i (nodal force over its lumped area); the modelled part (half
or quarter ball) is mirrored to the whole plane with geometry/kinematics.py's `mirror_images`. Hertz (Johnson
sec. 3.4): p(r) = p0 (1 - r^2/a^2)^(1/2), p0 = 3 F / (2 pi a^2), here with the run's peak force F and the
radius a = (copies sum_active w_i / pi)^(1/2) of the loaded area (the run's own contact radius).
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ...elastic_constants import lame_from_young
from ...geometry.kinematics import mirror_images
from .figures import _plt, _save
from .run_data import US, ReportError, RunData
from .theory import hertz_p0

log = logging.getLogger(__name__)

#: Fractions of the simulated contact time of the pressure map panels (the peak force's panel is added).
PATCH_FRACTIONS = (0.15, 0.3, 0.75)
#: Displacement magnification of the 3D stress view, and its window around the south pole in contact radii.
WARP = 10.0
WINDOW_RADII = 2.0


# ---------------------------------------------------------------------------------------- the contact patch
def patch_pressure(patch: dict, forces: np.ndarray) -> tuple[np.ndarray, float, float]:
    """(p_i = F_i / w_i in Pa, the whole ball's force F in N, the radius of the loaded area a in m) of the
    nodal forces `forces` (N, modelled part) of contact_patch.npz."""
    w, copies = patch["weights"], int(patch["copies"])
    loaded = forces > 0.0
    return forces / w, copies * float(forces.sum()), math.sqrt(copies * float(w[loaded].sum()) / math.pi)


def mirrored(patch: dict, values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, y, values) over the whole floor plane: the candidates mirrored by the model's symmetry, the points
    on a symmetry plane (which the reflection maps to themselves) kept once."""
    pts = np.column_stack([patch["x"], patch["y"], np.zeros(patch["x"].size)])
    xs, vs = [], []
    for R in mirror_images(str(patch["symmetry"])):
        xs.append(pts @ R.T)
        vs.append(values)
    xyz, vals = np.vstack(xs), np.concatenate(vs)
    scale = max(float(np.abs(xyz).max()), 1e-300)
    _, keep = np.unique(np.round(xyz[:, :2] / scale, 9), axis=0, return_index=True)
    keep = np.sort(keep)
    return xyz[keep, 0], xyz[keep, 1], vals[keep]


def patch_panels(run: RunData) -> list[tuple[str, float, np.ndarray]]:
    """(label, time s, nodal forces N) of the map panels: the records nearest PATCH_FRACTIONS of the contact
    time and the peak force."""
    patch = run.patch
    times = patch["times"]
    t_c = run.summary.get("contact_time") or (float(times[-1]) if times.size else 0.0)
    out = [("peak force", float(patch["peak_time"]), patch["peak_forces"])]
    if times.size:
        for frac in PATCH_FRACTIONS:
            i = int(np.argmin(np.abs(times - frac * t_c)))
            out.append((f"{frac:g} t_c", float(times[i]), patch["forces"][i]))
    return sorted(out, key=lambda p: p[1])


def fig_contact_patch(run: RunData, path: Path) -> None:
    """The pressure map p = F_i / w_i on the floor plane at several times (filled contours on the mirrored
    candidates) with Hertz's radius a(t) of the quasi-static impact (white) and the loaded area's (red
    dashed), and the radial profile at the peak force beside Hertz's p0 (1 - r^2/a^2)^(1/2)."""
    import matplotlib.tri as mtri

    if run.patch is None:
        raise ReportError("no contact_patch.npz (written by 3D runs)")
    plt = _plt()
    patch = run.patch
    panels = patch_panels(run)
    p_peak, f_peak, a_peak = patch_pressure(patch, patch["peak_forces"])
    vmax = max(float(p_peak.max()), 1.0) / 1e9
    win = 1.4 * max(a_peak, float(run.summary.get("max_contact_radius") or 0.0), 1e-9)
    fig, axes = plt.subplots(1, len(panels) + 1, figsize=(3.3 * len(panels) + 4.6, 3.9),
                             gridspec_kw={"width_ratios": [1] * len(panels) + [1.5]})
    th = np.linspace(0, 2 * np.pi, 200)
    m = None
    for ax, (label, t, forces) in zip(axes[:-1], panels, strict=True):
        p, force, a = patch_pressure(patch, forces)
        x, y, v = mirrored(patch, p)
        tri = mtri.Triangulation(x * 1e3, y * 1e3)
        m = ax.tricontourf(tri, v / 1e9, levels=np.linspace(0.0, vmax, 17), cmap="viridis", extend="max")
        if run.impact is not None:
            a_h = float(np.cbrt(3 * run.impact.force_time_history(np.array([t]))[0] * run.radius
                                / (4 * run.e_star)))
            ax.plot(a_h * np.cos(th) * 1e3, a_h * np.sin(th) * 1e3, "w-", lw=1)
        if a > 0:
            ax.plot(a * np.cos(th) * 1e3, a * np.sin(th) * 1e3, "r--", lw=0.8)
        ax.set_xlim(-win * 1e3, win * 1e3)
        ax.set_ylim(-win * 1e3, win * 1e3)
        ax.set_aspect("equal")
        ax.set_title(f"{t * US:.2f} us ({label})\nF = {force / 1e3:.3g} kN", fontsize=9)
        ax.set_xlabel("x (mm)")
    axes[0].set_ylabel("y (mm)")
    if m is not None:
        fig.colorbar(m, ax=list(axes[:-1]), label="contact pressure F_i / w_i (GPa)", shrink=0.85)
    ax = axes[-1]
    r = np.hypot(patch["x"], patch["y"])
    p0 = float(hertz_p0(f_peak, a_peak))
    rr = np.linspace(0.0, a_peak, 200)
    ax.plot(r * 1e3, p_peak / 1e9, "o", ms=3, label="nodes F_i / w_i")
    ax.plot(rr * 1e3, p0 * np.sqrt(1 - rr**2 / a_peak**2) / 1e9, "k--",
            label=f"Hertz, p0 = 3F/(2 pi a^2) = {p0 / 1e9:.3g} GPa")
    hz = run.summary.get("hertz") or {}
    if hz.get("max_pressure"):
        ax.axhline(hz["max_pressure"] / 1e9, color="0.5", lw=0.8, ls=":",
                   label=f"Hertz impact p0 = {hz['max_pressure'] / 1e9:.3g} GPa")
    ax.set_xlim(0, win * 1e3)
    ax.set_xlabel("r (mm)")
    ax.set_ylabel("contact pressure (GPa)")
    ax.set_title(f"at the peak force {f_peak / 1e3:.3g} kN, a = {a_peak * 1e3:.3g} mm", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    fig.suptitle(f"Contact pressure on the floor plane ({patch['symmetry']} model mirrored); white: Hertz a(t), "
                 "red dashed: the loaded area's radius", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------------------- the 3D stress
def xdmf_frames(xdmf: Path, name: str = "displacement") -> tuple[str, str, list[tuple[float, str]]]:
    """(geometry dataset, topology dataset, [(time s, dataset of the field `name`)]) of a DOLFINx fields.xdmf
    (paths inside the .h5 beside it); no frames for a field other than the displacement that it does not hold."""
    root = ET.parse(xdmf).getroot()

    def dataset(item) -> str:
        return item.text.strip().split(":", 1)[1]

    mesh = next(g for g in root.iter("Grid") if g.find("Geometry") is not None)
    geometry = dataset(mesh.find("Geometry").find("DataItem"))
    topology = dataset(mesh.find("Topology").find("DataItem"))
    frames = []
    for coll in root.iter("Grid"):
        if coll.get("GridType") != "Collection" or coll.get("Name") != name:
            continue
        for g in coll.findall("Grid"):
            frames.append((float(g.find("Time").get("Value")), dataset(g.find("Attribute").find("DataItem"))))
    if not frames and name == "displacement":
        raise ReportError(f"{xdmf} holds no displacement frames")
    return geometry, topology, frames


def read_frame(folder: Path, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(points (n, 3) m, tetrahedra (c, 4), displacement (n, 3) m, frame time s, the von Mises cell field (c,) Pa
    of a j2 ball or None) of the fields.xdmf frame nearest `t`."""
    import h5py

    xdmf = Path(folder) / "fields.xdmf"
    if not xdmf.exists():
        raise ReportError("no fields.xdmf (output.xdmf = false)")
    geometry, topology, frames = xdmf_frames(xdmf)
    tf, name = min(frames, key=lambda f: abs(f[0] - t))
    vm_name = dict(xdmf_frames(xdmf, "von_mises")[2]).get(tf)  # the j2 ball's own von Mises stress, if written
    with h5py.File(xdmf.with_suffix(".h5"), "r") as h5:
        pts, cells, u = h5[geometry][...], h5[topology][...], h5[name][...]
        vm = h5[vm_name][...].reshape(-1) if vm_name is not None else None
    if cells.shape[1] != 4 or pts.shape[1] != 3:
        raise ReportError(f"fields.xdmf is not a P1 tetrahedral mesh (cells of {cells.shape[1]} nodes)")
    if vm is not None and vm.size != cells.shape[0]:
        raise ReportError(f"fields.xdmf: {vm.size} von Mises values for {cells.shape[0]} cells")
    return pts, cells.astype(np.int64), u[:, :3], tf, vm


def tet_von_mises(pts: np.ndarray, cells: np.ndarray, u: np.ndarray, lame_lambda: float,
                  lame_mu: float) -> np.ndarray:
    """The von Mises stress (Pa) of each P1 tetrahedron: its constant gradient G from u(X_k) - u(X_0) =
    G (X_k - X_0), eps = (G + G^T)/2, sigma = lambda tr(eps) I + 2 mu eps, sigma_vM = (3/2 s:s)^(1/2)."""
    X, U = pts[cells], u[cells]
    D, dU = X[:, 1:] - X[:, :1], U[:, 1:] - U[:, :1]  # rows: edges from vertex 0
    G = np.linalg.solve(D, dU).transpose(0, 2, 1)  # dU = D G^T
    eps = 0.5 * (G + G.transpose(0, 2, 1))
    tr = np.trace(eps, axis1=1, axis2=2)
    sigma = lame_lambda * tr[:, None, None] * np.eye(3) + 2.0 * lame_mu * eps
    s = sigma - np.trace(sigma, axis1=1, axis2=2)[:, None, None] / 3.0 * np.eye(3)
    return np.sqrt(1.5 * np.einsum("cij,cij->c", s, s))


def stress_3d_view(run: RunData) -> dict:
    """The data of the 3D view: the frame nearest the peak force, mirrored to the whole ball, its cells near
    the south pole (within WINDOW_RADII contact radii of the pole, in the half y <= 0: the cut face y = 0 shows
    the inside) with their von Mises stress (a j2 ball's from its return map, written in fields.xdmf; an elastic
    ball's from Hooke's law on the displacement), the points displaced by WARP x u."""
    t_peak = float(run.summary.get("max_contact_force_time") or 0.0)
    pts, cells, u, tf, vm = read_frame(run.folder, t_peak)
    if vm is None:  # an elastic ball: Hooke's stress of the displacement (a j2 ball's is its return map's)
        lam, mu = lame_from_young(run.youngs, run.nu)
        vm = tet_von_mises(pts, cells, u, lam, mu)
    images = mirror_images(run.summary.get("symmetry"))
    n = len(pts)
    all_pts = np.vstack([pts @ R.T for R in images])
    all_u = np.vstack([u @ R.T for R in images])
    all_cells = np.vstack([cells + k * n for k in range(len(images))])
    all_vm = np.tile(vm, len(images))
    a = float(run.summary.get("max_contact_radius") or run.radius / 10)
    L = WINDOW_RADII * a
    c = all_pts[all_cells].mean(axis=1)
    keep = (np.abs(c[:, 0]) < L) & (c[:, 1] <= 0.0) & (c[:, 1] > -L) & (c[:, 2] < -run.radius + L)
    used, inverse = np.unique(all_cells[keep], return_inverse=True)
    return {"points": all_pts[used] + WARP * all_u[used], "cells": inverse.reshape(-1, 4),
            "von_mises": all_vm[keep], "time": np.array(tf), "window": np.array(L),
            "radius": np.array(run.radius), "max_von_mises": np.array(float(vm.max()))}


def render_stress_3d_pyvista(npz_path: str, png_path: str) -> None:
    """Draw the 3D view with pyvista off screen; the subprocess's entry."""
    import pyvista as pv

    pv.OFF_SCREEN = True
    d = np.load(npz_path)
    cells = d["cells"]
    grid = pv.UnstructuredGrid(np.column_stack([np.full(len(cells), 4), cells]).ravel(),
                               np.full(len(cells), pv.CellType.TETRA, dtype=np.uint8), d["points"] * 1e3)
    grid.cell_data["von Mises (GPa)"] = d["von_mises"] / 1e9
    pl = pv.Plotter(off_screen=True, window_size=(1000, 760))
    pl.add_mesh(grid, scalars="von Mises (GPa)", cmap="viridis", show_edges=True, edge_color="gray",
                line_width=0.2, scalar_bar_args={"title": "von Mises (GPa)"})
    pl.add_text(f"t = {float(d['time']) * US:.2f} us (peak force), displacement x {WARP:g}; "
                f"max {float(d['max_von_mises']) / 1e9:.3g} GPa", font_size=10, position="upper_edge")
    pl.view_vector((0.45, 1.0, 0.3), viewup=(0.0, 0.0, 1.0))
    pl.camera.zoom(1.2)
    pl.add_axes()
    pl.screenshot(png_path)
    pl.close()


def _stress_3d_matplotlib(view: dict, path: Path) -> None:
    """The fallback: the cells at the cut face y = 0 (centroid within one cell of it) in the x-z plane."""
    plt = _plt()
    pts, cells, vm = view["points"], view["cells"], view["von_mises"]
    c = pts[cells].mean(axis=1)
    h = np.cbrt(np.abs(np.linalg.det(pts[cells][:, 1:] - pts[cells][:, :1])).mean())
    near = c[:, 1] > -h
    fig, ax = plt.subplots(figsize=(7, 5))
    m = ax.scatter(c[near, 0] * 1e3, c[near, 2] * 1e3, c=vm[near] / 1e9, s=12, cmap="viridis")
    fig.colorbar(m, ax=ax, label="von Mises (GPa)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_title(f"von Mises at t = {float(view['time']) * US:.2f} us, cells at y = 0 (displacement x {WARP:g})")
    _save(plt, fig, path)


def fig_stress_3d(run: RunData, path: Path) -> str:
    """The 3D stress view with pyvista in a subprocess (under xvfb-run when there is no display), else
    matplotlib. Returns the tool used."""
    from .wave_view import _non_blank

    view = stress_3d_view(run)
    tmp = path.with_name(".stress_3d.npz")
    np.savez(tmp, **view)
    reason = None
    try:
        cmd = [sys.executable, "-c", "from impact_fenicsx.analysis.report.view3d import render_stress_3d_pyvista; "
               f"render_stress_3d_pyvista({str(tmp)!r}, {str(path)!r})"]
        xvfb = shutil.which("xvfb-run")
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
    log.warning("report: pyvista failed (%s); the 3D stress is drawn with matplotlib", reason)
    _stress_3d_matplotlib(view, path)
    return f"matplotlib (pyvista failed: {reason})"
