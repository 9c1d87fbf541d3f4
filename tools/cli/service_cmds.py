"""The service commands: each builds a pure core from its options and runs it on the bus."""

from __future__ import annotations

import click

from khepera.services.node.core import Core
from khepera.services.node.zconfig import ZenohOptions
from khepera.tools.cli.params import effective, params_options, plain
from khepera.tools.cli.zopts import zenoh_options

PARAMS_EPILOG = """\b
Parameters: an explicit flag beats --set, which beats the --params file, which beats the default.
  khepera {name} --dump-params > {name}.toml     # the effective parameters, as TOML
  khepera {name} --params {name}.toml --set {example}
"""


def serve(core: Core, zopts: ZenohOptions, config=None) -> None:
    """Run ``core`` until SIGINT / SIGTERM (srv/params answers ``config``); a session that cannot open is one
    clear error."""
    from khepera.services.node.runtime import run_service

    try:
        run_service(core, zopts, params=plain(config) if config is not None else None)
    except ConnectionError as exc:
        raise click.ClickException(str(exc)) from None


@click.command("odometry", epilog=PARAMS_EPILOG.format(name="odometry", example="wheel_base=0.053"))
@zenoh_options
@params_options
def odometry(zopts, params) -> None:
    """Integrate sensors/encoders into odometry (origin = start pose or srv/reset); --set wall_lines=true also
    corrects it by the wall lines the side IR sensors follow (sensors/proximity)."""
    from khepera.services.odometry import OdometryConfig, OdometryCore

    config = effective(OdometryConfig, params)
    serve(OdometryCore(config), zopts, config)


@click.command("obstacles", epilog=PARAMS_EPILOG.format(name="obstacles", example="cruise=4.0"))
@zenoh_options
@params_options
@click.option("--front-threshold", type=int, default=None, help="Front IR sum above which an obstacle is near [3000].")
@click.option("--back-threshold", type=int, default=None, help="Back IR sum above which an obstacle is near [1000].")
def obstacles(zopts, params, front_threshold, back_threshold) -> None:
    """Detect obstacles from IR sums and propose a Braitenberg avoidance action."""
    from khepera.services.obstacles import ObstacleConfig, ObstacleCore

    config = effective(ObstacleConfig, params, front_threshold=front_threshold, back_threshold=back_threshold)
    serve(ObstacleCore(config), zopts, config)


@click.command("sim", epilog=PARAMS_EPILOG.format(name="sim", example="rate=50"))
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
def sim(zopts, params, arena, seed, lockstep, rate, no_noise, cmd_timeout, pty_link) -> None:
    """The simulated Khepera I: publishes sensors and sim/pose, obeys cmd/wheels."""
    from khepera.sim.service import SimConfig

    given = {"arena": arena, "seed": seed, "lockstep": lockstep, "rate": rate, "cmd_timeout": cmd_timeout,
             "noise": False if no_noise else None}
    config = effective(SimConfig, params, **given)
    if pty_link:
        from khepera.sim.pty_service import run_pty

        return run_pty(config, zopts, pty_link)
    from khepera.sim.service import SimCore

    try:
        core = SimCore(config)
    except (FileNotFoundError, ValueError, KeyError, TypeError) as exc:
        raise click.BadParameter(f"cannot load the arena: {exc}", param_hint="--arena") from None
    serve(core, zopts, config)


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


@click.command("goals", epilog=PARAMS_EPILOG.format(name="goals", example="timeout_steps=600"))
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
def goals(zopts, params, goal, goals_file, arena, random_goals, seed, tolerance, at_goal) -> None:
    """Hold the goal (latched), decide when it is reached, publish episodes."""
    from khepera.services.goals import GoalConfig, GoalCore

    given = {"tolerance": tolerance, "at_goal": at_goal}
    config = effective(GoalConfig, params, **given)
    try:
        source = _goal_source(goal, goals_file, arena, random_goals, seed)
    except (ValueError, FileNotFoundError) as exc:
        raise click.BadParameter(str(exc)) from None
    serve(GoalCore(config, source), zopts, config)


@click.command("learner", epilog=PARAMS_EPILOG.format(name="learner", example="somq.beta=0.5")
               + "\nSOM-Q options: --set somq.OPTION=VALUE or a [somq] table, laid over --config (a variant:\n"
               "its map fingerprint differs from the named configuration's).")
@zenoh_options
@params_options
@click.option("--config", "somq_config", default=None, help="SOM-Q configuration: paper, graph, somq, somq-shuffled, somq-zero [graph].")
@click.option("--map", "map_path", type=click.Path(dir_okay=False), default=None,
              help="Map file: loaded at start if it exists, saved on request, periodically and on exit.")
@click.option("--map-dir", "map_dir", type=click.Path(file_okay=False), default=None,
              help="The only directory srv/save and srv/load may name files in [the directory of --map].")
@click.option("--phase", type=click.Choice(["learn", "test"]), default=None, help="Starting phase [learn].")
@click.option("--learn-steps", type=click.IntRange(min=0), default=None, help="Stop after N learning steps (0: never).")
@click.option("--test-steps", type=click.IntRange(min=0), default=None, help="Stop after N test steps (0: never).")
@click.option("--seed", type=int, default=None)
@click.option("--autosave", "autosave_period", type=click.FloatRange(min=0.1), default=None, help="[s] [30]")
@click.option("--bounds", default=None, metavar="XMIN,YMIN,XMAX,YMAX",
              help="Workspace in the odometry frame [m], for scaling the map's inputs [-0.3,-0.3,0.3,0.3].")
@click.option("--wait", is_flag=True, help="Do not act until srv/phase starts a phase.")
@click.option("--stop-at-goal", is_flag=True,
              help="Test phase: stop once the odometry is within the goal's tolerance, without waiting for the goal "
                   "manager (a lockstep run then does not depend on its speed).")
def learner(zopts, params, somq_config, map_path, map_dir, phase, learn_steps, test_steps, seed,
            autosave_period, bounds, wait, stop_at_goal) -> None:
    """Learn paths with the SOM-Q map: odometry, obstacle and goal in; cmd/wheels and learner/step out."""
    from khepera.services.learner import LearnerConfig, LearnerCore, somq_config_of
    from khepera.services.somq.store import MapFileError

    given = {"algorithm": somq_config, "map_path": map_path, "map_dir": map_dir, "phase": phase, "learn_steps": learn_steps,
             "test_steps": test_steps, "seed": seed, "autosave_period": autosave_period, "wait": wait or None,
             "stop_at_goal": stop_at_goal or None,
             "bounds": _floats(bounds, 4, "--bounds") if bounds else None}
    config = effective(LearnerConfig, params, check=somq_config_of, **given)
    try:
        core = LearnerCore(config)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None
    except MapFileError as exc:
        raise click.ClickException(f"refusing the map: {exc}") from None
    serve(core, zopts, config)


@click.command("driver", epilog=PARAMS_EPILOG.format(name="driver --port /dev/ttyUSB0", example="retries=5"))
@zenoh_options
@params_options
@click.option("--port", default=None, help="Serial port or pyserial URL (/dev/ttyUSB0, socket://host:port); "
                                           "required here or as port in --params.")
@click.option("--baud", type=int, default=None, help="[bit/s] [38400]")
@click.option("--poll-hz", type=click.FloatRange(min=0.1, max=200), default=None, help="N and H polls per second [20].")
@click.option("--cmd-timeout", type=click.FloatRange(min=0.01), default=None, help="Wheel watchdog [s] [0.5].")
@click.option("--wheel-limit", type=click.IntRange(1, 127), default=None, help="|speed| limit [10].")
@click.option("--wait-for-port", type=click.FloatRange(min=0.0), default=5.0, show_default=True,
              help="Seconds to wait for a device path to appear (a pty still starting) before giving up.")
def driver(zopts, params, port, baud, poll_hz, cmd_timeout, wheel_limit, wait_for_port) -> None:
    """Drive a Khepera I over its serial link: cmd/wheels -> D; N, H -> sensors."""
    from khepera.services.robot.link import DriverConfig, PortNotFound
    from khepera.services.driver import DriverCore

    given = {"port": port, "baud": baud, "poll_hz": poll_hz, "cmd_timeout": cmd_timeout, "wheel_limit": wheel_limit}
    if port is None and not params.file and not any(s.startswith("port=") for s in params.sets):
        raise click.UsageError("Missing option '--port' (or port in --params).")
    config = effective(DriverConfig, params, **given)
    _wait_for_path(config.port, wait_for_port)
    core = DriverCore(config)
    try:
        firmware = core.connect()
    except PortNotFound as exc:
        click.echo(f"Error: {exc}", err=True)
        raise SystemExit(2) from None
    click.echo(f"driver: {config.port} at {config.baud} baud, 8N2; firmware {firmware or '(not answering yet)'}", err=True)
    from khepera.services.robot.guard import Guard

    guard = Guard(config.port, config.baud)  # stops the wheels if this process dies (before any zenoh session opens)
    try:
        serve(core, zopts, config)
    finally:
        guard.done()
