"""Odometry and goal manager on the simulator's stream: the goal, given in the arena, is reached there."""

import math

import pytest

arena_mod = pytest.importorskip("khepera.sim.arena")
world_mod = pytest.importorskip("khepera.sim.world")

from khepera.protocol import Encoders, Episode, Goal, SimPose  # noqa: E402
from khepera.services.node.core import FakeBus  # noqa: E402
from khepera.services.goals import GoalConfig, GoalCore, goal_list, to_start_frame  # noqa: E402
from khepera.services.odometry import OdometryCore  # noqa: E402


def steer(odo, goal):
    """Turn towards the goal, drive when roughly facing it [wheel units]."""
    err = math.remainder(math.atan2(goal.y - odo.y, goal.x - odo.x) - odo.theta, math.tau)
    turn = max(-3, min(3, round(6 * err)))
    fwd = 4 if abs(err) < 0.5 else 0
    return fwd - turn, fwd + turn


@pytest.mark.parametrize("seed", [0, 1])
def test_goal_reached_in_arena(seed):
    arena = arena_mod.load_arena("open")
    world = world_mod.World(arena, seed=seed)
    obs = world.reset()
    goals = [to_start_frame(g, arena.start) for g in ((0.26, 0.26), (0.26, 0.04))]
    odometry, manager = FakeBus(OdometryCore()), FakeBus(GoalCore(GoalConfig(at_goal="next"), goal_list(goals)))
    goal = manager.tick(0.0)[0]
    for seq in range(400):
        (odo,) = odometry.send(Encoders(stamp=obs.time, seq=seq, left=obs.encoders[0], right=obs.encoders[1]))
        manager.send(SimPose(stamp=obs.time, x=obs.pose[0], y=obs.pose[1], theta=obs.pose[2],
                             collided=obs.collided, collisions=world.collisions))
        for msg in manager.send(odo):
            if isinstance(msg, Goal) and msg.status == "active":
                goal, arena_goal = msg, (0.26, 0.04)
                assert math.dist(obs.pose[:2], (0.26, 0.26)) < 0.04  # truth agrees with odometry
        if len(manager.of_type(Episode)) == 2:
            break
        obs = world.step(*steer(odo, goal))
    first, second = manager.of_type(Episode)
    assert (first.goal_id, first.success, second.goal_id, second.success) == (0, True, 1, True)
    assert 0.27 < first.path_length < 0.33  # 0.31 m straight, stopping within the tolerance
    assert first.collisions == second.collisions == 0
    assert math.dist(obs.pose[:2], arena_goal) < 0.04
    assert manager.of_type(Goal)[-1].status == "reached"
    assert odometry.core.stats()["gaps"] == 0
