"""One reading's distance and point (the odometry's wall lines) agree with the vector forms (the learner's grid)."""

import numpy as np
import pytest

from khepera.services.robot import constants as K
from khepera.services.robot.ir_range import reading_distance, reading_range, sensor_point, sensor_points


@pytest.mark.parametrize("value", [80, 85.5, 100, 199.5, 200, 275, 300, 450, 451, 999, 1000, 1023])
def test_reading_distance_is_reading_range_of_one_value(value):
    assert reading_distance(value) == pytest.approx(float(reading_range([value] * 8, 0)[0]), abs=1e-12)


def test_the_table_points_are_exact():
    for value, mm in K.IR_TABLE:
        assert reading_distance(value) == pytest.approx(mm / 1000.0)


def test_sensor_point_is_sensor_points_of_one_sensor():
    rng = np.random.default_rng(1)
    for _ in range(100):
        x, y, theta = rng.normal(size=3)
        d = rng.uniform(0.005, 0.05, 8)
        points = sensor_points(x, y, theta, d)
        for s in range(8):
            assert np.allclose(sensor_point(x, y, theta, s, d[s]), points[s], atol=1e-12)
