"""The sweep engine (impact_fenicsx/sweep/engine.py) as a user runs it: `run.py sweep` on 1 and 2 ranks.

Real runs of scenes/coarse.toml (about 0.2 s each, plus the start-up of the sweep). Issue 12's "done when":
a product of two keys, one failing case among good ones, rerun skips, --retry-failed, interrupt and resume,
and 1 and 2 ranks giving the same sweep.csv values.
"""

from __future__ import annotations

import csv
import json
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO, clean_env, run_python, summary_differences

from impact_fenicsx.sweep.cases import build_cases, parse_vary
from impact_fenicsx.sweep.engine import plan_actions, resume_command
from impact_fenicsx.sweep.table import VECTORS, write_case_record

COARSE = str(REPO / "scenes" / "coarse.toml")
# columns that are measurements of the machine, not results
TIMING = {"wall_time", "lcp_wall_time", "stress_wall_time", "mesh_generated"}
# the thesis scheme at a small step, a checkpoint every 500 steps: about 4500 steps, a second or two a case,
# so that a signal sent after the first checkpoint lands mid-case
LONG = ["--set", "contact.scheme=thesis", "--set", "time.cfl=0.4", "--set", "output.checkpoint_every=500"]


def _sweep(args: list[str], ranks: int = 1) -> subprocess.CompletedProcess:
    return run_python(["run.py", "sweep", COARSE, *args], ranks=ranks)


def _table(folder: Path) -> list[dict[str, str]]:
    with open(folder / "sweep.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _results(row: dict[str, str]) -> dict[str, str]:
    return {k: v for k, v in row.items() if k not in TIMING}


def _numbers_equal(a: dict, b: dict, rel: float) -> list[str]:
    return summary_differences(a, b, rel, TIMING | {"phase_wall_times", "peak_memory_mb", "resumed"})


@pytest.mark.subprocess
def test_product_of_two_keys(tmp_path):
    out = tmp_path / "sweep"
    proc = _sweep(["--vary", "ball.speed=1,2", "--vary", "ball.radius=0.005,0.01", "--out", str(out)])
    assert proc.returncode == 0, proc.stderr
    names = ["speed=1_radius=0.005", "speed=1_radius=0.01", "speed=2_radius=0.005", "speed=2_radius=0.01"]
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == names
    rows = _table(out)
    assert [r["case"] for r in rows] == names
    header = list(rows[0])
    assert header[:5] == ["ball.speed", "ball.radius", "case", "status", "wall_time"] and header[-1] == "error"
    for row in rows:
        folder = out / row["case"]
        summary = json.loads((folder / "summary.json").read_text())
        scalars = [k for k, v in summary.items() if v is None or isinstance(v, int | float | str | bool)
                   or k in VECTORS]
        assert header[5:-1] == [k for k in scalars if k != "wall_time"]  # every scalar (and VECTORS), by name
        assert row["status"] == "done" and row["error"] == ""
        assert float(row["wall_time"]) == summary["wall_time"]
        assert float(row["contact_time"]) == summary["contact_time"]
        assert float(row["restitution"]) == summary["restitution"]
        # the case is the scene with its values: an ordinary run folder
        scene = summary["scene"]
        assert scene["ball"]["speed"] == float(row["ball.speed"]) and scene["ball"]["radius"] == float(
            row["ball.radius"])
        assert scene["output"]["checkpoint_every"] == "60s"  # the sweep's default, so that a case can resume
        assert (folder / "history.csv").exists() and (folder / "scene.toml").exists()
    # Hertz at R = 5 mm against 10 mm: t_c ~ R (Johnson 11.4), a ratio of 2. Measured 2.0098 (+0.49 %): the
    # difference of the two runs' own errors against Hertz (-1.87 % at 10 mm, -2.35 % at 5 mm, where the
    # contact radius spans two 160 um elements); 1 %, twice that, and a ratio of two scenes mixed up is 1 or 4
    t = {r["case"]: float(r["contact_time"]) for r in rows}
    assert t["speed=2_radius=0.01"] / t["speed=2_radius=0.005"] == pytest.approx(2.0, rel=0.01)
    assert (out / "sweep.md").exists() and (out / "sweep.png").exists()
    assert "4/4 done" in proc.stdout


@pytest.mark.subprocess
def test_failing_case_rerun_skips_and_retry_failed(tmp_path):
    out = tmp_path / "sweep"
    # candidate_factor = 1: the contact grows past the candidate set and the run stops with ContactError
    args = ["--vary", "contact.candidate_factor=1,3", "--vary", "ball.speed=2,3", "--out", str(out), "--quiet"]
    proc = _sweep(args)
    assert proc.returncode == 1, proc.stderr  # something failed
    rows = {r["case"]: r for r in _table(out)}
    for speed in (2, 3):
        bad, good = rows[f"candidate_factor=1_speed={speed}"], rows[f"candidate_factor=3_speed={speed}"]
        assert bad["status"] == "failed" and "edge of the candidate set" in bad["error"]
        assert bad["contact_time"] == "" and float(bad["wall_time"]) > 0
        assert "edge of the candidate set" in (out / bad["case"] / "error.txt").read_text()
        assert good["status"] == "done" and good["error"] == "" and float(good["contact_time"]) > 0
    assert "--retry-failed" in proc.stdout + proc.stderr

    def stamps():
        return {p.parent.name: p.stat().st_mtime_ns for p in out.glob("*/sweep_case.json")}

    before = stamps()
    proc = _sweep(args)  # the same command again: nothing is run
    assert proc.returncode == 1, proc.stderr
    assert stamps() == before
    assert [r["status"] for r in _table(out)] == ["failed", "failed", "done", "done"]
    proc = _sweep([*args, "--retry-failed"])  # the failed ones only
    assert proc.returncode == 1, proc.stderr
    after = stamps()
    for name, stamp in after.items():
        assert (stamp != before[name]) == name.startswith("candidate_factor=1"), name
    # another scene in the folders: refused before any work, the difference named
    proc = _sweep([*args, "--set", "contact.tol=1e-9"])
    assert proc.returncode == 2 and "holds a finished run of another scene" in proc.stderr
    assert "contact.tol: 1e-09 here, 1e-10 there" in proc.stderr
    assert stamps() == after


def _start(args: list[str], ranks: int) -> subprocess.Popen:
    cmd = [sys.executable, "run.py", "sweep", COARSE, *args]
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), *cmd]
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=clean_env())


@pytest.mark.subprocess
@pytest.mark.parametrize("ranks", [1, pytest.param(2, marks=pytest.mark.mpi)])
def test_sigterm_then_the_resume_line_gives_the_uninterrupted_results(tmp_path, ranks):
    full, killed = tmp_path / "full", tmp_path / "killed"
    vary = ["--vary", "ball.speed=1.5,2,3" if ranks > 1 else "ball.speed=1.5,2"]  # one case more than groups
    proc = _sweep([*vary, *LONG, "--out", str(full), "--quiet"], ranks=ranks)
    assert proc.returncode == 0, proc.stderr
    proc = _start([*vary, *LONG, "--out", str(killed)], ranks)
    deadline = time.time() + 300
    while not list(killed.glob("*/checkpoint/meta.json")) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)  # mid-case: after a periodic checkpoint, well before the case ends
    _, err = proc.communicate(timeout=300)
    if ranks == 1:
        assert proc.returncode == 128 + signal.SIGTERM and "continue with:" in err, err
    else:
        assert proc.returncode != 0  # mpirun ends its ranks a moment after passing the signal on
    statuses = [r["status"] for r in _table(killed)]
    assert "interrupted" in statuses and "done" not in statuses, statuses
    # the resume line is on disk too (mpirun may drop the ranks' last console lines); run it
    note = (killed / "interrupted.txt").read_text()
    command = shlex.split(note.split("continue with: ", 1)[1])
    assert "--force" not in command and str(killed) in command
    command = [sys.executable if a == "python3" else a for a in command]
    proc = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600, env=clean_env())
    assert proc.returncode == 0, proc.stderr
    assert not (killed / "interrupted.txt").exists()
    resumed = 0
    for row in _table(full):
        a = json.loads((full / row["case"] / "summary.json").read_text())
        b = json.loads((killed / row["case"] / "summary.json").read_text())
        resumed += b["resumed"]
        # the same steps from the same state: the same numbers (1e-12 leaves room for nothing but rounding)
        assert _numbers_equal(a, b, 1e-12) == [], row["case"]
    assert resumed >= 1


@pytest.mark.subprocess
@pytest.mark.mpi
def test_one_and_two_ranks_give_the_same_table(tmp_path):
    vary = ["--vary", "ball.speed=0.5,2,8", "--quiet"]
    assert (proc := _sweep([*vary, "--out", str(tmp_path / "one")])).returncode == 0, proc.stderr
    assert (proc := _sweep([*vary, "--out", str(tmp_path / "two")], ranks=2)).returncode == 0, proc.stderr
    one, two = _table(tmp_path / "one"), _table(tmp_path / "two")
    # each case is a serial run on either: the same operations in the same order, bit for bit
    assert [_results(r) for r in one] == [_results(r) for r in two]
    assert list(one[0]) == list(two[0])
    # K = 2: each case on both ranks, its sums in another order: measured <= 1.1e-13 relative (220 steps);
    # 1e-11 leaves two orders of magnitude for other machines
    assert (proc := _sweep([*vary, "--out", str(tmp_path / "k2"), "--ranks-per-case", "2"], ranks=2)).returncode == 0
    for a, b in zip(one, _table(tmp_path / "k2"), strict=True):
        assert b["ranks"] == "2" and a["ranks"] == "1"
        for key in ("contact_time", "max_contact_force", "max_contact_radius", "max_indentation", "restitution"):
            assert float(b[key]) == pytest.approx(float(a[key]), rel=1e-11), (a["case"], key)
    proc = _sweep([*vary, "--out", str(tmp_path / "k3"), "--ranks-per-case", "3"], ranks=2)
    assert proc.returncode == 2 and "does not divide the 2 rank(s)" in proc.stderr


@pytest.mark.subprocess
@pytest.mark.parametrize("vary, fragments", [
    ("ball.speed=-1,2,2e4", ["ball.speed = -1.0: must be >= 0 and < 10000", "ball.speed = 20000.0"]),
    ("ball.sped=1,2", ["unknown scene key 'ball.sped'; did you mean 'ball.speed'?"]),
    ("contact.scheme=thesis,lemke", ["contact.scheme = 'lemke': must be one of 'thesis', 'redistributed'"]),
])
def test_bad_values_are_reported_before_any_work(tmp_path, vary, fragments):
    out = tmp_path / "never"
    proc = _sweep(["--vary", vary, "--vary", "ball.radius=0.01", "--out", str(out)])
    assert proc.returncode == 2
    for fragment in fragments:
        assert fragment in proc.stderr
    assert not out.exists()


@pytest.mark.parametrize("k", [0, -2])
def test_ranks_per_case_below_one_is_refused_before_any_work(tmp_path, k):
    from impact_fenicsx.sweep.cases import SweepError
    from impact_fenicsx.sweep.engine import run_sweep

    varies = [parse_vary("ball.speed=1,2")]
    cases = build_cases(REPO / "scenes" / "coarse.toml", varies)
    with pytest.raises(SweepError, match=f"--ranks-per-case {k}: must be >= 1"):
        run_sweep(cases, varies, tmp_path / "never", ranks_per_case=k)
    assert not (tmp_path / "never").exists()


@pytest.mark.subprocess
@pytest.mark.mpi
def test_board_hands_out_every_case_once_and_its_mutex_excludes(tmp_path):
    proc = run_python([str(REPO / "tests" / "sweep" / "board_driver.py"), str(tmp_path), "40", "25"], ranks=2)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "taken.json").read_text())
    taken = [p for mine in data["taken"] for p in mine]
    assert sorted(taken) == list(range(40))  # each position once, over both ranks
    assert all(mine for mine in data["taken"])  # both ranks worked (each sleeps after a take)
    assert data["statuses"] == [2] * 40
    # 2 ranks x 25 read-sleep-write increments: none lost
    assert (tmp_path / "counter.txt").read_text() == "50"


def test_plan_actions_from_the_case_folders(tmp_path):
    cases = build_cases(COARSE, [parse_vary("ball.speed=1,2,3,4,5")])
    done, failed, stopped, other_k, fresh = (tmp_path / c.name for c in cases)
    for folder, case in zip((done, failed, stopped, other_k), cases, strict=False):
        folder.mkdir()
        (folder / "scene.toml").write_text(case.scene.to_toml())
    (done / "summary.json").write_text("{}")
    (failed / "error.txt").write_text("ContactError: x\n")
    write_case_record(failed, "failed", 0.1, 1)
    for folder, ranks in ((stopped, 1), (other_k, 2)):
        (folder / "checkpoint").mkdir()
        (folder / "checkpoint" / "meta.json").write_text(json.dumps({"ranks": ranks}))
    kinds = [a.kind for a in plan_actions(cases, tmp_path, 1)]
    assert kinds == ["skip", "skip", "resume", "run", "run"]  # other_k: its checkpoint needs 2 ranks
    assert [a.kind for a in plan_actions(cases, tmp_path, 1, retry_failed=True)][:2] == ["skip", "run"]
    assert {a.kind for a in plan_actions(cases, tmp_path, 1, force=True)} == {"run"}
    # a finished run of another scene in a case folder is not overwritten without --force
    (done / "scene.toml").write_text(cases[0].scene.with_overrides(["contact.tol=1e-9"]).to_toml())
    with pytest.raises(Exception, match="holds a finished run of another scene"):
        plan_actions(cases, tmp_path, 1)


def test_resume_command_drops_force_and_names_the_folder():
    argv = ["scenes/coarse.toml", "--vary", "ball.speed=1,2", "--force", "--set", "a.b=1 2"]
    assert resume_command(argv, Path("runs/x"), 1) == (
        "python3 run.py sweep scenes/coarse.toml --vary ball.speed=1,2 --set 'a.b=1 2' --out runs/x")
    assert resume_command([*argv, "--out", "d"], Path("d"), 4).startswith("mpirun -n 4 python3 run.py sweep")
