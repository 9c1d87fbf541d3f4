"""The SOM-Q rules by value: the progress and sign rewards, the Kohonen rate schedule, the Q rule's reach, the
winner of an empty growing map; and the pure TD rules of the somq configuration (services/somq/rules.py).

Written against the mutants that survived test_somq.py and test_somq_rl.py (docs/testing.md): goals off the
diagonal and in every quadrant (so x and y cannot be swapped), thresholds met exactly with dyadic positions,
and every array rule checked against a value worked out by hand.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from khepera.services.somq import rules as R
from khepera.services.somq.map import PAPER, SomQ, variant

BOUNDS = (0.0, 0.0, 0.4, 0.2)  # [m] unequal spans: a span used for the wrong axis changes the value


def learner(config=PAPER, bounds=BOUNDS):
    return SomQ(config, seed=1, bounds=bounds)


# ---- the progress reward: metres of progress per step_length, clamped to [-1, 1] ---------------------------

@pytest.mark.parametrize("goal", [(0.35, 0.15), (0.05, 0.15), (0.05, 0.02), (0.35, 0.02)])
def test_progress_reward_is_the_distance_gained_per_step_length_in_every_quadrant(goal):
    m = learner(variant(PAPER, "progress", reward="progress", step_length=0.004))
    (x0, y0), (x1, y1) = (0.2, 0.1), (0.2 + 0.001 * np.sign(goal[0] - 0.2), 0.1 + 0.0005 * np.sign(goal[1] - 0.1))
    s, s2 = m.situation(x0, y0, 0.0, *goal), m.situation(x1, y1, 0.0, *goal)
    gained = math.hypot(goal[0] - x0, goal[1] - y0) - math.hypot(goal[0] - x1, goal[1] - y1)
    assert 0.0 < gained / 0.004 < 1.0
    assert m.reward(s, s2) == pytest.approx(gained / 0.004, rel=1e-9)
    assert m.reward(s2, s) == pytest.approx(-gained / 0.004, rel=1e-9)


def test_progress_reward_is_clamped_to_plus_and_minus_one():
    m = learner(variant(PAPER, "progress", reward="progress", step_length=0.004))
    near, far = m.situation(0.3, 0.1, 0.0, 0.35, 0.15), m.situation(0.2, 0.05, 0.0, 0.35, 0.15)
    assert (m.reward(far, near), m.reward(near, far)) == (1.0, -1.0)


# ---- the sign reward: its threshold in each unit ----------------------------------------------------------

def test_sign_reward_threshold_in_metres_and_millimetres():
    metres = learner(variant(PAPER, "m", threshold_unit="m", reward_threshold=0.02))
    s = metres.situation(0.2, 0.1, 0.0, 0.35, 0.15)
    assert metres.reward(s, metres.situation(0.185, 0.1, 0.0, 0.35, 0.15)) == 1.0  # 1.5 cm further: within
    mm = learner(variant(PAPER, "mm", threshold_unit="mm", reward_threshold=0.02))
    assert mm.reward(s, mm.situation(0.2 - 1.999e-5, 0.1, 0.0, 0.35, 0.15)) == 1.0  # 0.01999 mm further
    assert mm.reward(s, mm.situation(0.2 - 2.001e-5, 0.1, 0.0, 0.35, 0.15)) == -1.0


@pytest.mark.parametrize("goal", [(0.35, 0.15), (0.05, 0.15), (0.05, 0.02), (0.35, 0.02)])
def test_sign_reward_is_the_manhattan_distance_in_every_quadrant(goal):
    m = learner()  # the paper's: -1 when the Manhattan distance grows by more than 0.02 mm
    s = m.situation(0.2, 0.1, 0.0, *goal)
    sx, sy = np.sign(goal[0] - 0.2), np.sign(goal[1] - 0.1)
    for dx, dy in ((0.001, 0.0), (0.0, 0.001)):  # 1 mm along one axis, toward the goal then away from it
        assert m.reward(s, m.situation(0.2 + sx * dx, 0.1 + sy * dy, 0.0, *goal)) == 1.0
        assert m.reward(s, m.situation(0.2 - sx * dx, 0.1 - sy * dy, 0.0, *goal)) == -1.0


def test_sign_reward_in_normalised_units_ignores_the_spans_and_is_strict():
    m = learner(variant(PAPER, "n", threshold_unit="normalised", reward_threshold=0.02))
    s = m.situation(0.2, 0.1, 0.0, 0.35, 0.15)
    assert m.reward(s, m.situation(0.2, 0.1 - 0.005, 0.0, 0.35, 0.15)) == -1.0  # 5 mm = 0.025 of the 0.2 m span
    exact = learner(variant(PAPER, "n", threshold_unit="normalised", reward_threshold=0.25), bounds=(0, 0, 1, 1))
    s = exact.situation(0.5, 0.5, 0.0, 0.75, 0.5)
    assert exact.reward(s, exact.situation(0.25, 0.5, 0.0, 0.75, 0.5)) == 1.0  # exactly the threshold: not more


# ---- the Kohonen rates, the Q rule's reach, the winner of an empty growing map -----------------------------

@pytest.mark.parametrize("visits, factor", [(3, 0.25), (100, 0.02 / 0.34)])  # 1 / (1 + visits), floored
def test_visits_schedule_scales_winner_and_neighbour_rates(visits, factor):
    m = learner(variant(PAPER, "v", eta_schedule="visits", eta_min=0.02))
    j, x = 40, np.linspace(0.1, 0.9, 9)
    m.visits[j] = visits
    before = m.weights.copy()
    m._kohonen(j, x)
    nb = m._nb[j]
    assert np.allclose(m.weights[j, :8], before[j, :8] + 0.34 * factor * (x[:8] - before[j, :8]), rtol=0, atol=1e-15)
    assert np.allclose(m.weights[nb, :8], before[nb, :8] + 0.30 * factor * (x[:8] - before[nb, :8]), rtol=0,
                       atol=1e-15)


def test_q_rule_without_neighbours_updates_the_winner_only():
    m = learner(variant(PAPER, "q", q_neighbours=False))
    before = m.weights.copy()
    m._q_update(40, 1.0, 0.5)
    assert m.weights[40, 8] == pytest.approx(before[40, 8] + 0.6 * (1.0 + 0.4 * 0.5 - before[40, 8]))
    others = np.arange(len(before)) != 40
    assert np.array_equal(m.weights[others], before[others])


def test_an_empty_growing_map_has_no_winner():
    m = learner(variant(PAPER, "g", growth="rce"))
    assert m.winner(m.situation(0.2, 0.1, 0.0, 0.35, 0.15)) == -1


# ---- somq_rl: optimism ------------------------------------------------------------------------------------

def test_optimistic_value_with_shaping_adds_the_distance_in_steps():
    pos, goal = np.array([[0.1, 0.3]]), (0.4, -0.1)  # 0.5 m away: 3-4-5
    args = dict(gamma=0.5, step_length=0.01, top_step=0.1, step_cost=1.0, goal_reward=8.0, goal_radius=0.1)
    plain = R.optimistic_values(pos, goal, shaping=False, **args)
    g = 0.5 ** 4  # (0.5 - 0.1) / 0.1 steps
    assert plain == pytest.approx([g * 8.0 - (1 - g) / 0.5])
    assert R.optimistic_values(pos, goal, shaping=True, **args) == pytest.approx(plain + 50.0)


def test_heading_optimism_drives_the_prototype_then_runs_straight():
    pos, heading, goal = np.array([[0.1, 0.2]]), np.array([0.3]), (0.5, -0.1)
    actions = np.array([[[2.0, 4.0], [3.0, -1.0]]])  # (N=1, K=2) wheel speeds
    kw = dict(steps=3, metres_per_unit=0.01, wheel_base=0.05, gamma=0.9, step_length=0.004, top_step=0.02,
              step_cost=0.5, goal_reward=10.0, goal_radius=0.025)
    want, shaped = [], []
    for left, right in actions[0]:
        v, w = 0.5 * (left + right) * 0.01, (right - left) * 0.01 / 0.05
        mid = 0.3 + 0.5 * w * 3
        ex, ey = 0.1 + v * 3 * math.cos(mid), 0.2 + v * 3 * math.sin(mid)
        t = max(0.0, math.hypot(ex - 0.5, ey + 0.1) - 0.025) / 0.02
        run = 0.9 ** t * 10.0 - 0.5 * (1 - 0.9 ** t) / 0.1
        value = -0.5 * (1 - 0.9 ** 3) / 0.1 + 0.9 ** 3 * run
        want.append(value)
        shaped.append(value + math.hypot(0.1 - 0.5, 0.2 + 0.1) / 0.004)
    assert R.heading_optimism(pos, heading, actions, goal, shaping=False, **kw) == pytest.approx(np.array([want]))
    assert R.heading_optimism(pos, heading, actions, goal, shaping=True, **kw) == pytest.approx(np.array([shaped]))


def test_goal_entry_is_the_step_a_straight_run_first_enters_the_goal_circle():
    pos = np.array([[0.1, 0.2], [0.0, 0.0]])
    ends = np.array([[[0.3, 0.2], [0.1, 0.4], [0.14, 0.2]],  # east through the goal, north past it, east short of it
                     [[0.1, 0.0], [-0.1, 0.0], [0.0, 0.1]]])  # the second neuron starts inside the circle
    entry = R.goal_entry(pos, ends, (0.2, 0.215), 0.025, 0.005)
    first = 0.1 - math.sqrt(0.025 ** 2 - 0.015 ** 2)  # [m] along y = 0.2 to the circle round (0.2, 0.215)
    assert entry[0, 0] == pytest.approx(first / 0.005)  # 16 steps at 5 mm
    assert entry[0, 1] == math.inf and entry[0, 2] == math.inf  # never within 2.5 cm / stops 4 cm short
    assert (R.goal_entry(pos[1:], ends[1:], (0.01, -0.02), 0.025, 0.005) == 0.0).all()  # inside from the start


def test_heading_optimism_through_the_goal_ends_there_instead_of_overshooting():
    """A direction whose run enters the goal circle is worth the terminal reward after the steps it takes to
    enter (what a segment that reaches the goal earns), not the overshoot and the run back."""
    pos, heading, goal = np.array([[0.0, 0.1]]), np.array([0.0]), (0.06, 0.11)
    actions = np.array([[[1.0, 0.0], [0.0, 1.0]]])  # east (through the goal), north (past it)
    kw = dict(steps=30, metres_per_unit=0.004, wheel_base=0.053, gamma=0.9, step_length=0.004, top_step=0.004,
              step_cost=0.5, goal_reward=10.0, goal_radius=0.025, directions=True)
    over = R.heading_optimism(pos, heading, actions, goal, shaping=False, **kw)
    through = R.heading_optimism(pos, heading, actions, goal, shaping=False, through_goal=True, **kw)
    t = (0.06 - math.sqrt(0.025 ** 2 - 0.01 ** 2)) / 0.004  # steps to enter the circle
    assert through[0, 0] == pytest.approx(0.9 ** t * 10.0 - 0.5 * (1 - 0.9 ** t) / 0.1)
    assert over[0, 0] < through[0, 0] - 1.0  # control: the overshooting run back is worth less
    assert through[0, 1] == over[0, 1]  # a run that misses the circle keeps its value
    shaped = R.heading_optimism(pos, heading, actions, goal, shaping=True, through_goal=True, **kw)
    assert shaped[0, 0] == pytest.approx(through[0, 0] + math.hypot(0.06, 0.01) / 0.004)  # minus Phi(start)


# ---- somq_rl: backups and replay ---------------------------------------------------------------------------

Q = np.array([[1.0, 5.0, -2.0], [4.0, 0.0, 3.0], [7.0, 7.0, 7.0]])
TRIED = np.array([[True, True, False], [False, False, False], [True, False, False]])


def test_best_values_max_and_mean_backups():
    assert list(R.best_values(Q, TRIED, None)) == [5.0, 0.0, 7.0]  # max over tried; nothing tried: 0
    assert list(R.best_values(Q, TRIED, None, "max")) == [5.0, 0.0, 7.0]
    assert list(R.best_values(Q, TRIED, np.array([9.0, 2.0, 1.0]))) == [9.0, 2.0, 7.0]
    per_pair = np.array([[0.5, 0.5, 6.0], [1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    assert list(R.best_values(Q, TRIED, per_pair)) == [6.0, 3.0, 7.0]
    assert list(R.best_values(Q, TRIED, None, "mean")) == [3.0, 0.0, 7.0]
    assert list(R.best_values(Q, TRIED, np.array([9.0, 2.0, 1.0]), "mean")) == [5.0, 2.0, 3.0]
    assert list(R.best_values(Q, TRIED, per_pair, "mean")) == pytest.approx([4.0, 2.0, 7.0 / 3.0])


def test_replay_is_the_weighted_mean_target_and_counts_its_sweeps():
    q = np.zeros((2, 2))
    cell, nxt = np.array([0, 0, 3]), np.array([1, 1, 0])  # two samples of pair (0, 0), one of pair (1, 1)
    rewards, done, steps = np.array([1.0, 3.0, 2.0]), np.array([False, True, True]), np.array([2, 1, 1])
    out, sweeps = R.replay(q, cell, nxt, rewards, done, steps, gamma=0.5, untried_value=None, sweeps=50, tol=1e-12,
                           weight=np.array([0.5, 1.5, 0.5]))  # a total weight below 1 for pair (1, 1)
    # pair (1, 1): terminal, 2.0; pair (0, 0): (0.5 * (1 + 0.25 * max Q(1)) + 1.5 * 3) / 2, with max Q(1) = 2
    assert out[1, 1] == 2.0 and out[0, 0] == pytest.approx((0.5 * 1.5 + 1.5 * 3.0) / 2.0)
    assert out[0, 1] == 0.0 and out[1, 0] == 0.0 and sweeps == 3  # 2 to settle, 1 to see no change
    unweighted, _ = R.replay(q, cell, nxt, rewards, done, steps, 0.5, None, 50, 1e-12)
    assert unweighted[0, 0] == pytest.approx((1.5 + 3.0) / 2.0)
    assert R.replay(q, cell, nxt, rewards, done, steps, 0.5, None, 1, 1e-12)[1] == 1  # the sweep budget
    assert R.replay(q, cell, nxt, rewards, done, steps, 0.5, None, 0, 1e-12)[1] == 0
    assert R.replay(q, cell[:0], nxt[:0], rewards[:0], done[:0], steps[:0], 0.5, None, 5, 1e-12)[1] == 0


def _replay_by_definition(q, cell, nxt, rewards, done, steps, gamma, untried, sweeps, tol, weight=None):
    """The replay as its text defines it: every sweep sets each tried pair to the weighted mean of its segments'
    TD targets, over the whole map (no row selection, no tried-only bookkeeping)."""
    n, k = q.shape
    weight = np.ones(len(cell)) if weight is None else weight
    tried = np.bincount(cell, minlength=n * k).reshape(n, k) > 0
    rate = 1.0 / np.maximum(np.bincount(cell, weights=weight, minlength=n * k).reshape(n, k), 1e-300)
    q, done_sweeps = q.copy(), 0
    for done_sweeps in range(1, sweeps + 1):
        target = R.td_target(rewards, done, steps, gamma, R.best_values(q, tried, untried)[nxt])
        mean = np.bincount(cell, weights=target * weight, minlength=n * k).reshape(n, k) * rate
        new = np.where(tried, mean, q)
        change, q = float(np.abs(new - q).max()), new
        if change < tol:
            break
    return q, done_sweeps


@pytest.mark.parametrize("untried", ["none", "per_neuron", "per_pair"])
@pytest.mark.parametrize("weighted", [False, True])
def test_replay_gives_the_values_of_its_definition_bit_for_bit(untried, weighted):
    rng = np.random.default_rng(7)
    for trial in range(20):
        n, k, t = 12, 4, int(rng.integers(1, 60))
        q = rng.normal(0.0, 2.0, (n, k))
        cell = rng.integers(0, (n - 3) * k, t)  # the last neurons start no segment (some are only ends)
        nxt = rng.integers(0, n, t)
        rewards, done = rng.normal(0.0, 1.0, t), rng.random(t) < 0.2
        steps = rng.integers(1, 6, t)
        value = {"none": None, "per_neuron": rng.normal(0.0, 3.0, n), "per_pair": rng.normal(0.0, 3.0, (n, k))}
        weight = rng.random(t) + 0.05 if weighted else None
        sweeps, tol = int(rng.integers(0, 40)), float(rng.choice([0.0, 1e-3, 1e-1]))
        got = R.replay(q, cell, nxt, rewards, done, steps, 0.9, value[untried], sweeps, tol, weight)
        want = _replay_by_definition(q, cell, nxt, rewards, done, steps, 0.9, value[untried], sweeps, tol, weight)
        assert got[1] == want[1], trial
        assert np.array_equal(got[0], want[0]), trial  # the same floats, not merely close ones


def test_replay_by_definition_differs_from_a_replay_that_skips_the_weights():
    """Positive control for the bit-for-bit test: a change in the rule (the weights dropped) is seen."""
    rng = np.random.default_rng(3)
    q, cell, nxt = np.zeros((6, 3)), rng.integers(0, 15, 30), rng.integers(0, 6, 30)
    rewards, done, steps = rng.normal(0.0, 1.0, 30), np.zeros(30, dtype=bool), np.ones(30, dtype=int)
    weight = rng.random(30) + 0.05
    want = _replay_by_definition(q, cell, nxt, rewards, done, steps, 0.9, None, 30, 0.0, weight)[0]
    assert not np.array_equal(R.replay(q, cell, nxt, rewards, done, steps, 0.9, None, 30, 0.0)[0], want)


def test_replay_stops_when_the_change_is_below_tol_not_at_it():
    q = np.zeros((1, 1))
    one = (np.array([0]), np.array([0]), np.array([1.0]), np.array([True]), np.array([1]))
    assert R.replay(q, *one, 0.5, None, 10, tol=1.0)[1] == 2  # a change of exactly 1.0 is not below 1.0
    assert R.replay(q, *one, 0.5, None, 10, tol=1.5)[1] == 1


def test_replay_mean_backup_bootstraps_from_the_mean():
    q = np.array([[0.0, 0.0], [4.0, 2.0]])
    cell, nxt = np.array([0, 2, 3]), np.array([1, 1, 1])
    out, _ = R.replay(q, cell, nxt, np.array([0.0, 4.0, 2.0]), np.array([False, True, True]), np.array([1, 1, 1]),
                      gamma=1.0, untried_value=None, sweeps=20, tol=1e-12, backup="mean")
    assert out[0, 0] == pytest.approx(3.0)  # mean of neuron 1's utilities (4, 2), not their max


# ---- somq_rl: the kernel replay (the paper's neighbourhood) -------------------------------------------------

def test_kernel_replay_spreads_each_target_over_the_kernel_and_drops_weak_support():
    q = np.zeros((3, 2))
    kernel = np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.25]])  # (T=2, N=3)
    proto, nxt = np.array([0, 1]), np.array([2, 2])
    rewards, done, steps = np.array([2.0, 4.0]), np.array([True, True]), np.array([1, 1])
    out, tried, sweeps = R.kernel_replay(q, kernel, proto, nxt, rewards, done, steps, gamma=0.5, untried_value=None,
                                         sweeps=10, tol=1e-12, support=0.5)
    assert tried.tolist() == [[True, False], [True, True], [False, False]]  # the 0.25 of neuron 2: too little
    assert out.tolist() == [[2.0, 0.0], [2.0, 4.0], [0.0, 0.0]] and sweeps == 2
    _, tried, _ = R.kernel_replay(q, kernel, proto, nxt, rewards, done, steps, 0.5, None, 10, 1e-12, support=0.25)
    assert tried[2, 1]  # support is inclusive


def test_kernel_replay_bootstraps_from_the_next_neuron():
    q = np.zeros((2, 1))
    kernel = np.array([[1.0, 0.0], [0.0, 1.0]])
    out, _, sweeps = R.kernel_replay(q, kernel, np.array([0, 0]), np.array([1, 1]), np.array([1.0, 6.0]),
                                     np.array([False, True]), np.array([2, 1]), gamma=0.5,
                                     untried_value=np.array([0.0, 0.0]), sweeps=10, tol=1e-12, support=1.0)
    assert out.tolist() == [[1.0 + 0.25 * 6.0], [6.0]] and sweeps == 3


# ---- the grid neighbourhood, the Kohonen pull of Wa, terminal segments ---------------------------------------

@pytest.mark.parametrize("shape, steps", [("von_neumann", ((-1, 0), (1, 0), (0, -1), (0, 1))),
                                          ("moore", tuple((a, b) for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b))])
def test_neighbours_are_the_grid_cells_around_each_neuron(shape, steps):
    from khepera.services.somq.map import _neighbours

    rows, cols = 3, 4
    got = _neighbours(rows, cols, shape)
    for i in range(rows * cols):
        r, c = divmod(i, cols)
        want = sorted((r + a) * cols + c + b for a, b in steps if 0 <= r + a < rows and 0 <= c + b < cols)
        assert sorted(got[i].tolist()) == want, i


def test_wa_is_not_pulled_on_a_zero_td_error():
    wa, performed = np.array([0.2, 0.4]), np.array([1.0, -1.0])
    assert R.pull_action(wa, performed, 0.0, 0.5) is wa
    assert R.pull_action(wa, performed, 1e-9, 0.5).tolist() == pytest.approx([0.6, -0.3])


def test_a_segment_is_terminal_within_the_goal_radius_in_both_axes():
    start = np.array([[0.5, 0.5, 0.0]] * 3)
    end = np.array([[0.25, 0.5, 0.9], [0.0, 0.125, 0.0], [0.0, 0.5, 0.0]])  # the goal (0, 0.5): 0.25, 0.375, 0 away
    _, done = R.segment_rewards(start, end, np.array([1, 1, 1]), np.array([0, 0, 0]), (0.0, 0.5), gamma=0.9,
                                step_length=0.01, step_cost=0.5, avoid_cost=0.5, goal_reward=10.0, goal_radius=0.25,
                                shaping=False)
    assert done.tolist() == [True, False, True]  # exactly the radius counts


def test_kernel_replay_values_an_untried_next_neuron_optimistically_and_counts_its_sweeps():
    q = np.zeros((2, 1))
    args = (np.array([[1.0, 0.0]]), np.array([0]), np.array([1]), np.array([1.0]), np.array([False]), np.array([1]))
    untried = np.array([0.0, 4.0])  # neuron 1 has no sample: worth its optimistic 4
    out, tried, sweeps = R.kernel_replay(q, *args, 0.5, untried, 10, 1e-12, support=1.0)
    assert out.tolist() == [[3.0], [0.0]] and tried.tolist() == [[True], [False]] and sweeps == 2
    assert R.kernel_replay(q, *args, 0.5, untried, 10, 3.0, support=1.0)[2] == 2  # a change of exactly tol
    assert [R.kernel_replay(q, *args, 0.5, untried, n, 1e-12, support=1.0)[2] for n in (0, 1)] == [0, 1]


def test_neighbour_lists_are_index_arrays_even_when_empty():
    from khepera.services.somq.map import _neighbours

    for rows, cols in ((1, 1), (2, 3)):
        for shape in ("moore", "von_neumann"):
            assert all(a.dtype == np.intp for a in _neighbours(rows, cols, shape))
