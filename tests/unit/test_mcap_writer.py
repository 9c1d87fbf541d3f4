"""The recorder: lossless msgpack and json recordings, schemas, timing fields, gaps, errors."""

from __future__ import annotations

import errno
import io
import json
import threading

import pytest
from mcap.reader import make_reader

from khepera.protocol import (
    BY_SCHEMA, TOPICS, Proximity, ProtocolError, WheelCommand, decode, encode, key, to_dict,
)
from khepera.protocol.fields import specs
from khepera.protocol.jsonschema import json_schema, schema_for
from khepera.tools.record.reader import Scan, load_messages, to_msgpack
from khepera.tools.record.writer import Recorder, RecordError, standard_metadata
from khepera.tools.perf.record import recorder_throughput

from .mcap_synth import T0, record, samples

PROX = key(Proximity)


def prox(seq: int, stamp: float = 1.5) -> bytes:
    return encode(Proximity(stamp=stamp, seq=seq, values=(seq % 1024,) * 8))


def read_all(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [(s, c, m) for s, c, m in reader.iter_messages(log_time_order=False)]
    with open(path, "rb") as f:
        metadata = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    return summary, msgs, metadata


class Clock:
    def __init__(self):
        self.now = 0  # [ns]

    def __call__(self) -> int:
        return self.now


@pytest.mark.parametrize("cls", TOPICS)
def test_json_schema_has_every_field(cls):
    schema = json_schema(cls)
    assert schema["type"] == "object" and schema["title"] == cls.SCHEMA
    assert list(schema["properties"]) == [name for name, _ in specs(cls)]
    assert schema["required"] == [name for name, s in specs(cls) if s.required]
    assert schema_for(cls.SCHEMA) == schema
    json.dumps(schema)


def test_schema_for_unknown_name_is_a_protocol_error():
    with pytest.raises(ProtocolError, match="unknown schema"):
        schema_for("khepera.Nothing/1")


def test_msgpack_recording_keeps_bytes_times_and_sequence(tmp_path):
    rows = samples(20, 10)
    summary = record(str(tmp_path / "r.mcap"), rows)
    assert summary.messages == len(rows) and summary.total_gaps == 0 and summary.invalid == 0
    mcap_summary, msgs, metadata = read_all(tmp_path / "r.mcap")
    assert {c.topic for c in mcap_summary.channels.values()} == {r[0] for r in rows}
    assert {s.name for s in mcap_summary.schemas.values()} == {r[2] for r in rows}
    for s in mcap_summary.schemas.values():
        assert s.encoding == "jsonschema" and json.loads(s.data) == schema_for(s.name)
    assert [(c.topic, m.data, m.log_time) for _, c, m in msgs] == [(r[0], r[1], r[3]) for r in rows]
    for schema, channel, m in msgs:
        msg = decode(BY_SCHEMA[schema.name], m.data)
        assert channel.message_encoding == "msgpack"
        assert m.publish_time == int(msg.stamp * 1e9) and m.sequence == msg.seq
    assert metadata["run"] == {"robot": "k1", "arena": "paper"}
    assert metadata["recording"]["messages"] == str(len(rows))


def test_json_recording_transcodes_and_decodes_like_msgpack(tmp_path):
    rows = samples(15, 5)
    record(str(tmp_path / "m.mcap"), rows)
    record(str(tmp_path / "j.mcap"), rows, json=True)
    _, msgs, _ = read_all(tmp_path / "j.mcap")
    for (schema, channel, m), row in zip(msgs, rows):
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        assert json.loads(m.data) == to_dict(decode(BY_SCHEMA[row[2]], row[1]))
        assert to_msgpack(schema.name, "json", m.data) == row[1]
    assert load_messages(str(tmp_path / "j.mcap")) == load_messages(str(tmp_path / "m.mcap"))


def test_json_keeps_extra_fields_and_falls_back_to_the_validated_ones(tmp_path):
    """Unknown fields go into the json as received (int keys as strings, a non-finite float as null); a value
    json cannot hold (bytes) makes the recorder write the validated fields alone, never drop the message."""
    from khepera.protocol import pack

    base = to_dict(Proximity(stamp=1.5, seq=0, values=(1,) * 8))
    sent = [{**base, "seq": 0, "note": "x", "n": {1: 2}}, {**base, "seq": 1, "inf": float("inf")},
            {**base, "seq": 2, "blob": b"\x00"}]
    rec = Recorder(str(tmp_path / "x.mcap"), json=True, metadata={})
    for i, data in enumerate(sent):
        rec.on_sample(PROX, pack(data), Proximity.SCHEMA, T0 + i)
    summary = rec.close()
    assert summary.messages == 3 and summary.invalid == 0 and summary.total_gaps == 0
    got = [json.loads(m.data) for _, _, m in read_all(tmp_path / "x.mcap")[1]]
    assert got == [{**base, "seq": 0, "note": "x", "n": {"1": 2}}, {**base, "seq": 1, "inf": None},
                   {**base, "seq": 2}]


def test_gaps_are_counted_per_key_and_per_source(tmp_path):
    rec = Recorder(str(tmp_path / "g.mcap"), metadata={})
    for seq in (0, 1, 2, 5, 6, 0, 1):  # 3 and 4 lost, then a publisher restart (not a loss)
        rec.on_sample(PROX, prox(seq), Proximity.SCHEMA, T0 + seq)
    wheels = key(WheelCommand)
    for seq, source in [(0, "a"), (0, "b"), (1, "a"), (1, "b"), (3, "b"), (2, "a")]:
        rec.on_sample(wheels, encode(WheelCommand(seq=seq, left=1, right=1, source=source)), WheelCommand.SCHEMA, T0)
    summary = rec.close()
    assert summary.gaps == {PROX: 2, wheels: 1}
    assert summary.per_key == {PROX: 7, wheels: 6}


def test_invalid_payloads_are_kept_raw(tmp_path):
    for as_json in (False, True):
        path = str(tmp_path / f"i{as_json}.mcap")
        rec = Recorder(path, json=as_json, metadata={})
        rec.on_sample(PROX, prox(0), Proximity.SCHEMA, T0)
        rec.on_sample(PROX, b"\xc1not msgpack", Proximity.SCHEMA, T0 + 5)
        rec.on_sample(PROX, encode(WheelCommand(left=1, right=2)), Proximity.SCHEMA, T0 + 6)  # wrong fields
        assert rec.close().invalid == 2
        _, msgs, _ = read_all(path)
        bad = [(c, m) for _, c, m in msgs if m.log_time > T0]
        assert [m.data for _, m in bad] == [b"\xc1not msgpack", encode(WheelCommand(left=1, right=2))]
        assert all(m.publish_time == m.log_time and c.topic == PROX for c, m in bad)
        assert all(c.message_encoding == "msgpack" for c, _ in bad)
        if as_json:
            assert all(c.schema_id == 0 and "invalid" in c.metadata for c, _ in bad)


def test_unknown_keys_and_schemas_are_schemaless_msgpack(tmp_path):
    rec = Recorder(str(tmp_path / "u.mcap"), json=True, metadata={})
    rec.on_sample("khepera/k1/alive/learner", b"", None, T0)
    rec.on_sample("khepera/k1/custom", b"\x80", "user.Thing/3", T0 + 1)
    rec.on_sample(PROX, prox(0), None, T0 + 2)  # schema from the key
    assert rec.close().unknown == 2
    summary, msgs, _ = read_all(tmp_path / "u.mcap")
    by_topic = {c.topic: (s, c, m) for s, c, m in msgs}
    assert by_topic["khepera/k1/alive/learner"][0] is None
    assert by_topic["khepera/k1/custom"][1].metadata == {"schema": "user.Thing/3"}
    assert by_topic["khepera/k1/custom"][2].data == b"\x80"
    assert by_topic[PROX][0].name == Proximity.SCHEMA and by_topic[PROX][1].message_encoding == "json"


def _readable(path) -> int:
    with open(path, "rb") as f:
        return sum(1 for r in Scan(f) if type(r).__name__ == "Message")


def test_chunk_is_flushed_once_the_period_has_passed(tmp_path):
    clock, path = Clock(), str(tmp_path / "f.mcap")
    rec = Recorder(path, metadata={}, flush_period=1.0, clock=clock)
    for seq in range(3):
        rec.on_sample(PROX, prox(seq), Proximity.SCHEMA)
    assert _readable(path) == 0 and rec.saved == 0
    clock.now = 1_100_000_000
    rec.on_sample(PROX, prox(3), Proximity.SCHEMA)
    assert _readable(path) == 4 and rec.saved == 4
    rec.on_sample(PROX, prox(4), Proximity.SCHEMA)
    assert not rec.maybe_flush()
    clock.now = 2_200_000_000
    assert rec.maybe_flush() and _readable(path) == 5
    rec.close()


@pytest.mark.parametrize("bad", ["missing-dir/x.mcap", "."])
def test_unwritable_path_is_a_clear_error_at_open(tmp_path, bad):
    with pytest.raises(RecordError, match="cannot write"):
        Recorder(str(tmp_path / bad), metadata={})


def test_full_disk_at_open_is_a_clear_error():
    with pytest.raises(RecordError, match="cannot write /dev/full: No space left"):
        Recorder("/dev/full", metadata={})


class FullAfter(io.RawIOBase):
    """A file that raises ENOSPC once ``limit`` bytes have been written."""

    def __init__(self, path, limit: int):
        self.f, self.limit, self.count = open(path, "wb", buffering=0), limit, 0

    def writable(self):
        return True

    def write(self, b):
        if self.count + len(b) > self.limit:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.count += len(b)
        return self.f.write(b)

    def tell(self):
        return self.count

    def close(self):
        self.f.close()
        super().close()


def test_disk_full_while_writing_stops_with_what_was_saved(tmp_path):
    from khepera.tools.record.recover import recover

    path = tmp_path / "full.mcap"
    clock, stream = Clock(), FullAfter(path, 6000)
    rec = Recorder(io.BufferedWriter(stream, 64), metadata={}, clock=clock, compression="none")
    with pytest.raises(RecordError, match="No space left") as err:
        for seq in range(10_000):
            clock.now = seq * 200_000_000  # a flush every 5 messages
            rec.on_sample(PROX, prox(seq), Proximity.SCHEMA)
    saved = err.value.summary.saved
    assert 0 < saved < seq and "recover" in str(err.value)
    with pytest.raises(RecordError):
        rec.on_sample(PROX, prox(0), Proximity.SCHEMA)
    with pytest.raises(RecordError):
        rec.close()
    stream.f.flush()
    assert recover(str(path), str(tmp_path / "out.mcap")).messages >= saved


def test_metadata_values_become_strings(tmp_path):
    meta = standard_metadata("k1", ["khepera", "record", "x.mcap"], arena="paper", rate=2.5)
    rec = Recorder(str(tmp_path / "m.mcap"), metadata=meta)
    rec.add_metadata("services", {"alive": ["sim", "learner"], "count": 2})
    rec.close()
    _, _, metadata = read_all(tmp_path / "m.mcap")
    assert metadata["run"] == {"robot": "k1", "command": "khepera record x.mcap", "arena": "paper", "rate": "2.5"}
    assert metadata["services"] == {"alive": '["sim", "learner"]', "count": "2"}
    assert metadata["versions"]["mcap"] and metadata["versions"]["python"]


def test_close_is_idempotent_and_callers_may_use_threads(tmp_path):
    rec = Recorder(str(tmp_path / "t.mcap"), metadata={})

    def feed(robot):
        for seq in range(300):
            rec.on_sample(f"khepera/{robot}/sensors/proximity", prox(seq), Proximity.SCHEMA, T0 + seq)

    threads = [threading.Thread(target=feed, args=(f"r{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    summary = rec.close()
    assert rec.close() is summary
    assert summary.messages == 1200 and summary.total_gaps == 0


def test_recorder_throughput_reports_a_rate():
    assert recorder_throughput(300) > 0
    assert recorder_throughput(300, json=True) > 0


class _Wire:
    def subscribe_raw(self, key_expr, callback):
        self.deliver = callback

    def watch_alive(self, callback):
        pass

    def alive(self, name):
        pass


def test_record_session_hands_samples_over_and_bounds_its_encoding_cache(tmp_path):
    """What the zenoh callback hands over is recorded in order, with the schema its encoding names; a publisher
    of ever-new encodings does not grow the session's cache past its bound."""
    from khepera.tools.cli.record_cmds import RecordSession

    rec = Recorder(str(tmp_path / "s.mcap"), metadata={})
    wire = _Wire()
    session = RecordSession(wire, rec, ("khepera/**",))
    for seq in range(3):
        wire.deliver(PROX, prox(seq), f"application/msgpack;{Proximity.SCHEMA}", T0 + seq)
    for i in range(1000):
        wire.deliver(f"khepera/k1/x{i}", b"\x80", f"application/msgpack;user.T{i}/1", T0 + 10 + i)
    assert session.drain(0.0) == 1003
    assert len(session._schemas) <= 256
    summary = rec.close()
    assert summary.per_key[PROX] == 3 and summary.total_gaps == 0 and summary.unknown == 1000
    assert [m.sequence for _, c, m in read_all(tmp_path / "s.mcap")[1] if c.topic == PROX] == [0, 1, 2]


def test_a_key_with_only_invalid_payloads_gets_no_json_channel(tmp_path):
    rec = Recorder(str(tmp_path / "b.mcap"), json=True, metadata={})
    rec.on_sample(PROX, b"\xc1", Proximity.SCHEMA, T0)
    assert rec.close().invalid == 1
    summary, _, _ = read_all(tmp_path / "b.mcap")
    assert [c.message_encoding for c in summary.channels.values()] == ["msgpack"]


def test_json_of_a_valid_map_field_that_json_cannot_hold_never_stops_the_recorder(tmp_path):
    """A Stats map field holding bytes is written with them as base64; one nested beyond what json can
    write is counted invalid and kept raw; the recording goes on (control: a plain Stats next to them)."""
    from khepera.protocol import Stats, pack

    deep: dict = {}
    inner = deep
    for _ in range(300):
        inner["a"] = {}
        inner = inner["a"]
    stats = "khepera/k1/stats/x"
    rows = [{"stamp": 1.0, "seq": 0, "service": "x", "counters": {"b": b"\x00\x01"}},
            {"stamp": 1.0, "seq": 1, "service": "x", "counters": deep},
            {"stamp": 1.0, "seq": 2, "service": "x", "counters": {"n": 3}}]
    rec = Recorder(str(tmp_path / "s.mcap"), json=True, metadata={})
    for i, data in enumerate(rows):
        rec.on_sample(stats, pack(data), Stats.SCHEMA, T0 + i)
    summary = rec.close()
    assert summary.messages == 3 and summary.invalid == 1
    msgs = read_all(tmp_path / "s.mcap")[1]
    by_time = {m.log_time - T0: (c.message_encoding, m.data) for _, c, m in msgs}
    assert json.loads(by_time[0][1])["counters"] == {"b": "AAE="}
    assert by_time[1] == ("msgpack", pack(rows[1]))
    assert json.loads(by_time[2][1])["counters"] == {"n": 3}
