"""SOM-Q learner core (pure numpy, no zenoh): a Kohonen map storing (p, d, g, a, q).

Each neuron holds 9 weights: position p (2), direction d (2), goal g (2),
action a (2), utility q (1). Positions and goals are normalised by the
workspace bounds to [0, 1], the direction is (cos theta, sin theta), the
action is the pair of wheel speeds divided by ``wheel_scale``. One ``act``
call is one control step: it learns from the transition that ended at this
observation (learning phase) and returns the next wheel command.
The readings of the paper and each deviation are documented in
``docs/algorithm.md``; options live in ``SomQConfig`` (``somq_config``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from khepera.services.somq import plan as somq_plan
from khepera.services.somq.avoidance import AvoidanceGate
from khepera.services.somq.config import CONFIGS, GRAPH, PAPER, SomQConfig, variant  # noqa: F401  (re-exported)
from khepera.services.somq.store import MapFileError, load_map, save_map  # noqa: F401
from khepera.services.somq.aligned import aligned_empty
from khepera.services.somq.policy import Percept

P, D, G, A, Q = slice(0, 2), slice(2, 4), slice(4, 6), slice(6, 8), 8
N_WEIGHTS = 9
DEFAULT_BOUNDS = (-0.3, -0.3, 0.3, 0.3)  # [m] odometry frame


@dataclass(frozen=True)
class StepResult:
    left: int  # [Khepera speed units]
    right: int  # [Khepera speed units]
    reward: float  # of the transition that ended at this observation (0 at the first step)
    q: float  # Wq of the winner (nan without a winner)
    winner: int  # neuron index (-1: none)
    action: tuple[float, float]  # normalised wheel speeds (a1, a2)
    avoiding: bool  # the obstacle detector's action was used
    discounted_return: float  # G <- gamma * G + r over the phase (Fig. 4)


def _neighbours(rows: int, cols: int, shape: str) -> list[np.ndarray]:
    """Per neuron, the indices of its grid neighbours (winner excluded)."""
    out = []
    for i in range(rows * cols):
        r, c = divmod(i, cols)
        nb = []
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr, dc) == (0, 0) or not (0 <= rr < rows and 0 <= cc < cols):
                    continue
                if shape == "moore" or (shape == "von_neumann" and abs(dr) + abs(dc) == 1):
                    nb.append(rr * cols + cc)
        out.append(np.array(nb, dtype=np.intp))
    return out


RULES: dict[str, type] = {}  # config.rule -> learner class; services/somq/td.py adds "td"


class SomQ:
    """The learner; ``act(...) -> StepResult`` once per control step.

    ``SomQ(config)`` builds the TD learner of ``somq_td`` when ``config.rule == "td"``.
    """

    def __new__(cls, config: SomQConfig = PAPER, *args, **kwargs):
        if cls is SomQ and config.rule in RULES:
            return super().__new__(RULES[config.rule])
        return super().__new__(cls)

    def __init__(self, config: SomQConfig = PAPER, seed: int | None = None, bounds=DEFAULT_BOUNDS):
        self.config = config
        self.rng = np.random.default_rng(seed)
        self.bounds = tuple(float(b) for b in bounds)
        xmin, ymin, xmax, ymax = self.bounds
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"SomQ: empty bounds {bounds}")
        self._lo = np.array([xmin, ymin])
        self._span = np.array([xmax - xmin, ymax - ymin])
        self._span_xy = (float(self._span[0]), float(self._span[1]))
        n = config.size
        self.weights = self._initial_weights(n)
        self.visits = np.zeros(n, dtype=np.int64)
        self.near_hits = np.zeros(n)  # accumulated obstacle signal per neuron (see obstacle_signal)
        self.links = np.zeros((n, n), dtype=np.int32)
        self.active = np.full(n, config.growth == "none")
        self.refresh_active()
        self._nb = _neighbours(config.rows, config.cols, config.neighbourhood)
        self._nbw = [np.concatenate(([j], nb)).astype(np.intp) for j, nb in enumerate(self._nb)]
        self._sel = np.array([config.weight_p] * 2 + [config.weight_d] * 2 + [config.weight_g] * 2
                             + [0.0, 0.0, config.weight_q])
        used = np.flatnonzero(self._sel)
        self._span_cols = (int(used[0]), int(used[-1]) + 1) if used.size else (0, N_WEIGHTS)
        lo, hi = self._span_cols
        self._sel_span = self._sel[lo:hi].copy()
        self._diff, self._tile, self._dist = aligned_empty((n, N_WEIGHTS)), aligned_empty((n, N_WEIGHTS)), aligned_empty(n)
        self._tables: dict[tuple[int, bool, bool], tuple] = {}  # (neuron, kohonen, q) -> _update_table
        self._plan_key = None
        self.reset_episode()

    def _initial_weights(self, n: int) -> np.ndarray:
        c, u = self.config, self.rng.uniform
        w = aligned_empty((n, N_WEIGHTS))
        w[:, P], w[:, G] = u(0, 1, (n, 2)), u(0, 1, (n, 2))
        ang = u(-math.pi, math.pi, n)
        w[:, 2], w[:, 3] = np.cos(ang), np.sin(ang)
        w[:, A] = u(c.a_low, c.a_high, (n, 2))
        w[:, Q] = u(-1, 1, n)
        return w

    # ---------------------------------------------------------------- episode
    def reset_episode(self) -> None:
        """New start: no transition pending, discounted return back to 0."""
        self._pending = None  # (situation, action, neuron, near)
        self._last_neuron = -1
        self.discounted_return = 0.0
        self._waypoint = None
        self._waypoint_age = 0
        self._gate = AvoidanceGate(self.config)

    # ---------------------------------------------------------------- scaling
    def situation(self, x, y, theta, gx, gy) -> np.ndarray:
        """Probe vector (p, d, g, a = 0, q = 1), normalised."""
        (x0, y0), (sx, sy) = self._lo, self._span
        return np.array([(x - x0) / sx, (y - y0) / sy, math.cos(theta), math.sin(theta),
                         (gx - x0) / sx, (gy - y0) / sy, 0.0, 0.0, 1.0])

    def metres(self, normalised) -> np.ndarray:
        return np.asarray(normalised) * self._span + self._lo

    # ---------------------------------------------------------------- evaluation
    def distances(self, probe: np.ndarray) -> np.ndarray:
        """d_j = sum_c w_c (probe_c - W_jc)^2; inactive neurons are infinitely far."""
        return self._distances_into(probe).copy()

    def _distances_into(self, probe: np.ndarray, tiled: np.ndarray | None = None) -> np.ndarray:
        """``distances`` in a buffer (overwritten by the next search), the same values. ``tiled``:
        ``_tiled(probe)`` when the caller has it: the subtraction of a probe repeated on every row needs
        no broadcast (numpy's costliest operation on this map)."""
        lo, hi = self._span_cols
        diff, d = self._diff, self._dist
        if tiled is None:  # tile into the difference buffer itself (``_tiled``'s buffer stays the caller's)
            np.copyto(diff, probe)
            tiled = diff
        np.subtract(self.weights, tiled, out=diff)
        np.multiply(diff, diff, out=diff)
        np.dot(diff if hi - lo == N_WEIGHTS else diff[:, lo:hi], self._sel_span, out=d)  # BLAS, as ``@``
        if self.config.growth != "none":
            np.add(d, self._far, out=d)
        return d

    def _tiled(self, probe: np.ndarray) -> np.ndarray:
        """The probe on every row (a buffer, valid until the next call; only ``act`` tiles): a step searches
        it once or twice (the paper's rule: Wq' before the update, the winner after)."""
        np.copyto(self._tile, probe)
        return self._tile

    def refresh_active(self) -> None:
        """Recompute the +inf distance offset of inactive neurons (after ``active`` changed)."""
        self._far = np.where(self.active, 0.0, np.inf)

    def winner(self, probe: np.ndarray, tiled: np.ndarray | None = None) -> int:
        """argmin_j of ``distances`` (-1: a growing map with no active neuron); ``tiled``: ``_tiled(probe)``."""
        d = self._distances_into(probe, tiled)
        k = int(d.argmin())
        if not d[k] < math.inf and self.config.growth != "none" and not self.active.any():
            return -1
        return k

    # ---------------------------------------------------------------- reward
    def reward(self, s: np.ndarray, s2: np.ndarray) -> float:
        c = self.config
        sx, sy = self._span
        dx, dy = s[4] - s[0], s[5] - s[1]
        dx2, dy2 = s2[4] - s2[0], s2[5] - s2[1]
        if c.reward == "sign":
            k = {"normalised": 1.0, "m": 1.0, "mm": 1000.0}[c.threshold_unit]
            if c.threshold_unit == "normalised":
                sx = sy = 1.0
            before = k * (abs(dx) * sx + abs(dy) * sy)
            after = k * (abs(dx2) * sx + abs(dy2) * sy)
            return -1.0 if after - before > c.reward_threshold else 1.0
        before, after = math.hypot(dx * sx, dy * sy), math.hypot(dx2 * sx, dy2 * sy)
        return max(-1.0, min(1.0, (before - after) / c.step_length))

    # ---------------------------------------------------------------- the step
    def act(self, p: Percept) -> StepResult:
        x, y, theta, gx, gy, near, avoid_left, avoid_right, phase = p[:9]
        if phase not in ("learn", "test"):
            raise ValueError(f"SomQ.act: phase {phase!r} is not 'learn' or 'test'")
        s = self.situation(x, y, theta, gx, gy)
        tiled = self._tiled(s)  # for the winner searches of this step
        r = 0.0
        if self._pending is not None:
            r = self.reward(self._pending[0], s)
            if phase == "learn":
                self._learn(s, r, tiled)
        self.discounted_return = self.config.gamma * self.discounted_return + r
        j = self.winner(s, tiled)
        avoiding = self._avoiding(near, avoid_left, avoid_right) and (
            phase == "learn" or self.config.avoid_in_test)
        if not avoiding and self._gate.hold and phase == "test":
            self._gate.hold = 0
        if avoiding:
            a = (avoid_left / self.config.wheel_scale, avoid_right / self.config.wheel_scale)
        elif phase == "learn":
            a = self._repel(self._explore(s, x, y, theta), avoid_left, avoid_right)
        else:
            a = self._exploit(j, s, x, y, theta)
            if self.config.test_action == "successor":
                a = self._repel(a, avoid_left, avoid_right)
        self._pending = (s, a, j, self._obstacle_signal(near, avoiding, avoid_left, avoid_right))
        q = float(self.weights[j, Q]) if j >= 0 else float("nan")
        left, right = (self._wheel(v) for v in a)
        return StepResult(left, right, r, q, j, (float(a[0]), float(a[1])), avoiding, self.discounted_return)

    def _avoiding(self, near: bool, left: int, right: int) -> bool:
        """Obstacle avoidance in control: near, cautious, or within avoid_hold steps of either."""
        return self._gate(near, left, right)

    def _obstacle_signal(self, near: bool, avoiding: bool, left: int, right: int) -> float:
        """How much this step says 'obstacle close' (0..1), accumulated per neuron for route costs."""
        c = self.config
        if c.obstacle_signal == "near":
            return float(near)
        if c.obstacle_signal == "avoiding":
            return float(avoiding)
        dev = abs(left - c.avoid_cruise) + abs(right - c.avoid_cruise)
        return min(1.0, dev / c.signal_scale)

    def _wheel(self, a: float) -> int:
        lim = self.config.wheel_limit
        return max(-lim, min(lim, int(round(a * self.config.wheel_scale))))

    # ---------------------------------------------------------------- actions
    def _repel(self, a, left: int, right: int) -> tuple[float, float]:
        """Add the avoidance vehicle's deviation from its free cruise (a Braitenberg repulsion field)."""
        c = self.config
        if c.repulsion == 0:
            return a
        k = c.repulsion / c.wheel_scale
        return (max(-1.0, min(1.0, a[0] + k * (left - c.avoid_cruise))),
                max(-1.0, min(1.0, a[1] + k * (right - c.avoid_cruise))))

    def _explore(self, s, x, y, theta) -> tuple[float, float]:
        c = self.config
        if c.exploration == "uniform":  # the paper's a_rand: no repulsion (repulsion = 0 there)
            a1, a2 = self.rng.uniform(c.a_low, c.a_high, 2)
            return float(a1), float(a2)
        here = np.array([x, y])
        if (self._waypoint is None or self._waypoint_age >= c.explore_hold
                or np.linalg.norm(self._waypoint - here) < 0.02
                or (c.waypoint_avoids and self._gate.events >= c.waypoint_avoids)):
            self._waypoint = self._new_waypoint()
            self._waypoint_age = self._gate.events = 0
        self._waypoint_age += 1
        return somq_plan.steer(x, y, theta, *self._waypoint, c.steer_speed, c.steer_gain)

    def _new_waypoint(self) -> np.ndarray:
        """Uniform in the workspace, or (novelty) the candidate farthest from every active neuron. [m]"""
        c = self.config
        if c.exploration == "waypoints" or not self.active.any():
            return self.metres(self.rng.uniform(0, 1, 2))
        cand = self.metres(self.rng.uniform(0, 1, (c.explore_candidates, 2)))
        pos = self.metres(self.weights[self.active][:, P])
        gap = np.sqrt(((cand[:, None, :] - pos[None, :, :]) ** 2).sum(-1)).min(axis=1)
        return cand[int(np.argmax(gap))]

    def _exploit(self, j, s, x, y, theta) -> tuple[float, float]:
        c = self.config
        goal = tuple(self.metres(s[G]))
        if c.test_action == "wa":
            if j < 0:
                return somq_plan.steer(x, y, theta, *goal, c.steer_speed, c.steer_gain)
            return float(self.weights[j, 6]), float(self.weights[j, 7])
        self.plan(goal)
        if j < 0 or self._succ[j] == -2:
            target = goal
        else:
            target = somq_plan.lookahead_target(j, self.metres(self.weights[:, P]), self._succ, goal, (x, y),
                                                c.lookahead, c.chord_tolerance)
        return somq_plan.steer(x, y, theta, *target, c.steer_speed, c.steer_gain, c.steer_power)

    # ---------------------------------------------------------------- learning
    def _learn(self, s2: np.ndarray, r: float, tiled: np.ndarray | None = None) -> None:
        """Fig. 3: Wq' from the probe (p', d', g, q = 1), then Kohonen on (p, d, g, a) and the Q rule on Wq.
        ``tiled``: ``_tiled(s2)`` for the search of Wq'."""
        c = self.config
        s, a, j, near = self._pending
        x = s.copy()
        x[A] = a
        if c.update_target == "performed":
            j = self._nearest_performed(x)
        k = self.winner(s2, tiled) if c.planning == "none" else -1
        q_next = float(self.weights[k, Q]) if k >= 0 else 0.0
        recruited = self._recruit_if_far(x, j) if c.growth == "rce" else -1
        if recruited >= 0:
            j = recruited
            if c.planning == "none":
                self._q_update(j, r, q_next)
        elif j < 0:
            return
        else:  # Kohonen on (p, d, g, a) and the Q rule on Wq in one move
            self._update(j, x, r + c.gamma * q_next if c.planning == "none" else None)
        self.visits[j] += 1
        self.near_hits[j] += near
        if self._last_neuron >= 0 and self._last_neuron != j:
            self.links[self._last_neuron, j] += 1
            self._plan_key = None
        self._last_neuron = j

    def _nearest_performed(self, x: np.ndarray) -> int:
        w = self._sel.copy()
        w[A] = 1.0
        w[Q] = 0.0
        d = ((self.weights - x) ** 2) @ w + self._far
        return int(np.argmin(d)) if self.active.any() else -1

    def _recruit_if_far(self, x: np.ndarray, j: int) -> int:
        """RCE-like growth: a free neuron takes the situation when its winner ``j`` is beyond grow_radius."""
        if j >= 0:  # in Python floats: the same IEEE operations as numpy's, without numpy's per-call cost
            w, (sx, sy) = self.weights, self._span_xy
            dx, dy = (float(w[j, 0]) - float(x[0])) * sx, (float(w[j, 1]) - float(x[1])) * sy
            if dx * dx + dy * dy <= self.config.grow_radius ** 2 or self.active.all():
                return -1
        j = int(np.flatnonzero(~self.active)[0])
        self.weights[j, :Q] = x[:Q]
        self.weights[j, Q] = 0.0
        self.active[j] = True
        self._far[j] = 0.0
        self._plan_key = None
        return j

    def _kohonen(self, j: int, x: np.ndarray) -> None:
        """W += eta (x - W) on (p, d, g, a): eta_winner at j, eta_neighbour at its grid neighbours."""
        self._update(j, x, None)

    def _q_update(self, j: int, r: float, q_next: float) -> None:
        """Wq += beta (r + gamma Wq' - Wq), for the winner and (q_neighbours) its neighbours."""
        self._update(j, np.zeros(N_WEIGHTS), r + self.config.gamma * q_next, kohonen=False)

    def _update(self, j: int, x: np.ndarray, q_target: float | None, kohonen: bool = True) -> None:
        """W += rate (target - W) on the entries of ``_update_table``: the Kohonen move toward ``x`` on
        (p, d, g, a) and (``q_target`` given) the Q rule toward it on Wq. One gather, three in-place
        operations and one scatter; each entry is rounded as ``w += rate * (x - w)`` entry by entry."""
        c = self.config
        if kohonen and q_target is None and not self._nb[j].size:  # one row: a view is cheaper than a gather
            return self._kohonen_row(j, x)
        key = (j, kohonen, q_target is not None)
        table = self._tables.get(key)
        if table is None:
            table = self._tables[key] = self._update_table(*key)
        flat, cols, k_rate, q_rate, rate, q_from = table
        if kohonen and c.eta_schedule == "visits":
            factor = self._eta_factor(j)
            rate = k_rate * factor if q_target is None else k_rate * factor + q_rate
        target = x.take(cols)
        if q_target is not None:
            target[q_from:] = q_target
        w = self.weights.take(flat)
        np.subtract(target, w, out=target)
        np.multiply(target, rate, out=target)
        np.add(w, target, out=w)
        self.weights.put(flat, w)

    def _kohonen_row(self, j: int, x: np.ndarray) -> None:
        """Kohonen on the winner alone (no neighbourhood): W_j += eta_winner factor (x - W_j) on (p, d, g, a)."""
        row = self.weights[j, :Q]
        row += self.config.eta_winner * self._eta_factor(j) * (x[:Q] - row)

    def _eta_factor(self, j: int) -> float:
        """The Kohonen rates' scale at neuron j: 1, or (eta_schedule = visits) 1 / (1 + visits), floored."""
        c = self.config
        if c.eta_schedule != "visits":
            return 1.0
        return max(c.eta_min / c.eta_winner, 1.0 / (1.0 + self.visits[j]))

    def _update_table(self, j: int, kohonen: bool, q: bool) -> tuple:
        """Flat weight indices, their columns, Kohonen rates, Q rates, their sum, and where the Wq entries
        start, for an update at j."""
        c = self.config
        flat, k_rate, q_rate = [], [], []
        if kohonen:
            rows = self._nbw[j]  # the winner first, then its neighbours
            flat.append((rows[:, None] * N_WEIGHTS + np.arange(Q)).ravel())
            k_rate.append(np.repeat([c.eta_winner] + [c.eta_neighbour] * (rows.size - 1), Q))
            q_rate.append(np.zeros(rows.size * Q))
        if q:
            rows = self._nbw[j] if c.q_neighbours else np.array([j], dtype=np.intp)
            flat.append(rows * N_WEIGHTS + Q)
            k_rate.append(np.zeros(rows.size))
            q_rate.append(np.full(rows.size, c.beta))
        q_from = flat[0].size if kohonen else 0
        flat, k_rate, q_rate = (np.concatenate(p) for p in (flat, k_rate, q_rate))
        return flat, flat % N_WEIGHTS, k_rate, q_rate, k_rate + q_rate, q_from

    # ---------------------------------------------------------------- replay
    def plan(self, goal) -> None:
        """Back up utilities over the stored transitions for ``goal`` [m]; sets Wq and successors."""
        c = self.config
        key = (round(goal[0], 6), round(goal[1], 6))
        if self._plan_key == key:
            return
        pos = self.metres(self.weights[:, P])
        rate = self.near_hits / np.maximum(self.visits, 1)
        cost, self._succ = somq_plan.plan_costs(pos, self.links, self.active, rate, goal, c.goal_radius,
                                                c.unknown_factor, c.near_penalty)
        self.weights[:, Q] = np.where(np.isfinite(cost), c.gamma_plan ** (cost / c.step_length), 0.0)
        self.weights[:, G] = (np.asarray(goal) - self._lo) / self._span
        self._plan_key = key

    # ---------------------------------------------------------------- files
    def save(self, path) -> None:
        """Atomic: temporary file in the same directory, fsync, rename."""
        save_map(self, path)

    @classmethod
    def load(cls, path, config: SomQConfig | None = None) -> "SomQ":
        """Raise MapFileError for a corrupt file or a configuration mismatch (nothing half-loaded)."""
        return load_map(cls, path, config)
