"""``khepera plot map.npz``: a learner's saved map as a PNG.

The neurons at their positions coloured by utility (a colour bar), the learned
links as thin lines, the route from the start towards the goal where the
configuration plans one (the live view's ``learner_map.map_message``: its
route planner, on copies), the arena behind. The TD learner (``somq``) plans
no route over its map: its neurons are coloured by Wq (its best tried action's
utility) and no route is drawn (a rollout of its mean-segment motion model
knows no walls and crossed them). The map lives in the odometry
frame of the run's start; with an arena the picture is in the arena frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from khepera.protocol import LearnerMap

from khepera.tools.record.plots import _draw_arena, _plt, _save, to_arena


def map_goal(somq: Any) -> tuple[float, float] | None:
    """The goal the map was learned for [m, odometry frame]: the median goal weight of the active neurons."""
    from khepera.services.somq.map import G

    if not somq.active.any():
        return None
    g = somq.metres(somq.weights[somq.active][:, G])
    return float(np.median(g[:, 0])), float(np.median(g[:, 1]))


def nearest_neuron(somq: Any, xy: tuple[float, float]) -> int:
    """The active neuron whose position is nearest ``xy`` [m] (-1 in an empty map)."""
    from khepera.services.somq.map import P

    active = np.flatnonzero(somq.active)
    if not active.size:
        return -1
    d = np.hypot(*(somq.metres(somq.weights[active][:, P]) - np.asarray(xy)).T)
    return int(active[int(np.argmin(d))])


def utility_of(msg: LearnerMap) -> tuple[np.ndarray, str]:
    """(utility of each listed neuron, its name): planned to the goal where the map message has it, else the
    stored Wq (for the TD learner: its best tried action's utility)."""
    if msg.value:
        return np.asarray(msg.value, dtype=float), "planned utility to the goal"
    return np.asarray(msg.q, dtype=float), "utility Wq"


def map_view(somq: Any, arena: Any = None) -> tuple[LearnerMap, tuple[float, float] | None, np.ndarray]:
    """(the map message from the start towards the goal, the goal [m, odometry frame], the route (K, 2) [m]).

    With an arena the goal is the arena's, in the frame of its start; without, the one the map holds. The
    route is the configuration's planner's (``learner_map``), empty for configurations without one."""
    from khepera.services.learner_map import map_message
    from khepera.tools.bench.episode import to_frame

    goal = tuple(to_frame(arena.start, arena.goal)) if arena is not None else map_goal(somq)
    start = nearest_neuron(somq, (0.0, 0.0))
    msg = map_message(somq, stamp=0.0, phase="test", step=0, winner=start, goal=goal)
    route = np.column_stack([msg.x, msg.y])[list(msg.route)] if msg.route else np.zeros((0, 2))
    if len(route) and goal is not None:
        route = np.vstack([route, goal])
    return msg, goal, route


def map_figure(somq: Any, *, arena: Any = None, title: str = "") -> Any:
    """The figure of a loaded map (``SomQ.load``); ``arena`` puts it in the arena frame, walls behind."""
    from matplotlib.collections import LineCollection

    plt = _plt()
    msg, goal, route = map_view(somq, arena)
    frame = (lambda xy: to_arena(np.asarray(xy, dtype=float).reshape(-1, 2), arena.start)) if arena is not None \
        else (lambda xy: np.asarray(xy, dtype=float).reshape(-1, 2))
    pos = frame(np.column_stack([msg.x, msg.y]))
    utility, utility_name = utility_of(msg)
    fig, ax = plt.subplots(figsize=(7.4, 6.6))
    if arena is not None:
        _draw_arena(ax, arena)
    else:
        xmin, ymin, xmax, ymax = msg.bounds
        ax.add_patch(plt.Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, fill=False, ls=":", color="0.5",
                                   label="map bounds"))
        ax.set_xlim(xmin, xmax)
        ax.set_ylim(ymin, ymax)
    if msg.link_from:
        segs = np.stack([pos[list(msg.link_from)], pos[list(msg.link_to)]], axis=1)
        ax.add_collection(LineCollection(segs, colors="0.35", linewidths=0.6, alpha=0.6, zorder=3, label="links"))
    dots = ax.scatter(pos[:, 0], pos[:, 1], c=utility, cmap="viridis", s=36, edgecolors="black", linewidths=0.4,
                      zorder=4, label=f"neurons ({len(pos)})")
    fig.colorbar(dots, ax=ax, label=utility_name, shrink=0.85)
    if len(route):
        route = frame(route)
        ax.plot(route[:, 0], route[:, 1], "-", color="tab:red", lw=2.2, zorder=5, label="route from the start")
    start = frame((0.0, 0.0))[0]
    ax.plot(*start, "o", ms=9, color="tab:green", mec="black", zorder=6, label="start")
    if goal is not None:
        ax.plot(*frame(goal)[0], "*", ms=16, color="gold", mec="black", zorder=6, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]" + ("" if arena is not None else " (odometry frame)"))
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"Learned map — {somq.config.name}"
                 + (f", arena {arena.name}" if getattr(arena, "name", "") else ""))
    ax.grid(alpha=0.25)
    ax.legend(fontsize=8, loc="best", framealpha=0.85)
    return fig


def plot_map(path: str, out: str, arena: Any = None) -> str:
    """Load the map file ``path`` (``MapFileError`` if it is not one) and write its PNG to ``out``."""
    from khepera.services.somq.map import SomQ

    return _save(map_figure(SomQ.load(path), arena=arena), out)
