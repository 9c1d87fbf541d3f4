"""The recorder's MCAP writer writes the same bytes as mcap's own Writer, for any sequence of calls."""

from __future__ import annotations

import io

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from khepera.tools.record.chunk_writer import ChunkWriter

COMPRESSIONS = [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE]

message = st.tuples(st.just("message"), st.integers(1, 3), st.integers(0, 2**63), st.binary(max_size=300),
                    st.integers(0, 2**64 - 1), st.integers(0, 2**32 - 1))
step = st.one_of(message, message, message, st.just(("flush",)), st.just(("channel",)),
                 st.tuples(st.just("metadata"), st.dictionaries(st.text(max_size=5), st.text(max_size=5))))


def play(writer, steps, schema_first: bool = True) -> bytes:
    """Drive ``writer`` (on a BytesIO) through ``steps``; the bytes written."""
    out = io.BytesIO()
    w = writer(out)
    w.start(profile="khepera", library="test")
    schema = w.register_schema("khepera.X/1", "jsonschema", b'{"type":"object"}') if schema_first else 0
    channels = [w.register_channel(f"k/{i}", "json", schema, {"i": str(i)}) for i in range(3)]
    for s in steps:
        if s[0] == "message":
            _, ch, log, data, pub, seq = s
            w.add_message(channels[ch - 1], log, data, pub, seq)
        elif s[0] == "flush":
            w.flush()
        elif s[0] == "channel":
            channels.append(w.register_channel(f"k/{len(channels)}", "msgpack", 0, {}))
        else:
            w.add_metadata("m", s[1])
    w.finish()
    return out.getvalue()


def both(steps, compression, crcs: bool, chunk_size: int) -> tuple[bytes, bytes]:
    ours = play(lambda f: ChunkWriter(f, chunk_size=chunk_size, compression=compression, enable_data_crcs=crcs),
                steps)
    theirs = play(lambda f: Writer(f, chunk_size=chunk_size, compression=compression, enable_data_crcs=crcs),
                  steps)
    return ours, theirs


@settings(max_examples=60, deadline=None)
@given(steps=st.lists(step, max_size=60), compression=st.sampled_from(COMPRESSIONS), crcs=st.booleans(),
       chunk_size=st.sampled_from([64, 1000, 1 << 20]))
def test_same_bytes_as_mcap_writer(steps, compression, crcs, chunk_size):
    ours, theirs = both(steps, compression, crcs, chunk_size)
    assert ours == theirs


def test_the_comparison_sees_a_difference():
    """Positive control: a writer that chunks differently does not pass the byte comparison."""
    steps = [("message", 1, t, b"x" * 50, t, t) for t in range(20)]
    ours = play(lambda f: ChunkWriter(f, chunk_size=100), steps)
    theirs = play(lambda f: Writer(f, chunk_size=1 << 20), steps)
    assert ours != theirs


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_reads_back_with_crcs_checked(compression):
    steps = [("message", 1 + t % 3, 10 * t, bytes([t]) * t, t, t) for t in range(200)] + [("flush",)]
    data = play(lambda f: ChunkWriter(f, chunk_size=500, compression=compression, enable_data_crcs=True), steps)
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    got = [(c.topic, m.log_time, m.data, m.sequence) for _, c, m in reader.iter_messages(log_time_order=False)]
    assert got == [(f"k/{t % 3}", 10 * t, bytes([t]) * t, t) for t in range(200)]
    stats = reader.get_summary().statistics
    assert stats.message_count == 200 and stats.chunk_count > 1
