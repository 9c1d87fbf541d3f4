"""Pure helpers of the SOM-Q learner: steering, replay over stored transitions.

Everything here works on plain arrays (positions in metres, the odometry
frame) so the learner core stays small. ``plan_costs`` is the value backup
("replay") of the graph configuration: Bellman sweeps of
``cost_j = min_k (c_jk + cost_k)`` over the transitions the robot actually
experienced between neurons, with a virtual goal node; the utility stored in
``Wq`` is then ``gamma_plan ** (cost_j / step_length)``, i.e. the discounted
value of reaching the goal (reward 1 there, 0 elsewhere) under the best known
route through the map.
"""

from __future__ import annotations

import math

import numpy as np

INF = float("inf")


def wrap(angle: float) -> float:
    """Angle in (-pi, pi]. [rad]"""
    return math.atan2(math.sin(angle), math.cos(angle))


def steer(x: float, y: float, theta: float, tx: float, ty: float, speed: float, gain: float,
          power: float = 2.0) -> tuple[float, float]:
    """Normalised wheel speeds (a1, a2) driving from pose (x, y, theta) towards (tx, ty).

    Forward speed falls with the heading error as cos^power (turn in place beyond 90 deg);
    the turn is proportional to the heading error. [m], [rad]
    """
    err = wrap(math.atan2(ty - y, tx - x) - theta)
    forward = speed * max(0.0, math.cos(err)) ** power
    turn = max(-speed, min(speed, gain * err))
    return forward - turn, forward + turn


def along(config, direction, x: float, y: float, theta: float, test: bool) -> tuple[float, float]:
    """Normalised wheel speeds that turn the robot toward a direction of travel (odometry frame) and drive along
    it: ``steer`` at a point one metre away in that direction, at ``config``'s ``test_speed`` in the test (when
    set) and ``heading_speed`` otherwise (zero vector: stop). ``config``: a ``SomQConfig``."""
    dx, dy = float(direction[0]), float(direction[1])
    if dx == 0.0 and dy == 0.0:
        return 0.0, 0.0
    speed = config.test_speed if test and config.test_speed > 0 else config.heading_speed
    return steer(x, y, theta, x + dx, y + dy, speed, config.heading_gain, config.heading_power)


def plan_costs(pos: np.ndarray, links: np.ndarray, active: np.ndarray, near_rate: np.ndarray,
               goal: tuple[float, float], goal_radius: float, unknown_factor: float,
               near_penalty: float) -> tuple[np.ndarray, np.ndarray]:
    """Cost-to-goal [m] of every neuron and its best successor (-1: the goal itself, -2: none).

    ``pos`` (N, 2) neuron positions [m]; ``links`` (N, N) counts of experienced
    transitions (symmetrised here: a differential drive can retrace a move);
    ``near_rate`` (N,) fraction of visits in which an obstacle was near. An
    edge into a neuron costs its length times ``1 + near_penalty * near_rate``.
    Every neuron also links to the goal: at its distance if within
    ``goal_radius``, else at ``unknown_factor`` times that (unexplored ground).
    """
    n = len(pos)
    diff = pos[:, None, :] - pos[None, :, :]
    length = np.sqrt((diff ** 2).sum(-1))
    sym = (links + links.T) > 0
    ok = sym & active[:, None] & active[None, :]
    edge = np.where(ok, length * (1.0 + near_penalty * near_rate[None, :]), INF)
    np.fill_diagonal(edge, INF)
    to_goal = np.sqrt(((pos - np.asarray(goal)) ** 2).sum(-1))
    direct = np.where(to_goal <= goal_radius, to_goal, unknown_factor * to_goal)
    direct = np.where(active, direct, INF)
    cost = direct.copy()
    for _ in range(n):
        via = (edge + cost[None, :]).min(axis=1)
        new = np.minimum(direct, via)
        if np.array_equal(new, cost):
            break
        cost = new
    succ = np.argmin(edge + cost[None, :], axis=1)
    via = edge[np.arange(n), succ] + cost[succ]
    succ = np.where(direct <= via, -1, succ)
    succ = np.where(np.isfinite(cost), succ, -2)
    return cost, succ


def _off_chord(points, a, b) -> float:
    """Largest distance [m] of ``points`` from the segment a-b."""
    ax, ay = a
    vx, vy = b[0] - ax, b[1] - ay
    ll = vx * vx + vy * vy
    worst = 0.0
    for px, py in points:
        t = 0.0 if ll < 1e-18 else min(1.0, max(0.0, ((px - ax) * vx + (py - ay) * vy) / ll))
        worst = max(worst, math.hypot(px - (ax + t * vx), py - (ay + t * vy)))
    return worst


def route(start: int, succ: np.ndarray, limit: int = 64) -> list[int]:
    """Neurons from ``start`` along best successors; ends with -1 when the goal is reached."""
    out, node = [], start
    while node >= 0 and node not in out and len(out) < limit:
        out.append(node)
        node = int(succ[node])
    if node == -1:
        out.append(-1)
    return out


def lookahead_target(start: int, pos: np.ndarray, succ: np.ndarray, goal: tuple[float, float],
                     here: tuple[float, float], distance: float, tolerance: float = INF) -> tuple[float, float]:
    """Point to steer at: the farthest route point within ``distance`` [m] of ``here`` whose chord
    from ``here`` passes within ``tolerance`` [m] of every route point before it (no corner cutting).
    The winner itself is skipped: the robot is already in its cell."""
    nodes = route(start, succ)
    points = [tuple(goal) if n == -1 else (float(pos[n, 0]), float(pos[n, 1])) for n in nodes]
    target = points[min(1, len(points) - 1)]  # at least the next neuron (the winner is where we are)
    for k in range(2, len(points)):
        if math.dist(points[k], here) > distance or _off_chord(points[1:k], here, points[k]) > tolerance:
            break
        target = points[k]
    return target
