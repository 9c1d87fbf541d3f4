"""The view's pure part: what the page is sent (no zenoh, no web server here).

Every message reaches the page as an entry ``[t, suffix, fields]``: ``t`` the
receive time [s, wall clock] (live) or the MCAP ``log_time`` (replay), so keys
stamped on sim time and keys stamped on wall time sort on one clock; the
message's own ``stamp`` stays in its fields. :class:`Coalescer` batches entries
from zenoh callback threads: fast keys keep only their latest message per
batch, the keys the page draws curves or tables from keep every message (up to
a bound). :func:`hello` describes the arena and the robot's sensors.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Iterable
from typing import Any

from khepera.services.robot.constants import ir_table, sensors
from khepera.protocol import TOPICS, Stats

KEEP_ALL = {"learner/step", "episode", "goal"}  # the page needs each one (curves, tables)
BATCH_LIMIT = 2000  # entries of one key per batch (the rest of a burst is dropped, oldest first)
HISTORY = 50_000  # entries kept for a page that connects late
REPLAY_RATE = 40.0  # [Hz] of log time per key: a recording is thinned to this before it is sent
REPLAY_KEEP_ALL = {"episode", "goal"}  # not thinned
VIEW_SUFFIXES = tuple(cls.SUFFIX for cls in TOPICS if cls is not Stats)
Entry = list  # [t (s), suffix, fields]


def parse_hostport(text: str, default_port: int) -> tuple[str, int]:
    """``HOST:PORT``, ``HOST`` or ``:PORT`` to (host, port); ValueError with the reason."""
    host, sep, port = text.strip().rpartition(":")
    if not sep:
        host, port = port, str(default_port)
    host = host.strip("[]") or "127.0.0.1"
    try:
        number = int(port)
    except ValueError:
        raise ValueError(f"{text!r}: the port {port!r} is not a number") from None
    if not 0 <= number <= 65535:
        raise ValueError(f"{text!r}: the port must be 0..65535")
    return host, number


class Coalescer:
    """Thread-safe batches of entries, per key; :meth:`take` empties the batch and extends the history."""

    def __init__(self, history: int = HISTORY):
        self._lock = threading.Lock()
        self._batch: dict[str, Any] = {}
        self.history: deque[Entry] = deque(maxlen=history)
        self.received = 0

    def put(self, t: float, suffix: str, fields: dict[str, Any]) -> None:
        entry = [t, suffix, fields]
        with self._lock:
            self.received += 1
            if suffix in KEEP_ALL:
                self._batch.setdefault(suffix, deque(maxlen=BATCH_LIMIT)).append(entry)
            else:
                self._batch[suffix] = entry

    def take(self) -> list[Entry]:
        with self._lock:
            batch, self._batch = self._batch, {}
        out: list[Entry] = []
        for value in batch.values():
            out.extend(value) if isinstance(value, deque) else out.append(value)
        out.sort(key=lambda e: e[0])
        self.history.extend(out)
        return out


def thin(entries: Iterable[Entry], rate: float = REPLAY_RATE, keep: set[str] = REPLAY_KEEP_ALL) -> list[Entry]:
    """At most ``rate`` entries per second per key (``keep`` keys untouched), in time order."""
    last: dict[str, float] = {}
    out = []
    for e in entries:
        t, suffix = e[0], e[1]
        if suffix not in keep and t - last.get(suffix, -math.inf) < 1.0 / rate:
            continue
        last[suffix] = t
        out.append(e)
    return out


def arena_dict(arena: Any) -> dict[str, Any] | None:
    """The arena as the page draws it (arena frame, metres), or None."""
    if arena is None:
        return None
    return {"name": arena.name, "bounds": [float(v) for v in arena.bounds],
            "segments": [[round(float(v), 5) for v in s] for s in arena.segments],
            "start": [float(v) for v in arena.start], "goal": [float(v) for v in arena.goal]}


def hello(mode: str, robot: str, arena: Any = None, source: str = "") -> dict[str, Any]:
    """The first message of a page's WebSocket: what stays fixed during the session."""
    from khepera.services.robot.constants import BODY_RADIUS

    return {"type": "hello", "mode": mode, "robot": robot, "source": source, "arena": arena_dict(arena),
            "sensors": sensors(), "body_radius": BODY_RADIUS,
            "ir_table": ir_table()}


def recording_entries(path: str) -> list[Entry]:
    """A recording's messages as entries (log time order), thinned for the page."""
    from khepera.protocol.keys import split
    from khepera.tools.record.reader import load_messages

    entries = []
    for key, msgs in load_messages(path).items():
        try:
            _, suffix = split(key)
        except ValueError:
            continue
        if suffix not in VIEW_SUFFIXES:
            continue
        for m in msgs:
            t = m.pop("_log_time")
            entries.append([t, suffix, m])
    entries.sort(key=lambda e: e[0])
    return thin(entries)
