"""A fleet of simulated robots on one zenoh network: the service specs of N robots.

Robot ``i`` is ``k<i>``: its sim, odometry, obstacle detector, goal manager and
learner run under ``khepera/k<i>/``, each its own process (``--as NAME-k<i>``
names them apart in the launcher). ``khepera up --robots N`` and
``khepera perf --only fleet`` use the same specs.
"""

from __future__ import annotations

from khepera.tools.launcher import ServiceSpec

SERVICES = ("sim", "odometry", "obstacles", "goals", "learner")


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


def fleet_specs(n: int, **kw) -> list[ServiceSpec]:
    """Every robot's services; robot ``k<i>`` gets seed ``i``."""
    if n < 1:
        raise ValueError("a fleet needs at least one robot")
    return [spec for i, robot in enumerate(robot_names(n)) for spec in robot_specs(robot, seed=i, **kw)]
