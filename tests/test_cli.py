"""run.py as a user runs it: output folders, bad scenes, interruption and resume (issue: long runs)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import REPO, clean_env, run_python, summary_differences, xdmf_off

COARSE = str(REPO / "scenes" / "coarse.toml")
# the thesis scheme at a small step: about 17 000 steps, several seconds, so that a signal lands mid-run
LONG = ["--set", "contact.scheme=thesis", "--set", "time.cfl=0.1", "--set", "output.xdmf=true",
        "--set", "output.every=500", "--set", "output.checkpoint_every=1000"]
IGNORED = {"wall_time", "lcp_wall_time", "phase_wall_times", "mesh_generated", "resumed", "peak_memory_mb"}


def _numbers_equal(a: dict, b: dict, rel: float = 1e-12) -> list[str]:
    return summary_differences(a, b, rel, IGNORED)


def _start(args: list[str], ranks: int) -> subprocess.Popen:
    cmd = [sys.executable, *xdmf_off(["run.py", *args])]  # as run_python runs them
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), *cmd]
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=clean_env())


def _kill_mid_run(proc: subprocess.Popen, folder, delay: float = 0.0) -> tuple[str, str]:
    """SIGTERM the run once its first periodic checkpoint exists (so it is mid-run whatever the machine's
    speed), after `delay` more seconds."""
    deadline = time.time() + 600
    meta = folder / "checkpoint" / "meta.json"
    while not meta.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(delay)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=300)
    return out, err


@pytest.mark.subprocess
@pytest.mark.parametrize("ranks", [1, pytest.param(2, marks=pytest.mark.mpi)])
def test_sigterm_then_resume_gives_the_uninterrupted_summary(tmp_path, ranks):
    import h5py

    full, killed = tmp_path / "full", tmp_path / "killed"
    proc = run_python(["run.py", COARSE, "--out", str(full), "--quiet", *LONG], ranks=ranks)
    assert proc.returncode == 0, proc.stderr
    proc = _start([COARSE, "--out", str(killed), *LONG], ranks)
    _, err = _kill_mid_run(proc, killed, delay=0.3)
    assert proc.returncode != 0
    note = (killed / "interrupted.txt").read_text()  # mpirun may drop the ranks' last console lines
    assert "--resume" in note and "checkpoint written" in note
    if ranks == 1:
        assert "--resume" in err
    assert not (killed / "summary.json").exists()  # an interrupted run writes no summary that looks valid
    # the partial XDMF/HDF5 of the killed run is complete and readable
    with h5py.File(killed / "fields.h5", "r") as f:
        frames = list(f["Function/displacement"].keys())
        assert len(frames) >= 2
        assert f[f"Function/displacement/{frames[-1]}"].shape[0] > 0
    proc = run_python(["run.py", "--resume", str(killed), "--quiet"], ranks=ranks)
    assert proc.returncode == 0, proc.stderr
    a = json.loads((full / "summary.json").read_text())
    b = json.loads((killed / "summary.json").read_text())
    assert b["resumed"] is True
    assert not (killed / "interrupted.txt").exists()
    assert _numbers_equal(a, b) == []


@pytest.mark.subprocess
def test_resume_refuses_another_scene_or_rank_count(tmp_path):
    killed = tmp_path / "killed"
    proc = _start([COARSE, "--out", str(killed), *LONG], 1)
    _kill_mid_run(proc, killed)
    other = tmp_path / "other.toml"
    other.write_text((REPO / "scenes" / "coarse.toml").read_text().replace("speed = 2.0", "speed = 3.0"))
    proc = run_python(["run.py", str(other), "--resume", str(killed)])
    assert proc.returncode == 2 and "is not the scene of the run" in proc.stderr
    proc = run_python(["run.py", "--resume", str(killed), "--set", "ball.speed=3.0"])
    assert proc.returncode == 3 and "the scene differs" in proc.stderr


@pytest.mark.subprocess
def test_existing_run_folder_is_not_overwritten(tmp_path):
    out = tmp_path / "run"
    args = ["run.py", COARSE, "--out", str(out), "--quiet", "--set", "time.end=2e-6"]
    assert run_python(args).returncode == 0
    before = (out / "summary.json").read_text()
    proc = run_python(args)
    assert proc.returncode == 3 and "--force" in proc.stderr and str(out) in proc.stderr
    assert (out / "summary.json").read_text() == before
    (out / "error.txt").write_text("an earlier failure\n")  # as a failed run leaves it
    (out / "my-notes.txt").write_text("keep me\n")  # not ours: --force must not remove it
    assert run_python([*args, "--force"]).returncode == 0
    assert not (out / "error.txt").exists() and (out / "my-notes.txt").exists()
    assert not [p for p in os.listdir(out) if p.startswith(".")]  # no temporary files left behind


@pytest.mark.subprocess
def test_bad_scene_lists_every_error_before_any_work(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[ball]\nradius = -1.0\nradus = 2\n[mesh]\ndegree = 3\n[contact]\nsolver = 'lemke'\n")
    proc = run_python(["run.py", str(bad), "--out", str(tmp_path / "never")])
    assert proc.returncode == 2
    for fragment in ("ball.radius", "-1.0", "did you mean 'ball.radius'", "mesh.degree", "contact.solver"):
        assert fragment in proc.stderr
    assert not (tmp_path / "never").exists()


@pytest.mark.subprocess
def test_unwritable_output_folder_is_named(tmp_path):
    """A folder that cannot be made (here under a regular file, which fails even for root) is an error naming
    the path, before any work."""
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    target = blocker / "run"
    proc = run_python(["run.py", COARSE, "--out", str(target), "--set", "time.end=1e-6"])
    assert proc.returncode == 3 and str(target) in proc.stderr


# the stress monitor on a long coarse drop: a sample every 200 steps (about 60, and the snapshot times) and a
# von Mises frame in stress.xdmf every 2000 steps; about 11 700 steps, 10 s
STRESS = ["--set", "contact.scheme=thesis", "--set", "time.cfl=0.15", "--set", "stress.enabled=true",
          "--set", "stress.every=200", "--set", 'output.fields=["von_mises"]', "--set", "output.every=2000",
          "--set", "output.checkpoint_every=2500"]


@pytest.mark.subprocess
def test_sigterm_then_resume_with_stresses_gives_the_uninterrupted_results(tmp_path):
    import h5py
    import numpy as np

    full, killed = tmp_path / "full", tmp_path / "killed"
    proc = run_python(["run.py", COARSE, "--out", str(full), "--quiet", *STRESS])
    assert proc.returncode == 0, proc.stderr
    proc = _start([COARSE, "--out", str(killed), *STRESS], 1)
    # SIGTERM once the first periodic checkpoint (step 2500) exists: well into the run, past several stress
    # samples and XDMF frames, whatever the machine's speed
    _kill_mid_run(proc, killed, delay=0.3)
    assert proc.returncode != 0
    step = int((killed / "interrupted.txt").read_text().split(" at step ")[1].split()[0])
    nsteps = json.loads((full / "summary.json").read_text())["nsteps"]
    assert 2000 < step < nsteps, (step, nsteps)
    assert not (killed / "summary.json").exists()
    with h5py.File(killed / "stress.h5", "r") as f:  # complete up to the checkpoint
        assert len(f["Function/von_mises"]) == step // 2000
    proc = run_python(["run.py", "--resume", str(killed), "--quiet"])
    assert proc.returncode == 0, proc.stderr
    a = json.loads((full / "summary.json").read_text())
    b = json.loads((killed / "summary.json").read_text())
    assert b["resumed"] is True and b["stress_samples"] == a["stress_samples"]
    # the same steps from the same state: the same numbers (1e-12 leaves room for nothing but rounding)
    assert _numbers_equal({k: v for k, v in a.items() if k != "stress_wall_time"}, b) == []
    for name in ("stress_history.csv", "stress_recovery_comparison.csv"):
        assert (killed / name).read_text() == (full / name).read_text(), name
    with np.load(full / "stress_snapshots.npz") as fa, np.load(killed / "stress_snapshots.npz") as fb:
        assert sorted(fa.files) == sorted(fb.files)
        for key in fa.files:
            np.testing.assert_array_equal(fa[key], fb[key], err_msg=key)  # NaN equals NaN here
    # stress.xdmf: appended to on resume, so every frame of the uninterrupted run, once
    with h5py.File(full / "stress.h5", "r") as fa, h5py.File(killed / "stress.h5", "r") as fb:
        frames = sorted(fa["Function/von_mises"])
        assert sorted(fb["Function/von_mises"]) == frames and len(frames) == nsteps // 2000
        for fr in frames:
            assert np.array_equal(fa[f"Function/von_mises/{fr}"][()], fb[f"Function/von_mises/{fr}"][()])
    assert (killed / "stress.xdmf").read_text().count("<Time ") == (full / "stress.xdmf").read_text().count(
        "<Time ")


@pytest.mark.subprocess
def test_petsc_options_on_the_command_line(tmp_path):
    """-step_* and -contact_* options reach the step KSP and the contact TAO; a stray word is an error."""
    out = tmp_path / "run"
    proc = run_python(["run.py", COARSE, "--out", str(out), "--quiet", "-step_ksp_type", "cg",
                       "-step_pc_type", "gamg", "-step_ksp_rtol", "1e-11", "-contact_tao_type", "bnls"])
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["ksp"] == "cg/gamg" and s["contact_solver"] == "tao/bnls"
    assert s["ksp_iterations"] > s["nsteps"]  # iterative, not a direct solve
    proc = run_python(["run.py", COARSE, "--out", str(tmp_path / "x"), "stray"])
    assert proc.returncode == 2 and "unrecognized argument 'stray'" in proc.stderr


@pytest.mark.subprocess
def test_p2_run_writes_its_fields_to_xdmf(tmp_path):
    """XDMF holds fields at the P1 mesh nodes: a P2 run (thesis scheme) interpolates them for output."""
    import h5py

    out = tmp_path / "p2"
    proc = run_python(["run.py", COARSE, "--out", str(out), "--quiet", "--set", "mesh.degree=2",
                       "--set", "contact.scheme=thesis", "--set", "time.cfl=4", "--set", "output.xdmf=true",
                       "--set", "output.every=100"])
    assert proc.returncode == 0, proc.stderr
    with h5py.File(out / "fields.h5", "r") as f:
        frames = list(f["Function/displacement"])
        assert len(frames) >= 3
        # each frame against the run's history: the ball's pole (r = 0, z = R) moves with its centre of mass,
        # whose displacement is the integral of history.csv's mean vertical velocity (trapezoid over every
        # step's row). Measured: 0.67 um apart at 21 us (the peak force shortens the ball between its centre
        # and pole), 0.28 um at the last frame, of 31 um and 4.5 um; 1 um
        top = int(np.argmax(f["Mesh/mesh/geometry"][()][:, 1]))
        hist = np.genfromtxt(out / "history.csv", delimiter=",", names=True)
        for name in frames:
            t = float(name.replace("_", "."))
            upto = hist["time"] <= t + 1e-12
            z_com = np.trapezoid(hist["mean_vertical_velocity"][upto], hist["time"][upto])
            u = f[f"Function/displacement/{name}"][()]
            assert np.isfinite(u).all()
            assert u[top, 1] == pytest.approx(z_com, rel=0, abs=1e-6), t
