"""``khepera fleet-host``: several robots' services in one process (the fleet's second shape).

``khepera fleet-host --robots 8 --services learner`` hosts the learners of
k0..k7 in one process on one zenoh session (``services/node/multi_runner.py``);
``--first 8`` starts the numbering at k8 (a second host). Each core is the
one its own command builds with the fleet's arguments (``tools/fleet/specs.py``):
the sim in real time at ``--rate``, seed = robot number, the arena's goal.
"""

from __future__ import annotations

import click

from khepera.services.node.core import Core
from khepera.tools.fleet.specs import SERVICES, robot_names
from khepera.tools.cli.params import build
from khepera.tools.cli.service_cmds import _goal_source
from khepera.tools.cli.zopts import zenoh_options


def make_core(service: str, seed: int, *, arena: str = "paper", rate: float = 10.0) -> Core:
    """The core ``khepera <service>`` builds from the fleet's arguments of robot number ``seed``."""
    if service == "sim":
        from khepera.sim.service import SimConfig, SimCore

        return SimCore(build(SimConfig, arena=arena, lockstep=False, rate=rate, seed=seed))
    if service == "odometry":
        from khepera.services.odometry import OdometryConfig, OdometryCore

        return OdometryCore(build(OdometryConfig))
    if service == "obstacles":
        from khepera.services.obstacles import ObstacleConfig, ObstacleCore

        return ObstacleCore(build(ObstacleConfig))
    if service == "goals":
        from khepera.services.goals import GoalConfig, GoalCore

        return GoalCore(build(GoalConfig), _goal_source((), None, arena, False, 0))
    if service == "learner":
        from khepera.services.learner import LearnerConfig, LearnerCore

        return LearnerCore(build(LearnerConfig, seed=seed))
    raise ValueError(f"unknown fleet service {service!r} (one of {', '.join(SERVICES)})")


def parse_services(text: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in names if s not in SERVICES]
    if bad or not names:
        raise click.BadParameter(f"{text!r}: name services among {','.join(SERVICES)}", param_hint="--services")
    return names


def hosted_cores(services: list[str], robots: int, first: int, arena: str, rate: float) -> list[tuple[str, Core]]:
    """``(robot, core)`` of every service of robots k<first>..k<first+robots-1>."""
    names = robot_names(first + robots)[first:]
    return [(robot, make_core(s, first + i, arena=arena, rate=rate)) for i, robot in enumerate(names) for s in services]


@click.command("fleet-host")
@zenoh_options
@click.option("--robots", type=click.IntRange(1, 256), required=True, help="How many robots this process hosts.")
@click.option("--first", type=click.IntRange(0), default=0, show_default=True, help="Number of the first robot.")
@click.option("--services", "services_text", default=",".join(SERVICES), show_default=True,
              help="Comma-separated services hosted for each robot.")
@click.option("--arena", default="paper", show_default=True)
@click.option("--rate", type=click.FloatRange(min=0.1, max=1000), default=10.0, show_default=True,
              help="The sims' real-time rate [Hz].")
def command(zopts, robots: int, first: int, services_text: str, arena: str, rate: float) -> None:
    """Host SERVICES of robots k<first>.. in one process, one session, one loop thread per core."""
    from khepera.services.node.multi_runner import run_services

    services = parse_services(services_text)
    try:
        cores = hosted_cores(services, robots, first, arena, rate)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        raise click.BadParameter(f"cannot build the cores: {exc}", param_hint="--arena") from None
    try:
        failed = run_services(cores, zopts)
    except ConnectionError as exc:
        raise click.ClickException(str(exc)) from None
    if failed:
        raise click.ClickException(f"these loops died: {', '.join(failed)}")
