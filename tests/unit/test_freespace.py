"""The sensed-wall grid and its freespace distances (services/somq/freespace.py)."""

import math

import numpy as np
import pytest

from khepera.services.robot import constants as K
from khepera.services.robot.ir_range import reading_range
from khepera.services.somq.freespace import FreespaceMap, hit_points

BOUNDS = (-0.3, -0.3, 0.3, 0.3)
FRONT = (0, 0, 600, 600, 0, 0, 0, 0)  # the two front sensors see a surface, nothing else does


def wall_at(m: FreespaceMap, x: float, y0: float, y1: float) -> None:
    """Drive the robot along a wall at ``x`` (facing it), sensing it with the front pair."""
    d = float(reading_range([600], 0)[0])  # [m] what a 600 means along the axis
    for y in np.arange(y0, y1 + 1e-9, 0.01):
        m.sense(x - d - 0.0245, y, 0.0, FRONT)
    m.commit()


def test_a_reading_is_turned_into_the_calibrated_distance_and_low_readings_into_nothing():
    d = reading_range([1023, 450, 275, 100, 249], level=250)
    assert d[:3] == pytest.approx([0.008, 0.020, 0.030])
    assert math.isnan(d[3]) and math.isnan(d[4])  # under the level: no surface


def test_a_hit_lies_along_the_sensor_axis_from_its_mount():
    pts = hit_points(0.1, 0.2, 0.0, (0, 0, 450, 0, 0, 0, 0, 0), 250)  # sensor 2: (24.5, 5.5) mm, facing ahead
    assert pts == pytest.approx(np.array([[0.1 + 0.0245 + 0.020, 0.2 + 0.0055]]))
    turned = hit_points(0.0, 0.0, math.pi / 2, (0, 0, 0, 0, 0, 450, 0, 0), 250)  # sensor 5: right 90 deg
    mx, my, _ = K.SENSOR_POSES_MM[5] / 1000.0
    assert turned == pytest.approx(np.array([[-my + 0.020, mx]]), abs=1e-9)  # facing +y, the right side is +x


def test_nothing_sensed_leaves_the_straight_line_and_a_sensed_wall_counts_only_after_a_commit():
    m = FreespaceMap(BOUNDS)
    pts, goal = np.array([[0.0, 0.0], [0.0, 0.1]]), (0.2, 0.0)
    straight = np.hypot(pts[:, 0] - goal[0], pts[:, 1] - goal[1])
    assert m.sense(0.0, 0.0, 0.0, (0,) * 8) == 0  # no reading above the level
    assert m.distances(pts, goal) == pytest.approx(straight)
    assert m.sense(0.05, 0.0, 0.0, FRONT) > 0
    assert m.distances(pts, goal) == pytest.approx(straight)  # not committed yet
    assert m.commit() and not m.commit()  # a second commit has nothing new
    assert m.version == 1


def test_the_distance_goes_around_a_sensed_wall_and_stays_a_lower_bound_of_the_way_round():
    m = FreespaceMap(BOUNDS)
    wall_at(m, 0.1, -0.2, 0.2)  # a wall at x = 0.1 from y = -0.2 to 0.2, between the point and the goal
    start, goal = np.array([[0.0, 0.0]]), (0.2, 0.0)
    d = float(m.distances(start, goal)[0])
    straight = 0.2
    end = 0.2 + m.cell + 0.02  # the wall's end, with the blocked margin
    around = 2 * math.hypot(0.1, end)  # the shortest way round for a point robot
    assert d > 2 * straight  # the straight line no longer counts
    assert d <= around + 1e-9  # never longer than the real detour: the optimism stays an upper bound
    beside = float(m.distances(np.array([[0.2, 0.1]]), goal)[0])
    assert beside == pytest.approx(0.1)  # the goal's side of the wall: the straight line


def test_a_gap_in_the_sensed_wall_is_a_way_through():
    m = FreespaceMap(BOUNDS)
    wall_at(m, 0.1, -0.25, -0.06)
    wall_at(m, 0.1, 0.06, 0.25)  # a 12 cm gap at y = 0 (a passage the robot fits through)
    d = float(m.distances(np.array([[0.0, 0.0]]), (0.2, 0.0))[0])
    assert d == pytest.approx(0.2)  # straight through the gap


def test_a_run_into_a_sensed_wall_stops_before_it_and_one_along_it_does_not():
    m = FreespaceMap(BOUNDS)
    wall_at(m, 0.1, -0.2, 0.2)
    starts = np.array([[0.0, 0.0]])
    ends = np.array([[[0.2, 0.0], [0.0, 0.15]]])  # east through the wall; north, parallel to it
    out = m.clipped(starts, ends)
    assert out[0, 1] == pytest.approx([0.0, 0.15])
    assert 0.0 < out[0, 0, 0] < 0.1 - 0.02 and out[0, 0, 1] == pytest.approx(0.0)


def test_a_goal_walled_in_falls_back_to_the_straight_line():
    m = FreespaceMap(BOUNDS)
    for a in np.linspace(0, 2 * math.pi, 72, endpoint=False):  # a ring of wall around the goal
        x, y = 0.2 + 0.08 * math.cos(a), 0.08 * math.sin(a)
        m.sense(x - 0.0445 * math.cos(a), y - 0.0445 * math.sin(a), a, (0, 0, 450, 450, 0, 0, 0, 0))
    m.commit()
    grid = m.field((0.2, 0.0))
    i, j = np.floor((np.array([-0.1, 0.0]) - m.lo) / m.cell).astype(int)
    assert np.isinf(grid[i, j])  # the ring is closed: no way in on the grid
    d = m.distances(np.array([[-0.1, 0.0]]), (0.2, 0.0))
    assert d == pytest.approx([0.3])  # the grid says nothing, the straight line stands


def test_where_the_robot_has_been_is_free_whatever_the_ir_said():
    m = FreespaceMap(BOUNDS)
    wall_at(m, 0.1, -0.2, 0.2)
    goal = (0.2, 0.0)
    start = np.array([[0.0, 0.0]])
    assert m.distances(start, goal)[0] > 0.4  # the wall is in the way
    for x in np.arange(0.0, 0.2001, 0.005):  # the robot drives through it: the readings were wrong there
        m.sense(float(x), 0.0, 0.0, (0,) * 8)
    assert m.commit()
    assert m.distances(start, goal)[0] == pytest.approx(0.2)  # the way it drove is open
    assert m.walls.sum() < m.blocked.sum()  # the rest of the wall stays


def test_a_point_behind_a_sensed_wall_is_hidden_and_one_beside_it_is_visible():
    m = FreespaceMap(BOUNDS)
    assert m.visible(0.0, 0.0, np.array([[0.2, 0.0]])).all()  # nothing sensed: everything visible
    wall_at(m, 0.1, -0.2, 0.2)
    seen = m.visible(0.0, 0.0, np.array([[0.2, 0.0], [0.0, 0.1], [0.05, -0.1]]))
    assert seen.tolist() == [False, True, True]
