"""Reading khepera MCAP recordings: tolerant record scans, messages in log-time order, decoding.

Shared by ``khepera info``, ``recover``, ``replay`` and ``plot``. Payloads are
msgpack (the wire bytes) or json (``record --json``); both decode to the same
dicts, and :func:`to_msgpack` gives the wire bytes back for replay.
"""

from __future__ import annotations

import json
import struct
from collections import defaultdict
from collections.abc import Hashable, Iterable, Iterator
from typing import IO, Any

from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from khepera.protocol import BY_SCHEMA, ProtocolError, encode, from_dict, pack, to_dict, unpack

MSGPACK, JSON = "msgpack", "json"
Row = tuple[int, str, str, str, bytes]  # (log_time [ns], key, schema name, message encoding, payload)


def key_matches(pattern: str, key: str) -> bool:
    """Zenoh-style key expression match: ``*`` is one chunk, ``**`` any number of chunks."""
    return _match(pattern.strip("/").split("/"), key.strip("/").split("/"))


def _match(pat: list[str], parts: list[str]) -> bool:
    if not pat:
        return not parts
    if pat[0] == "**":
        return any(_match(pat[1:], parts[i:]) for i in range(len(parts) + 1))
    if not parts:
        return False
    head = pat[0] == "*" or pat[0] == parts[0]
    return head and _match(pat[1:], parts[1:])


def selected(keys: Iterable[str] | None, key: str) -> bool:
    return keys is None or any(key_matches(p, key) for p in keys)


class SeqGaps:
    """Counts messages missing from ``seq`` runs, per stream (a key, or a key and a source)."""

    def __init__(self) -> None:
        self.last: dict[Hashable, int] = {}
        self.missing: dict[Hashable, int] = defaultdict(int)
        self.restarts: dict[Hashable, int] = defaultdict(int)

    def observe(self, stream: Hashable, seq: int) -> int:
        """Record one ``seq``; returns how many were skipped before it (0 when in order)."""
        last = self.last.get(stream)
        self.last[stream] = seq
        if last is None:
            return 0
        if seq <= last:  # publisher restarted (or a duplicate): a new run, not a loss
            self.restarts[stream] += 1
            return 0
        gap = seq - last - 1
        if gap:
            self.missing[stream] += gap
        return gap

    def per_key(self) -> dict[str, int]:
        """Missing messages summed per key (streams are ``key`` or ``(key, source)``)."""
        out: dict[str, int] = defaultdict(int)
        for stream, n in self.missing.items():
            out[stream[0] if isinstance(stream, tuple) else stream] += n
        return dict(out)


class Scan:
    """Every record of a file in file order, stopping quietly where a crash cut it.

    After iteration: ``finished`` (the footer was read), ``truncated`` and ``error``
    (what stopped the scan). Schemas and channels repeated in the summary are skipped.
    """

    RECORDS = (Header, Schema, Channel, Message, Metadata, Attachment)

    def __init__(self, stream: IO[bytes]):
        self.stream = stream
        self.finished = False
        self.truncated = False
        self.error = ""
        self.chunks: dict[str, int] = defaultdict(int)  # chunk count per compression ("" = none)
        self._seen: set[tuple[type, int]] = set()

    def __iter__(self) -> Iterator[Any]:
        reader = StreamReader(self.stream, emit_chunks=True, record_size_limit=1 << 30)
        try:
            for record in reader.records:
                if isinstance(record, (DataEnd, Footer)):
                    self.finished = self.finished or isinstance(record, Footer)
                    continue
                if isinstance(record, Chunk):
                    self.chunks[record.compression] += 1
                for r in breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]:
                    if isinstance(r, self.RECORDS) and self._first(r):
                        yield r
        except Exception as exc:  # a cut record fails as EndOfFile, struct.error, zstd or CRC errors...
            self.truncated = True
            self.error = "the file ends before its footer" if isinstance(exc, (EndOfFile, struct.error)) else \
                f"{type(exc).__name__}: {exc}"


    def _first(self, r: Any) -> bool:
        if not isinstance(r, (Schema, Channel)):
            return True
        ident = (type(r), r.id)
        if ident in self._seen:
            return False
        self._seen.add(ident)
        return True


def is_finished(path: str) -> bool:
    """True when the file has a readable summary (a finished, indexed recording)."""
    try:
        with open(path, "rb") as f:
            return make_reader(f).get_summary() is not None
    except Exception:  # a crashed file can fail anywhere in the footer parse
        return False


def iter_messages(path: str, keys: Iterable[str] | None = None) -> Iterator[Row]:
    """(log_time [ns], key, schema name, encoding, payload) in log-time order; also for crashed files."""
    keys = list(keys) if keys is not None else None
    if is_finished(path):
        with open(path, "rb") as f:
            for schema, channel, msg in make_reader(f).iter_messages(log_time_order=True):
                if selected(keys, channel.topic):
                    yield _row(schema, channel, msg)
        return
    with open(path, "rb") as f:
        yield from sorted(_scan_rows(Scan(f), keys), key=lambda row: row[0])


def _scan_rows(scan: Scan, keys: list[str] | None) -> Iterator[Row]:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    for r in scan:
        if isinstance(r, Schema):
            schemas[r.id] = r
        elif isinstance(r, Channel):
            channels[r.id] = r
        elif isinstance(r, Message) and r.channel_id in channels:
            channel = channels[r.channel_id]
            if selected(keys, channel.topic):
                yield _row(schemas.get(channel.schema_id), channel, r)


def _row(schema: Schema | None, channel: Channel, msg: Message) -> Row:
    return msg.log_time, channel.topic, schema.name if schema else "", channel.message_encoding, bytes(msg.data)


def decode_payload(schema_name: str, encoding: str, payload: bytes) -> dict[str, Any]:
    """A recorded payload as a field dict, validated when the schema is known; ProtocolError otherwise."""
    if encoding == JSON:
        try:
            data = json.loads(payload)
        except ValueError as exc:
            raise ProtocolError(f"not json: {exc}") from None
    elif encoding == MSGPACK:
        data = unpack(payload)
    else:
        raise ProtocolError(f"unsupported message encoding {encoding!r}")
    cls = BY_SCHEMA.get(schema_name)
    if cls is not None:
        return to_dict(from_dict(cls, data))
    if not isinstance(data, dict):
        raise ProtocolError(f"expected a map, got {type(data).__name__}")
    return data


def to_msgpack(schema_name: str, encoding: str, payload: bytes) -> bytes:
    """The wire bytes of a recorded payload (msgpack as recorded; json re-encoded)."""
    if encoding == MSGPACK:
        return payload
    cls = BY_SCHEMA.get(schema_name)
    data = decode_payload(schema_name, encoding, payload)
    return encode(from_dict(cls, data)) if cls is not None else pack(data)


def read_metadata(path: str) -> dict[str, dict[str, str]]:
    """The file's metadata records by name (later records of a name win); also for crashed files."""
    with open(path, "rb") as f:
        records = make_reader(f).iter_metadata() if is_finished(path) else Scan(f)
        return {r.name: dict(r.metadata) for r in records if isinstance(r, Metadata)}


def load_messages(path: str, keys: Iterable[str] | None = None) -> dict[str, list[dict[str, Any]]]:
    """Decoded messages per key in log-time order; each dict also has ``_log_time`` [s].

    Payloads that do not decode are skipped (``khepera info`` counts them).
    """
    out: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for log_time, key, schema_name, encoding, payload in iter_messages(path, keys):
        try:
            data = decode_payload(schema_name, encoding, payload)
        except ProtocolError:
            continue
        data["_log_time"] = log_time * 1e-9
        out[key].append(data)
    return dict(out)


def replay_plan(path: str, keys: Iterable[str] | None = None, rate: float = 1.0) -> Iterator[tuple[float, str, str, bytes]]:
    """(offset [s] from the first message, scaled by 1 / ``rate``; key; schema name; wire msgpack bytes).

    The publisher sleeps until its start time + offset, then puts. Payloads that cannot be
    re-encoded (a corrupt json message) are skipped; raw msgpack is replayed as recorded.
    """
    if not rate > 0:
        raise ValueError(f"rate must be > 0, got {rate}")
    first = None
    for log_time, key, schema_name, encoding, payload in iter_messages(path, keys):
        first = log_time if first is None else first
        try:
            wire = to_msgpack(schema_name, encoding, payload)
        except ProtocolError:
            continue
        yield (log_time - first) * 1e-9 / rate, key, schema_name, wire
