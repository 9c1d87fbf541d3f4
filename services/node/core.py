"""The shape of a service's pure logic, and a test double that drives it.

A service core has no zenoh, no globals and no ``print``. The runner
(``services/node/runtime.py``) subscribes to the core's ``inputs``, decodes and
validates each sample, and calls ``on_message``; it calls ``on_tick`` every
``tick_period`` seconds; it serves ``requests()`` as queryables; it publishes
every message the core returns (setting ``seq`` per key) and, on shutdown,
what ``on_stop`` returns.
"""

from __future__ import annotations

import logging
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

from khepera.protocol import KheperaError, Message, Request


class ServiceError(KheperaError):
    """Raised by a request handler: the reply is ``{"ok": false, "error": str(exc)}``."""


Handler = Callable[[Any], dict]


class LogLimiter:
    """At most one log line per key per ``period`` seconds; counts the lines it held back."""

    def __init__(self, period: float = 5.0, clock: Callable[[], float] = time.monotonic):
        self.period, self.clock = period, clock
        self._last: dict[str, float] = {}
        self.held: dict[str, int] = defaultdict(int)

    def ok(self, key: str = "", now: float | None = None) -> bool:
        now = self.clock() if now is None else now
        last = self._last.get(key)
        if last is not None and now - last < self.period:
            self.held[key] += 1
            return False
        self._last[key] = now
        return True

    def warn(self, logger: logging.Logger, key: str, now: float | None, fmt: str, *args: object) -> None:
        """``logger.warning`` unless held back; a line that follows held ones says how many."""
        if self.ok(key, now):
            more = f" (+{self.held.pop(key)} more)" if self.held.get(key) else ""
            logger.warning(fmt + more, *args)


class Core:
    """Base class of a service core; override what the service needs."""

    name: str = "service"
    inputs: tuple[type[Message], ...] = ()
    tick_period: float | None = None

    def on_message(self, msg: Message, now: float) -> list[Message]:
        return []

    def on_tick(self, now: float) -> list[Message]:
        return []

    def on_stop(self, now: float) -> list[Message]:
        return []

    def requests(self) -> dict[type[Request], Handler]:
        return {}

    def stats(self) -> dict[str, Any]:
        return {}


class FakeBus:
    """Drives a core without zenoh (like dora's MockNode): feed messages, collect outputs."""

    def __init__(self, core: Core):
        self.core = core
        self.outputs: list[Message] = []

    def send(self, msg: Message, now: float = 0.0) -> list[Message]:
        assert isinstance(msg, self.core.inputs), f"{self.core.name} does not subscribe to {type(msg).__name__}"
        out = self.core.on_message(msg, now)
        self.outputs.extend(out)
        return out

    def tick(self, now: float = 0.0) -> list[Message]:
        out = self.core.on_tick(now)
        self.outputs.extend(out)
        return out

    def call(self, request: Request) -> dict:
        handler = self.core.requests()[type(request)]
        try:
            return {"ok": True, **handler(request)}
        except ServiceError as exc:
            return {"ok": False, "error": str(exc)}

    def of_type(self, cls: type[Message]) -> list[Message]:
        return [m for m in self.outputs if isinstance(m, cls)]
