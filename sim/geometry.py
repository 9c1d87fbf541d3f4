"""Vectorised 2D geometry on wall segments (N, 4) = x1, y1, x2, y2 [m]."""
from __future__ import annotations

import numpy as np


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
        self.hmatrix = np.vstack([self.matrix, -self.offset])  # (3, 2N), homogeneous

    def segment_distances(self, pts: np.ndarray) -> np.ndarray:
        """Distance from each point (P, 2) to each segment -> (P, N)."""
        x = pts @ self.matrix - self.offset
        perp = x[:, : self.n]
        excess = np.maximum(np.abs(x[:, self.n:]) - self.half, 0.0)
        return np.sqrt(perp * perp + excess * excess)

    def distances(self, pts: np.ndarray) -> np.ndarray:
        """Distance from each point (P, 2) to the nearest segment -> (P,)."""
        if self.n == 0:
            return np.full(len(pts), np.inf)
        return self.segment_distances(pts).min(axis=1)

    def ray_hits(self, rays: np.ndarray) -> np.ndarray:
        """Range along each ray to the first hit, inf if none.

        rays: (2R, 3) homogeneous, the R origins (x, y, 1) stacked over the R
        *negated* unit directions (-ux, -uy, 0), which saves operations -> (R,).
        """
        r, n = len(rays) // 2, self.n
        if n == 0:
            return np.full(r, np.inf)
        x = rays @ self.hmatrix  # origins: (n.o - c, T.o - m); dirs: (-n.u, -T.u)
        t = x[:r, :n] / (x[r:, :n] + 1e-300)  # along the ray
        along = x[:r, n:] - t * x[r:, n:]  # offset from the segment midpoint
        hit = (np.abs(along) <= self.half) & (t >= 0.0)
        return np.where(hit, t, np.inf).min(axis=1)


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
