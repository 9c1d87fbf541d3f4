"""What the IR has sensed, as an occupancy grid, and the distance to a goal under the freespace assumption.

The learner's optimism values an untried direction by the reward of a run along it and then a straight run to the
goal (``rules.heading_optimism``). That straight run passes through walls the robot has already felt: in a dead end
every direction toward the goal keeps its optimistic value until it has been tried from each neuron there. Here the
IR readings the obstacle detector forwards mark cells of a grid in the odometry frame as blocked; unknown cells count
as free (the freespace assumption of D* and of Koenig's "greedy mapping"), so the distance from a point to the goal
is the shortest path around what has been sensed, never longer than the true one when the readings are right.

Pure logic, no zenoh: ``sense`` marks cells from one reading, ``distances`` gives the freespace distance of points to
a goal, ``clipped`` shortens runs that would cross a blocked cell.
"""

from __future__ import annotations

import math

import numpy as np

from khepera.services.robot import constants as K
from khepera.services.robot.ir_range import reading_range, sensor_points

OCTILE = math.sqrt(4 - 2 * math.sqrt(2))  # the 8-neighbour path's largest overestimate of a Euclidean distance
_STEPS = ((0, 1, 1.0), (1, 0, 1.0), (0, -1, 1.0), (-1, 0, 1.0),
          (1, 1, math.sqrt(2)), (1, -1, math.sqrt(2)), (-1, 1, math.sqrt(2)), (-1, -1, math.sqrt(2)))


def hit_points(x: float, y: float, theta: float, values, level: float) -> np.ndarray:
    """(M, 2) odometry-frame points where the sensors reading at least ``level`` see a surface."""
    pts = sensor_points(x, y, theta, reading_range(values, level))
    return pts[np.isfinite(pts[:, 0])]


class FreespaceMap:
    """Blocked cells from IR hits (inflated by ``inflate``), and goal distances around them (cached per goal)."""

    def __init__(self, bounds, cell: float = 0.02, inflate: float = 0.02, level: float = 250.0, margin: float = 0.1):
        xmin, ymin, xmax, ymax = (float(b) for b in bounds)
        self.cell, self.level = float(cell), float(level)
        self.lo = np.array([xmin - margin, ymin - margin])
        self._lo = (float(self.lo[0]), float(self.lo[1]))
        self.shape = (int(math.ceil((xmax - xmin + 2 * margin) / cell)) + 1,
                      int(math.ceil((ymax - ymin + 2 * margin) / cell)) + 1)
        self._top = np.array(self.shape) - 1  # the last cell index on each axis
        self.blocked = np.zeros(self.shape, dtype=bool)  # near a surface the IR saw
        self.visited = np.zeros(self.shape, dtype=bool)  # the robot's centre has been there: free, whatever the IR said
        r = int(math.floor(inflate / cell + 1e-9))
        di, dj = np.mgrid[-r:r + 1, -r:r + 1]
        keep = np.hypot(di, dj) * cell <= inflate + 1e-9
        self._disk = np.stack([di[keep], dj[keep]], axis=1)
        self.version = 0  # +1 at each ``commit`` after cells became blocked: the distances follow the committed map
        self.pending = 0  # cells blocked since the last commit
        self.changes = 0  # +1 whenever a cell became blocked or visited: ``walls`` (and the runs ``clipped`` stops) change
        self._field: tuple | None = None  # (goal, version, distance grid)
        self.fields = 0  # distance grids computed (for the cost figures)

    # ---------------------------------------------------------------- sensing
    def _cells(self, pts: np.ndarray) -> np.ndarray:
        return np.floor((pts - self.lo) / self.cell).astype(np.int64)

    def _inside(self, cells: np.ndarray) -> np.ndarray:
        """Whether each cell index (..., 2) lies on the grid."""
        return ((cells[..., 0] >= 0) & (cells[..., 1] >= 0) & (cells[..., 0] < self.shape[0])
                & (cells[..., 1] < self.shape[1]))

    def sense(self, x: float, y: float, theta: float, values) -> int:
        """Mark the robot's own cell free and the cells around every surface the reading sees blocked; returns
        how many cells became blocked or were found free again."""
        # ``_cells`` of the one point, in floats (the same operations, so the same cell)
        i, j = math.floor((x - self._lo[0]) / self.cell), math.floor((y - self._lo[1]) / self.cell)
        cleared = 0
        if 0 <= i < self.shape[0] and 0 <= j < self.shape[1] and not self.visited[i, j]:
            self.visited[i, j] = True
            self.changes += 1
            cleared = int(self.blocked[i, j])
            self.pending += cleared
        if len(values) != K.N_SENSORS or max(values) < self.level:
            return cleared
        pts = hit_points(x, y, theta, values, self.level)
        if not len(pts):
            return 0
        cells = (self._cells(pts)[:, None, :] + self._disk[None, :, :]).reshape(-1, 2)
        inside = self._inside(cells)
        ci, cj = cells[inside, 0], cells[inside, 1]
        fresh = ~self.blocked[ci, cj]
        new = int((fresh & ~self.visited[ci, cj]).sum())
        self.blocked[ci, cj] = True
        self.changes += bool(fresh.any())
        self.pending += new
        return new + cleared

    @property
    def walls(self) -> np.ndarray:
        """Cells the robot's centre cannot enter as far as it knows: near a sensed surface and never visited."""
        return self.blocked & ~self.visited

    def commit(self) -> bool:
        """Let the distances follow the cells blocked since the last commit (a new distance grid is computed when
        one is next needed); returns whether there were any."""
        if not self.pending:
            return False
        self.pending = 0
        self.version += 1
        return True

    # ---------------------------------------------------------------- distances
    def field(self, goal) -> np.ndarray:
        """[m] 8-neighbour path length from every cell to the goal's cell through unblocked cells (inf: none)."""
        key = (float(goal[0]), float(goal[1]))
        if self._field is not None and self._field[0] == key and self._field[1] == self.version:
            return self._field[2]
        gi, gj = np.minimum(np.maximum(self._cells(np.array([key]))[0], 0), self._top)
        free = ~self.walls
        free[gi, gj] = True
        n0, n1 = self.shape
        pad = np.full((n0 + 2, n1 + 2), np.inf)
        pad[1 + gi, 1 + gj] = 0.0
        inner = pad[1:-1, 1:-1]
        while True:
            best = inner.copy()
            for di, dj, w in _STEPS:
                np.minimum(best, pad[1 + di:n0 + 1 + di, 1 + dj:n1 + 1 + dj] + w, out=best)
            best[~free] = np.inf
            if np.array_equal(best, inner):
                break
            inner[...] = best
        d = inner.copy() * self.cell
        self._field = (key, self.version, d)
        self.fields += 1
        return d

    def grid_now(self):
        """The distance grid ``field`` made last (None before any): an object whose identity says it is the same."""
        return None if self._field is None else self._field[2]

    def distances(self, points: np.ndarray, goal) -> np.ndarray:
        """[m] freespace distance from each point (..., 2) to the goal: the Euclidean distance where nothing sensed
        is in the way, the path around the blocked cells (less the 8-neighbour path's overestimate) where it is."""
        pts = np.asarray(points, dtype=float)
        straight = np.hypot(pts[..., 0] - goal[0], pts[..., 1] - goal[1])
        if not self.version:
            return straight
        grid = self.field(goal)
        cells = np.minimum(np.maximum(self._cells(pts), 0), self._top)  # np.clip's values, without its wrapper
        around = grid[cells[..., 0], cells[..., 1]] / OCTILE
        return np.where(np.isfinite(around), np.maximum(straight, around - self.cell), straight)

    def visible(self, x: float, y: float, points: np.ndarray, samples: int = 8) -> np.ndarray:
        """(M,) whether the straight line from (x, y) to each point crosses no blocked cell."""
        if not self.version or not len(points):
            return np.ones(len(points), dtype=bool)
        start = np.array([[x, y]])
        ends = self.clipped(start, np.asarray(points, dtype=float)[None, :, :], samples)[0]
        return np.hypot(*(ends - points).T) < 1e-9

    def clipped(self, starts: np.ndarray, ends: np.ndarray, samples: int = 6) -> np.ndarray:
        """Each run from ``starts`` (N, 2) to ``ends`` (N, K, 2) stopped at the last point before a blocked cell
        (the start's own cell does not count: a neuron may sit beside a wall)."""
        if not self.version:
            return ends
        t = np.arange(1, samples + 1) / samples  # (S,)
        s = starts[:, None, None, :]
        path = s + (ends[:, :, None, :] - s) * t[None, None, :, None]  # (N, K, S, 2)
        cells = self._cells(path)
        inside = self._inside(cells)
        ci = np.minimum(np.maximum(cells[..., 0], 0), self.shape[0] - 1)
        cj = np.minimum(np.maximum(cells[..., 1], 0), self.shape[1] - 1)
        start_cell = self._cells(starts)[:, None, None, :]
        own = (cells == start_cell).all(axis=-1)
        hit = inside & self.walls[ci, cj] & ~own
        first = np.where(hit.any(axis=-1), hit.argmax(axis=-1), samples)  # (N, K): samples before the first hit
        frac = (first / samples)[..., None]
        return starts[:, None, :] + (ends - starts[:, None, :]) * frac
