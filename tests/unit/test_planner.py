"""Shortest collision-free paths on the shipped arenas."""

import math

import numpy as np
import pytest

from khepera.sim.arena import load_arena
from khepera.services.robot.constants import BODY_RADIUS
from khepera.tools.bench import planner
def straight(arena):
    return math.dist(arena.start[:2], arena.goal)


def test_open_arena_is_the_straight_line():
    a = load_arena("open")
    path = planner.shortest_path(a, a.start, a.goal, BODY_RADIUS)
    assert planner.path_length(path) == pytest.approx(straight(a), rel=1e-6)
    assert len(path) == 2


@pytest.mark.parametrize("name", ["wall", "paper"])
def test_detour_and_collision_free(name):
    a = load_arena(name)
    path = planner.shortest_path(a, a.start, a.goal, BODY_RADIUS)
    length = planner.path_length(path)
    if name == "wall":
        assert length >= 1.3 * straight(a)
    assert length > straight(a)
    walls = np.asarray(a.segments, dtype=float)
    for p, q in zip(path, path[1:]):
        assert planner.segment_clearance(p, q, walls) >= BODY_RADIUS * 0.998
        for t in np.linspace(0, 1, 25):
            x, y = p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])
            assert a.is_free(x, y, BODY_RADIUS * 0.998)


def test_wall_detour_is_near_the_analytic_length():
    # the shortest route bends around the wall's top end at the robot's radius: a lower bound is the
    # two straight lines start -> (wall top + radius) -> goal
    a = load_arena("wall")
    corner = (0.15, 0.21 + BODY_RADIUS)
    bound = math.dist(a.start[:2], corner) + math.dist(corner, a.goal)
    length = planner.path_length(planner.shortest_path(a, a.start, a.goal, BODY_RADIUS))
    assert bound * 0.99 <= length <= bound * 1.06


def test_segment_clearance():
    walls = np.array([[0.0, 0.0, 1.0, 0.0]])
    assert planner.segment_clearance((0.2, 0.5), (0.8, 0.5), walls) == pytest.approx(0.5)
    assert planner.segment_clearance((0.5, -1.0), (0.5, 1.0), walls) == 0.0  # crossing
    assert planner.segment_clearance((1.3, 0.4), (1.3, 0.9), walls) == pytest.approx(0.5)


def test_unreachable_raises():
    blocked = np.zeros((5, 5), dtype=bool)
    blocked[:, 2] = True
    assert planner.astar(blocked, (0, 0), (0, 4)) is None
    assert planner.astar(np.zeros((5, 5), dtype=bool), (0, 0), (4, 4)) == [(i, i) for i in range(5)]
