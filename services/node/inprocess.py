"""The service cores wired in one process, in lockstep: the zenoh runner's data path without zenoh.

``InProcessBus(cores)`` delivers every message a core returns to the cores
whose ``inputs`` take it, in the order they were published (one FIFO queue),
and serves requests (``srv/*``) by calling the cores' handlers. What it keeps
from ``services/node/runtime.py`` (``Bus`` and ``ServiceRunner``):

- publish: each message is validated like ``P.encode`` does before a put (the
  same field checks, with ``seq`` counted per publisher and key, from 0); an
  invalid message is a core bug: logged, counted, dropped. A bus built with
  ``validate=False`` (the bench's, whose cores' messages the validating bus
  passes unchanged) only stamps ``seq`` on a copy: nothing is checked there,
  an invalid message is delivered as it is;
- receive: subscribers get the validated message object (what ``P.decode``
  returns on the other side; there are no bytes to decode, so nothing is invalid),
  or with ``validate=False`` the stamped copy;
- a core that raises is logged (rate-limited), counted in ``core_errors`` and
  goes on, unless the bus was built with ``guard=False`` (the bench wants the bug);
- ticks: ``advance(dt)`` moves the bus clock and calls ``on_tick`` of each core
  with a ``tick_period`` whose period is due;
- requests: validated, answered ``{"ok": true, ...}`` or ``{"ok": false, "error"}``
  by every core that serves them (the runner's ``all_servers`` query).

There is no msgpack and no thread: ``run(until)`` delivers until the queue is
empty or a published message satisfies ``until``; ``taps`` see every message
as it is published, with the publishing core's name (the bench's probes, like
a recorder).
"""

from __future__ import annotations

import logging
from collections import Counter, defaultdict, deque
from collections.abc import Callable, Iterable
from typing import Any

from khepera import protocol as P
from khepera.protocol.codec import checked, to_dict
from khepera.protocol.compiled import compiled

from khepera.services.node.core import Core, LogLimiter, ServiceError

log = logging.getLogger("khepera.inprocess")
Tap = Callable[[P.Message, str], None]  # (message, name of the publishing core)


def stamped(msg: P.Message, seq: int) -> P.Message:
    """``msg`` with ``seq``, validated as the runner's encode validates it (raises ProtocolError)."""
    data = dict(vars(msg))  # the field values; the validators accept tuples where the wire has lists
    data["seq"] = seq
    c = compiled(type(msg))
    return c.build(c.values(data))  # as from_dict builds it: without __init__ where that is safe


def with_seq(msg: P.Message, seq: int) -> P.Message:
    """``msg`` with ``seq``, not validated: a copy of its fields (the messages are plain frozen dataclasses)."""
    out = _new(type(msg))
    fields = out.__dict__
    fields.update(msg.__dict__)
    fields["seq"] = seq
    return out


_new = object.__new__


class InProcessBus:
    """Cores in one process: lockstep delivery by declared inputs, requests by declared handlers."""

    def __init__(self, cores: Iterable[Core], *, guard: bool = True, validate: bool = True,
                 robot: str = P.DEFAULT_ROBOT):
        self.cores = list(cores)
        self.robot, self.guard, self.validate = robot, guard, validate
        self._stamp = stamped if validate else with_seq  # with_seq: seq only, no check (module docstring)
        self.now = 0.0  # [s] the bus clock given to the cores
        self.queue: deque[P.Message] = deque()
        self.taps: list[Tap] = []
        self.counters: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
        self.core_errors = 0
        self._routes = {cls: [c for c in self.cores if cls in c.inputs] for cls in P.TOPICS}
        self._seq: dict[tuple[str, str], int] = defaultdict(int)
        self._published: Counter[str] = Counter()
        self._received: Counter[str] = Counter()
        self._next_tick = [c.tick_period for c in self.cores]  # [s] per core (None: never ticked); copies keep it
        self._keys = {cls: P.key(cls, robot) for cls in P.TOPICS if cls is not P.Stats}
        self._limit = LogLimiter()

    # -- publishing ---------------------------------------------------------
    def key_of(self, msg: P.Message) -> str:
        if isinstance(msg, P.Stats):
            return P.stats_key(msg.service, self.robot)
        return self._keys[type(msg)]

    def publish(self, msgs: Iterable[P.Message], source: str = "") -> list[P.Message]:
        """Validate (unless ``validate=False``) and stamp ``seq`` per (source, key), queue for delivery; returns
        what was queued."""
        out = []
        stamp, keys, seqs, taps = self._stamp, self._keys, self._seq, self.taps
        for msg in msgs:
            k = keys.get(type(msg)) or self.key_of(msg)
            n = seqs[source, k]
            try:
                msg = stamp(msg, n)
            except P.ProtocolError as exc:  # a core bug: say it, keep running
                self.counters[k]["invalid_published"] += 1
                log.error("%s produced an invalid message: %s", source or "a caller", exc)
                continue
            seqs[source, k] = n + 1
            self._published[k] += 1
            self.queue.append(msg)
            out.append(msg)
            for tap in taps:
                tap(msg, source)
        return out

    # -- delivery -----------------------------------------------------------
    def _guarded(self, core: Core, fn: Callable[..., list[P.Message]], *args: Any) -> list[P.Message]:
        if not self.guard:
            return fn(*args)
        try:
            return fn(*args)
        except Exception:  # as the runner: a core bug is reported, the others go on
            self.core_errors += 1
            if self._limit.ok(f"{core.name}.{fn.__name__}"):
                log.exception("%s.%s failed (%d so far); the bus goes on", core.name, fn.__name__, self.core_errors)
            return []

    def deliver(self, msg: P.Message) -> list[P.Message]:
        """Hand one message to its subscribers; returns what they published."""
        kind = type(msg)
        cores = self._routes.get(kind)
        if not cores:
            return []
        self._received[self._keys.get(kind) or self.key_of(msg)] += len(cores)
        out: list[P.Message] = []
        now, guard = self.now, self.guard
        for core in cores:
            res = self._guarded(core, core.on_message, msg, now) if guard else core.on_message(msg, now)
            if res:
                out += self.publish(res, core.name)
        return out

    def run(self, until: Callable[[P.Message], bool] | None = None, limit: int = 1_000_000) -> bool:
        """Deliver queued messages in order; True as soon as a message published meanwhile satisfies ``until``."""
        queue, deliver = self.queue, self.deliver
        for _ in range(limit):
            if not queue:
                return False
            out = deliver(queue.popleft())
            if until is not None and out:
                for m in out:
                    if until(m):
                        return True
        raise RuntimeError(f"the bus delivered {limit} messages without settling: a loop without a stop")

    def clear(self) -> int:
        """Drop what is queued (a stopped stack between phases); returns how many."""
        n = len(self.queue)
        self.queue.clear()
        return n

    # -- clock --------------------------------------------------------------
    def advance(self, dt: float) -> None:
        """Move the clock by ``dt`` seconds and run the ticks that fall due (their outputs are queued)."""
        self.now += dt
        for i, core in enumerate(self.cores):
            due = self._next_tick[i]
            if due is not None and self.now >= due - 1e-9:  # a clock summed from 0.1 s steps lags by ulps
                self._next_tick[i] = max(due + core.tick_period, self.now)
                self.publish(self._guarded(core, core.on_tick, self.now), core.name)

    def stop(self) -> None:
        """Every core's ``on_stop``; the outputs are queued."""
        for core in self.cores:
            self.publish(self._guarded(core, core.on_stop, self.now), core.name)

    # -- requests -----------------------------------------------------------
    def call(self, request: P.Request) -> list[dict]:
        """One reply per core serving ``type(request)`` (empty if none does)."""
        replies = []
        for core in self.cores:
            handler = core.requests().get(type(request))
            if handler is not None:
                replies.append(self._answer(core, handler, request))
        return replies

    def _answer(self, core: Core, handler, request: P.Request) -> dict:
        key = P.key(type(request), self.robot)
        self.counters[key]["served"] += 1
        try:
            return {"ok": True, **handler(type(request)(**checked(type(request), to_dict(request))))}
        except (P.ProtocolError, ServiceError) as exc:
            self.counters[key]["errors"] += 1
            return {"ok": False, "error": str(exc)}
        except Exception as exc:  # a handler bug must not stop the others (runtime.Bus.serve)
            if not self.guard:
                raise
            log.exception("request %s on %s failed", key, core.name)
            return {"ok": False, "error": f"internal error: {type(exc).__name__}: {exc}"}

    def snapshot(self) -> dict[str, dict[str, int]]:
        """Per key: published, received (deliveries), invalid_published; per request key: served, errors."""
        out = {k: dict(v) for k, v in self.counters.items()}
        for name, counts in (("published", self._published), ("received", self._received)):
            for k, n in counts.items():
                out.setdefault(k, {})[name] = n
        return out

