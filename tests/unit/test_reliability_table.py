"""``khepera reliability``: one full run renders; partial or mixed runs are refused or labelled."""

from __future__ import annotations

import json

import click
import pytest
from click.testing import CliRunner

from khepera.tools.cli import reliability as R
def row(case: str, run: str, passed: bool = True) -> dict:
    return {"table": "faults", "case": case, "outcome": f"{case} in {run}", "passed": passed,
            "claim": "stood still <= 1.00 s", "detail": "", "run": run, "when": "t"}


def run(run_id: str, cases: list[str], full: bool = True, started: str = "") -> dict:
    return {"run": run_id, "started": started or run_id, "tests": 3, "exitstatus": 0, "full": full,
            "partial": "" if full else "stopped early", "rows": [row(c, run_id) for c in cases]}


def test_the_newest_full_run_is_rendered_with_its_pass_conditions():
    rows, runs = R.choose([run("a", ["x", "y"]), run("b", ["x", "y"]), run("c", ["x"], full=False)], None, False, [])
    assert {r["run"] for r in rows} == {"b"} and [r["run"] for r in runs] == ["b"]
    md = R.render(rows, runs)
    assert "run `b`" in md and "| pass condition |" in md and "stood still <= 1.00 s" in md and " run |" not in md


def test_a_partial_run_or_one_that_lost_cases_is_refused():
    with pytest.raises(click.ClickException, match="partial"):
        R.choose([run("a", ["x"], full=False)], "a", False, [])
    with pytest.raises(click.ClickException, match="no full test run"):
        R.choose([run("a", ["x"], full=False)], None, False, [])
    with pytest.raises(click.ClickException, match="lacks 1 cases"):
        R.choose([run("a", ["x"])], None, False, [row("y", "old")])
    with pytest.raises(click.ClickException, match="no test run"):
        R.choose([], None, False, [])


def test_merged_rows_are_each_labelled_with_their_run():
    rows, runs = R.choose([run("a", ["x", "y"]), run("b", ["x"], full=False)], None, True, [])
    assert {r["case"]: r["run"] for r in rows} == {"x": "b", "y": "a"} and len(runs) == 2
    md = R.render(rows, runs)
    assert "| met | run |" in md and md.count("| b |") == 1 and md.count("| a |") == 1


def test_the_command_writes_both_files_and_refuses_without_artefacts(tmp_path):
    art, docs = tmp_path / "art", tmp_path / "docs"
    art.mkdir()
    docs.mkdir()
    result = CliRunner().invoke(R.command, ["--artifacts", str(art), "--docs", str(docs)])
    assert result.exit_code == 1 and "no test run artefacts" in result.output
    (art / "r1.json").write_text(json.dumps(run("r1", ["x"])))
    result = CliRunner().invoke(R.command, ["--artifacts", str(art), "--docs", str(docs)])
    assert result.exit_code == 0, result.output
    assert json.loads((docs / "reliability.json").read_text())[0]["run"] == "r1"
    assert "| x |" in (docs / "reliability.md").read_text()
    (art / "bad.json").write_text("[1, 2]")
    result = CliRunner().invoke(R.command, ["--artifacts", str(art), "--docs", str(docs)])
    assert result.exit_code == 1 and "not a run artefact" in result.output
