"""What the learning goal is worth: the same seed learned for another goal, tested on the arena's goal.

The "moved" protocol learns for ``runs.moved_goal`` (the held-out goal farthest from the arena's goal) and
tests on the arena's goal from the start, as the fixed-goal protocol does. Each moved leg is paired with the
fixed-goal leg of the same arena, policy, seed and wheel bias (the same sim noise, the same test). A learner
whose reward carries its result succeeds less often when its reward pointed elsewhere; a learner blind to the
goal (a SOM-Q ablation whose reward says nothing) succeeds as often, so whatever it keeps above the reactive
baseline does not come from the reward (docs/algorithm.md 10.5).
"""

from __future__ import annotations

from collections import defaultdict

from khepera.services.somq.config import SomQConfig
from khepera.services.somq.map import CONFIGS

from khepera.tools.bench.runs import UNTRAINED, arena_of, base_name, moved_goal
from khepera.tools.bench.stats import sign_test


def moved_arenas(arenas) -> list[str]:
    """The arenas with a goal other than their own to learn for."""
    return [a for a in arenas if tuple(moved_goal(arena_of(a))) != tuple(arena_of(a).goal)]


def moved_policies(learners, variants: dict[str, SomQConfig] | None = None) -> list[str]:
    """The SOM-Q policies the protocol runs: those of the TD rule (somq and its ablations), which learn."""
    variants = variants or {}
    out = []
    for p in learners:
        config = variants.get(p) or CONFIGS.get(base_name(p))
        if config is not None and config.rule == "td" and not p.endswith(UNTRAINED):
            out.append(p)
    return out


def moved_rows(legs: list[dict]) -> list[dict]:
    """Per (arena, policy, wheel bias) with moved legs: successes learned for the arena's goal and for the moved
    one, over the seeds that have both, with the pairs that differ and the two-sided sign test."""
    pairs = defaultdict(dict)
    for r in legs:
        if r["protocol"] in ("fixed", "moved"):
            pairs[(r["arena"], r["policy"], r.get("wheel_bias", 0.0), r["seed"])][r["protocol"]] = bool(r["success"])
    groups = defaultdict(list)
    for (arena, policy, bias, _seed), p in pairs.items():
        if len(p) == 2:
            groups[(arena, policy, bias)].append((p["fixed"], p["moved"]))
    rows = []
    for (arena, policy, bias), both in sorted(groups.items()):
        lost = sum(f and not m for f, m in both)
        gained = sum(m and not f for f, m in both)
        rows.append({"arena": arena, "policy": policy, "wheel_bias": bias, "n": len(both),
                     "fixed": sum(f for f, _ in both), "moved": sum(m for _, m in both), "gained": gained,
                     "lost": lost, "p": sign_test(gained, lost)})
    return rows


def moved_lines(rows: list[dict]) -> list[str]:
    """One line per row of ``moved_rows``."""
    return [f"learning goal moved ({r['arena']}, bias {100 * r['wheel_bias']:g}%): {r['policy']}: "
            f"{r['fixed']}/{r['n']} learned for the goal, {r['moved']}/{r['n']} learned for another "
            f"(+{r['gained']} -{r['lost']}, sign test p = {r['p']:.2g})" for r in rows]
