"""Heading and position corrections for dead reckoning from the walls the side IR sensors follow.

A per-wheel scale error of 1 % turns the odometry's heading by about 0.3 rad per metre driven straight: after a
1000-step learning phase the median heading error is 0.5 rad, and a map learned in that frame no longer matches the
one the test starts in. Walls are the only external reference the robot senses. While a side sensor (left or right
90 deg) reads a surface, the points it sees along the track, in the odometry frame, lie on a line; a window of them
that is long enough and straight enough is a *wall-line observation*: an oriented line (its normal points toward
the robot, so the two faces of a thin wall are different lines) with an offset.

The first observation of a line becomes a landmark; a later one that matches a landmark (normal within
``match_angle``, the observed points within ``match_offset`` of the line) turns the pose by ``gain`` of the angle
between them, about the observed points, and moves it by ``gain_position`` of the remaining offset along the
landmark's normal. A landmark keeps the frame it was first seen in, so the drift between two visits of one wall is
taken out; early landmarks, seen with little drift, hold the frame of the start. With the wheel calibration
(``services/wheel_calibration.py``) the odometry also turns each landmark by the error its sightings show
(``turn_landmark``), toward the true wall. A reading at ``contact_level`` or above on any sensor (a contact) marks
the sightings of the windows it came in (``Sighting.touched``): they correct the pose as any other, and the
calibration leaves them out of its estimate. No map of the arena is given: the
landmarks are what the robot itself sensed. Straight walls are assumed; a curved wall yields no observation (its
window is not straight), so it corrects nothing.

The frame of the landmarks is the odometry origin: a ``srv/reset`` keeps them, as the paper places the robot back at
its start ``(0, 0)`` before the test, and the learner's map is in the same frame.

Measured (docs/algorithm.md 10.6): at 1 % per-wheel bias the median heading error after a 1000-step learning phase
falls from about 0.5 to 0.1 rad. The gains are fixed: a Kalman variant (the pose's uncertainty growing with the
wheel travel, landmarks refined) was closer offline with exact wheels and worse in the closed loop.

Pure logic, no zenoh: ``OdometryCore`` calls ``observe`` with each IR reading and its own pose.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

from khepera.services.robot.ir_range import reading_distance, sensor_point


@dataclass(frozen=True)
class WallLineConfig:
    level: float = 200.0  # [IR units] a reading at least this high is a surface (about 37 mm on the calibration)
    window: int = 8  # consecutive readings of one sensor fitted as one line
    min_span: float = 0.04  # [m] the window's points must spread at least this far along the line
    max_rms: float = 0.0015  # [m] ... and lie this close to it (RMS): a corner or a glancing reading is no line
    match_angle: float = 0.3  # [rad] an observation matches a landmark whose normal is this close ...
    match_offset: float = 0.025  # [m] ... and whose line passes this close to the observed points
    gain: float = 0.4  # fraction of the angle to the matched landmark taken out per observation
    gain_position: float = 0.4  # fraction of the offset to the matched landmark taken out per observation
    sensors: tuple[int, ...] = (0, 1, 4, 5)  # the side sensors (left 90, left 45, right 45, right 90 deg)
    contact_level: float = 1000.0  # [IR units] a reading this high on any sensor (a surface within about 1 cm: a contact) marks the sightings of the windows it came in (``touched``); the corrections are the same (0: nothing is marked)

    def __post_init__(self):
        if self.window < 2 or self.min_span < 0 or self.max_rms < 0 or self.match_angle <= 0 or self.match_offset <= 0:
            raise ValueError("wall lines: window >= 2, min_span, max_rms >= 0, match_angle, match_offset > 0")
        if not 0.0 <= self.gain <= 1.0 or not 0.0 <= self.gain_position <= 1.0:
            raise ValueError("wall lines: gain and gain_position are fractions in [0, 1]")
        if not self.sensors or any(not 0 <= int(s) <= 7 for s in self.sensors):
            raise ValueError(f"wall lines: sensors are IR sensor numbers 0-7, not {self.sensors!r}")


def fit_line(points) -> tuple[tuple[float, float], tuple[float, float], float, float]:
    """Total least squares line through ``points`` (rows whose first two values are x, y [m]): (centroid, unit
    direction, span along it [m], RMS distance from it [m]). The 2x2 scatter matrix's eigenvectors in closed form."""
    n = len(points)
    mx = sum(p[0] for p in points) / n
    my = sum(p[1] for p in points) / n
    sxx = sum((p[0] - mx) ** 2 for p in points)
    syy = sum((p[1] - my) ** 2 for p in points)
    sxy = sum((p[0] - mx) * (p[1] - my) for p in points)
    angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)  # the major axis
    ux, uy = math.cos(angle), math.sin(angle)
    minor = max(0.0, 0.5 * (sxx + syy) - math.hypot(0.5 * (sxx - syy), sxy))  # sum of squares across the line
    along = [(p[0] - mx) * ux + (p[1] - my) * uy for p in points]
    return (mx, my), (ux, uy), max(along) - min(along), math.sqrt(minor / n)


class Sighting(NamedTuple):
    """A wall-line observation of a landmark: its first (``turn`` 0) or a match."""

    landmark: int
    turn: float  # [rad] from the observed line to the landmark's stored one (of which ``gain`` was applied)
    sensor: int  # the sensor whose window it was
    bearing: float  # [rad] the robot's heading relative to the observed line's normal (the view: with the sensor, the incidence)
    touched: bool = False  # a reading at contact_level came during its window


class WallLines:
    """Landmark lines from the side IR sensors, and the pose corrections they give (see the module's text)."""

    def __init__(self, config: WallLineConfig = WallLineConfig()):
        self.config = config
        self.normals: list[float] = []  # landmark k: normal angle [rad] (toward where the robot was) ...
        self.offsets: list[float] = []  # ... and offset [m]: the line is {p : n . p = offset}
        self.centres: list[tuple[float, float]] = []  # ... and the centre of its first observation [m]
        self.sightings: list[Sighting] = []  # of the last observe: the landmarks seen, first seen or matched
        self._windows = {s: deque(maxlen=config.window) for s in config.sensors}  # (hit x, hit y, robot x, robot y, reading number)
        self.readings = self.observations = self.matches = 0
        self.contacts = 0  # readings at contact_level
        self._contact_at = -1  # the number of the last one
        self.turned = 0.0  # [rad] total |heading correction|
        self.moved = 0.0  # [m] total |position correction|

    def clear_windows(self) -> None:
        """Forget the readings not yet fitted (after a correction, or when the robot was put back at the origin:
        ``srv/reset`` keeps the landmarks)."""
        for w in self._windows.values():
            w.clear()

    def observe(self, x: float, y: float, theta: float, values) -> tuple[float, float, float] | None:
        """One IR reading (the 8 values), the robot at (x, y, theta) in the odometry frame; the corrected pose
        when a window matched a landmark, else None. ``sightings`` then lists the landmarks seen (first seen, or
        matched) with the whole turn to each, of which ``gain`` was applied."""
        self.readings += 1
        self.sightings = []
        level = self.config.level
        if self.config.contact_level and max(values) >= self.config.contact_level:
            self.contacts += 1
            self._contact_at = self.readings
        for sensor, window in self._windows.items():
            value = values[sensor]
            if value < level:
                window.clear()
                continue
            window.append((*sensor_point(x, y, theta, sensor, reading_distance(value)), x, y, self.readings))
            if len(window) == window.maxlen:
                corrected = self._fit(window, x, y, theta, sensor)
                if corrected is not None:
                    self.clear_windows()
                    return corrected
        return None

    def _fit(self, window, x: float, y: float, theta: float, sensor: int) -> tuple[float, float, float] | None:
        cfg = self.config
        # fit_line's span (the points' extent along a unit direction) is at most the diagonal of their bounding
        # box: a box shorter than min_span (less a margin far above the rounding) fails the span test below, so
        # the fit is skipped (most windows of a robot at rest or moving slowly; nothing has changed before it)
        xs, ys = [p[0] for p in window], [p[1] for p in window]
        dx, dy, short = max(xs) - min(xs), max(ys) - min(ys), cfg.min_span * (1.0 - 1e-6)
        if dx * dx + dy * dy < short * short:
            return None
        centre, (ux, uy), span, rms = fit_line(window)
        if span < cfg.min_span or rms > cfg.max_rms:
            return None
        self.observations += 1
        nx, ny = -uy, ux
        rx = sum(p[2] for p in window) / len(window) - centre[0]  # from the line toward where the robot was
        ry = sum(p[3] for p in window) / len(window) - centre[1]
        if nx * rx + ny * ry < 0.0:
            nx, ny = -nx, -ny
        angle = math.atan2(ny, nx)
        bearing = math.remainder(theta - angle, math.tau)
        touched = window[0][4] <= self._contact_at
        k, turn = self._match(angle, centre)
        if k is None:
            self.normals.append(angle)
            self.offsets.append(nx * centre[0] + ny * centre[1])
            self.centres.append(centre)
            self.sightings.append(Sighting(len(self.normals) - 1, 0.0, sensor, bearing, touched))
            return None
        self.matches += 1
        self.sightings.append(Sighting(k, turn, sensor, bearing, touched))
        return self._correct(k, cfg.gain * turn, centre, x, y, theta)

    def turn_landmark(self, k: int, delta: float) -> None:
        """Turn landmark k's line by ``delta`` [rad] about the centre of its first observation."""
        n = self.normals[k] = math.remainder(self.normals[k] + delta, math.tau)
        cx, cy = self.centres[k]
        self.offsets[k] = math.cos(n) * cx + math.sin(n) * cy

    def _match(self, angle: float, centre: tuple[float, float]) -> tuple[int | None, float]:
        """The landmark nearest the observation (angle and offset in units of their tolerances), and its turn."""
        cfg = self.config
        best, best_score, best_turn = None, math.inf, 0.0
        for k, (n, off) in enumerate(zip(self.normals, self.offsets)):
            turn = math.remainder(n - angle, math.tau)
            gap = off - (math.cos(n) * centre[0] + math.sin(n) * centre[1])
            score = abs(turn) / cfg.match_angle + abs(gap) / cfg.match_offset
            if abs(turn) < cfg.match_angle and abs(gap) < cfg.match_offset and score < best_score:
                best, best_score, best_turn = k, score, turn
        return best, best_turn

    def _correct(self, k: int, turn: float, centre, x: float, y: float, theta: float) -> tuple[float, float, float]:
        """Turn the pose by ``turn`` about the observed points, then shift it along landmark k's normal by
        ``gain_position`` of the offset left."""
        c, s = math.cos(turn), math.sin(turn)
        rx, ry = x - centre[0], y - centre[1]
        nx, ny = math.cos(self.normals[k]), math.sin(self.normals[k])
        gap = self.offsets[k] - (nx * centre[0] + ny * centre[1])  # the centre is the rotation's fixed point
        shift = self.config.gain_position * gap
        new_x, new_y = centre[0] + c * rx - s * ry + shift * nx, centre[1] + s * rx + c * ry + shift * ny
        self.turned += abs(turn)
        self.moved += math.hypot(new_x - x, new_y - y)
        return new_x, new_y, math.remainder(theta + turn, math.tau)

    def stats(self) -> dict:
        return {"wall_landmarks": len(self.normals), "wall_observations": self.observations,
                **({"wall_contact_readings": self.contacts} if self.config.contact_level else {}),
                "wall_matches": self.matches, "wall_turned": round(self.turned, 4), "wall_moved": round(self.moved, 4)}
