"""The service commands: each builds a pure core from its options and runs it on the bus."""

from __future__ import annotations

import click

from khepera.services.core import Core
from khepera.services.zconfig import ZenohOptions
from khepera.tools.params import build, params_options
from khepera.tools.zopts import zenoh_options


def config_of(cls: type, params_file: str | None, sets: tuple[str, ...], **given):
    """``cls`` from the options given (None = not given), then the --params file, then --set."""
    return build(cls, cls(**{k: v for k, v in given.items() if v is not None}), params_file, sets)


def serve(core: Core, zopts: ZenohOptions) -> None:
    """Run ``core`` until SIGINT / SIGTERM; a session that cannot open is one clear error."""
    from khepera.services.runtime import run_service

    try:
        run_service(core, zopts)
    except ConnectionError as exc:
        raise click.ClickException(str(exc)) from None


@click.command("odometry")
@zenoh_options
@params_options
def odometry(zopts, params_file, sets) -> None:
    """Integrate sensors/encoders into odometry (origin = start pose or srv/reset)."""
    from khepera.services.odometry import OdometryConfig, OdometryCore

    serve(OdometryCore(build(OdometryConfig, None, params_file, sets)), zopts)


@click.command("obstacles")
@zenoh_options
@params_options
@click.option("--front-threshold", type=int, default=None, help="Front IR sum above which an obstacle is near [3000].")
@click.option("--back-threshold", type=int, default=None, help="Back IR sum above which an obstacle is near [1000].")
def obstacles(zopts, params_file, sets, front_threshold, back_threshold) -> None:
    """Detect obstacles from IR sums and propose a Braitenberg avoidance action."""
    import dataclasses

    from khepera.services.obstacles import ObstacleConfig, ObstacleCore

    config = build(ObstacleConfig, None, params_file, sets)
    overrides = {k: v for k, v in (("front_threshold", front_threshold), ("back_threshold", back_threshold)) if v is not None}
    serve(ObstacleCore(dataclasses.replace(config, **overrides)), zopts)


@click.command("sim")
@zenoh_options
@params_options
@click.option("--arena", default=None, help="Shipped arena (paper, open, wall, maze) or a .toml/.json/.map file.")
@click.option("--seed", type=int, default=None, help="Seed of noise and offsets [0].")
@click.option("--lockstep/--realtime", default=None,
              help="Advance one control period per wheel command (default), or follow the wall clock.")
@click.option("--rate", type=click.FloatRange(min=0.1, max=1000), default=None, help="Real-time publish rate [Hz].")
@click.option("--no-noise", is_flag=True, help="Ideal sensors and wheels.")
@click.option("--cmd-timeout", type=click.FloatRange(min=0.01), default=None, help="Wheel watchdog [s] [0.5].")
@click.option("--pty", "pty_link", default=None, metavar="PATH",
              help="Serve the Khepera serial protocol on a pseudo-terminal linked at PATH (the driver then "
                   "publishes the sensors; the sim publishes only sim/pose).")
def sim(zopts, params_file, sets, arena, seed, lockstep, rate, no_noise, cmd_timeout, pty_link) -> None:
    """The simulated Khepera I: publishes sensors and sim/pose, obeys cmd/wheels."""
    from khepera.sim.service import SimConfig

    given = {"arena": arena, "seed": seed, "lockstep": lockstep, "rate": rate, "cmd_timeout": cmd_timeout,
             "noise": False if no_noise else None}
    config = config_of(SimConfig, params_file, sets, **given)
    if pty_link:
        from khepera.sim.pty_service import run_pty

        return run_pty(config, zopts, pty_link)
    from khepera.sim.service import SimCore

    try:
        core = SimCore(config)
    except (FileNotFoundError, ValueError, KeyError, TypeError) as exc:
        raise click.BadParameter(f"cannot load the arena: {exc}", param_hint="--arena") from None
    serve(core, zopts)


def _floats(text: str, n: int, hint: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != n:
        raise click.BadParameter(f"{text!r} is not {n} comma-separated numbers", param_hint=hint)
    return values


def _wait_for_path(port: str, seconds: float) -> None:
    """A device path (not a URL) that does not exist yet gets ``seconds`` to appear."""
    import os
    import time

    if "://" in port:
        return
    deadline = time.monotonic() + seconds
    while not os.path.exists(port) and time.monotonic() < deadline:
        time.sleep(0.1)


def _goal_source(goal, goals_file, arena, random_goals, seed):
    """The goal source of the options: --goal points, a goal file, the arena's goal, or random free points."""
    from khepera.services import goals as G

    points = [G.parse_goal(g) for g in goal]
    if goals_file:
        points += G.load_goals(goals_file)
    if arena is None:
        if random_goals:
            raise click.UsageError("--random needs --arena (free space is read from the arena)")
        return G.goal_list(points)
    from khepera.sim.arena import load_arena

    a = load_arena(arena)
    if random_goals:
        def sample(rng):
            return G.to_start_frame(a.random_free_point(rng, 0.04), a.start)

        return G.random_goals(sample, seed=seed)
    return G.goal_list(points or [G.to_start_frame(a.goal, a.start)])


@click.command("goals")
@zenoh_options
@params_options
@click.option("--goal", multiple=True, metavar="X,Y", help="A goal in the odometry frame [m] (repeatable: in order).")
@click.option("--goals-file", type=click.Path(exists=True, dir_okay=False), help="Goals, one 'x,y' per line.")
@click.option("--arena", default=None, help="Take the arena's goal (or, with --random, its free space), "
                                            "in the odometry frame of its start pose.")
@click.option("--random", "random_goals", is_flag=True, help="Endless random goals in the arena's free space.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--tolerance", type=click.FloatRange(min=0.0, min_open=True), default=None, help="[m] [0.03]")
@click.option("--at-goal", type=click.Choice(["next", "stop", "continue"]), default=None,
              help="What happens once a goal is reached [next].")
def goals(zopts, params_file, sets, goal, goals_file, arena, random_goals, seed, tolerance, at_goal) -> None:
    """Hold the goal (latched), decide when it is reached, publish episodes."""
    from khepera.services.goals import GoalConfig, GoalCore

    given = {"tolerance": tolerance, "at_goal": at_goal}
    config = config_of(GoalConfig, params_file, sets, **given)
    try:
        source = _goal_source(goal, goals_file, arena, random_goals, seed)
    except (ValueError, FileNotFoundError) as exc:
        raise click.BadParameter(str(exc)) from None
    serve(GoalCore(config, source), zopts)


@click.command("learner")
@zenoh_options
@params_options
@click.option("--config", "somq_config", default=None, help="SOM-Q configuration: paper, graph, somq, somq-shuffled, somq-zero [graph].")
@click.option("--map", "map_path", type=click.Path(dir_okay=False), default=None,
              help="Map file: loaded at start if it exists, saved on request, periodically and on exit.")
@click.option("--phase", type=click.Choice(["learn", "test"]), default=None, help="Starting phase [learn].")
@click.option("--learn-steps", type=click.IntRange(min=0), default=None, help="Stop after N learning steps (0: never).")
@click.option("--test-steps", type=click.IntRange(min=0), default=None, help="Stop after N test steps (0: never).")
@click.option("--seed", type=int, default=None)
@click.option("--autosave", "autosave_period", type=click.FloatRange(min=0.1), default=None, help="[s] [30]")
@click.option("--bounds", default=None, metavar="XMIN,YMIN,XMAX,YMAX",
              help="Workspace in the odometry frame [m], for scaling the map's inputs [-0.3,-0.3,0.3,0.3].")
@click.option("--wait", is_flag=True, help="Do not act until srv/phase starts a phase.")
def learner(zopts, params_file, sets, somq_config, map_path, phase, learn_steps, test_steps, seed,
            autosave_period, bounds, wait) -> None:
    """Learn paths with the SOM-Q map: odometry, obstacle and goal in; cmd/wheels and learner/step out."""
    from khepera.services.learner import LearnerConfig, LearnerCore
    from khepera.services.somq_store import MapFileError

    given = {"config": somq_config, "map_path": map_path, "phase": phase, "learn_steps": learn_steps,
             "test_steps": test_steps, "seed": seed, "autosave_period": autosave_period, "wait": wait or None,
             "bounds": _floats(bounds, 4, "--bounds") if bounds else None}
    config = config_of(LearnerConfig, params_file, sets, **given)
    try:
        core = LearnerCore(config)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None
    except MapFileError as exc:
        raise click.ClickException(f"refusing the map: {exc}") from None
    serve(core, zopts)


@click.command("driver")
@zenoh_options
@params_options
@click.option("--port", required=True, help="Serial port or pyserial URL (/dev/ttyUSB0, socket://host:port).")
@click.option("--baud", type=int, default=None, help="[bit/s] [38400]")
@click.option("--poll-hz", type=click.FloatRange(min=0.1, max=200), default=None, help="N and H polls per second [20].")
@click.option("--cmd-timeout", type=click.FloatRange(min=0.01), default=None, help="Wheel watchdog [s] [0.5].")
@click.option("--wheel-limit", type=click.IntRange(1, 127), default=None, help="|speed| limit [10].")
@click.option("--wait-for-port", type=click.FloatRange(min=0.0), default=5.0, show_default=True,
              help="Seconds to wait for a device path to appear (a pty still starting) before giving up.")
def driver(zopts, params_file, sets, port, baud, poll_hz, cmd_timeout, wheel_limit, wait_for_port) -> None:
    """Drive a Khepera I over its serial link: cmd/wheels -> D; N, H -> sensors."""
    from khepera.services.driver import DriverConfig, PortNotFound
    from khepera.services.driver_core import DriverCore

    given = {"port": port, "baud": baud, "poll_hz": poll_hz, "cmd_timeout": cmd_timeout, "wheel_limit": wheel_limit}
    config = config_of(DriverConfig, params_file, sets, **given)
    _wait_for_path(port, wait_for_port)
    core = DriverCore(config)
    try:
        firmware = core.connect()
    except PortNotFound as exc:
        click.echo(f"Error: {exc}", err=True)
        raise SystemExit(2) from None
    click.echo(f"driver: {port} at {config.baud} baud, 8N2; firmware {firmware or '(not answering yet)'}", err=True)
    from khepera.services.driver_guard import Guard

    guard = Guard(port, config.baud)  # stops the wheels if this process dies (before any zenoh session opens)
    try:
        serve(core, zopts)
    finally:
        guard.done()
