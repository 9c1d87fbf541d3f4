"""Running bench tasks (in spawned worker processes), and the argument helpers ``bench`` and its learning
curves share."""

from __future__ import annotations

import json
import logging
import multiprocessing

import click

from khepera.tools.bench.progress import Progress
from khepera.tools.bench.runs import UNTRAINED, base_name, run_task


def _quiet_services() -> None:
    """Workers: the cores' info lines (phase switches) would flood the terminal."""
    logging.getLogger("khepera.services").setLevel(logging.WARNING)


def run_tasks(tasks: list, jobs: int = 2, progress: bool = True, fn=run_task, label: str = "bench") -> list:
    """``fn(task)`` for every task (in ``jobs`` spawned processes when > 1); the lists they return, joined."""
    records = []
    order = sorted(tasks, key=lambda t: -getattr(t, "learn_steps", 0))  # long runs first
    bar = Progress(len(tasks), label, enabled=progress)
    _quiet_services()
    try:
        if jobs <= 1:
            for task in order:
                records.extend(fn(task))
                bar.update()
        else:
            ctx = multiprocessing.get_context("spawn")
            with ctx.Pool(jobs, initializer=_quiet_services) as pool:
                for legs in pool.imap_unordered(fn, order, chunksize=2):
                    records.extend(legs)
                    bar.update()
    finally:
        bar.close()
    return records


def split(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def check_configs(names: list[str]) -> list[str]:
    from khepera.services.somq.map import CONFIGS
    unknown = [c for c in names if base_name(c) not in CONFIGS]
    if unknown:
        raise click.BadParameter(f"unknown configuration(s) {unknown}; known: {sorted(CONFIGS)} "
                                 f"(each also as NAME{UNTRAINED}: tested with no learning)", param_hint="--configs")
    return names


def write_json(result: dict, json_out: str) -> None:
    text = json.dumps(result, indent=1)
    if json_out == "-":
        click.echo(text)
    else:
        with open(json_out, "w") as f:
            f.write(text)
