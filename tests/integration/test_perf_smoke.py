"""``khepera perf``'s bus and loop sections run end to end on loopback (a smoke run: rows, not speeds)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration


def test_perf_bus_and_loop_report_rows(tmp_path):
    out = tmp_path / "perf.json"
    run = subprocess.run([sys.executable, "-m", "khepera.tools.cli.cli", "perf", "--quick", "--only", "bus", "--only",
                          "loop", "--json", str(out)], capture_output=True, text=True, timeout=280)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    rows = json.loads(out.read_text())
    assert {r["section"] for r in rows} == {"bus", "loop"}
    assert all(math.isfinite(r["value"]) for r in rows), rows
    # every measured figure is positive; the per-step overhead is a difference of two loop rates measured one
    # after the other, so on a loaded machine it can come out at or below 0 (it is reported as measured)
    measured = [r for r in rows if r["figure"] != "per-step overhead / serial cycle"]
    assert len(measured) == len(rows) - 1 and all(r["value"] > 0 for r in measured), rows
