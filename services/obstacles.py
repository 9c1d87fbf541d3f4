"""Obstacle detection from IR sums and a Braitenberg avoidance controller (pure core).

Detection (paper, section 5): the sums of the front sensors 0-5 and of the
back sensors 6-7; the robot is ``near`` an obstacle when either sum exceeds
its threshold (3000, 1000). The paper's robot reads 1023 at about 2 cm; the
simulator's IR table (RoadNarrows calibration) reads 1023 only at 8 mm, so
there a front sum of 3000 means a wall head-on within about 5 mm and a wall at
the side never reaches it: with random actions the robot touches walls about
12 times per 1000 steps in the paper arena. Thresholds of (1500, 700) bring
that to about 1 (the avoider then drives about 18 % of the steps).

Avoidance: a linear Braitenberg vehicle, ``wheel = cruise + sum_i w_i * s_i / 1023``,
adapted from the Webots Khepera matrix (``braitenberg.c``, speed =
sum w (1 - s/512)). Expanding that form gives a constant forward drive plus a
gain of -2w per unit activation, here (left; right) wheel, sensors 0..7:
(4 6 14 -14 -10 -8 1 1; -8 -10 -14 12 8 4 1 1). The sign pattern is kept: a
sensor excites the wheel on its own side and brakes the other one, so the robot
turns away, and the back pair pushes forward. Changes, checked in the
simulator's arenas: the Webots front pair cancels head-on, so here both front
sensors brake both wheels (a wall ahead slows, then reverses the robot); the
90-degree pair only steers (+-3), so the robot keeps its speed in corridors
barely wider than itself; the matrix is mirror-symmetric; the cruise speed is
moderate (5) instead of saturated.

A symmetric vehicle stalls facing a wall or a corner (left and right pulls
cancel). Symmetry breaker: when the front is blocked (the strongest of sensors
1-4 above ``enter_level``) and the vehicle is not turning clearly (|left - right|
below ``balance``), or the front is very close (above ``hard_level``), the
avoider spins in place. The direction is away from the more activated side,
or, when the sides are nearly balanced, the last direction used. It stays
chosen until the front clears (below ``exit_level``, hysteresis), so the robot
does not dither in corners. A circular robot cannot hit anything by spinning
in place.

Corridor exit (``corridor_exit``): the spin also ends when the front pair
(sensors 2-3) is below ``exit_level`` while both sides see a wall (the
strongest of sensors 0-1 and of 4-5 both at least ``exit_level``), i.e. the
robot faces along a corridor whose walls are both near. In an 8 cm corridor
(the ``maze`` arena, 5.5 cm robot) the 45-degree sensors read about 0.25-0.3
from the side walls at every heading, so a spin that waited for all of sensors
1-4 to clear never ended (842 of 1000 steps spinning alone in the maze at seed
2); now the vehicle drives on along the corridor, steered by its walls. With a
wall on one side only (head-on walls, corners, open arenas) nothing changes;
``corridor_exit=False`` restores the old exit.
"""

from __future__ import annotations

from dataclasses import dataclass

from khepera.protocol import Obstacle, Proximity

from khepera.services.node.core import Core

IR_MAX = 1023  # Khepera IR units
# Gains in wheel units per unit activation (s / 1023), per sensor 0..7 =
# left 90, left 45, front-left, front-right, right 45, right 90, back-right, back-left.
LEFT_WEIGHTS = (3.0, 6.0, 4.0, -14.0, -8.0, -3.0, 2.0, 2.0)
RIGHT_WEIGHTS = (-3.0, -8.0, -14.0, 4.0, 6.0, 3.0, 2.0, 2.0)
CCW, CW = 1, -1  # spin directions: CCW = left wheel back, right wheel forward


@dataclass(frozen=True)
class ObstacleConfig:
    """Detection thresholds and the avoider's parameters (flat, so each can be ``--set``)."""

    front_threshold: int = 3000  # [IR units] sum of sensors 0-5 (paper)
    back_threshold: int = 1000  # [IR units] sum of sensors 6-7 (paper)
    wheel_limit: int = 10  # [wheel units] avoidance outputs clamped to +-this
    left_weights: tuple[float, ...] = LEFT_WEIGHTS  # [wheel units] per unit activation, sensors 0..7
    right_weights: tuple[float, ...] = RIGHT_WEIGHTS  # [wheel units] per unit activation, sensors 0..7
    cruise: float = 5.0  # [wheel units] both wheels with nothing in sight
    enter_level: float = 0.35  # [activation] front blocked: spin if not turning clearly
    hard_level: float = 0.8  # [activation] front very close: spin whatever the vehicle does
    exit_level: float = 0.2  # [activation] front clear: back to the vehicle
    corridor_exit: bool = True  # with walls on both sides the front clears when sensors 2-3 do
    balance: float = 3.0  # [wheel units] |left - right| below this is "not turning clearly"
    side_margin: float = 0.15  # [activation] side difference below this is a tie: keep the last direction
    spin_speed: int = 5  # [wheel units] spin in place at (-d, +d) * spin_speed
    first_turn: int = CCW  # direction of the first tie (CCW = 1, CW = -1)

    def __post_init__(self):
        if len(self.left_weights) != 8 or len(self.right_weights) != 8:
            raise ValueError("Braitenberg weights need one entry per sensor (8)")
        if self.first_turn not in (CCW, CW):
            raise ValueError(f"first_turn must be {CCW} (CCW) or {CW} (CW)")
        if not self.exit_level < self.enter_level <= self.hard_level:
            raise ValueError("need exit_level < enter_level <= hard_level")


def _clamp(value: float, limit: int) -> int:
    return max(-limit, min(limit, int(round(value))))


class Avoider:
    """Braitenberg vehicle with a persistent spin for blocked fronts; ``__call__(values) -> (left, right)``."""

    def __init__(self, config: ObstacleConfig = ObstacleConfig()):
        self.config = config
        self._wl = tuple(w / IR_MAX for w in config.left_weights)
        self._wr = tuple(w / IR_MAX for w in config.right_weights)
        self.reset()

    def reset(self) -> None:
        self.spin = 0  # 0: Braitenberg; CCW or CW: spinning in place until the front clears
        self.last_turn = self.config.first_turn
        self.spins = 0  # how many times the symmetry breaker engaged

    def braitenberg(self, values) -> tuple[float, float]:
        """The plain vehicle's wheel speeds (unclamped floats)."""
        left = right = self.config.cruise
        for s, wl, wr in zip(values, self._wl, self._wr):
            left += wl * s
            right += wr * s
        return left, right

    def __call__(self, values) -> tuple[int, int]:
        c = self.config
        front = max(values[1], values[2], values[3], values[4]) / IR_MAX
        left, right = self.braitenberg(values)
        if self.spin and self._cleared(values, front):
            self.spin = 0
        elif not self.spin and (front > c.hard_level or (front > c.enter_level and abs(left - right) < c.balance)):
            self.spin = self._direction(values)
            self.last_turn = self.spin
            self.spins += 1
        if self.spin:
            speed = min(c.spin_speed, c.wheel_limit)
            return -self.spin * speed, self.spin * speed
        return _clamp(left, c.wheel_limit), _clamp(right, c.wheel_limit)

    def _cleared(self, values, front: float) -> bool:
        """The spin's exit: sensors 1-4 below ``exit_level``, or 2-3 with walls on both sides (``corridor_exit``)."""
        c = self.config
        if front < c.exit_level:
            return True
        walls = min(max(values[0], values[1]), max(values[4], values[5])) / IR_MAX
        return c.corridor_exit and max(values[2], values[3]) / IR_MAX < c.exit_level and walls >= c.exit_level

    def _direction(self, values) -> int:
        """Away from the more activated side; the last direction on a tie."""
        left_side = (values[0] + values[1] + values[2]) / IR_MAX
        right_side = (values[3] + values[4] + values[5]) / IR_MAX
        if abs(left_side - right_side) < self.config.side_margin:
            return self.last_turn
        return CW if left_side > right_side else CCW


class ObstacleDetector:
    """``detect(values) -> (near, front_sum, back_sum, avoid_left, avoid_right)``."""

    def __init__(self, config: ObstacleConfig = ObstacleConfig()):
        self.config = config
        self.avoider = Avoider(config)

    def detect(self, values) -> tuple[bool, int, int, int, int]:
        front_sum = values[0] + values[1] + values[2] + values[3] + values[4] + values[5]
        back_sum = values[6] + values[7]
        near = front_sum > self.config.front_threshold or back_sum > self.config.back_threshold
        left, right = self.avoider(values)
        return near, front_sum, back_sum, left, right


class ObstacleCore(Core):
    """Proximity in, Obstacle out (same stamp), one per reading."""

    name = "obstacles"
    inputs = (Proximity,)

    def __init__(self, config: ObstacleConfig = ObstacleConfig()):
        self.config = config
        self.detector = ObstacleDetector(config)
        self.readings = 0
        self.near_count = 0

    def on_message(self, msg: Proximity, now: float) -> list[Obstacle]:
        near, front_sum, back_sum, left, right = self.detector.detect(msg.values)
        self.readings += 1
        self.near_count += near
        return [Obstacle(
            stamp=msg.stamp, near=near, front_sum=front_sum, back_sum=back_sum, avoid_left=left, avoid_right=right,
            proximity=tuple(msg.values),
        )]

    def stats(self) -> dict:
        return {"readings": self.readings, "near": self.near_count, "spins": self.detector.avoider.spins}
