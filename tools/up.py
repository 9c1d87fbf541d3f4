"""``khepera up``: start a set of services, each as its own process, with an embedded router."""

from __future__ import annotations

import dataclasses
import socket
import threading
import time
import tomllib

import click

from khepera.services.runtime import install_stop_handlers
from khepera.services.zconfig import DEFAULT_PORT, ZenohOptions, free_port, port_is_free
from khepera.tools.fleet import SHAPES, fleet_specs
from khepera.tools.launcher import Launcher, ServiceSpec
from khepera.tools.zopts import zenoh_options


def load_launch_file(path: str) -> list[ServiceSpec]:
    """A TOML launch file: ``[[service]]`` tables with ``command`` and optional ``args`` and ``name``."""
    with open(path, "rb") as f:
        try:
            data = tomllib.load(f)
        except tomllib.TOMLDecodeError as exc:
            raise click.BadParameter(f"{path}: {exc}", param_hint="--file") from None
    specs = []
    for i, entry in enumerate(data.get("service", [])):
        if not isinstance(entry, dict) or "command" not in entry:
            raise click.BadParameter(f"[[service]] #{i + 1} needs a 'command'", param_hint="--file")
        args = entry.get("args", [])
        args = args.split() if isinstance(args, str) else [str(a) for a in args]
        command = str(entry["command"])
        specs.append(ServiceSpec(str(entry.get("name", command)), command, args, zenoh=command != "router"))
    return specs


def wait_for_port(host: str, port: int, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False


def embedded_router(zopts: ZenohOptions, port: int | None) -> tuple[ServiceSpec, ZenohOptions, int]:
    """A router spec on a free loopback port, and the options that connect to it."""
    if port is None:
        port = DEFAULT_PORT if port_is_free(DEFAULT_PORT) else free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    spec = ServiceSpec("router", "router", ["--listen", endpoint], zenoh=False)
    return spec, dataclasses.replace(zopts, connect=(endpoint,), mode="client"), port


def start_stack(specs: list[ServiceSpec], zopts: ZenohOptions, *, restart: bool, log_level: str,
                router_port: int | None) -> tuple[Launcher, str]:
    """A started launcher (router first when no --connect) and the endpoint services use."""
    router = None
    if not zopts.connect and not zopts.config_file:
        router, zopts, router_port = embedded_router(zopts, router_port)
    launcher = Launcher(([router] if router else []) + specs, zopts, restart=restart, log_level=log_level)
    if router:
        launcher.start([router])
        if not wait_for_port("127.0.0.1", router_port):
            launcher.stop()
            raise click.ClickException(f"the embedded router did not open port {router_port}")
    return launcher, ", ".join(zopts.connect) or "(from --zenoh-config)"


@click.command("up")
@zenoh_options
@click.argument("services", nargs=-1)
@click.option("-f", "--file", "launch_file", type=click.Path(exists=True, dir_okay=False),
              help="A TOML launch file of [[service]] tables (command, args, name).")
@click.option("--restart", is_flag=True, help="Restart a service that dies instead of stopping everything.")
@click.option("--router-port", type=click.IntRange(1, 65535), default=None,
              help="Port of the embedded router [default: 7447 if free, else a free port].")
@click.option("--robots", type=click.IntRange(1, 256), default=None,
              help="A fleet: N simulated robots k0..k<N-1>, each with sim, odometry, obstacles, goals and "
                   "learner in real time at 10 Hz (added to SERVICES).")
@click.option("--arena", default="paper", show_default=True, help="The fleet's arena (with --robots).")
@click.option("--shape", type=click.Choice(SHAPES), default=SHAPES[0], show_default=True,
              help="With --robots: each service of each robot its own process, each service of all robots "
                   "in one process (khepera fleet-host), or everything in one process.")
@click.pass_context
def command(ctx, zopts, services: tuple[str, ...], launch_file: str | None, restart: bool,
            router_port: int | None, robots: int | None, arena: str, shape: str) -> None:
    """Start SERVICES, each a quoted khepera command line, e.g.

      khepera up "sim --arena paper" odometry obstacles goals

      khepera up --robots 4 "record fleet.mcap"   # 4 simulated robots, one recorder of them all

    Without --connect an embedded router is started on loopback first. Logs are
    prefixed with the service name. Ctrl-C stops all; if one dies, all stop and
    the exit code is 1 (unless --restart).
    """
    try:
        specs = [ServiceSpec.parse(s) for s in services]
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="SERVICES") from None
    if launch_file:
        specs += load_launch_file(launch_file)
    if robots:
        specs = fleet_specs(robots, arena=arena, shape=shape) + specs
    if not specs:
        raise click.UsageError("name at least one service, e.g. khepera up sim odometry")
    stop = threading.Event()
    install_stop_handlers(stop)
    log_level = ctx.find_root().params.get("log_level", "info")
    try:
        launcher, endpoint = start_stack(specs, zopts, restart=restart, log_level=log_level, router_port=router_port)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="SERVICES") from None
    click.echo(f"khepera up: {len(specs)} service(s) on {endpoint}; other tools: export KHEPERA_CONNECT={endpoint}",
               err=True)
    ctx.exit(launcher.run(stop))
