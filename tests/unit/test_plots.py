"""Plots of a recording and of in-memory data: the files exist and are real PNGs."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from khepera.protocol import LearnerStep
from khepera.tools.plots import _spans, plot_fig4, plot_recording, plot_trajectory, split_runs, to_arena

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


def test_spans_of_true_runs():
    t = np.arange(8.0)
    assert _spans(t, [0, 1, 1, 0, 0, 1, 0, 1]) == [(1.0, 3.0), (5.0, 6.0), (7.0, 7.0)]


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import matplotlib.pyplot as plt

    plt.close("all")


def test_output_directory_that_is_a_file(tmp_path):
    from khepera.tools.plots import PlotError

    (tmp_path / "f").write_text("")
    record(str(tmp_path / "e.mcap"), [])
    with pytest.raises(PlotError, match="cannot create"):
        plot_recording(str(tmp_path / "e.mcap"), str(tmp_path / "f"))


def test_trajectory_lines_break_at_resets():
    import numpy as np

    from khepera.tools.plots import break_jumps

    xy = np.array([[0.0, 0.0], [0.005, 0.0], [0.2, 0.2], [0.205, 0.2]])
    out, phases = break_jumps(xy, ["learn", "learn", "test", "test"])
    assert np.isnan(out[2]).all() and len(out) == 5
    assert phases == ["learn", "learn", "test", "test", "test"]
    same, _ = break_jumps(xy[:2])
    assert len(same) == 2
