"""The obstacle detector and avoider sensor by sensor and at each threshold (exact values).

Written against the mutants that survived test_obstacles.py (docs/testing.md): each sensor gets its own value
(so a wrong index changes a sum or a decision), and each threshold is met exactly by a configuration whose
level is a sensor value over IR_MAX, computed the way the avoider computes it.
"""

from __future__ import annotations

import pytest

from khepera.protocol import Proximity
from khepera.services.node.core import FakeBus
from khepera.services.obstacles import CCW, CW, IR_MAX, Avoider, ObstacleConfig, ObstacleCore, ObstacleDetector

from .test_obstacles import reading

SPIN = {CCW: (-5, 5), CW: (5, -5)}
FLAT = (0.0,) * 8  # no Braitenberg gains: both wheels at the cruise speed, left - right exactly 0


def test_sums_take_each_sensor_once():
    near, front, back, *_ = ObstacleDetector().detect((1, 2, 4, 8, 16, 32, 64, 128))
    assert (near, front, back) == (False, 63, 192)


def test_config_refusals_say_why():
    with pytest.raises(ValueError, match=r"^Braitenberg weights need one entry per sensor \(8\)$"):
        ObstacleConfig(left_weights=(0.0,) * 7)
    with pytest.raises(ValueError, match=r"^first_turn must be 1 \(CCW\) or -1 \(CW\)$"):
        ObstacleConfig(first_turn=0)
    with pytest.raises(ValueError, match=r"^need exit_level < enter_level <= hard_level$"):
        ObstacleConfig(exit_level=0.35, enter_level=0.35)
    assert ObstacleConfig(enter_level=0.8, hard_level=0.8).hard_level == 0.8  # equal levels are allowed


@pytest.mark.parametrize("sensor", [1, 2, 3, 4])
def test_each_front_sensor_alone_engages_the_spin(sensor):
    avoider = Avoider()
    assert avoider(reading(**{f"s{sensor}": 1000})) in SPIN.values() and avoider.spins == 1


def test_the_spin_starts_above_the_hard_level_not_at_it():
    config = ObstacleConfig(hard_level=512 / IR_MAX, enter_level=0.35, balance=0.0)  # balance 0: hard level only
    assert Avoider(config)(reading(s2=512)) not in SPIN.values()
    assert Avoider(config)(reading(s2=513)) == SPIN[CW]


def test_the_spin_starts_above_the_enter_level_not_at_it():
    config = ObstacleConfig(left_weights=FLAT, right_weights=FLAT, enter_level=256 / IR_MAX, balance=1.0)
    assert Avoider(config)(reading(s2=256)) == (5, 5)
    assert Avoider(config)(reading(s2=257)) == SPIN[CW]


def test_a_vehicle_turning_by_exactly_the_balance_does_not_spin():
    config = ObstacleConfig(left_weights=FLAT, right_weights=FLAT, balance=0.0)  # |left - right| = 0 = balance
    assert Avoider(config)(reading(s2=500)) == (5, 5)


def test_every_spin_is_counted():
    avoider = Avoider()
    for _ in range(2):
        avoider(reading(s2=1000))  # engages
        avoider(reading())  # clears
    assert avoider.spins == 2


def spinning(config=ObstacleConfig()) -> Avoider:
    avoider = Avoider(config)
    avoider(reading(s2=1000, s3=1000))
    assert avoider.spin
    return avoider


@pytest.mark.parametrize("values, cleared", [
    (reading(s0=500, s4=500), True),  # walls on both sides seen by 0 and 4, front pair clear: a corridor
    (reading(s1=500, s5=500), True),  # the same walls seen by 1 and 5
    (reading(s0=500, s1=500, s4=10), False),  # the right wall too far: not a corridor
    (reading(s0=500, s4=500, s2=300), False),  # the front pair not clear
    (reading(s0=500, s4=500, s3=300), False),
])
def test_the_corridor_exit_needs_both_walls_and_a_clear_front_pair(values, cleared):
    avoider = spinning()
    assert (avoider(values) not in SPIN.values()) == cleared


def test_the_spin_ends_below_the_exit_level_not_at_it():
    level = 200 / IR_MAX
    config = ObstacleConfig(exit_level=level, corridor_exit=False)
    assert spinning(config)(reading(s2=200)) in SPIN.values()
    assert spinning(config)(reading(s2=199)) not in SPIN.values()
    config = ObstacleConfig(exit_level=level)  # the corridor exit: the front pair at the level is not clear ...
    assert spinning(config)(reading(s0=500, s4=500, s2=200)) in SPIN.values()
    assert spinning(config)(reading(s0=200, s4=500)) not in SPIN.values()  # ... walls at it are walls


@pytest.mark.parametrize("values, turn", [
    (reading(s2=900), CW),  # the left side (0-2) sees more: turn right
    (reading(s2=850, s5=1023), CCW),  # the right side (3-5) sees more: turn left
    (reading(s2=850, s6=1023), CW),  # the back sensors are no side
])
def test_the_spin_turns_away_from_the_more_activated_side(values, turn):
    avoider = Avoider()
    assert avoider(values) == SPIN[turn]


def test_a_side_difference_of_exactly_the_margin_is_no_tie():
    margin = abs(900 / IR_MAX - 800 / IR_MAX)  # as the avoider computes it
    assert Avoider(ObstacleConfig(side_margin=margin))(reading(s2=900, s5=800)) == SPIN[CW]


def test_equal_sides_without_a_tie_margin_turn_left():
    assert Avoider(ObstacleConfig(side_margin=0.0, first_turn=CW))(reading(s2=900, s3=900)) == SPIN[CCW]


def test_core_stats_count_readings_near_and_spins():
    bus = FakeBus(ObstacleCore())
    for values in (reading(s2=1000), reading(), reading(s0=1023, s1=1023, s2=1023)):
        bus.send(Proximity(values=values))
    assert bus.core.stats() == {"readings": 3, "near": 1, "spins": 2}
