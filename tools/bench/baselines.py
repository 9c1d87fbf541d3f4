"""Bench baselines with the learner's interface: ``act(Percept) -> StepResult``.

- ``RandomPolicy``: the paper's a_rand in [-0.2, 0.6] per wheel, every step, both phases.
- ``AvoidancePolicy``: the obstacle detector's Braitenberg vehicle alone (wandering).
- ``TabularQ``: Q-learning on a (x, y, heading) grid of the odometry-frame workspace,
  5 discrete actions, epsilon-greedy, obstacle avoidance near walls (as the learner),
  a progress reward, same step budget.
- ``Reactive``: go-to-goal steering (the graph learner's ``steer``, same speed and
  gain) and the obstacle detector's avoidance action whenever the learners' avoidance
  rule hands it control (``AvoidanceGate`` with graph's and somq's caution options:
  near, or the vehicle turning hard or braking, held 4 steps); no learning. What
  learning adds is measured against it (it is graph with 0 learning steps).
- ``DirectionWalk``: somq's action space, steering and avoidance, with the directions
  drawn at random: one of somq's 8 directions of travel, held ``hold_steps`` steps (and
  redrawn after each avoidance stretch), steered along as somq steers at test
  (``plan.along``), with somq's avoidance rule; no map, no goal, no learning. A control
  for the ablations: what random directions in the same actions reach (docs/algorithm.md 10.5).
- ``PurePursuit``: follows the planner's shortest path (odometry frame) with a
  pure-pursuit controller: shows that the sim allows the path. Given one route
  per goal, it follows the route that ends nearest the goal it is asked for.

They plug into ``LearnerCore(config, policy=...)``, so the bench runs them
through the same learner service as SOM-Q.
"""

from __future__ import annotations

import math

import numpy as np

from khepera.services.somq.avoidance import AvoidanceGate
from khepera.services.somq.config import GRAPH, SOMQ
from khepera.services.somq.map import StepResult
from khepera.services.somq.plan import along, steer
from khepera.services.somq.policy import Percept

WHEEL = 10.0  # [Khepera units] per normalised unit


def _result(a, avoiding=False, reward=0.0, q=float("nan")) -> StepResult:
    left, right = (max(-10, min(10, int(round(v * WHEEL)))) for v in a)
    return StepResult(left, right, reward, q, -1, (float(a[0]), float(a[1])), avoiding, 0.0)


class RandomPolicy:
    def __init__(self, seed=None, low=-0.2, high=0.6):
        self.rng = np.random.default_rng(seed)
        self.low, self.high = low, high

    def reset_episode(self) -> None:
        pass

    def act(self, p: Percept) -> StepResult:
        return _result(self.rng.uniform(self.low, self.high, 2))


class AvoidancePolicy:
    def reset_episode(self) -> None:
        pass

    def act(self, p: Percept) -> StepResult:
        return _result((p.avoid_left / WHEEL, p.avoid_right / WHEEL), avoiding=bool(p.near))


ACTIONS = ((0.5, 0.5), (0.2, 0.5), (0.5, 0.2), (-0.3, 0.3), (0.3, -0.3))  # normalised wheel speeds


class TabularQ:
    """Q(s, a) on cells x cells x headings, alpha / gamma / epsilon fixed."""

    def __init__(self, seed=None, bounds=(-0.3, -0.3, 0.3, 0.3), cells=8, headings=8,
                 alpha=0.3, gamma=0.95, epsilon=0.3, step=0.004):
        self.rng = np.random.default_rng(seed)
        self.bounds, self.cells, self.headings = bounds, cells, headings
        self.alpha, self.gamma, self.epsilon, self.step = alpha, gamma, epsilon, step  # step [m]
        self.q = np.zeros((cells, cells, headings, len(ACTIONS)))
        self.reset_episode()

    def reset_episode(self) -> None:
        self._prev = None  # (state, action index, distance to goal)

    def state(self, x, y, theta) -> tuple[int, int, int]:
        xmin, ymin, xmax, ymax = self.bounds
        i = min(self.cells - 1, max(0, int((x - xmin) / (xmax - xmin) * self.cells)))
        j = min(self.cells - 1, max(0, int((y - ymin) / (ymax - ymin) * self.cells)))
        h = int(((theta % (2 * math.pi)) / (2 * math.pi)) * self.headings) % self.headings
        return i, j, h

    def act(self, p: Percept) -> StepResult:
        x, y, theta, gx, gy, near, avoid_left, avoid_right, phase = p[:9]
        s, dist = self.state(x, y, theta), math.hypot(gx - x, gy - y)
        r = 0.0
        if self._prev is not None:
            ps, pa, pd = self._prev
            r = max(-1.0, min(1.0, (pd - dist) / self.step))
            if phase == "learn":
                target = r + self.gamma * self.q[s].max()
                self.q[ps + (pa,)] += self.alpha * (target - self.q[ps + (pa,)])
        if near:
            self._prev = None
            return _result((avoid_left / WHEEL, avoid_right / WHEEL), avoiding=True, reward=r)
        if phase == "learn" and self.rng.random() < self.epsilon:
            a = int(self.rng.integers(len(ACTIONS)))
        else:
            qs = self.q[s]
            a = int(self.rng.choice(np.flatnonzero(qs == qs.max())))
        self._prev = (s, a, dist)
        return _result(ACTIONS[a], reward=r, q=float(self.q[s + (a,)]))


class Reactive:
    """Steer at the goal; the avoidance action when the learners' avoidance rule hands it control."""

    def __init__(self, speed=0.6, gain=1.2, config=GRAPH):
        self.speed, self.gain, self.config = speed, gain, config
        self.reset_episode()

    def reset_episode(self) -> None:
        self.gate = AvoidanceGate(self.config)

    def act(self, p: Percept) -> StepResult:
        if self.gate(p.near, p.avoid_left, p.avoid_right):
            return _result((p.avoid_left / WHEEL, p.avoid_right / WHEEL), avoiding=True)
        return _result(steer(p.x, p.y, p.theta, p.gx, p.gy, self.speed, self.gain))


class DirectionWalk:
    """A random walk over somq's directions of travel: goal-blind, no learning (see the module's docstring)."""

    def __init__(self, seed=None, config=SOMQ):
        self.rng = np.random.default_rng(seed)
        self.config = config
        self.reset_episode()

    def reset_episode(self) -> None:
        self.gate = AvoidanceGate(self.config)
        self._direction = None
        self._left = 0  # steps the direction is still held

    def act(self, p: Percept) -> StepResult:
        c = self.config
        if self.gate(p.near, p.avoid_left, p.avoid_right):
            self._left = 0  # after the avoidance stretch, a new direction
            return _result((p.avoid_left / WHEEL, p.avoid_right / WHEEL), avoiding=True)
        if self._left == 0:
            self._direction = c.proto_actions[int(self.rng.integers(len(c.proto_actions)))]
            self._left = c.hold_steps
        self._left -= 1
        return _result(along(c, self._direction, p.x, p.y, p.theta, test=True))


class PurePursuit:
    """Follow waypoints [m, odometry frame] with a lookahead point; ``routes``: several, one per goal."""

    def __init__(self, waypoints=(), lookahead=0.03, speed=0.6, gain=1.2, routes=(), avoid=True):
        self.routes = [[tuple(p) for p in r] for r in (routes or [waypoints])]
        self.avoid = avoid  # the same avoidance as the others when near: odometry drift pushes it onto walls
        self.path = self.routes[0]
        self.lookahead, self.speed, self.gain = lookahead, speed, gain
        self.reset_episode()

    def reset_episode(self) -> None:
        self._i = 0
        self._goal = None

    def _choose(self, gx, gy) -> None:
        """The route ending nearest the goal, from its start."""
        self._goal = (gx, gy)
        self.path = min(self.routes, key=lambda r: math.dist(r[-1], (gx, gy)))
        self._i = 0

    def act(self, p: Percept) -> StepResult:
        x, y, theta, gx, gy, near, avoid_left, avoid_right, phase = p[:9]
        if self._goal != (gx, gy):
            self._choose(gx, gy)
        if near and self.avoid:
            return _result((avoid_left / WHEEL, avoid_right / WHEEL), avoiding=True)
        while self._i < len(self.path) - 1 and math.dist(self.path[self._i], (x, y)) < self.lookahead:
            self._i += 1
        tx, ty = self._target((x, y))
        return _result(steer(x, y, theta, tx, ty, self.speed, self.gain))

    def _target(self, here):
        """The point ``lookahead`` beyond the robot's projection on the current segment (or its end)."""
        a, b = self.path[max(0, self._i - 1)], self.path[self._i]
        vx, vy = b[0] - a[0], b[1] - a[1]
        length = math.hypot(vx, vy)
        if length < 1e-9:
            return b
        t = ((here[0] - a[0]) * vx + (here[1] - a[1]) * vy) / length ** 2
        t = min(1.0, max(0.0, t) + self.lookahead / length)
        return (a[0] + t * vx, a[1] + t * vy)
