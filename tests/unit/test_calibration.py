"""Calibration figures: the functions run and their noise-free values are exact."""
import pytest

from khepera.services.robot import constants as K
from khepera.sim.calibration import ir_curve, square_path_error


def test_ir_curve_matches_the_table_without_noise():
    rows = ir_curve(K.IR_TABLE[:, 1], noise=False)
    for (d, table, mean, std), (value, mm) in zip(rows, K.IR_TABLE):
        assert d == mm and table == value and mean == value and std == 0.0


def test_ir_curve_with_noise_is_close_on_average():
    for d, table, mean, std in ir_curve([20, 40], samples=100, noise=True):
        assert abs(mean - table) < 45 and std > 0  # offset 0..40 plus noise


def test_square_path_odometry():
    exact = square_path_error(noise=False)
    assert exact["final_error_m"] == pytest.approx(0.0, abs=1e-9)
    assert exact["closure_error_m"] < 0.002  # the scripted square closes
    noisy = square_path_error(noise=True, seed=1)
    assert 0.0 < noisy["final_error_m"] < 0.1
