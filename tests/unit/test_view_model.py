"""The view's pure part: addresses, batching per key, thinning, the hello message."""

from __future__ import annotations

import json
import threading

import pytest

from khepera.sim.arena import load_arena
from khepera.tools.view.model import BATCH_LIMIT, Coalescer, hello, parse_hostport, thin


@pytest.mark.parametrize("text, want", [("127.0.0.1:8080", ("127.0.0.1", 8080)), (":0", ("127.0.0.1", 0)),
                                        ("localhost", ("localhost", 9)), ("[::1]:81", ("::1", 81))])
def test_parse_hostport(text, want):
    assert parse_hostport(text, 9) == want


@pytest.mark.parametrize("text", ["host:http", "host:70000", "host:-1"])
def test_parse_hostport_refuses_bad_ports(text):
    with pytest.raises(ValueError, match="port"):
        parse_hostport(text, 9)


def test_fast_keys_keep_their_latest_and_curve_keys_keep_all():
    c = Coalescer()
    for i in range(10):
        c.put(float(i), "odometry", {"x": i})
        c.put(float(i) + 0.5, "learner/step", {"step": i})
    batch = c.take()
    assert [e[2]["x"] for e in batch if e[1] == "odometry"] == [9]
    assert [e[2]["step"] for e in batch if e[1] == "learner/step"] == list(range(10))
    assert [e[0] for e in batch] == sorted(e[0] for e in batch)
    assert c.take() == [] and len(c.history) == 11


def test_a_burst_is_bounded_per_batch():
    c = Coalescer()
    for i in range(BATCH_LIMIT + 50):
        c.put(float(i), "learner/step", {"step": i})
    batch = c.take()
    assert len(batch) == BATCH_LIMIT and batch[-1][2]["step"] == BATCH_LIMIT + 49


def test_puts_from_many_threads_all_arrive():
    c = Coalescer()
    threads = [threading.Thread(target=lambda n=n: [c.put(float(i), "episode", {"n": n}) for i in range(200)])
               for n in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert c.received == 800 and len(c.take()) == 800


def test_thin_keeps_episodes_and_limits_fast_keys():
    entries = [[i / 100, "odometry", {}] for i in range(100)] + [[0.5, "episode", {}], [0.51, "episode", {}]]
    out = thin(sorted(entries, key=lambda e: e[0]), rate=10.0)
    assert sum(e[1] == "odometry" for e in out) == 10
    assert sum(e[1] == "episode" for e in out) == 2


def test_hello_is_json_with_the_arena_and_the_eight_sensors():
    h = json.loads(json.dumps(hello("live", "k1", load_arena("paper"))))
    assert h["arena"]["name"] == "paper" and len(h["arena"]["segments"]) >= 4
    assert len(h["sensors"]) == 8 and h["ir_table"][0][0] == 1023
    assert hello("live", "k1")["arena"] is None
