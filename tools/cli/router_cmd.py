"""``khepera router``: a zenoh session in router mode (no zenohd needed)."""

from __future__ import annotations

import json
import logging
import os
import threading
from pathlib import Path

import click

from khepera.services.node.runtime import install_stop_handlers
from khepera.services.node.zconfig import DEFAULT_ENDPOINT, ZenohOptions, build_config, zenoh_message

log = logging.getLogger("khepera.router")


def open_router(listen: tuple[str, ...], connect: tuple[str, ...] = (), config_file: str | None = None):
    """An open router session."""
    import zenoh

    listen = listen or (() if config_file else (DEFAULT_ENDPOINT,))
    try:
        opts = ZenohOptions(mode="router", listen=listen, connect=connect, config_file=config_file)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None
    conf = build_config(opts)
    endpoints = ", ".join(json.loads(conf.get_json("listen/endpoints")))
    try:
        return zenoh.open(conf), endpoints
    except zenoh.ZError as exc:
        raise ConnectionError(f"cannot start the router on {endpoints}: {zenoh_message(exc)}") from None


def listening_ports() -> list[int]:
    """The TCP ports this process listens on (Linux: its socket inodes in /proc/self/net/tcp[6])."""
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    for table in ("/proc/self/net/tcp", "/proc/self/net/tcp6"):
        try:
            rows = [line.split() for line in Path(table).read_text().splitlines()[1:]]
        except OSError:
            continue
        ports |= {int(r[1].rsplit(":", 1)[1], 16) for r in rows if r[3] == "0A" and r[9] in inodes}  # 0A: LISTEN
    return sorted(ports)


def bound_endpoints(endpoints: list[str], ports: list[int]) -> list[str]:
    """``endpoints`` with each port 0 replaced by a listening port that no other endpoint names (in order)."""
    named = {int(e.rsplit(":", 1)[1]) for e in endpoints if e.rsplit(":", 1)[-1].isdigit()}
    spare = iter([p for p in ports if p not in named])
    return [f"{e.rsplit(':', 1)[0]}:{next(spare, 0)}" if e.rsplit(":", 1)[-1] == "0" else e for e in endpoints]


@click.command("router")
@click.option("-l", "--listen", multiple=True, metavar="ENDPOINT",
              help=f"Endpoint to listen on (repeatable) [default: {DEFAULT_ENDPOINT}]; "
                   "tcp/0.0.0.0:7447 to accept other hosts.")
@click.option("-e", "--connect", multiple=True, metavar="ENDPOINT", help="Other routers to connect to.")
@click.option("--zenoh-config", type=click.Path(exists=True, dir_okay=False), default=None,
              help="A zenoh JSON5 config file (TLS, authentication, access control).")
@click.option("--port-file", type=click.Path(dir_okay=False), default=None,
              help="Once listening, write the endpoints to this file, one a line (a port 0 as the port bound).")
def command(listen: tuple[str, ...], connect: tuple[str, ...], zenoh_config: str | None,
            port_file: str | None) -> None:
    """Run a zenoh router until Ctrl-C. Services connect to it in client mode."""
    stop = threading.Event()
    install_stop_handlers(stop)
    session, endpoints = open_router(tuple(listen), tuple(connect), zenoh_config)
    bound = bound_endpoints(endpoints.split(", "), listening_ports() if ":0" in endpoints else [])
    log.info("router %s listening on %s", session.zid(), ", ".join(bound))
    if port_file:
        tmp = Path(f"{port_file}.tmp")
        tmp.write_text("\n".join(bound) + "\n")
        tmp.replace(port_file)  # readers never see half a file
    try:
        stop.wait()
    finally:
        session.close()
        log.info("router stopped")
