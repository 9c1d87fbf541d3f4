"""Vectorised 2D geometry on wall segments (N, 4) = x1, y1, x2, y2 [m]."""
from __future__ import annotations

import math

import numpy as np

NEAR_CELL = 0.005  # [m] grid cell of the nearest-wall index
REACH_CELL = 0.02  # [m] grid cell of the walls-within-reach index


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
        self._frames = np.hstack([nrm, self.offset[: self.n, None], tan,
                                  self.offset[self.n:, None], self.half[:, None]])  # (N, 7)
        self._near_cells: dict = {}  # (i, j) -> (cx, cy, d at centre, candidate frames)
        self._deltas: list | None = None
        self._reach_cells: dict = {}  # (reach, i, j) -> SegmentSet of the walls within reach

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

    def distance(self, x: float, y: float) -> float:
        """Distance [m] from one point to the nearest segment, in plain floats: only the
        walls that can be nearest anywhere in the point's grid cell are tested."""
        return self.distances_of([x], [y])[0]

    def distances_of(self, xs: list, ys: list) -> list:
        """`distance` of each point (xs[i], ys[i]) -> list [m]; same values as `distances`."""
        out = []
        cells, floor, sqrt, inv = self._near_cells, math.floor, math.sqrt, 1.0 / NEAR_CELL
        for x, y in zip(xs, ys):
            best = math.inf
            cell = cells.get((floor(x * inv), floor(y * inv))) or self._near_cell(x, y)
            for nx, ny, c, tx, ty, m, half in cell[3]:
                perp = x * nx + y * ny - c
                excess = x * tx + y * ty - m
                excess = (excess if excess >= 0.0 else -excess) - half
                d = sqrt(perp * perp + excess * excess) if excess > 0.0 else sqrt(perp * perp)
                if d < best:
                    best = d
            out.append(best)
        return out

    def clearance_bound(self, x: float, y: float) -> float:
        """Lower bound [m] of `distance(x, y)` without a segment test (1-Lipschitz
        from the distance at the grid cell's centre)."""
        cx, cy, dc, _ = self._near_cell(x, y)
        return dc - math.hypot(x - cx, y - cy)

    def _near_cell(self, x: float, y: float):
        key = (math.floor(x * (1.0 / NEAR_CELL)), math.floor(y * (1.0 / NEAR_CELL)))
        cell = self._near_cells.get(key)
        if cell is None:
            cx, cy = (key[0] + 0.5) * NEAR_CELL, (key[1] + 0.5) * NEAR_CELL
            if self.n == 0:
                cell = (cx, cy, math.inf, ())
            else:  # nearest to some point within h of the centre => within dc + 2h of it
                d = self.segment_distances(np.array([[cx, cy]]))[0]
                dc = float(d.min())
                keep = d <= dc + math.sqrt(2.0) * NEAR_CELL + 1e-9
                cell = (cx, cy, dc, tuple(map(tuple, self._frames[keep].tolist())))
            self._near_cells[key] = cell
        return cell

    def within(self, x: float, y: float, reach: float, cell: float = REACH_CELL) -> "SegmentSet":
        """The walls that come within `reach` [m] of some point of (x, y)'s grid cell
        of side `cell` [m] (a superset of those within `reach` of the point), cached."""
        key = (reach, cell, math.floor(x / cell), math.floor(y / cell))
        sub = self._reach_cells.get(key)
        if sub is None:
            cx, cy = (key[2] + 0.5) * cell, (key[3] + 0.5) * cell
            d = self.segment_distances(np.array([[cx, cy]]))[0] if self.n else np.zeros(0)
            sub = SegmentSet(self.seg[d <= reach + cell / math.sqrt(2.0) + 1e-9])
            self._reach_cells[key] = sub
        return sub

    def deltas(self) -> list[tuple[float, float, float, float, float]]:
        """Each wall as (x1, y1, dx, dy, 1/len^2) plain floats (cached)."""
        if self._deltas is None:
            self._deltas = []
            for x1, y1, x2, y2 in self.seg.tolist():
                dx, dy = x2 - x1, y2 - y1
                self._deltas.append((x1, y1, dx, dy, 1.0 / (dx * dx + dy * dy)))
        return self._deltas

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

    FEW = 8  # up to this many points, each is tested against the polygons whose bounding box holds it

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
        self.starts = np.cumsum([0] + [len(p) for p in polys[:-1]])  # each polygon's first edge (edges contiguous)
        self.ends = self.starts + np.array([len(p) for p in polys])
        self.box = np.array([[p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()] for p in polys])

    def contains(self, px, py) -> np.ndarray:
        """True where a point (P,) lies inside any polygon -> (P,)."""
        px = np.atleast_1d(np.asarray(px, dtype=float))
        py = np.atleast_1d(np.asarray(py, dtype=float))
        if self.n == 0:
            return np.zeros(px.shape, dtype=bool)
        if px.size <= self.FEW:  # a few points: only the polygons whose bounding box holds them
            return np.array([self._contains_one(x, y) for x, y in zip(px, py)], dtype=bool)
        y = py[:, None]
        crosses = (self.ya > y) != (self.yb > y)
        xint = self.xa + (y - self.ya) * self.slope
        hits = np.add.reduceat((crosses & (px[:, None] < xint)).astype(np.int32), self.starts, axis=1)  # (P, K)
        return (hits % 2 == 1).any(axis=1)


    def _contains_one(self, x: float, y: float) -> bool:
        b = self.box
        for k in np.flatnonzero((b[:, 0] <= x) & (x <= b[:, 2]) & (b[:, 1] <= y) & (y <= b[:, 3])):
            e = slice(self.starts[k], self.ends[k])
            ya, yb = self.ya[e], self.yb[e]
            crosses = (ya > y) != (yb > y)
            if np.count_nonzero(crosses & (x < self.xa[e] + (y - ya) * self.slope[e])) % 2 == 1:
                return True
        return False


def polygon_segments(poly: np.ndarray) -> np.ndarray:
    """Closed polygon (K, 2) -> its K edges as segments (K, 4)."""
    nxt = np.roll(poly, -1, axis=0)
    return np.hstack([poly, nxt])
