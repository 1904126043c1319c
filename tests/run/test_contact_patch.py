"""The contact patch of a 3D run (run/monitors.py's ContactPatchMonitor, contact_patch.npz): its forces against
history.csv, its pressure at the peak against Hertz, and a resumed run that writes the same file."""

from __future__ import annotations

import csv
import json
import math
import shutil

import numpy as np
import pytest
from conftest import REPO

THREE_D = ['geometry.kinematics="3d"']


def _run(folder, *overrides, resume=False):
    from impact_fenicsx.config.scene import load_scene
    from impact_fenicsx.run.runner import run_scene

    if resume:
        return run_scene(load_scene(folder / "scene.toml"), folder, quiet=True, resume=True)
    scene = load_scene(REPO / "scenes" / "coarse.toml", [*THREE_D, *overrides])
    return run_scene(scene, folder, force=True, quiet=True)


@pytest.fixture(scope="module")
def patch_run(tmp_path_factory):
    """The coarse drop (160 um) on the quarter 3D model, about 4 s, with a checkpoint every 100 steps (the last
    one, at step 200, stays in the folder)."""
    out = tmp_path_factory.mktemp("patch") / "c3d"
    summary = _run(out, "output.checkpoint_every=100")
    return out, summary


def _history(path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}


def test_patch_forces_are_the_history_forces(patch_run):
    out, summary = patch_run
    d = np.load(out / "contact_patch.npz")
    h = _history(out / "history.csv")
    copies = int(d["copies"])
    assert copies == 4 and str(d["symmetry"]) == "quarter"
    n = d["x"].size
    assert d["forces"].shape == (d["times"].size, n) == (d["steps"].size, n)
    assert 20 <= d["times"].size <= 40  # over the contact, at the cadence of about 30 per Hertz contact time
    for t, forces, total in zip(d["times"], d["forces"], d["contact_force"], strict=True):
        row = np.flatnonzero(h["time"] == t)  # every record is a history row (the same t = k dt, 17 digits)
        assert row.size == 1, t
        # the whole ball's force is the modelled quarter's times 4 (summation order: 1e-12)
        assert copies * forces.sum() == pytest.approx(h["contact_force"][row[0]], rel=1e-12)
        assert total == pytest.approx(h["contact_force"][row[0]], rel=1e-12)
        assert h["contact_force"][row[0]] > 0
    # the peak record is the simulation's own peak
    assert copies * d["peak_forces"].sum() == pytest.approx(summary["max_contact_force"], rel=1e-12)
    assert float(d["peak_time"]) == summary["max_contact_force_time"]
    # the loaded area's radius of the peak is the summary's contact radius (the same sum of lumped areas)
    w = d["weights"]
    a = math.sqrt(copies * w[d["peak_forces"] > 0].sum() / math.pi)
    assert a == pytest.approx(summary["max_contact_radius"], rel=1e-12)
    assert np.all(w > 0) and np.all(np.hypot(d["x"], d["y"]) <= summary["candidate_radius"] * (1 + 1e-9))


def test_pressure_at_the_peak_against_hertz(patch_run):
    """p_i = F_i / w_i at the peak force against Hertz p0 (1 - r^2/a^2)^(1/2), p0 = 3F/(2 pi a^2) with the
    run's F and a (Johnson sec. 3.4). Measured on this run (160 um, a = 3.5 elements): the largest nodal
    pressure +3.6 % of p0, the nodes inside the contact scatter about Hertz's profile by 6.4 % of p0 rms (the
    lumped areas w_i of the unstructured surface differ node to node by more than the pressure does over an
    element), and p0 itself +0.58 % of the Hertz impact's (F +2.8 %, a +1.1 %: they cancel in F/a^2). The
    bounds leave half as much again; a pressure map off by a factor (w_i of a wrong body, a missing mirror
    copy) fails all three."""
    out, summary = patch_run
    d = np.load(out / "contact_patch.npz")
    f, w, copies = d["peak_forces"], d["weights"], int(d["copies"])
    p = f / w
    force = copies * f.sum()
    a = math.sqrt(copies * w[f > 0].sum() / math.pi)
    p0 = 3 * force / (2 * math.pi * a * a)
    assert p.max() == pytest.approx(p0, rel=0.06)
    r = np.hypot(d["x"], d["y"])
    inside = r < a
    hertz_profile = p0 * np.sqrt(1 - r[inside] ** 2 / a**2)
    assert np.sqrt(np.mean((p[inside] - hertz_profile) ** 2)) < 0.1 * p0
    assert p0 == pytest.approx(summary["hertz"]["max_pressure"], rel=0.01)
    # outside the loaded area nothing pushes, and nothing pulls anywhere
    assert np.all(p[r > 1.05 * a] == 0.0) and np.all(p >= 0.0)


def test_resumed_run_writes_the_same_patch(patch_run, tmp_path):
    out, summary = patch_run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    meta = json.loads((copy / "checkpoint" / "meta.json").read_text())
    (copy / "contact_patch.npz").unlink()
    resumed = _run(copy, resume=True)
    assert resumed["resumed"] is True
    a, b = np.load(out / "contact_patch.npz"), np.load(copy / "contact_patch.npz")
    assert sorted(a.files) == sorted(b.files)
    k = int(meta["state"]["k"])  # the step of the last checkpoint (200)
    before = a["steps"] <= k
    assert 0 < before.sum() < before.size  # records on both sides of the checkpoint
    # the monitor's state came back through monitors.json/npz: everything recorded before the checkpoint
    # (the peak at step 107 included) is bitwise the uninterrupted run's
    for key in a.files:
        if key not in ("forces", "contact_force"):
            assert np.array_equal(a[key], b[key]), key
    assert np.array_equal(a["forces"][before], b["forces"][before])
    # after it the 3D step continues within its solver tolerance, not bitwise (measured 1.8e-11 of the peak
    # force: the CG's first guess, the extrapolated increment, starts afresh on a resume); its rtol is 1e-8
    peak = np.abs(a["forces"]).max()
    assert np.abs(a["forces"][~before] - b["forces"][~before]).max() < 1e-8 * peak
    np.testing.assert_allclose(b["contact_force"], a["contact_force"], rtol=1e-8)


def test_an_axisymmetric_run_writes_no_patch(tmp_path):
    from impact_fenicsx.config.scene import load_scene
    from impact_fenicsx.run.runner import run_scene

    run_scene(load_scene(REPO / "scenes" / "coarse.toml"), tmp_path, force=True, quiet=True)
    assert (tmp_path / "summary.json").exists() and not (tmp_path / "contact_patch.npz").exists()
