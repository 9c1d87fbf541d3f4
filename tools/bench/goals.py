"""Does learning depend on the goal? The same seed learned for two goals, the learned maps compared.

For each learner and seed (fixed-goal protocol, same sim noise): learn with
the arena's goal A, and again with goal B (the held-out goal farthest from A);
compare what was learned, leaving out what trivially stores the goal (the SOM's
g weights): positions, directions, Wa, Wq and the transition links of a SOM-Q
map, the Q table of tabular Q. A learner whose reward drives it learns
different maps; a goal-blind one learns bit-identical maps.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from khepera.services.somq.config import SomQConfig

from khepera.tools.bench.episode import Conditions, Stack, run_learning
from khepera.tools.bench.runs import Task, arena_of, make_policy, moved_goal

GOAL_DEP_SEEDS = 5  # seeds per learner (at most the bench's)
A_COLS, Q_COL = slice(6, 8), 8  # SomQ weight columns (somq.py: P, D, G, A, Q)


@dataclass(frozen=True)
class GoalDepTask:
    arena: str
    policy: str
    seed: int
    learn_steps: int
    conditions: Conditions = Conditions()
    config: SomQConfig | None = None


def goal_dependence_tasks(arenas, policies, seeds, learn_steps, conditions: Conditions = Conditions(),
                          variants=None) -> list[GoalDepTask]:
    """On the first arena that has held-out goals (paper if given)."""
    arena = "paper" if "paper" in arenas else next((a for a in arenas if arena_of(a).goals), None)
    if arena is None or learn_steps == 0:
        return []
    variants = variants or {}
    return [GoalDepTask(arena, p, s, learn_steps, conditions, variants.get(p)) for p in policies for s in range(seeds)]


def goal_pair(arena) -> tuple[tuple, tuple]:
    return tuple(arena.goal), moved_goal(arena)


def learned_state(policy) -> dict[str, np.ndarray]:
    """What a learner holds, without the stored goals."""
    if hasattr(policy, "weights"):
        w = policy.weights
        return {"positions": w[:, 0:4], "Wa": w[:, A_COLS], "Wq": w[:, Q_COL], "links": policy.links}
    if hasattr(policy, "q"):
        return {"Q": policy.q}
    return {}


def run_goal_dependence(t: GoalDepTask) -> list[dict]:
    arena = arena_of(t.arena)
    task = Task("fixed", t.arena, t.policy, t.seed, t.learn_steps, 1, t.config, conditions=t.conditions)
    states = []
    for goal in goal_pair(arena):
        stack = Stack(arena, t.seed, make_policy(task, arena, [goal]), lambda g=goal: g, conditions=t.conditions)
        run_learning(stack, t.learn_steps)
        states.append(learned_state(stack.learner.somq))
    a, b = states
    diff = {k: float(np.abs(np.asarray(a[k], float) - np.asarray(b[k], float)).mean()) for k in a}
    return [{"arena": t.arena, "policy": t.policy, "seed": t.seed, "learn_steps": t.learn_steps,
             "differs": any(v > 0 for v in diff.values()), "mean_abs_difference": diff}]


def goal_lines(records: list[dict]) -> list[str]:
    """One line per learner: in how many seeds the maps for goals A and B differ, and by how much."""
    groups = defaultdict(list)
    for r in records:
        groups[(r["arena"], r["policy"])].append(r)
    lines = []
    for (arena, policy), rs in sorted(groups.items()):
        keys = rs[0]["mean_abs_difference"]
        size = ", ".join(f"{k} {np.mean([r['mean_abs_difference'][k] for r in rs]):.3g}" for k in keys)
        lines.append(f"goal dependence ({arena}, goal A vs B, {rs[0]['learn_steps']} learning steps): {policy}: "
                     f"learned maps differ in {sum(r['differs'] for r in rs)}/{len(rs)} seeds"
                     f" (mean |difference|: {size})")
    return lines
