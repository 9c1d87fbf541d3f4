"""Online per-wheel calibration from wall-line sightings (services/wheel_calibration.py), and in the odometry."""

import math

import numpy as np
import pytest

from khepera.services.odometry import OdometryConfig
from khepera.services.robot import constants as K
from khepera.services.wheel_calibration import Snapshot, WheelCalibration, WheelCalibrationConfig

B = K.WHEEL_BASE
# the estimate applied from its first sighting on (the default waits for 20, which the tests of the waits check)
AT_ONCE = dict(scale_after=0, fix_after=0)
EAGER = WheelCalibrationConfig(**AT_ONCE)


class Robot:
    """Counted wheel travel and the heading error of an odometry that scales each wheel by the calibration's
    current factors; the true wheels travel (1 + e) times what they count. Sightings of walls with known true
    normals give the turn ``WallLines`` would give (stored normal - true normal - heading error, plus noise)."""

    def __init__(self, e_left: float, e_right: float, calibration: WheelCalibration, seed: int = 0, noise=0.02):
        self.e = (e_left, e_right)
        self.cal = calibration
        self.rng = np.random.default_rng(seed)
        self.noise = noise
        self.left = self.right = self.offset = 0.0
        self.error = 0.0  # [rad] odometry heading minus true heading
        self.stored: dict[int, float] = {}  # landmark -> its stored normal minus the true one
        self.view = (5, 0.0)  # (sensor, bearing) of the sightings
        self.bias = 0.0  # [rad] how far this view's lines read turned from the true walls

    def move(self, sl: float, sr: float) -> None:
        kl, kr = self.cal.scales
        self.left += sl
        self.right += sr
        added = ((kr - 1.0) * sr - (kl - 1.0) * sl) / B  # what the scaled integration adds on the counted wheels
        self.offset += added
        self.error += added - (self.e[1] * sr - self.e[0] * sl) / B

    def see(self, landmark: int) -> None:
        observed = self.error + self.bias + self.rng.normal(0.0, self.noise)
        if landmark not in self.stored:
            self.stored[landmark] = observed  # the landmark takes today's error
            turn = 0.0
        else:
            turn = self.stored[landmark] - observed
        self.cal.sighting(landmark, Snapshot(self.left, self.right, self.offset), turn, self.view)
        for k, delta in self.cal.fixes().items():
            self.stored[k] += delta

    def tour(self, laps: int, walls: int = 4) -> None:
        """Laps of straight runs (of 5 to 15 cm) along ``walls`` walls, each wall seen once a lap, with turns in
        place between them (a quarter turn either way, at random)."""
        for _ in range(laps):
            for k in range(walls):
                for _ in range(int(self.rng.integers(5, 16))):
                    self.move(0.01, 0.01)
                self.see(k)
                side = 1.0 if self.rng.random() < 0.5 else -1.0
                for _ in range(3):
                    self.move(-0.0139 * side, 0.0139 * side)  # a quarter turn in place


def drift_over(robot: Robot, laps: int) -> float:
    before = robot.error
    robot.tour(laps)
    return abs(robot.error - before)


def test_the_scales_converge_to_the_true_wheel_errors_and_the_heading_stops_drifting():
    cal = WheelCalibration(B, EAGER)
    robot = Robot(-0.008, 0.012, cal)
    robot.tour(12)
    assert cal.left_error == pytest.approx(-0.008, abs=0.002)
    assert cal.right_error == pytest.approx(0.012, abs=0.002)
    assert drift_over(robot, 4) < 0.03  # 3.2 m more
    # control: the same tour without using the estimate (a prior so tight that nothing moves it) drifts
    frozen = Robot(-0.008, 0.012, WheelCalibration(B, WheelCalibrationConfig(prior=1e-9, **AT_ONCE)))
    frozen.tour(12)
    assert frozen.cal.scales == pytest.approx((1.0, 1.0)) and drift_over(frozen, 4) > 0.5


def test_a_uniform_scale_error_shows_in_the_turns_and_a_difference_in_the_straight_runs():
    both = WheelCalibration(B, EAGER)
    Robot(0.01, 0.01, both).tour(12)
    assert both.left_error == pytest.approx(0.01, abs=0.002) and both.right_error == pytest.approx(0.01, abs=0.002)
    apart = WheelCalibration(B, EAGER)
    Robot(-0.01, 0.01, apart).tour(12)
    assert apart.left_error == pytest.approx(-0.01, abs=0.002) and apart.right_error == pytest.approx(0.01, abs=0.002)


@pytest.mark.parametrize("fix", ["sightings", "scale"])
def test_the_fixes_turn_each_landmark_to_the_true_wall(fix):
    """A landmark first seen with the drift of its time is turned back to within noise of the true normal, by
    the error its sightings show or by the drift the estimated scales explain."""
    cal = WheelCalibration(B, WheelCalibrationConfig(fix=fix, **AT_ONCE))
    robot = Robot(0.0, 0.015, cal, noise=0.005)
    for _ in range(20):
        robot.move(0.02, 0.02)
    robot.see(7)  # first seen after 0.4 m of drift: 0.11 rad off
    drift = robot.error
    assert abs(drift) > 0.1
    robot.tour(12)
    assert abs(robot.stored[7]) < 0.03 and abs(robot.stored[0]) < 0.03
    # control: without the fixes the landmark keeps the drift it was seen with
    plain = Robot(0.0, 0.015, WheelCalibration(B, WheelCalibrationConfig(fix_landmarks=False, **AT_ONCE)), noise=0.005)
    for _ in range(20):
        plain.move(0.02, 0.02)
    plain.see(7)
    plain.tour(12)
    assert plain.stored[7] == pytest.approx(drift, abs=0.03)


def test_an_outlier_is_left_out_once_the_estimate_stands():
    cal = WheelCalibration(B, EAGER)
    robot = Robot(0.0, 0.01, cal, noise=0.0)
    robot.tour(6)
    before, used = cal.scales, cal.used
    assert used >= cal.config.min_matches
    robot.error += 0.5  # a contact slipped the wheels by half a radian
    robot.see(0)
    assert cal.outliers == 1 and cal.used == used and cal.scales == before
    # control: the same jump before min_matches sightings is taken in
    early = WheelCalibration(B, EAGER)
    young = Robot(0.0, 0.01, early, noise=0.0)
    young.see(0)
    young.move(0.1, 0.1)
    young.error += 0.5
    young.see(0)
    assert early.outliers == 0 and early.used == 1 and early.scales != (1.0, 1.0)


def test_after_a_reset_a_landmark_seen_before_starts_a_new_group():
    cal = WheelCalibration(B, EAGER)
    now = Snapshot(0.5, 0.5, 0.0)
    assert cal.sighting(0, Snapshot(0.0, 0.0, 0.0), 0.0) is False  # the first sighting: no equation yet
    assert cal.sighting(0, now, 0.05) is True
    cal.reset(now)
    assert cal.sighting(0, Snapshot(0.6, 0.6, 0.0), 0.0) is False  # the reset moved the robot: a new group
    assert cal.sighting(0, Snapshot(1.0, 1.0, 0.0), 0.05) is True


def test_the_odometry_calibrates_only_when_asked_and_with_wall_lines():
    from khepera.services.odometry import OdometryCore
    assert OdometryCore(OdometryConfig(wall_lines=True, wheel_calibration=True)).calibration is not None
    assert OdometryCore(OdometryConfig(wall_lines=True)).calibration is None  # off by default (algorithm.md 10.6)
    assert OdometryCore(OdometryConfig(wheel_calibration=True)).calibration is None


def test_the_bench_calibrates_by_default_and_not_with_its_flag_off():
    from khepera.tools.bench.bench import build_tasks
    from khepera.tools.bench.episode import Conditions
    from khepera.tools.bench.runs import build_stack

    on, = build_tasks(["paper"], ["somq"], 1, 10, 10, baselines=False, changing_goals=False)
    off, = build_tasks(["paper"], ["somq"], 1, 10, 10, baselines=False, changing_goals=False,
                      conditions=Conditions(wheel_calibration=False))
    calibration = build_stack(on).odometry.calibration
    assert calibration is not None and build_stack(off).odometry.calibration is None
    assert (calibration.config.scale_after, calibration.config.fix_after) == (5, 5)


def test_in_the_bench_stack_the_calibration_finds_the_sims_wheels_and_keeps_the_heading():
    """A learning phase on the paper arena with 1.5 % between the wheels: the odometry's estimate of the wheel
    difference is within 0.4 % of the sim's and its heading error is smaller than without the calibration."""
    from khepera.tools.bench import episode
    from khepera.tools.bench.episode import Conditions
    from khepera.tools.bench.runs import Task, build_stack

    errors = {}
    for calibrate in (True, False):
        stack = build_stack(Task("fixed", "paper", "avoid", 0, 600, 300,
                                 conditions=Conditions(wheel_calibration=calibrate)))
        stack.sim.world.wheel_scale = np.array([0.9925, 1.0075])
        info = episode.run_learning(stack, 600)
        errors[calibrate] = info["learn_heading_error"], stack.odometry.integrator.scales
    (cal_err, (kl, kr)), (plain_err, plain_scales) = errors[True], errors[False]
    assert (kr - kl) == pytest.approx(0.015, abs=0.004)
    assert plain_scales == (1.0, 1.0)
    assert cal_err < plain_err
    assert math.isfinite(cal_err)


def test_fixes_wait_for_fix_after_sightings():
    cal = WheelCalibration(B, WheelCalibrationConfig(fix_after=10, scale_after=0))
    robot = Robot(0.0, 0.015, cal, noise=0.0)
    for _ in range(20):
        robot.move(0.02, 0.02)
    robot.see(7)
    first = robot.stored[7]
    robot.tour(2)  # 8 sightings, 4 of them matches that entered the estimate
    assert cal.used < 10 and robot.stored[7] == first
    robot.tour(6)
    assert cal.used >= 10 and abs(robot.stored[7]) < abs(first) / 2


def test_a_view_with_its_own_bias_is_a_group_of_its_own():
    """The last third of a tour sees every wall from another view whose lines read 0.1 rad turned (the IR cone
    reads an oblique wall nearer): in one group per landmark that looks like drift and biases the estimate; with
    view_tolerance each view is its own group and the estimate stays on the wheels."""
    def estimate(tolerance: float) -> float:
        # a wide prior: after these 6 tours the default 1 % prior still shrinks a 1 % estimate by a quarter,
        # and the grouping, not the prior, is what this test is about
        cal = WheelCalibration(B, WheelCalibrationConfig(view_tolerance=tolerance, prior=0.02, **AT_ONCE))
        robot = Robot(0.0, 0.01, cal, noise=0.005)
        robot.tour(4)
        robot.view, robot.bias = (4, 0.8), 0.1
        robot.tour(2)
        return cal.right_error - cal.left_error

    assert estimate(0.1) == pytest.approx(0.01, abs=0.002)
    assert abs(estimate(0.0) - 0.01) > 0.005  # control: one group per landmark


def test_a_view_is_the_sensor_and_the_bearing_within_the_tolerance():
    cal = WheelCalibration(B, WheelCalibrationConfig(view_tolerance=0.1, **AT_ONCE))
    assert cal.sighting(0, Snapshot(0.0, 0.0, 0.0), 0.0, (5, 0.0)) is False  # first of view (5, 0)
    assert cal.sighting(0, Snapshot(0.1, 0.1, 0.0), 0.01, (5, 0.08)) is True  # the same view
    assert cal.sighting(0, Snapshot(0.2, 0.2, 0.0), 0.02, (5, 0.2)) is False  # bearing 0.2 off: a new group
    assert cal.sighting(0, Snapshot(0.3, 0.3, 0.0), 0.03, (4, 0.0)) is False  # another sensor: a new group
    assert cal.sighting(0, Snapshot(0.4, 0.4, 0.0), 0.04, (4, 0.05)) is True


def test_the_scales_wait_for_scale_after_sightings():
    cal = WheelCalibration(B, WheelCalibrationConfig(scale_after=10, fix_after=0))
    robot = Robot(0.0, 0.015, cal, noise=0.0)
    robot.tour(2)
    assert 0 < cal.used < 10 and cal.scales == (1.0, 1.0) and cal.right_error != 0.0  # estimated, not yet used
    robot.tour(6)
    assert cal.used >= 10 and cal.scales[1] == pytest.approx(1.015, abs=0.003)


def test_the_estimate_leaves_a_touched_sighting_out():
    cal = WheelCalibration(B, EAGER)
    assert cal.sighting(0, Snapshot(0.0, 0.0, 0.0), 0.0) is False
    assert cal.sighting(0, Snapshot(0.5, 0.5, 0.0), 0.3, touched=True) is False and cal.touched == 1
    assert cal.scales == (1.0, 1.0)
    assert cal.sighting(0, Snapshot(0.5, 0.5, 0.0), 0.3) is True and cal.scales != (1.0, 1.0)  # control: untouched


def test_the_odometry_passes_its_wall_line_and_calibration_tables_on():
    from khepera.services.odometry import OdometryCore
    core = OdometryCore(OdometryConfig(wall_lines=True, wheel_calibration=True, walls=(("gain", 0.3),),
                                       calibration=(("prior", 0.03), ("fix", "scale"))))
    assert core.walls.config.gain == 0.3 and core.walls.config.contact_level == 1000.0
    assert (core.calibration.config.prior, core.calibration.config.fix) == (0.03, "scale")
    plain = OdometryCore(OdometryConfig(wall_lines=True, wheel_calibration=True))  # control: the defaults
    assert plain.walls.config.gain == 0.4 and plain.calibration.config.prior == 0.01
    with pytest.raises(ValueError):
        OdometryConfig(calibration=(("fix", "bogus"),))
