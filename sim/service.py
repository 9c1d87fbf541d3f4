"""The simulator as a service: the same keys as the driver, plus ground truth on ``sim/pose``.

Two clocks:

- **lockstep** (default): time advances one control period per ``cmd/wheels``
  received, then the observation is published. A loop (sim -> odometry and
  obstacles -> learner -> sim) then runs as fast as the processes answer, and
  reproducibly from the seed. When no command arrives for ``idle_period`` wall
  seconds, the sim publishes its last observation again (same stamp, nothing
  simulated, no random draw), so a late or waiting subscriber gets one and the
  run does not depend on wall-clock timing; the watchdog is moot in lockstep,
  where time does not pass without commands.
- **real time** (``rate``): every 1/rate wall seconds the world advances by
  the elapsed time and publishes; wheels stop when no command came for
  ``cmd_timeout`` seconds (the PROTOCOL.md watchdog).

Stamps are simulated seconds. ``srv/reset`` places the robot (the arena's
start unless a pose is given) and zeroes the contact count; with ``check`` it
only says whether it could (the first phase of an all-or-nothing reset).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from khepera.protocol import Encoders, Message, Proximity, ResetRequest, SimPose, WheelCommand
from khepera.services.node.core import Core, ServiceError
from khepera.services.stale import is_stale

from khepera.sim.arena import load_arena
from khepera.sim.world import Observation, World

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimConfig:
    arena: str = "paper"  # shipped arena name or file
    seed: int = 0
    noise: bool = True
    lockstep: bool = True
    rate: float = 20.0  # [Hz] real-time mode: publish rate
    control_period: float = 0.1  # [s] lockstep: simulated time per wheel command
    cmd_timeout: float = 0.5  # [s] real-time watchdog
    idle_period: float = 1.0  # [s] lockstep: wall time without commands before a stopped step
    wheel_limit: int = 10  # [pulse / 10 ms]
    publish_sensors: bool = True  # False when a serial emulation (pty) feeds a driver instead


def observation_messages(obs: Observation, collisions: int, sensors: bool = True) -> list[Message]:
    """The messages of one observation: what the driver would publish, plus ground truth."""
    out: list[Message] = []
    if sensors:
        out += [Proximity(stamp=obs.time, values=tuple(map(int, obs.proximity.tolist()))),
                Encoders(stamp=obs.time, left=int(obs.encoders[0]), right=int(obs.encoders[1]))]
    x, y, th = obs.pose
    out.append(SimPose(stamp=obs.time, x=x, y=y, theta=th, collided=bool(obs.collided), collisions=collisions))
    return out


class SimCore(Core):
    name = "sim"
    inputs = (WheelCommand,)

    def __init__(self, config: SimConfig = SimConfig(), world: World | None = None):
        self.config = config
        self.world = world or World(load_arena(config.arena), seed=config.seed, noise=config.noise,
                                    control_period=config.control_period, wheel_limit=config.wheel_limit)
        self.tick_period = config.idle_period if config.lockstep else 1.0 / config.rate
        self.last_cmd = None  # wall time of the last command
        self.last_tick = None
        self.stopped_by_watchdog = False
        self.counts = {"commands": 0, "steps": 0, "idle_repeats": 0, "watchdog_stops": 0, "stale_commands": 0}
        self.last = self.world.observe()

    def _publish(self, obs: Observation) -> list[Message]:
        self.last = obs
        return observation_messages(obs, self.world.collisions, self.config.publish_sensors)

    def on_message(self, msg: WheelCommand, now: float) -> list[Message]:
        self.counts["commands"] += 1
        if is_stale(msg.stamp, self.world.time, self.config.cmd_timeout):  # by simulated time (services/stale.py)
            self.counts["stale_commands"] += 1
            return []
        self.last_cmd = now
        if not self.config.lockstep:
            self.world.set_speeds(msg.left, msg.right)
            self.stopped_by_watchdog = False
            return []
        obs = self.world.step(msg.left, msg.right)
        self.counts["steps"] += 1
        return self._publish(obs)

    def on_tick(self, now: float) -> list[Message]:
        if self.config.lockstep:
            if self.last_cmd is not None and now - self.last_cmd < self.config.idle_period:
                return []
            self.last_cmd = now
            self.counts["idle_repeats"] += 1
            return self._publish(self.last)
        return self._real_time_tick(now)

    def _real_time_tick(self, now: float) -> list[Message]:
        if self.last_cmd is not None and now - self.last_cmd > self.config.cmd_timeout and not self.stopped_by_watchdog:
            moving = self.world.speeds != (0, 0)
            # logged on every silence, also when the last command was already a stop (the fault tests read it)
            log.warning("no cmd/wheels for %.2f s: stopping the wheels%s", self.config.cmd_timeout,
                        "" if moving else " (already at rest)")
            self.counts["watchdog_stops"] += moving
            self.world.set_speeds(0, 0)
            self.stopped_by_watchdog = True
        elapsed = 1.0 / self.config.rate if self.last_tick is None else min(now - self.last_tick, 0.5)
        self.last_tick = now
        obs = self.world.step(*self.world.speeds, duration=max(elapsed, self.world.dt))
        self.counts["steps"] += 1
        return self._publish(obs)

    def on_stop(self, now: float) -> list[Message]:
        self.world.set_speeds(0, 0)
        return []

    def requests(self):
        return {ResetRequest: self._reset}

    def _reset(self, req: ResetRequest) -> dict:
        reply, obs = reset_world(self.world, req)
        if obs is not None:
            self.last = obs
        return reply

    def stats(self) -> dict:
        return {**self.counts, "sim_time": self.world.time, "collisions": self.world.collisions,
                "arena": self.world.arena.name}


def reset_world(world: World, req: ResetRequest) -> tuple[dict, object | None]:
    """srv/reset on ``world`` (the zenoh sim's and the pty sim's): the reply, and the new observation (None for a
    check, the first phase of an all-or-nothing reset that only says whether it would work)."""
    pose = (req.x, req.y, req.theta) if req.use_pose else None
    if req.check:
        if pose is not None and not world.arena.is_free(req.x, req.y, world.radius - 1e-9):
            raise ServiceError(f"pose ({req.x:.3f}, {req.y:.3f}) overlaps a wall or lies outside the arena")
        return {"server": "sim", "checked": True}, None
    try:
        obs = world.reset(pose, keep_counters=True)
    except ValueError as exc:
        raise ServiceError(str(exc)) from None
    world.collisions = 0
    x, y, th = world.pose
    return {"server": "sim", "x": x, "y": y, "theta": th}, obs
