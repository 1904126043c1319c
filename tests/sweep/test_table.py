"""The sweep's tables (impact_fenicsx/sweep/table.py): columns of issue 12, status from the case folders."""

from __future__ import annotations

import json

from conftest import REPO

from impact_fenicsx.sweep.cases import build_cases, parse_vary
from impact_fenicsx.sweep.table import (
    collect_rows,
    read_case,
    read_numbers,
    read_table,
    write_case_record,
    write_tables,
)

COARSE = REPO / "scenes" / "coarse.toml"


def _summary(contact_time: float, **extra) -> dict:
    """A summary.json as a run writes it: scalars, and nested values the table leaves out."""
    return {"contact_time": contact_time, "max_contact_force": 5.36e3, "restitution": 0.9998, "rebound_speed": None,
            "end_reason": "end time", "nsteps": 221, "hertz": {"contact_time": 4.56e-5}, "wall_time": 0.21,
            "peak_memory_mb": [155.0], "warnings": ["under-resolved"], "scene": {"name": "coarse"}, **extra}


def _sweep(tmp_path):
    varies = [parse_vary("ball.speed=1,2"), parse_vary("ball.radius=0.005,0.01")]
    cases = build_cases(COARSE, varies)
    done, failed, stopped, _pending = (tmp_path / c.name for c in cases)
    for folder in (done, failed, stopped):
        folder.mkdir()
    (done / "summary.json").write_text(json.dumps(_summary(4.47e-5)))
    (failed / "error.txt").write_text("ContactError: the contact reached the edge\nof the candidate set\n")
    write_case_record(failed, "failed", 0.75, 1, "ContactError: the contact reached the edge")
    (stopped / "checkpoint").mkdir()
    (stopped / "checkpoint" / "meta.json").write_text("{}")
    write_case_record(stopped, "interrupted", 1.5, 1)
    return cases, varies


def test_status_of_a_case_folder(tmp_path):
    cases, _ = _sweep(tmp_path)
    assert [read_case(tmp_path / c.name)["status"] for c in cases] == ["done", "failed", "interrupted", "pending"]
    assert read_case(tmp_path / "no-such-folder")["status"] == "pending"


def test_columns_and_rows_as_issue_12_gives_them(tmp_path):
    cases, varies = _sweep(tmp_path)
    rows = write_tables(tmp_path, cases, varies)
    columns, text_rows = read_table(tmp_path / "sweep.csv")
    # each varied key as given, case, status, wall_time, every scalar of summary.json (in its order), error
    assert columns == ["ball.speed", "ball.radius", "case", "status", "wall_time", "contact_time",
                       "max_contact_force", "restitution", "rebound_speed", "end_reason", "nsteps", "error"]
    assert [r["case"] for r in text_rows] == [c.name for c in cases]
    assert [r["status"] for r in text_rows] == ["done", "failed", "interrupted", "pending"]
    assert [(r["ball.speed"], r["ball.radius"]) for r in text_rows] == [("1", "0.005"), ("1", "0.01"),
                                                                      ("2", "0.005"), ("2", "0.01")]
    done, failed, stopped, pending = text_rows
    assert float(done["contact_time"]) == 4.47e-5 and done["wall_time"] == "0.21" and done["rebound_speed"] == ""
    assert done["nsteps"] == "221" and done["error"] == ""
    # the error on one line, and the engine's wall time of the failed attempt
    assert failed["error"] == "ContactError: the contact reached the edge of the candidate set"
    assert failed["wall_time"] == "0.75" and failed["contact_time"] == ""
    assert stopped["wall_time"] == "1.5" and pending["wall_time"] == ""
    assert rows[0]["contact_time"] == 4.47e-5  # the returned rows hold values, not text
    md = (tmp_path / "sweep.md").read_text()
    assert "| 1 | 0.005 | speed=1_radius=0.005 | done | 0.21 | 0.9998 | 44.7 | 5360 |" in md
    assert "## Failed cases" in md and "edge of the candidate set" in md
    assert "`speed=1_radius=0.005`: under-resolved" in md  # the runs' warnings
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary files left
    # read back for post-processing: numbers as floats, the rest as text; nothing to read before a sweep ran
    numbers = read_numbers(tmp_path / "sweep.csv")
    assert numbers[0]["contact_time"] == 4.47e-5 and numbers[0]["ball.speed"] == 1.0 and numbers[0]["nsteps"] == 221
    assert numbers[0]["case"] == "speed=1_radius=0.005" and numbers[1]["contact_time"] == ""
    assert read_numbers(tmp_path / "nothing" / "sweep.csv") == []


def test_live_status_and_a_scalar_only_some_cases_have(tmp_path):
    cases, varies = _sweep(tmp_path)
    (tmp_path / cases[3].name).mkdir()
    # a j2 run's summary has more scalars (the dent among them)
    (tmp_path / cases[3].name / "summary.json").write_text(json.dumps(_summary(3.1e-5, permanent_dent=1.8e-5)))
    columns, rows = collect_rows(cases, varies, tmp_path, live={1: "running", 2: "pending"})
    assert [r["status"] for r in rows] == ["done", "running", "pending", "done"]
    assert columns.index("permanent_dent") == columns.index("nsteps") + 1  # the union, in first-seen order
    assert rows[0]["permanent_dent"] is None and rows[3]["permanent_dent"] == 1.8e-5
    assert rows[1]["error"] is None  # a running case shows no earlier error
    write_tables(tmp_path, cases, varies)
    assert "| dent (um) |" in (tmp_path / "sweep.md").read_text()


def test_each_rewrite_reads_every_case_from_disk(tmp_path):
    """A case that finishes between two rewrites is in the second, whichever rank writes it."""
    cases, varies = _sweep(tmp_path)
    write_tables(tmp_path, cases, varies)
    (tmp_path / cases[3].name).mkdir()
    (tmp_path / cases[3].name / "summary.json").write_text(json.dumps(_summary(3.1e-5)))
    write_tables(tmp_path, cases, varies)
    _, rows = read_table(tmp_path / "sweep.csv")
    assert rows[3]["status"] == "done" and float(rows[3]["contact_time"]) == 3.1e-5
