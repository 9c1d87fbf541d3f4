"""Every message of the wire contract (``PROTOCOL.md``), one frozen dataclass each.

Each class names its key suffix under ``khepera/<robot>/``, its schema name and
its fields with type, unit and range; who publishes and subscribes each is
declared in ``protocol/graph.py``. Nothing else in the project defines
a message. Unknown fields on the wire are ignored (the contract only ever
adds fields); missing, mistyped or out-of-range fields are a ProtocolError.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from khepera.protocol.fields import spec

PI = math.pi
INT32 = (-(2**31), 2**31 - 1)
WHEEL_WIRE_LIMIT = 127  # the D command's range; the configured limit (default 10) is applied by the robot side
ARENA_LIMIT = 10.0  # [m] |x|, |y| of a goal or a placed pose: the arenas are under a few metres
TOLERANCE_RANGE = (0.001, 1.0)  # [m] a goal's reach tolerance


@dataclass(frozen=True, kw_only=True)
class Message:
    """Fields every message carries: ``stamp`` and ``seq``."""

    SUFFIX: ClassVar[str] = ""
    SCHEMA: ClassVar[str] = ""
    DOC: ClassVar[str] = ""

    stamp: float = spec("float", "publisher's clock: wall time, or simulated time in the simulator", unit="s", default=0.0,
                        required=True)
    seq: int = spec("int", "per publisher (per source on shared keys), from 0, +1 per message", lo=0, default=0,
                    required=True)


@dataclass(frozen=True, kw_only=True)
class Proximity(Message):
    SUFFIX = "sensors/proximity"
    SCHEMA = "khepera.Proximity/1"
    DOC = "The 8 IR proximity readings (N command)."
    values: tuple[int, ...] = spec(
        "int[]",
        "0 left 90°, 1 left 45°, 2 front-left, 3 front-right, 4 right 45°, 5 right 90°, 6 back-right, 7 back-left",
        unit="Khepera IR units",
        lo=0,
        hi=1023,
        length=8,
    )


@dataclass(frozen=True, kw_only=True)
class Encoders(Message):
    SUFFIX = "sensors/encoders"
    SCHEMA = "khepera.Encoders/1"
    DOC = "Wheel position counters (H command)."
    left: int = spec("int", "left wheel position counter", unit="pulses", lo=INT32[0], hi=INT32[1])
    right: int = spec("int", "right wheel position counter", unit="pulses", lo=INT32[0], hi=INT32[1])


@dataclass(frozen=True, kw_only=True)
class WheelCommand(Message):
    SUFFIX = "cmd/wheels"
    SCHEMA = "khepera.WheelCommand/1"
    DOC = (
        "Wheel speeds (D command). Integers within ±127 are valid on the wire; the driver and the sim"
        " clamp them to their configured limit (default ±10) before they reach the wheels."
    )
    left: int = spec("int", "left wheel speed", unit="pulses / 10 ms", lo=-WHEEL_WIRE_LIMIT, hi=WHEEL_WIRE_LIMIT)
    right: int = spec("int", "right wheel speed", unit="pulses / 10 ms", lo=-WHEEL_WIRE_LIMIT, hi=WHEEL_WIRE_LIMIT)
    source: str = spec("str", "who sent it; seq counts per source", default="user")


@dataclass(frozen=True, kw_only=True)
class Odometry(Message):
    SUFFIX = "odometry"
    SCHEMA = "khepera.Odometry/1"
    DOC = ("Dead-reckoned pose; origin = the pose at start or at the last srv/reset. When the odometry runs with"
           " wall_lines=true, a straight wall the side IR sensors follow again corrects heading and position toward"
           " where that wall was first seen (the landmarks stay across srv/reset: the robot is back at its origin), and"
           " with wheel_calibration=true (off by default) each wheel's scale error is estimated from those walls and"
           " integrated with, and each landmark turned by the error its sightings show;"
           " the pose of a stamp includes the correction from sensors/proximity of the same stamp, so it may be"
           " published up to pair_wait (0.25 s) after its encoders when that reading comes late.")
    x: float = spec("float", "position along the origin's heading", unit="m")
    y: float = spec("float", "position to the origin's left", unit="m")
    theta: float = spec("float", "heading, CCW, 0 along +x", unit="rad", lo=-PI, hi=PI)
    v: float = spec("float", "forward speed", unit="m/s")
    omega: float = spec("float", "turn rate, CCW", unit="rad/s")


@dataclass(frozen=True, kw_only=True)
class Obstacle(Message):
    SUFFIX = "obstacle"
    SCHEMA = "khepera.Obstacle/1"
    DOC = "Obstacle detection from IR sums, with the avoidance controller's wheel speeds."
    near: bool = spec("bool", "front_sum or back_sum above its threshold")
    front_sum: int = spec("int", "sum of sensors 0-5", unit="Khepera IR units", lo=0, hi=6 * 1023)
    back_sum: int = spec("int", "sum of sensors 6-7", unit="Khepera IR units", lo=0, hi=2 * 1023)
    avoid_left: int = spec("int", "avoidance controller, left wheel", unit="pulses / 10 ms", lo=-WHEEL_WIRE_LIMIT, hi=WHEEL_WIRE_LIMIT)
    avoid_right: int = spec("int", "avoidance controller, right wheel", unit="pulses / 10 ms", lo=-WHEEL_WIRE_LIMIT, hi=WHEEL_WIRE_LIMIT)
    proximity: tuple[int, ...] = spec("int[]", "the 8 readings the sums were taken from, in the order of"
                                      " sensors/proximity (empty: not forwarded)", unit="Khepera IR units", lo=0,
                                      hi=1023, default=())


@dataclass(frozen=True, kw_only=True)
class Goal(Message):
    SUFFIX = "goal"
    SCHEMA = "khepera.Goal/1"
    DOC = "The goal manager's current goal, in the odometry frame. Republished once a second (latched)."
    id: int = spec("int", "goal number, from 0", lo=0)
    x: float = spec("float", "goal position", unit="m", lo=-ARENA_LIMIT, hi=ARENA_LIMIT)
    y: float = spec("float", "goal position", unit="m", lo=-ARENA_LIMIT, hi=ARENA_LIMIT)
    tolerance: float = spec("float", "reached when the odometry pose is closer than this", unit="m",
                            lo=TOLERANCE_RANGE[0], hi=TOLERANCE_RANGE[1])
    status: str = spec("enum", "goal state", choices=("active", "reached", "cancelled"))


@dataclass(frozen=True, kw_only=True)
class LearnerStep(Message):
    SUFFIX = "learner/step"
    SCHEMA = "khepera.LearnerStep/1"
    DOC = "One control step of the learner."
    phase: str = spec("enum", "learning or test phase", choices=("learn", "test"))
    step: int = spec("int", "step number within the phase", lo=0)
    reward: float = spec("float", "reinforcement of the last transition (+1 towards the goal, -1 away)")
    q: float = spec("float", "utility Wq of the winning neuron")
    winner: int = spec("int", "index of the winning neuron (-1: none)", lo=-1)
    action: tuple[float, ...] = spec("float[]", "action (a1, a2), normalised wheel speeds", length=2)
    avoiding: bool = spec("bool", "the obstacle avoidance controller chose the action")
    discounted_return: float = spec("float", "discounted cumulative reward of the phase so far")
    goal_id: int = spec("int", "goal the step was taken for (-1: none)", lo=-1, default=-1)


@dataclass(frozen=True, kw_only=True)
class LearnerMap(Message):
    SUFFIX = "learner/map"
    SCHEMA = "khepera.LearnerMap/1"
    DOC = (
        "The learner's map for viewers: the active neurons (odometry frame), their utilities and the learned"
        " links, at most once per second of wall time; stamped like learner/step (the observation's clock)."
    )
    phase: str = spec("enum", "learning or test phase", choices=("learn", "test"))
    step: int = spec("int", "step number within the phase", lo=0)
    neuron: tuple[int, ...] = spec("int[]", "map index of each active neuron", lo=0)
    x: tuple[float, ...] = spec("float[]", "neuron position p, one per active neuron", unit="m")
    y: tuple[float, ...] = spec("float[]", "neuron position p, one per active neuron", unit="m")
    q: tuple[float, ...] = spec("float[]", "utility Wq, one per active neuron")
    link_from: tuple[int, ...] = spec("int[]", "learned transitions: index into the neuron arrays", lo=0)
    link_to: tuple[int, ...] = spec("int[]", "learned transitions: index into the neuron arrays", lo=0)
    winner: int = spec("int", "index into the neuron arrays of the last winner (-1: none)", lo=-1)
    route: tuple[int, ...] = spec("int[]", "the route the learner would follow now from the winner, as indices into"
                                  " the neuron arrays (empty when it has no current plan)", lo=0, default=())
    bounds: tuple[float, ...] = spec("float[]", "workspace xmin, ymin, xmax, ymax (odometry frame)", unit="m",
                                     length=4)
    value: tuple[float, ...] = spec("float[]", "planned utility towards the current goal, one per active neuron"
                                    " (0: no route; empty without replay planning)", default=())


@dataclass(frozen=True, kw_only=True)
class Episode(Message):
    SUFFIX = "episode"
    SCHEMA = "khepera.Episode/1"
    DOC = "One goal attempt, closed when the goal is reached or abandoned."
    goal_id: int = spec("int", "the goal", lo=0)
    phase: str = spec("enum", "learner phase during the attempt", choices=("learn", "test"))
    success: bool = spec("bool", "the goal was reached")
    steps: int = spec("int", "odometry updates during the attempt", lo=0)
    path_length: float = spec("float", "odometry path length", unit="m", lo=0.0)
    collisions: int = spec("int", "sim contacts during the attempt (0 without a sim)", lo=0, hi=INT32[1])
    reason: str = spec("str", "why it ended: reached, timeout, cancelled, phase", default="")


@dataclass(frozen=True, kw_only=True)
class SimPose(Message):
    SUFFIX = "sim/pose"
    SCHEMA = "khepera.SimPose/1"
    DOC = "Ground truth from the simulator, in the arena frame."
    x: float = spec("float", "arena position", unit="m")
    y: float = spec("float", "arena position", unit="m")
    theta: float = spec("float", "heading, CCW, 0 along +x", unit="rad", lo=-PI, hi=PI)
    collided: bool = spec("bool", "the body touched a wall during the last step")
    collisions: int = spec("int", "contacts since start or reset", lo=0, hi=INT32[1], default=0)


@dataclass(frozen=True, kw_only=True)
class Stats(Message):
    SUFFIX = "stats/*"
    SCHEMA = "khepera.Stats/1"
    DOC = "A service's counters, once a second, on stats/<service>."
    service: str = spec("str", "the service name")
    counters: dict = spec("map", "per-key received / invalid / published counts and service figures (e.g. poll_hz)")


TOPICS: tuple[type[Message], ...] = (
    Proximity, Encoders, WheelCommand, Odometry, Obstacle, Goal, LearnerStep, Episode, SimPose, Stats, LearnerMap,
)
BY_SCHEMA = {cls.SCHEMA: cls for cls in TOPICS}
