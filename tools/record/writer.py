"""The MCAP recorder's pure part: samples in, an indexed, lossless MCAP file out.

One channel per zenoh key, one ``jsonschema`` schema per schema name (generated
from the protocol), ``log_time`` = receive time, ``publish_time`` = the message's
``stamp``, ``sequence`` = its ``seq``. Payloads are kept as the raw msgpack bytes,
or transcoded to json (``json=True``) so Foxglove can plot them; with ``foxglove``
(a ``tools.record.foxglove.FoxgloveMapper``) the standard Foxglove channels of the
bridge are written alongside, protobuf, same ``log_time``. The open chunk
is flushed every ``flush_period``, so a killed recorder loses about that much.

Threads: every public method takes an internal lock, so zenoh callback threads
may call :meth:`Recorder.on_sample` directly; a single consumer thread is faster.
"""

from __future__ import annotations

import base64
import json as jsonlib
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import IO, Any

import orjson
from mcap.writer import CompressionType

from khepera.protocol import BY_SCHEMA, Message, ProtocolError, message_type, to_dict, unpack
from khepera.protocol.compiled import compiled
from khepera.protocol.errors import KheperaError
from khepera.protocol.fields import specs
from khepera.protocol.jsonschema import json_schema

from khepera.tools.record.chunk_writer import ChunkWriter
from khepera.tools.record.meta import standard_metadata, strings  # noqa: F401 (standard_metadata: re-exported)
from khepera.tools.record.reader import JSON, MSGPACK, SeqGaps

PROFILE = "khepera"
LIBRARY = "khepera-somq recorder"
COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
U64 = (1 << 64) - 1


class RecordError(KheperaError):
    """The recording cannot go on (unwritable path, disk full); says what was saved."""

    def __init__(self, message: str, summary: RecordSummary | None = None):
        super().__init__(message)
        self.summary = summary


@dataclass(frozen=True)
class RecordSummary:
    path: str
    messages: int
    per_key: dict[str, int]
    gaps: dict[str, int]  # missing messages per key, from seq (per source on cmd/wheels)
    invalid: int  # payloads that failed to decode (kept raw)
    unknown: int  # samples of no known schema (kept raw)
    duration: float  # [s] first to last receive time
    saved: int  # messages up to the last flush
    error: str = ""

    @property
    def total_gaps(self) -> int:
        return sum(self.gaps.values())

    def format(self) -> str:
        lines = [f"{self.path}: {self.messages} messages in {self.duration:.1f} s, "
                 f"{self.total_gaps} missing (seq gaps), {self.invalid} invalid, {self.unknown} unknown"]
        lines += [f"  {k}: {n}" + (f", {self.gaps[k]} missing" if self.gaps.get(k) else "")
                  for k, n in sorted(self.per_key.items())]
        if self.error:
            lines.append(f"error: {self.error}")
        return "\n".join(lines)


@dataclass
class _Counts:
    messages: int = 0
    invalid: int = 0
    unknown: int = 0
    saved: int = 0
    first_ns: int | None = None
    last_ns: int = 0
    per_key: dict[str, int] = field(default_factory=lambda: defaultdict(int))


class _Route:
    """How the samples of one (key, schema name) are recorded."""

    __slots__ = ("schema", "build", "values", "channel", "by_source")

    def __init__(self, schema: str, build: Callable[[dict[str, Any]], Message] | None,
                 values: Callable[[Any], dict[str, Any]] | None, by_source: bool):
        self.schema = schema
        self.build = build  # None: no known schema, kept raw
        self.values = values  # the compiled validator
        self.channel = 0  # of the valid samples, registered with the first one
        self.by_source = by_source  # seq runs per (key, source) (cmd/wheels)


class Recorder:
    """Writes samples to ``out`` (a path or a binary stream); see the module docstring."""

    def __init__(self, out: str | IO[bytes], *, json: bool = False, metadata: dict[str, dict[str, Any]] | None = None,
                 compression: str = "zstd", flush_period: float = 1.0,  # [s]
                 clock: Callable[[], int] = time.time_ns, chunk_size: int = 1 << 20,  # [bytes]
                 foxglove: Any = None):  # a tools.record.foxglove.FoxgloveMapper: also write the standard channels
        if compression not in COMPRESSION:
            raise RecordError(f"unknown compression {compression!r}; use one of {sorted(COMPRESSION)}")
        self.path = out if isinstance(out, str) else getattr(out, "name", "<stream>")
        self.json = json
        self.foxglove = foxglove
        self._flush_ns = int(flush_period * 1e9)
        self._clock = clock
        self._lock = threading.Lock()
        self._counts = _Counts()
        self._gaps = SeqGaps()
        self._types: dict[tuple[str, str | None], type[Message] | None] = {}
        self._routes: dict[tuple[str, str | None], _Route] = {}
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str, str], int] = {}
        self._error = ""
        self._summary: RecordSummary | None = None
        self._stream, self._owned = self._open(out)
        self._writer = ChunkWriter(self._stream, chunk_size=chunk_size, compression=COMPRESSION[compression],
                                   enable_data_crcs=True)  # so readers can tell a damaged data section
        try:
            with self._guard("starting"):
                self._writer.start(profile=PROFILE, library=LIBRARY)
                for name, data in (metadata or {}).items():
                    self._writer.add_metadata(name, strings(data))
                self._flush_now()
        except RecordError:
            self._finish()
            raise

    def _open(self, out: str | IO[bytes]) -> tuple[IO[bytes], bool]:
        if not isinstance(out, str):
            return out, False
        try:
            return open(out, "wb"), True
        except OSError as exc:
            raise RecordError(f"cannot write {out}: {exc.strerror or exc}") from None

    def on_sample(self, key: str, payload: bytes, schema_name: str | None, recv_ns: int | None = None) -> None:
        """Record one sample; ``recv_ns`` [ns] defaults to the clock. Raises RecordError once writing failed."""
        self.on_samples(((key, payload, schema_name, self._clock() if recv_ns is None else recv_ns),))

    def on_samples(self, samples: Iterable[tuple[str, bytes, str | None, int]]) -> None:
        """Record ``(key, payload, schema name, recv_ns)`` samples in order, under one lock and one flush check
        (a batch of what a drain found waiting). Raises RecordError once writing failed."""
        with self._lock:
            if self._error:
                raise RecordError(self._error, self._summarise())
            routes, record, count = self._routes, self._record, self._count
            try:  # not self._guard: a context manager costs as much as the rest of a message
                for key, payload, schema_name, recv_ns in samples:
                    if type(payload) is not bytes:
                        payload = bytes(payload)
                    record(routes.get((key, schema_name)) or self._route(key, schema_name), key, payload, recv_ns)
                    count(key, recv_ns)
                self._maybe_flush()
            except OSError as exc:
                self._failed("writing", exc)

    def _record(self, route: _Route, key: str, payload: bytes, recv_ns: int) -> None:
        """Validate and write one sample: valid ones on the route's channel, the rest raw (counted)."""
        if route.values is None:
            self._counts.unknown += 1
            self._writer.add_message(self._channel(key, route.schema, MSGPACK), recv_ns, payload, recv_ns, 0)
            return
        try:
            data = unpack(payload)
            values = route.values(data)
            body = _json_bytes(data, values) if self.json else payload
        except ProtocolError:
            self._counts.invalid += 1
            raw = self._channel(key, route.schema, MSGPACK, invalid=self.json)
            self._writer.add_message(raw, recv_ns, payload, recv_ns, 0)
            return
        seq = values["seq"]
        self._gaps.observe((key, values["source"]) if route.by_source else key, seq)
        publish_ns = _ns(values["stamp"])
        if not route.channel:
            route.channel = self._channel(key, route.schema, JSON if self.json else MSGPACK)
        self._writer.add_message(route.channel, recv_ns, body, publish_ns, seq & 0xFFFFFFFF)
        if self.foxglove is not None:
            self._write_foxglove(key, route.build(values), recv_ns, publish_ns)

    def _route(self, key: str, schema_name: str | None) -> _Route:
        """How samples of ``key`` with ``schema_name`` are recorded (cached)."""
        cls = self._type(key, schema_name)
        if cls is None:
            route = _Route(schema_name or "", None, None, False)
        else:
            c = compiled(cls)
            route = _Route(cls.SCHEMA, c.build, c.values, any(n == "source" for n, _ in specs(cls)))
        self._routes[(key, schema_name)] = route
        return route

    def _write_foxglove(self, key: str, msg: Message, recv_ns: int, publish_ns: int) -> None:
        """The standard Foxglove messages of ``msg`` (``tools/record/foxglove.py``), protobuf, on their own channels."""
        from khepera.tools.record.foxglove import schema_of

        for topic, fox in self.foxglove.map(key, to_dict(msg), recv_ns):
            cache = (topic, "", "protobuf")
            if cache not in self._channels:
                name, encoding, data = schema_of(fox)
                if name not in self._schemas:
                    self._schemas[name] = self._writer.register_schema(name, encoding, data)
                self._channels[cache] = self._writer.register_channel(topic, "protobuf", self._schemas[name], {})
            self._writer.add_message(self._channels[cache], recv_ns, fox.encode(), publish_ns, 0)

    def _type(self, key: str, schema_name: str | None) -> type[Message] | None:
        cache = (key, schema_name)
        if cache not in self._types:
            cls = BY_SCHEMA.get(schema_name) if schema_name else None
            if not schema_name:
                try:
                    cls = message_type(key)
                except ProtocolError:
                    cls = None
            self._types[cache] = cls
        return self._types[cache]

    def _channel(self, key: str, schema_name: str, encoding: str, invalid: bool = False) -> int:
        cache = (key, schema_name, encoding + ("!" if invalid else ""))
        if cache not in self._channels:
            cls = BY_SCHEMA.get(schema_name)
            schema_id = self._schema(cls) if cls is not None and not invalid else 0
            meta = {"schema": schema_name} if schema_name and not schema_id else {}
            if invalid:
                meta["invalid"] = "raw msgpack payloads that failed to decode"
            self._channels[cache] = self._writer.register_channel(key, encoding, schema_id, meta)
        return self._channels[cache]

    def _schema(self, cls: type[Message]) -> int:
        if cls.SCHEMA not in self._schemas:
            data = jsonlib.dumps(json_schema(cls), separators=(",", ":")).encode()
            self._schemas[cls.SCHEMA] = self._writer.register_schema(cls.SCHEMA, "jsonschema", data)
        return self._schemas[cls.SCHEMA]

    def _count(self, key: str, recv_ns: int) -> None:
        c = self._counts
        c.messages += 1
        c.per_key[key] += 1
        if c.first_ns is None or recv_ns < c.first_ns:
            c.first_ns = recv_ns
        if recv_ns > c.last_ns:
            c.last_ns = recv_ns

    def _maybe_flush(self) -> bool:
        if 0 <= self._clock() - self._last_flush < self._flush_ns:  # a clock that jumped back flushes too
            return False
        self._flush_now()
        return True

    def _flush_now(self) -> None:
        self._writer.flush()
        self._last_flush = self._clock()
        self._counts.saved = self._counts.messages

    @property
    def saved(self) -> int:
        """Messages written out by the last flush (what a crash now would keep)."""
        return self._counts.saved

    @property
    def messages(self) -> int:
        return self._counts.messages

    def maybe_flush(self) -> bool:
        """Flush if ``flush_period`` has passed; call it when no samples arrive (e.g. on a queue timeout)."""
        with self._lock, self._guard("flushing"):
            return not self._error and self._maybe_flush()

    def flush(self) -> None:
        """End the open chunk and write it out (no fsync)."""
        with self._lock, self._guard("flushing"):
            if not self._error:
                self._flush_now()

    def add_metadata(self, name: str, data: dict[str, Any]) -> None:
        """A metadata record (values turned to strings), written out at once."""
        with self._lock, self._guard("writing metadata"):
            if not self._error:
                self._writer.add_metadata(name, strings(data))
                self._flush_now()

    def close(self) -> RecordSummary:
        """Finish the file (summary, indexes) and return the summary; idempotent.

        Raises RecordError (with ``.summary``) if writing failed now or earlier.
        """
        with self._lock:
            if self._summary is None:
                self._finish()
                self._summary = self._summarise()
            if self._summary.error:
                raise RecordError(self._summary.error, self._summary)
            return self._summary

    def _finish(self) -> None:
        try:
            if not self._error:
                with self._guard("finishing"):
                    self._writer.add_metadata("recording", strings(self._recording_metadata()))
                    self._writer.finish()
                    self._writer.flush()  # finish() leaves the stream's buffer unflushed
                    self._counts.saved = self._counts.messages
        except RecordError:
            pass
        finally:
            if self._owned:
                try:
                    self._stream.close()
                except OSError:
                    pass

    def _recording_metadata(self) -> dict[str, Any]:
        c = self._counts
        return {"messages": c.messages, "invalid": c.invalid, "unknown": c.unknown,
                "gaps": jsonlib.dumps(self._gaps.per_key(), sort_keys=True),
                "restarts": jsonlib.dumps({str(k): v for k, v in self._gaps.restarts.items()}, sort_keys=True)}

    def _summarise(self) -> RecordSummary:
        c = self._counts
        duration = (c.last_ns - c.first_ns) * 1e-9 if c.first_ns is not None else 0.0
        return RecordSummary(self.path, c.messages, dict(c.per_key), self._gaps.per_key(), c.invalid, c.unknown,
                             duration, c.saved, self._error)

    @contextmanager
    def _guard(self, doing: str) -> Iterator[None]:
        """Turns an OSError (disk full, I/O error) into a RecordError that says what was saved."""
        try:
            yield
        except OSError as exc:
            self._failed(doing, exc)

    def _failed(self, doing: str, exc: OSError) -> None:
        """Stop recording on an OSError: raise the RecordError that says what was saved."""
        why = exc.strerror or str(exc)
        if doing == "starting":
            self._error = f"cannot write {self.path}: {why}"
            raise RecordError(self._error) from None
        self._error = (f"{doing} {self.path} failed: {why}. Recording stopped; {self._counts.saved} messages "
                       f"up to the last flush are in the file (run `khepera recover {self.path} OUT.mcap`).")
        raise RecordError(self._error, self._summarise()) from None


def _ns(stamp: float) -> int:
    """A stamp [s] as MCAP nanoseconds, clamped into uint64."""
    ns = int(stamp * 1e9)
    return ns if 0 <= ns <= U64 else min(max(ns, 0), U64)


def _json_bytes(data: Any, values: dict[str, Any]) -> bytes:
    """The received map as json (extra fields kept, a non-finite float in them as null); else the validated
    fields (bytes in a map field as base64); a ProtocolError if not even they are json (nested too deep)."""
    try:
        return orjson.dumps(data, option=orjson.OPT_NON_STR_KEYS)
    except (TypeError, ValueError):  # orjson.JSONEncodeError is a TypeError
        pass
    try:
        return orjson.dumps(values, default=_base64)
    except (TypeError, ValueError) as exc:
        raise ProtocolError(f"cannot be json: {exc}") from None


def _base64(value: Any) -> str:
    if isinstance(value, (bytes, bytearray, memoryview)):
        return base64.b64encode(value).decode()
    raise TypeError(f"{type(value).__name__} is not json")
