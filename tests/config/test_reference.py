"""The generated reference documents (config/reference.py): docs/scene-keys.md and docs/outputs.md are what
the code gives now, and the tables of outputs are what real runs write (every key documented, every
documented key written when its condition holds)."""

from __future__ import annotations

import csv
import fnmatch
import json

import pytest

from impact_fenicsx.config.reference import (
    COMMAND,
    CONDITIONS,
    DOCUMENTS,
    FILES,
    HISTORY,
    REPO,
    SUMMARY,
    conditions,
    range_text,
    scene_keys_markdown,
    stale,
    write,
)
from impact_fenicsx.config.scene import SCHEMA, load_scene
from impact_fenicsx.config.schema import FLOAT

COARSE = REPO / "scenes" / "coarse.toml"


# ------------------------------------------------------------------------------------ the documents


@pytest.mark.parametrize("rel", sorted(DOCUMENTS, key=str), ids=str)
def test_the_generated_document_is_current(rel):
    path = REPO / rel
    assert path.exists(), f"{rel} is missing: run {COMMAND}"
    assert path.read_text() == DOCUMENTS[rel](), f"{rel} differs from the code: run {COMMAND}"


def test_stale_and_write_see_a_changed_file(tmp_path):
    """Positive control for the test above: an empty folder is stale, written it is not, an edit makes it
    stale again."""
    assert {p.relative_to(tmp_path) for p in stale(tmp_path)} == set(DOCUMENTS)
    assert len(write(tmp_path)) == len(DOCUMENTS)
    assert stale(tmp_path) == []
    path = tmp_path / next(iter(DOCUMENTS))
    path.write_text(path.read_text().replace("| ", "|  ", 1))
    assert stale(tmp_path) == [path]


def test_every_key_has_a_meaning_and_every_number_a_unit():
    undocumented = [name for name, spec in SCHEMA.keys.items() if not spec.doc.strip()]
    no_unit = [name for name, spec in SCHEMA.keys.items() if spec.kind == FLOAT and not spec.unit]
    assert undocumented == [], f"give these keys a doc= in config/scene.py, then run {COMMAND}"
    assert no_unit == [], f"give these keys a unit= in config/scene.py, then run {COMMAND}"


def test_every_key_is_a_row_with_its_unit_default_and_range():
    text = scene_keys_markdown()
    rows = [line for line in text.splitlines() if line.startswith("| `")]
    assert len(rows) == len(SCHEMA.keys)
    assert "| `ball.radius` | float | m | `0.01` | > 0, <= 10 | radius of the ball |" in rows
    assert any(r.startswith("| `mesh.size_contact` | float | m | `4e-5` | > 0, < ball.radius/4 |") for r in rows)
    assert any(r.startswith("| `floor.thickness` | float | m | derived |") for r in rows)
    assert range_text(SCHEMA.keys["contact.scheme"]) == '"thesis", "redistributed", "redistributed_newmark"'


# ------------------------------------------------------------------------------------ the output tables


def test_the_output_tables_are_well_formed():
    from impact_fenicsx.run.simulation import HISTORY_COLUMNS

    for table in (FILES, HISTORY, SUMMARY):
        names = [e.name for e in table]
        assert len(names) == len(set(names)), "a name documented twice"
        assert {e.when for e in table} <= set(CONDITIONS)
    # the columns every run writes, in the order the simulation writes them
    assert tuple(e.name for e in HISTORY if e.when == "always") == HISTORY_COLUMNS


def _flat_keys(summary: dict) -> set[str]:
    """summary.json's keys, with `a.b` for the keys of a table and `a[].b` for those of a list of tables (the
    resolved scene is documented in docs/scene-keys.md)."""
    out = set()
    for k, v in summary.items():
        out.add(k)
        if k == "scene":
            continue
        if isinstance(v, dict):
            out.update(f"{k}.{sub}" for sub in v)
        elif isinstance(v, list) and v and all(isinstance(item, dict) for item in v):
            out.update(f"{k}[].{sub}" for item in v for sub in item)
    return out


# A plain elastic drop (linear step, output.xdmf at its default); the same with the stress monitor and a
# stress field in XDMF; a j2 ball dropped twice on a j2 floor with absorbing boundaries (Newton step); the
# quarter 3D ball (active-set step) and an oblique one with friction: between them every condition a run can
# meet without failing, being interrupted or checkpointing (about 1, 1, 10, 4 and 10 s).
RUNS = {
    "elastic": [],
    "stress": ["stress.enabled=true", 'output.fields=["von_mises"]', "output.xdmf=true"],
    "plastic_floor": ["ball.model=j2", "ball.impacts=2", "floor.model=j2", "floor.support=absorbing",
                      "output.xdmf=true"],
    "3d": ['geometry.kinematics="3d"'],  # the quarter ball, about 4 s: contact_patch.npz and the 3D keys
    # an oblique impact with friction on the half ball, coarser (about 10 s): the friction columns and keys
    "friction": ["ball.angle=60", "contact.friction=0.1", "mesh.size_contact=300e-6", "mesh.size_far=1.5e-3"],
    # a normal impact with friction: axisymmetric (about 1 s), the stick radius and the zero tangential keys
    "friction_axisymmetric": ["contact.friction=0.3", "mesh.size_contact=100e-6"],
}


@pytest.fixture(scope="module", params=sorted(RUNS))
def coarse_run(request, tmp_path_factory):
    from mpi4py import MPI

    from impact_fenicsx.run.runner import run_scene

    scene = load_scene(COARSE, RUNS[request.param])
    out = tmp_path_factory.mktemp(request.param) / "run"
    summary = run_scene(scene, out, MPI.COMM_SELF, quiet=True)
    return scene, out, summary


def test_the_conditions_cover_the_runs():
    """Each run above meets the conditions it is there for (else the checks below would hold vacuously)."""
    met = set().union(*(conditions(load_scene(COARSE, sets)) for sets in RUNS.values()))
    assert met == set(CONDITIONS) - {"report", "checkpoint", "interrupted", "failed"}


def test_summary_json_is_documented(coarse_run):
    scene, out, summary = coarse_run
    held = conditions(scene)
    written = _flat_keys(json.loads((out / "summary.json").read_text()))
    documented = {e.name for e in SUMMARY if e.when in held}
    assert written - {e.name for e in SUMMARY} == set(), f"undocumented summary.json keys: add them to " \
        f"SUMMARY in impact_fenicsx/config/reference.py, then run {COMMAND}"
    assert written - documented == set(), "written under other conditions than documented"
    assert documented - written == set(), "documented but not written"


def test_history_csv_is_documented(coarse_run):
    scene, out, _ = coarse_run
    held = conditions(scene)
    with open(out / "history.csv", newline="") as f:
        header = next(csv.reader(f))
    assert header == [e.name for e in HISTORY if e.when in held]


def test_the_run_folder_is_documented(coarse_run):
    scene, out, _ = coarse_run
    held = conditions(scene)
    present = sorted(p.name for p in out.iterdir())
    allowed = [e.name for e in FILES if e.when in held]
    assert [p for p in present if not any(fnmatch.fnmatch(p, pattern) for pattern in allowed)] == []
    expected = [name for name in allowed if "*" not in name]
    assert [name for name in expected if name not in present] == []
