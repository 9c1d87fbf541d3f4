"""Pure reinforcement-learning rules of the ``somq`` configuration (numpy, no state of their own).

The map (``somq_td.TDMap``) stores, per neuron, K action prototypes (Kohonen
weights ``Wa``) each with its own utility ``Wq``. Experience is kept as
*segments*: an action prototype chosen at a neuron and held until the winner
neuron changes (steps under obstacle avoidance folded in), from pose
``(x, y, theta)`` to pose ``(x', y', theta')`` in ``n`` steps. Everything here
turns such segments into rewards and utilities:

- ``segment_rewards``: the reward of a segment for any goal (hindsight
  relabelling): potential-based shaping ``gamma Phi(s') - Phi(s)`` with
  ``Phi = -distance / step_length``, a step cost, an extra cost per step under
  obstacle avoidance, and a terminal reward when the segment ends within
  ``goal_radius`` of the goal (Phi of the terminal state taken as 0).
  Summed over the segment's steps the shaping telescopes, so only its two end
  poses are needed.
- ``td_target`` / ``td_update``: the Q rule ``Q += beta (r + gamma^n max Q' - Q)``.
- ``replay``: the same rule applied to every stored segment at once with
  running-mean rates (``beta = 1 / count`` per neuron-prototype pair, i.e. the
  mean target), swept until the utilities stop changing (Dyna-style).
- ``ablate``: the reward ablations (``shuffle``: each segment gets the reward
  and terminal flag of a random other segment; ``zero``: reward 0 everywhere).
"""

from __future__ import annotations

import numpy as np


def potential(xy: np.ndarray, goal, step_length: float) -> np.ndarray:
    """Phi = -distance to the goal in step lengths (what the robot senses: odometry and goal)."""
    return -np.hypot(xy[..., 0] - goal[0], xy[..., 1] - goal[1]) / step_length


def segment_rewards(start: np.ndarray, end: np.ndarray, steps: np.ndarray, avoided: np.ndarray, goal,
                    gamma: float, step_length: float, step_cost: float, avoid_cost: float,
                    goal_reward: float, goal_radius: float, shaping: bool, at_start: np.ndarray | None = None,
                    at_end: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(discounted reward of each segment, terminal flag) for ``goal`` [m].

    ``start``/``end`` (T, >=2) poses [m]; ``steps`` (T,) steps per segment;
    ``avoided`` (T,) of them under obstacle avoidance (charged at the segment's end).
    ``at_start``/``at_end`` (T, 2): where the potential is taken (default the poses).
    The replay passes the positions of the neurons the segment starts and ends at:
    the shaping then telescopes over the map's own states, so a cycle of neurons
    earns no shaping reward (taken at the poses, two segments that meet in a neuron
    at different poses would gain up to a neuron's width of potential for free).
    """
    at_start = start if at_start is None else at_start
    at_end = end if at_end is None else at_end
    g = np.power(gamma, steps)
    done = np.hypot(end[:, 0] - goal[0], end[:, 1] - goal[1]) <= goal_radius
    cost = -(step_cost * (1.0 - g) / (1.0 - gamma)) - avoid_cost * avoided * g
    r = cost + np.where(done, g * goal_reward, 0.0)
    if shaping:
        phi0 = potential(at_start, goal, step_length)
        phi1 = np.where(done, 0.0, potential(at_end, goal, step_length))
        r = r + g * phi1 - phi0
    return r, done


def segment_reward(start, end, steps: int, avoided: int, goal, gamma: float, step_length: float, step_cost: float,
                   avoid_cost: float, goal_reward: float, goal_radius: float, shaping: bool) -> tuple[float, bool]:
    """``segment_rewards`` of one segment (poses ``start``, ``end`` (x, y, ...)) as floats, without the arrays:
    the same operations in the same order (numpy's hypot and power, whose results the arrays' would be), so the
    same values bit for bit."""
    g = float(np.power(gamma, steps))
    done = bool(np.hypot(end[0] - goal[0], end[1] - goal[1]) <= goal_radius)
    r = -(step_cost * (1.0 - g) / (1.0 - gamma)) - avoid_cost * avoided * g
    r = r + (g * goal_reward if done else 0.0)
    if shaping:
        phi0 = -float(np.hypot(start[0] - goal[0], start[1] - goal[1])) / step_length
        phi1 = 0.0 if done else -float(np.hypot(end[0] - goal[0], end[1] - goal[1])) / step_length
        r = r + g * phi1 - phi0
    return r, done


def optimistic_values(pos: np.ndarray, goal, gamma: float, step_length: float, top_step: float, step_cost: float,
                      goal_reward: float, goal_radius: float, shaping: bool) -> np.ndarray:
    """Utility of an untried action at each neuron: as if the goal were straight ahead at full speed.

    An admissible (optimistic) value: no route is shorter than the straight line.
    """
    d = np.hypot(pos[:, 0] - goal[0], pos[:, 1] - goal[1])
    t = np.maximum(0.0, d - goal_radius) / top_step
    g = np.power(gamma, t)
    v = g * goal_reward - step_cost * (1.0 - g) / (1.0 - gamma)
    if shaping:
        v = v + d / step_length  # - Phi(s): shaping adds -Phi(s) to every utility
    return v


def heading_optimism(pos: np.ndarray, heading: np.ndarray, actions: np.ndarray, goal, steps: int,
                     metres_per_unit: float, wheel_base: float, gamma: float, step_length: float, top_step: float,
                     step_cost: float, goal_reward: float, goal_radius: float, shaping: bool,
                     directions: bool = False, freespace=None, through_goal: bool = False) -> np.ndarray:
    """(N, K) optimistic utility of each neuron's untried prototypes: drive the prototype's own wheel speeds
    for ``steps`` steps (the robot's kinematics, as its odometry computes them; with ``directions``, a run
    along its direction of travel), then a straight run. With ``freespace`` (a ``FreespaceMap``) the first run
    stops before the walls the IR has sensed and the second goes around them (unknown space counts as free).
    With ``through_goal`` (directions only) a run that enters the goal circle ends there, as a segment does: it
    is worth the terminal reward after the steps it takes to enter (``goal_entry``), not the overshoot."""
    ends = predicted_ends(pos, heading, actions, steps, metres_per_unit, wheel_base, directions)
    clipped = ends if freespace is None else freespace.clipped(pos, ends)
    if freespace is None:
        d = np.hypot(ends[..., 0] - goal[0], ends[..., 1] - goal[1])
    else:
        d = freespace.distances(clipped, goal)
    t = np.maximum(0.0, d - goal_radius) / top_step
    g, gn = np.power(gamma, t), gamma ** steps
    run = g * goal_reward - step_cost * (1.0 - g) / (1.0 - gamma)
    v_unshaped = -step_cost * (1.0 - gn) / (1.0 - gamma) + gn * run
    if through_goal and directions:
        entry = goal_entry(pos, clipped, goal, goal_radius, metres_per_unit)
        ge = np.power(gamma, np.where(np.isfinite(entry), entry, 0.0))
        v_unshaped = np.where(np.isfinite(entry), ge * goal_reward - step_cost * (1.0 - ge) / (1.0 - gamma),
                              v_unshaped)
    if shaping:
        d0 = np.hypot(pos[:, 0] - goal[0], pos[:, 1] - goal[1])
        v_unshaped = v_unshaped + d0[:, None] / step_length
    return v_unshaped


def goal_entry(pos: np.ndarray, ends: np.ndarray, goal, goal_radius: float, speed: float) -> np.ndarray:
    """(N, K) step at which the straight run from ``pos`` (N, 2) to ``ends`` (N, K, 2), driven at ``speed``
    [m / step], first comes within ``goal_radius`` of the goal (0 when it starts inside; inf: never)."""
    s = pos[:, None, :]
    seg = ends - s
    length = np.hypot(seg[..., 0], seg[..., 1])
    u = seg / np.maximum(length, 1e-12)[..., None]
    rel = np.asarray(goal, dtype=float) - s
    along = rel[..., 0] * u[..., 0] + rel[..., 1] * u[..., 1]
    perp2 = rel[..., 0] ** 2 + rel[..., 1] ** 2 - along ** 2
    half = np.sqrt(np.maximum(goal_radius ** 2 - perp2, 0.0))
    first = np.maximum(along - half, 0.0)  # [m] along the run where it enters the circle
    enters = (perp2 <= goal_radius ** 2) & (along + half >= 0.0) & (first <= length)
    return np.where(enters, first / speed, np.inf)


def tie_break(n: int, k: int, scale: float = 1e-6) -> np.ndarray:
    """(n, k) fixed tiny offsets that break exact ties between prototypes in a scrambled, goal-free order
    (without them ``argmax`` picks the first prototype, forward, wherever utilities are equal)."""
    i, j = np.arange(n)[:, None], np.arange(k)[None, :]
    return ((i * 2654435761 + j * 40503 + 12345) % 1000003) / 1000003 * scale


def ablate(rewards: np.ndarray, done: np.ndarray, mode: str, partner: np.ndarray | None = None):
    """Reward ablations: ``none``; ``shuffle`` (reward and terminal flag of segment ``partner[t]``); ``zero``."""
    if mode == "none":
        return rewards, done
    if mode == "zero":
        return np.zeros_like(rewards), done
    return rewards[partner], done[partner]


def td_target(rewards: np.ndarray, done: np.ndarray, steps: np.ndarray, gamma: float,
              next_value: np.ndarray) -> np.ndarray:
    """r + gamma^n max_k Q(s', k), no bootstrap from a terminal segment."""
    return rewards + np.where(done, 0.0, np.power(gamma, steps) * next_value)


def td_update(q: float, target: float, beta: float) -> float:
    """The Q rule of the paper: Wq += beta (target - Wq)."""
    return q + beta * (target - q)


def best_values(q: np.ndarray, tried: np.ndarray, untried_value: np.ndarray | None, backup: str = "max") -> np.ndarray:
    """max_k Q(i, k) per neuron over tried prototypes, or the optimistic value for untried ones.

    With ``untried_value`` None, untried prototypes do not count (test phase);
    a neuron with nothing tried is worth its optimistic value or 0.
    """
    if backup == "mean":  # the mean over the candidates (no max over noisy utilities)
        if untried_value is None:
            n = tried.sum(axis=1)
            return np.where(n > 0, np.where(tried, q, 0.0).sum(axis=1) / np.maximum(n, 1), 0.0)
        untried = untried_value if untried_value.ndim == 2 else untried_value[:, None]
        return np.broadcast_to(np.where(tried, q, untried), q.shape).mean(axis=1)
    if untried_value is None:
        masked = np.where(tried, q, -np.inf)
        best = masked.max(axis=1)
        return np.where(np.isfinite(best), best, 0.0)
    untried = untried_value if untried_value.ndim == 2 else untried_value[:, None]
    return np.where(tried, q, untried).max(axis=1)


def replay(q: np.ndarray, cell: np.ndarray, nxt: np.ndarray, rewards: np.ndarray, done: np.ndarray,
           steps: np.ndarray, gamma: float, untried_value: np.ndarray | None, sweeps: int,
           tol: float, weight: np.ndarray | None = None, backup: str = "max") -> tuple[np.ndarray, int]:
    """Sweep the TD rule over every stored segment until the utilities converge.

    ``q`` (N, K) utilities; ``cell`` (T,) flat index neuron * K + prototype of
    each segment's start; ``nxt`` (T,) neuron of its end. Each sweep sets every
    tried pair to the mean TD target of its segments (the TD rule with the
    running-mean rate 1 / count). ``weight`` (T,): a weighted mean instead
    (segments trusted less count less). Returns (utilities, sweeps done).
    """
    q = q.copy()
    if not len(cell):
        return q, 0
    k = q.shape[1]
    # the sweeps run on the neurons the segments start or end at (the others keep their utilities and no target
    # reads them; each row's values are computed as over the whole map, so the result is the same)
    rows, index = np.unique(np.concatenate([cell // k, nxt]), return_inverse=True)
    n = len(rows)
    cell, nxt = index[:len(cell)] * k + cell % k, index[len(cell):]
    if untried_value is not None:
        untried_value = untried_value[rows]
    count = np.bincount(cell, minlength=n * k).reshape(n, k)
    tried = count > 0
    total = np.bincount(cell, weights=weight, minlength=n * k).reshape(n, k)
    inv = 1.0 / np.maximum(total, 1e-300)
    disc = np.where(done, 0.0, np.power(gamma, steps))  # td_target's discount, the same every sweep
    sub = q[rows]
    if backup != "max":
        return _replay_generic(q, rows, sub, tried, untried_value, backup, rewards, disc, nxt, cell, weight, inv,
                               sweeps, tol)
    # backup "max": only the tried pairs change. ``cur`` is the matrix best_values takes the max of (untried pairs
    # at their optimistic value, or -inf; a row with nothing tried holds its constant value once), kept up to date
    # in place and stored transposed, (K, rows), so that the max runs over contiguous rows; the targets are summed
    # into the tried pairs only (bincount adds in the segments' order either way, and a max is exact, so every value
    # is the one the whole-matrix form computes, bit for bit: tests/unit/test_somq_rules.py)
    if untried_value is None:
        cur = np.where(tried, sub, -np.inf)
        cur[~tried.any(axis=1), 0] = 0.0  # best_values: a neuron with nothing tried is worth 0
    else:
        cur = np.where(tried, sub, untried_value if untried_value.ndim == 2 else untried_value[:, None])
    cur = np.ascontiguousarray(cur.T)
    flat = cur.reshape(-1)
    tidx = np.flatnonzero(tried.T)  # the tried pairs' places in ``flat``
    m = len(tidx)
    rank = np.empty(n * k, dtype=np.int64)
    rank[(tidx % n) * k + tidx // n] = np.arange(m)
    ct = rank[cell]  # each segment's tried pair
    inv_t = np.ascontiguousarray(inv.T).reshape(-1)[tidx]
    old = flat[tidx]
    target = np.empty(len(cell))
    diff = np.empty(m)
    done_sweeps = 0
    for done_sweeps in range(1, sweeps + 1):
        v = np.maximum.reduce(cur, axis=0)
        np.take(v, nxt, out=target)
        np.multiply(disc, target, out=target)
        np.add(rewards, target, out=target)  # td_target (v is finite, so a terminal segment adds exactly 0)
        if weight is not None:
            np.multiply(target, weight, out=target)
        new = np.bincount(ct, weights=target, minlength=m)
        np.multiply(new, inv_t, out=new)
        np.subtract(new, old, out=diff)
        change = float(np.maximum.reduce(np.abs(diff, out=diff)))
        flat[tidx] = new
        old = new
        if change < tol:
            break
    q[rows] = np.where(tried, cur.T, sub)
    return q, done_sweeps


def _replay_generic(q, rows, sub, tried, untried_value, backup, rewards, disc, nxt, cell, weight, inv, sweeps, tol):
    """``replay``'s sweeps over the whole (rows, K) matrix, for any backup."""
    n, k = sub.shape
    if weight is None:
        weight = np.ones(len(cell))
    done_sweeps = 0
    for done_sweeps in range(1, sweeps + 1):
        v = best_values(sub, tried, untried_value, backup)
        target = rewards + disc * v[nxt]  # td_target (v is finite, so a terminal segment adds exactly 0)
        mean = np.bincount(cell, weights=target * weight, minlength=n * k).reshape(n, k) * inv
        new = np.where(tried, mean, sub)
        change = float(np.abs(new - sub).max())
        sub = new
        if change < tol:
            break
    q[rows] = sub
    return q, done_sweeps


def novelty_values(q: np.ndarray, cell: np.ndarray, nxt: np.ndarray, steps: np.ndarray, gamma: float,
                   untried_value, sweeps: int, tol: float) -> tuple[np.ndarray, int]:
    """Reward-free exploration values: an untried (neuron, prototype) pair is worth ``untried_value``, a tried
    one ``gamma^n`` times the best value of the neuron its segments reach (the replay with reward 0 and no
    terminal state), so each is the discounted nearness of the closest untried pair along experienced
    transitions (R-max with a known model). Uses no reward and no goal: the same in every ablation."""
    zeros = np.zeros(len(cell))
    untried = np.asarray(untried_value, dtype=float)  # a constant, or (N, K) per pair (frontier_values)
    untried = np.full(q.shape[0], float(untried)) if untried.ndim == 0 else untried
    return replay(q, cell, nxt, zeros, zeros.astype(bool), steps, gamma, untried, sweeps, tol)


def predicted_ends(pos: np.ndarray, heading: np.ndarray, actions: np.ndarray, steps: int, metres_per_unit: float,
                   wheel_base: float, directions: bool = False) -> np.ndarray:
    """(N, K, 2) where each neuron's prototypes would take the robot in ``steps`` steps from the neuron's own
    (p, d): its wheel speeds through the robot's kinematics (an arc), or, with ``directions``, a run at
    ``metres_per_unit`` per step along the prototype's direction of travel."""
    if directions:
        return pos[:, None, :] + actions * (metres_per_unit * steps)
    v = 0.5 * (actions[..., 0] + actions[..., 1]) * metres_per_unit  # [m / step]  (N, K)
    w = (actions[..., 1] - actions[..., 0]) * metres_per_unit / wheel_base  # [rad / step]
    mid = heading[:, None] + 0.5 * w * steps
    return np.stack([pos[:, 0, None] + v * steps * np.cos(mid), pos[:, 1, None] + v * steps * np.sin(mid)], axis=-1)


def frontier_values(ends: np.ndarray, known: np.ndarray, radius: float, floor: float) -> np.ndarray:
    """(N, K) reward-free, goal-free value of untried prototypes: how far their predicted end (``ends``) lies
    from every known position (``known`` (M, 2), the active neurons), in ``radius`` units, clipped to
    [floor, 1]: a prototype that would lead into space the map does not cover yet is worth the most."""
    if not len(known):
        return np.ones(ends.shape[:2])
    d2 = ((ends[:, :, None, :] - known[None, None, :, :]) ** 2).sum(axis=-1).min(axis=-1)
    return np.clip(np.sqrt(d2) / radius, floor, 1.0)


def rotate(direction, angle) -> np.ndarray:
    """2-vectors (..., 2) turned by ``angle`` [rad] (counter-clockwise; broadcast over the leading axes)."""
    d = np.asarray(direction, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * d[..., 0] - s * d[..., 1], s * d[..., 0] + c * d[..., 1]], axis=-1)


def pull_action(wa: np.ndarray, performed: np.ndarray, td_error: float, rate: float) -> np.ndarray:
    """Kohonen pull of a prototype's action toward the performed one when the TD error was positive."""
    if td_error <= 0.0:
        return wa
    return wa + rate * (performed - wa)


def kernel_replay(q: np.ndarray, kernel: np.ndarray, proto: np.ndarray, nxt: np.ndarray, rewards: np.ndarray,
                  done: np.ndarray, steps: np.ndarray, gamma: float, untried_value: np.ndarray | None, sweeps: int,
                  tol: float, support: float) -> tuple[np.ndarray, np.ndarray, int]:
    """``replay`` with the paper's neighbourhood: a segment's TD target updates its start neuron and the
    neurons near it, weighted by ``kernel`` (T, N) (1 for the nearest); each pair's utility is the weighted
    mean target. Pairs with total weight below ``support`` count as untried. Returns (q, tried, sweeps)."""
    n, k = q.shape
    onehot = np.zeros((len(proto), k))
    onehot[np.arange(len(proto)), proto] = 1.0
    a = (kernel[:, :, None] * onehot[:, None, :]).reshape(len(proto), n * k)
    total = a.sum(axis=0)
    tried = (total >= support).reshape(n, k)
    m = a / np.maximum(total, 1e-300)
    q = q.copy()
    done_sweeps = 0
    for done_sweeps in range(1, sweeps + 1):
        v = best_values(q, tried, untried_value)
        target = td_target(rewards, done, steps, gamma, v[nxt])
        new = np.where(tried, (target @ m).reshape(n, k), q)
        change = float(np.abs(new - q).max())
        q = new
        if change < tol:
            break
    return q, tried, done_sweeps
