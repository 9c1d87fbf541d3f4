"""One bench run in-process: the service cores the stack runs, on one ``InProcessBus``.

``Stack`` wires ``SimCore``, ``OdometryCore``, ``ObstacleCore``, ``GoalCore``
and ``LearnerCore`` (with the policy under test) as the processes are wired:
sim -> odometry and obstacles -> learner -> sim, and goals between odometry
and the learner. One step = one control period (0.1 s): the bus delivers until
the sim has applied one wheel command. A phase ends as a spent step budget
ends it in the learner (it stops acting; the other cores still get the last
observation), and the next starts the way ``khepera demo`` starts it, through
the cores' requests: ``srv/reset`` (sim back at the start, odometry origin
there), ``srv/goal`` (the test goal in the odometry frame), ``srv/phase``.

The goal manager decides in the odometry frame, as on the robot: a learning
goal is reached (and, with changing goals, replaced) when the odometry says so.
A test leg is judged on ground truth (``sim/pose``) by two rules, the same for
both protocols:

- **success** (the bench's headline): the robot's centre enters the goal's
  tolerance circle within the step budget. The bench ends the leg there, as an
  episodic environment ends an episode; path length, steps, contacts and
  takeovers are those of that moment (SPL's P).
- **stopped** (the robot's own stop, the rule SPL was defined with): the
  goal manager, on the odometry, said the goal was reached, the learner halted
  (as in ``khepera demo``), and the robot's centre came to rest within the
  circle (``stop_steps``, ``stop_path_length``). False when the odometry never
  said so within the budget. The first rule's run keeps a reached test goal
  active (``at_goal`` "continue") so that the robot's own verdict does not
  stop it; the two runs are the same until the odometry first says "reached",
  so the second is a copy of the stack taken at the start of the step in
  which that came (when it came first) or of the first run's end, going on
  with the goal manager saying it.

Before both were reported, the changing-goals legs ended at whichever came
first, the truth entering the circle or the robot stopping itself, and the
fixed-goal legs only by the first rule. Path length, contacts and takeovers
are read from ``sim/pose`` and ``learner/step``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace

import numpy as np

from khepera.protocol import Episode, GoalRequest, LearnerStep, PhaseRequest, ResetRequest, SimPose
from khepera.services.goals import GoalConfig, GoalCore, to_start_frame
from khepera.services.node.inprocess import InProcessBus
from khepera.services.learner import LearnerConfig, LearnerCore
from khepera.services.obstacles import ObstacleCore
from khepera.services.odometry import OdometryConfig, OdometryCore, pose_error
from khepera.sim.service import SimConfig, SimCore
from khepera.sim.world import MotionConfig, World

CONTROL_PERIOD = 0.1  # [s] one bench step
BENCH_WHEEL_BIAS = 0.01  # SD of the per-wheel scale error drawn per seed (1 %)
# the odometry estimates each wheel's scale error from the walls its side IR follows (services/wheel_calibration.py),
# applied once 5 sightings are in the estimate (docs/algorithm.md 10.6); --no-wheel-calibration: the wall lines alone
BENCH_WHEEL_CALIBRATION = True
# [m] a test step that begins this close to the odometry's "reached" is copied first: the robot's own stop parts
# from the copy instead of running the leg again from its start (the wheels move the odometry 8 mm per step at most)
PARTING_MARGIN = 0.015


@dataclass(frozen=True)
class Conditions:
    """The robot and its odometry in a bench run, apart from arena, policy and seed: one object that every kind of
    task (a bench run, a learning curve, the goal-dependence pair) and ``Stack`` take."""

    wheel_bias: float = BENCH_WHEEL_BIAS  # SD of the per-wheel scale error drawn per seed
    wall_lines: bool = True  # the odometry corrects its pose from the walls the side IR follows
    # ... and, with them, estimates each wheel's scale error (services/wheel_calibration.py)
    wheel_calibration: bool = BENCH_WHEEL_CALIBRATION
    # [m] the test goal's tolerance as requested from the goal manager: where the robot's own stop counts it reached
    # (0: the arena's goal tolerance, the success radius)
    stop_tolerance: float = 0.0

    def settings(self) -> dict:
        """What a result's ``settings`` say of the odometry (the calibration runs only with the wall lines)."""
        return {"wall_lines": self.wall_lines, "wheel_calibration": self.wheel_calibration and self.wall_lines,
                "stop_tolerance": self.stop_tolerance}


@dataclass
class Leg:
    """Test-phase measurements of one goal attempt."""

    goal: tuple[float, float]
    success: bool = False
    steps: int = 0  # learner steps taken (to the goal when successful)
    path_length: float = 0.0  # [m] ground truth
    contacts: int = 0
    takeovers: int = 0  # steps in which obstacle avoidance chose the action
    odometry_error: float = 0.0  # [m] odometry estimate against ground truth when the leg ended
    stopped: bool = False  # the robot's own stop: its odometry said the goal was reached, and it came to rest inside
    stop_steps: int = -1  # learner steps until it halted, its last command included (-1: the odometry never said so)
    stop_path_length: float = 0.0  # [m] ground truth until it came to rest
    trace: list = field(default_factory=list)


def to_frame(start, point) -> tuple[float, float]:
    """Arena-frame point [m] into the odometry frame of ``start`` (x, y, theta): the goal manager's transform."""
    return to_start_frame(point, start)


def odom_bounds(arena, start) -> tuple[float, float, float, float]:
    """Bounding box [m] of the arena in the odometry frame of ``start``."""
    xmin, ymin, xmax, ymax = arena.bounds
    pts = np.array([to_frame(start, p) for p in ((xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax))])
    return (*pts.min(axis=0), *pts.max(axis=0))


def _is_sim_pose(msg) -> bool:
    return type(msg) is SimPose


class Stack:
    """The five service cores on one in-process bus; ``learning_goals()`` gives arena-frame goals."""

    def __init__(self, arena, seed: int, policy, learning_goals, *, changing: bool = False,
                 conditions: Conditions = Conditions(), map_period: float = 0.0):
        self.arena, self.start = arena, tuple(arena.start)
        # [m] the test goal's tolerance, as requested (the robot's own stop)
        self.stop_tolerance = conditions.stop_tolerance or arena.goal_tolerance
        world = World(arena, seed=seed, noise=True, control_period=CONTROL_PERIOD,
                      motion=MotionConfig(wheel_bias=conditions.wheel_bias))
        self.sim = SimCore(SimConfig(arena=arena.name, seed=seed, control_period=CONTROL_PERIOD), world=world)
        self.learn_at_goal = "next" if changing else "continue"  # the test phase keeps a reached goal active (start_test)
        self.goals = GoalCore(GoalConfig(tolerance=arena.goal_tolerance, at_goal=self.learn_at_goal),
                              source=lambda start=self.start: to_frame(start, learning_goals()))
        # map_period 0: no viewer in a bench, so no learner/map (planning its route costs tens of ms)
        self.learner = LearnerCore(LearnerConfig(phase="learn", map_period=map_period), policy=policy)
        self.odometry = OdometryCore(OdometryConfig(wall_lines=conditions.wall_lines,
                                                    wheel_calibration=conditions.wheel_calibration))
        # validate=False: the bus only stamps seq; every message these cores publish passes the validating bus
        # unchanged (tests/unit/test_inprocess.py), and the validation was 10 % of a step
        self.bus = InProcessBus([self.goals, self.sim, self.odometry, ObstacleCore(), self.learner], guard=False,
                                validate=False)
        self.bus.taps.append(self._tap)
        self.trace: list | None = None
        self._begin()

    def copy(self) -> Stack:
        """An independent copy (cores, sim state, queued messages) sharing the arena's geometry. The goal manager's
        source of learning goals (a function, with the changing goals' generator) is shared, not copied: a copy
        that learns on draws from the same generator as the original."""
        memo = {id(self.arena): self.arena, id(self.sim.world._walls): self.sim.world._walls}
        return copy.deepcopy(self, memo)

    # -- what the bench reads off the bus -------------------------------------
    def _begin(self) -> None:
        self.pose: SimPose | None = None
        self._previous: SimPose | None = None  # the pose before ``pose``: what the odometry has integrated last
        self.path_length = 0.0  # [m] ground truth since the phase began
        self.steps = self.takeovers = self.reached = 0

    def _tap(self, msg, _source: str) -> None:
        kind = type(msg)
        if kind is SimPose:
            if self.pose is not None:
                self.path_length += math.hypot(msg.x - self.pose.x, msg.y - self.pose.y)
            self._previous, self.pose = self.pose, msg
        elif kind is LearnerStep:
            self.steps += 1
            self.takeovers += msg.avoiding
            if self.trace is not None:
                self.trace.append((self.pose.x, self.pose.y, self.pose.theta, msg.winner, msg.q, msg.avoiding))
        elif kind is Episode:
            self.reached += msg.success

    @property
    def contacts(self) -> int:
        return self.pose.collisions if self.pose is not None else 0

    def odometry_error(self) -> tuple[float, float]:
        """How far the odometry estimate is from ground truth: ([m] position, [rad] |heading|), in the odometry
        frame (the drift since the last ``srv/reset``; the wheel bias makes it grow with the distance driven).
        The true pose is the one of the stamp the odometry integrated last: a step ends when the sim has published
        its pose, before the odometry has its encoders."""
        odo = self.odometry.integrator
        pose = self._previous if self._previous is not None and self._previous.stamp == odo.stamp else self.pose
        truth = (*to_frame(self.start, (pose.x, pose.y)), pose.theta - self.start[2])
        return pose_error((odo.x, odo.y, odo.theta), truth)

    def at(self, goal, tolerance: float) -> bool:
        return math.hypot(self.pose.x - goal[0], self.pose.y - goal[1]) <= tolerance

    # -- driving ---------------------------------------------------------------
    def settle(self) -> None:
        """Let the sim republish its observation (and the goal manager its goal), as an idle stack does."""
        self.bus.advance(self.sim.config.idle_period + CONTROL_PERIOD)

    def step(self) -> bool:
        """One control period; False when the stack has stopped (nothing left to deliver)."""
        self.bus.advance(CONTROL_PERIOD)
        return self.bus.run(until=_is_sim_pose)

    def stop(self) -> None:
        """End the phase as a spent step budget does: the learner stops acting, the rest delivers what is queued."""
        self.learner.halted = True  # what LearnerCore does when its budget is spent, without the zero command
        self.bus.run()

    def start_test(self, goal) -> None:
        """Stop, robot and odometry back at the start, the test goal (odometry frame), test phase. The goal manager
        keeps a reached test goal active: the leg is judged by both rules of the module's text."""
        self.stop()
        self.goals.config = replace(self.goals.config, at_goal="continue")
        replies = self.bus.call(ResetRequest())
        gx, gy = to_frame(self.start, goal)
        replies += self.bus.call(GoalRequest(x=gx, y=gy, tolerance=self.stop_tolerance))
        replies += self.bus.call(PhaseRequest(phase="test"))
        assert len(replies) == 4 and all(r["ok"] for r in replies), f"a phase switch failed: {replies}"
        self._begin()
        self.settle()


def run_learning(stack: Stack, steps: int) -> dict:
    """Learning phase of ``steps`` steps from the stack's current state (the goal manager holds the goal)."""
    steps0, takeovers0, reached0, contacts0 = stack.steps, stack.takeovers, stack.reached, stack.contacts
    if stack.goals.config.at_goal != stack.learn_at_goal:  # learning again after a test
        stack.goals.config = replace(stack.goals.config, at_goal=stack.learn_at_goal)
    if stack.pose is None:
        stack.settle()
    while stack.steps - steps0 < steps and stack.step():
        pass
    position, heading = stack.odometry_error()
    return {"learn_reached": stack.reached - reached0, "learn_contacts": stack.contacts - contacts0,
            "learn_takeovers": stack.takeovers - takeovers0, "learn_odometry_error": position,
            "learn_heading_error": heading}


def run_test(stack: Stack, goal, steps: int, trace: bool = False) -> Leg:
    """Test phase from the arena start towards ``goal`` (arena frame), at most ``steps`` learner steps; judged by
    both rules of the module's text. The two runs are the same until the odometry first says the goal is reached:
    when that came before the bench ended the first run, the robot's own stop goes on from a copy of the stack
    taken at the start of that step (``PARTING_MARGIN``; or, when the odometry came from farther in one step, from
    the copy taken at the start of the leg, run again: the same state and seed either way), there with the goal
    manager saying "reached" and the learner halting, as in ``khepera demo``; otherwise a copy of the first run
    goes on that way. The stack is left where the first rule ended the leg, so a next leg does not depend on the
    second."""
    stack.start_test(goal)
    start = stack.copy()
    stack.trace = [] if trace else None
    leg = Leg(goal=tuple(goal))
    tolerance = stack.arena.goal_tolerance
    own = start if stack.reached else None  # the robot's own stop parts from the first run here (a copy)
    while stack.steps < steps and not stack.at(goal, tolerance):
        # the copy the second run parts from, when the odometry may say "reached" in this step: the same state as the
        # start copy would reach by running again to here (when the odometry jumped farther, that one runs again)
        before = stack.copy() if own is None and stack.goals.outside() <= PARTING_MARGIN else None
        going = stack.step()
        if own is None and stack.reached:
            own = before if before is not None else start
        if not going:
            break
    leg.success = stack.at(goal, tolerance)
    leg.steps, leg.path_length, leg.takeovers = stack.steps, stack.path_length, stack.takeovers
    leg.contacts = stack.contacts
    leg.odometry_error = stack.odometry_error()[0]
    leg.trace = stack.trace or []
    stack.trace = None
    if not stack.reached and stack.steps >= steps:
        return leg  # the budget is spent and the odometry never said "reached": the robot's own stop cannot come
    if own is None:
        own = stack.copy()  # the odometry has not said "reached" yet; a next leg goes on from the first run
    own.goals.config = replace(own.goals.config, at_goal="stop")
    while own.steps < steps and own.step():  # until the learner halts (nothing left to deliver) or the budget
        pass
    if own.reached:
        leg.stopped, leg.stop_steps, leg.stop_path_length = own.at(goal, tolerance), own.steps, own.path_length
    return leg
