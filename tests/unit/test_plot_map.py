"""``khepera plot map.npz``: what the map figure holds (neurons, utilities, links, route), from real map files."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from khepera.services.somq.map import G, P, Q, SomQ
from khepera.services.somq.config import CONFIGS
from khepera.tools.record.plot_map import map_figure, map_goal, nearest_neuron, plot_map
from khepera.tools.cli.record_cmds import plot

BOUNDS = (-0.1, -0.1, 0.3, 0.3)  # [m] odometry frame
CHAIN = np.array([[0.0, 0.0], [0.05, 0.0], [0.10, 0.0], [0.15, 0.0], [0.15, 0.05], [0.15, 0.10]])  # [m]
GOAL = (0.15, 0.12)


def chain_map(config: str = "graph") -> SomQ:
    """A map of six neurons along an L from the start, each linked to the next, learned for GOAL."""
    somq = SomQ(CONFIGS[config], seed=0, bounds=BOUNDS)
    lo, span = np.array(BOUNDS[:2]), np.array(BOUNDS[2:]) - np.array(BOUNDS[:2])
    somq.active[:] = False
    somq.active[: len(CHAIN)] = True
    somq.weights[: len(CHAIN), P] = (CHAIN - lo) / span
    somq.weights[:, G] = (np.array(GOAL) - lo) / span
    somq.weights[: len(CHAIN), Q] = np.linspace(0.1, 0.9, len(CHAIN))
    somq.visits[: len(CHAIN)] = 5
    for i in range(len(CHAIN) - 1):
        somq.links[i, i + 1] = 3
    somq.refresh_active()
    return somq


class ShiftedArena:
    """An arena whose start pose (0.05, 0.02, 0) puts the odometry origin away from the arena origin."""

    name, start, goal = "shifted", (0.05, 0.02, 0.0), (0.20, 0.14)
    segments = np.array([[0, 0, 0.3, 0], [0.3, 0, 0.3, 0.3], [0.3, 0.3, 0, 0.3], [0, 0.3, 0, 0]], dtype=float)
    polygons = ()
    bounds = (0.0, 0.0, 0.3, 0.3)
    size = (0.3, 0.3)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import matplotlib.pyplot as plt

    plt.close("all")


def test_goal_and_start_neuron_of_a_map():
    somq = chain_map()
    assert map_goal(somq) == pytest.approx(GOAL)
    assert nearest_neuron(somq, (0.01, 0.0)) == 0 and nearest_neuron(somq, (0.15, 0.09)) == 5


def parts(fig):
    from matplotlib.collections import LineCollection, PathCollection

    ax = fig.axes[0]
    dots = next(c for c in ax.collections if isinstance(c, PathCollection))
    links = next((c for c in ax.collections if isinstance(c, LineCollection)), None)
    route = next((ln for ln in ax.get_lines() if ln.get_label() == "route from the start"), None)
    return ax, dots, links, route


def test_graph_map_neurons_links_and_planned_route():
    fig = map_figure(chain_map())
    ax, dots, links, route = parts(fig)
    np.testing.assert_allclose(dots.get_offsets(), CHAIN, atol=1e-9)
    utility = dots.get_array()
    assert np.all(np.diff(utility) > 0)  # the planned utility grows towards the goal
    assert len(links.get_segments()) == len(CHAIN) - 1
    np.testing.assert_allclose(np.column_stack(route.get_data()), np.vstack([CHAIN, GOAL]), atol=1e-9)
    assert "utility" in fig.axes[1].get_ylabel()  # the colour bar


def test_map_in_the_arena_frame_with_the_arena_goal():
    arena = ShiftedArena()
    _, dots, _, route = parts(map_figure(chain_map(), arena=arena))
    np.testing.assert_allclose(dots.get_offsets(), CHAIN + [0.05, 0.02], atol=1e-9)
    assert tuple(np.column_stack(route.get_data())[-1]) == pytest.approx(arena.goal)


def test_the_route_follows_the_links_positive_control():
    somq = chain_map()
    somq.links[:] = 0  # nothing learned: the planner's route no longer runs along the chain
    _, dots, links, route = parts(map_figure(somq))
    assert links is None and len(dots.get_offsets()) == len(CHAIN)
    assert route is None or len(route.get_xdata()) < len(CHAIN) + 1


def test_a_configuration_without_planning_draws_no_route():
    _, dots, links, route = parts(map_figure(chain_map("paper")))
    assert route is None and len(links.get_segments()) == len(CHAIN) - 1


def test_somq_map_file_shows_neurons_and_links_without_a_route(tmp_path):
    chain_map("somq").save(tmp_path / "m.npz")
    out = plot_map(str(tmp_path / "m.npz"), str(tmp_path / "m.png"))
    assert open(out, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    fig = map_figure(SomQ.load(tmp_path / "m.npz"))
    _, dots, links, route = parts(fig)
    assert len(dots.get_offsets()) == len(CHAIN) and len(links.get_segments()) == len(CHAIN) - 1
    assert route is None
    np.testing.assert_allclose(dots.get_array(), np.linspace(0.1, 0.9, len(CHAIN)))  # Wq: no planned value
    assert fig.axes[1].get_ylabel() == "utility Wq"


def test_demo_plots_the_map_it_saved(tmp_path):
    from khepera.tools.cli.demo import _map_plot

    assert _map_plot(tmp_path, ShiftedArena()) == []  # the learner saved no map
    chain_map().save(tmp_path / "map.npz")
    assert _map_plot(tmp_path, ShiftedArena()) == [str(tmp_path / "map.png")]


def test_plot_command_takes_a_map_file(tmp_path):
    chain_map().save(tmp_path / "map.npz")
    result = CliRunner().invoke(plot, [str(tmp_path / "map.npz"), "-o", str(tmp_path / "p")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "p" / "map.png").stat().st_size > 10_000
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 not a map")
    bad = CliRunner().invoke(plot, [str(tmp_path / "bad.npz"), "-o", str(tmp_path / "p")])
    assert bad.exit_code == 1 and "cannot plot the map" in bad.output
