"""``khepera perf`` figure for the recorder: messages per second through ``khepera record``'s path, in process
(the subscriber callback's hand-over, the drain and :class:`Recorder`; zenoh itself is the bus section's).

The baseline is the bare mcap ``Writer`` writing the same file: the same message bytes
(the wire msgpack, or the json the recorder transcodes it to, made before the clock
starts), the same chunk size, compression and data CRCs, ``add_message`` once a message
with the receive time as ``log_time``, then ``finish``. So the ratio is what the
recorder's validation, gap counting, transcoding, bookkeeping and flushes cost on top
of just writing that file with mcap. The two are timed in turns (``repeat`` times),
so a load that comes and goes hits both alike (medians).
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time

import numpy as np
import orjson
from mcap.writer import Writer

from khepera.protocol import Proximity, encode, key, unpack
from khepera.protocol.jsonschema import json_schema

from khepera.tools.record.writer import COMPRESSION, Recorder

CHUNK_SIZE = 1 << 20  # [bytes] the recorder's default


def synthetic_proximity(n: int, seed: int = 0) -> list[bytes]:
    """``n`` Proximity payloads with seq 0..n-1 at 100 Hz stamps."""
    values = np.random.default_rng(seed).integers(0, 1024, size=(n, 8))
    return [encode(Proximity(stamp=1.7e9 + i * 0.01, seq=i, values=tuple(int(v) for v in values[i])))
            for i in range(n)]


class _Wire:
    """A stand-in for the Bus: keeps the sample callback that ``RecordSession`` subscribes."""

    def subscribe_raw(self, key_expr: str, callback) -> None:
        self.deliver = callback

    def watch_alive(self, callback) -> None:
        pass

    def alive(self, name: str) -> None:
        pass


def recorder_throughput(n: int = 20000, *, json: bool = False, compression: str = "zstd",
                        payloads: list[bytes] | None = None) -> float:
    """Messages per second through ``khepera record``'s path without zenoh: the subscriber callback's
    hand-over into the inbox, the drain (validation, gap count, transcoding, writing, flushes) and
    ``close``, into a temp file; checks zero gaps."""
    from khepera.tools.cli.record_cmds import RecordSession

    payloads = payloads or synthetic_proximity(n)
    topic, encoding = key(Proximity), f"application/msgpack;{Proximity.SCHEMA}"
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recorder(os.path.join(tmp, "perf.mcap"), json=json, compression=compression, metadata={},
                       chunk_size=CHUNK_SIZE)
        wire = _Wire()
        session = RecordSession(wire, rec, ("khepera/**",))
        t0 = time.perf_counter()
        for p in payloads:
            wire.deliver(topic, p, encoding, time.time_ns())
        while session.drain(0.0):
            pass
        summary = rec.close()
        elapsed = time.perf_counter() - t0  # [s]
    if summary.messages != len(payloads) or summary.total_gaps or summary.invalid:
        raise RuntimeError(f"recorder lost data: {summary.format()}")
    return len(payloads) / elapsed


def raw_writer_throughput(n: int = 20000, *, json: bool = False, compression: str = "zstd",
                          payloads: list[bytes] | None = None) -> float:
    """The baseline: the bare mcap Writer writing the bytes the recorder writes (see the module docstring)."""
    payloads = payloads or synthetic_proximity(n)
    bodies = [orjson.dumps(unpack(p), option=orjson.OPT_NON_STR_KEYS) for p in payloads] if json else payloads
    schema = orjson.dumps(json_schema(Proximity))
    with tempfile.TemporaryDirectory() as tmp, open(os.path.join(tmp, "raw.mcap"), "wb") as f:
        w = Writer(f, chunk_size=CHUNK_SIZE, compression=COMPRESSION[compression], enable_data_crcs=True)
        w.start()
        ch = w.register_channel(key(Proximity), "json" if json else "msgpack",
                                w.register_schema(Proximity.SCHEMA, "jsonschema", schema))
        t0 = time.perf_counter()
        for i, body in enumerate(bodies):
            now = time.time_ns()
            w.add_message(ch, now, body, now, sequence=i)
        w.finish()
        return len(bodies) / (time.perf_counter() - t0)


def paired(n: int, json: bool, repeat: int = 7) -> tuple[float, float]:
    """(recorder, bare Writer) [msg/s], each the median of ``repeat`` runs taken in turns (a median: on a
    shared machine the best of a few runs is whichever hit a quiet moment)."""
    payloads = synthetic_proximity(n)
    ours, raw = [], []
    for _ in range(repeat):
        raw.append(raw_writer_throughput(json=json, payloads=payloads))
        ours.append(recorder_throughput(json=json, payloads=payloads))
    return statistics.median(ours), statistics.median(raw)


def measure(quick: bool = False) -> list[dict]:
    """``khepera perf`` rows: our recorder (decode, gap check, schemas, flushes) vs the bare mcap Writer."""
    n, repeat = (5000, 2) if quick else (20000, 7)
    rows = []
    for json in (False, True):
        ours, raw = paired(n, json, repeat)
        rows.append({"figure": f"recorder, {'--json' if json else 'msgpack'}, zero gaps", "value": ours,
                     "baseline": raw, "unit": "msg/s",
                     "note": f"{n} Proximity in-process, median of {repeat}; baseline: bare mcap Writer, "
                             f"same {'json' if json else 'msgpack'} bytes, chunk size, zstd, CRCs"})
    return rows


if __name__ == "__main__":
    for as_json in (False, True):
        print(f"recorder ({'json' if as_json else 'msgpack'}): {recorder_throughput(json=as_json):,.0f} msg/s")
