"""``khepera view [RECORDING]``: the live page (zenoh → WebSocket → browser), or a recording played back."""

from __future__ import annotations

import asyncio
import logging
import time

import click

from khepera.tools.cli.args import load_arena_option, require_mcap
from khepera.tools.cli.zopts import zenoh_options

log = logging.getLogger("khepera.view")
DEFAULT_HTTP = "127.0.0.1:8080"


def http_address(text: str) -> tuple[str, int]:
    from khepera.tools.view.model import parse_hostport

    try:
        return parse_hostport(text, 8080)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--http") from None


def _recording(path: str, arena_name: str | None):
    from khepera.tools.record.reader import read_metadata
    from khepera.tools.view.model import recording_entries

    require_mcap(path)
    try:
        entries = recording_entries(path)
        meta = read_metadata(path)
    except (ValueError, OSError) as exc:
        raise click.ClickException(f"cannot read {path}: {exc}") from None
    if not entries:
        raise click.ClickException(f"{path}: no messages of the stack to show")
    arena = arena_name or meta.get("run", {}).get("arena")
    return entries, load_arena_option(arena), meta.get("run", {}).get("robot", "k1")


def _subscribe(bus, coalescer) -> None:
    from khepera.protocol import TOPICS, Stats, to_dict

    for cls in TOPICS:
        if cls is not Stats:
            bus.subscribe(cls, lambda msg, key, s=cls.SUFFIX: coalescer.put(time.time(), s, to_dict(msg)))


@click.command("view")
@zenoh_options
@click.argument("recording", required=False, type=click.Path(exists=True, dir_okay=False))
@click.option("--http", "http", default=DEFAULT_HTTP, show_default=True, metavar="HOST:PORT",
              help="Where the page is served (loopback unless you say otherwise; port 0: any free port).")
@click.option("--arena", default=None,
              help="Arena to draw (the sim's --arena) [live: none, the learner's bounds; replay: the recording's].")
def command(zopts, recording, http, arena) -> None:
    """Show the robot live in a browser page, or play RECORDING (an MCAP file) on the same page."""
    from khepera.tools.view.model import Coalescer, hello
    from khepera.tools.view.server import ViewServer

    host, port = http_address(http)

    def announce(url: str) -> None:
        click.echo(f"khepera view: open {url}", err=True)

    if recording:
        entries, arena_obj, robot = _recording(recording, arena)
        server = ViewServer(hello("replay", robot, arena_obj, recording), recording=entries)
        _serve(server, host, port, announce)
        return
    from khepera.services.node.runtime import Bus

    arena_obj = load_arena_option(arena)
    coalescer = Coalescer()
    with Bus(zopts, service="view") as bus:
        _subscribe(bus, coalescer)
        bus.alive("view")
        _serve(ViewServer(hello("live", zopts.robot, arena_obj), coalescer=coalescer), host, port, announce)


def _serve(server, host: str, port: int, announce) -> None:
    try:
        asyncio.run(server.run(host, port, announce))
    except OSError as exc:
        raise click.ClickException(f"cannot serve on {host}:{port}: {exc.strerror or exc}") from None
