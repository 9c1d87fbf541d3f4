"""The somq learner's rules (services/somq/rules.py, somq_td.py): reward, TD update, replay, relabelling,
selection, Wa pull, ablations, goal dependence, and a seeded learning run against a random policy."""

import copy
import dataclasses
import math

import numpy as np
import pytest

from khepera.services.somq import rules as somq_rl
from khepera.services.somq.config import FIRST_SOMQ
from khepera.services.somq.map import CONFIGS, SomQ, variant
from khepera.services.somq.td import SomQTD
from khepera.services.somq.policy import Percept

BOUNDS = (-0.3, -0.3, 0.3, 0.3)  # [m]
DEFAULT = CONFIGS["somq"]
# most rules below are checked on wheel-speed prototypes at (p, d) neurons, explored by reward-free novelty (the
# default before directions of travel); the default's own path is checked at the end of this file
SOMQ = FIRST_SOMQ
ABLATIONS = {"somq": SOMQ, "somq-shuffled": variant(SOMQ, "somq-first-shuffled", reward_ablation="shuffle"),
             "somq-zero": variant(SOMQ, "somq-first-zero", reward_ablation="zero")}
KW = dict(gamma=0.9, step_length=0.01, step_cost=0.1, avoid_cost=0.5, goal_reward=10.0, goal_radius=0.02)


def rewards(start, end, steps, avoided, goal, shaping=True, **over):
    args = {**KW, **over}
    return somq_rl.segment_rewards(np.array(start, float), np.array(end, float), np.array(steps),
                                   np.array(avoided), goal, shaping=shaping, **args)


@pytest.mark.parametrize("goal", [(0.2, 0.2), (-0.2, 0.2), (-0.2, -0.2), (0.2, -0.2)])
def test_shaped_reward_rewards_progress_toward_the_goal_in_every_quadrant(goal):
    gx, gy = goal
    toward = (0.5 * gx, 0.5 * gy, 0.0)  # halfway from the origin to the goal
    away = (-0.5 * gx, -0.5 * gy, 0.0)
    r, done = rewards([(0, 0, 0), (0, 0, 0)], [toward, away], [3, 3], [0, 0], goal)
    d0, d1 = math.hypot(gx, gy), 0.5 * math.hypot(gx, gy)
    g3 = 0.9 ** 3
    cost = -0.1 * (1 - g3) / (1 - 0.9)
    assert r[0] == pytest.approx(cost + g3 * (-d1 / 0.01) + d0 / 0.01)
    assert r[1] == pytest.approx(cost + g3 * (-math.hypot(1.5 * gx, 1.5 * gy) / 0.01) + d0 / 0.01)
    assert r[0] > 0 > r[1] and not done.any()


def test_terminal_reward_step_cost_and_avoidance_cost():
    goal = (0.1, 0.0)
    r, done = rewards([(0.0, 0, 0), (0.0, 0, 0)], [(0.09, 0, 0), (0.0, 0.05, 0)], [2, 2], [0, 2], goal,
                      shaping=False)
    g2 = 0.81
    assert done.tolist() == [True, False]
    assert r[0] == pytest.approx(-0.1 * (1 - g2) / 0.1 + g2 * 10.0)
    assert r[1] == pytest.approx(-0.1 * (1 - g2) / 0.1 - 0.5 * 2 * g2)
    shaped, _ = rewards([(0.0, 0, 0)], [(0.09, 0, 0)], [2], [0], goal)
    assert shaped[0] == pytest.approx(r[0] + 0.1 / 0.01)  # Phi(terminal) = 0: only -Phi(start) is added


@pytest.mark.parametrize("shaping", [False, True])
def test_one_segments_reward_is_the_array_forms_bit_for_bit(shaping):
    """``segment_reward`` (the learner's per-step and online rewards) gives the floats ``segment_rewards`` gives
    for the same segment, terminal ones and avoided steps included; the control: another goal radius differs."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        start, end = rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.3, 0.3, 3)
        goal = tuple(end[:2] + rng.normal(0.0, 0.03, 2))
        steps, avoided = int(rng.integers(1, 9)), int(rng.integers(0, 3))
        want, wdone = rewards([start], [end], [steps], [avoided], goal, shaping=shaping)
        got, done = somq_rl.segment_reward(start.tolist(), end.tolist(), steps, avoided, goal, shaping=shaping, **KW)
        assert (got, done) == (float(want[0]), bool(wdone[0])) and type(got) is float
    near = (0.0, 0.0, 0.0), (0.015, 0.0, 0.0)
    assert somq_rl.segment_reward(*near, 1, 0, (0.0, 0.0), shaping=shaping, **KW)[1]
    assert not somq_rl.segment_reward(*near, 1, 0, (0.0, 0.0), shaping=shaping, **{**KW, "goal_radius": 0.01})[1]


def test_td_target_and_update_values():
    t = somq_rl.td_target(np.array([1.0, 1.0]), np.array([False, True]), np.array([2, 2]), 0.5,
                          np.array([8.0, 8.0]))
    assert t.tolist() == [1.0 + 0.25 * 8.0, 1.0]  # no bootstrap from a terminal segment
    assert somq_rl.td_update(2.0, 3.0, 0.5) == 2.5


def test_replay_converges_to_the_values_of_a_chain():
    # neurons 0 -> 1 -> 2 (terminal), one prototype each; reward -1 per segment, +10 at the goal
    q = np.zeros((3, 1))
    cell = np.array([0, 1])
    nxt = np.array([1, 2])
    r = np.array([-1.0, 10.0])
    done = np.array([False, True])
    out, sweeps = somq_rl.replay(q, cell, nxt, r, done, np.array([1, 1]), 0.9, None, 100, 1e-9)
    assert out[1, 0] == pytest.approx(10.0)
    assert out[0, 0] == pytest.approx(-1.0 + 0.9 * 10.0)
    assert out[2, 0] == 0.0  # never tried: unchanged
    assert 2 <= sweeps < 100


def test_replay_is_the_mean_target_of_a_pair_and_optimism_counts_untried_prototypes():
    # neuron 0, prototype 0: two segments with rewards 0 and 4 ending at neuron 1 (nothing tried there)
    q = np.zeros((2, 2))
    cell = np.array([0, 0])
    nxt = np.array([1, 1])
    r = np.array([0.0, 4.0])
    out, _ = somq_rl.replay(q, cell, nxt, r, np.array([False, False]), np.array([1, 1]), 0.5, None, 50, 1e-12)
    assert out[0, 0] == pytest.approx(2.0)  # mean target, nothing to bootstrap from
    opt = np.array([0.0, 6.0])
    out, _ = somq_rl.replay(q, cell, nxt, r, np.array([False, False]), np.array([1, 1]), 0.5, opt, 50, 1e-12)
    assert out[0, 0] == pytest.approx(2.0 + 0.5 * 6.0)  # untried prototypes of neuron 1 are worth 6
    assert somq_rl.best_values(out, np.array([[True, False], [False, False]]), None).tolist() == [out[0, 0], 0.0]


def test_optimistic_value_is_the_straight_line_value():
    pos = np.array([[0.0, 0.0], [0.1, 0.0]])
    v = somq_rl.optimistic_values(pos, (0.1, 0.0), 0.9, 0.01, 0.01, 0.1, 10.0, 0.02, shaping=False)
    t = (0.1 - 0.02) / 0.01
    assert v[0] == pytest.approx(0.9 ** t * 10 - 0.1 * (1 - 0.9 ** t) / 0.1)
    assert v[1] == pytest.approx(10.0)


def test_wa_is_pulled_only_on_a_positive_td_error():
    wa = np.array([0.5, 0.5])
    done = np.array([0.3, 0.7])
    assert np.allclose(somq_rl.pull_action(wa, done, 1.0, 0.25), [0.45, 0.55])
    assert np.allclose(somq_rl.pull_action(wa, done, -1.0, 0.25), wa)


def test_ablations():
    r, done = np.array([1.0, 2.0, 3.0]), np.array([False, False, True])
    assert somq_rl.ablate(r, done, "none")[0] is r
    z, zd = somq_rl.ablate(r, done, "zero")
    assert z.tolist() == [0.0, 0.0, 0.0] and zd is done
    s, sd = somq_rl.ablate(r, done, "shuffle", np.array([2, 0, 1]))
    assert s.tolist() == [3.0, 1.0, 2.0] and sd.tolist() == [True, False, False]
    assert CONFIGS["somq-shuffled"].reward_ablation == "shuffle" and CONFIGS["somq-zero"].reward_ablation == "zero"
    with pytest.raises(ValueError):
        variant(SOMQ, "bad", reward_ablation="half")


def _drive(m, goal, steps, seed=0, phase="learn"):
    """A crude kinematic world without walls (robot at the origin, heading +x)."""
    x = y = th = 0.0
    for _ in range(steps):
        res = m.act(Percept(x, y, th, *goal, False, 5, 5, phase))
        vl, vr = res.left * 0.0008, res.right * 0.0008
        th += (vr - vl) / 0.053
        x = min(0.28, max(-0.28, x + 0.5 * (vl + vr) * math.cos(th)))
        y = min(0.28, max(-0.28, y + 0.5 * (vl + vr) * math.sin(th)))
    return x, y


def test_somq_builds_the_td_learner_and_its_action_is_wa_of_the_best_tried_prototype():
    m = SomQ(SOMQ, seed=3, bounds=BOUNDS)
    assert isinstance(m, SomQTD)
    _drive(m, (0.2, 0.0), 300)
    res = m.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, False, 5, 5, "test"))
    j = res.winner
    d = m._metric(0.0, 0.0, 0.0)
    tried = m.proto_n.sum(axis=1) > 0
    assert j == int(np.argmin(np.where(tried, d, np.inf)))  # the selection rule: nearest (p, d) with experience
    k = int(np.argmax(np.where(m.proto_n[j] > 0, m.proto_q[j], -np.inf)))
    assert res.action == pytest.approx(tuple(m.proto_a[j, k]))
    assert res.q == pytest.approx(m.proto_q[j, k]) and not res.avoiding
    near = m.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, True, -3, 4, "test"))
    assert near.avoiding and (near.left, near.right) == (-3, 4)  # Braitenberg avoidance when near


def test_hindsight_relabelling_recomputes_rewards_for_another_goal():
    m = SomQ(SOMQ, seed=4, bounds=BOUNDS)
    _drive(m, (0.2, 0.0), 400)
    t = m.stored
    assert t > 10
    for goal in ((0.2, 0.0), (-0.1, 0.2)):
        r, done = m.relabelled(goal)
        want, wdone = somq_rl.segment_rewards(m.seg_start[:t], m.seg_end[:t], m.seg_steps[:t], m.seg_avoided[:t],
                                              goal, **m._reward_args())
        assert np.allclose(r, want) and (done == wdone).all()
    m.replay_for((-0.1, 0.2), optimistic=False)
    assert np.allclose(m.weights[:, 4:6], m.situation(0, 0, 0, -0.1, 0.2)[4:6])  # Wg = the relabelled goal


def test_shuffled_relabelling_is_a_permutation_of_the_true_rewards():
    m = SomQ(CONFIGS["somq-shuffled"], seed=4, bounds=BOUNDS)
    _drive(m, (0.2, 0.0), 400)
    r, _ = m.relabelled((0.2, 0.0))
    true, _ = somq_rl.segment_rewards(m.seg_start[:m.stored], m.seg_end[:m.stored], m.seg_steps[:m.stored],
                                      m.seg_avoided[:m.stored], (0.2, 0.0), **m._reward_args())
    assert sorted(r) == pytest.approx(sorted(true)) and not np.allclose(r, true)
    z = SomQ(CONFIGS["somq-zero"], seed=4, bounds=BOUNDS)
    _drive(z, (0.2, 0.0), 400)
    assert not z.relabelled((0.2, 0.0))[0].any() and not z.proto_q.any()


def test_learning_depends_on_the_goal():
    a = SomQ(SOMQ, seed=5, bounds=BOUNDS)
    b = SomQ(SOMQ, seed=5, bounds=BOUNDS)
    _drive(a, (0.2, 0.0), 400)
    _drive(b, (-0.2, 0.1), 400)
    assert not np.allclose(a.proto_q, b.proto_q)
    assert not np.allclose(a.weights, b.weights) and not np.allclose(a.proto_a, b.proto_a)
    same = SomQ(SOMQ, seed=5, bounds=BOUNDS)
    _drive(same, (0.2, 0.0), 400)
    assert np.array_equal(same.proto_q, a.proto_q) and np.array_equal(same.weights, a.weights)  # control: the same goal gives the same map


def test_save_load_carries_the_td_state(tmp_path):
    m = SomQ(SOMQ, seed=6, bounds=BOUNDS)
    _drive(m, (0.2, 0.0), 200)
    m.save(tmp_path / "m.npz")
    back = SomQ.load(tmp_path / "m.npz")
    assert isinstance(back, SomQTD) and back.config == SOMQ
    for key in SomQTD.EXTRA_ARRAYS:
        assert np.array_equal(getattr(back, key), getattr(m, key)), key
    r1 = m.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, False, 5, 5, "test"))
    r2 = back.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, False, 5, 5, "test"))
    assert r1.action == r2.action


def test_seeded_learning_reaches_the_goal_more_often_than_a_random_policy():
    """The real cores on the in-process bus (the bench's stack), the simulator's own wheel bias (0.2 %): somq after
    1000 learning steps against the paper's a_rand policy, both tested from the start for 300 steps; 8 seeds,
    deterministic in lockstep. (At the bench's 1 % bias the margin is smaller: docs/algorithm.md §10.)"""
    from khepera.tools.bench.episode import run_learning, run_test
    from khepera.tools.bench.episode import Conditions
    from khepera.tools.bench.runs import Task, arena_of, build_stack
    arena = arena_of("paper")
    goal, tol = tuple(arena.goal), arena.goal_tolerance
    reached = {"somq": 0, "random": 0}
    for seed in range(8):
        for policy in reached:
            stack = build_stack(Task("fixed", "paper", policy, seed, 1000, 300,
                                     conditions=Conditions(wheel_bias=0.002)))
            if policy == "somq":
                run_learning(stack, 1000)
            run_test(stack, goal, 300)
            reached[policy] += math.dist((stack.pose.x, stack.pose.y), goal) <= tol
    assert reached["somq"] >= 4 and reached["somq"] >= reached["random"] + 3, reached


def test_shaping_at_the_neurons_gives_a_cycle_no_free_reward():
    # two segments X -> Y -> X whose poses meet in Y at different places (4 cm apart)
    goal, gamma = (0.3, 0.0), 0.9
    start = np.array([[0.0, 0.0, 0.0], [0.06, 0.0, 0.0]])
    end = np.array([[0.10, 0.0, 0.0], [0.0, 0.0, 0.0]])
    neurons = np.array([[0.0, 0.0], [0.08, 0.0]])  # X, Y
    args = {**KW, "gamma": gamma, "step_cost": 0.0, "avoid_cost": 0.0}
    steps, none = np.array([1, 1]), np.array([0, 0])
    at_pose, _ = somq_rl.segment_rewards(start, end, steps, none, goal, shaping=True, **args)
    at_neuron, _ = somq_rl.segment_rewards(start, end, steps, none, goal, shaping=True, at_start=neurons[[0, 1]],
                                           at_end=neurons[[1, 0]], **args)
    phi_x = -0.3 / 0.01
    cycle = at_neuron[0] + gamma * at_neuron[1]
    assert cycle == pytest.approx(phi_x * (gamma ** 2 - 1))  # only the discount's leak, no gain from the gap
    assert at_pose[0] + gamma * at_pose[1] > cycle + 3.0  # at the poses the 4 cm gap is paid for free


def test_heading_optimism_prefers_the_prototype_that_drives_toward_the_goal():
    pos, heading = np.array([[0.0, 0.0]]), np.array([0.0])
    actions = np.array([[[0.6, 0.6], [-0.4, 0.4], [0.3, 0.6]]])  # forward, spin, arc left
    args = dict(gamma=0.9, step_length=0.01, top_step=0.005, step_cost=0.1, goal_reward=10.0, goal_radius=0.02,
                shaping=False)
    v = somq_rl.heading_optimism(pos, heading, actions, (0.2, 0.0), 4, 0.008, 0.053, **args)
    # forward: 4 steps of 4.8 mm, then a straight run of (0.2 - 0.0192 - 0.02) / 0.005 steps
    t = (0.2 - 4 * 0.0048 - 0.02) / 0.005
    run = 0.9 ** t * 10 - 0.1 * (1 - 0.9 ** t) / 0.1
    assert v[0, 0] == pytest.approx(-0.1 * (1 - 0.9 ** 4) / 0.1 + 0.9 ** 4 * run)
    assert v[0, 0] > v[0, 2] > v[0, 1]  # toward the goal beats an arc, an arc beats turning in place
    behind = somq_rl.heading_optimism(pos, heading, actions, (-0.2, 0.0), 4, 0.008, 0.053, **args)
    assert behind[0, 0] < behind[0, 1]  # with the goal behind, driving on is the worst guess


def test_constant_optimism_is_the_same_at_every_neuron_for_every_goal_and_ablation():
    for config in ABLATIONS.values():
        m = SomQ(config, seed=0, bounds=BOUNDS)
        assert config.optimism == "constant"
        for goal in ((0.2, 0.0), (-0.2, 0.1)):
            assert np.all(m._optimism(goal) == config.optimism_value)
    heading = SomQ(variant(SOMQ, "h", optimism="heading"), seed=0, bounds=BOUNDS)  # control: it knows the goal
    heading.active[:] = True
    assert not np.array_equal(heading._optimism((0.2, 0.0)), heading._optimism((-0.2, 0.1)))


def test_tie_break_is_tiny_fixed_and_does_not_favour_the_first_prototype():
    t = somq_rl.tie_break(64, 5)
    assert t.shape == (64, 5) and np.all((t >= 0) & (t < 1e-6))
    assert np.array_equal(t, somq_rl.tie_break(64, 5))
    first = np.bincount(t.argmax(axis=1), minlength=5)
    assert first.max() < 64 and (first > 0).sum() >= 3  # argmax of equal utilities spreads over the prototypes


def test_test_hold_keeps_the_selected_wa_until_avoidance_takes_over():
    base = variant(SOMQ, "utility", explore="utility")  # a map whose best actions differ over these poses
    m = SomQ(variant(base, "hold", test_hold=3), seed=3, bounds=BOUNDS)
    _drive(m, (0.2, 0.0), 300)
    poses = [(0.0, 0.0, 0.0), (0.0, 0.0, 2.5), (-0.1, 0.1, -2.0), (0.1, -0.1, 1.0)]
    free = SomQ(base, seed=3, bounds=BOUNDS)  # control: the same map without the hold
    _drive(free, (0.2, 0.0), 300)
    held = [m.act(Percept(*p, 0.2, 0.0, False, 5, 5, "test")).action for p in poses]
    fresh = [free.act(Percept(*p, 0.2, 0.0, False, 5, 5, "test")).action for p in poses]
    assert held[:3] == [fresh[0]] * 3 and held[3] == fresh[3]  # 3 steps held, then selected again
    assert len(set(fresh[:3])) > 1  # the control changes its action over the same poses
    m.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, True, -5, 5, "test"))  # avoidance drives: the hold ends
    while (res := m.act(Percept(*poses[2], 0.2, 0.0, False, 5, 5, "test"))).avoiding:
        pass
    assert res.action == fresh[2]  # selected anew where avoidance left the robot


def test_test_store_replays_the_tests_own_choices_as_segments_for_its_leg_only():
    assert SOMQ.test_store
    m = SomQ(SOMQ, seed=3, bounds=BOUNDS)
    free = SomQ(variant(SOMQ, "free", test_store=False), seed=3, bounds=BOUNDS)  # control: the test stores nothing
    for model in (m, free):
        _drive(model, (0.2, 0.0), 300)
        model.reset_episode()
    learned = m.stored
    assert free.stored == learned
    for model in (m, free):
        _drive(model, (0.2, 0.0), 80, phase="test")
    assert free.stored == learned
    assert m.stored > learned  # the test's choices became segments
    new = slice(learned, m.stored)
    assert np.all((m.seg_steps[new] >= 1) & (m.seg_steps[new] <= SOMQ.hold_steps))
    assert m.proto_n.sum() > free.proto_n.sum()  # and the test goal's replay took them in
    m.reset_episode()  # the leg ends: the next one starts from what the learning phase left
    assert m.stored == learned


@pytest.mark.parametrize("separate", [True, False])
def test_avoidance_stretches_become_samples_of_the_nearest_prototype(separate):
    m = SomQ(variant(SOMQ, "av", avoid_segments=separate, avoid_hold=0), seed=1, bounds=BOUNDS)
    x = 0.0
    for step in range(30):  # forward, then 10 steps of the vehicle spinning left (-0.4, 0.4), then forward
        near = 10 <= step < 20
        m.act(Percept(x, 0.0, 0.0, 0.2, 0.0, near, -4 if near else 5, 4 if near else 5, "learn"))
        x += 0.0 if near else 0.004
    t = m.stored
    by_vehicle = (m.seg_avoided[:t] == m.seg_steps[:t]) & (m.seg_steps[:t] > 0)
    if separate:
        assert by_vehicle.any()
        assert set(m.seg_cell[:t][by_vehicle, 1].tolist()) == {3}  # proto 3 is the spin (-0.4, 0.4)
    else:  # control: folded into the segment that led to the wall
        assert not by_vehicle.any() and m.seg_avoided[:t].max() > 0


@pytest.mark.parametrize("online", [True, False])
def test_test_td_goes_on_updating_utilities_in_the_test_phase(online):
    m = SomQ(variant(SOMQ, "ttd", test_td=online, test_store=False), seed=3, bounds=BOUNDS)
    _drive(m, (0.2, 0.0), 300)
    m.reset_episode()
    m.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, False, 5, 5, "test"))  # the test replay for the goal
    q, stored = m.proto_q.copy(), m.stored
    _drive(m, (0.2, 0.0), 60, phase="test")
    if online:
        assert m.stored > stored and not np.array_equal(m.proto_q, q)
    else:  # control: the plain test phase only reads the utilities
        assert m.stored == stored and np.array_equal(m.proto_q, q)


def test_mean_backup_values_a_neuron_by_the_mean_of_its_utilities():
    q = np.array([[1.0, 5.0, 0.0], [2.0, 0.0, 0.0]])
    tried = np.array([[True, True, False], [False, False, False]])
    assert somq_rl.best_values(q, tried, None).tolist() == [5.0, 0.0]  # control: the max
    assert somq_rl.best_values(q, tried, None, "mean").tolist() == [3.0, 0.0]
    assert somq_rl.best_values(q, tried, np.array([3.0, 6.0]), "mean").tolist() == [3.0, 6.0]


def test_novelty_values_are_the_discounted_nearness_of_the_closest_untried_prototype():
    # neurons 0 -> 1 -> 2 along prototype 0, 3 steps each; every other prototype of neuron 2 is untried
    q = np.zeros((3, 2))
    cell = np.array([0 * 2 + 0, 1 * 2 + 0, 0 * 2 + 1, 1 * 2 + 1])
    nxt = np.array([1, 2, 0, 1])
    steps = np.array([3, 3, 3, 3])
    out, _ = somq_rl.novelty_values(q, cell, nxt, steps, 0.9, 1.0, 200, 1e-12)
    assert out[1, 0] == pytest.approx(0.9 ** 3)  # one segment from neuron 2, whose prototypes are untried
    assert out[0, 0] == pytest.approx(0.9 ** 6)  # two segments away
    assert out[1, 1] == pytest.approx(0.9 ** 3 * out[1, 0])  # a self-loop back to neuron 1: one more segment
    assert out[0, 1] == pytest.approx(0.9 ** 3 * out[0, 0])
    zero_r, _ = somq_rl.replay(q, cell, nxt, np.zeros(4), np.zeros(4, bool), steps, 0.9, np.ones(3), 200, 1e-12)
    assert np.allclose(out, zero_r)  # it is the TD replay with reward 0 and untried prototypes worth 1


def test_predicted_ends_follow_the_kinematics_of_each_prototype():
    pos, heading = np.array([[0.1, 0.0]]), np.array([math.pi / 2])  # at (0.1, 0), facing +y
    actions = np.array([[[1.0, 1.0], [-0.5, 0.5], [0.0, 0.0]]])  # straight, a spin, stand still
    ends = somq_rl.predicted_ends(pos, heading, actions, steps=10, metres_per_unit=0.008, wheel_base=0.053)
    assert ends[0, 0] == pytest.approx([0.1, 0.08])  # 10 steps of 8 mm along +y
    assert ends[0, 1] == pytest.approx([0.1, 0.0]) and ends[0, 2] == pytest.approx([0.1, 0.0])  # no travel
    # an arc: within 2 mm of the exact chord of a circle (wheel speeds 0.4 / 0.6, 20 steps, heading 0.3 rad)
    start = np.array([[0.05, -0.02]])
    ends = somq_rl.predicted_ends(start, np.array([0.3]), np.array([[[0.4, 0.6]]]), 20, 0.008, 0.053)
    v, w = 0.5 * 1.0 * 0.008, 0.2 * 0.008 / 0.053
    turn, radius = 20 * w, v / w
    chord = 2 * radius * math.sin(turn / 2)
    exact = start[0] + chord * np.array([math.cos(0.3 + turn / 2), math.sin(0.3 + turn / 2)])
    assert np.hypot(*(ends[0, 0] - exact)) < 0.002 and np.hypot(*(exact - start[0])) > 0.07
    dirs = np.array([[[0.0, -1.0], [0.6, 0.8]]])  # directions of travel (action_space = heading)
    ends = somq_rl.predicted_ends(pos, heading, dirs, 10, 0.005, 0.053, directions=True)
    assert ends[0, 0] == pytest.approx([0.1, -0.05]) and ends[0, 1] == pytest.approx([0.13, 0.04])


def test_frontier_values_prefer_prototypes_that_lead_out_of_the_mapped_space():
    at = np.array([0.1, 0.2])  # the map's two neurons, away from the origin
    known = at + np.array([[0.0, 0.0], [0.03, 0.0]])
    ends = at + np.array([[[0.0, 0.0], [0.03, 0.06], [0.0, -0.015], [0.5, 0.5]]])  # on a neuron, 6 cm, 1.5 cm, far
    v = somq_rl.frontier_values(ends, known, radius=0.06, floor=0.2)
    assert v[0].tolist() == pytest.approx([0.2, 1.0, 0.25, 1.0])  # clipped to [floor, 1] in radius units
    assert somq_rl.frontier_values(ends, known[:0], 0.06, 0.2).tolist() == [[1.0] * 4]  # an empty map: all new


def test_novelty_values_take_a_value_per_untried_pair():
    q = np.zeros((2, 2))
    cell, nxt, steps = np.array([0]), np.array([1]), np.array([2])  # (0, 0) leads to neuron 1
    untried = np.array([[1.0, 1.0], [0.25, 0.5]])  # neuron 1's prototypes lead to space of different novelty
    out, _ = somq_rl.novelty_values(q, cell, nxt, steps, 0.9, untried, 200, 1e-12)
    assert out[0, 0] == pytest.approx(0.81 * 0.5)  # the best untried pair of the neuron it reaches
    flat, _ = somq_rl.novelty_values(q, cell, nxt, steps, 0.9, 1.0, 200, 1e-12)
    assert flat[0, 0] == pytest.approx(0.81)  # control: one value everywhere


def test_frontier_exploration_is_the_same_in_every_reward_ablation_and_differs_from_the_plain_novelty():
    runs = {}
    for name in ("somq", "somq-shuffled", "somq-zero"):
        m = SomQ(variant(ABLATIONS[name], name + "-f", frontier=2.0), seed=5, bounds=BOUNDS)
        _drive(m, (0.2, 0.0), 300)
        runs[name] = m.seg_cell[:m.stored].copy()
    assert np.array_equal(runs["somq"], runs["somq-shuffled"]) and np.array_equal(runs["somq"], runs["somq-zero"])
    plain = SomQ(SOMQ, seed=5, bounds=BOUNDS)  # control: the constant novelty explores otherwise
    _drive(plain, (0.2, 0.0), 300)
    assert not np.array_equal(plain.seg_cell[:plain.stored], runs["somq"])


def test_novelty_exploration_is_the_same_in_every_reward_ablation():
    # explore = novelty chooses by reward-free values: somq and its ablations visit the same places
    traces = []
    for name in ("somq", "somq-shuffled", "somq-zero"):
        m = SomQ(variant(ABLATIONS[name], name + "-nov", explore="novelty"), seed=5, bounds=BOUNDS)
        _drive(m, (0.2, 0.0), 300)
        traces.append((m.seg_start[:m.stored].copy(), m.seg_cell[:m.stored].copy()))
    for start, cell in traces[1:]:
        assert np.array_equal(start, traces[0][0]) and np.array_equal(cell, traces[0][1])
    control = SomQ(variant(SOMQ, "u", explore="utility"), seed=5, bounds=BOUNDS)  # control: utility-driven
    zero = SomQ(variant(ABLATIONS["somq-zero"], "zu", explore="utility"), seed=5, bounds=BOUNDS)
    _drive(control, (0.2, 0.0), 300)
    _drive(zero, (0.2, 0.0), 300)
    assert not np.array_equal(control.seg_cell[:control.stored], zero.seg_cell[:zero.stored])


def test_probe_selection_trades_nearness_against_utility():
    m = SomQ(variant(SOMQ, "probe", selection="probe", probe_q=4.0), seed=0, bounds=BOUNDS)
    m.active[:2] = True
    m._far[:2] = 0.0
    m.proto_n[:2, 0] = 1
    m.weights[0, :4] = [*((np.array([0.0, 0.0]) - m._lo) / m._span), 1.0, 0.0]  # at the robot, utility 0
    m.weights[1, :4] = [*((np.array([0.03, 0.0]) - m._lo) / m._span), 1.0, 0.0]  # one radius ahead, utility 1
    m.weights[:2, 8] = [0.0, 1.0]
    assert m.probe(0.0, 0.0, 0.0) == 1  # 1 radius^2 + 0 < 0 + 4 (1 - 0)^2
    assert m.nearest(0.0, 0.0, 0.0, tried_only=True) == 0  # control: the nearest neuron
    weak = SomQ(variant(SOMQ, "probe", selection="probe", probe_q=0.5), seed=0, bounds=BOUNDS)
    weak.active, weak._far, weak.proto_n, weak.weights = m.active, m._far, m.proto_n, m.weights
    assert weak.probe(0.0, 0.0, 0.0) == 0  # 1 > 0.5: nearness wins


def test_centred_shuffle_is_the_shuffled_rewards_minus_their_mean():
    plain = SomQ(ABLATIONS["somq-shuffled"], seed=4, bounds=BOUNDS)
    centred = SomQ(variant(ABLATIONS["somq-shuffled"], "c", shuffle_centre=True), seed=4, bounds=BOUNDS)
    for m in (plain, centred):
        _drive(m, (0.2, 0.0), 400)
    r, _ = plain.relabelled((0.2, 0.0))
    rc, _ = centred.relabelled((0.2, 0.0))
    assert abs(r.mean()) > 0.1  # control: the plain shuffle keeps the true rewards' mean
    assert rc.mean() == pytest.approx(0.0, abs=1e-9) and rc == pytest.approx(r - r.mean())


DIRECTIONS = tuple((round(math.cos(k * math.pi / 4), 4), round(math.sin(k * math.pi / 4), 4)) for k in range(8))


def test_a_direction_of_travel_is_steered_along():
    m = SomQ(variant(SOMQ, "dir", action_space="heading", weight_d=0.0, proto_actions=DIRECTIONS), seed=0,
             bounds=BOUNDS)
    ahead = m._along((1.0, 0.0), 0.0, 0.0, 0.0)
    left = m._along((0.0, 1.0), 0.0, 0.0, 0.0)
    assert ahead == pytest.approx((0.6, 0.6))  # facing it: straight at heading_speed
    assert left[1] > left[0] and left[0] + left[1] == pytest.approx(0.0)  # 90 deg off: a turn in place, leftward
    assert m._along((0.0, 0.0), 0.0, 0.0, 0.0) == (0.0, 0.0)


def test_the_test_phase_drives_a_direction_at_test_speed_and_learning_at_heading_speed():
    m = SomQ(variant(SOMQ, "dir", test_speed=1.0, heading_speed=0.6), seed=0, bounds=BOUNDS)
    assert m._along((1.0, 0.0), 0.0, 0.0, 0.0) == pytest.approx((0.6, 0.6))  # learning
    m._phase = "test"
    assert m._along((1.0, 0.0), 0.0, 0.0, 0.0) == pytest.approx((1.0, 1.0))
    turn = m._along((0.0, 1.0), 0.0, 0.0, 0.0)
    assert turn[1] > turn[0] and turn[0] + turn[1] == pytest.approx(0.0)  # 90 deg off: still a turn in place
    off = SomQ(variant(SOMQ, "dir", test_speed=0.0, heading_speed=0.6), seed=0, bounds=BOUNDS)
    off._phase = "test"
    assert off._along((1.0, 0.0), 0.0, 0.0, 0.0) == pytest.approx((0.6, 0.6))  # 0: the learning speed


@pytest.mark.parametrize("heading, k", [(math.pi / 2, 2), (math.pi, 4)])
def test_random_exploration_labels_each_segment_by_its_direction_of_travel(heading, k):
    # explore = random: whatever a_rand commands, a segment is a sample of the direction it really went
    m = SomQ(variant(SOMQ, "rnd", action_space="heading", weight_d=0.0, proto_actions=DIRECTIONS,
                     explore="random", intra_segment=False), seed=0, bounds=BOUNDS)
    for i in range(60):  # the world moves the robot 4 mm a step along ``heading``
        res = m.act(Percept(0.004 * i * math.cos(heading), 0.004 * i * math.sin(heading), 0.0, 0.2, 0.0, False,
                            5, 5, "learn"))
        assert SOMQ.a_low <= res.action[0] <= SOMQ.a_high  # the performed action is a_rand
    assert m.stored > 1
    assert set(m.seg_cell[:m.stored, 1].tolist()) == {k}


def test_a_goal_relative_direction_turns_with_the_bearing_to_the_goal():
    assert somq_rl.rotate((1.0, 0.0), math.pi / 2) == pytest.approx([0.0, 1.0])
    commands = {}
    for space in ("goal_heading", "heading"):  # heading: the control, the same Wa in the odometry frame
        m = SomQ(variant(SOMQ, space, action_space=space, weight_d=0.0, proto_actions=DIRECTIONS), seed=0,
                 bounds=BOUNDS)
        m.active[0], m._far[0], m.proto_n[0, 0] = True, 0.0, 1  # one neuron at the robot: "toward" (1, 0) tried
        m.weights[0, :4] = [*((np.zeros(2) - m._lo) / m._span), 1.0, 0.0]
        res = m.act(Percept(0.0, 0.0, 0.0, 0.0, 0.2, False, 5, 5, "test"))  # the goal 20 cm to the robot's left
        commands[space] = (res.left, res.right)
    left, right = commands["goal_heading"]
    assert right > left and left + right == 0  # 90 deg off the goal's bearing: a turn in place toward it
    assert commands["heading"][0] == commands["heading"][1] > 0  # control: straight on along +x


def test_a_goal_relative_segment_is_labelled_in_the_goal_frame():
    # explore = random, goal_heading: travel along +x with the goal at +y is "90 deg right of the goal's bearing"
    m = SomQ(variant(SOMQ, "rel", action_space="goal_heading", weight_d=0.0, proto_actions=DIRECTIONS,
                     explore="random", intra_segment=False, learn_goals="task"), seed=0, bounds=BOUNDS)
    for i in range(60):
        m.act(Percept(0.004 * i, 0.0, 0.0, 0.0, 0.25, False, 5, 5, "learn"))
    assert m.stored > 1
    first = m.seg_cell[0, 1]  # from (0, 0) the goal is straight left: the travel is -90 deg from it (index 6)
    assert first == 6 and set(m.seg_cell[:m.stored, 1].tolist()) == {5, 6}  # later the goal falls behind: -135 deg


def test_frontier_values_at_test_bound_the_closed_world_values_from_above():
    base = variant(SOMQ, "closed", explore="utility")
    values = {}
    for frontier in (False, True):
        m = SomQ(variant(base, f"f{frontier}", test_frontier=frontier), seed=3, bounds=BOUNDS)
        _drive(m, (0.2, 0.0), 300)
        m.reset_episode()
        m.act(Percept(0.0, 0.0, 0.0, 0.25, 0.0, False, 5, 5, "test"))
        tried = m.proto_n > 0
        values[frontier] = np.where(tried, m.proto_q, 0.0)
    # untried successors count at their initial utility: the max over more pairs, so no utility falls
    assert (values[True] >= values[False] - 1e-6).all()
    assert (values[True] > values[False] + 1e-3).any()  # and some rise: the option changes the values


def test_heading_optimism_of_a_prototype_that_ends_on_the_goal():
    pos, heading = np.array([[0.02, 0.05]]), np.array([0.0])
    actions = np.array([[[1.0, 1.0]]])  # straight on: 10 steps of 8 mm end at (0.10, 0.05), on the goal
    args = dict(steps=10, metres_per_unit=0.008, wheel_base=0.053, gamma=0.9, step_length=0.01, top_step=0.005,
                step_cost=0.1, goal_reward=10.0, goal_radius=0.02)
    plain = somq_rl.heading_optimism(pos, heading, actions, (0.10, 0.05), shaping=False, **args)
    g = 0.9 ** 10
    assert plain[0, 0] == pytest.approx(-0.1 * (1 - g) / 0.1 + g * 10.0)  # the steps' cost, then the goal
    shaped = somq_rl.heading_optimism(pos, heading, actions, (0.10, 0.05), shaping=True, **args)
    assert shaped[0, 0] - plain[0, 0] == pytest.approx(0.08 / 0.01)  # - Phi(s): the distance in step lengths


@pytest.mark.parametrize("horizon", [1, 0])
def test_a_test_horizon_of_one_sweep_gives_each_pair_its_mean_segment_reward(horizon):
    m = SomQ(variant(SOMQ, f"h{horizon}", test_horizon=horizon), seed=2, bounds=BOUNDS)
    _drive(m, (0.2, 0.0), 300)
    m.reset_episode()
    m.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, False, 5, 5, "test"))  # the test replay for the goal
    t, k = m.stored, m.proto_q.shape[1]
    start_n, nxt = m._assign(m.seg_start[:t]), m._assign(m.seg_end[:t])
    cell = start_n * k + m.seg_cell[:t, 1]
    r, _ = m.relabelled((0.2, 0.0), m.seg_start[:t], m.seg_end[:t], m.seg_steps[:t], m.seg_avoided[:t],
                        at=(start_n, nxt))
    w = np.exp(-m.seg_travel[:t] / SOMQ.trust_length)
    total = np.bincount(cell, weights=w, minlength=m.proto_q.size)
    mean = np.bincount(cell, weights=r * w, minlength=m.proto_q.size) / np.maximum(total, 1e-300)
    tried = total > 0
    one_sweep = np.allclose(m.proto_q.ravel()[tried], mean[tried])
    assert one_sweep is (horizon == 1)  # control (0): converged values bootstrap from their successors


def test_frontier_turns_goal_relative_directions_by_each_neurons_bearing():
    m = SomQ(variant(SOMQ, "fg", action_space="goal_heading", weight_d=0.0, proto_actions=DIRECTIONS, frontier=1.0),
             seed=0, bounds=BOUNDS)
    reach = SOMQ.heading_speed * SOMQ.metres_per_unit * SOMQ.hold_steps  # [m] one held direction
    for i, xy in enumerate(((0.0, 0.0), (0.0, reach))):  # a neuron at the robot, one where "toward" leads
        m.active[i], m._far[i] = True, 0.0
        m.weights[i, :4] = [*((np.array(xy) - m._lo) / m._span), 1.0, 0.0]
    m._pursued = (0.0, 0.2)  # the goal straight along +y
    values = m._novelty_of_untried()
    assert values[0, 0] == pytest.approx(SOMQ.frontier_floor)  # "toward" (1, 0) ends on the second neuron
    assert values[0, 4] == pytest.approx(1.0)  # "away" ends in unmapped space


def test_rotate_turns_vectors_counter_clockwise_and_broadcasts():
    d = np.array([[0.6, 0.8], [1.0, -2.0]])
    angle = np.array([0.3, -1.1])
    z = (d[:, 0] + 1j * d[:, 1]) * np.exp(1j * angle)  # the same rotation as complex numbers
    assert somq_rl.rotate(d, angle) == pytest.approx(np.stack([z.real, z.imag], axis=1))
    assert somq_rl.rotate(d, 0.5).shape == (2, 2)  # one angle for every vector


def test_heading_optimism_of_directions_runs_along_each_direction_then_straight():
    pos, heading = np.array([[0.0, 0.0]]), np.array([0.0])
    directions = np.array([[[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]])  # toward the goal, sideways, away
    args = dict(gamma=0.9, step_length=0.01, top_step=0.005, step_cost=0.1, goal_reward=10.0, goal_radius=0.02,
                shaping=False, directions=True)
    v = somq_rl.heading_optimism(pos, heading, directions, (0.2, 0.0), 4, 0.005, 0.053, **args)
    ends = [0.2 - 0.02, math.hypot(0.2, 0.02), 0.22]  # after 4 steps of 5 mm along each direction
    for k, d in enumerate(ends):
        t = (d - 0.02) / 0.005
        run = 0.9 ** t * 10 - 0.1 * (1 - 0.9 ** t) / 0.1
        assert v[0, k] == pytest.approx(-0.1 * (1 - 0.9 ** 4) / 0.1 + 0.9 ** 4 * run)
    assert v[0, 0] > v[0, 1] > v[0, 2]
    wheels = somq_rl.heading_optimism(pos, heading, directions, (0.2, 0.0), 4, 0.005, 0.053,
                                      **{**args, "directions": False})
    assert not np.allclose(wheels, v)  # control: read as wheel speeds the same numbers mean other motions


def _heading_map(config):
    m = SomQ(config, seed=0, bounds=BOUNDS)
    m.active[:40] = True  # 40 neurons in use, spread over the workspace
    rng = np.random.default_rng(3)
    m.weights[:40, 0:2] = rng.uniform(0.1, 0.9, (40, 2))
    return m


def test_the_shuffle_ablation_permutes_the_optimism_over_the_neurons_in_use():
    base = DEFAULT  # directions of travel, the goal-seeking optimism of a run along each
    assert base.optimism == "heading" and base.action_space == "heading"
    plain = _heading_map(base)._optimism((0.2, 0.0))
    shuffled = _heading_map(variant(base, "hs", reward_ablation="shuffle"))._optimism((0.2, 0.0))
    assert np.array_equal(np.sort(shuffled[:40].ravel()), np.sort(plain[:40].ravel()))  # the same values...
    assert not np.array_equal(shuffled[:40], plain[:40])  # ...on other pairs
    assert np.array_equal(shuffled[40:], plain[40:])  # unused neurons keep theirs
    kept = _heading_map(variant(base, "hk", reward_ablation="shuffle", shuffle_optimism=False))._optimism((0.2, 0.0))
    assert np.array_equal(kept, plain)  # control: the option off leaves the goal prior in the ablation
    zero = _heading_map(variant(base, "hz", reward_ablation="zero"))._optimism((0.2, 0.0))
    assert np.all(zero == 0.0)


def test_the_flat_shuffle_gives_every_pair_in_use_the_mean_of_the_optimism_and_one_row_agrees():
    goal = (0.2, 0.0)
    plain = _heading_map(DEFAULT)._optimism(goal)
    m = _heading_map(variant(DEFAULT, "hf", reward_ablation="shuffle", shuffle_flat=True))
    flat = m._optimism(goal)
    assert np.allclose(flat[:40], plain[:40].mean())  # one value: the mean over the 40 neurons in use
    assert np.array_equal(flat[40:], plain[40:])  # unused neurons keep theirs
    for j in (0, 17, 39, 42):
        assert np.array_equal(m._optimism(goal, j), flat[j]), j
    permuted = _heading_map(variant(DEFAULT, "hs", reward_ablation="shuffle"))._optimism(goal)
    assert np.unique(permuted[:40]).size > 1  # control: the plain shuffle keeps the values' spread


def test_one_row_of_the_shuffled_optimism_is_the_row_of_the_whole_permuted_table():
    """The shuffle ablation's optimism of one neuron (what each learning decision asks for) is computed from the
    pairs the permutation moves into that row; it must equal that row of the permuted table of every neuron,
    sensed walls included."""
    goal = (0.2, 0.0)
    m = _heading_map(variant(DEFAULT, "hs", reward_ablation="shuffle"))
    m.freespace.sense(0.05, 0.0, 0.0, (0, 0, 600, 600, 0, 0, 0, 0))
    m.freespace.commit()
    whole = m._optimism_rows(goal, None)  # every row: the permuted table
    plain = m._optimism_rows(goal, np.arange(m.config.size))  # rows asked for by index: the neurons' own values
    moved = 0
    for j in range(45):  # 40 neurons in use, then 5 unused ones (not permuted)
        assert np.array_equal(m._optimism(goal, j), whole[j]), j
        moved += not np.array_equal(whole[j], plain[j])
    assert moved >= 35  # control: the rows really are permuted ones, not the neurons' own values


def test_the_default_drives_along_the_direction_of_the_best_tried_prototype_of_the_probed_neuron():
    m = SomQ(DEFAULT, seed=3, bounds=BOUNDS)
    assert isinstance(m, SomQTD) and DEFAULT.selection == "probe" and DEFAULT.action_space == "heading"
    _drive(m, (0.2, 0.0), 400)
    pose = (0.05, 0.02, 1.0)
    res = m.act(Percept(*pose, 0.2, 0.0, False, 5, 5, "test"))
    j = m.probe(*pose)
    assert res.winner == j >= 0
    k = int(np.argmax(np.where(m.proto_n[j] > 0, m.proto_q[j], -np.inf) + m._tie[j]))
    direction = m.proto_a[j, k]
    assert np.hypot(*direction) == pytest.approx(1.0)  # Wa is a unit direction of travel
    want = m._along(direction, *pose)  # turned toward it and driven along it
    assert res.action == pytest.approx(want)
    assert (res.left, res.right) == (m._wheel(want[0]), m._wheel(want[1]))
    other = m.proto_a[j, (k + 4) % 8]  # control: the opposite direction gives other wheel speeds
    assert not np.allclose(m._along(other, *pose), want)
    near = m.act(Percept(*pose, 0.2, 0.0, True, -3, 4, "test"))
    assert near.avoiding and (near.left, near.right) == (-3, 4)  # Braitenberg avoidance when near


def test_the_default_ablations_differ_from_the_default_only_in_the_reward():
    for name, mode in (("somq-shuffled", "shuffle"), ("somq-zero", "zero")):
        assert CONFIGS[name] == variant(DEFAULT, name, reward_ablation=mode)


def _untried_choice(m, pose, goal):
    """(neuron, prototype) the default's test step picks when untried prototypes count at their optimism."""
    j = m.probe(*pose)
    values = np.where(m.proto_n[j] > 0, m.proto_q[j], m._optimism(goal, j))
    return j, int(np.argmax(values + m._tie[j]))


def test_a_goal_off_the_map_lets_untried_directions_count_at_their_optimistic_value_at_test():
    assert DEFAULT.test_untried == 2.0
    pose, far, mapped = (0.05, 0.02, 1.0), (-0.25, 0.25), (0.2, 0.0)
    m = SomQ(DEFAULT, seed=3, bounds=BOUNDS)
    _drive(m, mapped, 400)
    experienced = m.weights[m.proto_n.sum(axis=1) > 0][:, 0:2] * m._span + m._lo
    gaps = {g: np.hypot(*(experienced - g).T).min() for g in (far, mapped)}
    assert gaps[far] > 2 * DEFAULT.grow_radius >= gaps[mapped]  # off the map / on it
    res = m.act(Percept(*pose, *far, False, 5, 5, "test"))
    j, k = _untried_choice(m, pose, far)
    assert res.winner == j and m.proto_n[j, k] == 0  # an untried direction wins on its optimistic value...
    assert res.action == pytest.approx(m._along(m.proto_a[j, k], *pose))
    tried_only = SomQ(variant(DEFAULT, "t0", test_untried=0.0), seed=3, bounds=BOUNDS)  # control: the option off
    _drive(tried_only, mapped, 400)
    off = tried_only.act(Percept(*pose, *far, False, 5, 5, "test"))
    best = int(np.argmax(np.where(tried_only.proto_n[j] > 0, tried_only.proto_q[j], -np.inf) + tried_only._tie[j]))
    assert tried_only.proto_n[j, best] > 0 and off.action == pytest.approx(tried_only._along(tried_only.proto_a[j, best], *pose))
    assert not np.allclose(off.action, res.action)
    on_map = m.act(Percept(*pose, *mapped, False, 5, 5, "test"))  # a goal on the map: tried directions only
    j2 = m.probe(*pose)
    k2 = int(np.argmax(np.where(m.proto_n[j2] > 0, m.proto_q[j2], -np.inf) + m._tie[j2]))
    assert on_map.action == pytest.approx(m._along(m.proto_a[j2, k2], *pose))


def _tested_at_an_unreached_goal(*learners, pose=(0.05, 0.02, 1.0)) -> tuple[float, float]:
    """A goal on the first learner's map (an experienced neuron within 2 recruitment radii) that no stored segment
    ended at; each learner takes one test step toward it from ``pose``. Returns the goal."""
    first = learners[0]
    experienced = first.weights[first.proto_n.sum(axis=1) > 0][:, 0:2] * first._span + first._lo
    ends = first.seg_end[:first.stored, :2]
    goal = next((float(x), float(y)) for x in np.arange(-0.25, 0.26, 0.01) for y in np.arange(-0.25, 0.26, 0.01)
                if np.hypot(*(experienced - (x, y)).T).min() <= 2 * DEFAULT.grow_radius
                and np.hypot(*(ends - (x, y)).T).min() > DEFAULT.goal_radius)
    for learner in learners:
        learner.reset_episode()
        learner.act(Percept(*pose, *goal, False, 5, 5, "test"))
    return goal


@pytest.mark.parametrize("test_td", [False, True])
def test_untried_replay_lets_the_optimism_into_the_test_replay_for_a_goal_no_segment_reached(test_td):
    """untried_replay: for a test goal the learning never pursued nor reached, the replay's successors' max takes
    the untried directions at their optimism too (R-max), so the tried ones are worth at least as much as without,
    and some more; a goal the learning pursued is replayed without the optimism, the same either way. The test_td
    path takes its replay from the same rule (``_test_optimistic``)."""
    config = variant(DEFAULT, "td", test_td=True) if test_td else DEFAULT
    assert config.untried_replay and config.untried_unreached
    on = SomQ(config, seed=3, bounds=BOUNDS)
    off = SomQ(variant(config, "plain", untried_replay=False), seed=3, bounds=BOUNDS)
    for learner in (on, off):
        _drive(learner, (0.2, 0.0), 400)
    goal = _tested_at_an_unreached_goal(on, off)
    pose = (0.05, 0.02, 1.0)
    assert on._values_for == (goal, True) and off._values_for == (goal, False)
    tried = on.proto_n > 0
    gain = on.proto_q[tried] - off.proto_q[tried]
    assert np.all(gain > -1e-3) and np.any(gain > 1.0)
    for learner in (on, off):  # control: the task goal, pursued in learning
        learner.reset_episode()
        learner.act(Percept(*pose, 0.2, 0.0, False, 5, 5, "test"))
    assert on._values_for == ((0.2, 0.0), False)
    # the same fixed point (the replays start from different utilities: equal to the replay's tolerance)
    assert np.allclose(on.proto_q[on.proto_n > 0], off.proto_q[off.proto_n > 0], atol=0.1)


def test_a_goal_no_segment_reached_lets_untried_directions_count_at_their_optimistic_value_at_test():
    """untried_unreached: a goal on the map (an experienced neuron within 2 recruitment radii) that the learning
    never pursued and no stored segment ended within goal_radius of has no terminal sample, so its relabelled
    utilities cannot rank a route to it; untried directions then count at their optimistic value, as for a goal
    off the map. A goal the learning pursued keeps the tried directions only (its exploration already tried what
    its optimism proposed)."""
    on = variant(DEFAULT, "unreached", untried_unreached=True, untried_replay=False)  # the act alone (the replay's
    off = variant(DEFAULT, "reached_only", untried_unreached=False, untried_replay=False)  # part: the next test)
    m, control = SomQ(on, seed=3, bounds=BOUNDS), SomQ(off, seed=3, bounds=BOUNDS)
    for learner in (m, control):
        _drive(learner, (0.2, 0.0), 400)
    assert np.array_equal(m.seg_end, control.seg_end)  # a test-only option: the same learning
    experienced = m.weights[m.proto_n.sum(axis=1) > 0][:, 0:2] * m._span + m._lo
    ends = m.seg_end[:m.stored, :2]
    pose = (0.05, 0.02, 1.0)
    candidates = [(float(x), float(y)) for x in np.arange(-0.25, 0.26, 0.01) for y in np.arange(-0.25, 0.26, 0.01)]
    goal = None
    for g in candidates:  # on the map, never reached, and the option changes the choice from the pose
        if (np.hypot(*(experienced - g).T).min() <= 2 * DEFAULT.grow_radius
                and np.hypot(*(ends - g).T).min() > DEFAULT.goal_radius):
            j, k = _untried_choice(m, pose, g) if m.probe(*pose) >= 0 else (-1, -1)
            if j >= 0 and m.proto_n[j, k] == 0:
                goal = g
                break
    assert goal is not None
    res = m.act(Percept(*pose, *goal, False, 5, 5, "test"))
    j, k = _untried_choice(m, pose, goal)
    assert res.winner == j and m.proto_n[j, k] == 0  # an untried direction wins on its optimistic value
    assert res.action == pytest.approx(m._along(m.proto_a[j, k], *pose))
    tried = control.act(Percept(*pose, *goal, False, 5, 5, "test"))  # control: the option off, tried ones only
    best = int(np.argmax(np.where(control.proto_n[j] > 0, control.proto_q[j], -np.inf) + control._tie[j]))
    assert control.proto_n[j, best] > 0 and tried.action == pytest.approx(control._along(control.proto_a[j, best], *pose))
    assert not np.allclose(tried.action, res.action)
    assert np.hypot(*(ends - (0.2, 0.0)).T).min() <= DEFAULT.goal_radius
    reached = m.act(Percept(*pose, 0.2, 0.0, False, 5, 5, "test"))  # the learned goal was reached: tried only
    j2 = m.probe(*pose)
    k2 = int(np.argmax(np.where(m.proto_n[j2] > 0, m.proto_q[j2], -np.inf) + m._tie[j2]))
    assert reached.action == pytest.approx(m._along(m.proto_a[j2, k2], *pose))
    m.act(Percept(*pose, *goal, False, 5, 5, "test"))
    assert m._goal_unmapped() and not m.was_pursued(goal)
    m.act(Percept(*pose, *goal, False, 5, 5, "learn"))  # now pursued in learning: its optimism was put to the test
    m.act(Percept(*pose, *goal, False, 5, 5, "test"))
    assert m.was_pursued(goal) and not m._goal_unmapped()  # so tried directions only, as for the learned goal


def test_sensed_walls_lower_the_optimism_of_directions_through_them_in_learning_only():
    """freespace: the IR readings the learner is given block cells; an untried direction toward the goal
    through a sensed wall is worth less than before, one along the wall is not; at test the map is not used."""
    assert DEFAULT.freespace  # the default uses it (docs/algorithm.md 10.0)
    goal = (0.2, 0.0)
    m, plain = SomQ(DEFAULT, seed=3, bounds=BOUNDS), SomQ(variant(DEFAULT, "straight", freespace=False), seed=3,
                                                           bounds=BOUNDS)
    for learner in (m, plain):
        learner.act(Percept(0.0, 0.0, 0.0, *goal, False, 5, 5, "learn"))  # a neuron at the origin, nothing sensed
    j = m.nearest(0.0, 0.0, 0.0)
    row = np.array([j])
    assert m._optimism_rows(goal, row) == pytest.approx(plain._optimism_rows(goal, row))  # control: no wall yet
    east = int(np.argmax(m.proto_a[j] @ np.array([1.0, 0.0])))
    north = int(np.argmax(m.proto_a[j] @ np.array([0.0, 1.0])))
    for y in np.arange(-0.2, 0.2001, 0.01):  # a wall at x = 0.1 between the neuron and the goal
        m.act(Percept(0.05, float(y), 0.0, *goal, False, 5, 5, "learn", (0, 0, 600, 600, 0, 0, 0, 0)))
    m.freespace.commit()
    with_wall, without = m._optimism_rows(goal, row)[0], plain._optimism_rows(goal, row)[0]
    assert with_wall[east] < without[east] - 1.0  # through the wall: no longer the straight run
    assert with_wall[north] < without[north]  # every way now goes round...
    assert with_wall[north] - with_wall[east] > without[north] - without[east]  # ...but along it is now the better
    m._phase = plain._phase = "test"  # at test no path search: the straight-line optimism (test_untried uses it)
    assert m._optimism_rows(goal, row)[0] == pytest.approx(plain._optimism_rows(goal, row)[0])


def test_a_kept_optimism_row_is_the_one_computed_again_and_sensed_walls_renew_it():
    """The last single-neuron optimism is kept (a segment's end and the next one's start ask for it in one step);
    whatever it reads changes, it is computed again: here walls sensed in front of the neuron, first only marked
    (the runs stop at them), then committed (the distances go round them). The controls: each wall changed the
    value, so a kept stale one would be seen."""
    goal = (0.2, 0.0)
    m = SomQ(DEFAULT, seed=3, bounds=BOUNDS)
    m.act(Percept(0.0, 0.0, 0.0, *goal, False, 5, 5, "learn"))  # a neuron at the origin, nothing sensed
    j = m.nearest(0.0, 0.0, 0.0)
    fresh = lambda: m._optimism_rows(goal, np.array([j]))[0]  # noqa: E731
    first = m._optimism_row(goal, j)
    assert np.array_equal(m._optimism_row(goal, j), first) and np.array_equal(first, fresh())
    seen = [first]
    for commit, heading in ((True, 0.0), (False, math.pi / 2)):  # east of the neuron, committed; north, marked only
        for t in np.arange(-0.1, 0.1001, 0.01):  # a wall 5 cm from the neuron, sensed 2 cm from it
            x, y = (0.02, float(t)) if heading == 0.0 else (float(t), 0.02)
            m.freespace.sense(x, y, heading, (0, 0, 600, 600, 0, 0, 0, 0))
        if commit:
            m.freespace.commit()
        now = m._optimism_row(goal, j)
        assert np.array_equal(now, fresh()) and not np.array_equal(now, seen[-1])
        seen.append(now)


@pytest.mark.parametrize("option, ablation, want", [(True, "none", "toward"), (False, "none", "away"),
                                                     (True, "shuffle", "away"), (True, "zero", "away")])
def test_the_probe_compares_returns_not_shaped_utilities_with_probe_return(option, ablation, want):
    """Shaping lowers every utility of a state by its potential, so a neuron far from the goal has the larger
    shaped Wq at the same return. probe_return adds the potential back; an ablation keeps Wq (the potential is
    part of the reward it corrupts)."""
    from khepera.services.somq.map import P, Q
    goal = (0.2, 0.0)
    m = SomQ(variant(DEFAULT, "pr", probe_return=option, freespace_probe=False, reward_ablation=ablation),
             seed=3, bounds=BOUNDS)
    m.act(Percept(0.0, 0.0, 0.0, *goal, False, 5, 5, "learn"))
    m.proto_n[:] = 0
    neurons = {"toward": (1, (0.05, 0.0), 40.0), "away": (2, (-0.05, 0.0), 60.0)}  # equally near the robot
    for j, pos, q in neurons.values():
        m.weights[j, P] = (np.array(pos) - m._lo) / m._span
        m.weights[j, Q] = q
        m.active[j], m._far[j] = True, 0.0
        m.proto_n[j, 0] = 1
    # returns: 40 - 0.15 / 0.004 = 2.5 toward the goal, 60 - 0.25 / 0.004 = -2.5 away from it
    assert m.probe(0.0, 0.0, 0.0) == neurons[want][0]


@pytest.mark.parametrize("filtered", [True, False])
def test_the_probe_skips_a_neuron_behind_a_sensed_wall_with_freespace_probe(filtered):
    from khepera.services.somq.map import P, Q
    m = SomQ(variant(DEFAULT, "fsp", freespace=True, freespace_probe=filtered), seed=3, bounds=BOUNDS)
    m.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, False, 5, 5, "learn"))
    m.proto_n[:] = 0
    near, behind = 1, 2
    for j, pos, q in ((near, (0.0, 0.07), 0.0), (behind, (0.07, 0.0), 1.0)):  # equally near; behind has the utility
        m.weights[j, P] = (np.array(pos) - m._lo) / m._span
        m.weights[j, Q] = q
        m.active[j], m._far[j] = True, 0.0  # as a recruitment leaves it
        m.proto_n[j, 0] = 1
    assert m.probe(0.0, 0.0, 0.0) == behind  # nothing sensed yet: the higher utility wins
    for y in np.arange(-0.1, 0.1001, 0.01):  # a wall at x = 0.045, between the robot and ``behind``
        m.freespace.sense(0.045 - 0.02 - 0.0245, float(y), 0.0, (0, 0, 450, 450, 0, 0, 0, 0))
    m.freespace.commit()
    assert m.probe(0.0, 0.0, 0.0) == (near if filtered else behind)
    from khepera.services.somq.config import decides
    assert ("no sensed wall hides" in decides(m.config)) == filtered  # the demo's summary names the rule


@pytest.mark.parametrize("patience", [0, 40])
def test_home_patience_gives_the_start_up_for_the_goal_after_that_many_steps(patience):
    """task_home: after the goal, the start is pursued; with home_patience the learner turns back to the goal
    once it has pursued the start that long without reaching it (at the next segment boundary), never before."""
    goal = (0.2, 0.0)
    m = SomQ(variant(DEFAULT, "hp", learn_goals="task_home", home_patience=patience), seed=3, bounds=BOUNDS)
    m.act(Percept(0.0, 0.0, 0.0, *goal, False, 5, 5, "learn"))
    m._switch_goal()  # as when the goal is reached: the start is pursued now
    assert m._pursued == m._home
    switched = None
    for step in range(1, 200):
        m.act(Percept(0.1, 0.1, 0.0, *goal, False, 5, 5, "learn"))  # stays away from the start
        if m._pursued != m._home:
            switched = step
            break
    if patience == 0:
        assert switched is None
    else:
        assert switched is not None and patience < switched <= patience + DEFAULT.hold_steps + 1
        assert m._pursued == goal


def test_a_stall_beats_a_long_avoided_route_at_the_learning_discount_but_not_at_the_test_one():
    """Why the test phase replays with ``test_gamma``: at neuron 0 one direction is a turn the avoidance cuts short
    (a 1-step self-transition, no motion), the other the way out, ten 30-step segments with 20 steps under the
    avoidance each, the last at the goal. At the learning phase's 0.995 staying put (-100, the loop's fixed point)
    is worth more than the way out; at the test's 0.9995 the way out wins."""
    n = 11  # neuron 0 .. 9 along the route, 10 the goal's
    cell = np.array([0 * 2 + 0] + [i * 2 + 1 for i in range(10)])  # (neuron, prototype): 0 = the stall, 1 = onward
    nxt = np.array([0] + list(range(1, 11)))
    steps = np.array([1] + [30] * 10)
    avoided = np.array([0] + [20] * 10)
    done = np.array([False] * 10 + [True])
    origin = np.zeros((11, 3))
    best = {}
    for gamma in (DEFAULT.gamma, DEFAULT.test_gamma):
        args = dict(gamma=gamma, step_length=DEFAULT.step_length, step_cost=DEFAULT.step_cost,
                    avoid_cost=DEFAULT.avoid_cost, goal_reward=DEFAULT.goal_reward, goal_radius=DEFAULT.goal_radius)
        ends = origin.copy()
        ends[-1, :2] = (0.5, 0.0)  # the last segment ends at the goal; the others' poses do not matter unshaped
        r, _ = somq_rl.segment_rewards(origin, ends, steps, avoided, (0.5, 0.0), shaping=False, **args)
        q, _ = somq_rl.replay(np.zeros((n, 2)), cell, nxt, r, done, steps, gamma, None, 20000, 1e-9)
        best[gamma] = int(np.argmax(q[0]))
        g30 = gamma ** 30
        seg = -DEFAULT.step_cost * (1 - g30) / (1 - gamma) - DEFAULT.avoid_cost * 20 * g30
        route = seg * (1 - g30 ** 10) / (1 - g30) + g30 ** 10 * DEFAULT.goal_reward
        assert q[0, 1] == pytest.approx(route, rel=1e-6)  # the way out: its discounted costs and the goal
        loop = -DEFAULT.step_cost / (1 - gamma)  # staying put for ever
        stall = loop if loop > route else -DEFAULT.step_cost + gamma * route  # one step, then the best again
        assert q[0, 0] == pytest.approx(stall, rel=1e-6)
    assert DEFAULT.test_gamma > DEFAULT.gamma
    assert best == {DEFAULT.gamma: 0, DEFAULT.test_gamma: 1}


def test_test_gamma_discounts_the_test_goals_replay_only():
    """The same learning with and without ``test_gamma`` (identical utilities, the option is not used in learning);
    at test the default's utilities are the replay at ``test_gamma``, the control's at ``gamma``."""
    goal = (0.2, 0.0)
    m = SomQ(DEFAULT, seed=3, bounds=BOUNDS)
    control = SomQ(variant(DEFAULT, "learning-gamma", test_gamma=0.0), seed=3, bounds=BOUNDS)
    for learner in (m, control):
        _drive(learner, goal, 300)
    assert np.array_equal(m.proto_q, control.proto_q) and np.array_equal(m.proto_n, control.proto_n)
    long = copy.deepcopy(control)
    long.config = dataclasses.replace(control.config, gamma=DEFAULT.test_gamma)  # what the default's test replays
    for learner in (m, control, long):
        learner.act(Percept(0.05, 0.02, 1.0, *goal, False, 5, 5, "test"))
    tried = m.proto_n > 0
    assert np.allclose(m.proto_q[tried], long.proto_q[tried])
    assert not np.allclose(m.proto_q[tried], control.proto_q[tried])  # control: at gamma the values differ


def test_skip_inside_leaves_the_segments_that_start_in_the_goal_circle_out_of_that_goals_replay():
    """A segment that starts within goal_radius of the replayed goal is no decision for it: the pairs count only
    the others. The shuffle ablation leaves out as many, but permuted; the zero ablation none."""
    learners = {name: SomQ(variant(DEFAULT, name, **kw), seed=3, bounds=BOUNDS) for name, kw in (
        ("skip", dict(skip_inside=True)), ("shuffled", dict(skip_inside=True, reward_ablation="shuffle")),
        ("zero", dict(skip_inside=True, reward_ablation="zero")))}
    for m in learners.values():
        _drive(m, (0.2, 0.0), 300)
    m = learners["skip"]
    t = m.stored
    goal = tuple(m.seg_start[t // 2, :2])  # a goal where a stored segment starts
    starts = m.seg_start[:t]
    inside = np.hypot(starts[:, 0] - goal[0], starts[:, 1] - goal[1]) <= DEFAULT.goal_radius
    assert 0 < inside.sum() < t
    cells = m._assign(starts) * m.proto_q.shape[1] + m.seg_cell[:t, 1]
    counts = {name: np.bincount(cells[keep], minlength=m.proto_q.size).reshape(m.proto_q.shape)
              for name, keep in (("skip", ~inside), ("keep", np.ones(t, dtype=bool)))}
    m.replay_for(goal, optimistic=False)
    assert np.array_equal(m.proto_n, counts["skip"])
    keep = copy.deepcopy(m)  # the control: the same stored segments, replayed without the option
    keep.config = dataclasses.replace(m.config, skip_inside=False)
    keep.replay_for(goal, optimistic=False)
    assert np.array_equal(keep.proto_n, counts["keep"]) and not np.array_equal(keep.proto_n, m.proto_n)
    assert np.array_equal(m._inside_goal(starts, goal), inside)
    shuffled = learners["shuffled"]._inside_goal(starts, goal)
    assert shuffled.sum() == inside.sum() and not np.array_equal(shuffled, inside)
    assert not learners["zero"]._inside_goal(starts, goal).any()
