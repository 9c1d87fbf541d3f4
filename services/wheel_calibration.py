"""Per-wheel scale errors of the odometry, estimated online from the walls the side IR follows.

A wheel whose true travel is ``(1 + e)`` times what its encoder counts turns the dead-reckoned heading away from the
truth at a steady rate: with the left and right errors ``e_l``, ``e_r`` and the wheel base ``b``, the true heading
changes by ``((1 + e_r) s_r - (1 + e_l) s_l) / b`` while plain dead reckoning takes ``(s_r - s_l) / b`` (``s``: the
counted travel). At 1 % per wheel that is about 0.3 rad per metre driven straight; a wall-line correction
(``services/wall_lines.py``) takes out part of it each time a wall is seen again, toward the frame the wall was
first seen in, which already carried the drift of its time.

**The equations.** Each sighting ``i`` of a wall-line landmark ``k`` (its first, and every match) gives the turn
from the observed line to the landmark's stored one. With ``S_l``, ``S_r`` the counted travel of each wheel and ``O``
the heading the odometry added on top of the counted wheels (this calibration's scaling and the wall-line turns),
all counted from the last pose reset, where the heading error is 0:

    e_r * S_r / b - e_l * S_l / b = O + turn - K_k

``K_k`` is the landmark's own error: how far its stored normal (as first stored) is turned from the true wall's. The equations are
linear in ``(e_r, e_l)`` and the ``K``; the least-squares solution eliminates each ``K_k`` through its sightings'
means (the within-group estimator), with a Gaussian prior on the two errors (``prior``). Driving straight measures
``e_r - e_l``, turning ``e_r + e_l``. After ``min_matches`` equations, one whose residual exceeds ``gate`` is an
outlier (a contact that slipped the wheels, a wrong match) and is left out.

**What it is used for.** The integrator scales each wheel's counted travel by ``1 + e`` from then on (the
equations hold whatever scaling was applied meanwhile, since ``O`` counts it). And each landmark's stored normal is
turned by its estimated error ``K_k`` (``fixes``), so later wall-line corrections pull toward the true frame and
not toward the drift of the time the wall was first seen.

**Sightings it does not trust.** A window during which any IR reading was at least the wall lines' ``contact_level``
(the robot within about 1 cm of a surface, usually touching it: ``Sighting.touched``) gives a line turned from the wall: its readings are near
saturation, where the calibration's distance is clamped, and its poses are those of wheels slipping against the
wall. A plain wall-line correction takes 40 % of such a turn once and later sightings wash it out; the calibration
keeps every equation, so one of these moved a fresh estimate by a percent. Such a sighting still corrects the pose
but stays out of the estimate. Measured (docs/algorithm.md 10.6), the planner's path on the maze, 300 test steps
from a fresh estimate: 16 successes of 30 with these sightings, 25 with them left out, 28 with no calibration. (The
wall lines taking no such window at all gave 26, but cost ``somq`` the maze, 16 of 50 against 25, by taking the
corrections away in its corridors; that option was removed.)
Options trade the estimate's speed against its bias: ``view_tolerance`` (off) puts the sightings of one landmark
from another sensor or another bearing (the IR cone reads an oblique wall nearer than it is, so each view has its
own bias) in a group of their own; ``scale_after`` and ``fix_after`` hold the scales at 1 and the landmarks
unturned until 5 sightings were used, and ``prior`` (1 %) keeps those few from moving the estimate far. Waiting
for 20 (with a 2 % prior) let the heading drift 0.3-0.4 rad first on long_wall, enough to hide from the learning
a goal the robot passed within a centimetre of (docs/algorithm.md 10.6).

A ``srv/reset`` puts the robot back at the origin by hand: the equations are counted from there again, and a
landmark's sightings before the reset form another group than those after (the scales stay: they are the wheels').

This is the classic odometry calibration (UMBmark, Borenstein and Feng 1996) done online, with the walls the robot
itself sensed instead of a surveyed square path. Pure logic: ``OdometryCore`` feeds it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args, get_type_hints


@dataclass(frozen=True)
class WheelCalibrationConfig:
    prior: float = 0.01  # SD of a wheel's scale error before any evidence (1 %: with the scales used after 5 sightings, a tighter prior keeps a few sightings from moving the estimate far; docs/algorithm.md 10.6)
    noise: float = 0.05  # [rad] SD of one sighting's turn (an 8-reading line fit over a few cm)
    limit: float = 0.1  # |e| of the estimate is clipped here (a wheel 10 % off is a broken robot, not a bias)
    gate: float = 0.15  # [rad] residual beyond which a sighting is an outlier ...
    min_matches: int = 5  # ... once this many were used
    fix_landmarks: bool = True  # turn each landmark's normal by its estimated error
    fix_after: int = 5  # ... only once this many sightings entered the estimate (scale_after's reason)
    fix: Literal["sightings", "scale"] = "sightings"  # ... by the error its sightings show, or by the drift the estimated scales alone explain at its first sighting
    scale_after: int = 5  # the scales stay 1 until this many sightings entered the estimate (then the integrator uses them): a learner that sees few walls (graph: 5-20 sightings in 1000 steps) got estimates off by 1-2 % from a handful with the 2 % prior, worse than none; with the 1 % prior 5 are enough, and a drift of 0.3 rad before the first estimate no longer hides the goal from the learning (long_wall)
    view_tolerance: float = 0.0  # [rad] a landmark's sightings form one group per view: the same sensor, the robot's bearing to the line within this of the group's first (0: one group per landmark)

    def __post_init__(self):
        allowed = get_args(get_type_hints(WheelCalibrationConfig)["fix"])  # the Literal's values, not a copy of them
        if self.fix not in allowed:
            raise ValueError(f"calibration: fix is one of {allowed}, not {self.fix!r}")
        if self.prior <= 0 or self.noise <= 0 or self.limit <= 0 or self.gate <= 0:
            raise ValueError("calibration: prior, noise, limit and gate are > 0")


@dataclass(frozen=True)
class Snapshot:
    """The odometry's totals at one moment: the counted travel of each wheel [m] and the heading [rad] it added
    on top of the counted wheels (never reset)."""

    left: float
    right: float
    offset: float
    scaled: float = 0.0  # [rad] ... of which the scaling of the wheels added


# a landmark's sums in one epoch: n, sum f_r, sum f_l, sum y, sum f_r^2, sum f_r f_l, sum f_l^2, sum f_r y, sum f_l y
_N, _FR, _FL, _Y = 0, 1, 2, 3


class WheelCalibration:
    """Least-squares per-wheel scale errors and landmark errors from wall-line sightings (see the module's text)."""

    def __init__(self, wheel_base: float, config: WheelCalibrationConfig = WheelCalibrationConfig()):
        self.config = config
        self.wheel_base = wheel_base
        w = 1.0 / config.prior ** 2
        self._a = [w, 0.0, w]  # normal equations of (e_r, e_l): [a_rr, a_rl, a_ll] ...
        self._v = [0.0, 0.0]  # ... and their right-hand side
        self.right_error = self.left_error = 0.0
        self.used = self.outliers = 0
        self.touched = 0  # sightings left out: a contact came during their window
        self._origin = Snapshot(0.0, 0.0, 0.0)  # the totals at the last pose reset
        self._groups: dict[tuple[int, int], list[float]] = {}  # (landmark, view) -> its sums since the last reset
        self._views: dict[int, list[tuple[int, float]]] = {}  # landmark -> (sensor, bearing) of each view's first sighting
        self._first: dict[int, tuple[float, float, float]] = {}  # landmark -> (f_r, f_l, scaled) at its first sighting
        self._turned: dict[int, float] = {}  # landmark -> [rad] how far its normal was turned by fixes (all epochs)

    @property
    def scales(self) -> tuple[float, float]:
        """(left, right) factors from counted to true travel (1 until ``scale_after`` sightings were used)."""
        if self.used < self.config.scale_after:
            return 1.0, 1.0
        return 1.0 + self.left_error, 1.0 + self.right_error

    def reset(self, now: Snapshot) -> None:
        """The robot is back at the origin, heading error 0: equations count from here, in new groups."""
        self._origin = now
        self._groups = {}
        self._views = {}

    def sighting(self, landmark: int, now: Snapshot, turn: float, view: tuple[int, float] | None = None,
                 touched: bool = False) -> bool:
        """Landmark ``landmark`` seen at ``now``, ``turn`` [rad] from the observed line to its stored normal (0
        when first seen), ``view`` the (sensor, bearing [rad]) it was seen with, ``touched``: a contact came during
        its window (left out); True when it entered the estimate."""
        if touched:
            self.touched += 1
            return False
        o, b = self._origin, self.wheel_base
        fr, fl = (now.right - o.right) / b, -(now.left - o.left) / b
        y = (now.offset - o.offset) + turn - self._turned.get(landmark, 0.0)  # against the normal as first stored
        key = (landmark, self._view_of(landmark, view))
        g = self._groups.get(key)
        if g is None:
            self._groups[key] = [1.0, fr, fl, y, fr * fr, fr * fl, fl * fl, fr * y, fl * y]
            if landmark not in self._first:
                self._first[landmark] = (fr, fl, now.scaled - o.scaled)
            return False
        n = g[_N]
        residual = (y - g[_Y] / n) - (self.right_error * (fr - g[_FR] / n) + self.left_error * (fl - g[_FL] / n))
        if self.used >= self.config.min_matches and abs(residual) > self.config.gate:
            self.outliers += 1
            return False
        self._add(g, -1.0)
        for i, value in enumerate((1.0, fr, fl, y, fr * fr, fr * fl, fl * fl, fr * y, fl * y)):
            g[i] += value
        self._add(g, 1.0)
        self._solve()
        self.used += 1
        return True

    def _view_of(self, landmark: int, view: tuple[int, float] | None) -> int:
        """The index of the landmark's view group a sighting falls in (a new one when none is close enough)."""
        tolerance = self.config.view_tolerance
        if not tolerance or view is None:
            return 0
        views = self._views.setdefault(landmark, [])
        sensor, bearing = view
        for j, (s, first) in enumerate(views):
            if s == sensor and abs(math.remainder(bearing - first, math.tau)) <= tolerance:
                return j
        views.append(view)
        return len(views) - 1

    def fixes(self) -> dict[int, float]:
        """[rad] how far to turn each landmark's stored normal now (toward the true wall's), those seen since the
        last reset; the turns are remembered, so the next call gives only what changed."""
        if not self.config.fix_landmarks or self.used < self.config.fix_after:
            return {}
        out = {}
        er, el = self.right_error, self.left_error
        for (landmark, j), g in self._groups.items():
            if j:  # the landmark is fixed by the view it was first seen with in this epoch
                continue
            n = g[_N]
            if self.config.fix == "scale":
                if landmark not in self._first:
                    continue
                fr, fl, scaled = self._first[landmark]
                error = scaled - (er * fr + el * fl)  # the heading error the scales alone explain at its first sighting
            else:
                error = (g[_Y] - er * g[_FR] - el * g[_FL]) / n  # K_k: the normal as first stored minus the true one
            delta = -error - self._turned.get(landmark, 0.0)
            if delta:
                out[landmark] = delta
                self._turned[landmark] = -error
        return out

    def _add(self, g: list[float], sign: float) -> None:
        """Add (sign 1) or take out (-1) one landmark's equations, its mean eliminated."""
        n, sr, sl, sy, srr, srl, sll, sry, sly = g
        w = sign / self.config.noise ** 2
        a, v = self._a, self._v
        a[0] += w * (srr - sr * sr / n)
        a[1] += w * (srl - sr * sl / n)
        a[2] += w * (sll - sl * sl / n)
        v[0] += w * (sry - sr * sy / n)
        v[1] += w * (sly - sl * sy / n)

    def _solve(self) -> None:
        (arr, arl, all_), (vr, vl) = self._a, self._v
        det = arr * all_ - arl * arl
        lim = self.config.limit
        er, el = (all_ * vr - arl * vl) / det, (arr * vl - arl * vr) / det
        self.right_error, self.left_error = max(-lim, min(lim, er)), max(-lim, min(lim, el))

    def stats(self) -> dict:
        return {"wheel_scale_left": round(1.0 + self.left_error, 5),
                "wheel_scale_right": round(1.0 + self.right_error, 5),
                "calibration_sightings": self.used, "calibration_outliers": self.outliers,
                "calibration_touched": self.touched}
