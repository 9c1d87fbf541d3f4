"""Arenas: wall segments, obstacle polygons, start and goal, loaded from files.

File formats are documented in docs/arenas.md. All lengths in metres, arena frame
x right, y up, headings in radians CCW from +x.
"""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from khepera.protocol.errors import ConfigError

from khepera.sim import geometry as geo
from khepera.sim import movingai

ARENA_DIR = Path(__file__).resolve().parent / "arenas"
SHIPPED = ("paper", "open", "wall", "maze")


@dataclass(frozen=True, eq=False)
class Arena:
    """A static arena. `segments` include the outer walls and polygon edges."""

    name: str
    segments: np.ndarray  # (N, 4) x1, y1, x2, y2 [m]
    bounds: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax [m]
    start: tuple[float, float, float]  # x [m], y [m], theta [rad]
    goal: tuple[float, float]  # [m]
    goal_tolerance: float = 0.03  # [m]
    goals: tuple[tuple[float, float], ...] = ()  # for changing-goal runs
    polygons: tuple[np.ndarray, ...] = ()  # obstacle polygons (K, 2) [m]
    description: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "_walls", geo.SegmentSet(self.segments))
        object.__setattr__(self, "_polys", geo.PolygonSet(self.polygons))

    @property
    def size(self) -> tuple[float, float]:
        xmin, ymin, xmax, ymax = self.bounds
        return (xmax - xmin, ymax - ymin)

    def clearance(self, x: float, y: float) -> float:
        """Distance [m] from the point to the nearest wall (0 inside an obstacle)."""
        if self.inside_obstacle(x, y):
            return 0.0
        return float(self._walls.distances(np.array([[x, y]]))[0])

    def inside_obstacle(self, x, y):
        """True where (x, y) lies inside an obstacle polygon or outside the bounds."""
        shape = np.shape(np.broadcast(np.asarray(x), np.asarray(y)))
        px, py = (np.broadcast_to(v, shape).ravel() for v in (x, y))
        xmin, ymin, xmax, ymax = self.bounds
        out = (px < xmin) | (px > xmax) | (py < ymin) | (py > ymax) | self._polys.contains(px, py)
        return out.reshape(shape) if shape else bool(out[0])

    def is_free(self, x: float, y: float, radius: float = 0.0) -> bool:
        """Can a disc of `radius` [m] centred at (x, y) stand here?"""
        return bool(not self.inside_obstacle(x, y)) and self.clearance(x, y) >= radius

    def random_free_point(self, rng: np.random.Generator, margin: float = 0.03,
                          tries: int = 10000) -> tuple[float, float]:
        """A uniformly drawn point with at least `margin` [m] clearance."""
        xmin, ymin, xmax, ymax = self.bounds
        for _ in range(tries):
            x, y = rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)
            if self.is_free(x, y, margin):
                return (float(x), float(y))
        raise ValueError(f"no free point with margin {margin} m in arena {self.name!r}")

    def occupancy(self, resolution: float = 0.005, inflate: float = 0.0):
        """Grid for planners -> (blocked[iy, ix] bool, origin (x, y) [m], resolution [m]).

        Cell (iy, ix) has centre origin + ((ix + .5) * res, (iy + .5) * res); it is
        blocked when its centre is inside an obstacle or closer than `inflate` to a wall.
        """
        xmin, ymin, xmax, ymax = self.bounds
        nx = max(1, int(round((xmax - xmin) / resolution)))
        ny = max(1, int(round((ymax - ymin) / resolution)))
        cx = xmin + (np.arange(nx) + 0.5) * resolution
        cy = ymin + (np.arange(ny) + 0.5) * resolution
        gx, gy = np.meshgrid(cx, cy)
        px, py = gx.ravel(), gy.ravel()
        pts = np.stack([px, py], axis=1)
        chunks = range(0, len(pts), 2048)
        dist = np.concatenate([self._walls.distances(pts[i:i + 2048]) for i in chunks])
        inside = np.concatenate([self.inside_obstacle(px[i:i + 2048], py[i:i + 2048]) for i in chunks])
        blocked = (dist < inflate) | inside
        return blocked.reshape(ny, nx), (xmin, ymin), resolution


def outer_walls(bounds) -> np.ndarray:
    xmin, ymin, xmax, ymax = bounds
    corners = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]], dtype=float)
    return geo.polygon_segments(corners)


def box_polygon(box) -> np.ndarray:
    x0, y0, x1, y1 = (float(v) for v in box)
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def load_arena(name_or_path: str | Path, cell_size: float | None = None) -> Arena:
    """A shipped arena by name (`paper`, `open`, `wall`, `maze`) or a file path
    (`.toml`, `.json`, or a Moving AI `.map` with `cell_size` [m])."""
    path = Path(name_or_path)
    if str(name_or_path) in SHIPPED or (not path.exists() and not path.suffix):
        path = ARENA_DIR / f"{name_or_path}.toml"
    if not path.exists():
        raise FileNotFoundError(f"no arena {name_or_path!r} (shipped: {', '.join(SHIPPED)})")
    if path.suffix == ".map":
        spec = {"name": path.stem, "map": path.name}
        companion = path.with_suffix(".toml")
        if companion.exists():
            spec = {**_read_spec(companion), **spec}
    else:
        spec = _read_spec(path)
    if cell_size is not None:
        spec["cell_size"] = cell_size
    return arena_from_spec(spec, base=path.parent, default_name=path.stem)


def _read_spec(path: Path) -> dict:
    if path.suffix == ".toml":
        return tomllib.loads(path.read_text())
    if path.suffix == ".json":
        return json.loads(path.read_text())
    raise ConfigError(f"unknown arena file type {path.suffix!r} (use .toml, .json or .map)")


def arena_from_spec(spec: dict, base: Path = ARENA_DIR, default_name: str = "arena") -> Arena:
    """Build an Arena from a parsed TOML/JSON mapping (see docs/arenas.md)."""
    polygons = [box_polygon(b) for b in spec.get("boxes", [])]
    polygons += [np.asarray(p, dtype=float).reshape(-1, 2) for p in spec.get("polygons", [])]
    walls = [np.asarray(spec.get("walls", []), dtype=float).reshape(-1, 4)]
    walls += [geo.polygon_segments(p) for p in polygons]
    grid_marks = {}
    if "map" in spec:  # map cells: merged boundary edges as walls, rectangles for planners
        bounds, extra_polys, extra_walls, grid_marks = _map_geometry(spec, base)
        polygons += extra_polys
        walls.append(extra_walls)
    elif "bounds" in spec:
        bounds = tuple(float(v) for v in spec["bounds"])
    else:
        w, h = spec.get("size", (0.30, 0.30))
        bounds = (0.0, 0.0, float(w), float(h))
    segs = np.vstack([outer_walls(bounds), *walls])
    start = _start(spec.get("start", grid_marks.get("start")), bounds)
    goal = spec.get("goal", grid_marks.get("goal"))
    if goal is None:
        goal = (bounds[2] - (start[0] - bounds[0]), bounds[3] - (start[1] - bounds[1]))
    return Arena(
        name=str(spec.get("name", default_name)), segments=segs, bounds=bounds, start=start,
        goal=(float(goal[0]), float(goal[1])),
        goal_tolerance=float(spec.get("goal_tolerance", 0.03)),
        goals=tuple((float(g[0]), float(g[1])) for g in spec.get("goals", [])),
        polygons=tuple(polygons), description=str(spec.get("description", "")),
        meta={k: spec[k] for k in ("map", "cell_size") if k in spec},
    )


def _start(value, bounds) -> tuple[float, float, float]:
    if value is None:
        value = (bounds[0] + 0.04, bounds[1] + 0.04)
    theta = float(value[2]) if len(value) > 2 else 0.0
    return (float(value[0]), float(value[1]), math.remainder(theta, 2 * math.pi))


def _map_geometry(spec: dict, base: Path):
    grid = movingai.parse_map((base / spec["map"]).read_text())
    cell = float(spec.get("cell_size", 0.04))
    h, w = grid.blocked.shape
    marks = {}
    if grid.start_cell is not None:
        marks["start"] = movingai.cell_centre(grid, grid.start_cell, cell)
    if grid.goal_cell is not None:
        marks["goal"] = movingai.cell_centre(grid, grid.goal_cell, cell)
    polys = movingai.blocked_rectangles(grid.blocked, cell)
    walls = movingai.boundary_segments(grid.blocked, cell)
    return (0.0, 0.0, w * cell, h * cell), polys, walls, marks
