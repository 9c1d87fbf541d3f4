"""The zenoh side of every service: a typed bus on one session, and the service runner.

``Bus`` wraps one zenoh session with the project's codec: ``publish`` encodes,
validates and stamps ``seq`` per key; ``subscribe`` decodes and validates
before a callback sees a message, and counts received / invalid samples per
key (bad input is logged once per key and interval, counted, dropped);
``serve`` answers queryables (each reply names the answering service in
``service``) and always drops the query; ``call`` queries a
service; ``alive`` declares the liveliness token ``<ns>/alive/<service>``.

``run_service`` feeds one queue into one loop that drives a pure
``services.node.core.Core``, publishes its stats once a second, and stops cleanly
on SIGINT / SIGTERM.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import queue
import socket
import signal
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import zenoh

from khepera import protocol as P
from khepera.services.node.core import Core, LogLimiter, ServiceError
from khepera.services.node.zconfig import ZenohOptions, build_config, zenoh_message

log = logging.getLogger("khepera.runtime")


def encoding_of(cls) -> zenoh.Encoding:
    return zenoh.Encoding(P.MSGPACK).with_schema(cls.SCHEMA)


class Bus:
    """One zenoh session with typed publish / subscribe / request."""

    def __init__(self, opts: ZenohOptions, *, service: str = "", express: bool = True, session: Any = None):
        self.opts, self.robot, self.service = opts, opts.robot, service
        self.express = express  # send each put at once (control latency) rather than batch (throughput)
        self._owns_session = session is None  # a bus made by ``share`` leaves the session to its owner
        self.session = session if session is not None else self._open(opts)
        self.counters: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
        self._pubs: dict[str, Any] = {}
        self._seq: dict[str, int] = defaultdict(int)
        self._keep: list[Any] = []
        self._limit = LogLimiter()
        self._lock = threading.Lock()

    @staticmethod
    def _open(opts: ZenohOptions) -> zenoh.Session:
        conf = build_config(opts)  # ZenohConfigError: the user's config, not the network
        try:
            return zenoh.open(conf)
        except zenoh.ZError as exc:
            where = ", ".join(opts.settings().get("connect/endpoints", [])) or "the configured endpoints"
            raise ConnectionError(f"cannot open a zenoh session ({zenoh_message(exc)}); is a router running at "
                                  f"{where}? start one with `khepera router` or use `khepera up`") from None

    def share(self, robot: str, service: str = "") -> Bus:
        """A bus of another robot (keys under ``khepera/<robot>/``) on this bus's session: its own
        publishers, seq counters and counters; closing it undeclares only what it declared."""
        return Bus(replace(self.opts, robot=robot), service=service, express=self.express, session=self.session)

    # -- publishing ---------------------------------------------------------
    def key_of(self, msg: P.Message, key: str | None = None) -> str:
        if key:
            return key
        if isinstance(msg, P.Stats):
            return P.stats_key(msg.service, self.robot)
        return P.key(type(msg), self.robot)

    def publish(self, msg: P.Message, *, key: str | None = None, keep_seq: bool = False) -> bytes:
        """Validate, encode and put ``msg``; ``seq`` counts per key unless ``keep_seq``."""
        k = self.key_of(msg, key)
        with self._lock:
            if keep_seq:
                payload = P.encode(msg)
            else:
                payload = P.encode(msg, seq=self._seq[k])
                self._seq[k] += 1
            pub = self._pubs.get(k)
            if pub is None:
                pub = self._pubs[k] = self.declare_publisher(k, encoding_of(type(msg)))
            pub.put(payload)
            self.counters[k]["published"] += 1
        return payload

    def declare_publisher(self, key: str, encoding: zenoh.Encoding | None = None):
        """A publisher with the bus's QoS (blocking congestion control: nothing dropped; ``express``)."""
        return self.session.declare_publisher(key, encoding=encoding, express=self.express,
                                              congestion_control=zenoh.CongestionControl.BLOCK)

    def put_raw(self, key: str, payload: bytes, encoding: str | None = None, *, schema: str | None = None) -> None:
        """Put bytes as they are (replay, tests); ``schema`` gives them the msgpack encoding of that schema."""
        enc = zenoh.Encoding(P.MSGPACK).with_schema(schema) if schema else zenoh.Encoding(encoding) if encoding else None
        self.session.put(key, payload, encoding=enc)

    # -- subscribing --------------------------------------------------------
    def subscribe(self, cls: type[P.Message], callback: Callable[[P.Message, str], None], *,
                  key: str | None = None) -> None:
        """Call ``callback(msg, key)`` with each valid message; count and drop the rest."""
        key_expr = key or (f"{P.ns(self.robot)}/stats/*" if cls is P.Stats else P.key(cls, self.robot))

        def on_sample(sample: zenoh.Sample) -> None:
            k = str(sample.key_expr)
            c = self.counters[k]
            c["received"] += 1
            try:
                msg = P.decode(cls, sample.payload.to_bytes())
            except P.ProtocolError as exc:
                c["invalid"] += 1
                if self._limit.ok(k):
                    log.warning("dropped an invalid sample on %s (%d so far): %s", k, c["invalid"], exc)
                return
            callback(msg, k)

        self._keep.append(self.session.declare_subscriber(key_expr, on_sample))

    def subscribe_raw(self, key_expr: str, callback: Callable[[str, bytes, str, int], None]) -> None:
        """``callback(key, payload, encoding, recv_ns)`` for every sample, undecoded."""

        def on_sample(sample: zenoh.Sample) -> None:
            recv = time.time_ns()
            callback(str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding), recv)

        self._keep.append(self.session.declare_subscriber(key_expr, on_sample))

    # -- requests -----------------------------------------------------------
    def serve(self, cls: type[P.Request], handler: Callable[[P.Request], dict], *,
              via: Callable[[Callable[[], None]], None] | None = None) -> None:
        """Answer ``<ns>/<cls.SUFFIX>``; ``via`` runs the answer elsewhere (the service loop)."""
        key_expr = P.key(cls, self.robot)
        tag = {"service": self.service} if self.service else {}  # every reply names the service that answered

        def answer(query: zenoh.Query) -> None:
            with query:  # a query is finalised only when dropped
                payload = query.payload.to_bytes() if query.payload is not None else b""
                try:
                    req = P.decode(cls, payload) if payload else P.from_dict(cls, {})
                    reply = P.reply_ok(**{**handler(req), **tag})
                except (P.ProtocolError, ServiceError) as exc:
                    self.counters[key_expr]["errors"] += 1
                    reply = P.pack({"ok": False, "error": str(exc), **tag})
                except Exception as exc:  # a handler bug must not kill the service
                    log.exception("request on %s failed", key_expr)
                    reply = P.pack({"ok": False, "error": f"internal error: {type(exc).__name__}: {exc}", **tag})
                query.reply(key_expr, reply)
                self.counters[key_expr]["served"] += 1

        def on_query(query: zenoh.Query) -> None:
            if via is None:
                answer(query)
            else:
                via(lambda: answer(query))

        self._keep.append(self.session.declare_queryable(key_expr, on_query))

    def call(self, request: P.Request, *, timeout: float = 5.0, all_servers: bool = False) -> list[dict]:
        """Query a service; one reply dict per answering server (empty if none answered)."""
        return [r for _, r in self.call_from(request, timeout=timeout, all_servers=all_servers)]

    def call_from(self, request: P.Request, *, timeout: float = 5.0,
                  all_servers: bool = False) -> list[tuple[str, dict]]:
        """Like :meth:`call`, each reply with the zenoh id of the session that sent it ('' if unknown).

        A request with a ``check`` field (srv/reset) is all or nothing: every server first checks it
        (``check=true``, nothing changes), and it is sent for real only when all of them accept; else the
        replies are the refusals, and the servers that would have accepted say they did nothing."""
        if getattr(request, "check", None) is False:
            checks = self._query(replace(request, check=True), timeout, all_servers)
            if not all(r.get("ok") for _, r in checks):
                return [(z, r if not r.get("ok") else {"ok": False, "service": r.get("service", ""),
                                                       "error": "not carried out: another server refused"})
                        for z, r in checks]
        return self._query(request, timeout, all_servers)

    def _query(self, request: P.Request, timeout: float, all_servers: bool) -> list[tuple[str, dict]]:
        key_expr = P.key(type(request), self.robot)
        target = zenoh.QueryTarget.ALL if all_servers else zenoh.QueryTarget.BEST_MATCHING
        replies = self.session.get(key_expr, payload=P.encode(request), target=target, timeout=timeout,
                                   encoding=encoding_of(type(request)),
                                   consolidation=zenoh.ConsolidationMode.NONE)  # servers reply on one key
        out = []
        for reply in replies:
            zid = str(getattr(reply.replier_id, "zid", reply.replier_id) or "")  # an EntityGlobalId from zenoh 1.1
            if reply.ok is None:
                out.append((zid, {"ok": False, "error": "error reply"}))
                continue
            try:
                out.append((zid, P.decode_reply(reply.ok.payload.to_bytes())))
            except P.ProtocolError as exc:
                out.append((zid, {"ok": False, "error": f"undecodable reply: {exc}"}))
        return out

    # -- liveliness ---------------------------------------------------------
    def alive(self, service: str) -> None:
        self._keep.append(self.session.liveliness().declare_token(P.alive_key(service, self.robot)))

    def alive_services(self, robot: str = "*", timeout: float = 1.0) -> list[tuple[str, str]]:
        """(robot, service) pairs with a liveliness token now."""
        out = []
        for reply in self.session.liveliness().get(P.alive_pattern(robot), timeout=timeout):
            if reply.ok is not None:
                parts = str(reply.ok.key_expr).split("/")
                out.append((parts[1], parts[3]))
        return sorted(set(out))

    def watch_alive(self, callback: Callable[[str, bool], None], robot: str = "*") -> None:
        """``callback(key, alive)`` for current tokens, then as they come and go."""

        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        self._keep.append(self.session.liveliness().declare_subscriber(P.alive_pattern(robot), on_sample,
                                                                         history=True))

    def snapshot(self) -> dict[str, dict[str, int]]:
        return {k: dict(v) for k, v in self.counters.items()}

    def close(self) -> None:
        for obj in reversed(self._keep):
            try:
                obj.undeclare()
            except Exception:  # already undeclared or session gone
                pass
        self._keep.clear()
        for pub in self._pubs.values():
            try:
                pub.undeclare()
            except Exception:
                pass
        self._pubs.clear()
        if self._owns_session:
            self.session.close()

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def valid_key_expr(text: str) -> bool:
    """Whether zenoh takes ``text`` as a canonical key expression (``a/*/b``, ``a/**``; not ``a//b``, ``**/**``)."""
    try:
        zenoh.KeyExpr(text)
    except (zenoh.ZError, ValueError, TypeError):
        return False
    return True


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_stop_target: list[threading.Event] = []  # the event the last install_stop_handlers call named (empty: no call yet)


def install_stop_handlers(stop: threading.Event) -> None:
    """SIGINT and SIGTERM set ``stop`` (main thread only).

    Two paths, so a stop signal is never lost: the Python-level handler, and the signal's number written by
    CPython's C-level handler to a wakeup pipe that a small thread reads. CPython runs Python-level handlers
    only in the main thread, and a signal the kernel hands to another thread (one of zenoh's) is only flagged;
    a driver was seen in CI to loop 20 s after its SIGTERM with the flag never acted on, its stop unset. The C
    handler writes the pipe in whichever thread takes the signal."""
    if threading.current_thread() is not threading.main_thread():
        return
    first = not _stop_target
    _stop_target[:] = [stop]
    for sig in STOP_SIGNALS:
        signal.signal(sig, lambda *_: stop.set())
    if first:  # one pipe and one watcher per process
        read_fd, write_fd = os.pipe()
        os.set_blocking(write_fd, False)  # the C handler must never block
        signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
        threading.Thread(target=_watch_wakeup, args=(read_fd,), name="stop-signals", daemon=True).start()


def _watch_wakeup(read_fd: int) -> None:
    """Set the stop event for every SIGINT / SIGTERM number the wakeup pipe carries."""
    while True:
        try:
            data = os.read(read_fd, 64)
        except OSError:
            return
        if not data:
            return
        if any(b in STOP_SIGNALS for b in data) and _stop_target:
            _stop_target[0].set()


@dataclass(frozen=True, slots=True)
class Call:
    """A queue item: run ``fn`` in the service loop, then set ``done`` (a request being answered)."""

    fn: Callable[[], None]
    done: threading.Event


class ServiceRunner:
    """Drives one pure core from one queue: messages, queries and ticks in one thread.

    The inbox holds messages (``P.Message``) and ``Call`` items; it is a
    ``SimpleQueue`` (a third of ``queue.Queue``'s hand-over cost between the
    zenoh callback thread and the loop), bounded by counting what it drops.
    """

    STATS_PERIOD = 1.0  # [s]
    QUEUE_SIZE = 10000

    def __init__(self, core: Core, bus: Bus, stop: threading.Event | None = None, params: dict | None = None):
        self.core, self.bus = core, bus
        self.params = params if params is not None else _config_map(core)
        self.stop = stop or threading.Event()
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.dropped = 0
        self.core_errors = 0
        self._limit = LogLimiter()

    def _enqueue(self, item: P.Message | Call) -> None:
        if self.inbox.qsize() >= self.QUEUE_SIZE:
            self.dropped += 1
            return
        self.inbox.put(item)

    def declare(self) -> None:
        for cls in self.core.inputs:
            self.bus.subscribe(cls, lambda msg, k: self._enqueue(msg))
        for cls, handler in self.core.requests().items():
            self.bus.serve(cls, handler, via=self._run_in_loop)
        self.bus.serve(P.ParamsRequest, lambda req: {"params": self.params})  # read-only: no need for the loop
        self.bus.alive(self.core.name)

    def _run_in_loop(self, fn: Callable[[], None]) -> None:
        done = threading.Event()
        self._enqueue(Call(fn, done))
        done.wait(timeout=10.0)

    def emit(self, msgs: list[P.Message]) -> None:
        for msg in msgs:
            try:
                self.bus.publish(msg)
            except P.ProtocolError as exc:  # a core bug: say it, keep running
                log.error("%s produced an invalid message: %s", self.core.name, exc)

    def _handle(self, item: P.Message | Call) -> None:
        if isinstance(item, Call):
            try:
                item.fn()
            finally:
                item.done.set()
        else:
            self.emit(self._guarded(self.core.on_message, item, time.time()))

    def _guarded(self, fn: Callable[..., list[P.Message]], *args: Any) -> list[P.Message]:
        """A core that raises on one input is a bug to report, not a reason to stop the robot's stack."""
        try:
            return fn(*args)
        except Exception:
            self.core_errors += 1
            if self._limit.ok(fn.__name__):
                log.exception("%s.%s failed (%d so far); the service goes on", self.core.name, fn.__name__,
                              self.core_errors)
            return []

    def publish_stats(self) -> None:
        counters: dict[str, Any] = {"pid": os.getpid(), "host": socket.gethostname(), "queue_dropped": self.dropped,
                                    "core_errors": self.core_errors,
                                    "keys": self.bus.snapshot()}
        counters.update(self.core.stats())
        self.bus.publish(P.Stats(stamp=time.time(), service=self.core.name, counters=counters))

    def loop(self) -> None:
        period = self.core.tick_period
        next_tick = time.monotonic() + (period or 0.0)
        next_stats = time.monotonic() + self.STATS_PERIOD
        while not self.stop.is_set():
            now = time.monotonic()
            wait = min(next_stats, next_tick if period else next_stats) - now
            try:
                self._handle(self.inbox.get(timeout=max(0.0, min(wait, 0.1))))
            except queue.Empty:
                pass
            now = time.monotonic()
            if period and now >= next_tick:
                next_tick = max(next_tick + period, now)
                self.emit(self._guarded(self.core.on_tick, time.time()))
            if now >= next_stats:
                next_stats = now + self.STATS_PERIOD
                self.publish_stats()

    def run(self) -> None:
        self.declare()
        log.info("%s running on %s", self.core.name, P.ns(self.bus.robot))
        try:
            self.loop()
        finally:
            self.emit(self.core.on_stop(time.time()))
            log.info("%s stopped", self.core.name)


def _config_map(core: Core) -> dict:
    """A core's ``config`` dataclass as a plain map (srv/params when the command gave none)."""
    config = getattr(core, "config", None)
    return dataclasses.asdict(config) if dataclasses.is_dataclass(config) else {}


def run_service(core: Core, opts: ZenohOptions, stop: threading.Event | None = None,
                params: dict | None = None) -> None:
    """Open a session, run ``core`` until SIGINT / SIGTERM (or ``stop``), close cleanly;
    ``params`` (the effective parameters) answer srv/params."""
    stop = stop or threading.Event()
    install_stop_handlers(stop)
    with Bus(opts, service=core.name) as bus:
        ServiceRunner(core, bus, stop, params).run()
