"""``khepera up``: start a set of services, each as its own process, with an embedded router."""

from __future__ import annotations

import dataclasses
import socket
import tempfile
import threading
import time
import tomllib
from pathlib import Path

import click

from khepera.services.node.runtime import install_stop_handlers
from khepera.services.node.zconfig import DEFAULT_PORT, ZenohOptions, port_is_free
from khepera.tools.fleet.specs import SHAPES, fleet_specs
from khepera.tools.launcher import Launcher, ServiceSpec
from khepera.tools.cli.zopts import zenoh_options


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


def wait_for_file(path: Path, proc, timeout: float) -> str | None:
    """The text of ``path`` once it exists, None if ``proc`` exits first or the time runs out."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists():
            return path.read_text()
        time.sleep(0.05)
    return path.read_text() if path.exists() else None


def start_router(launcher: Launcher, router: ServiceSpec, port: int) -> str:
    """Start the embedded router on ``port`` (0: one it picks) and pin its spec to the port it bound, so a
    restart comes back on the same one; its endpoint. The router itself reports the port once it listens, so
    a port another process holds is an error here, never a silent connection to someone else's router."""
    with tempfile.TemporaryDirectory(prefix="khepera-up-") as tmp:
        port_file = Path(tmp) / "router.port"
        router.args[:] = ["--listen", f"tcp/127.0.0.1:{port}", "--port-file", str(port_file)]
        launcher.start([router])
        text = wait_for_file(port_file, launcher.children["router"].proc, 20.0)
    if not text:
        launcher.stop()
        raise click.ClickException(f"the embedded router could not listen on port {port or 'any'} (see its log)")
    endpoint = text.split()[0]
    router.args[:] = ["--listen", endpoint]
    return endpoint


def choose_port(preferred: int = DEFAULT_PORT) -> int:
    """``preferred`` if a router can listen on it now (a stack that just stopped does not hold it), else 0 (the
    router picks one), said loudly: tools that default to ``preferred`` will not find this stack."""
    if port_is_free(preferred):
        return preferred
    click.secho(f"khepera up: port {preferred} is taken (another router or stack is listening on it); the embedded "
                f"router picks another port, printed below. Tools in other shells need KHEPERA_CONNECT set to it "
                f"(or stop the other one, or pick a port with --router-port)", err=True, fg="yellow", bold=True)
    return 0


def start_stack(specs: list[ServiceSpec], zopts: ZenohOptions, *, restart: bool, log_level: str,
                router_port: int | None) -> tuple[Launcher, str]:
    """A started launcher (router first when no --connect) and the endpoint services use."""
    if zopts.connect or zopts.config_file:
        launcher = Launcher(specs, zopts, restart=restart, log_level=log_level)
        return launcher, ", ".join(zopts.connect) or "(from --zenoh-config)"
    if router_port is None:
        router_port = choose_port()
    router = ServiceSpec("router", "router", [], zenoh=False)
    launcher = Launcher([router, *specs], zopts, restart=restart, log_level=log_level)
    endpoint = start_router(launcher, router, router_port)
    launcher.zopts = dataclasses.replace(zopts, connect=(endpoint,))  # the services connect there, in their mode
    return launcher, endpoint


def sim_arena(specs: list[ServiceSpec]) -> str | None:
    """The ``--arena`` of the stack's sim (what the view and the bridge draw), if any."""
    for spec in specs:
        if spec.command == "sim":
            args = spec.args
            for i, a in enumerate(args):
                if a == "--arena" and i + 1 < len(args):
                    return args[i + 1]
                if a.startswith("--arena="):
                    return a.split("=", 1)[1]
            return "paper"  # the sim's default arena
    return None


def viewer_specs(specs: list[ServiceSpec], view: bool, http: str, foxglove: bool, ws: str) -> list[ServiceSpec]:
    """The page (``--view``) and the Foxglove bridge (``--foxglove``) as two more services."""
    arena = sim_arena(specs)
    extra = ["--arena", arena] if arena else []
    out = []
    if view:
        out.append(ServiceSpec("view", "view", ["--http", http, *extra]))
    if foxglove:
        out.append(ServiceSpec("bridge", "bridge", ["--ws", ws, *extra]))
    return out


@click.command("up")
@zenoh_options
@click.argument("services", nargs=-1)
@click.option("-f", "--file", "launch_file", type=click.Path(exists=True, dir_okay=False),
              help="A TOML launch file of [[service]] tables (command, args, name).")
@click.option("--restart", is_flag=True, help="Restart a service that dies instead of stopping everything.")
@click.option("--router-port", type=click.IntRange(0, 65535), default=None,
              help="Port of the embedded router; 0: one the router picks, shown in the first line "
                   "[default: 7447, or one the router picks, with a warning, when 7447 is taken].")
@click.option("--robots", type=click.IntRange(1, 256), default=None,
              help="A fleet: N simulated robots k0..k<N-1>, each with sim, odometry, obstacles, goals and "
                   "learner in real time at 10 Hz (added to SERVICES).")
@click.option("--arena", default="paper", show_default=True, help="The fleet's arena (with --robots).")
@click.option("--shape", type=click.Choice(SHAPES), default=SHAPES[0], show_default=True,
              help="With --robots: each service of each robot its own process, each service of all robots "
                   "in one process (khepera fleet-host), or everything in one process.")
@click.option("--view", is_flag=True, help="Also serve the live page (khepera view) on --http.")
@click.option("--http", default="127.0.0.1:8080", show_default=True, metavar="HOST:PORT",
              help="Address of the --view page.")
@click.option("--foxglove", is_flag=True, help="Also run the Foxglove WebSocket bridge (khepera bridge) on --ws.")
@click.option("--ws", default="127.0.0.1:8765", show_default=True, metavar="HOST:PORT",
              help="Address of the --foxglove bridge.")
@click.pass_context
def command(ctx, zopts, services: tuple[str, ...], launch_file: str | None, restart: bool,
            router_port: int | None, robots: int | None, arena: str, view: bool, http: str, foxglove: bool,
            ws: str, shape: str) -> None:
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
    from khepera.tools.view.model import parse_hostport

    for value, name, default in ((http, "--http", 8080), (ws, "--ws", 8765)):
        try:
            parse_hostport(value, default)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint=name) from None
    specs += viewer_specs(specs, view, http, foxglove, ws)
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
