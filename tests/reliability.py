"""The fault / bad-input / attack table of ``docs/reliability.md``, written by the test run.

A test calls ``record(table, case, outcome, detail)`` once it knows the result
(``outcome`` is what happened, e.g. "wheels stopped after 0.42 s"; ``passed``
whether it met the requirement). At the end of the session the rows of this
run replace the same (table, case) rows of ``docs/reliability.json`` and
``docs/reliability.md`` is rendered from it, so the document always shows the
outcome of the last run of each case.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
JSON = ROOT / "docs" / "reliability.json"
MD = ROOT / "docs" / "reliability.md"
TABLES = ("faults", "bad input", "attacks")
_rows: dict[tuple[str, str], dict] = {}


def record(table: str, case: str, outcome: str, passed: bool = True, detail: str = "") -> None:
    assert table in TABLES, f"table must be one of {TABLES}"
    _rows[(table, case)] = {"table": table, "case": case, "outcome": outcome, "passed": bool(passed),
                            "detail": detail, "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}


def _render(rows: list[dict]) -> str:
    out = ["# Reliability: faults, bad input and attacks", "",
           "Written by the test suite (`tests/reliability.py`): each row is the outcome of the last run of",
           "that case. Run `pytest tests/integration` to refresh it.", ""]
    for table in TABLES:
        sel = [r for r in rows if r["table"] == table]
        if not sel:
            continue
        out += [f"## {table.capitalize()}", "", "| case | outcome | met | last run |", "|---|---|---|---|"]
        for r in sorted(sel, key=lambda r: r["case"]):
            detail = f" ({r['detail']})" if r["detail"] else ""
            out.append(f"| {r['case']} | {r['outcome']}{detail} | {'yes' if r['passed'] else '**no**'} | {r['when']} |")
        out.append("")
    return "\n".join(out)


def flush() -> None:
    """Merge this run's rows into the committed table (called at session end)."""
    if not _rows:
        return
    old = json.loads(JSON.read_text()) if JSON.exists() else []
    merged = {(r["table"], r["case"]): r for r in old}
    merged.update(_rows)
    rows = sorted(merged.values(), key=lambda r: (TABLES.index(r["table"]), r["case"]))
    JSON.write_text(json.dumps(rows, indent=1) + "\n")
    MD.write_text(_render(rows))
