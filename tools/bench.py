"""``khepera bench``: learning quality in-process (same learner and sim code, no zenoh).

Arenas x seeds x (SOM-Q configurations + baselines), the fixed-goal protocol
(learn N steps, test from the start for at most M steps) and the
changing-goals protocol (learn with random goals, test on held-out goals).
Runs are spread over worker processes (``spawn`` context). Output: a table on
stdout, ``--json`` (summary rows and every leg), ``--plot DIR``.
"""

from __future__ import annotations

import json
import multiprocessing
import sys
import time

import click

from .bench_runs import BASELINES, Task, run_task
from .bench_stats import summarise, table

DEFAULT_ARENAS = "paper,open,wall,maze"
DEFAULT_CONFIGS = "paper,graph"


def build_tasks(arenas, configs, seeds, learn_steps, test_steps, baselines=True, changing_goals=True,
                variants=None, test_goals=2) -> list[Task]:
    """Every run of a bench; ``variants`` maps extra policy names to SomQConfig (ablations)."""
    variants = variants or {}
    policies = list(configs) + list(variants) + (list(BASELINES) if baselines else [])
    tasks = []
    for arena in arenas:
        for policy in policies:
            for seed in range(seeds):
                tasks.append(Task("fixed", arena, policy, seed, learn_steps, test_steps, variants.get(policy)))
    if changing_goals:
        for arena in arenas:
            for policy in list(configs) + list(variants) + (["tabq"] if baselines else []):
                for seed in range(seeds):
                    tasks.append(Task("changing", arena, policy, seed, learn_steps, test_steps,
                                      variants.get(policy), test_goals))
    return tasks


def run_tasks(tasks: list[Task], jobs: int = 2, progress: bool = True) -> list[dict]:
    """Run tasks (in ``jobs`` spawned processes when > 1); returns every leg's record."""
    records, t0 = [], time.monotonic()
    order = sorted(range(len(tasks)), key=lambda i: tasks[i].arena != "maze")  # long ones first
    ordered = [tasks[i] for i in order]

    def report(done):
        if progress:
            el = time.monotonic() - t0
            eta = el / done * (len(tasks) - done) if done else 0.0
            click.echo(f"\rbench: {done}/{len(tasks)} runs, {el:.0f} s elapsed, ~{eta:.0f} s left ",
                       err=True, nl=False)

    if jobs <= 1:
        for i, task in enumerate(ordered):
            records.extend(run_task(task))
            report(i + 1)
    else:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(jobs) as pool:
            for i, legs in enumerate(pool.imap_unordered(run_task, ordered, chunksize=2)):
                records.extend(legs)
                report(i + 1)
    if progress:
        click.echo("", err=True)
    return records


def bench(arenas, configs, seeds=50, learn_steps=1000, test_steps=300, baselines=True, changing_goals=True,
          jobs=2, progress=True, variants=None, test_goals=2) -> dict:
    """Run a whole bench; returns {"settings", "rows" (summary), "records" (legs), "seconds"}."""
    t0 = time.monotonic()
    tasks = build_tasks(arenas, configs, seeds, learn_steps, test_steps, baselines, changing_goals, variants,
                        test_goals)
    records = run_tasks(tasks, jobs, progress)
    settings = {"arenas": list(arenas), "configs": list(configs), "seeds": seeds, "learn_steps": learn_steps,
                "test_steps": test_steps, "baselines": baselines, "changing_goals": changing_goals,
                "held_out_goals_per_seed": test_goals,
                "control_period_s": 0.1}
    return {"settings": settings, "rows": summarise(records), "records": records,
            "seconds": time.monotonic() - t0}


def _split(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


@click.command("bench")
@click.option("--arenas", default=DEFAULT_ARENAS, show_default=True, help="comma-separated arena names or files")
@click.option("--configs", default=DEFAULT_CONFIGS, show_default=True, help="comma-separated SOM-Q configurations")
@click.option("--seeds", default=50, show_default=True, type=click.IntRange(1), help="seeds per arena and policy")
@click.option("--learn-steps", default=1000, show_default=True, type=click.IntRange(0))
@click.option("--test-steps", default=300, show_default=True, type=click.IntRange(1))
@click.option("--baselines/--no-baselines", default=True, show_default=True)
@click.option("--changing-goals/--no-changing-goals", default=True, show_default=True)
@click.option("--goals-per-seed", default=2, show_default=True, type=click.IntRange(1),
              help="changing goals: held-out goals tested per seed")
@click.option("--jobs", default=2, show_default=True, type=click.IntRange(1), help="worker processes")
@click.option("--json", "json_out", default=None, help="write results as JSON to FILE ('-' = stdout)")
@click.option("--plot", "plot_dir", default=None, type=click.Path(file_okay=False), help="write figures to DIR")
@click.option("--quick", is_flag=True, help="smoke run: 2 seeds, 200 learning and 100 test steps")
def command(arenas, configs, seeds, learn_steps, test_steps, baselines, changing_goals, goals_per_seed, jobs,
            json_out, plot_dir, quick):
    """Learning quality of SOM-Q against baselines, in-process (one step = one 0.1 s control period)."""
    from khepera.services.somq import CONFIGS
    config_names = _split(configs)
    unknown = [c for c in config_names if c not in CONFIGS]
    if unknown:
        raise click.BadParameter(f"unknown configuration(s) {unknown}; known: {sorted(CONFIGS)}",
                                 param_hint="--configs")
    if quick:
        seeds, learn_steps, test_steps = 2, 200, 100
    result = bench(_split(arenas), config_names, seeds, learn_steps, test_steps, baselines, changing_goals, jobs,
                   test_goals=goals_per_seed)
    if json_out != "-":
        click.echo(table(result["rows"]))
        click.echo(f"{len(result['records'])} legs in {result['seconds']:.0f} s", err=True)
    if json_out:
        text = json.dumps(result, indent=1)
        if json_out == "-":
            click.echo(text)
        else:
            with open(json_out, "w") as f:
                f.write(text)
    if plot_dir:
        from .bench_plot import plot_bench
        for path in plot_bench(result, plot_dir):
            click.echo(f"wrote {path}", err=True)


if __name__ == "__main__":  # pragma: no cover
    command(sys.argv[1:])
