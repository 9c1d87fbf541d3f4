"""Grid-indexed wall queries give the same answers as the full numpy scans."""
import math

import numpy as np
import pytest

from khepera.services.robot import constants as K
from khepera.sim.arena import load_arena
from khepera.sim.geometry import NEAR_CELL, REACH_CELL, SegmentSet
from khepera.sim.ir import IrModel


def _points(walls: SegmentSet, n: int, seed: int) -> np.ndarray:
    lo, hi = walls.seg.reshape(-1, 2).min(0), walls.seg.reshape(-1, 2).max(0)
    return np.random.default_rng(seed).uniform(lo - 0.02, hi + 0.02, (n, 2))


@pytest.mark.parametrize("arena", ["paper", "open", "maze"])
def test_point_distance_equals_the_full_scan_bit_for_bit(arena):
    walls = SegmentSet(load_arena(arena).segments)
    pts = _points(walls, 3000, 1)
    xs, ys = pts[:, 0].tolist(), pts[:, 1].tolist()
    assert walls.distances_of(xs, ys) == walls.distances(pts).tolist()
    assert [walls.distance(x, y) for x, y in zip(xs, ys)] == walls.distances(pts).tolist()


@pytest.mark.parametrize("arena", ["paper", "maze"])
def test_clearance_bound_is_a_lower_bound(arena):
    walls = SegmentSet(load_arena(arena).segments)
    pts = _points(walls, 3000, 2)
    exact = walls.distances(pts)
    bound = np.array([walls.clearance_bound(x, y) for x, y in pts.tolist()])
    assert (bound <= exact + 1e-15).all()
    assert (exact - bound).max() <= NEAR_CELL * math.sqrt(2.0) + 1e-12  # twice the half-diagonal


def test_within_keeps_every_wall_in_reach():
    walls = SegmentSet(load_arena("maze").segments)
    for x, y in _points(walls, 500, 3).tolist():
        for reach, cell in ((0.14, REACH_CELL), (0.04, 0.005)):
            sub = walls.within(x, y, reach, cell)
            d = walls.segment_distances(np.array([[x, y]]))[0]
            need = {tuple(s) for s in walls.seg[d <= reach].tolist()}
            assert need <= {tuple(s) for s in sub.seg.tolist()}
            assert sub is walls.within(x, y, reach, cell)  # cached


def test_empty_set_is_infinitely_far():
    walls = SegmentSet(np.zeros((0, 4)))
    assert walls.distance(0.1, 0.2) == math.inf
    assert walls.within(0.1, 0.2, 0.1).n == 0


@pytest.mark.parametrize("arena", ["paper", "maze"])
def test_ir_cast_on_walls_in_reach_matches_the_full_cast(arena):
    """The fused, culled ray cast reads what the plain `ranges` on every wall reads."""
    a = load_arena(arena)
    walls = SegmentSet(a.segments)
    ir = IrModel(rng=np.random.default_rng(0))
    rng = np.random.default_rng(4)
    n = 0
    while n < 400:
        x0, y0, x1, y1 = a.bounds
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        if not a.is_free(x, y, K.BODY_RADIUS):
            continue
        n += 1
        pose = (x, y, rng.uniform(-math.pi, math.pi))
        d = ir.ranges(pose, walls) * ir._axis_mm
        full = ir.response(d) @ ir._w
        assert np.allclose(ir.clean(pose, walls), full, rtol=0, atol=1e-9)


@pytest.mark.parametrize("arena", ["maze", "paper", "u_trap"])
def test_a_few_points_are_inside_exactly_where_the_batched_even_odd_test_says(arena):
    polys = load_arena(arena)._polys
    xmin, ymin, xmax, ymax = load_arena(arena).bounds
    rng = np.random.default_rng(7)
    px, py = rng.uniform(xmin, xmax, 400), rng.uniform(ymin, ymax, 400)
    batched = polys.contains(px, py)  # more than FEW points: every polygon's edges at once
    assert batched.any() and not batched.all()
    one_by_one = np.array([polys.contains(x, y)[0] for x, y in zip(px, py)])  # the bounding-box path
    assert np.array_equal(one_by_one, batched)
    corners = polys.box[:, :2]  # on the polygons' own corners and edges the two paths agree too
    assert np.array_equal(polys.contains(corners[:, 0], corners[:, 1]),
                          np.array([polys.contains(x, y)[0] for x, y in corners]))
