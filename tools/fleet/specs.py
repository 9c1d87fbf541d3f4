"""A fleet of simulated robots on one zenoh network: the service specs of N robots.

Robot ``i`` is ``k<i>``: its sim, odometry, obstacle detector, goal manager and
learner run under ``khepera/k<i>/``, each its own process (``--as NAME-k<i>``
names them apart in the launcher). ``khepera up --robots N`` and
``khepera perf --only fleet`` use the same specs.

That is the first of the fleet's shapes (``SHAPES``):

- ``process-per-service``: 5 N processes, each one service of one robot;
- ``process-per-fleet-service``: 5 processes, each one service of every robot
  (``khepera fleet-host --services learner --robots N``);
- ``process-per-fleet``: 1 process with every service of every robot.
"""

from __future__ import annotations

from khepera.tools.launcher import ServiceSpec

SERVICES = ("sim", "odometry", "obstacles", "goals", "learner")
SHAPES = ("process-per-service", "process-per-fleet-service", "process-per-fleet")


def robot_names(n: int) -> list[str]:
    return [f"k{i}" for i in range(n)]


def robot_specs(robot: str, *, arena: str = "paper", rate: float = 10.0, seed: int = 0,
                extra: dict[str, list[str]] | None = None) -> list[ServiceSpec]:
    """One robot's services in real time at ``rate`` Hz (the sim's clock drives the loop)."""
    args = {
        "sim": ["--arena", arena, "--realtime", "--rate", f"{rate:g}", "--seed", str(seed)],
        "odometry": [],
        "obstacles": [],
        "goals": ["--arena", arena],
        "learner": ["--seed", str(seed)],
    }
    for name, more in (extra or {}).items():
        args[name] = args[name] + list(more)
    return [ServiceSpec(f"{name}-{robot}", name, args[name] + ["--robot", robot]) for name in SERVICES]


def fleet_specs(n: int, *, shape: str = SHAPES[0], first: int = 0, arena: str = "paper",
                rate: float = 10.0) -> list[ServiceSpec]:
    """The services of robots ``k<first>..k<first+n-1>`` in ``shape``; robot ``k<i>`` gets seed ``i``."""
    if n < 1:
        raise ValueError("a fleet needs at least one robot")
    if shape == SHAPES[0]:
        robots = robot_names(first + n)[first:]
        return [spec for i, robot in enumerate(robots, first)
                for spec in robot_specs(robot, seed=i, arena=arena, rate=rate)]
    if shape not in SHAPES:
        raise ValueError(f"unknown fleet shape {shape!r} (one of {', '.join(SHAPES)})")
    groups = [[s] for s in SERVICES] if shape == SHAPES[1] else [list(SERVICES)]
    tag = f"k{first}-{first + n - 1}"
    return [ServiceSpec(f"{g[0] if len(g) == 1 else 'fleet'}-{tag}", "fleet-host",
                        ["--robots", str(n), "--first", str(first), "--services", ",".join(g),
                         "--arena", arena, "--rate", f"{rate:g}"]) for g in groups]
