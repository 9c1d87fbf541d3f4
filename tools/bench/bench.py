"""``khepera bench``: learning quality, the service cores run in-process on one bus (no zenoh).

Arenas x seeds x (SOM-Q configurations + baselines) x wheel biases, the
fixed-goal protocol (learn N steps, test from the start for at most M steps),
the changing-goals protocol (learn with random goals, test on held-out goals),
with ``--moved-goal`` the moved-goal protocol (learn for another goal, test on
the arena's: what the learning goal is worth to somq and to its ablations), and
whether what is learned depends on the goal, with the learning curves (success
and SPL against learning steps; ``--no-curves``: without them): a
curve's point at the bench's learning budget is the bench's fixed-goal run of
that arena, policy and seed (the same learner, tested the same way), so it is
made once. ``--curve``: the curves alone. Runs are spread over worker processes
(``spawn`` context). Output: tables on stdout, ``--json``, ``--plot DIR``.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import replace

import click

from khepera.protocol.messages import TOLERANCE_RANGE
from khepera.tools.bench.curve import (BUDGETS, CURVE_ARENAS, CURVE_PNG, CURVE_POLICIES, QUICK_BUDGETS, CurveTask,
                                       bench_legs, curve_rows, curve_settings, curve_table, curve_tasks, curve_title,
                                       plot_curve, run_curve_task, shared_runs)
from khepera.tools.bench.episode import BENCH_WHEEL_BIAS, BENCH_WHEEL_CALIBRATION, CONTROL_PERIOD, Conditions
from khepera.tools.bench.goals import GOAL_DEP_SEEDS, goal_dependence_tasks, goal_lines, run_goal_dependence
from khepera.tools.bench.moved import moved_arenas, moved_lines, moved_policies, moved_rows
from khepera.tools.bench.tasks import check_configs, run_tasks, split, write_json
from khepera.tools.bench.runs import BASELINES, TRAP_ARENAS, UNTRAINED, Task, run_task
from khepera.tools.bench.stats import summarise, table

DEFAULT_ARENAS = ("paper", "open", "wall", "maze", *TRAP_ARENAS)
WANTED_CONFIGS = ("somq", "somq-shuffled", "somq-zero", "graph", "paper")  # those in CONFIGS are the default
CHANGING_BASELINES = ("tabq", "reactive", "planner")


def default_configs() -> list[str]:
    from khepera.services.somq.map import CONFIGS
    return [c for c in WANTED_CONFIGS if c in CONFIGS] + [f"graph{UNTRAINED}"]


def changing_arenas_of(arenas) -> list[str]:
    """The changing-goals protocol's default arenas: all but the trap arenas, whose point is their fixed goal."""
    return [a for a in arenas if a not in TRAP_ARENAS]


def build_tasks(arenas, configs, seeds, learn_steps, test_steps, baselines=True, changing_goals=True,
                variants=None, test_goals=2, wheel_biases=None, changing_arenas=None,
                conditions: Conditions = Conditions(), moved_goal=False) -> list[Task]:
    """Every run of a bench; ``variants`` maps extra policy names to SomQConfig (ablations). Each of
    ``wheel_biases`` (default: the conditions' own) replaces the conditions' wheel bias in its runs.
    ``moved_goal``: the "moved" protocol too, for the TD configurations (``moved.moved_policies``)."""
    variants = variants or {}
    learners = list(configs) + list(variants)
    protocols = [("fixed", arenas, learners + (list(BASELINES) if baselines else []))]
    if changing_goals:
        protocols.append(("changing", changing_arenas_of(arenas) if changing_arenas is None else changing_arenas,
                          learners + (list(CHANGING_BASELINES) if baselines else [])))
    if moved_goal and learn_steps > 0:
        protocols.append(("moved", moved_arenas(arenas), moved_policies(learners, variants)))
    return [Task(protocol, arena, policy, seed, learn_steps, test_steps, variants.get(policy),
                 test_goals if protocol == "changing" else 2, replace(conditions, wheel_bias=bias))
            for bias in wheel_biases or (conditions.wheel_bias,) for protocol, where, policies in protocols
            for arena in where for policy in policies for seed in range(seeds)]


def bench(arenas, configs, seeds=50, learn_steps=1000, test_steps=300, baselines=True, changing_goals=True,
          jobs=2, progress=True, variants=None, test_goals=2, wheel_biases=None, goal_dependence=True,
          changing_arenas=None, conditions: Conditions = Conditions(), curves: bool = False,
          curve_budgets=BUDGETS, moved_goal: bool = False) -> dict:
    """Run a whole bench; returns {"settings", "rows" (summary), "records" (legs), "goal_dependence", "seconds"},
    with ``curves`` also "curve" (what ``curve.curve`` returns: the learning curves on the curve's arenas among
    ``arenas``, for the curve's policies among those benched, at the first wheel bias) and "shared" (how many
    fixed-goal runs the curves' points stood in for: the same learner, tested the same way, run once), with
    ``moved_goal`` also "moved" (``moved.moved_rows``: each moved leg against its fixed-goal leg).
    ``wheel_biases``: several biases, each replacing the conditions' own (the goal dependence runs at the first)."""
    t0 = time.monotonic()
    wheel_biases = tuple(wheel_biases or (conditions.wheel_bias,))
    tasks = build_tasks(arenas, configs, seeds, learn_steps, test_steps, baselines, changing_goals, variants,
                        test_goals, wheel_biases, changing_arenas, conditions, moved_goal)
    first = replace(conditions, wheel_bias=wheel_biases[0])
    curve_list, shared = [], set()
    if curves:
        policies = [p for p in CURVE_POLICIES if p in configs or (baselines and p in BASELINES)]
        curve_list = curve_tasks([a for a in CURVE_ARENAS if a in arenas], policies, seeds, test_steps, first,
                                 curve_budgets)
        tasks, shared = shared_runs(tasks, curve_list)
    learned = [c for c in list(configs) + list(variants or {}) if not c.endswith(UNTRAINED)]
    dep_tasks = goal_dependence_tasks(arenas, learned + (["tabq"] if baselines else []), min(seeds, GOAL_DEP_SEEDS),
                                      learn_steps, first, variants) if goal_dependence else []
    records = run_tasks(tasks + dep_tasks + curve_list, jobs, progress, fn=_run_any)
    points = [r for r in records if r.get("protocol") == "curve"]
    legs = [r for r in records if r.get("protocol") in ("fixed", "changing", "moved")] + bench_legs(points, shared)
    settings = {"arenas": list(arenas), "configs": list(configs), "seeds": seeds, "learn_steps": learn_steps,
                "test_steps": test_steps, "baselines": baselines, "changing_goals": changing_goals,
                "held_out_goals_per_seed": test_goals, "wheel_biases": list(wheel_biases), "moved_goal": moved_goal,
                "changing_arenas": sorted({t.arena for t in tasks if t.protocol == "changing"}),
                "control_period_s": CONTROL_PERIOD, **conditions.settings()}
    result = {"settings": settings, "rows": summarise(legs), "records": legs,
              "goal_dependence": [r for r in records if "protocol" not in r], "seconds": time.monotonic() - t0}
    if moved_goal:
        result["moved"] = moved_rows(legs)
    if curves:
        result["curve"] = {"settings": curve_settings(curve_list, first), "rows": curve_rows(points),
                           "records": points}
        result["shared"] = len(shared)
    return result


def _run_any(task) -> list[dict]:
    if isinstance(task, Task):
        return run_task(task)
    return run_curve_task(task) if isinstance(task, CurveTask) else run_goal_dependence(task)


def parse_biases(text: str) -> list[float]:
    try:
        values = [float(v) / 100.0 for v in split(text)]
    except ValueError:
        raise click.BadParameter(f"percentages separated by commas, e.g. 0,1,2; got {text!r}",
                                 param_hint="--wheel-bias") from None
    if not values or any(not 0.0 <= v < 0.5 for v in values):
        raise click.BadParameter("each bias is a percentage in [0, 50)", param_hint="--wheel-bias")
    return values


@click.command("bench")
@click.option("--arenas", default=None, help="comma-separated arena names or files "
              f"[default: {','.join(DEFAULT_ARENAS)}; with --curve: the curve's arenas]")
@click.option("--configs", default=None, help="comma-separated SOM-Q configurations, NAME@0 for no learning "
              f"[default: those of {','.join(WANTED_CONFIGS)} that exist, and graph@0]")
@click.option("--seeds", default=50, show_default=True, type=click.IntRange(1), help="seeds per arena and policy")
@click.option("--learn-steps", default=1000, show_default=True, type=click.IntRange(0))
@click.option("--test-steps", default=300, show_default=True, type=click.IntRange(1))
@click.option("--wheel-bias", "wheel_bias", default=f"{100 * BENCH_WHEEL_BIAS:g}", show_default=True,
              help="per-wheel scale error (SD, percent, drawn per seed); several: 0,1,2")
@click.option("--wall-lines/--no-wall-lines", default=True, show_default=True,
              help="the odometry corrects its pose from the walls the side IR follows (as the odometry service does)")
@click.option("--wheel-calibration/--no-wheel-calibration", default=BENCH_WHEEL_CALIBRATION, show_default=True,
              help="with the wall lines, the odometry also estimates each wheel's scale error from them (docs/algorithm.md 10.6)")
@click.option("--stop-tolerance", default=0.0, show_default=True, type=click.FloatRange(0.0, TOLERANCE_RANGE[1]),
              help="[m] the tolerance the test goal is requested with, where the robot's own stop counts it reached "
              "(the 'stopped' column; success is always the arena's circle); 0: the arena's goal tolerance")
@click.option("--baselines/--no-baselines", default=True, show_default=True)
@click.option("--changing-goals/--no-changing-goals", default=True, show_default=True)
@click.option("--goal-dependence/--no-goal-dependence", default=True, show_default=True,
              help="learn each seed for two goals and compare the maps")
@click.option("--changing-arenas", default=None,
              help="arenas of the changing-goals protocol [default: --arenas without the trap arenas]")
@click.option("--moved-goal/--no-moved-goal", default=False, show_default=True,
              help="learn somq and its ablations for another goal too, tested on the arena's goal: what the learning "
              "goal is worth to each (docs/algorithm.md 10.5; about a fifth more time)")
@click.option("--goals-per-seed", default=2, show_default=True, type=click.IntRange(1),
              help="changing goals: held-out goals tested per seed")
@click.option("--curve", is_flag=True, help="learning curves instead: success and SPL against learning steps")
@click.option("--curves/--no-curves", default=True, show_default=True,
              help="the bench with its learning curves (those of --curve, on the curve's arenas among --arenas): "
              "their runs at --learn-steps are the bench's fixed-goal runs, made once")
@click.option("--jobs", default=2, show_default=True, type=click.IntRange(1), help="worker processes")
@click.option("--json", "json_out", default=None, help="write results as JSON to FILE ('-' = stdout)")
@click.option("--plot", "plot_dir", default=None, type=click.Path(file_okay=False), help="write figures to DIR")
@click.option("--progress/--no-progress", default=True, show_default=True)
@click.option("--quick", is_flag=True, help="smoke run: 2 seeds, 200 learning and 100 test steps")
def command(arenas, configs, seeds, learn_steps, test_steps, wheel_bias, wall_lines, wheel_calibration, stop_tolerance,
            baselines, changing_goals, goal_dependence, changing_arenas, moved_goal, goals_per_seed, curve, curves, jobs, json_out,
            plot_dir, progress, quick):
    """Learning quality of SOM-Q against baselines: the service cores in-process (one step = one 0.1 s period)."""
    biases = parse_biases(wheel_bias)
    if 0.0 < stop_tolerance < TOLERANCE_RANGE[0]:
        raise click.BadParameter(f"0 (the arena's) or at least {TOLERANCE_RANGE[0]} m", param_hint="--stop-tolerance")
    if quick:
        seeds, learn_steps, test_steps = 2, 200, 100
    if moved_goal and (curve or learn_steps == 0):
        raise click.UsageError("--moved-goal compares learning for two goals: it needs learning steps and is no "
                               "part of --curve")
    conditions = Conditions(wheel_bias=biases[0], wall_lines=wall_lines, wheel_calibration=wheel_calibration,
                            stop_tolerance=stop_tolerance)
    if curve:
        from khepera.tools.bench.curve import curve_command
        return curve_command(arenas, configs, seeds, test_steps, conditions, jobs, json_out, plot_dir, progress, quick)
    config_names = check_configs(split(configs) if configs is not None else default_configs())
    arena_names = split(arenas) if arenas is not None else list(DEFAULT_ARENAS)
    result = bench(arena_names, config_names, seeds, learn_steps, test_steps, baselines, changing_goals, jobs,
                   progress, test_goals=goals_per_seed, wheel_biases=biases, goal_dependence=goal_dependence,
                   changing_arenas=split(changing_arenas) if changing_arenas is not None else None,
                   conditions=conditions, curves=curves, curve_budgets=QUICK_BUDGETS if quick else BUDGETS,
                   moved_goal=moved_goal)
    points = result.get("curve", {}).get("rows")
    if json_out != "-":
        click.echo(table(result["rows"]))
        for line in goal_lines(result["goal_dependence"]) + moved_lines(result.get("moved", [])):
            click.echo(line)
        if points:
            click.echo("\nlearning curves (fixed goal, the bench's seeds and test steps):")
            click.echo(curve_table(points))
        shared = f", {result['shared']} of them the curves' points" if points else ""
        click.echo(f"{len(result['records'])} legs{shared} in {result['seconds']:.0f} s", err=True)
    if json_out:
        write_json(result, json_out)
    if plot_dir:
        from khepera.tools.bench.plot import plot_bench
        for path in plot_bench(result, plot_dir):
            click.echo(f"wrote {path}", err=True)
        if points:
            title = curve_title(seeds, test_steps, conditions)  # the curves run at the first bias, the conditions' own
            click.echo(f"wrote {plot_curve(points, os.path.join(plot_dir, CURVE_PNG), title)}", err=True)


if __name__ == "__main__":  # pragma: no cover
    command(sys.argv[1:])
