"""The fleet's table and plot for docs/perf.md, from ``khepera perf --only fleet --json FILE``.

``python -m khepera.tools.fleet.report FILE [PNG]`` prints one markdown table
per setup (shape, hosts, cores) and, with PNG, plots the minimum rate per robot
and the p95 sensor-to-command latency against N, one line per setup.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict

METRICS = ("rate", "p95", "gaps", "recorded_gaps", "cpu", "rss")
HEAD = "| N | rate per robot, min [Hz] | sensor→cmd p95 [ms] | seq gaps (monitor / recording) | CPU per robot [%] | RSS per robot [MB] |"


def setups(rows: list[dict]) -> dict[tuple, dict[int, dict[str, float]]]:
    """(shape, hosts, cores) -> N -> metric -> value, from the rows that carry them."""
    out: dict[tuple, dict[int, dict[str, float]]] = defaultdict(lambda: defaultdict(dict))
    for r in rows:
        if r.get("metric") in METRICS:
            out[(r["shape"], r["hosts"], r["cores"])][r["robots"]][r["metric"]] = r["value"]
    return {k: dict(sorted(v.items())) for k, v in out.items()}


def label(setup: tuple) -> str:
    shape, hosts, cores = setup
    return f"{shape}, {hosts} host{'s' if hosts > 1 else ''}, {cores} core{'s' if cores > 1 else ''}"


def _cell(values: dict[str, float], metric: str, fmt: str) -> str:
    v = values.get(metric)
    return "–" if v is None else format(v, fmt)


def table(rows: list[dict]) -> str:
    parts = []
    for setup, sizes in setups(rows).items():
        lines = [f"**{label(setup)}**", "", HEAD, "|---|---|---|---|---|---|"]
        for n, v in sizes.items():
            lines.append(f"| {n} | {_cell(v, 'rate', '.2f')} | {_cell(v, 'p95', '.1f')} | "
                         f"{_cell(v, 'gaps', '.0f')} / {_cell(v, 'recorded_gaps', '.0f')} | "
                         f"{_cell(v, 'cpu', '.1f')} | {_cell(v, 'rss', '.0f')} |")
        parts.append("\n".join(lines))
    knees = [f"| {r['figure']} | {r['value']:g} | {'–' if r.get('baseline') is None else r['baseline']} | "
             f"{r.get('note', '')} |"
             for r in rows if r.get("metric") in ("knee", "core_gain") or "skipped" in r.get("note", "")]
    if knees:
        parts.append("\n".join(["| figure | value | baseline | note |", "|---|---|---|---|", *knees]))
    return "\n\n".join(parts)


def plot(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_rate, ax_lat) = plt.subplots(1, 2, figsize=(10, 4))
    for setup, sizes in setups(rows).items():
        ns = list(sizes)
        ax_rate.plot(ns, [sizes[n].get("rate", float("nan")) for n in ns], "o-", label=label(setup))
        ax_lat.plot(ns, [sizes[n].get("p95", float("nan")) for n in ns], "o-", label=label(setup))
    ax_rate.axhline(9.5, color="grey", ls=":", lw=1)
    ax_lat.axhline(100.0, color="grey", ls=":", lw=1)
    for ax, ylabel in ((ax_rate, "rate per robot, min [Hz] (asked 10)"), (ax_lat, "sensor→cmd p95 [ms]")):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("robots N")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    ax_lat.set_yscale("log")
    ax_rate.legend(fontsize=7)
    fig.suptitle("A fleet on one zenoh network, each robot at 10 Hz (dotted: the knee's limits)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    with open(sys.argv[1]) as f:
        data = json.load(f)
    print(table(data))
    if len(sys.argv) > 2:
        plot(data, sys.argv[2])
