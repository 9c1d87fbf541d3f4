"""``khepera perf`` figure for the recorder: messages per second through :class:`Recorder`, in process."""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from khepera.protocol import Proximity, encode, key

from .mcap_writer import Recorder


def synthetic_proximity(n: int, seed: int = 0) -> list[bytes]:
    """``n`` Proximity payloads with seq 0..n-1 at 100 Hz stamps."""
    values = np.random.default_rng(seed).integers(0, 1024, size=(n, 8))
    return [encode(Proximity(stamp=1.7e9 + i * 0.01, seq=i, values=tuple(int(v) for v in values[i])))
            for i in range(n)]


def recorder_throughput(n: int = 20000, *, json: bool = False, compression: str = "zstd") -> float:
    """Messages per second sustained by ``on_sample`` + ``close`` into a temp file; checks zero gaps."""
    payloads = synthetic_proximity(n)
    topic, schema = key(Proximity), Proximity.SCHEMA
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recorder(os.path.join(tmp, "perf.mcap"), json=json, compression=compression, metadata={})
        t0 = time.perf_counter()
        for p in payloads:
            rec.on_sample(topic, p, schema, time.time_ns())
        summary = rec.close()
        elapsed = time.perf_counter() - t0  # [s]
    if summary.messages != n or summary.total_gaps or summary.invalid:
        raise RuntimeError(f"recorder lost data: {summary.format()}")
    return n / elapsed


if __name__ == "__main__":
    for as_json in (False, True):
        print(f"recorder ({'json' if as_json else 'msgpack'}): {recorder_throughput(json=as_json):,.0f} msg/s")


def raw_writer_throughput(n: int = 20000) -> float:
    """The baseline: the bare mcap Writer on the same payloads (no decode, no gap check)."""
    from mcap.writer import CompressionType, Writer

    payloads = synthetic_proximity(n)
    with tempfile.TemporaryDirectory() as tmp, open(os.path.join(tmp, "raw.mcap"), "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        ch = w.register_channel(key(Proximity), "msgpack", w.register_schema(Proximity.SCHEMA, "jsonschema", b"{}"))
        t0 = time.perf_counter()
        for i, p in enumerate(payloads):
            now = time.time_ns()
            w.add_message(ch, now, p, now, sequence=i)
        w.finish()
        return n / (time.perf_counter() - t0)


def measure(quick: bool = False) -> list[dict]:
    """``khepera perf`` rows: our recorder (decode, gap check, schemas, flushes) vs the bare mcap Writer."""
    n = 5000 if quick else 20000
    raw = raw_writer_throughput(n)
    return [
        {"figure": "recorder, msgpack, zero gaps", "value": recorder_throughput(n), "baseline": raw,
         "unit": "msg/s", "note": f"{n} Proximity payloads in-process; baseline: bare mcap Writer"},
        {"figure": "recorder, --json, zero gaps", "value": recorder_throughput(n, json=True), "baseline": raw,
         "unit": "msg/s", "note": "transcoded to json + jsonschema"},
    ]
