"""The learner step's fast winner search and update give the straightforward formulas' values, bit for bit.

The references are written out here as the learner computed them before (broadcast subtraction, ``@``,
``+=`` on fancy-indexed rows): the fast code must give the same distances and weights, and so the same
winner, ties included.
"""

import math

import numpy as np
import pytest

from khepera.services.somq.map import CONFIGS, PAPER, SomQ, variant
from khepera.services.somq.winner_search import WinnerSearch

BOUNDS = (0.0, 0.0, 0.3, 0.3)
VARIANTS = [PAPER, CONFIGS["graph"], variant(PAPER, "nq", weight_q=0.0), variant(PAPER, "pd", weight_g=0.0, weight_q=0.0),
            variant(PAPER, "dg", weight_p=0.0), variant(PAPER, "w", weight_p=2.5, weight_d=0.3, weight_g=0.7)]


def reference_distances(m: SomQ, probe: np.ndarray) -> np.ndarray:
    """The learner's distance before the fast search: slice, broadcast subtraction, ``@``, + far."""
    lo, hi = m._span_cols
    diff = m.weights[:, lo:hi] - probe[lo:hi]
    d = (diff * diff) @ m._sel[lo:hi]
    if m.config.growth != "none":
        d += m._far
    return d


def random_map(config, seed: int) -> SomQ:
    m = SomQ(config, seed=seed, bounds=BOUNDS)
    rng = np.random.default_rng(seed)
    m.weights[:] = rng.uniform(-0.5, 1.5, m.weights.shape)
    if config.growth != "none":
        m.active[:] = rng.random(len(m.active)) < 0.4
        m.refresh_active()
    return m


def random_probe(m: SomQ, rng) -> np.ndarray:
    x, y, gx, gy = rng.uniform(-0.05, 0.35, 4)
    return m.situation(x, y, rng.uniform(-math.pi, math.pi), gx, gy)


@pytest.mark.parametrize("config", VARIANTS, ids=lambda c: c.name)
def test_distances_and_winner_are_the_straightforward_formulas_bit_for_bit(config):
    rng = np.random.default_rng(11)
    for seed in range(20):
        m = random_map(config, seed)
        for _ in range(10):
            probe = random_probe(m, rng)
            ref = reference_distances(m, probe)
            assert np.array_equal(m.distances(probe), ref)
            assert m.winner(probe) == int(np.argmin(ref))
            tiled = m._tiled(probe)
            assert m.winner(random_probe(m, rng)) >= 0 or config.growth != "none"  # another search between
            assert m.winner(probe, tiled) == int(np.argmin(ref))


def test_an_exact_tie_goes_to_the_first_neuron_as_before():
    m = random_map(PAPER, 3)
    probe = m.situation(0.1, 0.2, 0.5, 0.25, 0.25)
    m.weights[[30, 200]] = probe + np.array([0.01, -0.02, 0, 0, 0.03, 0, 0.4, -0.1, 0])  # same distance
    m.weights[[31, 199]] = probe + 0.5  # farther
    assert reference_distances(m, probe)[30] == reference_distances(m, probe)[200]
    assert m.winner(probe) == 30 == int(np.argmin(reference_distances(m, probe)))


def test_an_empty_growing_map_still_has_no_winner_and_one_neuron_is_found():
    m = random_map(CONFIGS["graph"], 4)
    m.active[:] = False
    m.refresh_active()
    probe = m.situation(0.1, 0.2, 0.5, 0.25, 0.25)
    assert m.winner(probe) == -1
    m.active[77] = True
    m.refresh_active()
    assert m.winner(probe) == 77


def reference_learn_update(m: SomQ, j: int, x: np.ndarray, r: float, q_next: float) -> np.ndarray:
    """Kohonen and the Q rule as the learner wrote them before the fused update (returns new weights)."""
    c, w = m.config, m.weights.copy()
    factor = 1.0
    if c.eta_schedule == "visits":
        factor = max(c.eta_min / c.eta_winner, 1.0 / (1.0 + m.visits[j]))
    w[j, :8] += c.eta_winner * factor * (x[:8] - w[j, :8])
    nb = m._nb[j]
    if nb.size:
        w[nb, :8] += c.eta_neighbour * factor * (x[:8] - w[nb, :8])
    idx = m._nbw[j] if c.q_neighbours else j
    w[idx, 8] += c.beta * (r + c.gamma * q_next - w[idx, 8])
    return w


@pytest.mark.parametrize("options", [{}, {"eta_schedule": "visits"}, {"q_neighbours": False},
                                     {"neighbourhood": "moore"}, {"neighbourhood": "none"}], ids=str)
def test_the_fused_update_is_kohonen_then_the_q_rule_bit_for_bit(options):
    rng = np.random.default_rng(5)
    m = random_map(variant(PAPER, "u", **options), 2)
    m.visits[:] = rng.integers(0, 60, len(m.visits))
    for j in (0, 15, 17, 128, 255):  # corners, an edge, the middle
        x = rng.uniform(-1, 1, 9)
        r, q_next = float(rng.choice([-1.0, 1.0])), float(rng.uniform(-1, 1))
        want = reference_learn_update(m, j, x, r, q_next)
        m._update(j, x, r + m.config.gamma * q_next)
        assert np.array_equal(m.weights, want)


@pytest.mark.parametrize("options", [{}, {"eta_schedule": "visits"}, {"neighbourhood": "none"},
                                     {"neighbourhood": "none", "eta_schedule": "visits"}], ids=str)
def test_kohonen_alone_leaves_wq_and_matches_the_reference_bit_for_bit(options):
    rng = np.random.default_rng(6)
    m = random_map(variant(PAPER, "k", **options), 3)
    m.visits[:] = rng.integers(0, 60, len(m.visits))
    for j in (0, 17, 255):
        x = rng.uniform(-1, 1, 9)
        want = reference_learn_update(m, j, x, 0.0, 0.0)
        want[:, 8] = m.weights[:, 8]  # no Q rule
        m._kohonen(j, x)
        assert np.array_equal(m.weights, want)


def test_the_learning_phase_moves_the_map_as_the_reference_does():
    """Whole steps: a learner driven through act() against the reference update applied to a copy."""
    from khepera.services.somq.policy import Percept

    m = SomQ(PAPER, seed=9, bounds=BOUNDS)
    rng = np.random.default_rng(9)
    shadow = m.weights.copy()
    for _ in range(200):
        pending = m._pending
        x, y, th = rng.uniform(0.02, 0.28), rng.uniform(0.02, 0.28), rng.uniform(-3, 3)
        s2 = m.situation(x, y, th, 0.25, 0.25)
        if pending is not None:
            s, a, j, _ = pending
            target = s.copy()
            target[6:8] = a
            live = m.weights
            m.weights = shadow
            k = int(np.argmin(reference_distances(m, s2)))
            shadow = reference_learn_update(m, j, target, m.reward(s, s2), float(shadow[k, 8]))
            m.weights = live
        m.act(Percept(x, y, th, 0.25, 0.25, False, 5, 5, "learn"))
        assert np.array_equal(m.weights, shadow)
        assert m._pending[2] == int(np.argmin(reference_distances(m, s2)))


# ---- the expanded search (somq's (p, d) winner) ---------------------------------------------------------

def straightforward(w: np.ndarray, s: np.ndarray, probe: np.ndarray) -> np.ndarray:
    return ((w - probe) ** 2) @ s


def test_the_expanded_search_finds_the_straightforward_winner_or_declines():
    rng = np.random.default_rng(21)
    s = np.array([400.0, 400.0, 2.0, 2.0, 0, 0, 0, 0, 0])
    search = WinnerSearch(256, s)
    found = 0
    for _ in range(300):
        w = rng.uniform(-0.2, 1.2, (256, 9))
        probe = rng.uniform(0, 1, 9)
        k = search.argmin(w, probe)
        ref = straightforward(w, s, probe)
        if k is not None:
            found += 1
            assert k == int(np.argmin(ref))
            assert abs(search.distance(k) - ref[k]) <= search.tol / 2
    assert found == 300  # random maps have no near ties: the fast path decides every time


def test_near_ties_are_left_to_the_straightforward_formula():
    """Positive control: on rows mirrored about the probe (equal true distances) the expanded values
    order some pairs differently from the straightforward ones; the search then declines (None)."""
    rng = np.random.default_rng(8)
    s = np.array([400.0, 400.0, 2.0, 2.0, 0, 0, 0, 0, 0])
    search = WinnerSearch(256, s)
    misordered = 0
    for _ in range(200):
        probe = rng.uniform(0, 1, 9)
        w = probe + rng.uniform(0.3, 1.0, (256, 9))  # every row far
        a = rng.normal(0, 0.01, 9)
        w[40], w[90] = probe + a, probe - a  # two nearest rows at the same true distance
        ref = straightforward(w, s, probe)
        e = (w * w) @ s + w @ (-2 * s * probe)
        misordered += int(np.argmin(e[[40, 90]]) != np.argmin(ref[[40, 90]]))
        assert search.argmin(w, probe) is None
    assert misordered > 0


def test_inactive_rows_and_nan_are_declined_not_guessed():
    search = WinnerSearch(4, np.ones(9))
    w = np.zeros((4, 9))
    assert search.argmin(w, np.ones(9), np.full(4, np.inf)) is None
    w[2, 0] = np.nan
    assert search.argmin(w, np.ones(9), np.zeros(4)) is None
    assert search.argmin(np.arange(36.0).reshape(4, 9), np.zeros(9), np.array([np.inf, 0, 0, 0])) == 1


def test_somq_visit_winner_is_the_metric_argmin_on_the_right_side_of_the_radius():
    rng = np.random.default_rng(2)
    for seed in range(30):
        m = SomQ(CONFIGS["somq"], seed=seed)
        m.active[:] = rng.random(len(m.active)) < 0.3
        m.refresh_active()
        m.weights[:, :2] = rng.uniform(0, 1, (len(m.weights), 2))
        ang = rng.uniform(-math.pi, math.pi, len(m.weights))
        m.weights[:, 2], m.weights[:, 3] = np.cos(ang), np.sin(ang)
        for _ in range(10):
            x, y, th = rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-math.pi, math.pi)
            d = m._metric(x, y, th)
            j, dj = m._visit_winner(m.situation(x, y, th, 0.0, 0.0), x, y, th)
            assert j == int(np.argmin(d))
            assert (dj > 1.0) == (d[j] > 1.0)


def test_somq_visit_on_the_radius_uses_the_metric():
    m = SomQ(CONFIGS["somq"], seed=1)
    m.active[:] = False
    m.active[5] = True
    m.refresh_active()
    c = m.config
    x, y, th = 0.1, -0.05, 0.3
    m.weights[5, :2] = (np.array([x + c.grow_radius, y]) - m._lo) / m._span  # one radius away, same heading
    m.weights[5, 2:4] = math.cos(th), math.sin(th)
    d = m._metric(x, y, th)
    j, dj = m._visit_winner(m.situation(x, y, th, 0.0, 0.0), x, y, th)
    assert abs(d[5] - 1.0) < 1e-9
    assert abs(m._pd_search.distance(5) - 1.0) <= m._pd_search.tol  # the estimate cannot tell the side
    assert (j, dj) == (5, float(d[5]))
