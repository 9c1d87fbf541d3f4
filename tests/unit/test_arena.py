"""Arena loading, geometry queries, and the shipped arenas' properties."""
import heapq
import math

import numpy as np
import pytest

from khepera.services.robot import constants as K
from khepera.sim.arena import SHIPPED, arena_from_spec, load_arena
from khepera.sim.movingai import parse_map

R = K.BODY_RADIUS


def grid_path_length(arena, res=0.005, margin=0.002):
    """8-connected Dijkstra on the inflated occupancy grid, start -> goal [m]."""
    blocked, (ox, oy), res = arena.occupancy(res, inflate=R + margin)
    def cell(x, y):  # the free cell nearest to (x, y) among its 3x3 neighbourhood
        i, j = int((y - oy) / res), int((x - ox) / res)
        near = [(i + a, j + b) for a in (0, -1, 1) for b in (0, -1, 1)]
        return next((c for c in near if not blocked[c]), (i, j))

    start, goal = cell(*arena.start[:2]), cell(*arena.goal)
    dist = {start: 0.0}
    heap = [(0.0, start)]
    while heap:
        d, (i, j) = heapq.heappop(heap)
        if (i, j) == goal:
            return d * res
        if d > dist[(i, j)]:
            continue
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                a, b = i + di, j + dj
                if (di or dj) and 0 <= a < blocked.shape[0] and 0 <= b < blocked.shape[1] \
                        and not blocked[a, b]:
                    nd = d + math.hypot(di, dj)
                    if nd < dist.get((a, b), math.inf):
                        dist[(a, b)] = nd
                        heapq.heappush(heap, (nd, (a, b)))
    return math.inf


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_arena_is_solvable_for_the_robot(name):
    arena = load_arena(name)
    assert arena.is_free(*arena.start[:2], R)
    assert arena.is_free(*arena.goal, R)
    for g in arena.goals:
        assert arena.is_free(*g, R), g
    assert math.isfinite(grid_path_length(arena))


def test_paper_arena_is_30cm_and_obstacles_block_the_straight_line():
    arena = load_arena("paper")
    assert arena.size == pytest.approx((0.30, 0.30))
    (x0, y0, _), (x1, y1) = arena.start, arena.goal
    line = [(x0 + t * (x1 - x0), y0 + t * (y1 - y0)) for t in np.linspace(0, 1, 50)]
    assert not all(arena.is_free(x, y, R) for x, y in line)
    # corridors of at least 8 cm: 3.9 cm clearance along the way
    assert grid_path_length(arena, margin=0.039 - R) < math.inf


def test_wall_arena_forces_a_detour_of_30_percent():
    arena = load_arena("wall")
    straight = math.dist(arena.start[:2], arena.goal)
    assert grid_path_length(arena) >= 1.3 * straight


def test_maze_is_read_from_a_moving_ai_map_with_8cm_corridors():
    arena = load_arena("maze")
    assert arena.meta["map"] == "maze.map"
    assert arena.size == pytest.approx((0.64, 0.64))
    # 8 cm corridors: 3.7 cm clearance along the way (grid cells sit 2.5 mm off the axis)
    assert grid_path_length(arena, margin=0.037 - R) < math.inf
    straight = math.dist(arena.start[:2], arena.goal)
    assert grid_path_length(arena) > 1.5 * straight


def test_map_path_and_cell_size_argument():
    from khepera.sim.arena import ARENA_DIR
    arena = load_arena(ARENA_DIR / "maze.map", cell_size=0.05)
    assert arena.size == pytest.approx((0.80, 0.80))


def test_parse_map_rows_and_marks():
    grid = parse_map("type octile\nheight 2\nwidth 3\nmap\nS.@\n@TG\n")
    assert grid.blocked.tolist() == [[False, False, True], [True, True, False]]
    assert grid.start_cell == (0, 0) and grid.goal_cell == (1, 2)
    with pytest.raises(ValueError):
        parse_map("height 2\nwidth 3\nmap\n...\n")


def test_geometry_queries_on_a_box():
    arena = arena_from_spec({"size": [1.0, 1.0], "boxes": [[0.4, 0.4, 0.6, 0.6]],
                             "start": [0.1, 0.1, 0.0], "goal": [0.9, 0.9]})
    assert arena.clearance(0.5, 0.2) == pytest.approx(0.2)
    assert arena.clearance(0.5, 0.5) == 0.0  # inside the box
    assert not arena.is_free(0.5, 0.5, 0.0)
    assert arena.is_free(0.2, 0.2, 0.1) and not arena.is_free(0.2, 0.2, 0.25)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, y = arena.random_free_point(rng, margin=0.05)
        assert arena.clearance(x, y) >= 0.05
    blocked, origin, res = arena.occupancy(0.1)
    assert blocked.shape == (10, 10) and origin == (0.0, 0.0) and res == 0.1
    assert blocked[4:6, 4:6].all() and blocked.sum() == 4


def test_json_and_unknown(tmp_path):
    p = tmp_path / "a.json"
    p.write_text('{"name": "j", "size": [0.5, 0.4], "walls": [[0.25, 0, 0.25, 0.2]]}')
    arena = load_arena(p)
    assert arena.name == "j" and arena.bounds == (0.0, 0.0, 0.5, 0.4)
    assert len(arena.segments) == 5
    with pytest.raises(FileNotFoundError):
        load_arena("nope")
