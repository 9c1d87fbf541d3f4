import json
import math

import pytest

from khepera.protocol import Episode, Goal, GoalRequest, LearnerStep, Odometry, SimPose, validate
from khepera.services.node.core import FakeBus
from khepera.services.goals import (
    GoalConfig, GoalCore, goal_list, load_goals, parse_goal, random_goals, to_start_frame,
)


def odo(x, y, stamp=0.0):
    return Odometry(stamp=stamp, x=x, y=y, theta=0.0, v=0.0, omega=0.0)


def step(phase, stamp=0.0):
    return LearnerStep(stamp=stamp, phase=phase, step=0, reward=0.0, q=0.0, winner=0, action=(0.0, 0.0),
                       avoiding=False, discounted_return=0.0)


def bus_with(*points, **cfg):
    return FakeBus(GoalCore(GoalConfig(**cfg), goal_list(points)))


def walk_to(bus, x, n=10, stamp=0.0):
    """Odometry along +x from 0 to x in n steps."""
    for k in range(1, n + 1):
        bus.send(odo(x * k / n, 0.0, stamp + k * 0.1))


def test_latched_republish_every_period():
    bus = bus_with((0.2, 0.1))
    first = bus.tick(0.0)
    assert [(g.id, g.x, g.y, g.status) for g in first] == [(0, 0.2, 0.1, "active")]
    assert bus.tick(0.5) == []
    assert [g.stamp for g in bus.tick(1.0)] == [1.0]
    assert bus.tick(1.5) == [] and len(bus.tick(2.05)) == 1
    assert bus.core.tick_period <= 0.1


def test_no_goal_publishes_nothing():
    bus = FakeBus(GoalCore())
    assert bus.tick(0.0) == [] and bus.send(odo(0.1, 0.0)) == []


def test_goal_change_published_immediately():
    bus = bus_with((0.2, 0.0))
    bus.tick(0.0)
    reply = bus.call(GoalRequest(x=-0.1, y=0.05))
    assert reply == {"ok": True, "id": 1, "x": -0.1, "y": 0.05, "tolerance": 0.03, "status": "active"}
    out = bus.tick(0.1)  # well before the next republish
    assert [(g.id, g.status) for g in out if isinstance(g, Goal)] == [(0, "cancelled"), (1, "active")]


def test_reached_closes_successful_episode():
    bus = bus_with((0.2, 0.0), tolerance=0.03)
    walk_to(bus, 0.2, n=10)
    (ep,) = bus.of_type(Episode)
    assert (ep.goal_id, ep.phase, ep.success, ep.reason) == (0, "learn", True, "reached")
    assert ep.steps == 9  # at 0.18 m the pose is within 0.03 m
    assert ep.path_length == pytest.approx(0.16)  # from the first pose seen, 0.02 m
    validate(ep)


def test_next_goal_after_success():
    bus = bus_with((0.2, 0.0), (0.0, 0.0))
    walk_to(bus, 0.2)
    goals = [(g.id, g.status) for g in bus.of_type(Goal)]
    assert goals[-2:] == [(0, "reached"), (1, "active")]
    bus.send(odo(0.1, 0.0))
    bus.send(odo(0.01, 0.0))
    assert [(e.goal_id, e.success) for e in bus.of_type(Episode)] == [(0, True), (1, True)]
    assert bus.of_type(Goal)[-1].status == "reached"  # none left: stays reached
    assert bus.core.stats()["successes"] == 2


def test_stop_keeps_goal_reached():
    bus = bus_with((0.2, 0.0), (0.5, 0.5), at_goal="stop")
    walk_to(bus, 0.2)
    assert bus.of_type(Goal)[-1].status == "reached"
    walk_to(bus, 0.0)
    walk_to(bus, 0.2)
    assert len(bus.of_type(Episode)) == 1
    assert [(g.id, g.status) for g in bus.tick(5.0)] == [(0, "reached")]


def test_continue_counts_one_success_and_stays_active():
    bus = bus_with((0.2, 0.0), at_goal="continue")
    walk_to(bus, 0.2)
    for _ in range(5):  # keeps moving around the goal
        bus.send(odo(0.21, 0.01))
        bus.send(odo(0.15, 0.0))
    assert len(bus.of_type(Episode)) == 1
    assert all(g.status == "active" for g in bus.of_type(Goal))


def test_outside_is_the_distance_the_reached_rule_judges_while_an_attempt_is_open():
    bus = bus_with((0.2, 0.0), at_goal="continue", tolerance=0.03)
    assert bus.core.outside() == math.inf  # no pose yet
    bus.send(odo(0.1, 0.0, 0.1))
    assert bus.core.outside() == pytest.approx(0.07)
    bus.send(odo(0.16, 0.0, 0.2))
    assert bus.core.outside() == pytest.approx(0.01) and not bus.of_type(Episode)
    bus.send(odo(0.18, 0.0, 0.3))
    assert len(bus.of_type(Episode)) == 1  # inside: reached
    assert bus.core.outside() == math.inf  # the attempt is closed: no step can say "reached" again


def test_phase_change_closes_episode_and_restarts_same_goal():
    bus = bus_with((0.5, 0.0))
    walk_to(bus, 0.1, n=4)
    bus.send(step("test"))
    (ep,) = bus.of_type(Episode)
    assert (ep.phase, ep.success, ep.reason, ep.steps) == ("learn", False, "phase", 4)
    walk_to(bus, 0.5)
    ep2 = bus.of_type(Episode)[-1]
    assert (ep2.goal_id, ep2.phase, ep2.success) == (0, "test", True)


def test_first_learner_step_relabels_empty_attempt():
    bus = bus_with((0.5, 0.0))
    bus.send(step("test"))
    walk_to(bus, 0.5)
    assert [(e.phase, e.reason) for e in bus.of_type(Episode)] == [("test", "reached")]


def test_phase_change_reactivates_reached_goal():
    bus = bus_with((0.2, 0.0), at_goal="stop")
    walk_to(bus, 0.2)
    bus.send(step("learn"))
    bus.send(step("test"))
    assert bus.of_type(Goal)[-1].status == "active"
    bus.send(odo(0.0, 0.0))
    walk_to(bus, 0.2)
    assert [(e.phase, e.success) for e in bus.of_type(Episode)] == [("learn", True), ("test", True)]


def test_timeout_fails_and_moves_on():
    bus = bus_with((1.0, 0.0), (0.0, 1.0), timeout_steps=5)
    walk_to(bus, 0.1, n=5)
    (ep,) = bus.of_type(Episode)
    assert (ep.success, ep.reason, ep.steps) == (False, "timeout", 5)
    assert [(g.id, g.status) for g in bus.of_type(Goal)][-2:] == [(0, "cancelled"), (1, "active")]


def test_collisions_from_sim_pose_deltas():
    bus = bus_with((0.5, 0.0))
    for k, contacts in enumerate([3, 3, 4, 6, 6]):  # 3 contacts before the attempt's first SimPose
        bus.send(SimPose(x=0.0, y=0.0, theta=0.0, collided=False, collisions=contacts))
        bus.send(odo(0.01 * k, 0.0))
    walk_to(bus, 0.5)
    assert bus.of_type(Episode)[-1].collisions == 3


def test_origin_jump_adds_no_path_length():
    bus = bus_with((0.5, 0.0))
    bus.send(odo(0.3, 0.3))
    bus.send(odo(0.0, 0.0))  # 0.42 m in one update: odometry was reset
    walk_to(bus, 0.5)
    assert bus.of_type(Episode)[-1].path_length == pytest.approx(0.5)


def test_srv_goal_tolerance_and_validation():
    bus = FakeBus(GoalCore())
    assert bus.call(GoalRequest(x=0.1, y=0.2, tolerance=0.05))["tolerance"] == 0.05
    assert bus.call(GoalRequest(x=float("nan"), y=0.0))["ok"] is False


def test_random_goals_seeded():
    def sample(rng):
        return rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1)

    a, b = random_goals(sample, seed=3, count=2), random_goals(sample, seed=3, count=2)
    assert a() == b() and a() == b() and a() is None


def test_stop_closes_started_attempt():
    bus = bus_with((0.5, 0.0))
    walk_to(bus, 0.1, n=2)
    (ep,) = bus.core.on_stop(9.0)
    assert (ep.reason, ep.success, ep.stamp) == ("stopped", False, 9.0)


def test_parse_and_load_goals(tmp_path):
    assert parse_goal(" 0.1, -0.2") == (0.1, -0.2)
    for bad in ("1", "1,2,3", "a,b", "inf,0"):
        with pytest.raises(ValueError):
            parse_goal(bad)
    (tmp_path / "g.txt").write_text("# goals\n0.1,0.2\n\n-0.1, 0 # back\n")
    (tmp_path / "g.json").write_text(json.dumps([[0.1, 0.2], {"x": -0.1, "y": 0}]))
    (tmp_path / "g.toml").write_text("goals = [[0.1, 0.2], [-0.1, 0]]\n")
    for name in ("g.txt", "g.json", "g.toml"):
        assert load_goals(tmp_path / name) == [(0.1, 0.2), (-0.1, 0.0)]


@pytest.mark.parametrize("bad", [{"at_goal": "halt"}, {"tolerance": 0.0}, {"timeout_steps": -1}, {"republish_period": 0}])
def test_config_checked(bad):
    with pytest.raises(ValueError):
        GoalConfig(**bad)


def test_to_start_frame():
    assert to_start_frame((0.04, 0.14), (0.04, 0.04, math.pi / 2)) == pytest.approx((0.1, 0.0))
    assert to_start_frame((0.26, 0.26), (0.04, 0.04, 0.0)) == pytest.approx((0.22, 0.22))


def test_a_repeated_observation_is_not_a_step():
    # the lockstep sim republishes its last observation (same stamp) while idle, e.g. after srv/reset
    counts = []
    for repeat in (True, False):  # False: the control, a new observation each time
        bus = bus_with((0.5, 0.0), timeout_steps=3)
        bus.send(odo(0.0, 0.0, stamp=1.0))
        for k in range(3):
            bus.send(odo(0.0, 0.0, stamp=1.0 if repeat else 1.1 + 0.1 * k))
        counts.append(bus.core.attempt.steps if bus.core.attempt else None)
    assert counts == [1, None]  # the control timed out after 3 steps (the attempt closed)


def test_a_repeat_before_the_first_learner_step_of_a_phase_leaves_the_attempt_empty():
    # the demo's order race: the repeated observation after srv/reset reaches the goal manager before or after
    # the learner's first test step; either way the test attempt counts the same steps, and no learn attempt closes
    for order in ("repeat first", "step first"):
        bus = bus_with((0.5, 0.0))
        walk_to(bus, 0.2)  # learning: the last observation at stamp 1.0
        bus.send(step("learn", 1.0))
        bus.call(GoalRequest(x=0.5, y=0.0))  # a new attempt at the goal (srv/goal after srv/reset)
        msgs = [odo(0.0, 0.0, stamp=1.0), step("test", 1.0)]
        for msg in msgs if order == "repeat first" else msgs[::-1]:
            bus.send(msg)
        walk_to(bus, 0.5, n=5, stamp=1.0)
        episodes = bus.of_type(Episode)
        assert [(e.phase, e.steps, e.reason) for e in episodes[-1:]] == [("test", 5, "reached")], order
        assert all(e.reason != "phase" for e in episodes), order
