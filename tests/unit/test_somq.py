"""SOM-Q learner core: the paper's formulas, phases, map files."""

import math
import os

import numpy as np
import pytest

from khepera.services.somq import plan as somq_plan
from khepera.services.somq.map import CONFIGS, GRAPH, PAPER, MapFileError, SomQ, SomQConfig, variant
from khepera.services.somq.policy import Percept

BOUNDS = (0.0, 0.0, 0.3, 0.3)  # [m]


def learner(config=PAPER, seed=1):
    return SomQ(config, seed=seed, bounds=BOUNDS)


def test_winner_is_the_minimum_of_the_paper_distance():
    m = learner()
    probe = m.situation(0.1, 0.2, 0.5, 0.25, 0.25)
    w = m.weights
    d = ((probe[0:2] - w[:, 0:2]) ** 2).sum(1) + ((probe[2:4] - w[:, 2:4]) ** 2).sum(1) \
        + ((probe[4:6] - w[:, 4:6]) ** 2).sum(1) + (1.0 - w[:, 8]) ** 2
    assert np.allclose(m.distances(probe), d)
    assert m.winner(probe) == int(np.argmin(d))
    w[17, :6], w[17, 8] = probe[:6], 1.0  # a perfect match, whatever its action
    assert m.winner(probe) == 17


def test_situation_scaling():
    m = learner()
    s = m.situation(0.15, 0.03, math.pi / 2, 0.3, 0.0)
    assert np.allclose(s, [0.5, 0.1, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0], atol=1e-12)


def _transition(m, near_first=True):
    """One learning transition with a known action: the avoidance action (3, 5) -> a = (0.3, 0.5)."""
    first = m.act(Percept(0.10, 0.10, 0.0, 0.25, 0.25, near_first, 3, 5, "learn"))
    return first


def test_kohonen_and_q_update_of_winner_and_neighbours():
    m = learner()
    first = _transition(m)
    j = first.winner
    s1 = m.situation(0.10, 0.10, 0.0, 0.25, 0.25)
    s2 = m.situation(0.11, 0.10, 0.0, 0.25, 0.25)
    before = m.weights.copy()
    k = m.winner(s2)
    x = s1.copy()
    x[6:8] = (0.3, 0.5)
    r = m.reward(s1, s2)
    m.act(Percept(0.11, 0.10, 0.0, 0.25, 0.25, False, 0, 0, "learn"))
    rows, cols = divmod(j, 16)
    nb = [rr * 16 + cc for rr, cc in ((rows - 1, cols), (rows + 1, cols), (rows, cols - 1), (rows, cols + 1))
          if 0 <= rr < 16 and 0 <= cc < 16]
    assert np.allclose(m.weights[j, :8], before[j, :8] + 0.34 * (x[:8] - before[j, :8]))
    for n in nb:
        assert np.allclose(m.weights[n, :8], before[n, :8] + 0.30 * (x[:8] - before[n, :8]))
    q_next = before[k, 8]
    for n in [j] + nb:
        assert m.weights[n, 8] == pytest.approx(before[n, 8] + 0.6 * (r + 0.4 * q_next - before[n, 8]))
    others = sorted(set(range(256)) - set([j] + nb))
    assert np.array_equal(m.weights[others], before[others])


def test_reward_sign_with_threshold_in_mm():
    m = learner()
    s = m.situation(0.10, 0.10, 0.0, 0.25, 0.25)
    away = m.situation(0.10 - 0.00003, 0.10, 0.0, 0.25, 0.25)  # Manhattan distance grows by 0.03 mm
    slightly = m.situation(0.10 - 0.00001, 0.10, 0.0, 0.25, 0.25)  # grows by 0.01 mm
    towards = m.situation(0.101, 0.10, 0.0, 0.25, 0.25)
    assert m.reward(s, away) == -1.0
    assert m.reward(s, slightly) == 1.0
    assert m.reward(s, towards) == 1.0
    assert m.reward(s, s) == 1.0  # standing still is not moving away


def test_reward_threshold_units():
    normalised = learner(variant(PAPER, "n", threshold_unit="normalised"))
    s = normalised.situation(0.10, 0.10, 0.0, 0.25, 0.25)
    away = normalised.situation(0.095, 0.10, 0.0, 0.25, 0.25)  # 5 mm = 0.0167 of the 0.3 m side
    assert normalised.reward(s, away) == 1.0
    metres = learner(variant(PAPER, "m", threshold_unit="m"))
    assert metres.reward(s, metres.situation(0.07, 0.10, 0.0, 0.25, 0.25)) == -1.0  # 3 cm further


def test_learning_actions_in_the_paper_range_and_avoidance_near_obstacles():
    m = learner()
    rng = np.random.default_rng(3)
    for _ in range(300):
        x, y = rng.uniform(0.05, 0.25, 2)
        res = m.act(Percept(x, y, rng.uniform(-3, 3), 0.25, 0.25, False, 9, 9, "learn"))
        assert -0.2 <= res.action[0] <= 0.6 and -0.2 <= res.action[1] <= 0.6
        assert -2 <= res.left <= 6 and -2 <= res.right <= 6
        assert not res.avoiding
    res = m.act(Percept(0.1, 0.1, 0.0, 0.25, 0.25, True, -7, 4, "learn"))
    assert res.avoiding and res.action == (-0.7, 0.4) and (res.left, res.right) == (-7, 4)


def test_test_phase_uses_wa_and_does_not_learn():
    m = learner()
    probe = m.situation(0.1, 0.2, 0.5, 0.25, 0.25)
    m.weights[42, :6], m.weights[42, 6:8], m.weights[42, 8] = probe[:6], (0.45, -0.15), 1.0
    before = m.weights.copy()
    res = m.act(Percept(0.1, 0.2, 0.5, 0.25, 0.25, True, -5, 5, "test"))  # near, but the paper's test phase is Wa
    assert res.winner == 42 and res.action == (0.45, -0.15) and (res.left, res.right) == (4, -2)
    assert not res.avoiding and res.q == 1.0
    m.act(Percept(0.12, 0.2, 0.5, 0.25, 0.25, False, 0, 0, "test"))
    assert np.array_equal(m.weights, before)


def test_discounted_return_and_reset():
    m = learner()
    first = m.act(Percept(0.1, 0.1, 0.0, 0.25, 0.25, True, 5, 5, "learn"))
    assert first.reward == 0.0 and first.discounted_return == 0.0
    second = m.act(Percept(0.11, 0.1, 0.0, 0.25, 0.25, True, 5, 5, "learn"))  # closer: +1
    third = m.act(Percept(0.12, 0.1, 0.0, 0.25, 0.25, True, 5, 5, "learn"))
    assert second.discounted_return == 1.0 and third.discounted_return == pytest.approx(1.4)
    m.reset_episode()
    assert m.act(Percept(0.2, 0.1, 0.0, 0.25, 0.25, True, 5, 5, "learn")).reward == 0.0


def test_wheels_clamped():
    m = learner(variant(PAPER, "wide", a_low=-2.0, a_high=2.0))
    for _ in range(50):
        res = m.act(Percept(0.1, 0.1, 0.0, 0.25, 0.25, False, 0, 0, "learn"))
        assert -10 <= res.left <= 10 and -10 <= res.right <= 10


def test_save_load_round_trip(tmp_path):
    m = learner(GRAPH, seed=5)
    for i in range(200):
        m.act(Percept(0.05 + 0.001 * i, 0.1 + 0.0005 * i, 0.3, 0.25, 0.25, i % 7 == 0, 2, 6, "learn"))
    path = tmp_path / "map.npz"
    m.save(path)
    assert sorted(os.listdir(tmp_path)) == ["map.npz"]  # no temporary file left behind
    back = SomQ.load(path)
    assert back.config == GRAPH and back.bounds == BOUNDS
    for key in ("weights", "visits", "near_hits", "links", "active"):
        assert np.array_equal(getattr(back, key), getattr(m, key)), key
    m.reset_episode()
    a = m.act(Percept(0.1, 0.1, 0.0, 0.25, 0.25, False, 5, 5, "learn"))
    b = back.act(Percept(0.1, 0.1, 0.0, 0.25, 0.25, False, 5, 5, "learn"))
    assert a == b  # same rng state, same map


def test_corrupt_file_refused(tmp_path):
    path = tmp_path / "map.npz"
    learner().save(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(MapFileError, match="unreadable"):
        SomQ.load(path)
    path.write_bytes(b"not a map at all")
    with pytest.raises(MapFileError):
        SomQ.load(path)
    with pytest.raises(MapFileError):
        SomQ.load(tmp_path / "missing.npz")


def test_config_mismatch_refused(tmp_path):
    path = tmp_path / "map.npz"
    learner(PAPER).save(path)
    with pytest.raises(MapFileError, match="fingerprint"):
        SomQ.load(path, config=GRAPH)
    assert SomQ.load(path, config=PAPER).config == PAPER


def test_bad_arrays_refused_before_anything_is_used(tmp_path):
    m = learner()
    m.weights[3, 2] = np.nan
    path = tmp_path / "map.npz"
    m.save(path)
    with pytest.raises(MapFileError, match="NaN"):
        SomQ.load(path)
    m = learner()
    m.links = np.zeros((4, 4), dtype=np.int32)
    m.save(path)
    with pytest.raises(MapFileError, match="shape"):
        SomQ.load(path)


def test_fingerprint_stable_and_sensitive():
    assert PAPER.fingerprint() == SomQConfig().fingerprint()
    assert PAPER.fingerprint() == variant(PAPER, "paper").fingerprint()
    assert PAPER.fingerprint() != variant(PAPER, "paper", eta_winner=0.3).fingerprint()
    assert len({c.fingerprint() for c in CONFIGS.values()}) == len(CONFIGS)
    assert len(PAPER.fingerprint()) == 16 and int(PAPER.fingerprint(), 16) >= 0


def test_config_validation():
    with pytest.raises(ValueError, match="neighbourhood"):
        SomQConfig(neighbourhood="hexagonal")
    with pytest.raises(ValueError):
        SomQ(PAPER, bounds=(0, 0, 0, 1))
    with pytest.raises(ValueError, match="phase"):
        learner().act(Percept(0, 0, 0, 0, 0, False, 0, 0, "play"))


def test_growing_map_recruits_only_where_the_robot_was():
    m = learner(GRAPH)
    assert not m.active.any()
    for i in range(100):
        m.act(Percept(0.05 + 0.002 * i, 0.1, 0.0, 0.25, 0.25, False, 5, 5, "learn"))
    n = int(m.active.sum())
    assert 8 <= n <= 12  # 20 cm travelled, one neuron per 2 cm
    pos = m.metres(m.weights[m.active][:, 0:2])
    assert np.allclose(pos[:, 1], 0.1) and pos[:, 0].min() >= 0.05 and pos[:, 0].max() <= 0.25
    assert (m.links > 0).sum() >= n - 1  # consecutive neurons are linked


def test_replay_costs_follow_the_links():
    pos = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]])
    links = np.zeros((4, 4), dtype=int)
    links[0, 1] = links[1, 2] = links[2, 3] = 1  # a U: 0 -> 1 -> 2 -> 3, no edge 0 - 3
    active = np.ones(4, dtype=bool)
    cost, succ = somq_plan.plan_costs(pos, links, active, np.zeros(4), (0.0, 0.1), goal_radius=0.01,
                                      unknown_factor=10.0, near_penalty=0.0)
    assert cost == pytest.approx([0.3, 0.2, 0.1, 0.0])
    assert list(succ) == [1, 2, 3, -1]


def test_graph_test_phase_steers_along_the_route():
    m = learner(GRAPH)
    for i in range(60):
        m.act(Percept(0.05 + 0.003 * i, 0.1, 0.0, 0.25, 0.1, False, 5, 5, "learn"))
    m.reset_episode()
    res = m.act(Percept(0.05, 0.1, 0.0, 0.25, 0.1, False, 5, 5, "test"))
    assert res.action[0] > 0.3 and res.action[1] > 0.3 and res.q > 0  # straight on, towards the goal


def test_learner_step_benchmark_structure():
    from khepera.tools.perf.learner_step import learner_step_benchmark
    out = learner_step_benchmark(steps=30)
    assert out["ours_act_us"] > 0 and out["ours_core_us"] > 0
    try:
        import minisom  # noqa: F401
    except ImportError:
        assert out["minisom_us"] is None and out["ratio_core_vs_minisom"] is None
    else:
        assert out["minisom_us"] > 0 and out["ratio_core_vs_minisom"] > 0
