"""learner/map: the active neurons, their links and the current route, throttled on wall time."""

from __future__ import annotations

import math

from khepera import protocol as P
from khepera.services.learner import LearnerConfig, LearnerCore
from khepera.services.learner_map import MapThrottle, map_message
from khepera.services.somq.map import CONFIGS, SomQ
from khepera.services.somq.policy import Percept


def _walk(somq: SomQ, steps: int, phase: str = "learn") -> int:
    x = y = th = 0.0
    winner = -1
    for _ in range(steps):
        res = somq.act(Percept(x, y, th, 0.2, 0.1, False, 5, 5, phase))
        th += 0.05 * (res.right - res.left)
        x += 0.002 * (res.left + res.right) * math.cos(th)
        y += 0.002 * (res.left + res.right) * math.sin(th)
        winner = res.winner
    return winner


def test_map_lists_active_neurons_and_links_within_range():
    somq = SomQ(CONFIGS["graph"], seed=1)
    winner = _walk(somq, 200)
    msg = P.validate(map_message(somq, stamp=1.0, phase="learn", step=200, winner=winner))
    n = int(somq.active.sum())
    assert n > 0 and len(msg.x) == len(msg.y) == len(msg.q) == len(msg.neuron) == n
    assert msg.link_from and all(0 <= i < n for i in msg.link_from + msg.link_to)
    assert all(a < b for a, b in zip(msg.link_from, msg.link_to))  # each undirected link once
    assert 0 <= msg.winner < n and msg.neuron[msg.winner] == winner
    assert P.decode(P.LearnerMap, P.encode(msg)) == msg


def test_route_is_planned_on_copies_towards_the_goal():
    somq = SomQ(CONFIGS["graph"], seed=1)
    winner = _walk(somq, 300)
    assert map_message(somq, stamp=0, phase="learn", step=0, winner=winner).route == ()  # no goal given
    before = somq.weights.copy()
    msg = map_message(somq, stamp=0, phase="learn", step=0, winner=winner, goal=(0.2, 0.1))
    assert msg.route and msg.route[0] == msg.winner and len(set(msg.route)) == len(msg.route)
    assert (somq.weights == before).all(), "publishing the map changed the learner"
    assert len(msg.value) == len(msg.x) and all(0.0 <= v <= 1.0 for v in msg.value)
    assert msg.value[msg.route[-1]] > msg.value[msg.route[0]]  # utility grows along the route
    paper = SomQ(CONFIGS["paper"], seed=1)
    assert map_message(paper, stamp=0, phase="learn", step=0, winner=_walk(paper, 50), goal=(0.2, 0.1)).route == ()


def test_throttle_passes_once_per_period_and_after_a_clock_jump_back():
    t = MapThrottle(1.0)
    assert [t.due(s) for s in (0.0, 0.5, 0.99, 1.0, 1.5, 0.2)] == [True, False, False, True, False, True]


def _feed(core: LearnerCore, steps: int, wall_step: float, t0: float = 0.0, w0: float = 0.0) -> list[P.LearnerMap]:
    out = core.on_message(P.Goal(stamp=0.0, id=0, x=0.2, y=0.0, tolerance=0.03, status="active"), 0.0)
    for i in range(1, steps + 1):
        now = w0 + i * wall_step
        core.on_message(P.Odometry(stamp=t0 + i * 0.1, x=0, y=0, theta=0, v=0, omega=0), now)
        out += core.on_message(P.Obstacle(stamp=t0 + i * 0.1, near=False, front_sum=0, back_sum=0, avoid_left=5,
                                          avoid_right=5), now)
    return [m for m in out if isinstance(m, P.LearnerMap)]


def test_learner_publishes_its_map_at_most_once_per_wall_second():
    maps = _feed(LearnerCore(LearnerConfig()), 100, 0.05)  # 100 steps over 5 wall seconds
    assert 4 <= len(maps) <= 6, len(maps)
    core = LearnerCore(LearnerConfig())
    assert len(_feed(core, 10, 0.01)) == 1  # 10 steps in 0.1 s: one map
    core._phase(P.PhaseRequest(phase="test"))
    test_maps = _feed(core, 2, 0.001, t0=10.0, w0=0.2)  # within a second of the last map
    assert [m.phase for m in test_maps] == ["test"]  # a new phase brings a map at once
    assert _feed(LearnerCore(LearnerConfig(map_period=0.0)), 20, 0.05) == []
