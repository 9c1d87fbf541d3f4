"""The service commands: each builds a pure core from its options and runs it on the bus."""

from __future__ import annotations

import click

from khepera.services.core import Core
from khepera.services.zconfig import ZenohOptions
from khepera.tools.params import build, params_options
from khepera.tools.zopts import zenoh_options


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
