"""Bench: the metrics structure of a small run, and the statistics."""

import json
import math

import pytest
from click.testing import CliRunner

from khepera.tools import bench, bench_stats


def test_wilson_known_values():
    assert bench_stats.wilson(10, 10) == pytest.approx((10 / (10 + 1.959963984540054 ** 2), 1.0))
    lo, hi = bench_stats.wilson(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    lo, hi = bench_stats.wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    assert bench_stats.wilson(0, 0) == (0.0, 1.0)


def test_mean_ci():
    m, h = bench_stats.mean_ci([1.0, 2.0, 3.0])
    assert m == 2.0 and h == pytest.approx(4.303 / math.sqrt(3))  # Student's t, 2 degrees of freedom
    assert math.isnan(bench_stats.mean_ci([])[0])


def test_two_seed_run_returns_the_metrics(tmp_path):
    result = bench.bench(["open"], ["paper", "graph"], seeds=2, learn_steps=60, test_steps=40,
                         baselines=True, changing_goals=True, jobs=1, progress=False)
    rows = {(r["protocol"], r["policy"]): r for r in result["rows"]}
    for policy in ("paper", "graph", "random", "avoid", "tabq", "planner"):
        row = rows[("fixed", policy)]
        assert row["n"] == 2 and 0.0 <= row["success"] <= 1.0
        lo, hi = row["success_ci"]
        assert 0.0 <= lo <= row["success"] <= hi <= 1.0
        for key in ("steps", "spl", "path_ratio", "contacts", "takeovers"):
            assert len(row[key]) == 2
        assert row["lstar"] == pytest.approx(math.dist((0.04, 0.04), (0.26, 0.26)) - 0.03, rel=1e-6)  # to the circle
    assert ("changing", "graph") in rows and ("changing", "tabq") in rows
    for leg in result["records"]:
        assert set(leg) >= {"success", "steps", "path_length", "lstar", "spl", "contacts", "takeovers", "goal"}
        assert 0.0 <= leg["spl"] <= 1.0 and leg["steps"] <= 40
        assert leg["success"] or leg["spl"] == 0.0
    assert "success" in bench_stats.table(result["rows"])
    from khepera.tools.bench_plot import plot_bench
    paths = plot_bench(result, tmp_path / "plots")
    assert sorted(p.rsplit("/", 1)[-1] for p in paths) == ["bench_changing.png", "bench_fixed.png"]


def test_held_out_goals_are_never_learning_goals():
    import numpy as np
    from khepera.tools.bench_runs import arena_of, goal_sampler, held_out_goals
    a = arena_of("wall")
    held = held_out_goals(a)
    draw = goal_sampler(a, np.random.default_rng(0), held, a.goal_tolerance)
    for _ in range(200):
        g = draw(None)
        assert all(math.dist(g, h) > 2 * a.goal_tolerance for h in held)
        assert a.is_free(*g, 0.035)


def test_cli_json_and_bad_config():
    runner = CliRunner()
    out = runner.invoke(bench.command, ["--arenas", "open", "--configs", "paper", "--seeds", "1", "--learn-steps",
                                        "20", "--test-steps", "10", "--no-baselines", "--no-changing-goals",
                                        "--jobs", "1", "--json", "-"])
    assert out.exit_code == 0, out.output
    data = json.loads(out.stdout)
    assert data["settings"]["seeds"] == 1 and data["rows"][0]["policy"] == "paper"
    bad = runner.invoke(bench.command, ["--configs", "nope"])
    assert bad.exit_code != 0 and "unknown configuration" in bad.output
