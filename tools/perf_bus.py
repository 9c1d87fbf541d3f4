"""One hop on loopback: the project's layer (validate + msgpack + typed bus) versus raw zenoh bytes.

Two peer sessions, one listening on a free loopback port and one connected to
it. Latency is half the round trip of a ping answered by a pong from the
other session; throughput is how many messages per second reach the other
session. Both are measured on the same sessions, in the same run, for raw
bytes (a pre-encoded payload, no decode) and for the layer (``Bus.publish``
encode and validate, ``Bus.subscribe`` decode and validate).
"""

from __future__ import annotations

import threading
import time

import numpy as np

from khepera import protocol as P
from khepera.services.runtime import Bus
from khepera.services.zconfig import ZenohOptions, free_port

SAMPLE = P.Proximity(stamp=0.0, values=(12, 40, 300, 280, 35, 10, 0, 3))
PING, PONG = "khepera/perf/sensors/proximity", "khepera/perf/echo/proximity"


def _pair() -> tuple[Bus, Bus]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    a = Bus(ZenohOptions(robot="perf", mode="peer", listen=(endpoint,)))
    b = Bus(ZenohOptions(robot="perf", mode="peer", connect=(endpoint,)))
    time.sleep(0.5)
    return a, b


def _wait(event: threading.Event, timeout: float = 2.0) -> bool:
    ok = event.wait(timeout)
    event.clear()
    return ok


def _latency(a: Bus, b: Bus, layer: bool, n: int) -> np.ndarray:
    got = threading.Event()
    payload = P.encode(SAMPLE)
    if layer:
        b.subscribe(P.Proximity, lambda m, k: b.publish(m, key=PONG), key=PING)
        a.subscribe(P.Proximity, lambda m, k: got.set(), key=PONG)
    else:
        b.subscribe_raw(PING, lambda k, data, enc, t: b.put_raw(PONG, data))
        a.subscribe_raw(PONG, lambda k, data, enc, t: got.set())
    time.sleep(0.3)
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        if layer:
            a.publish(SAMPLE, key=PING)
        else:
            a.put_raw(PING, payload)
        if _wait(got):
            out.append((time.perf_counter() - t0) / 2)
    return np.array(out)


def _throughput(a: Bus, b: Bus, layer: bool, n: int) -> float:
    count = [0]
    done = threading.Event()

    def seen(*_):
        count[0] += 1
        if count[0] >= n:
            done.set()

    key = f"khepera/perf/tp{'l' if layer else 'r'}/x"
    if layer:
        b.subscribe(P.Proximity, seen, key=key)
    else:
        b.subscribe_raw(key, seen)
    time.sleep(0.3)
    payload = P.encode(SAMPLE)
    t0 = time.perf_counter()
    for _ in range(n):
        if layer:
            a.publish(SAMPLE, key=key)
        else:
            a.put_raw(key, payload)
    done.wait(30.0)
    return count[0] / (time.perf_counter() - t0)


def measure(quick: bool = False) -> list[dict]:
    """Rows of the perf table: layer figure, raw figure, ratio."""
    n_latency, n_throughput = (300, 3000) if quick else (2000, 20000)
    results = {}
    for layer in (False, True):
        a, b = _pair()
        try:
            lat = _latency(a, b, layer, n_latency) * 1e6
            tp = _throughput(a, b, layer, n_throughput)
        finally:
            a.close()
            b.close()
        results[layer] = (np.percentile(lat, 50), np.percentile(lat, 99), tp, len(lat))
    raw, ours = results[False], results[True]
    return [
        {"figure": "one-hop latency p50", "value": ours[0], "baseline": raw[0], "unit": "us",
         "note": f"{ours[3]} pings, raw zenoh bytes as baseline"},
        {"figure": "one-hop latency p99", "value": ours[1], "baseline": raw[1], "unit": "us", "note": ""},
        {"figure": "one-hop throughput", "value": ours[2], "baseline": raw[2], "unit": "msg/s",
         "note": f"{n_throughput} Proximity messages"},
    ]
