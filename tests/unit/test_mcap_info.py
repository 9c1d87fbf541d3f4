"""``khepera info`` and the reading helpers: counts, rates, gaps, unfinished files, key filters."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from khepera.protocol import Proximity, WheelCommand, encode, key
from khepera.tools.record.info import format_info, info, per_key
from khepera.tools.record.reader import SeqGaps, iter_messages, key_matches, load_messages, read_metadata
from khepera.tools.record.writer import Recorder

from .mcap_synth import T0, record, samples


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("info") / "run.mcap")
    rows = samples(30, 10)
    record(path, rows)
    return path, rows


def test_counts_rates_and_times(recording):
    path, rows = recording
    d = info(path)
    assert d["finished"] and d["messages"] == len(rows) and d["gaps"] == 0
    assert d["start_ns"] == rows[0][3] and d["end_ns"] == max(r[3] for r in rows)
    assert d["duration"] == pytest.approx((d["end_ns"] - d["start_ns"]) * 1e-9)
    by_topic = {c["topic"]: c for c in d["channels"]}
    assert by_topic[key(Proximity)]["count"] == 40
    assert by_topic[key(Proximity)]["rate"] == pytest.approx(10.0)  # [Hz] the synthetic run is at 10 Hz
    assert by_topic[key(Proximity)]["schema"] == Proximity.SCHEMA
    assert by_topic[key(Proximity)]["encoding"] == "msgpack"
    assert d["chunks"] == {"zstd": 1}
    assert d["metadata"]["run"]["arena"] == "paper"
    assert per_key(d) == {t: sum(1 for r in rows if r[0] == t) for t in by_topic}
    text = format_info(d)
    assert "[finished]" in text and key(Proximity) in text and "10.00 Hz" in text and "arena=paper" in text


def test_gaps_from_sequence_numbers_per_source(tmp_path):
    path = str(tmp_path / "g.mcap")
    rec = Recorder(path, json=True, metadata={})
    for seq in (0, 1, 4, 5, 9):  # 2 + 3 missing
        rec.on_sample(key(Proximity), encode(Proximity(seq=seq, values=(0,) * 8)), Proximity.SCHEMA, T0 + seq)
    for seq, source in [(0, "a"), (0, "b"), (1, "a"), (2, "a"), (1, "b"), (3, "b")]:  # b misses 2
        rec.on_sample(key(WheelCommand), encode(WheelCommand(seq=seq, left=0, right=0, source=source)),
                      WheelCommand.SCHEMA, T0 + 20 + seq)
    rec.on_sample(key(Proximity), b"junk", Proximity.SCHEMA, T0 + 50)
    summary = rec.close()
    d = info(path)
    gaps = {c["topic"]: c["gaps"] for c in d["channels"] if c["gaps"]}
    assert gaps == summary.gaps == {key(Proximity): 5, key(WheelCommand): 1}
    assert sum(c["invalid"] for c in d["channels"]) == 1
    assert "5 gaps" in format_info(d)


def test_unfinished_file_says_to_recover(tmp_path, recording):
    path, rows = recording
    data = open(path, "rb").read()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) - 300])  # the summary and footer are gone
    d = info(str(cut))
    assert not d["finished"] and d["messages"] == len(rows)
    assert "UNFINISHED" in format_info(d) and "khepera recover" in format_info(d)


def test_not_an_mcap_file(tmp_path):
    (tmp_path / "x.mcap").write_bytes(b"")
    with pytest.raises(ValueError, match="not an MCAP file"):
        info(str(tmp_path / "x.mcap"))


@pytest.mark.parametrize("pattern, key_, hit", [
    ("khepera/**", "khepera/k1/sensors/proximity", True),
    ("khepera/*/odometry", "khepera/k1/odometry", True),
    ("khepera/*/odometry", "khepera/k1/sim/pose", False),
    ("khepera/k1/sensors/*", "khepera/k1/sensors/encoders", True),
    ("khepera/k1/sensors/*", "khepera/k1/sensors", False),
    ("**/pose", "khepera/k1/sim/pose", True),
    ("khepera/k1/**/step", "khepera/k1/learner/step", True),
    ("khepera/k2/**", "khepera/k1/odometry", False),
])
def test_key_expressions(pattern, key_, hit):
    assert key_matches(pattern, key_) is hit


def test_iter_messages_in_log_time_order_with_key_filter(recording, tmp_path):
    path, rows = recording
    got = list(iter_messages(path, ["khepera/*/odometry", "**/pose"]))
    want = sorted((r for r in rows if r[0].endswith(("odometry", "pose"))), key=lambda r: r[3])
    assert [(t, k, p) for t, k, _, _, p in got] == [(r[3], r[0], r[1]) for r in want]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(open(path, "rb").read()[:-300])
    assert list(iter_messages(str(cut), ["**/pose"])) == list(iter_messages(path, ["**/pose"]))
    assert read_metadata(str(cut))["run"] == read_metadata(path)["run"] == {"robot": "k1", "arena": "paper"}


def test_load_messages_decodes_with_receive_time(recording):
    path, rows = recording
    loaded = load_messages(path, ["**/learner/step"])
    steps = loaded[key_ := "khepera/k1/learner/step"]
    assert list(loaded) == [key_] and len(steps) == 40
    assert steps[0]["_log_time"] == pytest.approx(T0 * 1e-9) and steps[-1]["phase"] == "test"


def test_replay_plan_gives_wire_bytes_at_scaled_offsets(tmp_path, recording):
    from khepera.tools.record.reader import replay_plan

    path, rows = recording
    jpath = str(tmp_path / "j.mcap")
    record(jpath, rows, json=True)
    for p in (path, jpath):
        plan = list(replay_plan(p, ["**/odometry"], rate=2.0))
        want = [r for r in rows if r[0].endswith("odometry")]
        assert [(k, s, b) for _, k, s, b in plan] == [(r[0], r[2], r[1]) for r in want]
        assert [o for o, *_ in plan] == pytest.approx([(r[3] - want[0][3]) * 0.5e-9 for r in want])
    with pytest.raises(ValueError, match="rate"):
        next(replay_plan(path, rate=0))


_ops = st.lists(st.one_of(st.tuples(st.just("next"), st.integers(0, 3)), st.tuples(st.just("repeat"), st.just(0)),
                          st.tuples(st.just("restart"), st.integers(0, 5))), max_size=40)


def _seqs(ops, start: int) -> list[int]:
    seqs = [start]
    for op, n in ops:
        seqs.append(seqs[-1] + 1 + n if op == "next" else seqs[-1] if op == "repeat" else n)
    return seqs


@settings(max_examples=200, deadline=None)
@given(a=_ops, b=_ops, start=st.integers(0, 10**6), order=st.randoms(use_true_random=False))
def test_seq_gaps_over_random_runs_with_repeats_and_restarts(a, b, start, order):
    """Missing = the skipped seqs within each run; a repeat or a step back is a restart (a new run), never a
    negative gap; each stream (key, source) is counted on its own, however they interleave."""
    streams = {("k", "a"): _seqs(a, start), ("k", "b"): _seqs(b, 0)}
    tagged = [(s, i) for s, seqs in streams.items() for i in range(len(seqs))]
    order.shuffle(tagged)
    tagged.sort(key=lambda t: t[1])  # each stream in its own order, interleaved across streams
    gaps = SeqGaps()
    for stream, i in tagged:
        gaps.observe(stream, streams[stream][i])
    for stream, seqs in streams.items():
        pairs = list(zip(seqs, seqs[1:]))
        assert gaps.missing.get(stream, 0) == sum(new - old - 1 for old, new in pairs if new > old)
        assert gaps.restarts.get(stream, 0) == sum(new <= old for old, new in pairs)


def test_seq_gap_after_a_restart_counts_from_the_new_run():
    gaps = SeqGaps()
    assert [gaps.observe("k", s) for s in (100, 101, 101, 0, 1, 3)] == [0, 0, 0, 0, 0, 1]
    assert gaps.missing["k"] == 1 and gaps.restarts["k"] == 2


def test_seq_gaps_per_key_sum_the_sources_of_a_key():
    gaps = SeqGaps()
    for stream, seqs in ((("k", "a"), (0, 2)), (("k", "b"), (0, 3)), ("plain", (5, 9))):
        for s in seqs:
            gaps.observe(stream, s)
    assert gaps.per_key() == {"k": 3, "plain": 3}
