"""One hop on loopback: the project's layer (validate + msgpack + typed bus) versus raw zenoh bytes.

Two peer sessions, one listening on a free loopback port and one connected to
it. Latency is half the round trip of a ping answered by a pong from the
other session; throughput is how many messages per second reach the other
session. Both are measured in the same run for raw bytes (a pre-encoded
payload put on a declared publisher, the subscriber only copies the bytes)
and for the layer (``Bus.publish`` encode and validate, ``Bus.subscribe``
decode and validate), with the **same publisher QoS** on both sides, so the
ratio is the layer's cost and not a QoS difference. Two QoS are measured:
``express`` (each put sent at once: what the stack uses, for control
latency) and ``batched`` (zenoh's default batching: the throughput limit).
"""

from __future__ import annotations

import threading
import time

import numpy as np

from khepera import protocol as P
from khepera.services.node.runtime import Bus
from khepera.services.node.zconfig import ZenohOptions, free_port

SAMPLE = P.Proximity(stamp=0.0, values=(12, 40, 300, 280, 35, 10, 0, 3))
PING, PONG = "khepera/perf/sensors/proximity", "khepera/perf/echo/proximity"


def _pair(express: bool) -> tuple[Bus, Bus]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    a = Bus(ZenohOptions(robot="perf", mode="peer", listen=(endpoint,)), express=express)
    b = Bus(ZenohOptions(robot="perf", mode="peer", connect=(endpoint,)), express=express)
    time.sleep(0.5)
    return a, b


def _raw_sub(bus: Bus, key: str, fn) -> None:
    """The baseline's subscriber: the payload's bytes, nothing decoded."""
    bus._keep.append(bus.session.declare_subscriber(key, lambda sample: fn(sample.payload.to_bytes())))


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
        ping, pong = a.declare_publisher(PING), b.declare_publisher(PONG)
        _raw_sub(b, PING, pong.put)
        _raw_sub(a, PONG, lambda data: got.set())
    time.sleep(0.3)
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        if layer:
            a.publish(SAMPLE, key=PING)
        else:
            ping.put(payload)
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
        _raw_sub(b, key, seen)
        pub = a.declare_publisher(key)
    time.sleep(0.3)
    payload = P.encode(SAMPLE)
    t0 = time.perf_counter()
    for _ in range(n):
        if layer:
            a.publish(SAMPLE, key=key)
        else:
            pub.put(payload)
    done.wait(30.0)
    return count[0] / (time.perf_counter() - t0)


def _measure_qos(express: bool, n_latency: int, n_throughput: int) -> dict:
    results = {}
    for layer in (False, True):
        a, b = _pair(express)
        try:
            lat = _latency(a, b, layer, n_latency) * 1e6
            tp = _throughput(a, b, layer, n_throughput)
        finally:
            a.close()
            b.close()
        results[layer] = (np.percentile(lat, 50), np.percentile(lat, 99), tp, len(lat))
    return results


def measure(quick: bool = False) -> list[dict]:
    """Rows of the perf table: layer figure, raw figure (same QoS), ratio; express and batched."""
    n_latency, n_throughput = (300, 3000) if quick else (2000, 20000)
    rows = []
    for express in (True, False):
        raw, ours = (r := _measure_qos(express, n_latency, n_throughput))[False], r[True]
        qos = "express" if express else "batched"
        rows += [
            {"figure": f"one-hop latency p50 ({qos})", "value": ours[0], "baseline": raw[0], "unit": "us",
             "note": f"{ours[3]} pings; baseline: raw zenoh bytes, same QoS"},
            {"figure": f"one-hop latency p99 ({qos})", "value": ours[1], "baseline": raw[1], "unit": "us", "note": ""},
            {"figure": f"one-hop throughput ({qos})", "value": ours[2], "baseline": raw[2], "unit": "msg/s",
             "note": f"{n_throughput} Proximity messages"},
        ]
    return rows
