"""The rows of the fault / bad-input / attack table, written by the test run under an ignored folder.

A test calls ``record(table, case, outcome, passed, detail, claim=...)`` once it knows the result:
``outcome`` is what happened ("wheels stopped after 0.42 s"), ``claim`` the pass condition in words
("a watchdog stop, the wheels still <= 1.00 s after the last command"), which is exactly what the
test asserts, and ``passed`` whether the outcome met it. At the end of the session the rows go to
``.test-artifacts/reliability/<run>.json``, each stamped with the run's id; the tracked
``docs/reliability.md`` is regenerated from a full run by ``khepera reliability`` (tools/cli/reliability.py),
never by the tests.
"""

from __future__ import annotations

import json
import os
import secrets
import time
from pathlib import Path

from khepera.tools.cli.reliability import ARTIFACTS, TABLES

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / ARTIFACTS
RUN = os.environ.get("KHEPERA_TEST_RUN") or time.strftime("%Y%m%dT%H%M%SZ-", time.gmtime()) + secrets.token_hex(3)
STARTED = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
_rows: dict[tuple[str, str], dict] = {}


def record(table: str, case: str, outcome: str, passed: bool = True, detail: str = "", *, claim: str = "") -> None:
    assert table in TABLES, f"table must be one of {TABLES}"
    _rows[(table, case)] = {"table": table, "case": case, "outcome": outcome, "passed": bool(passed),
                            "claim": claim, "detail": detail, "run": RUN,
                            "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}


def partial_reason(session) -> str:
    """Why this session is not a full run of the integration tests ("" if it is)."""
    opt = session.config.option
    if getattr(opt, "keyword", "") or getattr(opt, "markexpr", "") or getattr(opt, "deselect", None):
        return "tests deselected (-k, -m or --deselect)"
    if getattr(opt, "lf", False):
        return "--lf"
    if session.shouldstop or session.shouldfail:
        return "stopped early"
    modules = {Path(str(item.fspath)).name for item in session.items}
    wanted = {p.name for p in (ROOT / "tests" / "integration").glob("test_*.py")}
    missing = sorted(wanted - modules)
    return f"{len(missing)} integration test modules not collected (e.g. {missing[0]})" if missing else ""


def flush(session, exitstatus: int) -> Path | None:
    """Write this session's rows to the artefact folder (called at session end)."""
    if not _rows:
        return None
    reason = partial_reason(session)
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{RUN}.json"
    path.write_text(json.dumps({"run": RUN, "started": STARTED, "finished": time.strftime(
        "%Y-%m-%d %H:%M UTC", time.gmtime()), "tests": len(session.items), "exitstatus": int(exitstatus),
        "full": not reason, "partial": reason, "rows": list(_rows.values())}, indent=1) + "\n")
    return path
