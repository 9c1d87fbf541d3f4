import pytest

from khepera.protocol import Obstacle, Proximity, validate
from khepera.services.node.core import FakeBus
from khepera.services.obstacles import CW, Avoider, ObstacleConfig, ObstacleCore, ObstacleDetector

CLEAR = (0,) * 8


def reading(**sensors):
    """8 values from s0=.., s7=.. keywords."""
    values = [0] * 8
    for name, v in sensors.items():
        values[int(name[1:])] = v
    return tuple(values)


def test_sums_and_thresholds():
    det = ObstacleDetector()
    near, front, back, *_ = det.detect((500, 500, 500, 500, 500, 500, 400, 400))
    assert (near, front, back) == (False, 3000, 800)
    assert det.detect((500, 500, 500, 500, 500, 501, 0, 0))[0] is True
    assert det.detect(reading(s6=501, s7=500))[0] is True
    assert det.detect(reading(s6=500, s7=500))[0] is False


def test_clear_drives_forward():
    assert Avoider()(CLEAR) == (5, 5)


@pytest.mark.parametrize("values", [reading(s0=800, s1=800), reading(s0=1023), reading(s1=600, s2=300)])
def test_obstacle_on_left_turns_right(values):
    left, right = Avoider()(values)
    assert left > right


@pytest.mark.parametrize("values", [reading(s5=800, s4=800), reading(s5=1023), reading(s4=600, s3=300)])
def test_obstacle_on_right_turns_left(values):
    left, right = Avoider()(values)
    assert right > left


def test_back_obstacle_pushes_forward():
    left, right = Avoider()(reading(s6=900, s7=900))
    assert left > 5 and right > 5


def test_symmetric_front_spins_in_place_consistently():
    av = Avoider()
    wall = reading(s1=300, s2=700, s3=700, s4=300)
    first = av(wall)
    assert first[0] == -first[1] != 0
    for k in range(20):  # small asymmetric noise must not flip the direction
        noisy = reading(s1=300 + 40 * (k % 2), s2=700, s3=700, s4=300 + 40 * (1 - k % 2))
        assert av(noisy) == first
    assert av.spins == 1


def test_spin_direction_persists_until_front_clears():
    av = Avoider()
    assert av(reading(s2=900, s3=900)) == (-5, 5)  # a tie: the configured first direction, CCW
    direction = av.spin
    av(reading(s3=900, s4=900))  # the obstacle swings to the other side while spinning: keep going
    assert av.spin == direction
    av(reading(s4=100))  # front clear
    assert av.spin == 0
    av(reading(s2=800, s3=800))  # next tie: the last direction again
    assert av.spin == direction


CORRIDOR = reading(s0=600, s1=300, s2=100, s3=100, s4=300, s5=600)  # both walls near, nothing ahead


def test_spin_ends_when_front_pair_clears_in_corridor():
    av = Avoider()
    assert av(reading(s1=400, s2=900, s3=900, s4=400)) == (-5, 5)
    left, right = av(CORRIDOR)  # the 45-degree sensors still see the walls: drive along
    assert av.spin == 0 and left == right > 0
    old = Avoider(ObstacleConfig(corridor_exit=False))
    old(reading(s1=400, s2=900, s3=900, s4=400))
    assert old(CORRIDOR) == (-5, 5)  # the old exit waits for sensors 1-4


def test_spin_goes_on_with_a_wall_on_one_side_only():
    av = Avoider()
    av(reading(s2=900, s3=900))
    assert av(reading(s0=600, s1=300, s2=100, s3=100)) == (-5, 5)  # a corner's side wall at 45 degrees


def test_corridor_alone_does_not_spin():
    assert Avoider()(CORRIDOR) == (3, 3)


def test_spin_away_from_the_more_activated_side():
    av = Avoider()
    assert av(reading(s0=1000, s1=1000, s2=950, s3=900)) == (5, -5)  # blocked, left worse: clockwise
    av.reset()
    assert av(reading(s5=1000, s4=1000, s3=950, s2=900)) == (-5, 5)


def test_first_tie_direction_configurable():
    av = Avoider(ObstacleConfig(first_turn=CW))
    av(reading(s2=900, s3=900))
    assert av.spin == CW


def test_outputs_clamped_to_limit():
    for values in [(1023,) * 8, reading(s0=1023, s1=1023), reading(s5=1023, s4=1023), reading(s6=1023, s7=1023)]:
        for limit in (10, 3):
            det = ObstacleDetector(ObstacleConfig(wheel_limit=limit))
            _, _, _, left, right = det.detect(values)
            assert isinstance(left, int) and isinstance(right, int)
            assert abs(left) <= limit and abs(right) <= limit


def test_spin_speed_clamped_to_limit():
    av = Avoider(ObstacleConfig(spin_speed=8, wheel_limit=4))
    assert max(map(abs, av(reading(s2=1000, s3=1000)))) == 4


@pytest.mark.parametrize("bad", [{"left_weights": (1.0,) * 6}, {"first_turn": 0}, {"exit_level": 0.5}])
def test_config_checked(bad):
    with pytest.raises(ValueError):
        ObstacleConfig(**bad)


def test_core_publishes_one_obstacle_per_proximity():
    bus = FakeBus(ObstacleCore())
    bus.send(Proximity(stamp=1.5, values=(600,) * 6 + (0, 0)))
    bus.send(Proximity(stamp=1.6, values=CLEAR))
    first, second = bus.of_type(Obstacle)
    assert (first.stamp, first.near, first.front_sum) == (1.5, True, 3600)
    assert (second.stamp, second.near, second.avoid_left, second.avoid_right) == (1.6, False, 5, 5)
    assert first.proximity == (600,) * 6 + (0, 0) and second.proximity == tuple(CLEAR)  # the readings, forwarded
    for msg in (first, second):
        validate(msg)
    assert bus.core.stats()["readings"] == 2 and bus.core.stats()["near"] == 1
