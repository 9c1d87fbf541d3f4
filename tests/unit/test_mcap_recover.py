"""Recovery of files a crash left unfinished: every flushed message comes back, in order."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader

from khepera.protocol import Proximity
from khepera.tools.record.info import info
from khepera.tools.record.recover import RecoverError, recover
from khepera.tools.record.writer import Recorder

from .mcap_synth import T0, record, samples


def messages(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None  # finished and indexed
        return [(c.topic, m.data, m.log_time, m.publish_time, m.sequence)
                for _, c, m in reader.iter_messages(log_time_order=False)]


def killed_recording(path, rows, flush_every: int) -> int:
    """Write ``rows`` with a flush every ``flush_every`` messages and never close; returns messages saved."""
    clock = {"now": 0}
    rec = Recorder(str(path), metadata={"run": {"robot": "k1"}}, clock=lambda: clock["now"])
    for i, row in enumerate(rows):
        clock["now"] = (i // flush_every) * 1_000_000_000
        rec.on_sample(*row)
    saved = rec.saved
    rec._stream.flush()  # what the OS has of a killed process: everything write() was given
    return saved


def test_finished_file_is_copied_whole(tmp_path):
    rows = samples(10, 5)
    record(str(tmp_path / "a.mcap"), rows)
    report = recover(str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"))
    assert report.finished and not report.truncated
    assert report.messages == len(rows) and report.channels == 6 and report.schemas == 6
    assert report.metadata == 2  # run, recording
    assert messages(tmp_path / "b.mcap") == messages(tmp_path / "a.mcap")


def test_killed_writer_keeps_every_flushed_message(tmp_path):
    rows = samples(40, 20)
    saved = killed_recording(tmp_path / "k.mcap", rows, flush_every=50)
    assert 0 < saved < len(rows)
    report = recover(str(tmp_path / "k.mcap"), str(tmp_path / "r.mcap"))
    assert report.truncated and not report.finished and report.messages == saved
    got = messages(tmp_path / "r.mcap")
    assert [(t, d, lt) for t, d, lt, _, _ in got] == [(r[0], r[1], r[3]) for r in rows[:saved]]
    assert info(str(tmp_path / "r.mcap"))["finished"]


def test_cut_at_random_points_recovers_a_prefix(tmp_path):
    rows = samples(30, 10)
    killed_recording(tmp_path / "k.mcap", rows, flush_every=20)
    data = (tmp_path / "k.mcap").read_bytes()
    cuts = sorted(np.random.default_rng(7).integers(60, len(data) + 1, size=25))
    last = 0
    for cut in cuts:
        (tmp_path / "cut.mcap").write_bytes(data[:cut])
        report = recover(str(tmp_path / "cut.mcap"), str(tmp_path / "out.mcap"))
        got = messages(tmp_path / "out.mcap")
        assert len(got) == report.messages >= last
        assert [(t, d) for t, d, *_ in got] == [(r[0], r[1]) for r in rows[:len(got)]]
        last = len(got)
    assert last > len(rows) // 2


def test_sequence_and_publish_time_survive(tmp_path):
    rec = Recorder(str(tmp_path / "s.mcap"), metadata={})
    from khepera.protocol import encode, key

    for seq in range(5):
        rec.on_sample(key(Proximity), encode(Proximity(stamp=2.0 + seq, seq=seq, values=(1,) * 8)),
                      Proximity.SCHEMA, T0 + seq)
    rec.flush()
    recover(str(tmp_path / "s.mcap"), str(tmp_path / "o.mcap"))
    got = messages(tmp_path / "o.mcap")
    assert [(p, s) for *_, p, s in got] == [(int((2.0 + i) * 1e9), i) for i in range(5)]


def test_not_an_mcap_file(tmp_path):
    (tmp_path / "x.mcap").write_bytes(b"hello world, not an mcap file")
    with pytest.raises(RecoverError, match="not an MCAP file"):
        recover(str(tmp_path / "x.mcap"), str(tmp_path / "y.mcap"))
    with pytest.raises(RecoverError, match="cannot read"):
        recover(str(tmp_path / "missing.mcap"), str(tmp_path / "y.mcap"))
    with pytest.raises(RecoverError, match="different file"):
        recover(str(tmp_path / "x.mcap"), str(tmp_path / "x.mcap"))


def test_unwritable_output(tmp_path):
    record(str(tmp_path / "a.mcap"), samples(3, 2))
    with pytest.raises(RecoverError, match="cannot write"):
        recover(str(tmp_path / "a.mcap"), str(tmp_path / "no-dir" / "b.mcap"))
