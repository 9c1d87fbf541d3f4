"""World physics: drive, spin, encoders, collisions, contacts."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from khepera.services.robot import constants as K
from khepera.sim.arena import arena_from_spec, load_arena
from khepera.sim.world import MotionConfig, World

BIG = arena_from_spec({"name": "big", "size": [2.0, 2.0], "start": [1.0, 1.0, 0.0]})
R = K.BODY_RADIUS


def test_straight_drive_matches_pulses():
    w = World(BIG, noise=False)
    obs = w.step(10, 10, duration=1.0)  # 100 ticks x 10 pulses
    assert obs.encoders == (1000, 1000)
    assert obs.pose[0] - 1.0 == pytest.approx(1000 * K.METRES_PER_PULSE)
    assert obs.pose[1] == pytest.approx(1.0) and obs.time == pytest.approx(1.0)
    assert not obs.collided and w.collisions == 0


def test_spin_in_place_turns_by_the_wheel_base_model():
    w = World(BIG, noise=False)
    obs = w.step(-5, 5, duration=0.5)
    dtheta = 2 * 50 * 5 * K.METRES_PER_PULSE / K.WHEEL_BASE
    assert obs.pose[:2] == pytest.approx((1.0, 1.0))
    assert obs.pose[2] == pytest.approx(math.remainder(dtheta, 2 * math.pi))
    assert obs.encoders == (-250, 250)


def test_arc_is_exact():
    w = World(BIG, noise=False, wheel_limit=127)
    w.step(4, 8, duration=1.0)
    vl, vr = 4 * K.METRES_PER_SECOND_PER_UNIT, 8 * K.METRES_PER_SECOND_PER_UNIT
    v, om = (vl + vr) / 2, (vr - vl) / K.WHEEL_BASE
    x = 1.0 + v / om * math.sin(om)
    y = 1.0 + v / om * (1 - math.cos(om))
    assert w.pose[0] == pytest.approx(x, abs=1e-9) and w.pose[1] == pytest.approx(y, abs=1e-9)


def test_speeds_are_clamped_to_the_wheel_limit():
    w = World(BIG, noise=False, wheel_limit=10)
    w.step(50, -127)
    assert w.speeds == (10, -10)


def test_reset_and_counters():
    w = World(load_arena("paper"), seed=1)
    w.step(10, 10, duration=2.0)
    obs = w.reset()
    assert obs.pose == load_arena("paper").start and obs.encoders == (0, 0) and obs.time == 0
    w.set_encoders(5, -7)
    assert w.encoders == (5, -7)
    with pytest.raises(ValueError):
        w.set_pose(0.01, 0.01, 0.0)


def test_noise_is_seeded_and_small():
    a = World(BIG, seed=4).step(10, 10, duration=1.0)
    b = World(BIG, seed=4).step(10, 10, duration=1.0)
    assert a.pose == b.pose and (a.proximity == b.proximity).all()
    assert a.encoders == (1000, 1000)  # encoders count motor rotation
    assert abs(a.pose[0] - 1.08) < 0.01 and a.pose[0] != 1.08


def test_driving_into_a_wall_stops_counts_and_slips():
    arena = load_arena("open")
    w = World(arena, noise=False, wheel_limit=127)
    w.reset((0.15, 0.15, 0.0))
    obs = w.step(127, 127, duration=2.0)
    assert obs.collided and w.collisions == 1
    assert obs.pose[0] == pytest.approx(0.30 - R, abs=1e-6)
    assert 0.30 - obs.pose[0] >= R - 1e-9
    moved = (0.30 - R - 0.15) / K.METRES_PER_PULSE
    commanded = 127 * 200
    slip = MotionConfig().blocked_slip
    expected = moved + slip * (commanded - moved)
    assert obs.encoders[0] == pytest.approx(expected, rel=0.02)
    # pressing on keeps it one contact; backing off and coming back is a second one
    w.step(127, 127)
    assert w.collisions == 1
    w.step(-20, -20, duration=0.5)
    assert not w.in_contact
    w.step(50, 50, duration=1.0)
    assert w.collisions == 2


def test_slides_along_a_wall():
    w = World(load_arena("open"), noise=False)
    w.reset((0.15, 0.30 - R - 0.001, 0.3))  # heading slightly into the top wall
    obs = w.step(10, 10, duration=1.0)
    assert obs.collided
    assert obs.pose[0] > 0.20  # slid along +x
    assert 0.30 - obs.pose[1] >= R - 1e-9


ARENA_NAMES = ["paper", "wall", "maze"]
ARENAS = {n: load_arena(n) for n in ARENA_NAMES}


@settings(max_examples=40, deadline=None)
@given(name=st.sampled_from(ARENA_NAMES), seed=st.integers(0, 10_000),
       cmds=st.lists(st.tuples(st.integers(-127, 127), st.integers(-127, 127),
                               st.sampled_from([0.01, 0.1, 0.5, 3.0])),
                     min_size=1, max_size=8))
def test_never_penetrates_a_wall(name, seed, cmds):
    arena = ARENAS[name]
    rng = np.random.default_rng(seed)
    w = World(arena, seed=seed, wheel_limit=127)
    x, y = arena.random_free_point(rng, margin=R)
    w.reset((x, y, rng.uniform(-math.pi, math.pi)))
    for left, right, duration in cmds:
        obs = w.step(left, right, duration=duration)
        assert arena.clearance(*obs.pose[:2]) >= R - 1e-9
        assert not arena.inside_obstacle(*obs.pose[:2])


def test_long_full_speed_runs_stay_inside():
    arena = load_arena("paper")
    w = World(arena, seed=2, wheel_limit=127)
    rng = np.random.default_rng(2)
    for _ in range(100):
        obs = w.step(*rng.integers(-127, 128, 2), duration=0.3)
        assert arena.clearance(*obs.pose[:2]) >= R - 1e-9
    assert w.collisions > 0


def test_a_reset_of_a_running_sim_gives_its_observation_a_stamp_of_its_own():
    w = World(load_arena("paper"), seed=1)
    before = w.step(10, 10)
    ticks = w.ticks
    after = w.reset(keep_counters=True)  # srv/reset: the robot back at the start, the clock going on
    assert after.pose == load_arena("paper").start and after.pose != before.pose
    assert after.time == pytest.approx(before.time + w.dt) and after.time > before.time  # paired by stamp
    assert w.ticks == ticks  # the simulated motion does not move on
    again = w.step(10, 10)
    assert again.time == pytest.approx(after.time + w.control_period)
    assert w.reset().time == 0  # control: a fresh reset starts the clock again
