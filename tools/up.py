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

from khepera.services.runtime import install_stop_handlers
from khepera.services.zconfig import DEFAULT_PORT, ZenohOptions, port_is_free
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


def start_stack(specs: list[ServiceSpec], zopts: ZenohOptions, *, restart: bool, log_level: str,
                router_port: int | None) -> tuple[Launcher, str]:
    """A started launcher (router first when no --connect) and the endpoint services use."""
    if zopts.connect or zopts.config_file:
        launcher = Launcher(specs, zopts, restart=restart, log_level=log_level)
        return launcher, ", ".join(zopts.connect) or "(from --zenoh-config)"
    if router_port is None:
        router_port = DEFAULT_PORT if port_is_free(DEFAULT_PORT) else 0
    router = ServiceSpec("router", "router", [], zenoh=False)
    launcher = Launcher([router, *specs], zopts, restart=restart, log_level=log_level)
    endpoint = start_router(launcher, router, router_port)
    launcher.zopts = dataclasses.replace(zopts, connect=(endpoint,), mode="client")  # the services connect there
    return launcher, endpoint


@click.command("up")
@zenoh_options
@click.argument("services", nargs=-1)
@click.option("-f", "--file", "launch_file", type=click.Path(exists=True, dir_okay=False),
              help="A TOML launch file of [[service]] tables (command, args, name).")
@click.option("--restart", is_flag=True, help="Restart a service that dies instead of stopping everything.")
@click.option("--router-port", type=click.IntRange(0, 65535), default=None,
              help="Port of the embedded router; 0: one the router picks, shown in the first line "
                   "[default: 7447 if free, else 0].")
@click.pass_context
def command(ctx, zopts, services: tuple[str, ...], launch_file: str | None, restart: bool,
            router_port: int | None) -> None:
    """Start SERVICES, each a quoted khepera command line, e.g.

      khepera up "sim --arena paper" odometry obstacles goals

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
