"""The trap arenas: the straight line is blocked, every goal is reachable through passages of 8 cm or more."""
import math

import pytest

from khepera.sim.arena import load_arena
from khepera.services.robot.constants import BODY_RADIUS
from khepera.tools.bench import planner
from khepera.tools.bench.runs import TRAP_ARENAS

PASSAGE = 0.08  # [m] narrowest passage the trap arenas promise


@pytest.mark.parametrize("name", TRAP_ARENAS)
def test_trap_goals_are_reachable_through_8cm_passages(name):
    arena = load_arena(name)
    assert arena.is_free(*arena.start[:2], PASSAGE / 2)
    for goal in (arena.goal, *arena.goals):
        assert arena.is_free(*goal, BODY_RADIUS), goal
        path = planner.shortest_path(arena, arena.start, goal, PASSAGE / 2)
        assert path[0] == arena.start[:2] and path[-1] == goal


@pytest.mark.parametrize("name", TRAP_ARENAS)
def test_trap_blocks_the_straight_line_and_forces_a_long_detour(name):
    arena = load_arena(name)
    (x0, y0, _), (x1, y1) = arena.start, arena.goal
    line = [(x0 + t * (x1 - x0), y0 + t * (y1 - y0)) for t in (i / 50 for i in range(51))]
    assert not all(arena.is_free(x, y, BODY_RADIUS) for x, y in line)
    lstar = planner.path_length(planner.shortest_path(arena, arena.start, arena.goal, BODY_RADIUS))
    assert lstar > 2.0 * math.dist((x0, y0), (x1, y1))


def test_a_passage_narrower_than_the_robot_is_refused():
    """Positive control: the same check fails when the required passage exceeds the widest one."""
    arena = load_arena("u_trap")
    with pytest.raises(ValueError):
        planner.shortest_path(arena, arena.start, arena.goal, 0.06)
