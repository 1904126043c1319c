"""The Python API (impact_fenicsx/api.py): simulate and sweep from a path, a dict or a Scene, overrides in both
spellings, errors naming the key, the history arrays, one rank against all ranks, and the coarse run's physics.

Collective throughout: also run under mpirun -n 2 (.ci/run), where the runs are spread over both ranks.
"""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from conftest import REPO, clean_env, summary_differences
from mpi4py import MPI

import impact_fenicsx
from impact_fenicsx.config.scene import SceneError, load_scene
from impact_fenicsx.sweep import SweepError

pytestmark = pytest.mark.parallel

COARSE = REPO / "scenes" / "coarse.toml"
# what changes from one run of the same scene to the next
IGNORED = {"wall_time", "lcp_wall_time", "phase_wall_times", "mesh_generated", "resumed", "peak_memory_mb"}
# The finite element contact of the thesis ball at 2 m/s is shorter than Hertz's quasi-static one by -1.95 %
# in the mesh limit (docs/study.md, the thesis ball's h -> 0 limit); measured here with the default scheme and
# step: -1.87 % at 160 um, -2.10 % at 80 um, -1.80 % at 40 um (python3 run.py scenes/coarse.toml --set
# mesh.size_contact=...). 0.4 % covers that spread with room; a run that became quasi-static (0 %) or doubled
# its wave effect fails.
CONTACT_TIME_OFFSET, CONTACT_TIME_SPREAD = -0.0195, 0.004


def _same(a: dict, b: dict, rel: float = 1e-12) -> list[str]:
    return summary_differences(a, b, rel, IGNORED)


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    """The coarse drop through the API from its path, into a folder all ranks share."""
    folder = MPI.COMM_WORLD.bcast(str(tmp_path_factory.mktemp("coarse")), root=0)
    return impact_fenicsx.simulate(COARSE, out=f"{folder}/run")


def test_the_coarse_run_is_shorter_than_hertz_by_the_wave_offset(coarse):
    s = coarse.summary
    assert s["contact_time"] / s["hertz"]["contact_time"] - 1 == pytest.approx(CONTACT_TIME_OFFSET,
                                                                              abs=CONTACT_TIME_SPREAD)
    assert s["ranks"] == MPI.COMM_WORLD.size
    # the result is the run folder's summary.json, on every rank
    assert coarse.summary == json.loads((coarse.out / "summary.json").read_text())


def test_a_path_a_dict_and_a_scene_give_the_same_summary(coarse, shared_tmp_path):
    as_dict = tomllib.loads(COARSE.read_text())
    from_dict = impact_fenicsx.simulate(as_dict, out=shared_tmp_path / "dict")
    from_scene = impact_fenicsx.simulate(load_scene(COARSE), out=shared_tmp_path / "scene")
    assert _same(coarse.summary, from_dict.summary) == []
    assert _same(coarse.summary, from_scene.summary) == []
    assert from_dict.scene == coarse.scene == from_scene.scene


def test_overrides_in_both_spellings(coarse, shared_tmp_path):
    """ball__speed=3.0 and **{"ball.speed": 3.0} are --set ball.speed=3.0: the same run, at 3 m/s; the same
    override on a Scene and on a dict too."""
    keyword = impact_fenicsx.simulate(COARSE, out=shared_tmp_path / "keyword", ball__speed=3.0)
    dotted = impact_fenicsx.simulate(COARSE, out=shared_tmp_path / "dotted", **{"ball.speed": 3.0})
    on_scene = impact_fenicsx.simulate(coarse.scene, out=shared_tmp_path / "scene", ball__speed=3.0)
    assert keyword.summary["impact_speed"] == 3.0 and keyword.scene.ball.speed == 3.0
    assert _same(keyword.summary, dotted.summary) == []
    assert _same(keyword.summary, on_scene.summary) == []
    assert load_scene(keyword.out / "scene.toml").ball.speed == 3.0
    # a mesh key too: a coarser contact zone, fewer dofs
    h = impact_fenicsx.simulate(COARSE, out=shared_tmp_path / "mesh", mesh__size_contact=200e-6)
    assert h.scene.mesh.size_contact == 200e-6 and h.summary["ndofs"] < coarse.summary["ndofs"]


@pytest.mark.parametrize(("scene", "overrides", "words"), [
    (COARSE, {"ball__sped": 3.0}, ["ball.sped", "did you mean 'ball.speed'"]),
    (COARSE, {"bal.speed": 3.0}, ["bal.speed", "did you mean 'ball.speed'"]),
    (COARSE, {"ball.speed": -1.0}, ["ball.speed = -1.0", "must be >= 0"]),
    (COARSE, {"ball__model": "j3"}, ["ball.model = 'j3'", "'elastic', 'j2'"]),
    (COARSE, {"mesh__size_contact": "fine"}, ["mesh.size_contact = 'fine'", "expected a number"]),
    (COARSE, {"ball.speed": 1.0, "ball__speed": 2.0}, ["ball.speed is given twice"]),
    (COARSE, {"gravity": None}, ["gravity = None"]),
    ({"ball": {"sped": 2.0}}, {}, ["ball.sped", "did you mean 'ball.speed'"]),
    (REPO / "scenes" / "no-such.toml", {}, ["scene file not found", "no-such.toml"]),
], ids=["key", "section", "range", "choice", "type", "twice", "none", "dict", "file"])
def test_a_bad_key_or_value_raises_naming_it_before_any_work(scene, overrides, words, shared_tmp_path):
    out = shared_tmp_path / "never"
    with pytest.raises(SceneError) as info:
        impact_fenicsx.simulate(scene, out=out, **overrides)
    for word in words:
        assert word in str(info.value)
    assert "--set" not in str(info.value)  # the API's words (there is no --set here)
    assert not out.exists()


def test_a_scene_of_another_kind_is_a_type_error():
    with pytest.raises(TypeError, match="TOML file path, a dict or a Scene"):
        impact_fenicsx.simulate(42)


def test_history_arrays_are_the_columns_of_history_csv(coarse):
    with open(coarse.out / "history.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], np.array(rows[1:], dtype=float)
    assert list(coarse.history) == header
    for i, name in enumerate(header):
        assert coarse.history[name].shape == (len(body),)
        assert np.array_equal(coarse.history[name], body[:, i]), name
    # a row per step here (1000 rows per contact time asked, 214 steps), so the peak of the force column is
    # the summary's peak force, and the last row is the end of the run
    assert len(body) == coarse.summary["nsteps"]
    assert coarse.history["contact_force"].max() == pytest.approx(coarse.summary["max_contact_force"], rel=1e-12)
    assert coarse.history["time"][-1] == pytest.approx(coarse.summary["final_time"], rel=1e-12)


def test_one_rank_and_all_ranks_give_the_same_run(shared_tmp_path):
    """COMM_WORLD (N ranks, one shared folder) against COMM_SELF (a serial run on each rank, each in its own
    temporary folder): the same results to the solvers' tolerance (rtol 1e-12: 1e-6 relative, as
    tests/run/test_simulation.py argues for 1 against 2 ranks)."""
    world = impact_fenicsx.simulate(COARSE, out=shared_tmp_path / "world", solver__rtol=1e-12)
    alone = impact_fenicsx.simulate(COARSE, comm=MPI.COMM_SELF, solver__rtol=1e-12)
    try:
        assert world.summary["ranks"] == MPI.COMM_WORLD.size and alone.summary["ranks"] == 1
        for key in ("contact_time", "max_contact_force", "max_indentation", "restitution", "energy_final"):
            assert world.summary[key] == pytest.approx(alone.summary[key], rel=1e-6, abs=0), key
        assert alone.out != world.out and alone.out.name.startswith("impact_fenicsx-coarse-")
    finally:
        shutil.rmtree(alone.out, ignore_errors=True)  # the temporary folder is kept by design


def test_sweep_returns_one_row_per_case_and_hertz_scaling(coarse, shared_tmp_path):
    """Three speeds: one row each, in order, with the values as given; the contact time goes as Hertz's
    v^(-1/5). The fitted exponent measured -0.2043: the offset from Hertz grows from -1.87 % at 1 m/s to
    -2.39 % at 3 m/s, which tilts the slope by ln(0.9761 / 0.9813) / ln 3 = -0.005; 0.01 is twice that."""
    table = impact_fenicsx.sweep(COARSE, {"ball.speed": [1.0, 2.0, 3.0]}, out=shared_tmp_path / "sweep")
    assert [row["ball.speed"] for row in table.rows] == [1.0, 2.0, 3.0]
    assert [row["status"] for row in table.rows] == ["done"] * 3 and table.exit_code == 0
    assert [row["case"] for row in table.rows] == ["speed=1.0", "speed=2.0", "speed=3.0"]
    with open(table.out / "sweep.csv", newline="") as fh:
        assert [r["case"] for r in csv.DictReader(fh)] == [row["case"] for row in table.rows]
    slope = np.polyfit(np.log(table.column("ball.speed")), np.log(table.column("contact_time")), 1)[0]
    assert slope == pytest.approx(-0.2, abs=0.01)
    # the 2 m/s case is the coarse run
    assert table.rows[1]["contact_time"] == pytest.approx(coarse.summary["contact_time"], rel=1e-12)
    assert (table.out / "sweep.png").exists() and table.out / "sweep.png" in table.plots


def test_sweep_of_a_dict_with_overrides(coarse, shared_tmp_path):
    """A dict scene goes into the sweep folder as scene.toml (the resume line's scene); an override applies to
    every case; keys in the keyword spelling."""
    as_dict = tomllib.loads(COARSE.read_text())
    table = impact_fenicsx.sweep(as_dict, {"ball__speed": [2.0]}, out=shared_tmp_path / "sweep",
                                 viscosity__mu_v=0.0, plots=False)
    assert len(table.rows) == 1 and table.rows[0]["status"] == "done"
    assert table.rows[0]["contact_time"] == pytest.approx(coarse.summary["contact_time"], rel=1e-12)
    assert load_scene(table.out / "scene.toml") == coarse.scene
    assert table.plots == []


@pytest.mark.parametrize(("vary", "words"), [
    ({"ball.sped": [1.0]}, ["ball.sped", "did you mean 'ball.speed'"]),
    ({"ball.speed": 2.0}, ["ball.speed = 2.0", "list of values"]),
    ({"ball.speed": [1.0, -1.0]}, ["ball.speed=-1.0", "must be >= 0"]),
    ({}, ["expected a dict"]),
], ids=["key", "scalar", "range", "empty"])
def test_a_bad_vary_raises_naming_it(vary, words, shared_tmp_path):
    with pytest.raises(SweepError) as info:
        impact_fenicsx.sweep(COARSE, vary, out=shared_tmp_path / "never")
    for word in words:
        assert word in str(info.value)


def test_the_api_values_are_toml_values():
    """numpy scalars and arrays, tuples and strings become the TOML a --set would hold."""
    from impact_fenicsx.api import _override_texts, _vary_texts

    assert _override_texts({"ball.speed": np.float64(2.5), "ball__model": "j2", "output.fields": ("velocity",),
                            "mesh__degree": np.int64(2), "output__xdmf": False}) == [
        "ball.speed=2.5", "ball.model=j2", 'output.fields=["velocity"]', "mesh.degree=2", "output.xdmf=false"]
    assert impact_fenicsx.api.resolve_scene(COARSE, ball__speed=np.float64(2.5)).ball.speed == 2.5
    # one --vary value each: bare words as on the command line, anything holding a comma quoted
    assert _vary_texts({"ball__model": ["elastic", "j2"], "description": ["a,b"]}) == [
        "ball.model=elastic,j2", 'description="a,b"']


@pytest.mark.subprocess
def test_the_package_loads_the_api_on_first_use_only():
    """The walls of tests/test_architecture.py at run time: `import impact_fenicsx.config.scene` loads neither
    dolfinx nor petsc4py, and the solver rooms load nothing of run/ (api.py and the sweep sub-package are loaded
    on first use); `impact_fenicsx.sweep` is both the sub-package and the API's sweep(), in either order."""
    code = """
import sys
import impact_fenicsx.config.scene
print(sorted(k for k in ("dolfinx", "petsc4py", "gmsh") if k in sys.modules))
import impact_fenicsx.contact, impact_fenicsx.geometry, impact_fenicsx.integrators, impact_fenicsx.physics
import impact_fenicsx.solve
print(sorted(k for k in sys.modules if k.startswith(("impact_fenicsx.run", "impact_fenicsx.api",
                                                     "impact_fenicsx.sweep"))))
import impact_fenicsx as m
print(callable(m.sweep), m.simulate.__module__)
import impact_fenicsx.sweep.engine as e
print(callable(m.sweep), m.sweep.engine is e)
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120,
                          env=clean_env())
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:4] == ["[]", "[]", "True impact_fenicsx.api", "True True"]
