"""Plain-float kinematics and contact helpers for the World's hot loops.

Wheel travels are in metres; `near` walls are tuples (x1, y1, dx, dy, 1/len^2).
"""
from __future__ import annotations

import math

from khepera.services.robot import constants as K
INV_BASE = 1.0 / K.WHEEL_BASE  # [1/m]


def arc(x: float, y: float, th: float, gl: float, gr: float):
    """One exact arc from wheel travels [m] -> (x, y, theta, chord, mid heading, dtheta)."""
    ds, dth = 0.5 * (gl + gr), (gr - gl) * INV_BASE
    mid = th + 0.5 * dth
    h2 = dth * dth
    chord = ds * (1.0 - h2 * (1.0 / 24.0 - h2 * (1.0 / 1920.0)))  # ds * sinc(dth / 2)
    return x + chord * math.cos(mid), y + chord * math.sin(mid), th + dth, chord, mid, dth


def integrate(x: float, y: float, th: float, ground: list):
    """Chain of arcs -> (xs, ys, thetas, path length [m])."""
    xs, ys, ths = [], [], []
    path = 0.0
    cos, sin = math.cos, math.sin
    add_x, add_y, add_th = xs.append, ys.append, ths.append
    for gl, gr in ground:  # arc() inlined: this loop is the hot path
        dth = (gr - gl) * INV_BASE
        h2 = dth * dth
        chord = 0.5 * (gl + gr) * (1.0 - h2 * (1.0 / 24.0 - h2 * (1.0 / 1920.0)))
        mid = th + 0.5 * dth
        x += chord * cos(mid)
        y += chord * sin(mid)
        th += dth
        add_x(x)
        add_y(y)
        add_th(th)
        path += chord if chord >= 0.0 else -chord  # abs() without the call
    return xs, ys, ths, path


def nearest(x: float, y: float, near):
    """(closest x, closest y, distance) over the given walls; (x, y, inf) if none."""
    bx, by, best = x, y, math.inf
    hypot = math.hypot
    for x1, y1, dx, dy, inv in near:
        t = ((x - x1) * dx + (y - y1) * dy) * inv
        t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t  # = min(1, max(0, t)), NaN aside
        px, py = x1 + t * dx, y1 + t * dy
        dist = hypot(x - px, y - py)
        if dist < best:
            bx, by, best = px, py, dist
    return bx, by, best


def push_out(x: float, y: float, r: float, near):
    """Project a disc centre out of the walls, deepest first -> (x, y, distance before
    the push, or the final clearance); distance None when it cannot be resolved."""
    first = None
    hypot = math.hypot
    for _ in range(4):
        px, py, dist = x, y, math.inf  # nearest(x, y, near), inlined
        for x1, y1, dx, dy, inv in near:
            t = ((x - x1) * dx + (y - y1) * dy) * inv
            t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
            qx, qy = x1 + t * dx, y1 + t * dy
            d = hypot(x - qx, y - qy)
            if d < dist:
                px, py, dist = qx, qy, d
        first = dist if first is None else first
        if dist >= r:
            return x, y, min(first, dist)
        if dist < 1e-12:
            return x, y, None
        push = (r - dist) * (1.0 + 1e-9) + 1e-12
        x, y = x + (x - px) / dist * push, y + (y - py) / dist * push
    return x, y, None
