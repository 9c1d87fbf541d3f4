"""The goal manager at its boundaries, with every counter and status checked (exact values).

Written against the mutants that survived test_goals.py (docs/testing.md): reached at exactly the tolerance,
a path step of exactly the cap, a contact rise of exactly the plausible limit, goals off the x axis, the
counters after two events, the statuses and episodes of each transition, and the refusal texts.
"""

from __future__ import annotations

import numpy as np
import pytest

from khepera.protocol import Episode, Goal, GoalRequest, SimPose
from khepera.services.node.core import FakeBus
from khepera.services.goals import GoalConfig, GoalCore, load_goals, parse_goal, random_goals, to_start_frame

from .test_goals import bus_with, odo, step, walk_to

FRESH = {"goals": 0, "episodes": 0, "successes": 0, "failures": 0, "implausible_contacts": 0}


def contacts(bus, *counts):
    for c in counts:
        bus.send(SimPose(x=0.0, y=0.0, theta=0.0, collided=False, collisions=c))


# ---- configuration, parsing, sources ---------------------------------------------------------------

@pytest.mark.parametrize("bad, text", [
    ({"at_goal": "halt"}, "at_goal must be one of next, stop, continue, got 'halt'"),
    ({"tolerance": 1.5}, "tolerance must be within 0.001 .. 1.0 [m]"),
    ({"timeout_steps": -1}, "timeout_steps must be >= 0 (0: no timeout)"),
    ({"republish_period": 0}, "republish_period must be > 0 [s]"),
])
def test_config_refusals_say_why(bad, text):
    with pytest.raises(ValueError) as exc:
        GoalConfig(**bad)
    assert str(exc.value) == text


def test_tolerance_range_edges_are_allowed():
    assert (GoalConfig(tolerance=0.001).tolerance, GoalConfig(tolerance=1.0).tolerance) == (0.001, 1.0)


def test_parse_goal_drops_every_space_and_takes_the_arena_edge():
    assert parse_goal("- 0.25, 1 .5") == (-0.25, 1.5)
    assert parse_goal("10,-10") == (10.0, -10.0)
    with pytest.raises(ValueError) as exc:
        parse_goal("1")
    assert str(exc.value) == "a goal is X,Y in metres, got '1'"
    with pytest.raises(ValueError) as exc:
        parse_goal("0,10.5")
    assert str(exc.value) == "goal coordinates must be finite and within ±10 m, got '0,10.5'"


def test_load_goals_comments_and_a_toml_without_goals(tmp_path):
    (tmp_path / "g.txt").write_text("0.1,0.2 # first # of two\n")
    (tmp_path / "g.toml").write_text("title = 'none'\n")
    assert load_goals(tmp_path / "g.txt") == [(0.1, 0.2)] and load_goals(tmp_path / "g.toml") == []


def test_to_start_frame_takes_x_from_x_and_y_from_y():
    assert to_start_frame((1.0, 2.0), (0.5, -0.25, 0.0)) == (0.5, 2.25)


def test_random_goals_give_exactly_count_draws_of_seed_0_by_default():
    def sample(rng):
        return rng.uniform(-1, 1), rng.uniform(-1, 1)

    rng = np.random.default_rng(0)
    assert random_goals(sample)() == tuple(float(v) for v in sample(rng))
    for count in (1, 2, 3):
        source = random_goals(sample, count=count)
        assert [source() is None for _ in range(count + 1)] == [False] * count + [True]
    endless = random_goals(sample, count=None)
    assert all(endless() is not None for _ in range(5))


# ---- stats and counters ------------------------------------------------------------------------------

def test_stats_without_and_with_a_goal():
    core = GoalCore()
    assert core.stats() == {**FRESH, "phase": "learn", "goal_id": -1, "goal_status": ""}
    core = bus_with((0.5, 0.0), (0.0, 0.5)).core
    assert core.stats() == {**FRESH, "goals": 1, "phase": "learn", "goal_id": 0, "goal_status": "active"}


def test_counters_count_each_goal_episode_and_outcome():
    bus = bus_with((0.5, 0.0), (0.5, 0.0), (0.0, 0.5), timeout_steps=30)
    walk_to(bus, 0.5)  # reached
    for k in range(30):  # the second goal is already reached: reached again at once
        bus.send(odo(0.5, 0.0, stamp=2.0 + 0.1 * k))
        if bus.core.goal.id == 2:
            break
    for k in range(30):  # the third times out
        bus.send(odo(0.5, 0.0, stamp=10.0 + 0.1 * k))
    stats = bus.core.stats()
    assert (stats["goals"], stats["episodes"], stats["successes"], stats["failures"]) == (3, 3, 2, 1)


def test_implausible_contact_rises_are_counted_and_a_rise_of_exactly_the_limit_is_not():
    bus = bus_with((0.5, 0.0))
    contacts(bus, 60, 70, 170, 271, 373)  # +10, +100 (plausible), +101, +102 (not)
    walk_to(bus, 0.5)
    assert bus.of_type(Episode)[-1].collisions == 110 and bus.core.stats()["implausible_contacts"] == 2


# ---- odometry: path and reach --------------------------------------------------------------------------

def test_path_length_counts_y_and_a_step_of_exactly_the_cap():
    bus = bus_with((0.0, 0.75), max_path_step=0.25)
    for y in (0.0, 0.125, 0.375, 0.75):  # steps 0.125, 0.25 (the cap: counted), 0.375 (over it: not)
        bus.send(odo(0.0, y))
    assert bus.of_type(Episode)[-1].path_length == 0.375


def test_reached_only_closer_than_the_tolerance_in_both_axes():
    bus = bus_with((0.0, 0.5), tolerance=0.125)
    bus.send(odo(0.0, 0.0))  # on the goal's x, 0.5 away in y
    bus.send(odo(0.0, 0.375))  # exactly the tolerance away: not reached
    assert bus.of_type(Episode) == []
    bus.send(odo(0.0, 0.4))
    assert bus.of_type(Episode)[-1].success


# ---- transitions --------------------------------------------------------------------------------------

def test_a_tick_stamps_queued_outputs_with_its_time():
    bus = FakeBus(GoalCore())
    bus.call(GoalRequest(x=0.1, y=0.2))
    assert [(type(m).__name__, m.stamp) for m in bus.tick(5.0)] == [("Goal", 5.0)]


def test_stop_and_phase_change_without_a_goal_do_nothing():
    bus = FakeBus(GoalCore())
    assert bus.core.on_stop(1.0) == []
    bus.send(step("test"))
    assert bus.core.phase == "test" and bus.core.goal is None and bus.core.stats()["episodes"] == 0


def test_a_phase_change_reactivates_a_goal_without_counting_it_again_but_not_a_cancelled_one():
    bus = bus_with((0.5, 0.0), at_goal="stop")
    walk_to(bus, 0.5)
    bus.send(step("test"))
    assert (bus.core.goal.status, bus.core.stats()["goals"]) == ("active", 1)
    bus = bus_with((0.5, 0.0), at_goal="stop", timeout_steps=2)
    walk_to(bus, 0.1, n=2)  # timed out: cancelled
    bus.send(step("test"))
    assert bus.core.goal.status == "cancelled" and bus.core.attempt is None


def test_a_timeout_with_continue_starts_a_new_attempt_in_the_phase():
    bus = bus_with((0.5, 0.0), at_goal="continue", timeout_steps=2)
    bus.send(step("test"))
    walk_to(bus, 0.1, n=4)
    assert [(e.reason, e.phase, e.steps) for e in bus.of_type(Episode)] == [("timeout", "test", 2)] * 2
    assert bus.core.goal.status == "active" and [g.status for g in bus.of_type(Goal)] == ["active"]


def test_a_goal_request_cancels_the_active_attempt_as_a_failure():
    bus = bus_with((0.5, 0.0))
    bus.send(odo(0.0, 0.0))
    bus.call(GoalRequest(x=0.0, y=0.5))
    bus.tick(1.0)  # the request's outputs go out with the next output call
    (ep,) = bus.of_type(Episode)
    assert (ep.success, ep.reason, ep.steps) == (False, "cancelled", 1)
    assert bus.call(GoalRequest(x=11.0, y=0.0)) == {"ok": False, "error": "khepera.Goal/1.x: 11.0 is outside -10 .. 10"}
