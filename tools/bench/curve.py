"""``khepera bench --curve``: success and SPL against learning steps, with 95 % intervals.

One learning run per (arena, policy, seed) up to the largest budget; at each
budget point a copy of the whole stack (cores, sim state, queued messages) is
tested from the start on the arena's goal, and the original learns on. So the
point at 1000 steps is the same learner as the bench's 1000-step run (same
seed, same noise), tested the same way.
"""

from __future__ import annotations

import math
import os
from collections import defaultdict
from dataclasses import dataclass

import click

from khepera.services.somq.config import SomQConfig

from khepera.tools.bench.episode import Conditions, run_learning, run_test
from khepera.tools.bench.runs import BASELINES, Task, build_stack, leg_record
from khepera.tools.bench.stats import row_of

BUDGETS = (0, 250, 500, 1000, 2000, 4000)
QUICK_BUDGETS = (0, 100, 200)  # --quick: its 200 learning steps are the last point
CURVE_POLICIES = ("somq", "graph", "paper", "tabq")  # those that exist
CURVE_ARENAS = ("paper", "u_trap", "long_wall", "zigzag")
CURVE_PNG = "bench_curve.png"


@dataclass(frozen=True)
class CurveTask:
    arena: str
    policy: str
    seed: int
    budgets: tuple[int, ...]
    test_steps: int
    conditions: Conditions = Conditions()
    config: SomQConfig | None = None

    @property
    def learn_steps(self) -> int:  # for run_tasks' ordering
        return max(self.budgets)


def run_curve_task(t: CurveTask) -> list[dict]:
    task = Task("fixed", t.arena, t.policy, t.seed, max(t.budgets), t.test_steps, t.config, conditions=t.conditions)
    stack = build_stack(task)
    out, done, info = [], 0, {}
    for budget in sorted(t.budgets):
        if budget > done:
            info = _summed(info, run_learning(stack, budget - done))
            done = budget
        leg = run_test(stack.copy(), stack.arena.goal, t.test_steps)
        out.append({**leg_record(task, leg, budget, info), "protocol": "curve"})
    return out


def _summed(before: dict, step: dict) -> dict:
    """The learning phase's figures up to now from those of its last stretch: counts add up, the odometry's errors
    are the latest (as one ``run_learning`` of the whole budget reports them)."""
    counts = ("learn_reached", "learn_contacts", "learn_takeovers")
    return {k: (before.get(k, 0) + v if k in counts else v) for k, v in step.items()}


def shared_runs(tasks: list, curves: list[CurveTask]) -> tuple[list, set]:
    """The bench's tasks without the fixed-goal runs a learning curve also makes (same arena, policy, seed, budget
    among its points, test steps and conditions): the curve's point at that budget is the same learner tested the
    same way. Returns (the tasks left, the (arena, policy, seed, learn_steps) keys the curves stand in for)."""
    made = {(c.arena, c.policy, c.seed, c.test_steps, c.conditions, c.config): set(c.budgets) for c in curves}
    keep, shared = [], set()
    for t in tasks:
        budgets = made.get((t.arena, t.policy, t.seed, t.test_steps, t.conditions, t.config), ())
        if t.protocol == "fixed" and t.learn_steps in budgets:
            shared.add((t.arena, t.policy, t.seed, t.learn_steps))
        else:
            keep.append(t)
    return keep, shared


def bench_legs(curve_records: list[dict], shared: set) -> list[dict]:
    """The fixed-goal legs of the bench that the curves' points stand in for (``shared_runs``)."""
    return [{**r, "protocol": "fixed"} for r in curve_records
            if (r["arena"], r["policy"], r["seed"], r["learn_steps"]) in shared]


def curve_tasks(arenas, policies, seeds, test_steps, conditions: Conditions = Conditions(),
                budgets=BUDGETS) -> list[CurveTask]:
    return [CurveTask(a, p, s, tuple(budgets), test_steps, conditions) for a in arenas for p in policies
            for s in range(seeds)]


def curve_rows(records: list[dict]) -> list[dict]:
    groups = defaultdict(list)
    for r in records:
        groups[(r["arena"], r["policy"], r["wheel_bias"], r["learn_steps"])].append(r)
    return [{"arena": a, "policy": p, "wheel_bias": b, "learn_steps": n, **row_of(legs)}
            for (a, p, b, n), legs in sorted(groups.items())]


def curve_table(rows: list[dict]) -> str:
    budgets = sorted({r["learn_steps"] for r in rows})
    head = ["arena", "policy", "bias"] + [f"{n} steps: success / SPL" for n in budgets]
    cells = defaultdict(dict)
    for r in rows:
        lo, hi = r["success_ci"]
        m, h = r["spl"]
        cells[(r["arena"], r["policy"], r["wheel_bias"])][r["learn_steps"]] = (
            f"{100 * r['success']:.0f}% [{100 * lo:.0f}-{100 * hi:.0f}] / {m:.2f}±{0.0 if h != h else h:.2f}")
    lines = [head] + [[a, p, f"{100 * b:g}%"] + [c.get(n, "-") for n in budgets]
                      for (a, p, b), c in sorted(cells.items())]
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    return "\n".join("  ".join(v.ljust(w) for v, w in zip(line, widths)) for line in lines)


def plot_curve(rows: list[dict], path: str, title: str = "") -> str:
    """Success (Wilson 95 %), SPL (Student 95 %) and the robot's own stop (``stopped``, Wilson 95 %) against
    learning steps, one column per arena (the third row only when the rows carry it)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    arenas = sorted({r["arena"] for r in rows})
    stops = all(not math.isnan(r.get("stopped", math.nan)) for r in rows)  # the robot's own stop measured everywhere
    n_rows = 3 if stops else 2
    fig, axes = plt.subplots(n_rows, len(arenas), figsize=(3.6 * len(arenas), 3 * n_rows), sharex=True, sharey=True,
                             squeeze=False)
    for col, arena in enumerate(arenas):
        for policy in sorted({r["policy"] for r in rows if r["arena"] == arena}):
            rs = sorted((r for r in rows if r["arena"] == arena and r["policy"] == policy),
                        key=lambda r: r["learn_steps"])
            xs = [r["learn_steps"] for r in rs]
            ci = [r["success_ci"] for r in rs]
            line, = axes[0][col].plot(xs, [r["success"] for r in rs], marker="o", label=policy)
            axes[0][col].fill_between(xs, [c[0] for c in ci], [c[1] for c in ci], alpha=0.15, color=line.get_color())
            spl = [r["spl"][0] for r in rs]
            half = [0.0 if r["spl"][1] != r["spl"][1] else r["spl"][1] for r in rs]
            axes[1][col].plot(xs, spl, marker="o", color=line.get_color())
            axes[1][col].fill_between(xs, [m - h for m, h in zip(spl, half)], [m + h for m, h in zip(spl, half)],
                                      alpha=0.15, color=line.get_color())
            if stops:
                ci = [r["stopped_ci"] for r in rs]
                axes[2][col].plot(xs, [r["stopped"] for r in rs], marker="o", color=line.get_color())
                axes[2][col].fill_between(xs, [c[0] for c in ci], [c[1] for c in ci], alpha=0.15, color=line.get_color())
        axes[0][col].set_title(arena)
        axes[-1][col].set_xlabel("learning steps")
    axes[0][0].set_ylabel("success (Wilson 95 %)")
    axes[1][0].set_ylabel("SPL (mean, 95 %)")
    if stops:
        axes[2][0].set_ylabel("stopped inside (Wilson 95 %)")
    budgets = sorted({r["learn_steps"] for r in rows})
    for ax in axes.ravel():
        ax.set_xscale("symlog", linthresh=max(1, min((b for b in budgets if b), default=1)))
        ax.set_xticks(budgets, [str(b) for b in budgets], fontsize=7)
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=8, loc="lower right")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def curve(arenas, policies, seeds, test_steps, conditions: Conditions = Conditions(), jobs=2, progress=True,
          budgets=BUDGETS) -> dict:
    import time

    from khepera.tools.bench.tasks import run_tasks
    t0 = time.monotonic()
    records = run_tasks(curve_tasks(arenas, policies, seeds, test_steps, conditions, budgets), jobs, progress,
                        fn=run_curve_task, label="curve")
    settings = {"arenas": list(arenas), "policies": list(policies), "seeds": seeds, "budgets": list(budgets),
                "test_steps": test_steps, "wheel_bias": conditions.wheel_bias, **conditions.settings()}
    return {"settings": settings, "rows": curve_rows(records), "records": records, "seconds": time.monotonic() - t0}


def curve_settings(tasks: list[CurveTask], conditions: Conditions) -> dict:
    """``curve``'s settings, of the curve tasks a bench ran beside its own."""
    return {"arenas": sorted({t.arena for t in tasks}), "policies": sorted({t.policy for t in tasks}),
            "seeds": len({t.seed for t in tasks}), "budgets": sorted({b for t in tasks for b in t.budgets}),
            "test_steps": tasks[0].test_steps if tasks else 0, "wheel_bias": conditions.wheel_bias,
            **conditions.settings()}


def odometry_note(conditions: Conditions) -> str:
    """What the plot's title says of the odometry: no wall-line corrections, or the wheels calibrated from them."""
    if not conditions.wall_lines:
        return ", no wall-line corrections"
    return ", wheels calibrated" if conditions.wheel_calibration else ""


def curve_title(seeds: int, test_steps: int, conditions: Conditions) -> str:
    """The learning-curve figure's title: the protocol and the robot's conditions."""
    return (f"fixed goal, {seeds} seeds, {test_steps} test steps, {100 * conditions.wheel_bias:g} % wheel "
            f"bias{odometry_note(conditions)}")


def curve_command(arenas, configs, seeds, test_steps, conditions: Conditions, jobs, json_out, plot_dir, progress,
                  quick) -> None:
    from khepera.services.somq.map import CONFIGS

    from khepera.tools.bench.tasks import check_configs, split, write_json
    if configs:
        policies = split(configs)
        check_configs([p for p in policies if p not in BASELINES])  # baselines (tabq) are welcome too
    else:
        policies = [p for p in CURVE_POLICIES if p in CONFIGS or p in BASELINES]
    arena_names = split(arenas) if arenas else list(CURVE_ARENAS)
    budgets = QUICK_BUDGETS if quick else BUDGETS
    result = curve(arena_names, policies, seeds, test_steps, conditions, jobs, progress, budgets)
    if json_out != "-":
        click.echo(curve_table(result["rows"]))
        click.echo(f"{len(result['records'])} tests in {result['seconds']:.0f} s", err=True)
    if json_out:
        write_json(result, json_out)
    title = curve_title(result["settings"]["seeds"], test_steps, conditions)
    path = plot_curve(result["rows"], os.path.join(plot_dir or "docs/img", CURVE_PNG), title)
    click.echo(f"wrote {path}", err=True)
