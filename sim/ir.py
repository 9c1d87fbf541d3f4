"""IR proximity model of the Khepera I: ray cones against wall segments.

Each sensor casts `len(ray_weights)` rays spread over +-cone_half_angle (Enki uses 3
rays 15 deg apart, Michel's simulator 3 rays). A ray hitting a wall at range d is
scored F(d * cos(a)) where a is the ray's angle off the sensor axis, so a wall
perpendicular to the sensor at distance d reads exactly F(d) (the weights sum to 1).
F interpolates the measured RoadNarrows table (value, mm) in services/robot/constants.py
linearly; below 8 mm it saturates at 1023; past the last measured pair (80 @ 100 mm)
it fades linearly to 0 over `taper_mm`, and is 0 beyond: the table's own last entry
is (0, infinity), and the real robot's far reading is its ambient floor, modelled
by the per-sensor offset below.

Noise: each sensor has a fixed offset U(0, offset_max) drawn once per world seed
(the real far-field floor differs per sensor: 20..150 in pykhepera's data), and
each reading gets Gaussian noise of SD noise_abs + noise_rel * value. Values are
clamped to 0..1023 and returned as ints.
"""
from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np

from khepera.services.robot import constants as K
from khepera.sim.geometry import SegmentSet

try:  # np.interp minus its Python-level checks (real-valued tables only)
    from numpy._core.multiarray import interp as _interp
except ImportError:  # pragma: no cover - other numpy layouts
    _interp = np.interp


@dataclass(frozen=True)
class IrConfig:
    cone_half_angle: float = 15.0  # [deg]
    ray_weights: tuple[float, ...] = (0.25, 0.5, 0.25)
    taper_mm: float = 10.0  # [mm] fade to 0 past the table's last distance
    offset_max: float = 40.0  # [value] per-sensor fixed offset, U(0, offset_max)
    noise_abs: float = 5.0  # [value] SD of per-reading noise
    noise_rel: float = 0.03  # relative SD of per-reading noise
    ambient_dark: float = float(K.AMBIENT_DARK)  # O command reading in the dark
    ambient_sd: float = 5.0  # [value]


def _curve(cfg: IrConfig) -> tuple[np.ndarray, np.ndarray]:
    values, dists = K.IR_TABLE[:, 0], K.IR_TABLE[:, 1]
    d = np.append(dists, dists[-1] + cfg.taper_mm)
    v = np.append(values, 0.0)
    return d, v


class _PoseCast:
    """Fixed body-frame rays against one SegmentSet, the pose entering as a single
    product with (cos, sin, x, y, 1): `ranges(...)` times `scale` per ray, inf if no hit."""

    def __init__(self, body_rays: np.ndarray, scale: np.ndarray, walls: SegmentSet):
        r, n = len(body_rays) // 2, walls.n
        b0, b1, b2 = (body_rays[:, i:i + 1] for i in range(3))
        h0, h1, h2 = walls.hmatrix
        g = np.stack([b0 * h0 + b1 * h1, b0 * h1 - b1 * h0, b2 * h0, b2 * h1, b2 * h2])
        g = g.reshape(5, 2, r, 2, n).transpose(0, 1, 3, 2, 4).copy()  # (5, o|u, n|T, r, n)
        g[4, 1, 0] += 1e-300  # keeps a ray parallel to a wall finite
        g[:, 0, 0] *= scale[:, None]  # numerator of the range: scaled
        g[:, 1, 1] /= scale[:, None]  # its factor in the offset along the wall: unscaled
        self.g = g.reshape(5, -1)
        self.shape = (4, r, n)
        self.half = walls.half

    def ranges(self, c: float, s: float, x: float, y: float) -> np.ndarray:
        num, off, den, rate = np.dot(np.array([c, s, x, y, 1.0]), self.g).reshape(self.shape)
        t = num / den
        hit = (np.abs(off - t * rate) <= self.half) & (t >= 0.0)
        return np.minimum.reduce(t, axis=1, initial=np.inf, where=hit)


class IrModel:
    """Proximity readings for a body pose; `rng` draws offsets and noise."""

    def __init__(self, config: IrConfig | None = None, rng: np.random.Generator | None = None):
        self.config = cfg = config or IrConfig()
        self.rng = rng if rng is not None else np.random.default_rng()
        self._d, self._v = _curve(cfg)
        n_rays = len(cfg.ray_weights)
        spread = np.radians(np.linspace(-cfg.cone_half_angle, cfg.cone_half_angle, n_rays))
        if n_rays == 1:
            spread = np.zeros(1)
        poses = K.SENSOR_POSES_MM
        ang = np.repeat(np.radians(poses[:, 2]), n_rays) + np.tile(spread, K.N_SENSORS)
        origins = np.repeat(poses[:, :2] / 1000.0, n_rays, axis=0)  # [m] body frame
        dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        ones = np.ones((len(ang), 1))
        # homogeneous rows: origins (x, y, 1) over negated directions (-ux, -uy, 0)
        self._body_rays = np.vstack([np.hstack([origins, ones]), np.hstack([-dirs, 0 * ones])])
        self._n_rays = n_rays
        # range -> mm along the sensor axis
        self._axis_mm = np.tile(np.cos(spread), K.N_SENSORS).reshape(K.N_SENSORS, n_rays) * 1000.0
        self._w = np.asarray(cfg.ray_weights, dtype=float)
        self._w_rays = np.kron(np.eye(K.N_SENSORS), self._w[:, None])  # (8 n_rays, 8)
        self._casts: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._last_near: SegmentSet | None = None
        self._last_cast: _PoseCast | None = None
        self.max_range = (self._d[-1] / 1000.0) / float(np.cos(spread).min())  # [m]
        # walls beyond this from the body centre cannot score: the ray cast skips them
        self._reach = self.max_range + float(np.hypot(*origins.T).max()) + 1e-6  # [m]
        self.offsets = self.rng.uniform(0.0, cfg.offset_max, K.N_SENSORS)
        self._last_key: tuple | None = None
        self._last_walls: SegmentSet | None = None
        self._last = np.zeros(K.N_SENSORS)

    def response(self, d_mm) -> np.ndarray:
        """Noise-free reading for a perpendicular wall at d_mm from the sensor."""
        return np.interp(np.asarray(d_mm, dtype=float), self._d, self._v, left=K.IR_MAX, right=0.0)

    def ranges(self, pose, walls: SegmentSet) -> np.ndarray:
        """Hit distance [m] of every ray (8, n_rays); inf for no hit."""
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        rays = self._body_rays @ np.array([[c, s, 0.0], [-s, c, 0.0], [x, y, 1.0]])
        return walls.ray_hits(rays).reshape(K.N_SENSORS, self._n_rays)

    def clean(self, pose, walls: SegmentSet) -> np.ndarray:
        """Noise-free values (8,) as floats; the last pose's result is reused. Only the
        walls near enough to score are cast against (farther hits read 0)."""
        key = tuple(pose)
        if key != self._last_key or walls is not self._last_walls:
            x, y, th = key
            near = walls.within(x, y, self._reach)
            if near.n == 0:
                self._last = np.zeros(K.N_SENSORS)
            else:
                cast = self._cast(near)
                d = cast.ranges(math.cos(th), math.sin(th), x, y)  # [mm] along the axes
                self._last = _interp(d, self._d, self._v, float(K.IR_MAX), 0.0) @ self._w_rays
            self._last_key, self._last_walls = key, walls
        return self._last

    def _cast(self, near: SegmentSet) -> _PoseCast:
        if near is not self._last_near:
            cast = self._casts.get(near)
            if cast is None:
                cast = self._casts[near] = _PoseCast(self._body_rays, self._axis_mm.ravel(), near)
            self._last_near, self._last_cast = near, cast
        return self._last_cast

    def read(self, pose, walls: SegmentSet, noise: bool = True) -> np.ndarray:
        """Proximity values (8,) ints 0..1023, in N-reply order."""
        value = self.clean(pose, walls)
        if not noise:
            return np.minimum(np.maximum(value + 0.5, 0.0), K.IR_MAX + 0.5).astype(int)
        cfg = self.config
        na, nr = cfg.noise_abs, cfg.noise_rel
        z = self.rng.standard_normal(K.N_SENSORS).tolist()
        # plain floats, the same operations as the numpy form: v + off + z * (na + nr * v)
        top = K.IR_MAX + 0.5
        return np.array([K.IR_MAX if (u := v + o + zi * (na + nr * v) + 0.5) >= top
                         else int(u) if u > 0.0 else 0
                         for v, o, zi in zip(value.tolist(), self.offsets.tolist(), z)])

    def ambient(self, noise: bool = True) -> np.ndarray:
        """Ambient light values (8,) ints: a dark room, no lamps are modelled."""
        cfg = self.config
        value = np.full(K.N_SENSORS, cfg.ambient_dark)
        if noise:
            value = value + self.rng.normal(0.0, cfg.ambient_sd, K.N_SENSORS)
        return np.clip(np.rint(value), 0, K.IR_MAX).astype(int)
