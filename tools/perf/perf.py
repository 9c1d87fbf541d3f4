"""``khepera perf``: the speed figures of EVALUATION.md, each against a baseline measured in the same run."""

from __future__ import annotations

import importlib
import json
import sys
from collections.abc import Callable

import click

# section -> (module, function, what it measures); each returns rows {figure, value, baseline, unit, note}
SECTIONS: dict[str, tuple[str, str, str]] = {
    "bus": ("khepera.tools.perf.bus", "measure", "codec + validation + session layer vs raw zenoh bytes"),
    "loop": ("khepera.tools.perf.loop", "measure", "full control loop through separate processes"),
    "learner": ("khepera.tools.perf.learner", "measure", "learner step vs MiniSom winner + update"),
    "sim": ("khepera.tools.perf.sim_rtf", "measure", "simulator real-time factor, headless"),
    "recorder": ("khepera.tools.perf.record", "measure", "recorder messages per second with zero gaps"),
    "fleet": ("khepera.tools.perf.fleet", "measure", "N robots at 10 Hz on one router: rate, latency, gaps, CPU"),
}


def _load(section: str) -> Callable[..., list[dict]]:
    module, fn, _ = SECTIONS[section]
    return getattr(importlib.import_module(module), fn)


def format_rows(rows: list[dict]) -> str:
    head = f"{'section':<9} {'figure':<34} {'value':>12} {'baseline':>12} {'ratio':>8}  unit    note"
    lines = [head, "-" * len(head)]
    for r in rows:
        base = r.get("baseline")
        ratio = r["value"] / base if base else float("nan")
        base_s = f"{base:12.4g}" if base is not None else f"{'-':>12}"
        lines.append(f"{r['section']:<9} {r['figure']:<34} {r['value']:12.4g} {base_s} {ratio:8.3g}  "
                     f"{r['unit']:<7} {r.get('note', '')}")
    return "\n".join(lines)


@click.command("perf")
@click.option("--only", type=click.Choice(list(SECTIONS)), multiple=True, help="Run only these sections.")
@click.option("--quick", is_flag=True, help="Fewer samples (a smoke run).")
@click.option("--json", "json_out", type=click.Path(dir_okay=False, allow_dash=True), default=None,
              help="Also write the rows as JSON (- for stdout).")
def command(only: tuple[str, ...], quick: bool, json_out: str | None) -> None:
    """Measure speed; every figure is a ratio to a baseline of the same run (shared machines drift)."""
    rows: list[dict] = []
    for section in only or SECTIONS:
        click.echo(f"perf: {section}: {SECTIONS[section][2]} ...", err=True)
        try:
            fn = _load(section)
            out = fn(quick=quick)
        except ImportError as exc:
            click.echo(f"perf: {section} skipped: {exc}", err=True)
            continue
        rows += [{"section": section, **r} for r in out]
    click.echo(format_rows(rows))
    if json_out:
        text = json.dumps(rows, indent=2)
        if json_out == "-":
            sys.stdout.write(text + "\n")
        else:
            with open(json_out, "w") as f:
                f.write(text + "\n")
