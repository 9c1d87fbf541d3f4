"""Plots of a recording and of in-memory data: the files exist and are real PNGs."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from khepera.protocol import LearnerStep
from khepera.tools.record.plots import (broken, fig4_figure, per_step, phase_spans, plot_fig4, plot_recording, plot_trajectory, runs_of,
                                 rolling_mean, split_runs, step_axis, to_arena, wheels_figure)

from .mcap_synth import record, samples

PNG = b"\x89PNG\r\n\x1a\n"


def is_png(path: str, min_bytes: int = 15_000) -> bool:
    with open(path, "rb") as f:
        return f.read(8) == PNG and os.path.getsize(path) > min_bytes


def test_recording_gives_the_four_plots(tmp_path):
    record(str(tmp_path / "run.mcap"), samples(60, 30))
    paths = plot_recording(str(tmp_path / "run.mcap"), str(tmp_path / "plots"))
    names = [os.path.basename(p) for p in paths]
    assert names == ["fig4_reward.png", "trajectory.png", "proximity.png", "wheels.png"]
    assert all(is_png(p) for p in paths)


def test_recording_without_sim_or_arena(tmp_path):
    rows = [r for r in samples(20, 10) if not r[0].endswith(("sim/pose", "proximity", "cmd/wheels"))]
    record(str(tmp_path / "odo.mcap"), rows, metadata={"run": {"robot": "k1", "arena": "no-such-arena"}})
    paths = plot_recording(str(tmp_path / "odo.mcap"), str(tmp_path / "p"))
    assert [os.path.basename(p) for p in paths] == ["fig4_reward.png", "trajectory.png"]
    assert all(is_png(p) for p in paths)


def test_empty_recording_gives_no_plots(tmp_path):
    record(str(tmp_path / "empty.mcap"), [])
    assert plot_recording(str(tmp_path / "empty.mcap"), str(tmp_path / "p")) == []


def step(phase, i, ret):
    return LearnerStep(phase=phase, step=i, reward=1.0, q=0.0, winner=0, action=(0.0, 0.0), avoiding=False,
                       discounted_return=ret)


def test_fig4_from_messages_and_several_runs(tmp_path):
    learn = {f"run {k}": [step("learn", i, math.sin(i / 10 + k)) for i in range(100)] for k in range(3)}
    test = [step("test", i, 1 - 0.95**i) for i in range(100)]
    assert is_png(plot_fig4(learn, test, str(tmp_path / "f.png")))
    assert is_png(plot_fig4([], test, str(tmp_path / "g.png")), 10_000)  # an empty panel says so


def test_rolling_mean_is_trailing_with_short_windows_at_the_start():
    np.testing.assert_allclose(rolling_mean([1, 3, 5, 7], 2), [1, 2, 4, 6])
    square = rolling_mean([1, -1] * 50, 50)
    assert abs(square[-1]) < 1e-12 and square[0] == 1.0 and rolling_mean([], 5).size == 0


def test_fig4_draws_the_raw_return_faint_and_its_rolling_mean_bold():
    square = [step("learn", i, 1.0 if (i // 7) % 2 else -1.0) for i in range(1000)]
    fig = fig4_figure(square, [step("test", i, 1 - 0.95**i) for i in range(130)])
    raw, mean = fig.axes[0].get_lines()[:2]
    assert raw.get_alpha() < 0.5 < mean.get_linewidth() / raw.get_linewidth()
    np.testing.assert_allclose(raw.get_ydata(), [s.discounted_return for s in square])
    assert np.ptp(mean.get_ydata()[100:]) < 0.2 * np.ptp(raw.get_ydata())  # the square wave is smoothed
    assert "50 steps" in mean.get_label()
    test_lines = [ln for ln in fig.axes[1].get_lines() if len(ln.get_xdata()) > 2]  # not the zero line
    assert len(test_lines) == 1 and test_lines[0].get_linewidth() > raw.get_linewidth()  # (b) raw, not blurred


def test_trajectory_from_arrays(tmp_path):
    t = np.linspace(0, 2 * np.pi, 200)
    truth = np.column_stack([0.15 + 0.1 * np.cos(t), 0.15 + 0.1 * np.sin(t)])
    phases = np.where(t < np.pi, "learn", "test")
    out = plot_trajectory(str(tmp_path / "t.png"), truth=truth, truth_phase=phases, odometry=truth * 1.01,
                          goals=[(0.2, 0.2)], start=(0.25, 0.15, math.pi / 2))
    assert is_png(out)


def test_split_runs_on_phase_changes_and_restarts():
    phases = ["learn"] * 3 + ["test"] * 2 + ["learn"] * 2
    steps = [{"phase": p, "step": s} for p, s in zip(phases, [0, 1, 2, 0, 1, 0, 1])]
    steps += [{"phase": "learn", "step": 0}]
    assert [len(r) for r in split_runs(steps)] == [3, 2, 2, 1]


def test_odometry_to_arena_frame():
    odo = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]])
    got = to_arena(odo, (1.0, 2.0, math.pi / 2))
    np.testing.assert_allclose(got, [[1.0, 2.0], [1.0, 2.1], [0.9, 2.0]], atol=1e-12)


def test_runs_of_true_flags():
    assert runs_of([0, 1, 1, 0, 0, 1, 0, 1]) == [(1, 3), (5, 6), (7, 8)]
    assert runs_of([0, 0]) == []


def steps_with_gap():
    """Learning steps 0..4, a dropped step (6 follows 4), then test steps 0..2; avoidance at learn 1-2 only."""
    numbers = [0, 1, 2, 3, 4, 6, 0, 1, 2]
    phases = ["learn"] * 6 + ["test"] * 3
    return [{"phase": p, "step": n, "avoiding": k in (1, 2)} for k, (p, n) in enumerate(zip(phases, numbers))]


def test_step_axis_cuts_at_phase_changes_and_gaps():
    x, phases, cut = step_axis(steps_with_gap())
    assert list(x) == list(range(9))
    assert list(np.flatnonzero(cut)) == [5, 6]  # the gap 4 -> 6, the phase change
    assert phase_spans(phases, cut) == [("learn", 0, 5), ("learn", 5, 6), ("test", 6, 9)]
    bx, by = broken(x, np.arange(9.0), cut)
    assert np.isnan(bx[[5, 7]]).all() and len(bx) == 11 and np.isnan(by[[5, 7]]).all()


def test_per_step_takes_the_last_sample_at_or_before_the_step():
    assert list(per_step(np.array([0.0, 1.0, 2.0, 3.0]), np.array([-1.0, 0.9, 1.0, 1.6, 9.0]))) == [0, 0, 1, 1, 3]


def test_wheel_plot_against_the_step_without_ramps_across_gaps():
    steps = steps_with_gap()
    fig = wheels_figure(steps, np.arange(9.0), -np.arange(9.0))
    ax = fig.axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    x = np.asarray(lines["left"].get_xdata(), dtype=float)
    assert np.isnan(x).sum() == 2  # the line is broken twice, nothing is drawn across the cuts
    finite = x[np.isfinite(x)]
    assert finite.min() == 0 and finite.max() == 8  # against the step index, not time
    patches = {p.get_label(): p for p in ax.patches if not (p.get_label() or "_").startswith("_")}
    assert set(patches) == {"learning phase", "test phase", "obstacle avoidance"}
    bands = [span_x(p) for p in ax.patches if p.get_facecolor() == patches["obstacle avoidance"].get_facecolor()]
    assert bands == [pytest.approx((0.5, 2.5))]  # steps 1-2 only, not the gap nor the phase change
    shades = sorted(span_x(p) for p in ax.patches if p.get_facecolor() != patches["obstacle avoidance"].get_facecolor())
    assert shades == [pytest.approx(s) for s in ((-0.5, 4.5), (4.5, 5.5), (5.5, 8.5))]


def span_x(patch) -> tuple[float, float]:
    """The data x range of an axvspan (a Rectangle or a Polygon, by matplotlib version)."""
    xs = patch.get_patch_transform().transform(patch.get_path().vertices)[:, 0]
    return float(xs.min()), float(xs.max())


def test_a_recording_without_learner_steps_still_plots_ir_and_wheels(tmp_path):
    rows = [r for r in samples(20, 10) if not r[0].endswith("learner/step")]
    record(str(tmp_path / "r.mcap"), rows)
    names = [os.path.basename(p) for p in plot_recording(str(tmp_path / "r.mcap"), str(tmp_path / "p"))]
    assert names == ["trajectory.png", "proximity.png", "wheels.png"]


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import matplotlib.pyplot as plt

    plt.close("all")


def test_output_directory_that_is_a_file(tmp_path):
    from khepera.tools.record.plots import PlotError

    (tmp_path / "f").write_text("")
    record(str(tmp_path / "e.mcap"), [])
    with pytest.raises(PlotError, match="cannot create"):
        plot_recording(str(tmp_path / "e.mcap"), str(tmp_path / "f"))


def test_trajectory_lines_break_at_resets():
    import numpy as np

    from khepera.tools.record.plots import break_jumps

    xy = np.array([[0.0, 0.0], [0.005, 0.0], [0.2, 0.2], [0.205, 0.2]])
    out, phases = break_jumps(xy, ["learn", "learn", "test", "test"])
    assert np.isnan(out[2]).all() and len(out) == 5
    assert phases == ["learn", "learn", "test", "test", "test"]
    same, _ = break_jumps(xy[:2])
    assert len(same) == 2
