"""``khepera up``: services as processes, logs forwarded, stop-all or restart when one dies."""

from __future__ import annotations

import os
import signal

import pytest

from khepera import protocol as P
from khepera.services.node.runtime import Bus
from khepera.services.node.zconfig import ZenohOptions
from tests.integration.conftest import Proc, start_up, wait_until

pytestmark = pytest.mark.integration


def _pid_of(bus: Bus, service: str, timeout: float = 15.0) -> int:
    seen: list[P.Stats] = []
    bus.subscribe(P.Stats, lambda m, k: seen.append(m), key=P.stats_key(service))
    assert wait_until(lambda: seen, timeout), f"no stats from {service}"
    return int(seen[-1].counters["pid"])


def test_up_stops_everything_when_one_dies():
    up, endpoint = start_up("odometry", "obstacles")
    try:
        with Bus(ZenohOptions(connect=(endpoint,))) as bus:
            assert wait_until(lambda: len(bus.alive_services(timeout=0.5)) == 2, 20.0)
            os.kill(_pid_of(bus, "obstacles"), signal.SIGKILL)
            code, out = up.wait(timeout=20)
    finally:
        up.stop()
    assert code == 1, out
    assert "[obstacles" in out and "exited with code -9: stopping everything" in out
    assert "[odometry ] " in out and "odometry stopped" in out  # the others were stopped cleanly


def test_up_restart_brings_a_killed_service_back():
    up, endpoint = start_up("odometry", "obstacles", "--restart")
    try:
        with Bus(ZenohOptions(connect=(endpoint,))) as bus:
            assert wait_until(lambda: len(bus.alive_services(timeout=0.5)) == 2, 20.0)
            old = _pid_of(bus, "odometry")
            os.kill(old, signal.SIGKILL)
            pids: list[int] = []
            bus.subscribe(P.Stats, lambda m, k: pids.append(int(m.counters["pid"])), key=P.stats_key("odometry"))
            assert wait_until(lambda: pids and pids[-1] != old, 20.0, 0.1)  # the restarted process's stats
            assert wait_until(lambda: ("k1", "odometry") in bus.alive_services(timeout=0.5), 20.0)
            assert up.proc.poll() is None
        out = up.stop(signal.SIGINT)
    finally:
        up.stop()
    assert "restarting" in out
    assert up.proc.returncode == 0, out


def test_up_without_services_is_a_usage_error():
    code, out = Proc(["up"]).wait()
    assert code == 2 and "at least one service" in out


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    with open(f"/proc/{pid}/stat") as f:  # a zombie waiting for its reaper is gone too
        return f.read().split(")")[-1].split()[0] == "Z"


def test_services_die_with_a_killed_launcher():
    up, endpoint = start_up("odometry")
    try:
        with Bus(ZenohOptions(connect=(endpoint,))) as bus:
            assert wait_until(lambda: bus.alive_services(timeout=0.5), 20.0)
            pid = _pid_of(bus, "odometry")
        up.proc.send_signal(signal.SIGKILL)
        assert wait_until(lambda: _gone(pid), 10.0), "an orphaned service outlived its killed launcher"
    finally:
        up.stop()


def test_bad_endpoints_are_usage_errors():
    for args in (["router", "--listen", "nonsense"], ["ps", "--connect", "127.0.0.1:7447"]):
        code, out = Proc(args).wait()
        assert code == 2 and "not a zenoh endpoint" in out and "Traceback" not in out


@pytest.mark.parametrize("mode", ["peer", "client"])
def test_up_keeps_the_mode_it_is_given(mode):
    # --mode peer: the services are zenoh peers, so they link to each other (and to a peer that joins) directly,
    # the router only introducing them; the default, client, links every service to the router alone (control)
    up, endpoint = start_up("--mode", mode, "odometry", "obstacles")
    try:
        with Bus(ZenohOptions(mode="peer", connect=(endpoint,), listen=("tcp/127.0.0.1:0",))) as bus:
            assert wait_until(lambda: len(bus.alive_services(timeout=0.5)) == 2, 20.0)
            peers = lambda: list(bus.session.info.peers_zid())  # noqa: E731
            if mode == "peer":
                assert wait_until(lambda: len(peers()) >= 2, 20.0), f"direct peer links: {peers()}"
            else:
                assert not wait_until(lambda: peers(), 3.0), f"a client service linked to a peer: {peers()}"
    finally:
        up.stop()
