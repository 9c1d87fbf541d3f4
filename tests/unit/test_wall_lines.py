"""Wall-line corrections of the odometry (services/wall_lines.py) and their pairing in OdometryCore."""

import math

import numpy as np
import pytest

from khepera.protocol import Encoders, Odometry, Proximity
from khepera.services.node.core import FakeBus
from khepera.services.odometry import OdometryConfig, OdometryCore
from khepera.services.robot import constants as K
from khepera.services.wall_lines import Sighting, WallLineConfig, WallLines, fit_line

RIGHT = 5  # the right 90-degree sensor, at (9.5, -23) mm on the body
WALL_Y = -0.05  # [m] a wall along x, below a robot driving along y = 0


def reading(distance: float) -> int:
    """The calibration's reading for a surface ``distance`` [m] along a sensor's axis."""
    return int(round(np.interp(distance * 1000.0, K.IR_TABLE[:, 1], K.IR_TABLE[:, 0])))


def right_wall_values() -> tuple:
    """The robot parallel to the wall at y = 0: the right sensor sees it 50 - 23 mm away, no other sensor reads."""
    values = [0] * 8
    values[RIGHT] = reading(-WALL_Y + K.SENSOR_POSES_MM[RIGHT, 1] / 1000.0)
    return tuple(values)


def drive(walls: WallLines, theta: float, steps: int = 8, step: float = 0.006, x0: float = 0.0):
    """The robot truly parallel to the wall, its odometry believing heading ``theta``: what ``observe`` returns
    (by default one window of readings: one observation)."""
    values = right_wall_values()
    x, y = x0, 0.0
    assert walls.observe(x, y, theta, (0,) * 8) is None  # off the wall between two passes: nothing seen
    for _ in range(steps):
        corrected = walls.observe(x, y, theta, values)
        if corrected is not None:
            return corrected
        x, y = x + step * math.cos(theta), y + step * math.sin(theta)
    return None


def test_fit_line_is_exact_on_a_line_and_rough_on_a_corner():
    t = np.linspace(0.0, 0.05, 8)
    centre, direction, span, rms = fit_line(np.stack([t, 0.3 * t + 0.1], axis=1))
    assert span == pytest.approx(0.05 * math.hypot(1, 0.3)) and rms < 1e-12
    assert abs(direction[1] / direction[0]) == pytest.approx(0.3)
    corner = np.array([[0, 0], [0.01, 0], [0.02, 0], [0.03, 0], [0.03, 0.01], [0.03, 0.02], [0.03, 0.03], [0.03, 0.04]])
    assert fit_line(corner)[3] > WallLineConfig().max_rms  # a corner is no line


def test_fit_line_agrees_with_the_svd_of_the_points():
    """The closed-form 2x2 eigenvectors give what numpy's SVD gives (direction up to its sign)."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        pts = rng.normal(size=(8, 2)) * rng.uniform(0.001, 0.05, 2) + rng.uniform(-1, 1, 2)
        centre, direction, span, rms = fit_line(pts)
        mean = pts.mean(axis=0)
        _, sv, vt = np.linalg.svd(pts - mean)
        assert np.allclose(centre, mean, atol=1e-12)
        assert abs(abs(float(np.dot(direction, vt[0]))) - 1.0) < 1e-9
        assert rms == pytest.approx(sv[-1] / math.sqrt(8), abs=1e-9)
        along = (pts - mean) @ vt[0]
        assert span == pytest.approx(float(along.max() - along.min()), abs=1e-9)


def test_a_first_observation_is_a_landmark_and_corrects_nothing():
    walls = WallLines()
    assert drive(walls, 0.0) is None
    assert walls.observations == 1 and walls.matches == 0 and len(walls.normals) == 1
    assert walls.normals[0] == pytest.approx(math.pi / 2)  # the normal points from the wall toward the robot
    assert walls.offsets[0] == pytest.approx(WALL_Y, abs=1e-3)


def test_a_later_pass_with_a_drifted_heading_is_turned_toward_the_landmark():
    """Heading 0.1 rad off on the second pass: the pose turns by gain x 0.1 back toward the wall's direction and
    comes closer to its true line; the landmark stays where it was first seen."""
    cfg = WallLineConfig()
    walls = WallLines(cfg)
    drive(walls, 0.0)
    first = (walls.normals[0], walls.offsets[0])
    x, y, theta = drive(walls, 0.1, x0=0.10)
    assert theta == pytest.approx(0.1 * (1 - cfg.gain), abs=1e-6)
    assert abs(y) < 7 * 0.006 * math.sin(0.1)  # closer to its true y = 0 than the drifted odometry had it
    assert walls.matches == 1 and walls.turned == pytest.approx(cfg.gain * 0.1, abs=1e-6)
    assert (walls.normals[0], walls.offsets[0]) == first
    # control: the same pass with the heading right turns nothing and stays on the line
    same = WallLines(cfg)
    drive(same, 0.0)
    x2, y2, theta2 = drive(same, 0.0, x0=0.10)
    assert theta2 == pytest.approx(0.0, abs=1e-9) and y2 == pytest.approx(0.0, abs=1e-4)


def test_a_sighting_names_its_landmark_sensor_and_bearing():
    walls = WallLines()
    drive(walls, 0.0)
    assert walls.sightings == [Sighting(0, 0.0, RIGHT, pytest.approx(-math.pi / 2))]  # first seen: no turn
    drive(walls, 0.1, x0=0.10)
    (seen,) = walls.sightings
    assert (seen.landmark, seen.sensor) == (0, RIGHT) and seen.turn == pytest.approx(-0.1, abs=1e-6)
    assert seen.bearing == pytest.approx(-math.pi / 2, abs=1e-6)  # the line turned with the believed heading


def test_a_contact_marks_the_sighting_of_its_window_and_changes_no_correction():
    """One reading at contact_level on any sensor (here a front one, at a wall) in the middle of a pass marks that
    pass's sighting; the observation and the correction of a later pass are those of the gate off (control: with
    contact_level 0 nothing is marked)."""
    def two_passes(level: float):
        walls = WallLines(WallLineConfig(contact_level=level))
        values = right_wall_values()
        touching = tuple(1023 if i == 2 else v for i, v in enumerate(values))
        assert walls.observe(0.0, 0.0, 0.0, (0,) * 8) is None
        for i in range(8):
            walls.observe(0.006 * i, 0.0, 0.0, touching if i == 3 else values)
        first = walls.sightings
        return walls, first, drive(walls, 0.1, x0=0.10), walls.sightings

    marked, first, corrected, later = two_passes(1000.0)
    plain, plain_first, plain_corrected, plain_later = two_passes(0.0)
    assert marked.observations == plain.observations == 2 and marked.matches == plain.matches == 1
    assert first[0].touched and not later[0].touched  # the later pass came with no contact
    assert corrected == plain_corrected and first[0]._replace(touched=False) == plain_first[0]
    assert marked.contacts == 1 and marked.stats()["wall_contact_readings"] == 1
    assert not plain_first[0].touched and plain.contacts == 0 and "wall_contact_readings" not in plain.stats()


@pytest.mark.parametrize("bad", [{"window": 1}, {"gain": 1.5}, {"sensors": (0, 9)}, {"sensors": ()}])
def test_a_bad_wall_line_option_is_refused(bad):
    with pytest.raises(ValueError):
        WallLineConfig(**bad)


def test_a_line_too_far_off_any_landmark_is_a_new_landmark_not_a_correction():
    walls = WallLines()
    drive(walls, 0.0)
    assert drive(walls, 0.5, x0=0.10) is None  # 0.5 rad > match_angle
    assert walls.matches == 0 and len(walls.normals) == 2


def test_odometry_pairs_each_reading_with_the_pose_of_its_stamp_and_off_is_pure_dead_reckoning():
    """The sim sends Proximity before Encoders of the same stamp: the reading waits for its pose. The robot drives
    straight along the wall twice (counters as the wheels turn), the second time after a heading error was put
    into the integrator; with wall_lines the error shrinks, without it stays."""
    def run(wall_lines: bool) -> float:
        core = OdometryCore(OdometryConfig(wall_lines=wall_lines))
        assert Proximity in core.inputs  # subscribed either way; used only with wall_lines
        drv = FakeBus(core)
        pulses = round(0.006 / (K.MM_PER_PULSE / 1000.0))  # 6 mm a step
        values = right_wall_values()
        left = right = 0
        for k in range(60):
            if k == 30:  # back at the start of the wall, heading off by 0.1 rad (as a drifting odometry would be)
                core.integrator.x, core.integrator.y, core.integrator.theta = 0.0, 0.0, 0.1
            stamp = 0.1 * k
            if wall_lines:
                drv.send(Proximity(stamp=stamp, seq=k, values=values))
            out = drv.send(Encoders(stamp=stamp, seq=k, left=left, right=right))
            left, right = left + pulses, right + pulses
        return abs(out[-1].theta)

    assert run(False) == pytest.approx(0.1)
    assert run(True) < 0.05


def test_a_reading_far_from_any_encoder_stamp_is_not_paired():
    """A reading 0.5 s older than the pose would put the wall where the robot no longer is: counted, not used."""
    core = OdometryCore(OdometryConfig(wall_lines=True))
    bus = FakeBus(core)
    bus.send(Encoders(stamp=1.0, seq=0, left=0, right=0))
    bus.send(Proximity(stamp=0.5, seq=0, values=right_wall_values()))
    bus.send(Proximity(stamp=1.0, seq=1, values=right_wall_values()))  # control: the same stamp is paired
    assert core.unpaired == 1 and core.stats()["unpaired_readings"] == 1 and core.walls.readings == 1


def drive_along_the_wall(config: OdometryConfig, encoders_first: bool) -> list:
    """The drive of the pairing test, each period's two messages in the given order; the Odometry published."""
    core = OdometryCore(config)
    bus = FakeBus(core)
    pulses = round(0.006 / (K.MM_PER_PULSE / 1000.0))
    values = right_wall_values()
    left = right = 0
    for k in range(60):
        if k == 30:
            core.integrator.x, core.integrator.y, core.integrator.theta = 0.0, 0.0, 0.1
        stamp, now = 0.1 * k, 100.0 + 0.1 * k
        pair = [Proximity(stamp=stamp, seq=k, values=values), Encoders(stamp=stamp, seq=k, left=left, right=right)]
        for msg in reversed(pair) if encoders_first else pair:
            bus.send(msg, now)
        left, right = left + pulses, right + pulses
    return [(m.stamp, m.x, m.y, m.theta) for m in bus.of_type(Odometry)]


def test_the_odometry_of_a_stamp_is_the_same_whichever_of_its_two_messages_comes_first():
    """zenoh may deliver a period's Encoders before its Proximity: the pose then waits for the reading, so each
    stamp's Odometry carries the same correction in both orders. Control: without the wait (pair_expect = 0)
    the correction lands one period later when the Encoders come first, and the poses differ."""
    config = OdometryConfig(wall_lines=True)
    proximity_first = drive_along_the_wall(config, encoders_first=False)
    assert len(proximity_first) == 60
    assert drive_along_the_wall(config, encoders_first=True) == proximity_first
    assert abs(proximity_first[-1][3]) < 0.05  # the corrections did happen
    unheld = drive_along_the_wall(OdometryConfig(wall_lines=True, pair_expect=0.0), encoders_first=True)
    assert [p[0] for p in unheld] == [p[0] for p in proximity_first] and unheld != proximity_first


def test_a_pose_waits_for_its_reading_at_most_pair_wait_and_not_at_all_without_readings():
    core = OdometryCore(OdometryConfig(wall_lines=True, pair_wait=0.03))
    bus = FakeBus(core)
    assert bus.send(Encoders(stamp=0.0, seq=0, left=0, right=0), 10.0)  # no reading yet: published at once
    bus.send(Proximity(stamp=0.0, seq=0, values=(0,) * 8), 10.0)
    assert bus.send(Encoders(stamp=0.1, seq=1, left=10, right=10), 10.1) == []  # readings come: it waits
    assert bus.tick(10.12) == []
    released = bus.tick(10.13)
    assert [m.stamp for m in released] == [0.1] and core.stats()["held_timeouts"] == 1
    bus.send(Encoders(stamp=0.2, seq=2, left=20, right=20), 10.2)  # held again ...
    out = bus.send(Encoders(stamp=0.3, seq=3, left=30, right=30), 10.3)  # ... and its reading never came
    assert [m.stamp for m in out] == [0.2]
    assert [m.stamp for m in bus.send(Encoders(stamp=1.5, seq=4, left=40, right=40), 11.5)] == [0.3, 1.5]
    assert core.stats()["held"] == 3 and core.stats()["published"] == 5  # the last one: no reading for 1.4 s
