"""Moving AI grid maps (`.map`, the path-finding benchmark format) -> geometry.

Format (https://movingai.com/benchmarks/formats.html):

    type octile
    height H
    width W
    map
    <H rows of W characters>

`.` `G` `S` are passable; `@` `O` `T` `W` are blocked (we treat any other
character as blocked too). Row 0 is the top of the map: it is placed at the
largest y so the arena frame stays x right, y up. Optional letters `s` / `g`
(lowercase, not in the benchmark) mark a start / goal cell and count as passable.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PASSABLE = set(".GSsg")


@dataclass(frozen=True)
class GridMap:
    """A parsed map: `blocked[row, col]`, row 0 at the top; marks are (row, col)."""

    blocked: np.ndarray
    start_cell: tuple[int, int] | None = None
    goal_cell: tuple[int, int] | None = None


def parse_map(text: str) -> GridMap:
    """Parse the text of a `.map` file."""
    lines = [ln.rstrip("\r") for ln in text.splitlines()]
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        parts = lines[i].split()
        if len(parts) >= 2:
            header[parts[0].lower()] = parts[1]
        i += 1
    if i == len(lines) or "height" not in header or "width" not in header:
        raise ValueError("not a Moving AI map: needs 'height', 'width' and 'map' lines")
    h, w = int(header["height"]), int(header["width"])
    rows = lines[i + 1 : i + 1 + h]
    if len(rows) != h or any(len(r) < w for r in rows):
        raise ValueError(f"map body must have {h} rows of {w} characters")
    blocked = np.array([[c not in PASSABLE for c in r[:w]] for r in rows], dtype=bool)
    return GridMap(blocked, _find(rows, "sS"), _find(rows, "gG"))


def _find(rows: list[str], chars: str) -> tuple[int, int] | None:
    for r, row in enumerate(rows):
        for c, ch in enumerate(row):
            if ch in chars:
                return (r, c)
    return None


def cell_centre(grid: GridMap, cell: tuple[int, int], cell_size: float) -> tuple[float, float]:
    """Arena coordinates [m] of a cell's centre."""
    h = grid.blocked.shape[0]
    r, c = cell
    return ((c + 0.5) * cell_size, (h - 1 - r + 0.5) * cell_size)


def boundary_segments(blocked: np.ndarray, cell_size: float) -> np.ndarray:
    """Edges between blocked and free cells, merged along rows/columns -> (N, 4) [m]."""
    h, w = blocked.shape
    pad = np.pad(blocked, 1, constant_values=True)  # the outer walls close the map
    segs: list[tuple[float, float, float, float]] = []
    # interior lines only: the arena's outer walls close the map border
    for r in range(2, h + 1):
        diff = pad[r - 1, 1:-1] != pad[r, 1:-1]
        y = (h - (r - 1)) * cell_size
        for c0, c1 in _runs(diff):
            segs.append((c0 * cell_size, y, c1 * cell_size, y))
    for c in range(2, w + 1):
        diff = pad[1:-1, c - 1] != pad[1:-1, c]
        x = (c - 1) * cell_size
        for r0, r1 in _runs(diff):
            segs.append((x, (h - r0) * cell_size, x, (h - r1) * cell_size))
    return np.array(segs, dtype=float).reshape(-1, 4)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index runs [a, b) where mask is True."""
    out, start = [], None
    for i, v in enumerate(list(mask) + [False]):
        if v and start is None:
            start = i
        elif not v and start is not None:
            out.append((start, i))
            start = None
    return out


def blocked_rectangles(blocked: np.ndarray, cell_size: float) -> list[np.ndarray]:
    """Blocked cells as polygons, one rectangle per horizontal run of a row."""
    h = blocked.shape[0]
    polys = []
    for r in range(h):
        y0, y1 = (h - 1 - r) * cell_size, (h - r) * cell_size
        for c0, c1 in _runs(blocked[r]):
            x0, x1 = c0 * cell_size, c1 * cell_size
            polys.append(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
    return polys
