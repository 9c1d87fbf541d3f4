"""Goal manager (pure core): holds the active goal, decides when it is reached, records episodes.

Latched goal: the current goal is published on every change and republished
every ``republish_period`` seconds from ``on_tick``, so a subscriber that
starts late learns the goal within a second without a request. Changes made
by a request (``srv/goal``) are queued and go out with the next output call;
``tick_period`` is at most 0.1 s, so that is within 0.1 s.

Goals come from a ``GoalSource``: a callable returning the next ``(x, y)``
(odometry frame, metres) or None when there are no more. ``goal_list`` makes
one from fixed points (``--goal X,Y``, a goal file read by ``load_goals``),
``random_goals`` from a ``sample_goal(rng) -> (x, y)`` callable (e.g. free
space of the sim arena, ``arena.random_free_point``, moved to the odometry
frame with ``to_start_frame``), so the core stays pure. ``srv/goal`` replaces the goal at any time.

Episodes: one per attempt at a goal, counted in odometry updates (the same
observation again, with the same stamp, is not one more), with the
odometry path length and the sim's contacts (``SimPose.collisions`` deltas; 0
without a sim). An attempt ends when the pose is within ``tolerance`` of the
goal (``reached``, success), after ``timeout_steps`` (``timeout``), when the
goal is replaced (``cancelled``), at shutdown (``stopped``), or when the learner's phase (from
``LearnerStep.phase``) changes (``phase``; a new attempt at the same goal
starts with the new label, and a reached goal is re-activated so that a test
run follows a learning run, as in the paper).

After a success, per ``at_goal``:
- ``next``: the next goal from the source becomes active (the reached one is
  published as ``reached`` first); with none left, the goal stays ``reached``;
- ``stop``: the goal stays ``reached`` (the learner stops);
- ``continue``: the goal stays ``active`` and the robot keeps moving around it
  (the paper's behaviour); the attempt counts as one success and no new
  attempt starts until the phase or the goal changes.
After a timeout the goal is abandoned: ``next`` moves on (the old goal is
published ``cancelled``), ``stop`` cancels it, ``continue`` starts a new
attempt at the same goal.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from khepera.protocol import Episode, Goal, GoalRequest, LearnerStep, Message, Odometry, ProtocolError, SimPose, validate
from khepera.protocol.messages import ARENA_LIMIT, INT32, TOLERANCE_RANGE

from khepera.services.node.core import Core, ServiceError

Point = tuple[float, float]
GoalSource = Callable[[], "Point | None"]
AT_GOAL = ("next", "stop", "continue")
MAX_CONTACTS_PER_POSE = 100  # a larger rise of SimPose.collisions between two poses is forged or broken: ignored


def within(x: float, y: float, goal: Goal) -> bool:
    """The rule that decides a goal is reached: the pose (odometry frame) strictly within its tolerance."""
    return math.hypot(x - goal.x, y - goal.y) < goal.tolerance


@dataclass(frozen=True)
class GoalConfig:
    tolerance: float = 0.03  # [m] reached when the odometry pose is closer than this
    at_goal: str = "next"  # after a success: "next", "stop" or "continue" (module docstring)
    timeout_steps: int = 0  # [odometry updates] per attempt; 0: no timeout
    republish_period: float = 1.0  # [s] latched republish of the current goal
    max_path_step: float = 0.2  # [m] a larger pose jump (odometry origin reset) adds no path length
    initial_phase: str = "learn"  # label of attempts before the first LearnerStep

    def __post_init__(self):
        if self.at_goal not in AT_GOAL:
            raise ValueError(f"at_goal must be one of {', '.join(AT_GOAL)}, got {self.at_goal!r}")
        if not TOLERANCE_RANGE[0] <= self.tolerance <= TOLERANCE_RANGE[1]:
            raise ValueError(f"tolerance must be within {TOLERANCE_RANGE[0]} .. {TOLERANCE_RANGE[1]} [m]")
        if self.timeout_steps < 0:
            raise ValueError("timeout_steps must be >= 0 (0: no timeout)")
        if not self.republish_period > 0:
            raise ValueError("republish_period must be > 0 [s]")


def parse_goal(text: str) -> Point:
    """``"X,Y"`` (metres) to a point; ValueError on anything else."""
    parts = text.replace(" ", "").split(",")
    if len(parts) != 2:
        raise ValueError(f"a goal is X,Y in metres, got {text!r}")
    x, y = float(parts[0]), float(parts[1])
    if not (abs(x) <= ARENA_LIMIT and abs(y) <= ARENA_LIMIT):  # also refuses nan and inf
        raise ValueError(f"goal coordinates must be finite and within ±{ARENA_LIMIT:g} m, got {text!r}")
    return x, y


def load_goals(path: str | Path) -> list[Point]:
    """A goal file: ``.json`` (a list of [x, y] or {"x", "y"}), ``.toml`` (``goals = [[x, y], ...]``),
    else text with one ``x,y`` per line (blank lines and ``#`` comments ignored)."""
    path = Path(path)
    text = path.read_text()
    if path.suffix == ".json":
        items = json.loads(text)
    elif path.suffix == ".toml":
        items = tomllib.loads(text).get("goals", [])
    else:
        lines = (line.split("#", 1)[0].strip() for line in text.splitlines())
        return [parse_goal(line) for line in lines if line]
    return [_point(item) for item in items]


def _point(item) -> Point:
    if isinstance(item, dict):
        return parse_goal(f"{item['x']},{item['y']}")
    return parse_goal(",".join(str(v) for v in item))


def to_start_frame(point: Point, start: tuple[float, float, float]) -> Point:
    """An arena point in the odometry frame of a robot started at ``start`` = (x, y, theta) [m, m, rad]."""
    dx, dy = point[0] - start[0], point[1] - start[1]
    c, s = math.cos(start[2]), math.sin(start[2])
    return c * dx + s * dy, -s * dx + c * dy


def goal_list(points: Iterable[Point]) -> GoalSource:
    """The points in order, then None."""
    it = iter(list(points))
    return lambda: next(it, None)


def random_goals(sample_goal: Callable[[np.random.Generator], Point], seed: int = 0,
                 count: int | None = None) -> GoalSource:
    """``count`` goals (None: endless) drawn by ``sample_goal`` from a seeded Generator."""
    rng = np.random.default_rng(seed)
    drawn = 0

    def source() -> Point | None:
        nonlocal drawn
        if count is not None and drawn >= count:
            return None
        drawn += 1
        x, y = sample_goal(rng)
        return float(x), float(y)

    return source


@dataclass
class _Attempt:
    phase: str
    steps: int = 0
    path_length: float = 0.0  # [m]
    collisions: int = 0


class GoalCore(Core):
    """Odometry, SimPose, LearnerStep in; Goal (latched) and Episode out; serves srv/goal."""

    name = "goals"
    inputs = (Odometry, SimPose, LearnerStep)

    def __init__(self, config: GoalConfig = GoalConfig(), source: GoalSource | None = None):
        self.config = config
        self.tick_period = min(0.1, config.republish_period)
        self.source = source or (lambda: None)
        self.phase = config.initial_phase
        self.goal: Goal | None = None
        self.attempt: _Attempt | None = None
        self.counts = {"goals": 0, "episodes": 0, "successes": 0, "failures": 0, "implausible_contacts": 0}
        self._pending: list[Message] = []
        self._last_pose: Point | None = None
        self._last_stamp: float | None = None  # of the last odometry: a repeated stamp is not a step
        self._sim_collisions: int | None = None
        self._last_republish: float | None = None
        self._next_goal()

    # -- inputs -------------------------------------------------------------------------------------

    def on_message(self, msg: Message, now: float) -> list[Message]:
        if isinstance(msg, Odometry):
            self._on_odometry(msg)
        elif isinstance(msg, SimPose):
            self._on_sim_pose(msg)
        elif isinstance(msg, LearnerStep):
            self._set_phase(msg.phase)
        return self._flush(msg.stamp)

    def on_tick(self, now: float) -> list[Message]:
        out = self._flush(now)
        if self._last_republish is None or now - self._last_republish >= self.config.republish_period:
            self._last_republish = now
            if self.goal is not None and not any(isinstance(m, Goal) for m in out):
                out.append(self._stamped(self.goal, now))
        return out

    def on_stop(self, now: float) -> list[Message]:
        """A started attempt is closed as failed with reason ``stopped``."""
        if self.attempt is not None and self.attempt.steps:
            self._close(False, "stopped")
        return self._flush(now)

    def _on_odometry(self, msg: Odometry) -> None:
        pose, last = (msg.x, msg.y), self._last_pose
        repeat = msg.stamp == self._last_stamp  # the same observation again (a lockstep sim's idle republish)
        self._last_pose, self._last_stamp = pose, msg.stamp
        if self.attempt is None:
            return
        self.attempt.steps += not repeat
        if last is not None:
            step = math.hypot(pose[0] - last[0], pose[1] - last[1])
            self.attempt.path_length += step if step <= self.config.max_path_step else 0.0
        if within(pose[0], pose[1], self.goal):
            self._reached()
        elif self.config.timeout_steps and self.attempt.steps >= self.config.timeout_steps:
            self._timed_out()

    def _on_sim_pose(self, msg: SimPose) -> None:
        last, self._sim_collisions = self._sim_collisions, msg.collisions
        if self.attempt is None or last is None or msg.collisions <= last:
            return
        if msg.collisions - last > MAX_CONTACTS_PER_POSE:
            self.counts["implausible_contacts"] += 1  # a forged or broken count: not the attempt's contacts
            return
        self.attempt.collisions = min(self.attempt.collisions + msg.collisions - last, INT32[1])

    def _set_phase(self, phase: str) -> None:
        if phase == self.phase:
            return
        self.phase = phase
        if self.attempt is not None and self.attempt.steps == 0:
            self.attempt.phase = phase  # nothing happened yet: relabel
            return
        self._close(False, "phase")
        if self.goal is not None and self.goal.status != "cancelled":
            self._set_goal(self.goal.id, self.goal.x, self.goal.y, self.goal.tolerance, count=False)

    # -- goal and attempt transitions ---------------------------------------------------------------

    def _reached(self) -> None:
        self._close(True, "reached")
        mode = self.config.at_goal
        if mode == "continue":
            return  # stays active, no new attempt until the phase or the goal changes
        self._publish_status("reached")
        if mode == "next":
            self._next_goal()  # with none left the goal stays reached

    def _timed_out(self) -> None:
        self._close(False, "timeout")
        mode = self.config.at_goal
        if mode == "continue":
            self.attempt = _Attempt(self.phase)
            return
        self._publish_status("cancelled")
        if mode == "next":
            self._next_goal()

    def _next_goal(self) -> None:
        point = self.source()
        if point is not None:
            self._set_goal(self._new_id(), point[0], point[1], self.config.tolerance)

    def _new_id(self) -> int:
        return 0 if self.goal is None else self.goal.id + 1

    def _set_goal(self, goal_id: int, x: float, y: float, tolerance: float, count: bool = True) -> None:
        self.goal = Goal(id=goal_id, x=x, y=y, tolerance=tolerance, status="active")
        self.attempt = _Attempt(self.phase)
        self.counts["goals"] += count
        self._pending.append(self.goal)

    def _publish_status(self, status: str) -> None:
        self.goal = Goal(id=self.goal.id, x=self.goal.x, y=self.goal.y, tolerance=self.goal.tolerance, status=status)
        self._pending.append(self.goal)

    def _close(self, success: bool, reason: str) -> None:
        a, self.attempt = self.attempt, None
        if a is None:
            return
        self.counts["episodes"] += 1
        self.counts["successes" if success else "failures"] += 1
        self._pending.append(Episode(
            goal_id=self.goal.id, phase=a.phase, success=success, steps=a.steps,
            path_length=a.path_length, collisions=a.collisions, reason=reason,
        ))

    def _flush(self, stamp: float) -> list[Message]:
        out = [self._stamped(m, stamp) for m in self._pending]
        self._pending.clear()
        return out

    @staticmethod
    def _stamped(msg: Message, stamp: float) -> Message:
        return replace(msg, stamp=stamp)

    def outside(self) -> float:
        """[m] how far the last odometry pose lies outside the tolerance circle of the goal an open attempt pursues
        (negative: inside; inf: no open attempt or no pose yet), the distance ``within`` judges."""
        if self.attempt is None or self.goal is None or self._last_pose is None:
            return math.inf
        x, y = self._last_pose
        return math.hypot(x - self.goal.x, y - self.goal.y) - self.goal.tolerance

    # -- requests and stats -------------------------------------------------------------------------

    def requests(self):
        return {GoalRequest: self._serve_goal}

    def _serve_goal(self, request: GoalRequest) -> dict:
        tolerance = request.tolerance or self.config.tolerance
        try:  # the request's ranges are checked at decode; this checks the goal it makes (e.g. tolerance)
            validate(Goal(id=0, x=request.x, y=request.y, tolerance=tolerance, status="active"))
        except ProtocolError as exc:
            raise ServiceError(str(exc)) from None
        if self.goal is not None and self.goal.status == "active":
            self._close(False, "cancelled")
            self._publish_status("cancelled")
        self._set_goal(self._new_id(), request.x, request.y, tolerance)
        g = self.goal
        return {"id": g.id, "x": g.x, "y": g.y, "tolerance": g.tolerance, "status": g.status}

    def stats(self) -> dict:
        goal = self.goal
        return {**self.counts, "phase": self.phase, "goal_id": -1 if goal is None else goal.id,
                "goal_status": "" if goal is None else goal.status}
