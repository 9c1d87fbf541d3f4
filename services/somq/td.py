"""The ``somq`` learner: a growing Kohonen map of (p, d, g, a, q) whose utilities come from a TD rule.

Neurons are recruited where the robot goes (position and direction), moved by
a running-mean Kohonen update; each neuron holds ``prototypes`` action
prototypes (Kohonen-learned wheel-speed weights ``Wa``) with one utility
``Wq`` each. The 9-weight row of a neuron (``weights``) carries its best
prototype's action and utility and the goal they were computed for.

Learning phase: at a neuron the robot picks a prototype (epsilon-greedy on
reward-free novelty values with ``explore = "novelty"``: the discounted nearness of
the closest untried prototype; or on the utilities, an untried prototype worth a
constant, with ``explore = "utility"``), performs
it with exploration noise and holds it until the winner neuron changes (steps
under obstacle avoidance are folded into that segment). At the segment's end
the TD rule updates its utility and, when the TD error is positive, pulls the
prototype's action toward the performed one. Every ``replay_every`` steps the
same TD rule is swept over all stored segments (Dyna-style replay), with the
rewards recomputed for the goal being pursued (hindsight relabelling), without
the segments that start inside that goal's circle (``skip_inside``: a terminal
state has no decisions).

Test phase: the stored segments are replayed once for the test goal
(relabelled, at the discount ``test_gamma`` when set: a longer horizon than
learning's), untried prototypes no longer count; each step the action is
``Wa`` of the best tried prototype of the neuron the selection rule picks (the
paper's probe (p, d, g, q = 1) in the default, or the nearest neuron) -- wheel
speeds, or a direction of travel held by a heading controller -- or the
Braitenberg avoidance when an obstacle is near. No steering toward a point and
no path search decides the action. Rules: ``somq_rl``.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from khepera.services.somq import plan as somq_plan
from khepera.services.somq import rules as somq_rl
from khepera.services.somq.map import RULES, DEFAULT_BOUNDS, A, G, P, Q, SomQ, StepResult
from khepera.services.somq.policy import Percept
from khepera.services.somq.freespace import FreespaceMap
from khepera.services.somq.winner_search import WinnerSearch

GOALS_KEPT = 64  # goals remembered as pursued in learning (untried_unreached)


class SomQTD(SomQ):
    """SOM-Q with TD-learned utilities; built by ``SomQ(config)`` when ``config.rule == "td"``."""

    def __init__(self, config, seed=None, bounds=DEFAULT_BOUNDS):
        super().__init__(config, seed=seed, bounds=bounds)
        c = self.config
        n, k, cap = c.size, len(c.proto_actions), c.buffer
        self.proto_a = np.tile(np.asarray(c.proto_actions, dtype=float), (n, 1, 1))
        self.proto_q = np.zeros((n, k))
        self.proto_n = np.zeros((n, k), dtype=np.int64)  # online TD updates per (neuron, prototype)
        self.explore_q = np.zeros((n, k))  # explore = novelty: reward-free exploration values
        self.seg_start = np.zeros((cap, 3))
        self.seg_end = np.zeros((cap, 3))
        self.seg_cell = np.zeros((cap, 2), dtype=np.int64)  # neuron at the start (when recorded), prototype
        self.seg_steps = np.zeros(cap, dtype=np.int64)
        self.seg_avoided = np.zeros(cap, dtype=np.int64)
        self.seg_travel = np.zeros(cap)  # [m] odometry path length since the frame's origin at the segment start
        self.seg_count = np.zeros(1, dtype=np.int64)  # segments stored so far (ring buffer beyond ``buffer``)
        self.goals_pursued = np.zeros((GOALS_KEPT, 2))  # [m] goals pursued in learning (ring beyond GOALS_KEPT)
        self.goals_count = np.zeros(1, dtype=np.int64)
        self.weights[:, G] = 0.0
        self._partner_rng = np.random.default_rng(None if seed is None else seed + 1)
        self._values_for = None  # (goal, optimistic) the utilities were last replayed for
        self._untried_novelty = np.full((n, k), c.explore_value)  # explore = novelty: untried pairs' values (last replay)
        self._tie = somq_rl.tie_break(n, k)  # exact ties at test: a fixed scrambled order, not "forward first"
        self.freespace = (FreespaceMap(self.bounds, c.freespace_cell, c.freespace_inflate, c.freespace_level)
                          if c.freespace else None)  # the walls the IR has sensed (kept across episodes)
        self._phase = "learn"
        self._last_noted = None  # the pursued goal last recorded in goals_pursued
        self._assign_cache = None  # (map key, start neurons, end neurons) of the stored segments (``_assigned``)
        self._row_kept = None  # (what it read, distance grid, value) of the last ``_optimism_row``

    @property
    def stored(self) -> int:
        return int(min(self.seg_count[0], self.config.buffer))

    def reset_episode(self) -> None:
        super().reset_episode()
        if getattr(self, "_test_mark", None) is not None:  # test_store: a test leg's segments end with it
            self.seg_count[0] = self._test_mark
            self._values_for = None
        self._test_mark = None  # test_store: segments stored when the test leg began
        self._segment = None  # dict: start pose, neuron, prototype, action, steps, avoided
        self._task_goal = None
        self._pursued = None
        self._home = (0.0, 0.0)
        self._steps = 0
        self._pursuit_steps = 0  # learning steps since the pursued point last changed
        self._prev_xy = None
        self._was_avoiding = False
        self._test_held = None  # (neuron, prototype, action, steps left) of the test_hold option
        self._test_seg = None  # test_store: the open test segment (start pose, choice, prototype, steps, avoided)
        self._off_map = (None, False)  # test_untried: ((goal, segments stored), whether the goal lies off the map)
        self._travel = 0.0  # [m] odometry path length since the phase started (a proxy of the odometry drift)

    # ------------------------------------------------------------------ the map
    def _metric(self, x, y, theta) -> np.ndarray:
        """Squared (p, d) distance of every neuron to a pose, in units of the recruitment radii."""
        c = self.config
        pos = self.weights[:, P] * self._span + self._lo
        dp = ((pos[:, 0] - x) ** 2 + (pos[:, 1] - y) ** 2) / c.grow_radius ** 2
        dd = ((self.weights[:, 2] - math.cos(theta)) ** 2 + (self.weights[:, 3] - math.sin(theta)) ** 2)
        return dp + dd * (c.weight_d / c.heading_radius ** 2) + self._far

    def nearest(self, x, y, theta, tried_only=False) -> int:
        """Neuron nearest the pose in (p, d) (-1: none); ``tried_only``: among neurons with a tried prototype."""
        d = self._metric(x, y, theta)
        if tried_only:
            d = np.where(self.proto_n.sum(axis=1) > 0, d, np.inf)
        j = int(np.argmin(d))
        return j if np.isfinite(d[j]) else -1

    def _assign(self, poses: np.ndarray) -> np.ndarray:
        """Nearest active neuron of each pose (T, 3), vectorised over the active neurons only (the same
        argmin as over all of them: inactive ones are at infinity, and the order of the rest is kept)."""
        cols = np.flatnonzero(self.active)
        if not cols.size:
            return np.zeros(len(poses), dtype=np.int64)
        return cols[np.argmin(self._metric_all(poses, cols), axis=1)]

    def _metric_all(self, poses: np.ndarray, cols: np.ndarray | None = None) -> np.ndarray:
        """(T, N) squared (p, d) distances of poses to every neuron (or to the neurons ``cols``) in
        recruitment radii (inactive: inf)."""
        c = self.config
        w = self.weights if cols is None else self.weights[cols]
        far = self._far if cols is None else self._far[cols]
        pos = w[:, P] * self._span + self._lo
        dp = ((poses[:, None, 0] - pos[None, :, 0]) ** 2 + (poses[:, None, 1] - pos[None, :, 1]) ** 2)
        cs, sn = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        dd = (cs[:, None] - w[None, :, 2]) ** 2 + (sn[:, None] - w[None, :, 3]) ** 2
        return dp / c.grow_radius ** 2 + dd * (c.weight_d / c.heading_radius ** 2) + far[None, :]

    @functools.cached_property
    def _pd_search(self) -> WinnerSearch:
        """``_metric`` as a weighted squared distance on the situation: (p, d) of ``situation`` with the
        workspace span over the recruitment radius as the position weight (the tolerance covers the
        metre-scale rounding of ``_metric``)."""
        c = self.config
        kp = (self._span / c.grow_radius) ** 2
        weights = np.concatenate([kp, [c.weight_d / c.heading_radius ** 2] * 2, np.zeros(5)])
        return WinnerSearch(c.size, weights, extra=float(np.sum(kp * (self._lo / self._span) ** 2)))

    def _visit(self, s: np.ndarray, x, y, theta) -> int:
        """Kohonen step of the map on the situation: recruit a neuron if none is within the radii, else move
        the winner (running mean, no neighbourhood). Returns the neuron."""
        j, dj = self._visit_winner(s, x, y, theta)
        if (not np.isfinite(dj) or dj > 1.0) and not self.active.all():
            j = int(np.flatnonzero(~self.active)[0])
            self.weights[j, :6] = s[:6]
            self.active[j] = True
            self._far[j] = 0.0
        elif np.isfinite(dj):
            self._kohonen(j, s)
        else:
            return -1
        self.visits[j] += 1
        return j

    def _visit_winner(self, s: np.ndarray, x, y, theta) -> tuple[int, float]:
        """argmin of ``_metric`` and its value, or a value on the same side of the radius (1) as it."""
        search = self._pd_search
        j = search.argmin(self.weights, s, self._far)
        if j is None:  # a near tie or no active neuron: the metric itself decides
            d = self._metric(x, y, theta)
            j = int(np.argmin(d))
            return j, float(d[j])
        dj = search.distance(j)
        if abs(dj - 1.0) <= search.tol:  # too close to the radius for the fast estimate
            dj = float(self._metric(x, y, theta)[j])
        return j, dj

    def _kohonen(self, j: int, x: np.ndarray) -> None:
        """Running mean of p, d, g (Wa and Wq are the prototypes' business)."""
        c = self.config
        eta = max(c.eta_min, 1.0 / (1.0 + self.visits[j]))
        row = self.weights[j, :6]
        row += eta * (x[:6] - row)

    # ------------------------------------------------------------------ values
    @property
    def _gamma(self) -> float:
        """The discount of the phase: ``test_gamma`` for the test goal's values when set."""
        c = self.config
        return c.test_gamma if self._phase == "test" and c.test_gamma > 0 else c.gamma

    def _reward_args(self):
        c = self.config
        return dict(gamma=self._gamma, step_length=c.step_length, step_cost=c.step_cost, avoid_cost=c.avoid_cost,
                    goal_reward=c.goal_reward, goal_radius=c.goal_radius, shaping=c.shaping == "potential")

    def _optimism(self, goal, row: int | None = None) -> np.ndarray:
        """Untried pairs' utilities of every neuron, or of neuron ``row`` only (the same values)."""
        c = self.config
        if row is None:
            return self._optimism_rows(goal, None)
        if c.optimism == "heading" and c.reward_ablation == "shuffle" and c.shuffle_optimism:
            return self._shuffled_row(goal, row)
        return self._optimism_row(goal, row)

    def _optimism_row(self, goal, row: int) -> np.ndarray:
        """``_optimism_rows(goal, [row])[0]``, the last one kept: a segment's end and the next segment's start often
        ask for the same neuron in one step. Kept while everything it reads is the same: the goal, the discount,
        the neuron's weights and prototypes, the sensed walls and the distance grid they made (a kept value still
        asks for the grid, as the computation would: ``_keep_field``)."""
        walls = self._optimism_walls()
        key = (goal, row, self._gamma, self._pursued, self.weights[row].tobytes(), self.proto_a[row].tobytes(),
               None if walls is None else (id(walls), walls.version, walls.changes))
        kept = self._row_kept
        if kept is not None and kept[0] == key:
            self._keep_field(goal)
            if walls is None or walls.grid_now() is kept[1]:
                return kept[2].copy()
        value = self._optimism_rows(goal, np.array([row]))[0]
        self._row_kept = (key, None if walls is None else walls.grid_now(), value.copy())
        return value

    def _shuffled_row(self, goal, row: int) -> np.ndarray:
        """Row ``row`` of ``_ablate_optimism(_optimism_rows(goal, None))``, computed from the (at most K) pairs the
        permutation moves into it instead of from every row (the same values: the optimism is elementwise)."""
        rows = np.flatnonzero(self.active)
        i = int(np.searchsorted(rows, row))
        if i >= len(rows) or rows[i] != row:  # an inactive row is not permuted
            return self._optimism_rows(goal, np.array([row]))[0]
        if self.config.shuffle_flat:
            return np.full(self.proto_q.shape[1], self._optimism_rows(goal, rows).mean())
        k = self.proto_q.shape[1]
        src = self._shuffle_order(len(rows) * k)[i * k:(i + 1) * k]
        owners, inverse = np.unique(rows[src // k], return_inverse=True)
        return self._optimism_rows(goal, owners)[inverse, src % k]

    def _shuffle_order(self, size: int) -> np.ndarray:
        """The shuffle ablation's permutation of ``size`` values: the segments' rewards, terminal and inside flags,
        or the optimistic values (one permutation per size)."""
        return np.random.default_rng(self.config.shuffle_seed + size).permutation(size)

    def _optimism_rows(self, goal, rows) -> np.ndarray:
        c = self.config
        w = self.weights if rows is None else self.weights[rows]
        pos = w[:, P] * self._span + self._lo
        if c.optimism == "constant":  # no goal prior: the same value everywhere, for every goal and ablation
            return np.full(len(pos), c.optimism_value)
        if c.reward_ablation == "zero":
            return np.zeros(len(pos))
        if c.optimism == "heading":
            heading = np.arctan2(w[:, 3], w[:, 2])
            directions = c.action_space != "wheels"
            speed = c.metres_per_unit * (c.heading_speed if directions else 1.0)
            walls = self._optimism_walls()
            v = somq_rl.heading_optimism(pos, heading, self._world_all(pos, rows), goal, c.hold_steps, speed,
                                         c.wheel_base, self._gamma, c.step_length, c.top_step * c.optimism_speed,
                                         c.step_cost, c.goal_reward, c.goal_radius, c.shaping == "potential",
                                         directions, walls, c.through_goal)
            return v if rows is not None else self._ablate_optimism(v)
        return somq_rl.optimistic_values(pos, goal, self._gamma, c.step_length, c.top_step * c.optimism_speed, c.step_cost,
                                         c.goal_reward, c.goal_radius, c.shaping == "potential")

    def _world_all(self, pos, rows=None) -> np.ndarray:
        """Every neuron's prototypes (or those of ``rows``, at ``pos``) in the odometry frame (goal_heading:
        turned by each neuron's bearing)."""
        actions = self.proto_a if rows is None else self.proto_a[rows]
        if self.config.action_space != "goal_heading":
            return actions
        bearing = np.arctan2(self._pursued[1] - pos[:, 1], self._pursued[0] - pos[:, 0])
        return somq_rl.rotate(actions, bearing[:, None])

    def _ablate_optimism(self, v: np.ndarray) -> np.ndarray:
        """The shuffle ablation permutes the optimistic values (the reward predicted for untried pairs) over the
        pairs, as it permutes the segments' rewards: no goal information reaches it outside the reward (with
        ``shuffle_flat``, each is their mean instead)."""
        if self.config.reward_ablation != "shuffle" or not self.config.shuffle_optimism:
            return v
        rows = np.flatnonzero(self.active)
        block = v[rows].reshape(-1)
        out = v.copy()
        if self.config.shuffle_flat:
            out[rows] = block.mean() if block.size else 0.0
            return out
        order = self._shuffle_order(block.size)
        out[rows] = block[order].reshape(len(rows), -1)
        return out

    def relabelled(self, goal, start=None, end=None, steps=None, avoided=None, at=None) -> tuple[np.ndarray, np.ndarray]:
        """Rewards and terminal flags of segments (default: every stored one) for ``goal`` [m], after the ablation.

        ``at``: (start neuron, end neuron) of each segment, where the shaping potential is taken."""
        t = self.stored
        if start is None:
            start, end, steps, avoided = self.seg_start[:t], self.seg_end[:t], self.seg_steps[:t], self.seg_avoided[:t]
        where = {}
        if at is not None and self.config.potential_at == "neuron":
            pos = self.weights[:, P] * self._span + self._lo
            where = dict(at_start=pos[at[0]], at_end=pos[at[1]])
        r, done = somq_rl.segment_rewards(start, end, steps, avoided, goal, **self._reward_args(), **where)
        mode = self.config.reward_ablation
        partner = None
        if mode == "shuffle":
            partner = self._shuffle_order(len(r))
        r, done = somq_rl.ablate(r, done, mode, partner)
        if mode == "shuffle" and self.config.shuffle_centre and len(r):  # the mean reward no longer leaks through
            r = r - r.mean()
        return r, done

    def _inside_goal(self, start: np.ndarray, goal) -> np.ndarray:
        """Whether each segment starts within goal_radius of ``goal``. The flags tell where the goal is, as the
        terminal flags do: the shuffle ablation permutes them as it permutes those, the zero ablation has none."""
        inside = np.hypot(start[:, 0] - goal[0], start[:, 1] - goal[1]) <= self.config.goal_radius
        if self.config.reward_ablation == "zero":
            return np.zeros(len(inside), dtype=bool)
        if self.config.reward_ablation == "shuffle":
            inside = inside[self._shuffle_order(len(inside))]
        return inside

    def motion_model(self) -> tuple[np.ndarray, np.ndarray]:
        """Per prototype, the mean segment without avoidance in its start frame: (dx, dy, dtheta, steps), count."""
        t = self.stored
        k = self.seg_cell[:t, 1]
        clean = self.seg_avoided[:t] == 0
        s, e = self.seg_start[:t], self.seg_end[:t]
        c, sn = np.cos(s[:, 2]), np.sin(s[:, 2])
        dx, dy = e[:, 0] - s[:, 0], e[:, 1] - s[:, 1]
        local = np.stack([c * dx + sn * dy, -sn * dx + c * dy, np.angle(np.exp(1j * (e[:, 2] - s[:, 2]))),
                          self.seg_steps[:t]], axis=1)
        n_proto = self.proto_a.shape[1]
        count = np.bincount(k[clean], minlength=n_proto)
        mean = np.stack([np.bincount(k[clean], weights=local[clean, i], minlength=n_proto) for i in range(4)],
                        axis=1) / np.maximum(count, 1)[:, None]
        return mean, count

    def imagined(self, tried: np.ndarray):
        """Dyna model transitions: every untried prototype of every neuron away from obstacles, moved by the
        motion model, kept where it ends in visited space (within the recruitment radii of a neuron)."""
        c = self.config
        mean, count = self.motion_model()
        free = self.active & (self.near_hits / np.maximum(self.visits, 1) <= c.imagine_near)
        ii, kk = np.nonzero(free[:, None] & ~tried & (count >= c.model_min)[None, :])
        if not ii.size:
            return None
        pos = self.weights[ii][:, P] * self._span + self._lo
        th = np.arctan2(self.weights[ii, 3], self.weights[ii, 2])
        m = mean[kk]
        cs, sn = np.cos(th), np.sin(th)
        start = np.stack([pos[:, 0], pos[:, 1], th], axis=1)
        end = np.stack([pos[:, 0] + cs * m[:, 0] - sn * m[:, 1], pos[:, 1] + sn * m[:, 0] + cs * m[:, 1],
                        th + m[:, 2]], axis=1)
        nxt = self._assign(end)
        dist = self._metric_many(end, nxt)
        keep = dist <= 1.0
        steps = np.maximum(1, np.round(m[:, 3])).astype(np.int64)
        return start[keep], end[keep], steps[keep], ii[keep], kk[keep], nxt[keep]

    def _assigned(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        """``_assign`` of the first ``t`` stored segments' start and end poses. They are kept while the map stands
        still (as in the test phase) and only segments stored since are assigned: each pose's nearest neuron is
        its own argmin, so the neurons are the same as assigning all again."""
        key = (self.weights[:, :4].tobytes(), self._far.tobytes(), self.active.tobytes(), id(self.seg_start),
               id(self.seg_end))
        if self._assign_cache is None or self._assign_cache[0] != key:
            cap = self.config.buffer
            self._assign_cache = (key, np.full(cap, -1, dtype=np.int64), np.full(cap, -1, dtype=np.int64))
        _, start, end = self._assign_cache
        for near, poses in ((start, self.seg_start), (end, self.seg_end)):
            todo = np.flatnonzero(near[:t] < 0)
            if len(todo):
                near[todo] = self._assign(poses[todo])
        return start[:t].copy(), end[:t].copy()

    def _metric_many(self, poses: np.ndarray, idx: np.ndarray) -> np.ndarray:
        c = self.config
        pos = self.weights[idx][:, P] * self._span + self._lo
        dp = ((poses[:, 0] - pos[:, 0]) ** 2 + (poses[:, 1] - pos[:, 1]) ** 2) / c.grow_radius ** 2
        dd = (np.cos(poses[:, 2]) - self.weights[idx, 2]) ** 2 + (np.sin(poses[:, 2]) - self.weights[idx, 3]) ** 2
        return dp + dd * (c.weight_d / c.heading_radius ** 2)

    def replay_for(self, goal, optimistic: bool) -> int:
        """Dyna-style replay of every stored segment through the TD rule for ``goal``; returns sweeps done."""
        c = self.config
        t = self.stored
        if t == 0 or not c.replay:
            self._values_for = (tuple(goal), optimistic)
            self._write_rows(goal)
            return 0
        n_proto = self.proto_q.shape[1]
        start_n, nxt = self._assigned(t)
        cell = start_n * n_proto + self.seg_cell[:t, 1]
        real = np.bincount(cell, minlength=self.proto_q.size).reshape(self.proto_q.shape)
        seg = (self.seg_start[:t], self.seg_end[:t], self.seg_steps[:t], self.seg_avoided[:t])
        weight = np.exp(-self.seg_travel[:t] / c.trust_length) if c.trust_length > 0 else np.ones(t)
        im = self.imagined(real > 0) if c.dyna_model else None
        if im is not None and len(im[0]):
            i_start, i_end, i_steps, i_n, i_k, i_nxt = im
            seg = tuple(np.concatenate([a, b]) for a, b in
                        zip(seg, (i_start, i_end, i_steps, np.zeros(len(i_steps), dtype=np.int64))))
            cell = np.concatenate([cell, i_n * n_proto + i_k])
            start_n = np.concatenate([start_n, i_n])
            weight = np.concatenate([weight, np.full(len(i_k), c.imagine_weight)])
            nxt = np.concatenate([nxt, i_nxt])
        r, done = self.relabelled(goal, *seg, at=(start_n, nxt))
        if optimistic and c.explore == "novelty":
            self._untried_novelty = self._novelty_of_untried()
            self.explore_q, _ = somq_rl.novelty_values(self.explore_q, cell, nxt, seg[2], c.explore_gamma,
                                                       self._untried_novelty, c.replay_sweeps, c.replay_tol)
        untried = self._optimism(goal) if optimistic else None
        if c.q_kernel > 0 and im is None:
            d = self._metric_all(seg[0])
            rel = d - d.min(axis=1, keepdims=True)
            kernel = np.where(rel <= 3 * c.q_kernel, np.exp(-rel / c.q_kernel), 0.0) * weight[:, None]
            self.proto_q, tried, sweeps = somq_rl.kernel_replay(
                self.proto_q, kernel, self.seg_cell[:t, 1], nxt, r, done, seg[2], self._gamma, untried,
                c.replay_sweeps, c.replay_tol, c.kernel_support)
            self.proto_n = tried.astype(np.int64)  # pairs without samples now are untried (stale values unused)
            self._values_for = (tuple(goal), optimistic)
            self._write_rows(goal)
            return sweeps
        if c.skip_inside:  # a segment that starts in the goal circle is no decision for this goal: not replayed
            keep = ~self._inside_goal(seg[0], goal)
            cell, nxt, r, done, weight = cell[keep], nxt[keep], r[keep], done[keep], weight[keep]
            seg = tuple(a[keep] for a in seg)
        horizon = c.test_horizon if not optimistic and c.test_horizon > 0 else 0
        start = np.zeros_like(self.proto_q) if horizon else self.proto_q  # test_horizon: from the initial utilities
        self.proto_q, sweeps = somq_rl.replay(start, cell, nxt, r, done, seg[2], self._gamma, untried,
                                              horizon or c.replay_sweeps, 0.0 if horizon else c.replay_tol,
                                              weight, c.backup)
        counts = np.bincount(cell, minlength=self.proto_q.size).reshape(self.proto_q.shape)
        self.proto_n = counts  # pairs without samples now are untried: their stale utilities are not used
        self._values_for = (tuple(goal), optimistic)
        self._write_rows(goal)
        return sweeps

    def _novelty_of_untried(self):
        """explore = novelty: an untried pair's exploration value, ``explore_value`` everywhere, or with
        ``frontier`` that times how far the prototype would lead from the space the map covers (no reward, no
        goal: the same in every ablation)."""
        c = self.config
        if c.frontier <= 0:
            return np.full(self.proto_q.shape, c.explore_value)
        pos = self.weights[:, P] * self._span + self._lo
        heading = np.arctan2(self.weights[:, 3], self.weights[:, 2])
        directions = c.action_space != "wheels"  # a direction of travel is driven at heading_speed
        speed = c.metres_per_unit * (c.heading_speed if directions else 1.0)
        ends = somq_rl.predicted_ends(pos, heading, self._world_all(pos), c.hold_steps, speed, c.wheel_base,
                                      directions)
        return c.explore_value * somq_rl.frontier_values(ends, pos[self.active], c.frontier * c.grow_radius,
                                                         c.frontier_floor)

    def _write_rows(self, goal) -> None:
        """Each neuron's 9-weight row: goal g, best tried prototype's action Wa and utility Wq."""
        tried = self.proto_n > 0
        masked = np.where(tried, self.proto_q, -np.inf)
        best = (masked + self._tie).argmax(axis=1)
        rows = np.arange(len(best))
        self.weights[:, G] = (np.asarray(goal) - self._lo) / self._span
        self.weights[:, A] = self.proto_a[rows, best]
        self.weights[:, Q] = np.where(tried.any(axis=1), self.proto_q[rows, best], 0.0)

    def _values(self, j: int, optimistic: bool, goal=None) -> np.ndarray:
        """Utilities of neuron j's prototypes (untried: optimistic value for ``goal``, default the pursued one,
        or -inf)."""
        tried = self.proto_n[j] > 0
        if optimistic and tried.all():  # no untried prototype: nothing of the optimism is used
            self._keep_field(self._pursued if goal is None else goal)
            return self.proto_q[j].copy()
        if optimistic:
            untried = self._optimism(self._pursued if goal is None else goal, j)
            return np.where(tried, self.proto_q[j], untried)
        return np.where(tried, self.proto_q[j], -np.inf)

    def _value(self, j: int, k: int) -> float:
        """``_values(j, optimistic=True)[k]`` for the pursued goal, without the optimism when k is tried."""
        if self.proto_n[j, k] > 0:
            self._keep_field(self._pursued)
            return float(self.proto_q[j, k])
        return float(self._values(j, optimistic=True)[k])

    def _keep_field(self, goal) -> None:
        """Where the optimism is skipped, what it would have done to the sensed walls: their distance grid is made
        at the first need after a commit (``FreespaceMap.field``, from the walls then), so a skipped need must not
        move that moment."""
        c, walls = self.config, self._optimism_walls()
        if walls is not None and walls.version and c.optimism == "heading" and c.reward_ablation != "zero":
            walls.field(goal)

    def _optimism_walls(self):
        """The sensed walls the optimism's runs go round: in learning, at test only with test_walls (no path search)."""
        return self.freespace if self._phase == "learn" or self.config.test_walls else None

    # ------------------------------------------------------------------ the step
    def act(self, p: Percept) -> StepResult:
        x, y, theta, gx, gy, near, avoid_left, avoid_right, phase = p[:9]
        if phase not in ("learn", "test"):
            raise ValueError(f"SomQ.act: phase {phase!r} is not 'learn' or 'test'")
        c = self.config
        goal = (float(gx), float(gy))
        self._phase = phase
        if self.freespace is not None and phase == "learn":
            self.freespace.sense(x, y, theta, p.proximity)
            if self._steps % c.freespace_every == 0:
                self.freespace.commit()
        if self._task_goal != goal:
            self._task_goal = self._pursued = goal
            self._pursuit_steps = 0
        if phase == "learn" and self._pursued != self._last_noted:
            self._note_pursued(self._pursued)
        r = self._step_reward(x, y)
        self.discounted_return = c.gamma * self.discounted_return + r
        if phase == "test" and not c.test_caution:  # the paper's rule at test: avoidance only when near
            avoiding = c.avoid_in_test and self._avoiding(near, c.avoid_cruise, c.avoid_cruise)
        else:
            avoiding = self._avoiding(near, avoid_left, avoid_right) and (phase == "learn" or c.avoid_in_test)
        if phase == "learn":
            j, a = self._learn_step(x, y, theta, avoiding, (avoid_left / c.wheel_scale, avoid_right / c.wheel_scale))
        else:
            j, a = self._test_td_step(x, y, theta, avoiding) if c.test_td else self._test_step(x, y, theta)
        if c.action_space != "wheels" and (phase == "test" or c.explore != "random"):
            a = self._along(self._world(a, x, y), x, y, theta)  # a learned direction of travel, steered along
        if avoiding:
            a = (avoid_left / c.wheel_scale, avoid_right / c.wheel_scale)
        elif c.repulsion > 0:  # the Braitenberg vehicle's deviation from its free cruise, added to Wa
            a = self._repel(a, avoid_left, avoid_right)
        self._was_avoiding = avoiding
        if self._prev_xy is not None:
            self._travel += math.dist(self._prev_xy, (x, y))
        self._prev_xy = (x, y)
        q = float(self.weights[j, Q]) if j >= 0 else float("nan")
        left, right = (self._wheel(v) for v in a)
        return StepResult(left, right, r, q, j, (float(a[0]), float(a[1])), avoiding, self.discounted_return)

    def _bearing(self, x, y) -> float:
        """[rad] odometry-frame bearing from (x, y) to the pursued goal."""
        return math.atan2(self._pursued[1] - y, self._pursued[0] - x)

    def _world(self, direction, x, y):
        """A prototype's direction in the odometry frame (goal_heading: it is given relative to the goal's bearing)."""
        if self.config.action_space != "goal_heading":
            return direction
        return somq_rl.rotate(direction, self._bearing(x, y))

    def _along(self, direction, x, y, theta) -> tuple[float, float]:
        """Wheel speeds that turn the robot toward a direction of travel and drive along it (``plan.along``)."""
        return somq_plan.along(self.config, direction, x, y, theta, self._phase == "test")

    def _step_reward(self, x, y) -> float:
        """The reward of the step that ended here, for the pursued goal (reported; learning uses segments)."""
        if self._prev_xy is None or self._pursued is None:
            return 0.0
        if self.config.reward_ablation == "zero":
            return 0.0
        return somq_rl.segment_reward(self._prev_xy, (x, y), 1, int(self._was_avoiding), self._pursued,
                                      **self._reward_args())[0]

    def _test_step(self, x, y, theta) -> tuple[int, tuple[float, float]]:
        j, k, a = self._test_choice(x, y, theta)
        if self.config.test_store and j >= 0:
            self._test_record(j, k, a, x, y, theta)
        return j, a

    def _test_record(self, j: int, k: int, a, x, y, theta) -> None:
        """test_store: the test's choices are segments too (a choice held until it changes, at most hold_steps
        steps, its avoided steps charged); each one closed is stored, and the test goal's utilities are replayed
        with it before the next choice. They last until the episode ends (``reset_episode``): each test leg starts
        from what the learning phase left (past the ring buffer's size they overwrite learning segments). ``k``:
        the prototype the selection rule chose, whose sample the segment is (its action ``a`` may carry test_noise)."""
        seg = self._test_seg
        if self._test_mark is None:
            self._test_mark = int(self.seg_count[0])
        if seg is not None:
            self._count_step(seg)
            if seg["choice"] == (j, a) and seg["steps"] < self.config.hold_steps:
                return
            start = seg["start"]
            self._store(start, (x, y, theta), self.nearest(*start), seg["proto"], seg["steps"], seg["avoided"],
                        seg["travel"])
            self._values_for = None
        self._test_seg = {"start": (x, y, theta), "choice": (j, a), "proto": k, "steps": 0, "avoided": 0,
                          "travel": self._travel}

    def _test_choice(self, x, y, theta) -> tuple[int, int, tuple[float, float]]:
        """(neuron, prototype, action) of the selection rule, after the test goal's replay (test_hold: kept)."""
        optimistic = self._test_optimistic()
        if self._values_for != (self._task_goal, optimistic):
            self.replay_for(self._task_goal, optimistic=optimistic)
        held = self._test_held
        if held is not None and held[3] > 0 and not self._was_avoiding:  # test_hold: keep the chosen Wa
            self._test_held = (*held[:3], held[3] - 1)
            return held[:3]
        j, k, a = self._select(x, y, theta)
        self._test_held = (j, k, a, self.config.test_hold - 1) if self.config.test_hold > 1 else None
        return j, k, a

    def _test_td_step(self, x, y, theta, avoiding: bool) -> tuple[int, tuple[float, float]]:
        """test_td: the test phase keeps the learning phase's segments and its online TD rule (no exploration):
        after one replay for the test goal (optimistic as ``_test_choice``'s, ``_test_optimistic``), the best tried
        prototype is held until the winner changes, then its utility is updated."""
        c = self.config
        optimistic = self._test_optimistic()
        if self._values_for != (self._task_goal, optimistic):
            self.replay_for(self._task_goal, optimistic=optimistic)
        seg = self._segment
        if seg is not None:
            self._count_step(seg)
            boundary = self.nearest(x, y, theta, tried_only=True) != seg["neuron"] or seg["steps"] >= c.hold_steps
            if (not avoiding and boundary) or seg["steps"] >= c.fold_steps:
                self._close(seg, (x, y, theta))
                seg = self._segment = None
        if seg is None:
            j = self.nearest(x, y, theta, tried_only=True)
            if j < 0:
                return -1, (0.0, 0.0)
            k = int(np.argmax(self._values(j, optimistic=False) + self._tie[j]))
            a = self.proto_a[j, k]
            seg = self._segment = self._new_segment(j, x, y, theta, proto=k, action=(float(a[0]), float(a[1])),
                                                    value=float(self.proto_q[j, k]))
        return seg["neuron"], seg["action"]

    def _select(self, x, y, theta) -> tuple[int, int, tuple[float, float]]:
        """The selection rule: (neuron, prototype, Wa) of the best tried prototype of the nearest neuron (or soft
        over several); -1, -1 when nothing is experienced."""
        if self.config.selection == "soft":
            return self.soft_action(x, y, theta)
        j = self.probe(x, y, theta) if self.config.selection == "probe" else self.nearest(x, y, theta, tried_only=True)
        if j < 0:
            return -1, -1, (0.0, 0.0)
        values = self._values(j, optimistic=self._unmapped(), goal=self._task_goal)
        if self.config.test_lcb > 0:  # a lower confidence bound: a pair with few samples counts for less
            values = values - self.config.test_lcb / np.sqrt(np.maximum(self.proto_n[j], 1))
        k = int(np.argmax(values + self._tie[j]))
        a = self.proto_a[j, k]
        if self.config.test_noise > 0:  # the paper's random component added to the proposed action
            a = np.clip(a + self.rng.normal(0.0, self.config.test_noise, 2), -1.0, 1.0)
        return j, k, (float(a[0]), float(a[1]))

    def _note_pursued(self, goal) -> None:
        """Remember a goal the learning phase pursued (its optimism was put to the test by the exploration)."""
        self._last_noted = goal
        if self.was_pursued(goal):
            return
        self.goals_pursued[int(self.goals_count[0] % GOALS_KEPT)] = goal
        self.goals_count[0] += 1

    def was_pursued(self, goal) -> bool:
        """Whether the learning phase pursued this goal (within a millimetre)."""
        kept = self.goals_pursued[:int(min(self.goals_count[0], GOALS_KEPT))]
        return bool(len(kept)) and bool((np.hypot(*(kept - np.asarray(goal, dtype=float)).T) < 1e-3).any())

    def _test_optimistic(self) -> bool:
        """Whether the test goal's replay lets the untried pairs' optimism into the successors' max: always with
        test_frontier; with untried_replay where test_untried counts them in the act (a goal off the map or never
        reached), so a tried direction is worth what the optimism beyond the experience promises (R-max)."""
        c = self.config
        return c.test_frontier or (c.untried_replay and self._unmapped())

    def _unmapped(self) -> bool:
        """``_goal_unmapped`` for the test goal, computed once per goal and stored segment count."""
        key = (self._task_goal, int(self.seg_count[0]))  # the map changes only with new segments: once per goal
        if self._off_map[0] != key:
            self._off_map = (key, self._goal_unmapped())
        return self._off_map[1]

    def _goal_unmapped(self) -> bool:
        """test_untried: the test goal lies farther than ``test_untried`` recruitment radii from every neuron
        with experience, so untried directions count at their optimistic value (the map must be left); with
        ``untried_unreached`` also when no stored segment ended at it and the learning never pursued it."""
        c = self.config
        if c.test_untried <= 0:
            return False
        if c.untried_unreached and not self.was_pursued(self._task_goal):
            ends = self.seg_end[:self.stored]
            if not len(ends) or np.hypot(*(ends[:, :2] - self._task_goal).T).min() > c.goal_radius:
                return True  # no terminal sample: its relabelled utilities cannot rank a route to it
        tried = self.proto_n.sum(axis=1) > 0
        if not tried.any():
            return True
        pos = self.weights[tried][:, P] * self._span + self._lo
        gap = np.hypot(pos[:, 0] - self._task_goal[0], pos[:, 1] - self._task_goal[1]).min()
        return bool(gap > c.test_untried * c.grow_radius)

    def probe(self, x, y, theta) -> int:
        """The paper's probe (p, d, g, q = 1) over experienced neurons: (p, d) distance plus
        ``probe_q (1 - q)^2``, q the neuron's utility Wq scaled to [0, 1] over them (g: every row holds the
        test goal after the replay). Returns -1 when nothing is experienced."""
        tried = self.proto_n.sum(axis=1) > 0
        if not tried.any():
            return -1
        if self.freespace is not None and self.config.freespace_probe:  # not a neuron behind a sensed wall
            pos = self.weights[:, P] * self._span + self._lo
            seen = tried.copy()
            seen[tried] = self.freespace.visible(x, y, pos[tried])
            if seen.any():
                tried = seen
        q = self._probe_values()
        lo, hi = q[tried].min(), q[tried].max()
        scaled = (q - lo) / (hi - lo) if hi > lo else np.ones_like(q)
        d = np.where(tried, self._metric(x, y, theta) + self.config.probe_q * (1.0 - scaled) ** 2, np.inf)
        return int(np.argmin(d))

    def _probe_values(self) -> np.ndarray:
        """The utilities the probe compares across neurons: Wq, or with ``probe_return`` the return it estimates,
        Wq + Phi(neuron) (potential-based shaping shifts every utility of a state by -Phi(s)). The ablations keep
        Wq: the potential is part of the reward they corrupt, so it must not come back through the probe."""
        c = self.config
        q = self.weights[:, Q]
        if not c.probe_return or c.shaping != "potential" or c.reward_ablation != "none":
            return q
        pos = self.weights[:, P] * self._span + self._lo
        return q + somq_rl.potential(pos, self._task_goal, c.step_length)

    def soft_action(self, x, y, theta) -> tuple[int, int, tuple[float, float]]:
        """Selection over the ``soft_k`` nearest experienced neurons: utilities of each prototype averaged
        with weights exp(-d / soft_temp) (d: the (p, d) metric), the best prototype, its Wa averaged alike."""
        c = self.config
        tried = self.proto_n > 0
        d = np.where(tried.any(axis=1), self._metric(x, y, theta), np.inf)
        near = np.argsort(d)[:c.soft_k]
        near = near[np.isfinite(d[near])]
        if not near.size:
            return -1, -1, (0.0, 0.0)
        w = np.exp(-(d[near] - d[near[0]]) / c.soft_temp)[:, None] * tried[near]
        total = w.sum(axis=0)
        q = np.where(total > 0, (w * self.proto_q[near]).sum(axis=0) / np.maximum(total, 1e-300), -np.inf)
        k = int(np.argmax(q + self._tie[near[0]]))
        a = (w[:, k:k + 1] * self.proto_a[near, k]).sum(axis=0) / total[k]
        return int(near[0]), k, (float(a[0]), float(a[1]))

    def _learn_step(self, x, y, theta, avoiding: bool, avoid_action=(0.0, 0.0)) -> tuple[int, tuple[float, float]]:
        c = self.config
        s = self.situation(x, y, theta, *self._pursued)
        j = self._visit(s, x, y, theta)
        if j >= 0:
            self.near_hits[j] += avoiding
        seg = self._segment
        if seg is not None:
            self._count_step(seg)
            reached = math.dist((x, y), self._pursued) <= c.goal_radius
            boundary = j != seg["neuron"] or seg["steps"] >= c.hold_steps
            if c.avoid_segments:  # avoidance stretches are segments of their own
                close = reached or boundary or avoiding != seg["by_avoidance"]
            else:  # folded: avoidance steps belong to the segment that led to them
                close = reached or (not avoiding and boundary) or seg["steps"] >= c.fold_steps
            if close:
                self._close(seg, (x, y, theta))
                seg = self._segment = None
                if reached:
                    self._switch_goal()
            elif not avoiding:
                seg["trail"].append(((x, y, theta), seg["steps"], seg["avoided"], self._travel))
        self._steps += 1
        self._pursuit_steps += 1
        if (c.home_patience > 0 and self._pursuit_steps > c.home_patience and self._pursued == self._home
                and self._pursued != self._task_goal and self._segment is None):
            self._switch_goal()  # the start is out of reach for now (a corner the avoidance guards, drift)
        if self._steps % c.replay_every == 0 or self._values_for != (self._pursued, True):
            self.replay_for(self._pursued, optimistic=True)
        if seg is None and j >= 0 and (not avoiding or c.avoid_segments):
            seg = self._segment = self._open(j, x, y, theta) if not avoiding else self._open_avoidance(j, x, y, theta)
        if seg is not None and seg["by_avoidance"]:
            seg["sum"] += avoid_action
            seg["n"] += 1
            return j, (0.0, 0.0)  # the avoidance vehicle drives
        if seg is None:
            return j, (0.0, 0.0)
        if c.explore == "random":  # the paper's a_rand, a new one every step
            a = self.rng.uniform(c.a_low, c.a_high, 2)
            seg["sum"] += a
            seg["n"] += 1
            return j, (float(a[0]), float(a[1]))
        return j, seg["action"]

    def _new_segment(self, j: int, x, y, theta, **fields) -> dict:
        """A segment opened at neuron j; ``proto = -1``: its prototype is known only when it ends (``_labelled``),
        from what was performed (its actions are summed while it lasts)."""
        return {"start": (x, y, theta), "neuron": j, "proto": -1, "action": (0.0, 0.0), "value": 0.0, "steps": 0,
                "avoided": 0, "travel": self._travel, "trail": [], "by_avoidance": False, "sum": np.zeros(2),
                "n": 0, **fields}

    def _open_avoidance(self, j: int, x, y, theta) -> dict:
        """A segment driven by the avoidance vehicle (avoid_segments): a sample of the prototype nearest what it
        did."""
        return self._new_segment(j, x, y, theta, by_avoidance=True)

    def _switch_goal(self) -> None:
        """Hindsight-style alternation: after reaching the task goal, pursue the start, then the goal again."""
        self._pursuit_steps = 0
        if self.config.learn_goals == "task_home":
            self._pursued = self._home if self._pursued == self._task_goal else self._task_goal

    def _open(self, j: int, x, y, theta) -> dict:
        """Choose a prototype at neuron j (epsilon-greedy, optimistic untried) and its noisy performed action."""
        c = self.config
        if c.explore == "random":  # the prototype is known when the segment ends (_labelled)
            return self._new_segment(j, x, y, theta)
        values = self._values(j, optimistic=True)
        if self._novelty_now():  # reward-free: toward the nearest untried prototype
            values = np.where(self.proto_n[j] > 0, self.explore_q[j], self._untried_novelty[j])
        if c.count_bonus > 0:  # directed exploration: prototypes tried less often here are worth more
            values = values + c.count_bonus / np.sqrt(1.0 + self.proto_n[j])
        if self.rng.random() < c.epsilon:
            k = int(self.rng.integers(len(values)))
        else:
            k = int(self.rng.choice(np.flatnonzero(values >= values.max() - 1e-9)))
        a = np.minimum(np.maximum(self.proto_a[j, k] + self.rng.normal(0.0, c.action_noise, 2), -1.0), 1.0)  # clip
        return self._new_segment(j, x, y, theta, proto=k, action=(float(a[0]), float(a[1])), value=float(values[k]))

    def _novelty_now(self) -> bool:
        """explore = novelty: whether this decision chooses by the reward-free exploration values."""
        c = self.config
        if c.explore != "novelty" or (c.explore_steps > 0 and self._steps >= c.explore_steps):
            return False
        return c.explore_mix >= 1.0 or self.rng.random() < c.explore_mix

    def _performed(self, seg: dict, start, end) -> tuple[int, np.ndarray]:
        """The prototype a stretch of a segment without a chosen one (explore = random, avoidance segments)
        was a sample of, and the action it performed: its direction of travel (heading), or the mean wheel
        speeds of the segment (wheels)."""
        j = seg["neuron"]
        if self.config.action_space != "wheels":
            d = np.array([end[0] - start[0], end[1] - start[1]])
            norm = float(np.hypot(*d))
            d = d / norm if norm > 1e-4 else np.array([math.cos(end[2]), math.sin(end[2])])
            if self.config.action_space == "goal_heading":
                d = somq_rl.rotate(d, -self._bearing(start[0], start[1]))
            return int(np.argmax(self.proto_a[j] @ d)), d
        mean = seg["sum"] / max(seg["n"], 1)
        return int(np.argmin(np.sum((self.proto_a[j] - mean) ** 2, axis=1))), mean

    def _labelled(self, seg: dict, end) -> dict:
        k, a = self._performed(seg, seg["start"], end)
        return {**seg, "proto": k, "action": (float(a[0]), float(a[1])),
                "value": self._value(seg["neuron"], k)}

    def _count_step(self, seg: dict) -> None:
        """One more step of an open segment (learning's or the test's); the last step's avoidance is charged."""
        seg["steps"] += 1
        seg["avoided"] += int(self._was_avoiding)

    def _close(self, seg: dict, end) -> None:
        """Store the segment, apply the online TD rule to its utility and the Kohonen pull to its action."""
        c = self.config
        relabel = c.label_performed > 0 and math.dist(seg["start"][:2], end[:2]) >= c.label_performed
        if seg["proto"] < 0 or relabel:  # a sample of the direction it really went (the turn toward it included)
            seg = self._labelled(seg, end)
        if c.intra_segment:  # every later start of the held action within the segment is a sample of it too
            for pose, steps, avoided, travel in seg["trail"]:
                by_motion = c.explore == "random" or (relabel and math.dist(pose[:2], end[:2]) >= c.label_performed)
                k = self._performed(seg, pose, end)[0] if by_motion else seg["proto"]
                self._store(pose, end, self.nearest(*pose), k, seg["steps"] - steps, seg["avoided"] - avoided, travel)
        i = self._store(seg["start"], end, seg["neuron"], seg["proto"], seg["steps"], seg["avoided"], seg["travel"])
        r, done = self._online_reward(i)
        j2 = self.nearest(*end)
        v2 = float(np.max(self._values(j2, optimistic=True))) if j2 >= 0 else 0.0
        target = float(somq_rl.td_target(np.array([r]), np.array([done]), np.array([seg["steps"]]), c.gamma,
                                         np.array([v2]))[0])
        j, k = seg["neuron"], seg["proto"]
        before = seg["value"]
        self.proto_q[j, k] = target if self.proto_n[j, k] == 0 else somq_rl.td_update(
            self.proto_q[j, k], target, c.beta)
        self.proto_n[j, k] += 1
        wa = somq_rl.pull_action(self.proto_a[j, k], np.asarray(seg["action"]), target - before, c.wa_rate)
        if c.action_space != "wheels":  # a direction stays a unit vector
            wa = wa / max(float(np.hypot(*wa)), 1e-9)
        self.proto_a[j, k] = wa

    def _store(self, start, end, neuron: int, proto: int, steps: int, avoided: int, travel: float) -> int:
        i = int(self.seg_count[0] % self.config.buffer)
        self.seg_start[i], self.seg_end[i] = start, end
        if self._assign_cache is not None:  # the segment stored here is assigned anew
            self._assign_cache[1][i] = self._assign_cache[2][i] = -1
        self.seg_cell[i] = (neuron, proto)
        self.seg_steps[i], self.seg_avoided[i], self.seg_travel[i] = steps, avoided, travel
        self.seg_count[0] += 1
        return i

    def _online_reward(self, i: int) -> tuple[float, bool]:
        """Reward of stored segment i for the pursued goal (ablation: a random stored segment's, or 0)."""
        c = self.config
        if c.reward_ablation == "shuffle":
            i = int(self._partner_rng.integers(self.stored))
        r, done = somq_rl.segment_reward(self.seg_start[i].tolist(), self.seg_end[i].tolist(), int(self.seg_steps[i]),
                                         int(self.seg_avoided[i]), self._pursued, **self._reward_args())
        return (0.0 if c.reward_ablation == "zero" else r), done

    # ------------------------------------------------------------------ files
    EXTRA_ARRAYS = ("proto_a", "proto_q", "proto_n", "seg_start", "seg_end", "seg_cell", "seg_steps",
                    "seg_avoided", "seg_travel", "seg_count", "goals_pursued", "goals_count")


RULES["td"] = SomQTD
