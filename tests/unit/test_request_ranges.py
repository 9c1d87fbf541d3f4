"""Hostile but well-formed requests and messages: physical ranges, all-or-nothing reset, forged contact counts."""

from __future__ import annotations

import pytest

from khepera import protocol as P
from khepera.services.node.core import FakeBus
from khepera.services.goals import GoalConfig, GoalCore, goal_list, parse_goal
from khepera.services.odometry import OdometryCore
from khepera.sim.service import SimConfig, SimCore

ABSURD = [
    (P.GoalRequest, {"x": 1e300, "y": 0.0}),
    (P.GoalRequest, {"x": 0.1, "y": -11.0}),
    (P.GoalRequest, {"x": 0.1, "y": 0.1, "tolerance": 1e300}),
    (P.GoalRequest, {"x": 0.1, "y": 0.1, "tolerance": 2.0}),
    (P.ResetRequest, {"use_pose": True, "x": 1e300, "y": 0.0}),
    (P.ResetRequest, {"use_pose": True, "x": 0.1, "y": 0.1, "theta": 1e9}),
    (P.Goal, {"id": 0, "x": 1e300, "y": 0.0, "tolerance": 0.03, "status": "active"}),
    (P.Goal, {"id": 0, "x": 0.1, "y": 0.0, "tolerance": 0.0, "status": "active"}),
    (P.SimPose, {"x": 0.0, "y": 0.0, "theta": 0.0, "collided": False, "collisions": 2**40}),
]


@pytest.mark.parametrize("cls, fields", ABSURD)
def test_absurd_values_are_refused_at_decode(cls, fields):
    with pytest.raises(P.ProtocolError):
        P.decode(cls, P.pack({"stamp": 0.0, "seq": 0, **fields}))


def test_goals_and_tolerances_keep_to_the_arena():
    with pytest.raises(ValueError):
        parse_goal("1e300,0")
    with pytest.raises(ValueError):
        GoalConfig(tolerance=5.0)
    bus = FakeBus(GoalCore())
    assert bus.call(P.GoalRequest(x=0.1, y=0.1, tolerance=0.0001))["ok"] is False  # would make an invalid Goal
    assert bus.call(P.GoalRequest(x=0.1, y=0.1, tolerance=0.5))["ok"] is True


def test_forged_contact_counts_make_no_invalid_episode():
    core = GoalCore(GoalConfig(), goal_list([(0.2, 0.0)]))
    bus = FakeBus(core)
    for n in (0, 2**31 - 1, 0, 2**31 - 1, 5, 7):  # forged sim/pose values, each valid on the wire
        bus.send(P.SimPose(x=0.0, y=0.0, theta=0.0, collided=False, collisions=n))
        bus.send(P.Odometry(x=0.0, y=0.0, theta=0.0, v=0.0, omega=0.0))
    bus.send(P.Odometry(x=0.2, y=0.0, theta=0.0, v=0.0, omega=0.0))  # reached: the episode closes
    episodes = bus.of_type(P.Episode)
    assert len(episodes) == 1 and episodes[0].collisions == 2  # the plausible rise only (5 -> 7)
    for msg in bus.outputs:
        P.validate(msg)  # every output can be published
    assert core.stats()["implausible_contacts"] == 2


def test_a_reset_check_changes_nothing_and_says_whether_it_would_work():
    sim = FakeBus(SimCore(SimConfig(arena="paper", noise=False)))
    start = sim.core.world.pose
    refused = sim.call(P.ResetRequest(use_pose=True, x=5.0, y=5.0, check=True))
    accepted = sim.call(P.ResetRequest(use_pose=True, x=0.25, y=0.04, check=True))
    assert refused["ok"] is False and "outside the arena" in refused["error"]
    assert accepted["ok"] is True and accepted["checked"] is True
    assert sim.core.world.pose == start
    odom = FakeBus(OdometryCore())
    assert odom.call(P.ResetRequest(check=True))["checked"] is True
    assert odom.core.origin_resets == 0
    assert odom.call(P.ResetRequest())["ok"] is True and odom.core.origin_resets == 1
