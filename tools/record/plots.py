"""``khepera plot``: the paper's Fig. 4, the trajectory, proximity and wheel commands as PNGs.

The ``plot_*`` functions take in-memory data (the demo and bench call them);
:func:`plot_recording` extracts that data from an MCAP recording. matplotlib
is imported lazily, with the Agg backend.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from khepera.protocol.errors import KheperaError
from khepera.protocol.keys import split

from khepera.tools.record.reader import load_messages, read_metadata

PHASE_COLOURS = {"learn": "tab:blue", "test": "tab:orange"}
DPI = 120
SENSOR_NAMES = ("0 left 90°", "1 left 45°", "2 front-left", "3 front-right", "4 right 45°", "5 right 90°",
                "6 back-right", "7 back-left")


class PlotError(KheperaError):
    """The plots cannot be written (e.g. the output directory is a file)."""


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _get(record: Any, name: str, default: Any = None) -> Any:
    return record.get(name, default) if isinstance(record, Mapping) else getattr(record, name, default)


def _save(fig: Any, path: str) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    _plt().close(fig)
    return path


def split_runs(steps: Sequence[Any]) -> list[list[Any]]:
    """Cut a stream of learner steps into runs: a new run where the phase changes or ``step`` goes back."""
    runs: list[list[Any]] = []
    for s in steps:
        if not runs or _get(s, "phase") != _get(runs[-1][-1], "phase") or _get(s, "step") < _get(runs[-1][-1], "step"):
            runs.append([])
        runs[-1].append(s)
    return runs


def _as_runs(data: Any) -> dict[str, list[Any]]:
    """One run (a sequence of step records) or several ({label: records}) as {label: records}."""
    if isinstance(data, Mapping):
        return {str(k): list(v) for k, v in data.items() if len(v)}
    return {"": list(data)} if data is not None and len(data) else {}


ROLL = 50  # [steps] the rolling mean of Fig. 4 (the raw return is a ±1 square wave at 1000 steps)


def rolling_mean(y: Sequence[float], window: int) -> np.ndarray:
    """Trailing mean over the last ``window`` values (fewer at the start), same length as ``y``."""
    y = np.asarray(y, dtype=float)
    if not len(y):
        return y
    c = np.cumsum(np.r_[0.0, y])
    i = np.arange(1, len(y) + 1)
    lo = np.maximum(i - max(1, int(window)), 0)
    return (c[i] - c[lo]) / (i - lo)


def plot_fig4(steps_learn: Any, steps_test: Any, path: str, *, title: str = "") -> str:
    """Fig. 4: discounted cumulative reward over steps, (a) learning and (b) test phase.

    Each argument is one run (records with ``step`` and ``discounted_return``: dicts or
    LearnerStep) or ``{label: records}`` for several runs. In (a) the raw curve is faint and
    its rolling mean over ROLL steps bold; (b), a short run the mean would only blur, is drawn raw.
    """
    return _save(fig4_figure(steps_learn, steps_test, title=title), path)


def fig4_figure(steps_learn: Any, steps_test: Any, *, title: str = "") -> Any:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    panels = (("(a) learning phase", steps_learn, "learn"), ("(b) test phase", steps_test, "test"))
    for ax, (name, data, phase) in zip(axes, panels):
        runs = _as_runs(data)
        colours = plt.get_cmap("tab10").colors
        for i, (label, run) in enumerate(runs.items()):
            x = [_get(s, "step") for s in run]
            y = [_get(s, "discounted_return") for s in run]
            colour = PHASE_COLOURS[phase] if len(runs) == 1 else colours[i % 10]
            if phase == "test":
                ax.plot(x, y, lw=1.6, color=colour, label=label or None)
                continue
            ax.plot(x, y, lw=0.8, color=colour, alpha=0.3, label="raw" if i == 0 else None)
            ax.plot(x, rolling_mean(y, ROLL), lw=2.2, color=colour,
                    label=f"{label + ': ' if label else ''}mean of the last {ROLL} steps")
        if ax.get_legend_handles_labels()[1]:
            ax.legend(fontsize=8, loc="best")
        if not runs:
            ax.text(0.5, 0.5, "no steps recorded", ha="center", va="center", transform=ax.transAxes, color="grey")
        ax.axhline(0.0, color="black", lw=0.6, alpha=0.5)
        ax.set_title(name)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("discounted cumulative reward")
    fig.suptitle(title or "Discounted cumulative reward over time")
    return fig


def to_arena(odometry: np.ndarray, origin: Sequence[float]) -> np.ndarray:
    """Odometry (N, 2+) [m, rad] into the arena frame, given the arena pose (x0, y0, t0) of its origin."""
    x0, y0, t0 = origin
    c, s = math.cos(t0), math.sin(t0)
    x, y = odometry[:, 0], odometry[:, 1]
    return np.column_stack([x0 + c * x - s * y, y0 + s * x + c * y])


def _draw_arena(ax: Any, arena: Any) -> None:
    for poly in getattr(arena, "polygons", ()) or ():
        ax.fill(poly[:, 0], poly[:, 1], color="0.8", zorder=1)
    segs = np.asarray(arena.segments)
    ax.plot(segs[:, [0, 2]].T, segs[:, [1, 3]].T, color="0.25", lw=2, solid_capstyle="round", zorder=2)
    xmin, ymin, xmax, ymax = arena.bounds
    pad = 0.03 * max(xmax - xmin, ymax - ymin)
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)


JUMP = 0.02  # [m] a larger step between two poses is a reset (teleport), not motion: the line breaks there


def break_jumps(xy: np.ndarray, phases: Sequence[str] | None = None) -> tuple[np.ndarray, Sequence[str] | None]:
    """``xy`` with a NaN row before every jump longer than JUMP (and ``phases`` kept aligned)."""
    xy = np.asarray(xy, dtype=float)
    jumps = np.flatnonzero(np.hypot(*np.diff(xy, axis=0).T) > JUMP) + 1 if len(xy) > 1 else np.array([], int)
    if not len(jumps):
        return xy, phases
    xy = np.insert(xy, jumps, np.nan, axis=0)
    if phases is not None:
        phases = list(np.insert(np.asarray(phases, dtype=object), jumps, np.asarray(phases, dtype=object)[jumps]))
    return xy, phases


def _phase_line(ax: Any, xy: np.ndarray, phases: Sequence[str] | None, style: dict, label: str) -> None:
    """A path drawn in runs of one phase colour; ``phases`` None draws it in one colour."""
    xy, phases = break_jumps(xy, phases)
    if phases is None:
        ax.plot(xy[:, 0], xy[:, 1], label=label, **style)
        return
    phases = np.asarray(phases)
    cuts = np.flatnonzero(phases[1:] != phases[:-1]) + 1
    seen = set()
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(xy)]):
        ph = str(phases[lo])
        name = f"{label} ({ph})" if ph not in seen else None
        seen.add(ph)
        ax.plot(xy[lo:hi + 1, 0], xy[lo:hi + 1, 1], color=PHASE_COLOURS.get(ph, "grey"), label=name, **style)


def plot_trajectory(path: str, *, arena: Any = None, truth: np.ndarray | None = None,
                    odometry: np.ndarray | None = None, goals: Sequence[Sequence[float]] = (),
                    truth_phase: Sequence[str] | None = None, odometry_phase: Sequence[str] | None = None,
                    start: Sequence[float] | None = None, title: str = "Trajectory") -> str:
    """The arena, ground truth (solid) and odometry (dashed) paths, all (N, 2) in the arena frame [m]."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.6, 6.6))
    if arena is not None:
        _draw_arena(ax, arena)
        start = start if start is not None else arena.start
        goals = list(goals) or [arena.goal]
    if truth is not None and len(truth):
        _phase_line(ax, np.asarray(truth), truth_phase, {"lw": 1.5, "zorder": 4}, "ground truth")
    if odometry is not None and len(odometry):
        style = {"lw": 1.3, "zorder": 3}
        if truth is not None and len(truth):  # dashed in one colour under the ground truth
            style.update(color="tab:green", ls="--", lw=1.0, alpha=0.85)
            odometry_phase = None
        _phase_line(ax, np.asarray(odometry), odometry_phase, style, "odometry")
    if start is not None:
        ax.plot(*start[:2], "o", ms=9, color="tab:green", mec="black", zorder=5, label="start")
        if len(start) > 2:
            arrow = 0.1 * (arena.size[0] if arena is not None else 0.3)  # [m]
            ax.annotate("", xy=(start[0] + arrow * math.cos(start[2]), start[1] + arrow * math.sin(start[2])),
                        xytext=start[:2], arrowprops={"arrowstyle": "->", "lw": 1.5}, zorder=5)
    for i, g in enumerate(goals):
        ax.plot(g[0], g[1], "*", ms=16, color="gold", mec="black", zorder=6, label="goal" if i == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title + (f" — arena {arena.name}" if getattr(arena, "name", "") else ""))
    ax.grid(alpha=0.25)
    ax.legend(fontsize=8, loc="best", framealpha=0.85)
    return _save(fig, path)


PHASE_NAMES = {"learn": "learning phase", "test": "test phase"}


def step_axis(steps: Sequence[Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, phase, cut) of learner steps in recording order: x counts the steps (test follows learning),
    ``cut[i]`` is true where a line must break before step i (the phase changed or ``step`` is not consecutive)."""
    x = np.arange(len(steps), dtype=float)
    phases = np.array([str(_get(s, "phase")) for s in steps], dtype=object)
    numbers = np.array([_get(s, "step") for s in steps], dtype=float)
    cut = np.zeros(len(steps), dtype=bool)
    if len(steps) > 1:
        cut[1:] = (phases[1:] != phases[:-1]) | (np.diff(numbers) != 1)
    return x, phases, cut


def broken(x: np.ndarray, y: np.ndarray, cut: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``x``, ``y`` with a NaN point before every cut, so no line is drawn across it."""
    at = np.flatnonzero(np.asarray(cut, dtype=bool))
    return (np.insert(np.asarray(x, dtype=float), at, np.nan),
            np.insert(np.asarray(y, dtype=float), at, np.nan, axis=0))


def runs_of(flags: np.ndarray) -> list[tuple[int, int]]:
    """[lo, hi) index ranges where ``flags`` is true."""
    edges = np.flatnonzero(np.diff(np.r_[0, np.asarray(flags, dtype=bool).astype(int), 0]))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def phase_spans(phases: np.ndarray, cut: np.ndarray) -> list[tuple[str, int, int]]:
    """(phase, lo, hi) of the stretches of consecutive steps of one phase."""
    bounds = np.r_[0, np.flatnonzero(cut), len(phases)] if len(phases) else np.array([0])
    return [(str(phases[lo]), int(lo), int(hi)) for lo, hi in zip(bounds[:-1], bounds[1:]) if hi > lo]


def _shade_phases(ax: Any, x: np.ndarray, phases: np.ndarray, cut: np.ndarray) -> None:
    seen: set[str] = set()
    for ph, lo, hi in phase_spans(phases, cut):
        if not ph:
            continue
        label = PHASE_NAMES.get(ph, ph) if ph not in seen else None
        seen.add(ph)
        ax.axvspan(x[lo] - 0.5, x[hi - 1] + 0.5, color=PHASE_COLOURS.get(ph, "0.9"), alpha=0.13, lw=0,
                   label=label, zorder=0)


def per_step(sample_t: np.ndarray, step_t: np.ndarray) -> np.ndarray:
    """Index of the sample each step goes with: the last one received at or before it (the learner reads
    the proximity, then sends the wheel command, then the step), the first one for a step before any sample."""
    idx = np.searchsorted(np.asarray(sample_t, dtype=float), np.asarray(step_t, dtype=float), side="right") - 1
    return np.clip(idx, 0, len(sample_t) - 1)


def _pseudo_steps(n: int) -> list[dict[str, Any]]:
    """Sample numbers standing in for learner steps in a recording without any (one stretch, no phase)."""
    return [{"phase": "", "step": i, "avoiding": False} for i in range(n)]


def plot_proximity(path: str, steps: Sequence[Any], values: np.ndarray, *,
                   title: str = "IR proximity sensors") -> str:
    """The 8 IR readings (one row per learner step) against the step, learning and test shaded."""
    return _save(proximity_figure(steps, values, title=title), path)


def proximity_figure(steps: Sequence[Any], values: np.ndarray, *, title: str = "IR proximity sensors") -> Any:
    plt = _plt()
    values = np.asarray(values, dtype=float).reshape(len(steps), -1)
    x, phases, cut = step_axis(steps)
    n = values.shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(11, 1.0 * n + 1.4), sharex=True, squeeze=False)
    colours = plt.get_cmap("tab10").colors
    for i, ax in enumerate(axes[:, 0]):
        _shade_phases(ax, x, phases, cut)
        bx, by = broken(x, values[:, i], cut)
        ax.fill_between(bx, by, color=colours[i % 10], alpha=0.35, lw=0)
        ax.plot(bx, by, lw=0.8, color=colours[i % 10])
        ax.set_ylim(0, 1023)
        ax.set_yticks([0, 500, 1000])
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        name = SENSOR_NAMES[i] if i < len(SENSOR_NAMES) else str(i)
        ax.text(1.005, 0.5, name, transform=ax.transAxes, va="center", fontsize=8)
    if any(ph for ph in phases):
        axes[0, 0].legend(fontsize=7, loc="upper right", ncol=2, framealpha=0.85)
    axes[-1, 0].set_xlabel("step (learning, then test)")
    fig.supylabel("proximity [Khepera IR units]", fontsize=9)
    fig.suptitle(title)
    return fig


def plot_wheels(path: str, steps: Sequence[Any], left: np.ndarray, right: np.ndarray, *,
                title: str = "Wheel commands") -> str:
    """Left/right wheel commands (one per learner step) against the step; learning and test shaded,
    the steps where obstacle avoidance took over (``avoiding``) banded."""
    return _save(wheels_figure(steps, left, right, title=title), path)


def wheels_figure(steps: Sequence[Any], left: np.ndarray, right: np.ndarray, *, title: str = "Wheel commands") -> Any:
    plt = _plt()
    x, phases, cut = step_axis(steps)
    fig, ax = plt.subplots(figsize=(11, 4))
    _shade_phases(ax, x, phases, cut)
    avoiding = np.array([bool(_get(s, "avoiding")) for s in steps])
    for i, (lo, hi) in enumerate(runs_of(avoiding)):
        ax.axvspan(x[lo] - 0.5, x[hi - 1] + 0.5, color="0.45", alpha=0.3, lw=0,
                   label="obstacle avoidance" if i == 0 else None, zorder=1)
    for wheel, colour, alpha in ((left, "tab:blue", 1.0), (right, "tab:red", 0.85)):
        bx, by = broken(x, wheel, cut)
        ax.step(bx, by, where="mid", lw=1.1, color=colour, alpha=alpha,
                label="left" if wheel is left else "right", zorder=3)
    ax.axhline(0.0, color="black", lw=0.6, alpha=0.5)
    ax.set_xlabel("step (learning, then test)")
    ax.set_ylabel("speed [pulses / 10 ms]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right", framealpha=0.85, ncol=2)
    return fig


def _by_suffix(messages: dict[str, list[dict[str, Any]]]) -> dict[str, list[dict[str, Any]]]:
    """Messages per key suffix (``odometry``, ``sim/pose``...), in receive order."""
    out: dict[str, list[dict[str, Any]]] = {}
    for key, msgs in messages.items():
        try:
            out.setdefault(split(key)[1], []).extend(msgs)
        except ValueError:
            continue
    return {k: sorted(v, key=lambda m: m["_log_time"]) for k, v in out.items()}


def _phases_at(times: np.ndarray, steps: list[dict[str, Any]]) -> np.ndarray | None:
    """The learner phase in force at each time (the last step before it), None without steps."""
    if not steps:
        return None
    step_t = np.array([s["_log_time"] for s in steps])
    phases = np.array([s["phase"] for s in steps])
    return phases[np.clip(np.searchsorted(step_t, times, side="right") - 1, 0, len(steps) - 1)]


def _resolve_arena(arena: Any, path: str, damage: Any = None) -> Any:
    if arena is not None and not isinstance(arena, str):
        return arena
    name = arena or read_metadata(path, damage).get("run", {}).get("arena", "")
    if not name:
        return None
    try:
        from khepera.sim.arena import load_arena

        return load_arena(name)
    except Exception:  # an arena file that moved or is malformed must not stop the other plots
        return None


def _odometry_origin(odo: list[dict[str, Any]], poses: list[dict[str, Any]], arena: Any) -> tuple[float, ...]:
    """Arena pose of the odometry origin: the sim pose nearest the first odometry, else the arena start."""
    if poses:
        t = odo[0]["_log_time"] if odo else poses[0]["_log_time"]
        p = min(poses, key=lambda q: abs(q["_log_time"] - t))
        return (p["x"], p["y"], p["theta"])
    return tuple(arena.start) if arena is not None else (0.0, 0.0, 0.0)


def _trajectory(by: dict[str, list[dict[str, Any]]], arena: Any, out: str) -> str | None:
    poses, odo, steps = by.get("sim/pose", []), by.get("odometry", []), by.get("learner/step", [])
    if not poses and not odo:
        return None
    origin = _odometry_origin(odo, poses, arena)
    truth = np.array([[p["x"], p["y"]] for p in poses]) if poses else None
    odom = to_arena(np.array([[o["x"], o["y"]] for o in odo]), origin) if odo else None
    goal_msgs = {g["id"]: (g["x"], g["y"]) for g in by.get("goal", [])}
    goals = to_arena(np.array(list(goal_msgs.values())), origin) if goal_msgs else ()
    return plot_trajectory(
        out, arena=arena, truth=truth, odometry=odom, goals=[tuple(g) for g in goals],
        truth_phase=_phases_at(np.array([p["_log_time"] for p in poses]), steps) if poses else None,
        odometry_phase=_phases_at(np.array([o["_log_time"] for o in odo]), steps) if odo else None,
        start=origin)


def plot_recording(path: str, out_dir: str, arena: Any = None, damage: Any = None) -> list[str]:
    """Fig. 4, trajectory, proximity and wheel PNGs of a recording (those it has data for).

    ``damage`` (a ``mcap_read.Damage``) collects what a damaged file did not let read.
    """
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as exc:
        raise PlotError(f"cannot create the output directory {out_dir}: {exc.strerror or exc}") from None
    by = _by_suffix(load_messages(path, damage=damage))
    arena = _resolve_arena(arena, path, damage)
    written = []
    steps = by.get("learner/step", [])
    if steps:
        runs = split_runs(steps)
        learn = {f"run {i + 1}": r for i, r in enumerate(r for r in runs if r[0]["phase"] == "learn")}
        test = {f"run {i + 1}": r for i, r in enumerate(r for r in runs if r[0]["phase"] == "test")}
        written.append(plot_fig4(learn, test, os.path.join(out_dir, "fig4_reward.png")))
    traj = _trajectory(by, arena, os.path.join(out_dir, "trajectory.png"))
    written += [traj] if traj else []
    for name, png, draw in (("sensors/proximity", "proximity.png", _proximity), ("cmd/wheels", "wheels.png", _wheels)):
        if by.get(name):
            written.append(draw(by[name], steps, os.path.join(out_dir, png)))
    return written


def _sampled(msgs: list[dict[str, Any]], steps: list[dict[str, Any]]) -> tuple[list[Any], list[dict[str, Any]]]:
    """(steps, the message of each step); without learner steps every message is its own step."""
    if not steps:
        return _pseudo_steps(len(msgs)), msgs
    at = per_step(np.array([m["_log_time"] for m in msgs]), np.array([s["_log_time"] for s in steps]))
    return steps, [msgs[i] for i in at]


def _proximity(msgs: list[dict[str, Any]], steps: list[dict[str, Any]], out: str) -> str:
    steps, msgs = _sampled(msgs, steps)
    return plot_proximity(out, steps, np.array([m["values"] for m in msgs]))


def _wheels(msgs: list[dict[str, Any]], steps: list[dict[str, Any]], out: str) -> str:
    steps, msgs = _sampled(msgs, steps)
    return plot_wheels(out, steps, np.array([m["left"] for m in msgs]), np.array([m["right"] for m in msgs]))
