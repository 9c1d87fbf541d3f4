"""Vectorised 2D geometry on wall segments (N, 4) = x1, y1, x2, y2 [m]."""
from __future__ import annotations

import numpy as np


def closest_points(px: np.ndarray, py: np.ndarray, seg: np.ndarray):
    """Closest points on every segment to every point.

    px, py: arrays of shape (P,). Returns (cx, cy, dist) each of shape (P, N).
    """
    x1, y1 = seg[:, 0], seg[:, 1]
    dx, dy = seg[:, 2] - x1, seg[:, 3] - y1
    ll = dx * dx + dy * dy
    ll = np.where(ll > 0.0, ll, 1.0)
    rx = px[:, None] - x1
    ry = py[:, None] - y1
    t = np.clip((rx * dx + ry * dy) / ll, 0.0, 1.0)
    cx = x1 + t * dx
    cy = y1 + t * dy
    ex = px[:, None] - cx
    ey = py[:, None] - cy
    return cx, cy, np.sqrt(ex * ex + ey * ey)


def point_distances(px: np.ndarray, py: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Distance from each point (P,) to the nearest segment -> (P,)."""
    if len(seg) == 0:
        return np.full(np.shape(px), np.inf)
    return closest_points(np.atleast_1d(px), np.atleast_1d(py), seg)[2].min(axis=1)


class SegmentSet:
    """Wall segments with their line frames precomputed, for fast batched queries.

    Each segment has a unit tangent T, a unit normal n, length L; a point p maps to
    (n.p - c, T.p - m) = (signed distance to the line, offset from the midpoint).
    """

    def __init__(self, seg: np.ndarray):
        seg = np.asarray(seg, dtype=float).reshape(-1, 4)
        d = seg[:, 2:] - seg[:, :2]
        length = np.hypot(d[:, 0], d[:, 1])
        seg, d, length = seg[length > 0], d[length > 0], length[length > 0]
        self.seg = seg
        self.n = len(seg)
        tan = d / length[:, None]
        nrm = np.stack([-tan[:, 1], tan[:, 0]], axis=1)
        self.half = 0.5 * length
        mid = 0.5 * (seg[:, :2] + seg[:, 2:])
        self.matrix = np.hstack([nrm.T, tan.T])  # (2, 2N)
        self.offset = np.concatenate([(nrm * seg[:, :2]).sum(1), (tan * mid).sum(1)])

    def distances(self, pts: np.ndarray) -> np.ndarray:
        """Distance from each point (P, 2) to the nearest segment -> (P,)."""
        if self.n == 0:
            return np.full(len(pts), np.inf)
        x = pts @ self.matrix - self.offset
        perp = x[:, : self.n]
        excess = np.maximum(np.abs(x[:, self.n:]) - self.half, 0.0)
        return np.sqrt((perp * perp + excess * excess).min(axis=1))

    def ray_hits(self, rays: np.ndarray) -> np.ndarray:
        """Range along each ray to the first hit, inf if none.

        rays: (2R, 2), the R origins stacked over the R unit directions -> (R,).
        """
        r, n = len(rays) // 2, self.n
        if n == 0:
            return np.full(r, np.inf)
        x = rays @ self.matrix
        x[:r] -= self.offset
        t = -x[:r, :n] / (x[r:, :n] + 1e-300)  # along the ray
        along = x[:r, n:] + t * x[r:, n:]  # offset from the segment midpoint
        hit = (np.abs(along) <= self.half) & (t >= 0.0)
        return np.where(hit, t, np.inf).min(axis=1)


def point_in_polygon(px: np.ndarray, py: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd rule; px, py any shape, poly (K, 2). Returns a bool array."""
    px = np.asarray(px, dtype=float)
    py = np.asarray(py, dtype=float)
    inside = np.zeros(np.broadcast(px, py).shape, dtype=bool)
    xs, ys = poly[:, 0], poly[:, 1]
    for i in range(len(poly)):
        xa, ya, xb, yb = xs[i - 1], ys[i - 1], xs[i], ys[i]
        crosses = (ya > py) != (yb > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = xa + (py - ya) * (xb - xa) / (yb - ya)
        inside ^= crosses & (px < xint)
    return inside


class PolygonSet:
    """Many polygons for fast batched point-inside tests (even-odd rule per polygon)."""

    def __init__(self, polygons):
        polys = [np.asarray(p, dtype=float).reshape(-1, 2) for p in polygons]
        self.n = len(polys)
        if self.n == 0:
            return
        a = np.vstack([np.roll(p, 1, axis=0) for p in polys])
        b = np.vstack(polys)
        self.xa, self.ya, self.xb, self.yb = a[:, 0], a[:, 1], b[:, 0], b[:, 1]
        dy = self.yb - self.ya
        self.slope = np.where(dy != 0, (self.xb - self.xa) / np.where(dy != 0, dy, 1.0), 0.0)
        ids = np.repeat(np.arange(self.n), [len(p) for p in polys])
        self.onehot = (ids[:, None] == np.arange(self.n)).astype(float)  # (E, K)

    def contains(self, px, py) -> np.ndarray:
        """True where a point (P,) lies inside any polygon -> (P,)."""
        px = np.atleast_1d(np.asarray(px, dtype=float))
        py = np.atleast_1d(np.asarray(py, dtype=float))
        if self.n == 0:
            return np.zeros(px.shape, dtype=bool)
        y = py[:, None]
        crosses = (self.ya > y) != (self.yb > y)
        xint = self.xa + (y - self.ya) * self.slope
        hits = (crosses & (px[:, None] < xint)).astype(float) @ self.onehot
        return (hits.astype(int) % 2 == 1).any(axis=1)


def polygon_segments(poly: np.ndarray) -> np.ndarray:
    """Closed polygon (K, 2) -> its K edges as segments (K, 4)."""
    nxt = np.roll(poly, -1, axis=0)
    return np.hstack([poly, nxt])
