"""``khepera bridge``: the stack live in Foxglove, through a Foxglove WebSocket server (foxglove-sdk).

Every key is a JSON channel with its JSON Schema from ``protocol/`` (plots,
raw messages); poses, IR, goal, arena and the learner's map are also standard
Foxglove channels (``tools/record/foxglove.py``, the same mapping the recorder
uses). Fast keys are sent at most ``--max-rate`` times a second each; the
goal, episodes and the learner's map always.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import click

from khepera.tools.cli.zopts import zenoh_options

log = logging.getLogger("khepera.bridge")
ALWAYS = {"goal", "episode", "learner/map"}


class Bridge:
    """Decoded messages in (any thread), Foxglove channels out; one lock keeps channel creation single."""

    def __init__(self, context: Any, mapper: Any, max_rate: float = 30.0,  # [Hz] per key, 0: every message
                 clock: Callable[[], int] = time.time_ns):  # [ns]
        self.context, self.mapper, self.clock = context, mapper, clock
        self.period_ns = int(1e9 / max_rate) if max_rate > 0 else 0
        self._channels: dict[str, Any] = {}
        self._last: dict[str, int] = {}
        self._lock = threading.Lock()
        self.sent = 0

    def _channel(self, topic: str, encoding: str, schema: Callable[[], tuple[str, str, bytes]]) -> Any:
        """The channel of ``topic``, made on first use with ``schema()`` = (name, schema encoding, data)."""
        import foxglove

        ch = self._channels.get(topic)
        if ch is None:
            name, schema_encoding, data = schema()
            ch = self._channels[topic] = foxglove.Channel(
                topic, schema=foxglove.Schema(name=name, encoding=schema_encoding, data=data),
                message_encoding=encoding, context=self.context)
        return ch

    def _due(self, key: str, suffix: str, now: int) -> bool:
        if not self.period_ns or suffix in ALWAYS:
            return True
        last = self._last.get(key)
        if last is not None and 0 <= now - last < self.period_ns:
            return False
        self._last[key] = now
        return True

    def on_message(self, cls: type, msg: Any, key: str) -> None:
        from khepera.protocol import to_dict
        from khepera.protocol.jsonschema import json_schema
        from khepera.tools.record.foxglove import schema_of

        now = self.clock()
        with self._lock:
            if not self._due(key, cls.SUFFIX, now):
                return
            fields = to_dict(msg)
            self._channel(key, "json", lambda: (cls.SCHEMA, "jsonschema", json.dumps(json_schema(cls)).encode())) \
                .log(fields, log_time=now)
            for topic, fox in self.mapper.map(key, fields, now):
                self._channel(topic, "protobuf", lambda f=fox: schema_of(f)).log(fox.encode(), log_time=now)
            self.sent += 1


def ws_address(text: str) -> tuple[str, int]:
    from khepera.tools.view.model import parse_hostport

    try:
        return parse_hostport(text, 8765)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--ws") from None


@click.command("bridge")
@zenoh_options
@click.option("--ws", default="127.0.0.1:8765", show_default=True, metavar="HOST:PORT",
              help="Where the Foxglove WebSocket server listens (loopback unless you say otherwise).")
@click.option("--arena", default=None, help="Arena whose walls to send (the sim's --arena).")
@click.option("--max-rate", type=click.FloatRange(min=0.0), default=30.0, show_default=True,
              help="Messages per second per fast key (0: all).")
def command(zopts, ws, arena, max_rate) -> None:
    """Serve the robot's keys to Foxglove (open ws://HOST:PORT in the app; layout: docs/foxglove/khepera.json)."""
    import foxglove

    from khepera.protocol import TOPICS
    from khepera.services.node.runtime import Bus, install_stop_handlers
    from khepera.tools.record.foxglove import FoxgloveMapper
    from khepera.tools.cli.args import load_arena_option

    host, port = ws_address(ws)
    mapper = FoxgloveMapper(load_arena_option(arena))
    context = foxglove.Context()
    stop = threading.Event()
    install_stop_handlers(stop)
    try:
        server = foxglove.start_server(name="khepera", host=host, port=port, context=context)
    except Exception as exc:  # the SDK raises its own error types for a busy or bad address
        raise click.ClickException(f"cannot serve Foxglove on {host}:{port}: {exc}") from None
    bridge = Bridge(context, mapper, max_rate)
    try:
        with Bus(zopts, service="bridge") as bus:
            for cls in TOPICS:
                bus.subscribe(cls, lambda msg, key, c=cls: bridge.on_message(c, msg, key))
            bus.alive("bridge")
            click.echo(f"khepera bridge: Foxglove WebSocket on ws://{host}:{server.port}", err=True)
            stop.wait()
    finally:
        server.stop()
