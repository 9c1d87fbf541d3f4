"""``khepera router``: a zenoh session in router mode (no zenohd needed)."""

from __future__ import annotations

import json
import logging
import threading

import click

from khepera.services.runtime import install_stop_handlers
from khepera.services.zconfig import DEFAULT_ENDPOINT, ZenohOptions, build_config, zenoh_message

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


@click.command("router")
@click.option("-l", "--listen", multiple=True, metavar="ENDPOINT",
              help=f"Endpoint to listen on (repeatable) [default: {DEFAULT_ENDPOINT}]; "
                   "tcp/0.0.0.0:7447 to accept other hosts.")
@click.option("-e", "--connect", multiple=True, metavar="ENDPOINT", help="Other routers to connect to.")
@click.option("--zenoh-config", type=click.Path(exists=True, dir_okay=False), default=None,
              help="A zenoh JSON5 config file (TLS, authentication, access control).")
def command(listen: tuple[str, ...], connect: tuple[str, ...], zenoh_config: str | None) -> None:
    """Run a zenoh router until Ctrl-C. Services connect to it in client mode."""
    stop = threading.Event()
    install_stop_handlers(stop)
    session, endpoints = open_router(tuple(listen), tuple(connect), zenoh_config)
    log.info("router %s listening on %s", session.zid(), endpoints)
    try:
        stop.wait()
    finally:
        session.close()
        log.info("router stopped")
