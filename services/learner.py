"""The SOM-Q learner as a service: odometry + obstacle + goal in, cmd/wheels + learner/step out.

The learner acts once per observation: when an ``odometry`` and an
``obstacle`` message with the same stamp have both arrived (the sim and the
driver stamp proximity and encoders of one reading alike). It follows the
goal manager's ``goal``: with no goal, or a cancelled one, it does not act;
in the test phase a reached goal stops it (zero wheels, once). A budget of
steps per phase (``learn_steps``, ``test_steps``; 0 = none) stops it the
same way until ``srv/phase`` starts a phase again, which is how ``khepera
demo`` sequences the paper's experiment.

The map is saved atomically on ``srv/save``, every ``autosave_period``
seconds while learning, and on exit, when a map file is configured; a map
file that exists at start is loaded, and a corrupt or foreign one is refused.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field

from khepera.protocol import (
    Goal,
    LearnerStep,
    LoadRequest,
    Message,
    Obstacle,
    Odometry,
    PhaseRequest,
    SaveRequest,
    WheelCommand,
)
from khepera.protocol.errors import ConfigError
from khepera.services.somq.policy import Percept

from khepera.services.node.core import Core, ServiceError
from khepera.services.learner_map import MapThrottle, map_message
from khepera.services.goals import within
from khepera.services.map_paths import map_dir_of, resolve_map_file
from khepera.services.somq.map import CONFIGS, DEFAULT_BOUNDS, SomQ, SomQConfig, variant
from khepera.services.somq.store import MapFileError

log = logging.getLogger(__name__)
CLOCK_RESTART = 1.0  # [s] a stamp this far behind the last one means a restarted sim or driver, not a late message


@dataclass(frozen=True)
class LearnerConfig:
    algorithm: str = "graph"  # the SomQ configuration it runs, by name (services/somq/config.py)
    seed: int = 0
    map_path: str = ""  # load at start if it exists; save here
    map_dir: str = ""  # srv/save and srv/load use file names in here ('' = the directory of map_path)
    autosave_period: float = 30.0  # [s] while learning, when map_path is set
    phase: str = "learn"
    learn_steps: int = 0  # stop after this many learning steps (0: never)
    test_steps: int = 0  # stop after this many test steps (0: never)
    bounds: tuple[float, float, float, float] = DEFAULT_BOUNDS  # [m] odometry-frame workspace, for scaling
    source: str = "learner"
    wait: bool = False  # start halted: act only once srv/phase starts a phase
    stop_at_goal: bool = False  # test phase: stop after the command for an observation within the goal's tolerance
    map_period: float = 1.0  # [s] wall time between learner/map messages (0: never)
    # SomQConfig options laid over the named configuration (a [somq] table, --set somq.beta=0.5)
    somq: tuple[tuple[str, object], ...] = field(default=(), metadata={"table": SomQConfig})


def somq_config_of(config: LearnerConfig) -> SomQConfig:
    """The named configuration, or a variant of it with the ``somq`` options (its fingerprint differs)."""
    if config.algorithm not in CONFIGS:
        raise ConfigError(f"unknown learner configuration {config.algorithm!r}; known: {', '.join(CONFIGS)}")
    base = CONFIGS[config.algorithm]
    changes = dict(config.somq)
    if not changes:
        return base
    name = str(changes.pop("name", "")) or base.name + "+" + ",".join(f"{k}={v}" for k, v in sorted(changes.items()))
    return variant(base, name, **changes)


class LearnerCore(Core):
    name = "learner"
    inputs = (Odometry, Obstacle, Goal)

    def __init__(self, config: LearnerConfig = LearnerConfig(), policy=None):
        """``policy``: anything with SomQ's ``act`` and ``reset_episode`` (the bench's baselines); default a SomQ."""
        self.somq_config = somq_config_of(config)  # ValueError: an unknown configuration or a bad option
        if config.phase not in ("learn", "test"):
            raise ValueError(f"phase must be learn or test, not {config.phase!r}")
        self.config = config
        log.info("SOM-Q configuration %s (fingerprint %s)%s", self.somq_config.name, self.somq_config.fingerprint(),
                 f", a variant of {config.algorithm}: {dict(config.somq)}" if config.somq else "")
        self.tick_period = config.autosave_period if config.map_path else None
        self.somq = self._initial_map() if policy is None else policy
        self.phase = config.phase
        self.step = 0
        self.goal: Goal | None = None
        self.odom: Odometry | None = None
        self.obst: Obstacle | None = None
        self.last_stamp = -math.inf
        self.halted = config.wait  # budget spent, goal reached in test, or waiting for srv/phase
        self.dirty = False
        self.counts = {"steps": 0, "saves": 0, "loads": 0, "unpaired": 0, "clock_restarts": 0}
        self.map_throttle = MapThrottle(config.map_period)
        self.now = 0.0  # [s] wall time of the message being handled (learner/map is throttled on it)

    def _initial_map(self) -> SomQ:
        c = self.config
        if c.map_path and os.path.exists(c.map_path):
            somq = SomQ.load(c.map_path, self.somq_config)  # MapFileError: refused, nothing half-loaded
            log.info("loaded the map %s", c.map_path)
            return somq
        return SomQ(self.somq_config, seed=c.seed, bounds=c.bounds)

    # ---- inputs -----------------------------------------------------------
    def on_message(self, msg: Message, now: float) -> list[Message]:
        self.now = now
        if isinstance(msg, Goal):
            return self._on_goal(msg)
        if isinstance(msg, Odometry):
            self.odom = msg
        else:
            self.obst = msg
        if self.odom is None or self.obst is None or abs(self.odom.stamp - self.obst.stamp) > 1e-6:
            return []
        return self._observation(self.odom, self.obst)

    def _observation(self, odom: Odometry, obst: Obstacle) -> list[Message]:
        """Act once per observation stamp (a repeated observation the learner did not act on counts)."""
        if odom.stamp <= self.last_stamp:
            if odom.stamp < self.last_stamp - CLOCK_RESTART:  # the robot side restarted its clock
                log.warning("observation stamps went back %.1f s (sim or driver restarted): following the new clock",
                            self.last_stamp - odom.stamp)
                self.counts["clock_restarts"] += 1
                self.somq.reset_episode()
            else:
                self.counts["unpaired"] += 1
                return []
        out = self._act(odom, obst)
        if out:
            self.last_stamp = odom.stamp
        return out

    def _on_goal(self, goal: Goal) -> list[Message]:
        changed = self.goal is None or goal.id != self.goal.id or (goal.x, goal.y) != (self.goal.x, self.goal.y)
        self.goal = goal
        if changed:
            self.somq.reset_episode()
        if goal.status == "reached" and self.phase == "test" and goal.stamp <= self.last_stamp:
            return self._halt(goal.stamp)
        return []  # a verdict on an observation not acted on yet: _act acts on it, then stops

    def _budget(self) -> int:
        return self.config.learn_steps if self.phase == "learn" else self.config.test_steps

    def _act(self, odom: Odometry, obst: Obstacle) -> list[Message]:
        goal = self.goal
        if self.halted or goal is None or goal.status == "cancelled":
            return []
        judged = goal.status == "reached" and self.phase == "test"
        if judged:
            if abs(odom.stamp - goal.stamp) > 1e-6:
                return self._halt(odom.stamp)
        if judged or (self.phase == "test" and self.config.stop_at_goal and within(odom.x, odom.y, goal)):
            return self._step(odom, obst, goal) + self._halt(odom.stamp)  # the last command: for this observation
        return self._step(odom, obst, goal)

    def _step(self, odom: Odometry, obst: Obstacle, goal: Goal) -> list[Message]:
        res = self.somq.act(Percept(odom.x, odom.y, odom.theta, goal.x, goal.y, obst.near, obst.avoid_left,
                            obst.avoid_right, self.phase, obst.proximity))
        q = res.q if math.isfinite(res.q) else 0.0
        step = LearnerStep(stamp=odom.stamp, phase=self.phase, step=self.step, reward=float(res.reward), q=q,
                           winner=int(res.winner), action=tuple(res.action), avoiding=bool(res.avoiding),
                           discounted_return=float(res.discounted_return), goal_id=goal.id)
        self.step += 1
        self.counts["steps"] += 1
        self.dirty = self.dirty or self.phase == "learn"
        out: list[Message] = [WheelCommand(stamp=odom.stamp, left=res.left, right=res.right, source=self.config.source),
                              step]
        out += self._map(odom.stamp, int(res.winner))
        if self._budget() and self.step >= self._budget():
            log.info("%s phase: %d steps done, stopping the wheels", self.phase, self.step)
            out += self._halt(odom.stamp)
        return out

    def _map(self, stamp: float, winner: int) -> list[Message]:
        """The map for viewers, at most once per ``map_period`` of wall time, and at the first step of a phase."""
        if (not self.config.map_period or not isinstance(self.somq, SomQ)  # a bench baseline has no map
                or not self.map_throttle.due(self.now, force=self.step == 1)):
            return []
        goal = (self.goal.x, self.goal.y) if self.goal is not None else None
        return [map_message(self.somq, stamp=stamp, phase=self.phase, step=self.step, winner=winner, goal=goal)]

    def _halt(self, stamp: float) -> list[Message]:
        if self.halted:
            return []
        self.halted = True
        return [WheelCommand(stamp=stamp, left=0, right=0, source=self.config.source)]

    # ---- ticks and requests -------------------------------------------------
    def on_tick(self, now: float) -> list[Message]:
        if self.dirty:
            try:
                self._save(self.config.map_path)
            except ServiceError as exc:
                log.error("autosave failed: %s", exc)
        return []

    def on_stop(self, now: float) -> list[Message]:
        if self.config.map_path and self.dirty:
            self._save(self.config.map_path)
        return [WheelCommand(stamp=self.last_stamp if math.isfinite(self.last_stamp) else 0.0, left=0, right=0,
                             source=self.config.source)]

    def _save(self, path: str) -> str:
        if not path:
            raise ServiceError("no map file: give a path or start the learner with --map FILE")
        try:
            self.somq.save(path)
        except (OSError, ValueError) as exc:
            raise ServiceError(f"cannot save the map to {path}: {exc}") from None
        self.dirty = False
        self.counts["saves"] += 1
        return path

    def requests(self):
        return {PhaseRequest: self._phase, SaveRequest: self._save_request, LoadRequest: self._load_request}

    def _phase(self, req: PhaseRequest) -> dict:
        if req.phase:
            self.phase, self.step, self.halted = req.phase, 0, False
            self.somq.reset_episode()
            log.info("phase: %s", self.phase)
        return {"phase": self.phase, "step": self.step}

    def _request_path(self, name: str) -> str:
        """The file a request names (services/map_paths.py); '' = the --map file."""
        if not name:
            return self.config.map_path
        return resolve_map_file(name, map_dir_of(self.config.map_dir, self.config.map_path))

    def _save_request(self, req: SaveRequest) -> dict:
        return {"path": self._save(self._request_path(req.path))}

    def _load_request(self, req: LoadRequest) -> dict:
        path = self._request_path(req.path)
        if not path:
            raise ServiceError("no map file: give a path or start the learner with --map FILE")
        try:
            self.somq = SomQ.load(path, self.somq_config)
        except (MapFileError, OSError, ValueError) as exc:
            raise ServiceError(str(exc)) from None
        self.somq.reset_episode()
        self.counts["loads"] += 1
        return {"path": path}

    def stats(self) -> dict:
        return {**self.counts, "phase": self.phase, "step": self.step, "halted": self.halted}
