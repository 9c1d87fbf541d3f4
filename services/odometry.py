"""Dead reckoning from the Khepera wheel counters (pure core of the odometry service).

``OdometryIntegrator`` turns counter readings into a pose with the exact-arc
differential-drive model; ``OdometryCore`` wraps it as a service: Encoders in,
Odometry out (same stamp), ``srv/reset`` moves the origin to the current pose.

Robustness rules, all counted in ``stats()``:
- counter deltas are taken modulo 2^32 as signed, so a 32-bit wrap is a small step;
- a counter reset (G,0,0, driver reconnect: both counters jump back near 0) or
  a stamp going backwards (simulator reset) re-references without moving;
- a jump faster than ``max_speed`` over the stamp gap is rejected (no
  Odometry published) and the next reading re-references; the gap that
  bound scales with is capped at ``max_gap``, so a stamp far in the future
  cannot buy a long jump (``stamp + 1e9`` with counters at 1e9 was once
  80 km accepted);
- a stamp more than ``max_stamp_gap`` after the last reading is refused
  (``refused_stamps``) and re-references;
- a gap in ``seq`` is counted and warned about (rate-limited); the readings
  either side are integrated normally unless the jump is impossible.

With ``wall_lines`` (the bench's default; the service's is off, ``--set wall_lines=true`` turns it on:
``khepera demo`` with it on still varied under load, see docs/algorithm.md 10.6) the core also uses the IR
readings: the walls the side sensors follow correct the pose's heading and position toward where those
walls were first seen (``services/wall_lines.py``); without it, plain dead reckoning. The sim and
the driver publish a period's Proximity, then its Encoders, with one stamp; zenoh may hand the two keys to
the core in either order. So the Odometry of a stamp carries the correction of that stamp's reading
whatever the order: Encoders that come first are integrated and held until their reading arrives, at
most ``pair_wait`` seconds (then published without it, ``held_timeouts``), and only while readings come
at all (one in the last ``pair_expect`` seconds).

The defaults (0.08 mm/pulse, 53 mm wheel base, with their sources) come from
``khepera.services.robot.constants``, so the odometry and the simulator cannot disagree.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

from khepera.protocol import Encoders, Odometry, Proximity, ResetRequest
from khepera.services.robot import constants as K
from khepera.services.node.core import Core, LogLimiter
from khepera.services.wall_lines import WallLineConfig, WallLines
from khepera.services.wheel_calibration import Snapshot, WheelCalibration, WheelCalibrationConfig

log = logging.getLogger(__name__)

MM_PER_PULSE = K.MM_PER_PULSE  # [mm / pulse] 0.08, shared with the simulator
WHEEL_BASE = K.WHEEL_BASE  # [m] 0.053, shared with the simulator
MAX_SPEED = K.SPEED_MAX * K.METRES_PER_SECOND_PER_UNIT  # [m/s] 127 units = 1.016 m/s: faster is a glitch
_WRAP = 1 << 32
_HALF = 1 << 31

Pose = tuple[float, float, float, float, float]  # x [m], y [m], theta [rad], v [m/s], omega [rad/s]


@dataclass(frozen=True)
class OdometryConfig:
    mm_per_pulse: float = MM_PER_PULSE  # [mm / pulse]
    wheel_base: float = WHEEL_BASE  # [m]
    max_speed: float = MAX_SPEED  # [m/s] a wheel moving faster than this between two readings is a glitch
    jump_slack: float = 0.005  # [m] added to max_speed * dt, for stamp jitter
    max_gap: float = 1.0  # [s] the wheel travel of one reading is at most max_speed * min(dt, max_gap) + slack
    max_stamp_gap: float = 60.0  # [s] a reading this much after the last one is refused (and re-references)
    reset_band: int = 256  # [pulses] both counters within this of 0 after a jump ...
    reset_jump: int = 512  # [pulses] ... of more than this on a wheel: a counter reset
    warn_interval: float = 5.0  # [s] at most one warning of each kind per interval
    wall_lines: bool = False  # correct the pose from the walls the side IR follows (services/wall_lines.py; the bench's default)
    wheel_calibration: bool = False  # with wall_lines: estimate each wheel's scale error from the wall-line sightings and integrate with it (services/wheel_calibration.py; off here as the wall lines are, on in the bench, docs/algorithm.md 10.6)
    pair_window: float = 0.06  # [s] an IR reading is paired with the pose of an encoder reading at most this far off
    pair_wait: float = 0.25  # [s] (wall clock) Encoders that came before their IR reading wait at most this long for it (the next Encoders end the wait too)
    pair_expect: float = 1.0  # [s] (wall clock) ... and wait at all only if a reading came this recently
    # options of the wall lines and of the wheel calibration (a [walls] / [calibration] table, --set walls.gain=0.3)
    walls: tuple[tuple[str, object], ...] = field(default=(), metadata={"table": WallLineConfig})
    calibration: tuple[tuple[str, object], ...] = field(default=(), metadata={"table": WheelCalibrationConfig})

    def __post_init__(self):
        self.wall_line_config(), self.calibration_config()  # a bad option is refused here, not when the core starts

    def wall_line_config(self) -> WallLineConfig:
        return WallLineConfig(**dict(self.walls))

    def calibration_config(self) -> WheelCalibrationConfig:
        return WheelCalibrationConfig(**dict(self.calibration))


def wrap_angle(theta: float) -> float:
    """Angle in [-pi, pi]."""
    return math.remainder(theta, math.tau)


def pose_error(estimate, truth) -> tuple[float, float]:
    """How far a pose estimate (x, y, theta) is from the true pose in the same frame: ([m] position, [rad] |heading|)."""
    return math.hypot(truth[0] - estimate[0], truth[1] - estimate[1]), abs(wrap_angle(truth[2] - estimate[2]))


def counter_delta(new: int, old: int) -> int:
    """Signed difference of two 32-bit counters (a wrap is a small step)."""
    return (new - old + _HALF) % _WRAP - _HALF


def arc_step(x: float, y: float, theta: float, ds: float, dtheta: float) -> tuple[float, float, float]:
    """Move along an arc of length ``ds`` [m] turning ``dtheta`` [rad] (exact for constant wheel speeds)."""
    half = 0.5 * dtheta
    chord = ds * math.sin(half) / half if abs(half) > 1e-9 else ds
    heading = theta + half
    return x + chord * math.cos(heading), y + chord * math.sin(heading), wrap_angle(theta + dtheta)


class OdometryIntegrator:
    """Pose from successive (left, right, stamp) counter readings; plain floats, no allocation per step."""

    def __init__(self, config: OdometryConfig = OdometryConfig()):
        self.config = config
        self._m_per_pulse = config.mm_per_pulse / 1000.0
        self.rejected_jumps = 0
        self.refused_stamps = 0
        self.resets = 0
        self.scales = (1.0, 1.0)  # (left, right) counted -> true wheel travel (services/wheel_calibration.py)
        self.counted_left = self.counted_right = 0.0  # [m] counted travel of each wheel, never reset
        self.offset = 0.0  # [rad] heading added on top of the counted wheels: the scales' and the core's corrections
        self.scaled = 0.0  # [rad] ... of which the scales' (never reset)
        self.reset()

    def reset(self) -> None:
        """Pose back to the origin; the next reading sets the reference."""
        self.x = self.y = self.theta = self.v = self.omega = 0.0
        self.path_length = 0.0  # [m] travelled since the origin
        self._ref: tuple[int, int, float] | None = None

    def pose(self) -> Pose:
        return self.x, self.y, self.theta, self.v, self.omega

    def totals(self) -> Snapshot:
        """The never-reset totals the wheel calibration's equations are written in."""
        return Snapshot(self.counted_left, self.counted_right, self.offset, self.scaled)

    @property
    def stamp(self) -> float | None:
        """[s] stamp of the last reading integrated (None before the first)."""
        return None if self._ref is None else self._ref[2]

    def update(self, left: int, right: int, stamp: float) -> Pose | None:
        """Integrate one reading; None when the reading was rejected as an impossible jump."""
        ref = self._ref
        self._ref = (left, right, stamp)
        if ref is None:
            return self._stand_still()
        dl = counter_delta(left, ref[0])
        dr = counter_delta(right, ref[1])
        dt = stamp - ref[2]
        if dt < 0.0 or self._is_counter_reset(left, right, dl, dr):
            self.resets += 1
            log.info("wheel counters or clock reset (%d, %d, %.3f s): re-referenced", left, right, stamp)
            return self._stand_still()
        if dt > self.config.max_stamp_gap:
            self.refused_stamps += 1
            return None
        m = self._m_per_pulse
        sl, sr = dl * m, dr * m
        if max(abs(sl), abs(sr)) > self.max_travel(dt):
            self.rejected_jumps += 1
            return None
        self._integrate(sl, sr, dt)
        return self.x, self.y, self.theta, self.v, self.omega

    def max_travel(self, dt: float) -> float:
        """[m] the furthest a wheel can go in ``dt`` [s]: top speed over the gap, the gap capped at max_gap."""
        return self.config.max_speed * min(max(dt, 0.0), self.config.max_gap) + self.config.jump_slack

    def _is_counter_reset(self, left: int, right: int, dl: int, dr: int) -> bool:
        band = self.config.reset_band
        near_zero = abs(left) <= band and abs(right) <= band
        return near_zero and max(abs(dl), abs(dr)) > self.config.reset_jump

    def _stand_still(self) -> Pose:
        self.v = self.omega = 0.0
        return self.x, self.y, self.theta, 0.0, 0.0

    def _integrate(self, sl: float, sr: float, dt: float) -> None:
        self.counted_left += sl
        self.counted_right += sr
        kl, kr = self.scales
        b = self.config.wheel_base
        if kl != 1.0 or kr != 1.0:
            added = ((kr - 1.0) * sr - (kl - 1.0) * sl) / b
            self.offset += added
            self.scaled += added
            sl, sr = sl * kl, sr * kr
        ds = 0.5 * (sl + sr)
        dtheta = (sr - sl) / b
        self.x, self.y, self.theta = arc_step(self.x, self.y, self.theta, ds, dtheta)
        self.path_length += abs(ds)
        if dt > 0.0:
            self.v, self.omega = ds / dt, dtheta / dt
        else:
            self.v = self.omega = 0.0


class OdometryCore(Core):
    """Encoders in, Odometry out; serves srv/reset (origin := current pose). With ``config.wall_lines``, also
    Proximity in: each reading is paired with the pose integrated at its stamp, and a wall-line match corrects
    that pose (``services/wall_lines.py``)."""

    name = "odometry"
    inputs = (Encoders, Proximity)  # the IR readings are used only with wall_lines

    def __init__(self, config: OdometryConfig = OdometryConfig()):
        self.config = config
        self.integrator = OdometryIntegrator(config)
        calibrating = config.wall_lines and config.wheel_calibration
        self.calibration = WheelCalibration(config.wheel_base, config.calibration_config()) if calibrating else None
        self.walls = WallLines(config.wall_line_config()) if config.wall_lines else None
        self._reading: Proximity | None = None  # an IR reading newer than the pose, until its encoders arrive
        self._held: tuple[Odometry, float] | None = None  # Odometry waiting for its stamp's reading, since (now)
        self._reading_at = -math.inf  # [s] (now) when the last IR reading came
        self.unpaired = 0  # IR readings with no encoder reading within pair_window: not used
        self.held = 0  # Odometry held for its reading (the Encoders came first)
        self.held_timeouts = 0  # ... and published without it after pair_wait (or when the next Encoders came)
        self.tick_period = config.pair_wait / 3.0 if config.wall_lines else None
        self.gaps = 0
        self.origin_resets = 0
        self.published = 0
        self._last_seq: int | None = None
        self._warnings = LogLimiter(config.warn_interval)

    def on_message(self, msg: Encoders | Proximity, now: float) -> list[Odometry]:
        if type(msg) is Proximity:
            return self._on_reading(msg, now)
        out = self._release() if self._held is not None else []  # its reading never came: publish it as it is
        self._check_seq(msg.seq, now)
        pose = self.integrator.update(msg.left, msg.right, msg.stamp)
        if pose is None:
            self._warnings.warn(log, "jump", now, "odometry: impossible encoder jump or stamp gap at stamp %.3f "
                                "rejected", msg.stamp)
            return out
        if self._reading is not None and self._reading.stamp <= msg.stamp:
            self._correct(msg.stamp)
        elif self.walls is not None and now - self._reading_at <= self.config.pair_expect:
            self.held += 1  # the reading of this stamp is still on its way: the pose waits for it
            self._held = (self._pose_message(msg.stamp), now)
            return out
        self.published += 1
        return [*out, self._pose_message(msg.stamp)]

    def _pose_message(self, stamp: float, v: float | None = None, omega: float | None = None) -> Odometry:
        """The integrator's pose as the Odometry of ``stamp`` (its own velocities unless given)."""
        i = self.integrator
        return Odometry(stamp=stamp, x=i.x, y=i.y, theta=i.theta, v=i.v if v is None else v,
                        omega=i.omega if omega is None else omega)

    def _on_reading(self, msg: Proximity, now: float) -> list[Odometry]:
        if self.walls is None:
            return []
        self._reading, self._reading_at = msg, now
        stamp = self.integrator.stamp
        if stamp is None or stamp < msg.stamp:  # its encoders are still to come
            return []
        self._correct(stamp)  # the pose at the reading's stamp is already integrated
        if self._held is None:
            return []
        held, _ = self._held
        self._held = None
        self.published += 1
        return [self._pose_message(held.stamp, held.v, held.omega)]  # the corrected pose of the held stamp

    def on_tick(self, now: float) -> list[Odometry]:
        if self._held is not None and now - self._held[1] >= self.config.pair_wait:
            return self._release()
        return []

    def _release(self) -> list[Odometry]:
        """The held Odometry, published without the correction of its reading (which did not come in time)."""
        held, self._held = self._held[0], None
        self.held_timeouts += 1
        self.published += 1
        return [held]

    def _correct(self, stamp: float) -> None:
        """The pending IR reading against the wall-line landmarks, at the current pose (of ``stamp``)."""
        reading, self._reading = self._reading, None
        if stamp - reading.stamp > self.config.pair_window:  # the pose has moved on since the reading
            self.unpaired += 1
            return
        i = self.integrator
        corrected = self.walls.observe(i.x, i.y, i.theta, reading.values)
        if self.calibration is not None and self.walls.sightings:
            self._calibrate(self.walls.sightings)
        if corrected is None:
            return
        i.offset += wrap_angle(corrected[2] - i.theta)
        i.x, i.y, i.theta = corrected

    def _calibrate(self, sightings) -> None:
        """The wall-line sightings into the wheel calibration: new wheel scales, landmarks turned toward the true
        walls (services/wheel_calibration.py)."""
        i = self.integrator
        now = i.totals()
        for seen in sightings:
            self.calibration.sighting(seen.landmark, now, seen.turn, (seen.sensor, seen.bearing), seen.touched)
        i.scales = self.calibration.scales
        for landmark, delta in self.calibration.fixes().items():
            self.walls.turn_landmark(landmark, delta)

    def _check_seq(self, seq: int, now: float) -> None:
        last, self._last_seq = self._last_seq, seq
        if last is not None and seq != last + 1:
            self.gaps += 1
            self._warnings.warn(log, "gap", now, "odometry: encoder seq gap %d -> %d", last, seq)

    def requests(self):
        return {ResetRequest: self._reset}

    def _reset(self, request: ResetRequest) -> dict:
        if request.check:  # nothing here can refuse a reset: the sim's check decides (Bus.call)
            return {"checked": True}
        x, y, theta, _, _ = self.integrator.pose()
        self.integrator.reset()
        self.origin_resets += 1
        if self.walls is not None:  # the landmarks stay: the robot is back at the origin it was started from
            self.walls.clear_windows()
            self._reading = self._held = None
        if self.calibration is not None:
            self.calibration.reset(self.integrator.totals())
        return {"previous": [x, y, theta]}

    def stats(self) -> dict:
        i = self.integrator
        return {
            "gaps": self.gaps, "rejected_jumps": i.rejected_jumps, "refused_stamps": i.refused_stamps,
            "resets": i.resets,
            "origin_resets": self.origin_resets, "published": self.published,
            **({**self.walls.stats(), "unpaired_readings": self.unpaired, "held": self.held,
                "held_timeouts": self.held_timeouts} if self.walls is not None else {}),
            **(self.calibration.stats() if self.calibration is not None else {}),
        }
