"""The stress monitor in a run (run/monitors.py): its summary checked against what it wrote, closed forms and
the simulation's own numbers; 1 and 2 ranks."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from conftest import REPO, run_python

from impact_fenicsx.analysis import stress_measures
from impact_fenicsx.physics import recovery
from impact_fenicsx.run import monitors


def _run(folder, *overrides, scene="coarse.toml"):
    from impact_fenicsx.config.scene import load_scene
    from impact_fenicsx.run.runner import run_scene

    sc = load_scene(REPO / "scenes" / scene, ["stress.enabled=true", *overrides])
    return run_scene(sc, folder, force=True, quiet=True)


def _tresca_by_eigenvalues(sigma: np.ndarray) -> np.ndarray:
    """Half the spread of the principal stresses of (rr, zz, tt, rz) rows, by numpy's eigvalsh."""
    t = np.zeros((len(sigma), 3, 3))
    t[:, 0, 0], t[:, 1, 1], t[:, 2, 2] = sigma[:, 0], sigma[:, 1], sigma[:, 2]
    t[:, 0, 1] = t[:, 1, 0] = sigma[:, 3]
    e = np.linalg.eigvalsh(t)
    return 0.5 * (e[:, 2] - e[:, 0])


def _huber_max_shear_ratio(nu: float) -> float:
    """max over depth of the shear on the axis under a Hertz pressure, / p0 (Huber 1904, Johnson eq. 3.45):
    sigma_z / p0 = -1 / (1 + x^2), sigma_r / p0 = -(1 + nu)(1 - x arctan(1 / x)) + 1 / (2 (1 + x^2)), x = z / a.
    On a grid of 1e-5 a the flat (quadratic) maximum is found to 1e-9 relative."""
    x = np.linspace(1e-6, 3.0, 300_001)
    s_z = -1.0 / (1.0 + x**2)
    s_r = -(1.0 + nu) * (1.0 - x * np.arctan(1.0 / x)) + 0.5 / (1.0 + x**2)
    return float(np.max(0.5 * np.abs(s_r - s_z)))


@pytest.mark.parallel
@pytest.mark.parametrize("method", recovery.RECOVERY_METHODS)
def test_monitor_on_the_coarse_drop(shared_tmp_path, method):
    out = shared_tmp_path
    s = _run(out, f"stress.recovery={method}", 'output.fields=["stress","max_shear","von_mises","contact_pressure"]')
    assert s["stress_recovery"] == method
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["max_shear_stress"] == s["max_shear_stress"]
    snaps = np.load(out / "stress_snapshots.npz")
    # the maximum shear is that of the field kept at its peak, recomputed here from the principal stresses
    # (numpy's eigenvalues, not the closed form of stress_measures): rounding of 1e9 Pa values, 1e-12
    assert _tresca_by_eigenvalues(snaps["peak_sigma"]).max() == pytest.approx(s["max_shear_stress"], rel=1e-12)
    assert float(snaps["peak_time"]) == s["max_shear_stress_time"]
    # quasi-static: the stress peaks with the force (the simulation's own peak time), within one sampling
    # interval of the monitor (stress.every steps)
    every = s["scene"]["stress"]["every"]
    assert abs(s["max_shear_stress_time"] - s["max_contact_force_time"]) <= every * s["dt"]
    # sqrt(3) tau <= von Mises <= 2 tau at every point; 2 tau on the axis, where sigma_rr = sigma_tt, and
    # the maxima sit at its nearest sample points, half a cell (80 um, a fifth of the depth) off it, where
    # sigma_rr and sigma_tt differ by a few per cent of tau (measured 0.985 of 2 tau): 0.95
    # (measured on 160 um: 0.9966 nodal_average, 0.9970 l2_projection, 0.9846 quadrature; 0.9886 and 0.9994
    # for quadrature on 80 and 40 um): 1 - 0.025, 1.6 times the largest deficit; <= 1 is the inequality itself
    ratio = s["max_von_mises_stress"] / (2 * s["max_shear_stress"])
    assert 1.0 - 0.025 <= ratio <= 1.0, ratio
    # 2 m/s steel: Hertz gives 0.31 p0 = 2.5 GPa and von Mises 5 GPa, well above 2 GPa
    assert s["first_yield_time"] is not None and 0 < s["first_yield_time"] < 10e-6
    assert s["yield_volume_max"] > 0
    r, z = s["max_shear_stress_position"]
    assert 0 <= r < 1e-3 and -0.01 <= z < -0.01 + 1e-3  # under the contact
    with open(out / "stress_history.csv") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == monitors.HISTORY_COLUMNS
    history = np.array(rows[1:], dtype=float)
    assert len(history) == s["stress_samples"]
    col = {name: history[:, i] for i, name in enumerate(rows[0])}
    # Perzyna's integral (eq. 4.8) from the written history, by numpy's trapezoid (summation order only)
    integral = np.trapezoid(col["perzyna_rate_times_mu"], col["time"])
    assert s["plastic_energy_rate_integral"] == pytest.approx(integral, rel=1e-12)
    assert integral < 0  # the projection onto the yield surface lowers the stress power
    # the thesis's range of mu, 1e5 to 1e6 Pa s (sec. 4.3), and the fraction of the kinetic energy of the
    # sphere 1/2 (4/3 pi R^3 rho) v^2: the inscribed mesh polygon misses size_far^2 / (4 R^2) = 0.25 % of it
    assert s["plastic_energy_range"] == pytest.approx([integral / 1e5, integral / 1e6], rel=1e-12)
    ball = s["scene"]["ball"]
    e0 = 0.5 * 4 / 3 * math.pi * ball["radius"] ** 3 * ball["density"] * ball["speed"] ** 2
    assert s["plastic_energy_fraction_of_initial"] == pytest.approx([integral / 1e5 / e0, integral / 1e6 / e0],
                                                                    rel=3e-3)
    assert col["max_shear"].max() == s["max_shear_stress"]
    assert snaps["pressure"].shape == (s["stress_samples"], s["ncandidates"])
    # the wave and contour times, and Hertz's maximum compression (t_c / 2) for the recovery comparison
    targets = set(snaps["snapshot_targets"].tolist())
    half = round(s["hertz"]["contact_time"] / 2, 9)
    assert targets == set(stress_measures.WAVE_TIMES) | set(stress_measures.CONTOUR_TIMES) | {half}
    with open(out / "stress_recovery_comparison.csv") as fh:
        methods = {row[1] for row in list(csv.reader(fh))[1:]}
    assert methods == set(recovery.RECOVERY_METHODS)
    assert (out / "stress.xdmf").exists() and (out / "stress.h5").exists()


@pytest.mark.parallel
def test_no_stress_files_when_disabled(shared_tmp_path):
    from impact_fenicsx.config.scene import load_scene
    from impact_fenicsx.run.runner import run_scene

    s = run_scene(load_scene(REPO / "scenes" / "coarse.toml"), shared_tmp_path, force=True, quiet=True)
    assert "max_shear_stress" not in s
    assert not (shared_tmp_path / "stress_history.csv").exists()


def test_peak_max_shear_matches_hertz_on_a_fine_drop(tmp_path):
    # 60 um at the contact (about 9 contact nodes at the peak; 1400 nodes), redistributed scheme at its
    # default dt = 8 h/c_L (590 steps), stresses every step: about 4 s. Hertz: max shear 0.31 p0 at the
    # simulated peak force and contact radius, p0 = 3F/(2 pi a^2). The contact radius of a discrete contact is
    # known to half a node spacing (+-30 um of 570 um: +-10 % in p0).
    s = _run(tmp_path, "mesh.size_contact=60e-6", "stress.every=1")
    f, a = s["max_contact_force"], s["max_contact_radius"]
    p0 = 3 * f / (2 * math.pi * a**2)
    ball = s["scene"]["ball"]
    nu = ball["lame_lambda"] / (2 * (ball["lame_lambda"] + ball["lame_mu"]))
    # the monitor's Hertz value against Huber's on-axis closed form evaluated here (1e-9 grid error, and
    # the monitor's own 1e-4 a grid: 1e-6)
    assert s["hertz_max_shear_stress_at_peak"] == pytest.approx(_huber_max_shear_ratio(nu) * p0, rel=1e-5)
    # Against Hertz's p0 of the simulated peak force, p0 = (6 F E*^2 / (pi^3 R^2))^(1/3) (Johnson eq. 4.24,
    # no discrete contact radius in it): measured 0.9855 of Huber's 0.3101 p0, the quadrature points of 60 um
    # cells sampling the smooth maximum at 0.48 a = 0.27 mm deep from below (against the p0 of the discrete
    # radius, half a node spacing wide, it is +0.3 %: the two offsets cancel); 3 %, twice the deficit
    from impact_fenicsx.analysis.hertz import effective_modulus
    from impact_fenicsx.elastic_constants import young_from_lame

    e_star = effective_modulus(*young_from_lame(ball["lame_lambda"], ball["lame_mu"]))
    p0_force = (6.0 * f * e_star**2 / (math.pi**3 * ball["radius"] ** 2)) ** (1.0 / 3.0)
    assert s["max_shear_stress"] == pytest.approx(_huber_max_shear_ratio(nu) * p0_force, rel=0.03)


def test_huber_closed_form_gives_johnsons_number():
    """The closed form above is Johnson's 0.31 p0 at nu = 0.3 (fig. 3.9, two digits)."""
    assert _huber_max_shear_ratio(0.3) == pytest.approx(0.31, abs=5e-3)


@pytest.mark.mpi
@pytest.mark.subprocess
def test_two_ranks_give_the_serial_stresses(tmp_path):
    # the same mesh and scheme on 2 ranks: CG to rtol 1e-10 per step, so the stresses agree to ~1e-8;
    # 1e-6 leaves room for the different summation order of the partitions
    args = ["run.py", "scenes/coarse.toml", "--set", "stress.enabled=true", "--force", "-q", "--out"]
    for ranks in (1, 2):
        proc = run_python([*args, str(tmp_path / f"n{ranks}")], ranks=ranks, timeout=300)
        assert proc.returncode == 0, proc.stderr
    s1, s2 = (json.loads((tmp_path / f"n{n}" / "summary.json").read_text()) for n in (1, 2))
    assert s2["ranks"] == 2
    for key in ("max_shear_stress", "max_von_mises_stress", "yield_volume_max",
                "plastic_energy_rate_integral"):
        assert s2[key] == pytest.approx(s1[key], rel=1e-6), key
    assert s2["max_shear_stress_position"] == pytest.approx(s1["max_shear_stress_position"], rel=1e-9)


@pytest.mark.parallel
def test_state_is_a_getter_alike_on_every_rank(shared_tmp_path):
    """StressMonitor.state() mid-run changes nothing (stress.xdmf stays open; a second call gives the same
    data) and gives every rank the same dict, the peak field's parts and rank 0's snapshots and pressures
    included (compared as run/checkpoint.py writes them: JSON text and arrays, bit for bit); close_files()
    is what closes stress.xdmf before a checkpoint."""
    import hashlib

    from mpi4py import MPI

    from impact_fenicsx.config.scene import load_scene
    from impact_fenicsx.run.checkpoint import encode
    from impact_fenicsx.run.simulation import ImpactSimulation

    comm = MPI.COMM_WORLD
    scene = load_scene(REPO / "scenes" / "coarse.toml",
                       ["stress.enabled=true", 'output.fields=["von_mises"]', "output.every=10"])
    sim = ImpactSimulation(scene, comm)
    monitor = monitors.StressMonitor(sim, shared_tmp_path)

    def written(state) -> str:
        arrays = {}
        text = json.dumps(encode(state, arrays))
        digest = hashlib.sha256(text.encode())
        for name in sorted(arrays):
            digest.update(name.encode() + np.ascontiguousarray(arrays[name]).tobytes())
        return digest.hexdigest()

    try:
        for rep in sim.steps():
            monitor.observe(rep)
            if rep.step == 120:  # 26 us into the contact: nine snapshot times and 12 frames behind
                break
        assert monitor.writer.file is not None
        first, second = monitor.state(), monitor.state()
        assert monitor.writer.file is not None  # still open: state() closed nothing
        assert written(first) == written(second)
        assert len(first["snapshots"]) == 9 and len(first["pressure"]) == len(first["rows"]) == 20
        assert all(s["sigma"] is not None for s in first["snapshots"].values())  # rank 0's, on every rank
        assert len(first["peak_sigma"]) == comm.size
        assert len(set(comm.allgather(written(first)))) == 1
        monitor.close_files()
        assert monitor.writer.file is None and monitor.writer.opened  # the next frame appends
    finally:
        monitor.destroy()
        sim.destroy()
