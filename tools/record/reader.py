"""Reading khepera MCAP recordings: tolerant record scans, messages in log-time order, decoding.

Shared by ``khepera info``, ``recover``, ``replay`` and ``plot``. Payloads are
msgpack (the wire bytes) or json (``record --json``); both decode to the same
dicts, and :func:`to_msgpack` gives the wire bytes back for replay.

Damaged files. No reader raises on a damaged file: what cannot be read (a
chunk that does not decompress or fails its CRC, a record that runs past the
end of a finished file, an unreadable summary, messages of unknown channels,
fewer messages than the summary counts) is noted in a :class:`Damage` and
skipped, and the rest is read: a finished file chunk by chunk through its
index, otherwise record by record. A file a crash cut short (no closing magic)
is *unfinished*, not damaged.
"""

from __future__ import annotations

import heapq
import io
import json
import os
import struct
import zlib
from collections import defaultdict
from collections.abc import Hashable, Iterable, Iterator
from typing import IO, Any

from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.summary import Summary

from khepera.protocol import BY_SCHEMA, ProtocolError, encode, from_dict, message_type, pack, to_dict, unpack

MSGPACK, JSON = "msgpack", "json"
MAGIC = b"\x89MCAP0\r\n"
RECORD_LIMIT = 1 << 30  # [bytes] longest record read (a corrupt length must not allocate more)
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


class Damage:
    """What a reader found broken in a file; empty (false) for a sound or merely unfinished one."""

    def __init__(self) -> None:
        self.problems: list[str] = []

    def add(self, problem: str) -> None:
        if problem not in self.problems:
            self.problems.append(problem)

    def __bool__(self) -> bool:
        return bool(self.problems)

    def line(self, path: str, read: str) -> str:
        """One line for the user: the first problem, how many more, and what was read anyway."""
        more = f" (+{len(self.problems) - 1} more)" if len(self.problems) > 1 else ""
        return f"{path} is damaged: {self.problems[0]}{more}; {read}"


def _what(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {str(exc)[:120]}"


def ends_with_magic(stream: IO[bytes]) -> bool:
    """True when the file ends with the MCAP magic: a writer finished it (a crash leaves it off)."""
    try:
        here = stream.tell()
        size = stream.seek(0, os.SEEK_END)
        stream.seek(size - len(MAGIC))
        tail = stream.read(len(MAGIC))
        stream.seek(here)
    except (OSError, ValueError):
        return False
    return size > 2 * len(MAGIC) and tail == MAGIC  # the opening magic alone is not a closing one


class Scan:
    """Every record of a file in file order, stopping quietly where a crash cut it.

    A chunk that does not decode is skipped and noted in ``damage``. After iteration:
    ``finished`` (the footer was read), ``truncated`` and ``error`` (what stopped the
    scan). Schemas and channels repeated in the summary are skipped.
    """

    RECORDS = (Header, Schema, Channel, Message, Metadata, Attachment)

    def __init__(self, stream: IO[bytes], damage: Damage | None = None):
        self.stream = stream
        self.damage = damage if damage is not None else Damage()
        self.finished = False
        self.truncated = False
        self.error = ""
        self.chunks: dict[str, int] = defaultdict(int)  # chunk count per compression ("" = none)
        self._seen: set[tuple[type, int]] = set()

    def __iter__(self) -> Iterator[Any]:
        closed = ends_with_magic(self.stream)
        reader = StreamReader(self.stream, emit_chunks=True, record_size_limit=RECORD_LIMIT)
        try:
            for record in reader.records:
                if isinstance(record, (DataEnd, Footer)):
                    self.finished = self.finished or isinstance(record, Footer)
                    continue
                for r in self._unpack(record):
                    if isinstance(r, self.RECORDS) and self._first(r):
                        yield r
        except Exception as exc:  # a cut record fails as EndOfFile, struct.error, zstd or CRC errors...
            self.truncated = True
            cut = isinstance(exc, (EndOfFile, struct.error))
            self.error = "the file ends before its footer" if cut else _what(exc)
            if closed or not cut:  # a finished file that does not read to its end, or garbage: damage
                self.damage.add(f"its records stop at byte {self._offset()} ({self.error})")
        if self.finished:
            try:
                _check_crcs(self.stream, self.damage)
            except Exception as exc:  # the summary fails its CRC, or its footer does not read
                self.damage.add(str(exc) if isinstance(exc, ValueError) else _what(exc))

    def _unpack(self, record: Any) -> list[Any]:
        if not isinstance(record, Chunk):
            return [record]
        self.chunks[record.compression] += 1
        try:
            return breakup_chunk(record, validate_crc=True)
        except Exception as exc:  # zstd / lz4 errors, CRC mismatch, a cut inner record
            self.damage.add(f"a chunk ({record.compression or 'uncompressed'}) does not decode ({_what(exc)})")
            return []

    def _offset(self) -> int:
        try:
            return self.stream.tell()
        except (OSError, ValueError):
            return -1

    def _first(self, r: Any) -> bool:
        if not isinstance(r, (Schema, Channel)):
            return True
        ident = (type(r), r.id)
        if ident in self._seen:
            return False
        self._seen.add(ident)
        return True


FOOTER_TAIL = 4 + len(MAGIC)  # [bytes] the footer's summary_crc field and the closing magic
DATA_END = 1 + 8 + 4  # [bytes] a DataEnd record: opcode, length, data_section_crc


def _summary_of(stream: IO[bytes], damage: Damage) -> Summary | None:
    """The file's summary if it reads and passes its CRCs, else None (unfinished, or damaged: noted)."""
    try:
        summary = make_reader(stream).get_summary()
        if summary is not None:
            _check_crcs(stream, damage)
    except Exception as exc:  # a damaged footer or summary can fail anywhere in its parse
        summary = None
        if ends_with_magic(stream):
            damage.add(f"its summary does not read ({_what(exc)})")
    stream.seek(0)
    return summary


def _check_crcs(stream: IO[bytes], damage: Damage) -> None:
    """Raise if the summary fails its CRC; note a data section that fails its own (when one was written)."""
    if not ends_with_magic(stream):
        damage.add("it has a footer but not the closing MCAP magic")
    size = stream.seek(0, os.SEEK_END)
    stream.seek(size - FOOTER_TAIL - 8 - 8 - 8 - 1)
    footer = stream.read(1 + 8 + 8 + 8 + 4)
    _, _, summary_start, _, summary_crc = struct.unpack("<BQQQI", footer)
    if summary_crc:
        start = summary_start or size - FOOTER_TAIL - 24 - 1
        stream.seek(start)
        if zlib.crc32(stream.read(size - FOOTER_TAIL - start)) != summary_crc:
            raise ValueError("its summary fails its CRC")
    if summary_start >= DATA_END:
        stream.seek(summary_start - DATA_END)
        opcode, _, data_crc = struct.unpack("<BQI", stream.read(DATA_END))
        if opcode == 0x0F and data_crc and _crc_of(stream, summary_start - DATA_END) != data_crc:
            damage.add("its data section fails its CRC")


def _crc_of(stream: IO[bytes], length: int, block: int = 1 << 20) -> int:
    stream.seek(0)
    crc = 0
    while length > 0:
        data = stream.read(min(block, length))
        if not data:
            break
        crc, length = zlib.crc32(data, crc), length - len(data)
    return crc


def is_finished(path: str) -> bool:
    """True when the file has a readable summary (a finished, indexed recording)."""
    try:
        with open(path, "rb") as f:
            return make_reader(f).get_summary() is not None
    except Exception:  # a crashed file can fail anywhere in the footer parse
        return False


def iter_messages(path: str, keys: Iterable[str] | None = None, damage: Damage | None = None) -> Iterator[Row]:
    """(log_time [ns], key, schema name, encoding, payload) in log-time order; also for crashed files.

    What a damaged file does not let read is noted in ``damage`` and skipped.
    """
    keys = list(keys) if keys is not None else None
    damage = damage if damage is not None else Damage()
    with open(path, "rb") as f:
        summary = _summary_of(f, damage)
        if summary is not None and summary.chunk_indexes:
            yield from _indexed_rows(f, summary, keys, damage)
            return
        yield from sorted(_scan_rows(Scan(f, damage), keys), key=lambda row: row[0])


def _indexed_rows(f: IO[bytes], summary: Summary, keys: list[str] | None, damage: Damage) -> Iterator[Row]:
    """Rows of a finished file chunk by chunk (a bad chunk is skipped), merged into log-time order."""
    size = os.fstat(f.fileno()).st_size
    pending: list[tuple[int, int, Row]] = []
    read = n = 0
    for index in sorted(summary.chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset)):
        while pending and pending[0][0] < index.message_start_time:
            yield heapq.heappop(pending)[2]
        for msg in _chunk_messages(f, index, size, damage):
            read += 1
            channel = summary.channels.get(msg.channel_id)
            if channel is None:
                damage.add(f"messages of channel {msg.channel_id}, which the summary does not list")
            elif selected(keys, channel.topic):
                heapq.heappush(pending, (msg.log_time, n, _row(summary.schemas.get(channel.schema_id), channel, msg)))
                n += 1
    while pending:
        yield heapq.heappop(pending)[2]
    expected = summary.statistics.message_count if summary.statistics else read
    if read != expected:
        damage.add(f"the summary counts {expected} messages, {read} were read")


def _chunk_messages(f: IO[bytes], index: ChunkIndex, size: int, damage: Damage) -> list[Message]:
    try:
        if not 0 < index.chunk_length <= min(size - index.chunk_start_offset, RECORD_LIMIT):
            raise ValueError(f"a chunk of {index.chunk_length} bytes at byte {index.chunk_start_offset} "
                             f"does not fit in the file")
        f.seek(index.chunk_start_offset)
        raw = f.read(index.chunk_length)
        record = next(StreamReader(io.BytesIO(raw), skip_magic=True, emit_chunks=True,
                                   record_size_limit=RECORD_LIMIT).records)
        if not isinstance(record, Chunk):
            raise ValueError(f"a {type(record).__name__} where the index puts a chunk")
        return [r for r in breakup_chunk(record, validate_crc=True) if isinstance(r, Message)]
    except Exception as exc:  # decompression, CRC, a corrupt length or offset
        damage.add(f"the chunk at byte {index.chunk_start_offset} does not read ({_what(exc)})")
        return []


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


def read_metadata(path: str, damage: Damage | None = None) -> dict[str, dict[str, str]]:
    """The file's metadata records by name (later records of a name win); also for crashed files."""
    damage = damage if damage is not None else Damage()
    with open(path, "rb") as f:
        if _summary_of(f, damage) is not None:
            try:
                return {r.name: dict(r.metadata) for r in make_reader(f).iter_metadata()}
            except Exception as exc:  # a damaged metadata record or index
                damage.add(f"its metadata does not read ({_what(exc)})")
            f.seek(0)
        return {r.name: dict(r.metadata) for r in Scan(f, damage) if isinstance(r, Metadata)}


def load_messages(path: str, keys: Iterable[str] | None = None,
                  damage: Damage | None = None) -> dict[str, list[dict[str, Any]]]:
    """Decoded messages per key in log-time order; each dict also has ``_log_time`` [s].

    Payloads that do not decode are skipped (``khepera info`` counts them); a payload
    whose schema is unknown (a damaged schema record) is validated as its key's type.
    """
    out: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for log_time, key, schema_name, encoding, payload in iter_messages(path, keys, damage):
        try:
            data = decode_payload(_schema_for(schema_name, key), encoding, payload)
        except ProtocolError:
            continue
        data["_log_time"] = log_time * 1e-9
        out[key].append(data)
    return dict(out)


def _schema_for(schema_name: str, key: str) -> str:
    if schema_name in BY_SCHEMA:
        return schema_name
    try:
        return message_type(key).SCHEMA
    except ProtocolError:
        return schema_name


def replay_plan(path: str, keys: Iterable[str] | None = None, rate: float = 1.0,
                damage: Damage | None = None) -> Iterator[tuple[float, str, str, bytes]]:
    """(offset [s] from the first message, scaled by 1 / ``rate``; key; schema name; wire msgpack bytes).

    The publisher sleeps until its start time + offset, then puts. Payloads that cannot be
    re-encoded (a corrupt json message) are skipped; raw msgpack is replayed as recorded.
    """
    if not rate > 0:
        raise ValueError(f"rate must be > 0, got {rate}")
    first = None
    for log_time, key, schema_name, encoding, payload in iter_messages(path, keys, damage):
        first = log_time if first is None else first
        try:
            wire = to_msgpack(schema_name, encoding, payload)
        except ProtocolError:
            continue
        yield (log_time - first) * 1e-9 / rate, key, schema_name, wire
