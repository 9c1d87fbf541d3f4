"""The zenoh layer between real processes: pub -> echo, ps and liveliness, garbage input."""

from __future__ import annotations

import json
import signal
import time

import pytest

from khepera import protocol as P
from khepera.services.node.runtime import Bus
from tests.integration.conftest import wait_for_subscriber, wait_until

pytestmark = pytest.mark.integration


def test_pub_to_echo_across_processes(spawn, zopts):
    echo = spawn("echo", "odometry", "--count", "3", "--json")
    with Bus(zopts) as bus:
        assert wait_for_subscriber(bus, P.key(P.Odometry)), echo.stop()  # the echo has subscribed
    pub = spawn("pub", "odometry", '{"x": 0.1, "y": 0.2, "theta": 0.5, "v": 0, "omega": 0}', "--rate", "20",
                "--count", "200")
    code, out = echo.wait(timeout=20)
    pub.stop()
    assert code == 0, out
    lines = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert len(lines) == 3
    assert lines[0]["key"] == "khepera/k1/odometry" and lines[0]["x"] == 0.1
    assert [m["seq"] for m in lines] == sorted(m["seq"] for m in lines)


def test_pub_rejects_invalid_fields_with_exit_2(spawn):
    code, out = spawn("pub", "cmd/wheels", '{"left": 1.5, "right": 0}').wait()
    assert code == 2 and "left" in out
    code, out = spawn("pub", "no/such/key", "{}").wait()
    assert code == 2 and "no message" in out


def test_ps_sees_a_service_and_loses_it_after_sigkill(spawn, zopts):
    svc = spawn("odometry")
    with Bus(zopts) as bus:
        assert wait_until(lambda: ("k1", "odometry") in bus.alive_services(timeout=0.5), 15.0)
        code, out = spawn("ps").wait()
        assert code == 0 and "odometry" in out
        svc.proc.send_signal(signal.SIGKILL)
        killed = time.monotonic()
        gone = wait_until(lambda: ("k1", "odometry") not in bus.alive_services(timeout=0.3), 2.0, 0.05)
        assert gone and time.monotonic() - killed < 2.0


def test_subscriber_fed_garbage_keeps_running_and_counts(spawn, zopts):
    spawn("odometry")
    with Bus(zopts) as bus:
        assert wait_until(lambda: bus.alive_services(timeout=0.5), 15.0)
        stats: list[P.Stats] = []
        bus.subscribe(P.Stats, lambda m, k: stats.append(m), key=P.stats_key("odometry"))
        odo: list[P.Odometry] = []
        bus.subscribe(P.Odometry, lambda m, k: odo.append(m))
        key = P.key(P.Encoders)
        for junk in (b"", b"\xc1", b"garbage", P.pack({"left": "x"}), P.pack([1, 2]), b"\x00" * 1000):
            bus.put_raw(key, junk)
        for i in range(5):
            bus.publish(P.Encoders(stamp=time.time(), left=100 * i, right=100 * i))
            time.sleep(0.02)
        assert wait_until(lambda: len(odo) >= 5, 5.0)

        def counted():
            return stats and stats[-1].counters["keys"].get(key, {}).get("invalid", 0) == 6

        assert wait_until(counted, 5.0), stats[-1:] if stats else "no stats"
