"""The zenoh options every command shares, as one click decorator."""

from __future__ import annotations

import functools
import os

import click

from khepera.protocol import DEFAULT_ROBOT, ProtocolError
from khepera.services.node.zconfig import MODES, ZenohOptions


def _parse_cfg(values: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
    out = []
    for item in values:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise click.BadParameter(f"{item!r} is not KEY:JSON5VALUE", param_hint="--cfg")
        out.append((key, value))
    return tuple(out)


def zenoh_options(fn):
    """Adds --robot --mode --connect --listen --zenoh-config --cfg; passes ``zopts: ZenohOptions``."""

    @click.option("--robot", default=lambda: os.environ.get("KHEPERA_ROBOT", DEFAULT_ROBOT), show_default=DEFAULT_ROBOT,
                  help="Robot name: keys live under khepera/<robot>/.")
    @click.option("-m", "--mode", type=click.Choice([m for m in MODES if m != "router"]), default="client",
                  show_default=True, help="zenoh mode of this process.")
    @click.option("-e", "--connect", multiple=True, metavar="ENDPOINT",
                  help="Endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447 "
                       "[default: $KHEPERA_CONNECT or tcp/127.0.0.1:7447].")
    @click.option("-l", "--listen", multiple=True, metavar="ENDPOINT", help="Endpoint to listen on (repeatable).")
    @click.option("--zenoh-config", type=click.Path(exists=True, dir_okay=False), default=None,
                  help="A zenoh JSON5 config file; flags are laid over it.")
    @click.option("--cfg", multiple=True, metavar="KEY:VALUE", help="Set one zenoh config key (JSON5 value).")
    @functools.wraps(fn)
    def wrapper(*args, robot, mode, connect, listen, zenoh_config, cfg, **kwargs):
        try:
            zopts = ZenohOptions(robot=robot, mode=mode, connect=tuple(connect), listen=tuple(listen),
                                 config_file=zenoh_config, extra=_parse_cfg(cfg))
        except (ProtocolError, ValueError) as exc:
            raise click.BadParameter(str(exc)) from None
        return fn(*args, zopts=zopts, **kwargs)

    return wrapper
