"""The avoider alone, driving the simulated robot: it gets out of head-on walls and corners."""

import math

import pytest

arena_mod = pytest.importorskip("khepera.sim.arena")
world_mod = pytest.importorskip("khepera.sim.world")

from khepera.services.obstacles import Avoider, ObstacleConfig  # noqa: E402

R = 0.0275  # [m] body radius
SIDE = 0.30  # [m] the open arena's size
SEEDS = (0, 1, 2)
FRONT = ObstacleConfig().front_threshold


def drive(arena, pose, steps, seed):
    """Run the avoider for ``steps`` control periods of 0.1 s; yields (observation, front_sum)."""
    world = world_mod.World(arena, seed=seed, noise=True)
    obs = world.reset(pose)
    avoider = Avoider()
    for _ in range(steps):
        values = tuple(int(v) for v in obs.proximity)
        obs = world.step(*avoider(values))
        yield obs, sum(int(v) for v in obs.proximity[:6]), world


def escape(pose, away, steps=100, seed=0):
    """Steps until ``away(pose) > 6 cm`` and the front sum is below threshold, and the contacts."""
    arena = arena_mod.load_arena("open")
    escaped = None
    for k, (obs, front_sum, world) in enumerate(drive(arena, pose, steps, seed)):
        if escaped is None and away(*obs.pose) > 0.06 and front_sum < FRONT:
            escaped = k
    return escaped, world.collisions


def from_east_wall(x, y, theta):
    return SIDE - x - R  # [m] body clearance to the wall at x = 0.30


def from_ne_corner(x, y, theta):
    return math.hypot(SIDE - x, SIDE - y) - R * math.sqrt(2)  # [m] centre's retreat from its closest


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("gap, theta", [(0.03, 0.0), (0.005, 0.0), (0.03, 0.5), (0.03, -0.5)])
def test_escapes_head_on_wall(seed, gap, theta):
    escaped, contacts = escape((SIDE - R - gap, 0.15, theta), from_east_wall, seed=seed)
    assert escaped is not None and escaped < 80
    assert contacts <= 1


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("pose", [
    (SIDE - R - 0.01, SIDE - R - 0.01, math.pi / 4),  # facing into the corner
    (SIDE - R - 0.003, SIDE - R - 0.02, 0.3),  # nose to the east wall, north wall at the left
    (SIDE - R - 0.02, SIDE - R - 0.003, -0.1),  # along the north wall into the east one
])
def test_escapes_corner(seed, pose):
    escaped, contacts = escape(pose, from_ne_corner, seed=seed)
    assert escaped is not None and escaped < 80
    assert contacts <= 1


def test_long_wander_in_paper_arena_has_few_contacts():
    arena = arena_mod.load_arena("paper")
    cells = set()
    for obs, _, world in drive(arena, None, 1000, seed=4):
        cells.add((int(obs.pose[0] / 0.02), int(obs.pose[1] / 0.02)))
    assert world.collisions <= 2
    assert len(cells) >= 25  # it keeps moving through the maze, not stuck in one place


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("pose, out", [
    ((0.11, 0.25, 0.0), lambda x, y: x < 0.07 or y < 0.17),  # nose to the bar, dead end west of it
    ((0.19, 0.25, math.pi), lambda x, y: x > 0.23 or y < 0.17),  # the dead end east of the bar
])
def test_leaves_dead_end_of_paper_arena(seed, pose, out):
    arena = arena_mod.load_arena("paper")
    left = None
    for k, (obs, _, world) in enumerate(drive(arena, pose, 100, seed)):
        if left is None and out(*obs.pose[:2]):
            left = k
    assert left is not None and world.collisions <= 1


MAZE_CORRIDOR = (0.56, 0.32)  # [m] middle of the maze's east corridor, 8 cm wide (x 0.52-0.60), running along y


def in_corridor(theta, steps, seed, config=ObstacleConfig()):
    """Avoider across the 8 cm corridor: (first step 10 cm along it or None, steps spent spinning, contacts)."""
    world = world_mod.World(arena_mod.load_arena("maze"), seed=seed, noise=True)
    obs = world.reset((*MAZE_CORRIDOR, theta))
    avoider = Avoider(config)
    along, spinning = None, 0
    for k in range(steps):
        obs = world.step(*avoider(tuple(int(v) for v in obs.proximity)))
        spinning += avoider.spin != 0
        if along is None and abs(obs.pose[1] - MAZE_CORRIDOR[1]) > 0.10:
            along = k
    return along, spinning, world.collisions


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("theta", [0.0, 0.5, -0.5, math.pi])  # facing a side wall, 1.25 cm away
def test_drives_along_narrow_corridor(seed, theta):
    along, spinning, contacts = in_corridor(theta, 100, seed)
    assert along is not None and along < 60
    assert spinning < 20 and contacts == 0


def test_old_exit_spins_forever_in_narrow_corridor():
    """Waiting for the 45-degree sensors to clear: they see the corridor walls at every heading."""
    along, spinning, _ = in_corridor(0.0, 100, seed=0, config=ObstacleConfig(corridor_exit=False))
    assert along is None and spinning == 100


@pytest.mark.parametrize("seed", SEEDS)
def test_long_wander_in_maze_keeps_moving(seed):
    arena = arena_mod.load_arena("maze")
    world = world_mod.World(arena, seed=seed, noise=True)
    obs = world.reset(None)
    avoider = Avoider()
    cells, spinning = set(), 0
    for _ in range(1000):
        obs = world.step(*avoider(tuple(int(v) for v in obs.proximity)))
        spinning += avoider.spin != 0
        cells.add((int(obs.pose[0] / 0.04), int(obs.pose[1] / 0.04)))
    assert spinning < 150  # with the old exit 280-840 of 1000 steps
    assert len(cells) >= 40 and world.collisions <= 4
