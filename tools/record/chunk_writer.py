"""An MCAP writer with a cheap per-message path: the recorder's hot loop.

It writes the same bytes as ``mcap.writer.Writer`` (every index, repeated schemas and
channels, statistics, summary offsets, CRCs; a unit test compares the two byte for
byte), but :meth:`ChunkWriter.add_message` appends a message record to the open
chunk with one ``struct.pack`` and one index entry, instead of mcap's dataclass, five
``struct.pack`` calls into a ``BytesIO`` and the statistics updates of every message
(about 0.6 µs against 6 µs a message). The statistics and chunk times are computed
from the message indexes when a chunk ends. Every other record is built with
``mcap.records``.
"""

from __future__ import annotations

import itertools
import struct
import zlib
from collections import defaultdict
from io import BufferedWriter, RawIOBase
from typing import IO

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC, CompressionType

_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_MESSAGE_FIXED = 2 + 4 + 8 + 8


def _message_index(channel_id: int, entries: list[tuple[int, int]]) -> bytes:
    """A Message Index record (what ``mcap.records.MessageIndex.write`` makes, in one ``struct.pack``)."""
    n = 2 * len(entries)
    return struct.pack(f"<BQHI{n}Q", Opcode.MESSAGE_INDEX, 2 + 4 + 8 * n, channel_id, 8 * n,
                       *itertools.chain.from_iterable(entries))


def _compress(kind: CompressionType, data: bytes) -> tuple[str, bytes]:
    if kind == CompressionType.ZSTD:
        import zstandard

        return "zstd", zstandard.compress(data)
    if kind == CompressionType.LZ4:
        import lz4.frame

        return "lz4", lz4.frame.compress(data)
    return "", data


class ChunkWriter:
    """The subset of ``mcap.writer.Writer`` the recorder uses, on a binary stream it does not close."""

    def __init__(self, stream: IO[bytes], chunk_size: int = 1 << 20,  # [bytes]
                 compression: CompressionType = CompressionType.ZSTD, enable_data_crcs: bool = False):
        self._stream = BufferedWriter(stream) if isinstance(stream, RawIOBase) else stream  # as mcap does
        self._chunk_size = chunk_size
        self._compression = compression
        self._data_crcs = enable_data_crcs
        self._crc = 0  # of the data section
        self._records = RecordBuilder()  # records outside chunks, written at the next _write
        self._chunk = bytearray()  # the open chunk's records
        self._index: dict[int, list[tuple[int, int]]] = {}  # channel -> (log time, offset in the chunk)
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = defaultdict(int)
        self._messages = 0
        self._chunks = 0
        self._start = self._end = 0  # [ns] message log times

    # -- the hot path ------------------------------------------------------------------------

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        chunk = self._chunk
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = []
        index.append((log_time, len(chunk)))
        chunk += _MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time,
                               publish_time)
        chunk += data
        if len(chunk) > self._chunk_size:
            self._end_chunk()

    # -- everything else, as mcap's Writer does it ---------------------------------------------

    def start(self, profile: str = "", library: str = "") -> None:
        self._stream.write(MCAP0_MAGIC)
        if self._data_crcs:
            self._crc = zlib.crc32(MCAP0_MAGIC, self._crc)
        Header(profile, library).write(self._records)
        self._write()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas[schema.id] = schema
        self._in_chunk(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels[channel.id] = channel
        self._in_chunk(channel)
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._write()
        offset = self._stream.tell()
        Metadata(name=name, metadata=data).write(self._records)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=self._records.count, name=name))
        self._write()

    def flush(self) -> None:
        """End the open chunk (if it holds a message), write everything out, flush the stream (no fsync)."""
        self._end_chunk()
        self._write()
        self._stream.flush()

    def finish(self) -> None:
        """The open chunk, the data end, the summary and the footer (the stream stays open)."""
        self._end_chunk()
        DataEnd(self._crc).write(self._records)
        self._write()
        summary_start = self._stream.tell()
        summary = RecordBuilder()
        offsets = [self._group(summary, summary_start, opcode, records) for opcode, records in (
            (Opcode.SCHEMA, self._schemas.values()), (Opcode.CHANNEL, self._channels.values()),
            (Opcode.STATISTICS, [self._statistics()]), (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, []), (Opcode.METADATA_INDEX, self._metadata_indexes))]
        offsets_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        footer_start = summary_start if data else 0
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, footer_start, offsets_start),
                         zlib.crc32(data))
        self._stream.write(data)
        Footer(summary_start=footer_start, summary_offset_start=offsets_start, summary_crc=crc).write(self._records)
        self._write()
        self._stream.write(MCAP0_MAGIC)

    @staticmethod
    def _group(summary: RecordBuilder, summary_start: int, opcode: Opcode, records) -> SummaryOffset:
        start = summary.count
        for record in records:
            record.write(summary)
        return SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                             group_length=summary.count - start)

    def _statistics(self) -> Statistics:
        return Statistics(attachment_count=0, channel_count=len(self._channels),
                          channel_message_counts=self._counts, chunk_count=self._chunks,
                          message_count=self._messages, metadata_count=len(self._metadata_indexes),
                          message_start_time=self._start, message_end_time=self._end,
                          schema_count=len(self._schemas))

    def _in_chunk(self, record: Schema | Channel) -> None:
        """Schemas and channels go into the open chunk, as mcap's Writer puts them."""
        builder = RecordBuilder()
        record.write(builder)
        self._chunk += builder.end()
        if len(self._chunk) > self._chunk_size:
            self._end_chunk()

    def _write(self) -> None:
        self._write_data(self._records.end())

    def _write_data(self, data: bytes) -> None:
        if self._data_crcs:
            self._crc = zlib.crc32(data, self._crc)
        self._stream.write(data)

    def _end_chunk(self) -> None:
        if not self._index:
            return  # no message: schemas and channels stay in the open chunk (as mcap does)
        raw = bytes(self._chunk)
        start, end = self._times()
        compression, data = _compress(self._compression, raw)
        chunk = Chunk(compression=compression, data=data, message_start_time=start, message_end_time=end,
                      uncompressed_crc=zlib.crc32(raw), uncompressed_size=len(raw))
        self._write()
        chunk_offset = self._stream.tell()
        chunk.write(self._records)
        index = ChunkIndex(message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
                           chunk_length=self._records.count, message_index_offsets={}, message_index_length=0,
                           compression=compression, compressed_size=len(data), uncompressed_size=len(raw))
        self._write()
        index_offset = self._stream.tell()
        indexes = bytearray()
        for channel_id, entries in self._index.items():
            index.message_index_offsets[channel_id] = index_offset + len(indexes)
            indexes += _message_index(channel_id, entries)
        index.message_index_length = len(indexes)
        self._write()
        self._write_data(bytes(indexes))
        self._chunk_indexes.append(index)
        self._chunks += 1
        self._index = {}
        self._chunk = bytearray()

    def _times(self) -> tuple[int, int]:
        """The open chunk's first and last log times; adds its messages to the statistics."""
        start = min(min(t for t, _ in entries) for entries in self._index.values())
        end = max(max(t for t, _ in entries) for entries in self._index.values())
        for channel_id, entries in self._index.items():
            self._counts[channel_id] += len(entries)
        self._start = start if not self._messages else min(self._start, start)
        self._end = max(self._end, end)
        self._messages += sum(len(e) for e in self._index.values())
        return start, end
