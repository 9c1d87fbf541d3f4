"""Shortest collision-free path for a disc robot: grid A* on the inflated arena, then string pulling.

The grid (``Arena.occupancy`` with the robot radius as inflation) gives the
route's homotopy; string pulling then replaces it by straight segments that
are checked exactly against the wall segments (every point of a segment at
least ``radius`` from every wall). The result is within about one grid cell
of the true any-angle shortest path. Used for L* in the bench's SPL and as the
planner baseline's route.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

SQRT2 = math.sqrt(2.0)


def segment_clearance(a, b, walls: np.ndarray) -> float:
    """Smallest distance [m] between segment a-b and the wall segments (N, 4)."""
    ax, ay = a
    bx, by = b
    cx, cy, dx, dy = walls.T
    d = min(_point_seg(ax, ay, walls).min(), _point_seg(bx, by, walls).min())
    seg = np.array([[ax, ay, bx, by]])
    d = min(d, _point_seg(cx, cy, seg[0]).min(), _point_seg(dx, dy, seg[0]).min())
    if _intersects(ax, ay, bx, by, cx, cy, dx, dy).any():
        return 0.0
    return float(d)


def _point_seg(px, py, seg):
    seg = np.atleast_2d(seg)
    x1, y1, x2, y2 = seg.T
    vx, vy = x2 - x1, y2 - y1
    ll = np.maximum(vx * vx + vy * vy, 1e-18)
    t = np.clip(((px - x1) * vx + (py - y1) * vy) / ll, 0.0, 1.0)
    return np.hypot(px - (x1 + t * vx), py - (y1 + t * vy))


def _intersects(ax, ay, bx, by, cx, cy, dx, dy):
    def cross(ox, oy, px, py, qx, qy):
        return (px - ox) * (qy - oy) - (py - oy) * (qx - ox)
    d1 = cross(cx, cy, dx, dy, ax, ay)
    d2 = cross(cx, cy, dx, dy, bx, by)
    d3 = cross(ax, ay, bx, by, cx, cy)
    d4 = cross(ax, ay, bx, by, dx, dy)
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def astar(blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]] | None:
    """8-connected A* on a boolean grid (iy, ix), no corner cutting; None when unreachable."""
    ny, nx = blocked.shape
    g = {start: 0.0}
    parent = {start: None}
    heap = [(0.0, start)]
    moves = [(dy, dx, SQRT2 if dy and dx else 1.0) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx]
    while heap:
        _, cur = heapq.heappop(heap)
        if cur == goal:
            path = []
            while cur is not None:
                path.append(cur)
                cur = parent[cur]
            return path[::-1]
        cy, cx = cur
        for dy, dx, cost in moves:
            y, x = cy + dy, cx + dx
            if not (0 <= y < ny and 0 <= x < nx) or blocked[y, x]:
                continue
            if dy and dx and (blocked[cy, x] or blocked[y, cx]):
                continue
            ng = g[cur] + cost
            if ng < g.get((y, x), math.inf):
                g[(y, x)] = ng
                parent[(y, x)] = cur
                h = math.hypot(goal[0] - y, goal[1] - x)
                heapq.heappush(heap, (ng + h, (y, x)))
    return None


def string_pull(points: list[tuple[float, float]], walls: np.ndarray, radius: float) -> list[tuple[float, float]]:
    """Greedy shortcutting: from each kept point jump to the farthest point in clear sight."""
    out = [points[0]]
    i = 0
    while i < len(points) - 1:
        j = len(points) - 1
        while j > i + 1 and segment_clearance(points[i], points[j], walls) < radius:
            j -= 1
        out.append(points[j])
        i = j
    return out


def path_length(points) -> float:
    return float(sum(math.dist(p, q) for p, q in zip(points, points[1:])))


def shortest_path(arena, start, goal, radius: float, resolution: float = 0.0025) -> list[tuple[float, float]]:
    """Waypoints [m] of the shortest collision-free path for a disc of ``radius`` (raises if none)."""
    blocked, (ox, oy), res = arena.occupancy(resolution, inflate=radius)

    def cell(p):
        ix = min(max(int((p[0] - ox) / res), 0), blocked.shape[1] - 1)
        iy = min(max(int((p[1] - oy) / res), 0), blocked.shape[0] - 1)
        return iy, ix

    s, g = cell(start), cell(goal)
    blocked = blocked.copy()
    blocked[s] = blocked[g] = False
    cells = astar(blocked, s, g)
    if cells is None:
        raise ValueError(f"no path for radius {radius} m from {start} to {goal} in {arena.name!r}")
    pts = [tuple(start[:2])] + [(ox + (ix + 0.5) * res, oy + (iy + 0.5) * res) for iy, ix in cells[1:-1]]
    pts.append(tuple(goal[:2]))
    return string_pull(pts, np.asarray(arena.segments, dtype=float), radius * 0.999)


def lstar(path, goal, tolerance: float) -> tuple[float, float]:
    """SPL's L* from a shortest path to ``goal``: its length to the tolerance circle (the stopping rule the
    robot's path P is measured with), and to the centre."""
    return path_length(until_circle(path, goal, tolerance)), path_length(path)


def until_circle(points, centre, radius: float) -> list[tuple[float, float]]:
    """The polyline up to where it first comes within ``radius`` of ``centre`` (the robot's stopping rule).

    Cut on the shortest path to the centre, this is the shortest path to the
    tolerance circle when the robot's free space within ``radius`` of the
    centre is star-shaped around it (a point of the circle then sees the
    centre, so no path to the circle is shorter than L* - radius).
    """
    pts = [tuple(p[:2]) for p in points]
    cx, cy = centre
    if math.dist(pts[0], centre) <= radius:
        return pts[:1]
    for i, (a, b) in enumerate(zip(pts, pts[1:])):
        dx, dy = b[0] - a[0], b[1] - a[1]
        fx, fy = a[0] - cx, a[1] - cy
        qa, qb, qc = dx * dx + dy * dy, 2 * (fx * dx + fy * dy), fx * fx + fy * fy - radius * radius
        disc = qb * qb - 4 * qa * qc
        if qa > 0 and disc >= 0:
            t = (-qb - math.sqrt(disc)) / (2 * qa)  # the first crossing along a -> b
            if 0.0 <= t <= 1.0:
                return pts[: i + 1] + [(a[0] + t * dx, a[1] + t * dy)]
    return pts
