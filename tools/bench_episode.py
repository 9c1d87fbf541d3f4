"""One bench run in-process: the simulator, odometry, obstacle detector and a policy, as the stack wires them.

Per control step (0.1 s): the sim applies the wheel command; the odometry core
integrates the encoder counters (odometry frame: origin = the start pose of
the phase); the obstacle core turns the IR readings into (near, avoidance
action); the policy sees the odometry pose, the detector's output and the goal
transformed into the odometry frame. Success is judged on the sim's ground
truth: the robot centre within the goal tolerance in the arena frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from khepera.services.goals import to_start_frame
from khepera.services.obstacles import ObstacleConfig, ObstacleDetector
from khepera.services.odometry import OdometryConfig, OdometryIntegrator
from khepera.sim.world import World


@dataclass
class Leg:
    """Test-phase measurements of one goal attempt."""

    goal: tuple[float, float]
    success: bool = False
    steps: int = 0  # steps taken (to the goal when successful)
    path_length: float = 0.0  # [m] ground truth
    contacts: int = 0
    takeovers: int = 0  # steps in which obstacle avoidance chose the action
    trace: list = field(default_factory=list)


def to_frame(start, point) -> tuple[float, float]:
    """Arena-frame point [m] into the odometry frame of ``start`` (x, y, theta): the goal manager's transform."""
    return to_start_frame(point, start)


def odom_bounds(arena, start) -> tuple[float, float, float, float]:
    """Bounding box [m] of the arena in the odometry frame of ``start``."""
    xmin, ymin, xmax, ymax = arena.bounds
    pts = np.array([to_frame(start, p) for p in ((xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax))])
    return (*pts.min(axis=0), *pts.max(axis=0))


class Stack:
    """The sim plus the odometry and obstacle cores, stepped in lockstep."""

    def __init__(self, arena, seed: int):
        self.arena = arena
        self.world = World(arena, seed=seed, noise=True, control_period=0.1)
        self.detector = ObstacleDetector(ObstacleConfig())
        self.start_phase()

    def start_phase(self, pose=None) -> None:
        """Robot back at ``pose`` (default: the arena start); odometry origin there."""
        obs = self.world.reset(pose, keep_counters=True)
        self.start = self.world.pose
        self.odometry = OdometryIntegrator(OdometryConfig())
        self.odometry.update(*obs.encoders, obs.time)
        self.detector.avoider.reset()
        self._obs = obs

    def sense(self):
        """(x, y, theta) odometry pose and the detector's (near, avoid_left, avoid_right)."""
        o = self.odometry
        near, _, _, left, right = self.detector.detect([int(v) for v in self._obs.proximity])
        return (o.x, o.y, o.theta), near, left, right

    def step(self, left: int, right: int) -> float:
        """Apply a wheel command for one control period; returns the ground-truth distance moved [m]."""
        x0, y0, _ = self.world.pose
        self._obs = self.world.step(left, right)
        self.odometry.update(*self._obs.encoders, self._obs.time)
        x1, y1, _ = self.world.pose
        return math.hypot(x1 - x0, y1 - y0)

    def at(self, goal, tolerance: float) -> bool:
        x, y, _ = self.world.pose
        return math.hypot(x - goal[0], y - goal[1]) <= tolerance


def run_learning(stack: Stack, policy, goal_source, steps: int) -> dict:
    """Learning phase of ``steps`` steps; ``goal_source()`` gives the goal (called again when reached)."""
    stack.start_phase()
    policy.reset_episode()
    goal = goal_source(None)
    tol = stack.arena.goal_tolerance
    reached = takeovers = 0
    contacts0 = stack.world.collisions
    for _ in range(steps):
        (x, y, th), near, al, ar = stack.sense()
        gx, gy = to_frame(stack.start, goal)
        res = policy.act(x, y, th, gx, gy, near, al, ar, "learn")
        takeovers += res.avoiding
        stack.step(res.left, res.right)
        if stack.at(goal, tol):
            reached += 1
            goal = goal_source(goal)
    return {"learn_reached": reached, "learn_contacts": stack.world.collisions - contacts0,
            "learn_takeovers": takeovers}


def run_test(stack: Stack, policy, goal, steps: int, trace: bool = False) -> Leg:
    """Test phase from the arena start towards ``goal`` (arena frame), at most ``steps`` steps."""
    stack.start_phase()
    policy.reset_episode()
    leg = Leg(goal=tuple(goal))
    contacts0 = stack.world.collisions
    gx, gy = to_frame(stack.start, goal)
    for i in range(steps):
        if stack.at(goal, stack.arena.goal_tolerance):
            leg.success = True
            break
        (x, y, th), near, al, ar = stack.sense()
        res = policy.act(x, y, th, gx, gy, near, al, ar, "test")
        leg.takeovers += res.avoiding
        leg.path_length += stack.step(res.left, res.right)
        leg.steps = i + 1
        if trace:
            leg.trace.append((*stack.world.pose, res.winner, res.q, res.avoiding))
    else:
        leg.success = stack.at(goal, stack.arena.goal_tolerance)
    leg.contacts = stack.world.collisions - contacts0
    return leg
