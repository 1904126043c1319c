"""benchmarks/bench_3d.py: its -log_view parser, tables, agreement and projection on tiny inputs (no timing), and
the coarse 3D scene on 2 ranks against 1 rank."""

from __future__ import annotations

import importlib.util
import json
import math

import pytest
from conftest import REPO, run_python

spec = importlib.util.spec_from_file_location("bench_3d", REPO / "benchmarks" / "bench_3d.py")
bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench)

# the layout of PETSc 3.22's -log_view (lines from a 2-rank run of the coarse 3D scene, two events made up)
LOG = """
                         Max       Max/Min     Avg       Total
Time (sec):           5.387e+00     1.000   5.387e+00
Flops:                6.690e+09     1.127   6.312e+09  1.262e+10
MPI Msg Count:        2.540e+04     1.000   2.540e+04  5.081e+04
MPI Msg Len (bytes):  7.654e+07     1.000   3.013e+03  1.531e+08
MPI Reductions:       1.844e+04     1.000
Event                Count      Time (sec)     Flop                              --- Global ---  --- Stage ----  Total
                   Max Ratio  Max     Ratio   Max  Ratio  Mess   AvgLen  Reduct  %T %F %M %L %R  %T %F %M %L %R Mflop/s
------------------------------------------------------------------------------------------------------------------------

--- Event Stage 0: Main Stage

MatSolve            4065 0.0 1.4861e-01 0.0 8.38e+08 0.0 0.0e+00 0.0e+00 0.0e+00  1  7  0  0  0   1  7  0  0  0  5638
PCSetUp_GAMG+          1 1.0 3.4559e-02 1.0 5.06e+06 1.0 1.3e+02 7.2e+03 1.4e+02  1  0  0  1  1   1  0  0  1  1   290
 GAMG Coarsen          2 1.0 8.5653e-03 1.0 0.00e+00 0.0 3.6e+01 5.3e+03 2.1e+01  0  0  0  0  0   0  0  0  0  0     0
KSPSolve             246 1.0 3.7538e+00 1.0 6.45e+09 1.1 4.9e+04 3.0e+03 1.7e+04 69 96 96 96 92  69 96 96 96 92  3232
------------------------------------------------------------------------------------------------------------------------
Average time for MPI_Barrier(): 2.76e-07
Average time for zero size MPI_Send(): 4.525e-06
"""


def test_parse_log_view():
    """Every number of the events and totals read back as printed."""
    log = bench.parse_log_view(LOG)
    assert log["totals"] == {"time": 5.387, "flops": 6.690e9, "messages": 5.081e4, "message_bytes": 1.531e8,
                             "reductions": 1.844e4}
    assert log["latency"] == {"barrier": 2.76e-7, "send": 4.525e-6}
    assert set(log["events"]) == {"MatSolve", "PCSetUp_GAMG+", "GAMG Coarsen", "KSPSolve"}
    k = log["events"]["KSPSolve"]
    assert (k["count"], k["time"], k["flops"], k["messages"], k["avg_length"], k["reductions"]) == \
        (246, 3.7538, 6.45e9, 4.9e4, 3.0e3, 1.7e4)
    assert bench.event(log, "GAMG Coarsen", "count") == 2
    assert bench.event(log, "PCApply") == 0.0  # absent


def test_tables_and_differences():
    assert bench.markdown_table(["a", "b"], [[1, None], ["x", 2.5]]) == "| a | b |\n|---|---|\n| 1 |  |\n| x | 2.5 |"
    assert bench.rel_diff(2.0, 1.0) == 0.5
    assert bench.rel_diff(0.0, 0.0) == 0.0
    assert bench.rel_diff(None, 1.0) is None
    rows = [{"ranks": 1, "summary": {"contact_time": 4e-5, "energy_max_rel_increase": 1e-14}},
            {"ranks": 2, "summary": {"contact_time": 4.0004e-5, "energy_max_rel_increase": 3e-14}},
            {"ranks": 3, "error": "boom"}]
    table = bench.agreement(rows, keys=("contact_time", "energy_max_rel_increase"))
    # relative 1e-4 / 1.0001; the round-off measure as |a - b| = 2e-14
    assert table == [[1, "0.0e+00", "0.0e+00"], [2, "1.0e-04", "2.0e-14"], [3, "failed: boom", None, None]]
    assert bench.median_row([{"wall": 3.0}, {"wall": 1.0}, {"wall": 2.0}, {"wall": 9.0, "error": "x"}]) == \
        {"wall": 2.0}


def _run(its, solves, loop, ksp, matsolve, reductions=0.0, messages=0.0, length=0.0, send=4.5e-6):
    log = {"events": {"KSPSolve": {"time": ksp, "reductions": reductions, "messages": messages,
                                   "avg_length": length},
                      "MatSolve": {"time": matsolve}},
           "latency": {"send": send}}
    return {"log": log, "summary": {"ksp_iterations": its, "linear_solves": solves, "ncandidates": 100,
                                    "dofs": 1000, "phase_wall_times": {"time_loop": loop}}}


def test_projection_by_hand():
    """The model's terms at 2 and 16 ranks against the formula evaluated by hand."""
    r1 = _run(its=1000, solves=100, loop=12.0, ksp=10.0, matsolve=1.0)
    r2 = _run(its=1000, solves=100, loop=6.5, ksp=5.5, matsolve=1.0, reductions=3000, messages=20000, length=1e4)
    rows = {p["ranks"]: p for p in bench.projection(r1, r2, ranks=(1, 2, 16))}
    assert rows[1]["time_loop"] == pytest.approx(12.0)  # the 1-rank loop reproduced: w + c per it, rest
    lat, bw = bench.LATENCY, bench.BANDWIDTH  # the assumed network, not the log's send time
    work, coarse, red, msgs = 9.0 / 1000, 1.0 / 1000, 3.0, 10.0
    for p, nb in ((2, 1), (16, 6)):
        hops = math.log2(p)
        per_it = work / p + coarse + red * lat * hops + msgs * nb * lat + msgs * 1e4 * nb * (2 / p) ** (2 / 3) / bw
        expected = 1000 * per_it + 100 * (3 * lat * hops + 16 * 100 * hops / bw) + 2.0 / p
        assert rows[p]["time_loop"] == pytest.approx(expected, rel=1e-12)
        assert rows[p]["speedup"] == pytest.approx(12.0 / expected, rel=1e-12)
    assert rows[16]["coarse_ms"] == pytest.approx(1.0)  # the redundant coarse solve does not shrink


def test_scaling_sets():
    assert bench.scaling_sets(20e-6, 30, "quarter") == [
        'geometry.kinematics="3d"', "output.xdmf=false", 'geometry.symmetry="quarter"', "mesh.size_contact=2e-05",
        "time.max_steps=30"]


SAME = ("contact_time", "max_contact_force", "restitution", "max_indentation")


@pytest.mark.mpi
@pytest.mark.subprocess
def test_coarse_3d_two_ranks_equal_one(tmp_path):
    """scenes/coarse.toml in 3D: the 2-rank summary equals the 1-rank one to 1e-6 relative. Each step's CG
    stops at 1e-8 of its right-hand side, and the partition changes GAMG's aggregates (4316 against 4065 CG
    iterations), so the runs differ by round-off times the tolerance, accumulated over 219 steps: measured
    3e-11 (2 ranks) and 2e-10 (3 ranks) at most over these keys (benchmarks/bench_3d.py --part ranks); 1e-6
    leaves a margin for other machines' BLAS and MPI reductions."""
    summaries = {}
    for ranks in (1, 2):
        out = tmp_path / f"n{ranks}"
        proc = run_python(["run.py", "scenes/coarse.toml", "--set", 'geometry.kinematics="3d"', "--out", str(out),
                           "--force", "--quiet"], ranks=ranks)
        assert proc.returncode == 0, proc.stderr[-2000:]
        summaries[ranks] = json.loads((out / "summary.json").read_text())
    assert summaries[2]["ranks"] == 2 and summaries[2]["kinematics"] == "3d"
    for key in SAME:
        a, b = summaries[1][key], summaries[2][key]
        assert b == pytest.approx(a, rel=1e-6), key
