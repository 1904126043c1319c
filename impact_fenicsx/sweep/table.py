"""The sweep's tables, DIR/sweep.csv and DIR/sweep.md, built from the case folders on disk.

One row per case, in the order of the product (the first --vary varies slowest), with the columns of issue 12:
each varied key as given (`ball.speed`), `case` (its folder), `status`, `wall_time` (s), every scalar of the
case's summary.json under its summary.json name (and the rebound's vectors, VECTORS, as "[x, y, z]"), and `error`
(the case's error.txt, for a failed case).

A case's status is read from its folder: `done` (summary.json), `failed` (error.txt), `interrupted` (a
checkpoint and neither of those) or `pending` (nothing yet); a sweep that is running passes the cases it has
given out (`running`) and those it is about to run again (`pending`) as `live`.

`write_tables` reads every case folder each time and replaces both files atomically (a temporary file and a
rename, files.py), so a reader never sees half a table, and the last rewrite after a case's summary.json was
written holds that case whatever rewrites went before it. The engine serialises the rewrites (engine.py).
Pure Python.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..files import atomic_write_text, write_json
from .cases import Case, Vary

__all__ = ["CASE_RECORD", "QUANTITIES", "STATUSES", "VECTORS", "collect_rows", "present_quantities", "read_case",
           "read_table", "write_case_record", "write_tables"]

STATUSES = ("done", "failed", "interrupted", "running", "pending")
#: The engine's record of a case's last attempt in its folder: status, wall time, ranks, error.
CASE_RECORD = "sweep_case.json"
FIXED = ("case", "status", "wall_time")
#: The summary scalars a user looks at (sweep.md's columns and the plots): (theory key, the summary.json names
#: it may have, label, unit, scale to that unit); the first name present in the table wins. A j2 run's
#: summary has the dent as `permanent_dent` and the plastic work as `plastic_dissipation`.
QUANTITIES = (
    ("restitution", ("restitution",), "restitution", "1", 1.0),
    ("contact_time", ("contact_time",), "contact time", "us", 1e6),
    ("max_contact_force", ("max_contact_force",), "peak force", "N", 1.0),
    ("max_contact_radius", ("max_contact_radius",), "contact radius", "mm", 1e3),
    ("max_indentation", ("max_indentation",), "indentation", "um", 1e6),
    ("dent", ("permanent_dent", "dent"), "dent", "um", 1e6),
    ("plastic_work", ("plastic_dissipation", "energy_plastic", "plastic_work"), "plastic work", "J", 1.0),
)



def present_quantities(columns: Sequence[str]) -> list[tuple[str, str, str, str, float]]:
    """QUANTITIES present in `columns`, each as (theory key, column, label, unit, scale)."""
    out = []
    for key, names, label, unit, scale in QUANTITIES:
        name = next((n for n in names if n in columns), None)
        if name is not None:
            out.append((key, name, label, unit, scale))
    return out


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def read_case(folder: Path) -> dict[str, Any]:
    """The state of one case folder: {"status", "summary" (dict or None), "error" (str or None), "wall_time"}.

    done: summary.json; failed: error.txt; interrupted: checkpoint/meta.json; pending: none of these.
    """
    folder = Path(folder)
    record = _read_json(folder / CASE_RECORD) or {}
    summary = _read_json(folder / "summary.json")
    if summary is not None:
        return {"status": "done", "summary": summary, "error": None, "wall_time": summary.get("wall_time")}
    try:
        error = " ".join((folder / "error.txt").read_text().split()) or "failed"
    except OSError:
        error = None
    if error is not None:
        return {"status": "failed", "summary": None, "error": error, "wall_time": record.get("wall_time")}
    if (folder / "checkpoint" / "meta.json").exists():
        return {"status": "interrupted", "summary": None, "error": None, "wall_time": record.get("wall_time")}
    return {"status": "pending", "summary": None, "error": None, "wall_time": None}


def write_case_record(folder: Path, status: str, wall_time: float, ranks: int, error: str | None = None) -> None:
    """The engine's record of an attempt (wall time of failed and interrupted cases, which have no summary)."""
    write_json(Path(folder) / CASE_RECORD, {"status": status, "wall_time": wall_time, "ranks": ranks,
                                            "error": error})


#: The vectors of a summary.json that are columns too (sweep.csv writes them as "[vx, vy, vz]"): the oblique
#: impact's rebound and spin (issue 18), which the sweep's oblique plots read (sweep/oblique.py).
VECTORS = ("velocity_final", "angular_velocity_final")


def _scalars(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The top-level scalars of a summary.json (numbers, strings, booleans, null) and its VECTORS (lists of
    numbers), in its order."""
    return {k: v for k, v in summary.items() if v is None or isinstance(v, int | float | str | bool)
            or (k in VECTORS and isinstance(v, list) and all(isinstance(c, int | float) for c in v))}


def collect_rows(cases: Sequence[Case], varies: Sequence[Vary], out: Path,
                 live: Mapping[int, str] | None = None) -> tuple[list[str], list[dict[str, Any]]]:
    """(columns, rows) of the table from the case folders under `out`.

    Args:
        live: status of cases the running sweep handles ("running", "pending"), by case index; the folder
            decides for the others.
    """
    live = live or {}
    rows: list[dict[str, Any]] = []
    scalar_keys: dict[str, None] = {}
    for case in cases:
        state = read_case(out / case.name)
        status = live.get(case.index) or state["status"]
        row = dict({v.key: case.value(v.key) for v in varies})
        row.update(case=case.name, status=status, wall_time=state["wall_time"] if status != "pending" else None)
        if status == "done" and state["summary"] is not None:
            values = _scalars(state["summary"])
            values.pop("wall_time", None)
            scalar_keys.update(dict.fromkeys(values))
            row.update(values)
        row["error"] = state["error"] if status == "failed" else None
        rows.append(row)
    columns = [*(v.key for v in varies), *FIXED, *scalar_keys, "error"]
    for row in rows:
        for c in columns:
            row.setdefault(c, None)
    return columns, rows


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def _csv_text(columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def _fmt(value: Any, scale: float = 1.0, digits: int = 5) -> str:
    if value is None:
        return ""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return str(value)
    if isinstance(value, int) and scale == 1.0:
        return str(value)
    return f"{value * scale:.{digits}g}"


def _md_text(columns: Sequence[str], rows: Sequence[Mapping[str, Any]], varies: Sequence[Vary], title: str,
             command: str) -> str:
    counts = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    shown = [(col, f"{label} ({unit})" if unit != "1" else label, scale)
             for _, col, label, unit, scale in present_quantities(columns)]
    if "nsteps" in columns:
        shown.append(("nsteps", "steps", 1.0))
    head = [*(v.key for v in varies), "case", "status", "wall time (s)", *(h for _, h, _ in shown)]
    lines = [f"# Sweep: {title}", ""]
    if command:
        lines += [f"`{command}`", ""]
    lines += [", ".join(f"{n} {s}" for s, n in counts.items() if n) + f" of {len(rows)} cases. Every column "
              "of summary.json is in sweep.csv; each case's run folder is its `case`.", ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [*(str(r[v.key]) for v in varies), r["case"], r["status"], _fmt(r["wall_time"], digits=3),
                 *(_fmt(r[k], s) for k, _, s in shown)]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    failed = [r for r in rows if r["status"] == "failed"]
    if failed:
        lines += ["", "## Failed cases", ""] + [f"- `{r['case']}`: {r['error']}" for r in failed]
    return "\n".join(lines) + "\n"


def write_tables(out: Path, cases: Sequence[Case], varies: Sequence[Vary], live: Mapping[int, str] | None = None,
                 title: str = "", command: str = "") -> list[dict[str, Any]]:
    """Rebuild DIR/sweep.csv and DIR/sweep.md from the case folders, each replaced atomically. Returns the rows.

    Also lists the warnings of the finished cases (summary.json `warnings`) in sweep.md.
    """
    out = Path(out)
    columns, rows = collect_rows(cases, varies, out, live)
    atomic_write_text(out / "sweep.csv", _csv_text(columns, rows))
    md = _md_text(columns, rows, varies, title or (cases[0].scene.name if cases else ""), command)
    notes = []
    for case, row in zip(cases, rows, strict=True):
        if row["status"] == "done":
            summary = _read_json(out / case.name / "summary.json") or {}
            notes += [f"- `{case.name}`: {w}" for w in summary.get("warnings") or []]
    if notes:
        md += "\n## Warnings of the runs\n\n" + "\n".join(notes) + "\n"
    atomic_write_text(out / "sweep.md", md)
    return rows


def read_table(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    """sweep.csv back as (columns, rows of strings)."""
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        return list(reader.fieldnames or []), rows


def read_numbers(path: Path) -> list[dict[str, Any]]:
    """sweep.csv back as rows with every cell that parses as a number a float (the rest strings); [] when the
    file is not there (a sweep not run yet). For post-processing (benchmarks/floor_study.py, plastic_study.py)."""
    if not Path(path).exists():
        return []

    def value(text: str) -> Any:
        try:
            return float(text)
        except (TypeError, ValueError):
            return text

    return [{k: value(v) for k, v in row.items()} for row in read_table(path)[1]]

