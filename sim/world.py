"""The simulated Khepera I: differential drive on a 10 ms tick, collisions, encoders, IR.

Pure and headless: `World(arena).reset()` then `step(left, right)` -> Observation.

Motion: each 10 ms tick the motors turn the wheels by the commanded speed (pulses);
the ground moves each wheel by that times a noisy factor (a fixed per-wheel scale
error drawn per seed, times per-tick Gaussian slip). The body follows the exact arc
of the two ground travels. Encoders count motor rotation, i.e. the commanded pulses,
so free-running odometry drifts only by the slip noise.

Collisions: the body is a disc of radius BODY_RADIUS. Motion is cut in sub-steps of
at most `max_substep` so it cannot jump over a wall; a sub-step that would overlap a
wall is projected out along the wall normal (the body slides along it) and never
ends closer than the radius. While blocked the encoders report, per wheel, the
travel the body really made along its heading plus `blocked_slip` of the remaining
commanded rotation (KiKS: counters advance by 0.1-0.2 plus the fraction moved);
`blocked_slip=1` means wheels spinning freely, 0 means encoders follow the body.
A contact event is counted when a contact starts; it ends once the body is more than
`contact_release` from every wall.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from khepera.services.robot import constants as K
from khepera.sim import geometry as geo
from khepera.sim.arena import Arena
from khepera.sim.ir import IrConfig, IrModel
from khepera.sim.motion import INV_BASE, integrate, push_out


CHUNK_TICKS = 100  # ticks integrated per batch
REACH_STEP = 0.01  # [m] contact reach rounded up to this, to reuse wall subsets
_SHARED_WALLS: dict[bytes, geo.SegmentSet] = {}  # per wall layout: its lazily built grids
_SHARED_MAX = 16


def _shared_walls(segments: np.ndarray) -> geo.SegmentSet:
    """One SegmentSet per wall layout, so worlds of the same arena share its grids."""
    key = np.ascontiguousarray(segments, dtype=float).tobytes()
    walls = _SHARED_WALLS.get(key)
    if walls is None:
        if len(_SHARED_WALLS) >= _SHARED_MAX:
            _SHARED_WALLS.pop(next(iter(_SHARED_WALLS)))
        walls = _SHARED_WALLS[key] = geo.SegmentSet(segments)
    return walls


@dataclass(frozen=True)
class MotionConfig:
    wheel_noise: float = 0.03  # SD of per-tick multiplicative ground-travel noise
    wheel_bias: float = 0.002  # SD of the fixed per-wheel scale error (per seed); the bench draws 1 %
    blocked_slip: float = 0.15  # fraction of blocked rotation still counted
    max_substep: float = 0.004  # [m] largest centre move checked for contact
    contact_release: float = 0.001  # [m] clearance beyond the radius ending a contact


@dataclass(frozen=True)
class Observation:
    time: float  # [s] simulated
    proximity: np.ndarray  # (8,) ints 0..1023, N-reply order
    encoders: tuple[int, int]  # [pulse] left, right
    pose: tuple[float, float, float]  # x [m], y [m], theta [rad] arena frame
    collided: bool  # a wall was touched during the step
    speeds: tuple[int, int] = (0, 0)  # [pulse/10 ms] commanded


class World:
    """One simulated robot in an arena."""

    def __init__(self, arena: Arena, *, seed=None, noise: bool = True, dt: float = 0.01,
                 control_period: float = 0.1, wheel_limit: int = 10,
                 motion: MotionConfig | None = None, ir: IrConfig | None = None):
        self.arena = arena
        self.noise = noise
        self.dt = dt  # [s]
        self.control_period = control_period  # [s]
        self.wheel_limit = int(wheel_limit)  # [pulse/10 ms]
        self.motion = motion or MotionConfig()
        self.radius = K.BODY_RADIUS  # [m]
        self.rng = np.random.default_rng(seed)
        self.ir = IrModel(ir, self.rng)
        bias = self.rng.normal(0.0, self.motion.wheel_bias, 2) if noise else np.zeros(2)
        self.wheel_scale = 1.0 + bias
        self._walls = _shared_walls(arena.segments)
        self._segs = self._walls.seg
        self.reset()

    # ---- state -----------------------------------------------------------
    def reset(self, pose=None, *, keep_counters: bool = False) -> Observation:
        """Place the robot (None = arena start), stop it; returns an observation.

        With ``keep_counters`` (``srv/reset`` on a running sim) the clock moves on by one tick (``time``; the
        simulated motion is unchanged), so the observation after the reset has a stamp of its own: receivers
        pair the sim's messages by stamp (the learner pairs ``odometry`` with ``obstacle``), and a pose from
        before the reset, under the same stamp as the readings after it, was paired with them."""
        self.set_pose(*(pose if pose is not None else self.arena.start))
        if keep_counters:
            self._reset_time += self.dt
        self._speeds = (0, 0)
        self._in_contact = False
        if not keep_counters:
            self.ticks = 0
            self._reset_time = 0.0  # [s] the clock's advance over resets (time = ticks * dt + this)
            self.collisions = 0
            self._enc = [0.0, 0.0]  # [pulse] motor rotation, fractional while blocked
        self._touched = False
        return self.observe()

    @property
    def time(self) -> float:
        return self.ticks * self.dt + self._reset_time  # [s]

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self._x, self._y, self._th)

    def set_pose(self, x: float, y: float, theta: float = 0.0) -> None:
        if not self.arena.is_free(x, y, self.radius - 1e-9):
            raise ValueError(f"pose ({x:.3f}, {y:.3f}) overlaps a wall")
        self._x, self._y, self._th = float(x), float(y), math.remainder(float(theta), 2 * math.pi)
        self._in_contact = False
        self._clearance = self._walls.distance(self._x, self._y)  # [m]

    @property
    def encoders(self) -> tuple[int, int]:
        return (int(round(self._enc[0])), int(round(self._enc[1])))

    def set_encoders(self, left: int, right: int) -> None:
        self._enc = [float(left), float(right)]

    @property
    def speeds(self) -> tuple[int, int]:
        return self._speeds

    def set_speeds(self, left: int, right: int) -> None:
        lim = self.wheel_limit
        self._speeds = (max(-lim, min(lim, int(left))), max(-lim, min(lim, int(right))))

    @property
    def in_contact(self) -> bool:
        return self._in_contact

    def read_proximity(self) -> np.ndarray:
        return self.ir.read(self.pose, self._walls, self.noise)

    def ambient(self) -> np.ndarray:
        return self.ir.ambient(self.noise)

    def observe(self) -> Observation:
        return Observation(time=self.time, proximity=self.read_proximity(), encoders=self.encoders,
                           pose=self.pose, collided=self._touched, speeds=self._speeds)

    # ---- dynamics --------------------------------------------------------
    def step(self, left: int, right: int, duration: float | None = None) -> Observation:
        """Drive at (left, right) pulses/10 ms for `duration` [s] (default: control period)."""
        self.set_speeds(left, right)
        self._touched = False
        self.advance(self.control_period if duration is None else duration)
        return self.observe()

    def advance(self, duration: float) -> bool:
        """Integrate the current speeds for `duration` [s] (whole ticks); True on contact."""
        n = int(round(duration / self.dt))
        if n <= 0:
            return False
        self.ticks += n
        touched = False
        while n > 0 and self._speeds != (0, 0):
            k = min(n, CHUNK_TICKS)
            n -= k
            touched |= self._advance_ticks(k)
        return touched

    def _advance_ticks(self, n: int) -> bool:
        vl, vr = self._speeds
        m = max(1, math.ceil(max(abs(vl), abs(vr)) * K.METRES_PER_PULSE / self.motion.max_substep))
        cmd = (vl * K.METRES_PER_PULSE / m, vr * K.METRES_PER_PULSE / m)  # [m] per sub-step
        ground = self._ground(n, m, cmd)
        xs, ys, ths, path = integrate(self._x, self._y, self._th, ground)
        j = self._first_overlap(xs, ys, path)
        if j is None:
            self._x, self._y = xs[-1], ys[-1]
            self._th = math.remainder(ths[-1], 2 * math.pi)
            self._enc[0] += vl * n  # exact: motor rotation
            self._enc[1] += vr * n
            return False
        if j > 0:
            self._x, self._y, self._th = xs[j - 1], ys[j - 1], ths[j - 1]
            self._enc[0] += cmd[0] * j / K.METRES_PER_PULSE
            self._enc[1] += cmd[1] * j / K.METRES_PER_PULSE
        self._slow(ground[j:], cmd)
        return True

    def _ground(self, n: int, m: int, cmd) -> list:
        """Ground travel of each wheel per sub-step [m]: commanded x noisy factor."""
        if not self.noise:
            return [cmd] * (n * m)
        kl, kr = self.wheel_scale.tolist()
        ml, mr = kl * cmd[0], kr * cmd[1]
        wn = self.motion.wheel_noise
        sl, sr = ml * wn, mr * wn  # same float operations as the numpy broadcast
        g = [(zl * sl + ml, zr * sr + mr) for zl, zr in self.rng.standard_normal((n, 2)).tolist()]
        return g if m == 1 else [t for t in g for _ in range(m)]

    def _first_overlap(self, xs, ys, path: float) -> int | None:
        """Index of the first sub-step closer than the radius (or still in contact).

        A point at path length s lies at least max(d0 - s, d1 - (L - s)) from the walls
        (d0, d1: clearances at the ends, L: path length), so the whole path is clear
        when (d0 + d1 - L) / 2 >= radius: at most one distance query in the common
        case, none while d0 - L >= radius (`_clearance` is then a lower bound).
        """
        r = self.radius
        release = r + self.motion.contact_release
        if self._clearance - path >= release:  # no query: keep a lower bound
            self._in_contact = False
            self._clearance -= path
            return None
        d1 = self._walls.distance(xs[-1], ys[-1])
        if 0.5 * (self._clearance + d1 - path) >= release:
            self._in_contact = False
            self._clearance = d1
            return None
        d = self._walls.distances_of(xs, ys)
        if self._in_contact and max(d) < release:
            return 0  # still against the wall: resolve sub-step by sub-step
        for j, dj in enumerate(d):
            if dj < r:
                return j
        self._in_contact = False
        self._clearance = d1
        return None

    def _slow(self, ground: list, cmd: tuple[float, float]) -> None:
        """Sub-step by sub-step with contact resolution, in plain floats: only the
        walls within reach of this path are checked."""
        r, release = self.radius, self.radius + self.motion.contact_release
        reach = release + max(max(abs(gl), abs(gr)) for gl, gr in ground) * len(ground) + 1e-6
        near = self._near_segments(reach)
        half_base, slip = 0.5 * K.WHEEL_BASE, self.motion.blocked_slip
        cl, cr = cmd
        per_pulse = K.METRES_PER_PULSE
        free_l, free_r = cl / per_pulse, cr / per_pulse  # [pulse] a free sub-step's rotation
        cos, sin = math.cos, math.sin
        x, y, th = self._x, self._y, self._th
        enc_l, enc_r = self._enc  # summed here in the same order as on the list, written back below
        contact = self._in_contact
        for gl, gr in ground:  # motion.arc() inlined (its cos and sin serve the travel along the heading too)
            ds, dth = 0.5 * (gl + gr), (gr - gl) * INV_BASE
            mid = th + 0.5 * dth
            h2 = dth * dth
            chord = ds * (1.0 - h2 * (1.0 / 24.0 - h2 * (1.0 / 1920.0)))
            cm, sm = cos(mid), sin(mid)
            nx, ny, dmin = push_out(x + chord * cm, y + chord * sm, r, near)
            if dmin is None:  # unresolvable corner: stay, only turn
                nx, ny, dmin = x, y, 0.0
            touched = dmin < r or (contact and dmin < release)
            if touched:
                along = (nx - x) * cm + (ny - y) * sm
                ml, mr = along - dth * half_base, along + dth * half_base
                enc_l += (ml + slip * (cl - ml)) / per_pulse
                enc_r += (mr + slip * (cr - mr)) / per_pulse
                if not contact:
                    self.collisions += 1
                self._touched = True
            else:
                enc_l += free_l
                enc_r += free_r
            contact = touched
            x, y, th = nx, ny, th + dth
        self._enc[0], self._enc[1] = enc_l, enc_r
        self._in_contact = contact
        self._x, self._y, self._th = x, y, math.remainder(th, 2 * math.pi)
        self._clearance = self._walls.distance(x, y)

    def _near_segments(self, reach: float) -> list[tuple[float, float, float, float, float]]:
        """Walls within `reach` [m] of the body centre (and a few farther ones, which
        never change a contact) as (x1, y1, dx, dy, 1/len^2)."""
        reach = math.ceil(reach / REACH_STEP) * REACH_STEP  # few distinct cached sets
        return self._walls.within(self._x, self._y, reach, geo.NEAR_CELL).deltas()
