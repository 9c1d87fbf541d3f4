"""The in-process measurement commands run and report well-formed rows (their figures are not checked here:
speed goals live in ``khepera perf`` itself)."""

import json
import math

from click.testing import CliRunner

from khepera.tools.perf import sim as sim_perf
from khepera.tools.perf import odometry_drift
from khepera.tools.perf import perf
from khepera.tools.perf import learner as perf_learner
from khepera.tools.perf import sim_rtf as perf_sim
def well_formed(rows, n):
    assert len(rows) == n
    for r in rows:
        assert {"figure", "value", "baseline", "unit", "note"} <= r.keys()
        assert math.isfinite(r["value"]) and r["value"] > 0, r


def test_learner_section_rows():
    rows = perf_learner.measure(quick=True)
    well_formed(rows, 2 * len(perf_learner.MEASURED))
    assert [r["figure"].split(":")[0] for r in rows[::2]] == [f"learner {n}" for n in ("paper", "graph", "somq")]


def test_sim_section_rows():
    rows = perf_sim.measure(quick=True)
    well_formed(rows, 2)
    assert [r["figure"] for r in rows] == ["sim real-time factor (paper)", "sim real-time factor (maze)"]


def test_sim_measure_counts_its_steps():
    r = sim_perf.measure(0.01, arena="paper")
    assert r["steps"] % 256 == 0 and r["steps"] > 0
    assert r["sim_s"] > 0 and r["realtime_factor"] > 0 and r["collisions"] >= 0


def test_sim_perf_main_prints_every_arena(monkeypatch, capsys):
    monkeypatch.setattr(sim_perf, "measure", lambda s, arena: {"realtime_factor": 1.0, "cpu_realtime_factor": 2.0,
                                                               "step_us": 3.0, "collisions": 0})
    sim_perf.main()
    assert [ln.split()[0] for ln in capsys.readouterr().out.splitlines()] == ["paper", "open", "maze"]


def test_perf_command_prints_the_table_and_the_json():
    result = CliRunner().invoke(perf.command, ["--quick", "--only", "learner", "--json", "-"])
    assert result.exit_code == 0, result.output
    head, _, rest = result.output.partition("\n[")
    assert "learner paper: winner + update" in head
    rows = json.loads("[" + rest)
    assert [r["section"] for r in rows] == ["learner"] * 2 * len(perf_learner.MEASURED)


def test_odometry_drift_reports_each_plan_with_and_without_noise(capsys):
    assert odometry_drift.main(["odometry_drift", "--seeds", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 * len(odometry_drift.plans())
    assert all("position error median" in ln for ln in lines)
