"""The driver against the simulator's serial emulation: a real pty (pyserial 8N2) and socket://.

The robot side is ``khepera.sim.pty_server`` over a ``World`` in the open arena,
with its reply faults (garble, drop, truncate, delay) and a port that vanishes
and comes back under the same symlink, as a USB-serial adapter does. A spy on
the protocol records every command line the robot received.
"""

from __future__ import annotations

import json
import os
import math
import logging
import signal
import socket
import subprocess
import sys
import time

import pytest
import zenoh

from khepera.protocol import Encoders, Proximity, WheelCommand, encode, key, validate
from khepera.services.node.core import FakeBus
from khepera.services.robot.link import DriverConfig, KheperaLink, LinkError, PortBusy, PortNotFound
from khepera.services.driver import DriverCore, measure_poll_rate
from khepera.sim.arena import load_arena
from khepera.sim.pty_server import Faults, PtyServer, SocketServer
from khepera.sim.world import World

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]


def spy_on(server) -> list[bytes]:
    """Record the command lines the simulated robot handles."""
    received: list[bytes] = []
    handle = server.protocol.handle

    def recording(line: bytes) -> bytes:
        received.append(bytes(line))
        return handle(line)

    server.protocol.handle = recording
    return received


def world() -> World:
    return World(load_arena("open"), seed=0, wheel_limit=127)  # the hardware's limit: clamping is the driver's


@pytest.fixture
def robot(tmp_path):
    server = PtyServer(world(), link=tmp_path / "khepera", faults=Faults(seed=0))
    server.received = spy_on(server)
    server.start()
    yield server
    server.stop()


SLACK = 0.5  # [s] reply timeout where timeouts are not the subject (a loaded machine can pause a thread)


def config(robot, **kw) -> DriverConfig:
    return DriverConfig(port=str(robot.link), **{"reply_timeout": SLACK, **kw})


def run(core: DriverCore, bus: FakeBus, seconds: float, until=None) -> None:
    """Tick ``core`` at its period, as the runner does, for ``seconds`` or until ``until()``."""
    end = time.monotonic() + seconds
    now = time.monotonic()
    while now < end and not (until and until()):
        bus.tick(now)
        time.sleep(max(0.0, core.tick_period - (time.monotonic() - now)))
        now = time.monotonic()


def started(robot, **kw) -> tuple[DriverCore, FakeBus]:
    core = DriverCore(config(robot, **kw))
    bus = FakeBus(core)
    bus.tick(time.monotonic())
    run(core, bus, 20.0, until=lambda: core.state == "up")  # a starved first handshake may time out: retried
    assert core.state == "up"
    return core, bus


def test_handshake_names_the_firmware_over_8n2(robot):
    link = KheperaLink(config(robot))
    link.open()
    assert link.handshake() == "BIOS 5.02, protocol 5.01"
    assert (link._ser.bytesize, link._ser.parity, link._ser.stopbits) == (8, "N", 2)
    link.close()
    assert robot.received == [b"B", b"D,0,0"]


def test_polls_n_and_h_every_tick_and_publishes_valid_messages(robot):
    core = DriverCore(config(robot, poll_hz=50.0))
    bus = FakeBus(core)
    run(core, bus, 0.5)
    polls = core.stats()["polls"]
    assert polls > 0
    stats = core.stats()
    sent = robot.received.count(b"N") + robot.received.count(b"H")
    assert sent == 2 * polls + stats["resyncs"] + stats["failures"]  # each tick one N and one H, plus any resends
    assert len(bus.of_type(Proximity)) == len(bus.of_type(Encoders)) == polls
    for msg in bus.outputs:
        validate(msg)
    assert core.stats()["poll_hz"] > 0 and core.stats()["poll_hz_target"] == 50.0
    core.on_stop(time.monotonic())


def test_poll_rate_perf(robot, capsys):
    core = DriverCore(config(robot, poll_hz=20.0))
    hz = measure_poll_rate(core, seconds=1.0)
    deadline = time.monotonic() + 20.0  # a starved process needs more polls before its stats show a rate
    while core.stats()["poll_hz"] == 0 and time.monotonic() < deadline:
        hz = measure_poll_rate(core, seconds=1.0)
    core.on_stop(time.monotonic())
    with capsys.disabled():
        print(f"\ndriver over the sim pty: {hz:.1f} polls/s for a 20 Hz target (stats: {core.stats()['poll_hz']} Hz)")
    assert hz > 0 and core.stats()["poll_hz"] > 0


def test_command_is_clamped_then_watchdog_stops(robot):
    core, bus = started(robot, wheel_limit=10, cmd_timeout=0.3)
    bus.send(WheelCommand(left=60, right=-8), now=time.monotonic())
    run(core, bus, 5.0, until=lambda: robot.world.speeds == (10, -8))
    assert robot.world.speeds == (10, -8) and b"D,10,-8" in robot.received
    run(core, bus, 5.0, until=lambda: robot.world.speeds == (0, 0))
    assert robot.world.speeds == (0, 0)
    last_d = max(i for i, line in enumerate(robot.received) if line.startswith(b"D"))
    assert robot.received[last_d] == b"D,0,0" and set(robot.received[last_d + 1:]) <= {b"N", b"H"}
    assert core.stats()["watchdog_stops"] == 1
    core.on_stop(time.monotonic())


@pytest.mark.parametrize("fault", ["garble", "truncate"])
def test_bad_replies_are_counted_and_resynchronised(robot, fault):
    core, bus = started(robot, reply_timeout=0.05)
    setattr(robot.faults, fault, 0.3)
    run(core, bus, 1.0)
    setattr(robot.faults, fault, 0.0)
    run(core, bus, 5.0, until=lambda: core.state == "up")
    polls = core.stats()["polls"]
    run(core, bus, 5.0, until=lambda: core.stats()["polls"] > polls)
    stats = core.stats()
    assert stats["garbled"] > 0 and stats["resyncs"] > 0 and stats["polls"] > polls
    for msg in bus.outputs:
        validate(msg)  # nothing garbled got through
    core.on_stop(time.monotonic())


def test_late_replies_are_resynchronised(robot):
    core, bus = started(robot, reply_timeout=0.05)
    robot.faults.delay = 0.08
    run(core, bus, 0.6)
    robot.faults.delay = 0.0
    run(core, bus, 5.0, until=lambda: core.state == "up")
    polls = core.stats()["polls"]
    run(core, bus, 5.0, until=lambda: core.stats()["polls"] > polls)
    assert core.stats()["timeouts"] >= 1 and core.stats()["polls"] > polls
    assert core.stats()["stale"] + core.stats()["garbled"] >= 1  # the late replies were met and dropped
    core.on_stop(time.monotonic())


def test_silent_robot_counts_timeouts_without_crashing(robot):
    core, bus = started(robot, reply_timeout=0.05, reconnect_backoff=(0.1, 0.2))
    robot.faults.drop = 1.0
    polls = core.stats()["polls"]
    run(core, bus, 0.8)
    assert core.state == "mute" and core.stats()["polls"] == polls
    assert core.stats()["timeouts"] >= 4
    robot.faults.drop = 0.0
    run(core, bus, 5.0, until=lambda: core.state == "up")
    assert core.state == "up"
    core.on_stop(time.monotonic())


def test_vanishing_pty_is_reopened_and_rehandshaken(robot):
    core, bus = started(robot, reconnect_backoff=(0.1, 0.4))
    robot.vanish()
    run(core, bus, 0.6)
    assert core.state == "lost"
    robot.received.clear()
    robot.reappear()
    bus.send(WheelCommand(left=2, right=2), now=time.monotonic())
    run(core, bus, 5.0, until=lambda: robot.world.speeds == (2, 2))
    assert core.state == "up" and core.stats()["reconnects"] == 1
    assert robot.received[0] == b"B"  # re-handshake first (repeated if a reply came late under load)
    assert set(robot.received[: robot.received.index(b"D,2,2")]) == {b"B"}
    core.on_stop(time.monotonic())


def test_on_stop_sends_stop(robot):
    core, bus = started(robot)
    bus.send(WheelCommand(left=7, right=7), now=time.monotonic())
    run(core, bus, 5.0, until=lambda: robot.world.speeds == (7, 7))
    core.on_stop(time.monotonic())
    assert robot.world.speeds == (0, 0) and robot.received[-1] == b"D,0,0"
    assert not core.link.is_open


def test_give_up_sends_a_last_stop(robot):
    core, bus = started(robot, reply_timeout=0.05, give_up_after=0.5, reconnect_backoff=(0.1, 0.1))
    robot.faults.drop = 1.0
    with pytest.raises(LinkError, match="giving up"):
        run(core, bus, 5.0)
    assert robot.received[-1] == b"D,0,0"


def test_socket_url_works_too():
    server = SocketServer(world())
    received = spy_on(server)
    with server:
        core = DriverCore(DriverConfig(port=server.url, reply_timeout=SLACK))
        bus = FakeBus(core)
        assert core.connect() == "BIOS 5.02, protocol 5.01"
        bus.send(WheelCommand(left=3, right=-3), now=time.monotonic())
        out = bus.tick(time.monotonic())
        assert [type(m) for m in out] == [Proximity, Encoders]
        assert server.world.speeds == (3, -3)
        core.on_stop(time.monotonic())
        assert server.world.speeds == (0, 0)
    assert received == [b"B", b"D,3,-3", b"N", b"H", b"D,0,0"]


def test_missing_port_is_port_not_found(tmp_path):
    with pytest.raises(PortNotFound, match="check --port"):
        DriverCore(DriverConfig(port=str(tmp_path / "no-robot"))).connect()


def free_endpoint() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def driver_process(port: str, endpoint: str, *extra: str) -> subprocess.Popen:
    """The driver as a process; with faulthandler on, so SIGABRT prints every thread's stack (``stop_within``)."""
    cmd = [sys.executable, "-m", "khepera.tools.cli.cli", "driver", "--port", port, "-m", "peer", "-l", endpoint, *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONFAULTHANDLER": "1"})


def stop_within(proc: subprocess.Popen, signum: int, timeout: float = 20.0) -> str:
    """Send ``signum`` and return the process's output once it has ended. A process still running after
    ``timeout`` fails the test with its threads' stacks (where it hangs), taken with SIGABRT."""
    proc.send_signal(signum)
    try:
        return proc.communicate(timeout=timeout)[0]
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        out = proc.communicate(timeout=10)[0]
        pytest.fail(f"still running {timeout:g} s after signal {signum}; its output and stacks:\n{out}")


def session_to(*endpoints: str) -> zenoh.Session:
    conf = zenoh.Config()
    for k, v in (("mode", '"peer"'), ("connect/endpoints", json.dumps(list(endpoints))),
                 ("scouting/multicast/enabled", "false")):
        conf.insert_json5(k, v)
    return zenoh.open(conf)


def test_missing_port_exits_2_with_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "khepera.tools.cli.cli", "driver", "--port", str(tmp_path / "none"),
                           "--wait-for-port", "0"], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"cannot open serial port {str(tmp_path / 'none')!r}: No such file" in lines[0]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_driver_process_stops_the_wheels_on_signal(robot, signum):
    endpoint = free_endpoint()
    proc = driver_process(str(robot.link), endpoint)
    try:
        with session_to(endpoint) as session:
            deadline = time.monotonic() + 60.0  # the driver process's start, on a loaded machine
            while robot.world.speeds != (10, -4) and time.monotonic() < deadline:
                session.put(key(WheelCommand), encode(WheelCommand(left=50, right=-4, source="test")))
                time.sleep(0.05)
        assert robot.world.speeds == (10, -4)  # clamped to the default limit of 10
        out = stop_within(proc, signum)
    finally:
        proc.kill()
    assert proc.returncode == 0, out
    assert robot.world.speeds == (0, 0) and robot.received[-1] == b"D,0,0"
    assert "D,0,0 confirmed" in out


def test_a_second_link_cannot_open_a_port_in_use(robot):
    core, bus = started(robot)
    with pytest.raises(PortBusy, match=f"cannot open serial port {str(robot.link)!r}: in use by another process"):
        KheperaLink(config(robot)).open()
    core.on_stop(time.monotonic())
    link = KheperaLink(config(robot))  # positive control: once the first has closed it, the port opens
    link.open()
    assert link.handshake().startswith("BIOS")
    link.close()


def test_a_reconnecting_driver_does_not_take_over_a_port_held_elsewhere(robot, caplog):
    core, bus = started(robot, reconnect_backoff=(0.1, 0.2))
    robot.vanish()
    run(core, bus, 5.0, until=lambda: core.state == "lost")
    robot.reappear()
    other = KheperaLink(config(robot))
    other.open()  # another process got the replugged port first
    robot.received.clear()
    with caplog.at_level(logging.INFO, "khepera.driver"):
        run(core, bus, 1.0)
    assert core.state == "lost" and robot.received == []  # tried, and never wrote a byte to the robot
    assert any("in use by another process" in r.getMessage() for r in caplog.records)
    other.close()
    run(core, bus, 5.0, until=lambda: core.state == "up")  # positive control: freed, it is taken
    assert core.state == "up"
    core.on_stop(time.monotonic())


def test_two_driver_processes_on_one_port_the_second_exits_2(robot):
    first = driver_process(str(robot.link), free_endpoint())
    try:
        line = first.stdout.readline()
        assert "firmware BIOS" in line, line  # the first has the port and the robot answered it
        proc = subprocess.run([sys.executable, "-m", "khepera.tools.cli.cli", "driver", "--port", str(robot.link),
                               "--wait-for-port", "0"], capture_output=True, text=True, timeout=30)
        assert proc.returncode == 2
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and f"cannot open serial port {str(robot.link)!r}: in use by another process" in lines[0]
        assert first.poll() is None  # the first goes on driving
    finally:
        first.terminate()
        first.communicate(timeout=20)


def timed_spy(server) -> list[tuple[float, bytes]]:
    """(monotonic time, command line) of every line the simulated robot handles."""
    seen: list[tuple[float, bytes]] = []
    handle = server.protocol.handle

    def recording(line: bytes) -> bytes:
        seen.append((time.monotonic(), bytes(line)))
        return handle(line)

    server.protocol.handle = recording
    return seen


def first_after(seen: list[tuple[float, bytes]], line: bytes, t: float) -> float | None:
    return next((at for at, got in list(seen) if got == line and at >= t), None)


SCHEDULING = 0.15  # [s] how late this test process's pty server may handle a line on a loaded machine


def test_watchdog_stop_does_not_wait_for_a_slow_poll(tmp_path, capsys):
    """At --poll-hz 0.2 (and 20 % garbled replies) the stop comes as soon after the last command as at 20 Hz.

    Claim: every watchdog stop comes within cmd_timeout (0.5 s) + the control margin after the last put,
    the margin being the worst of the 20 Hz driver's command latency and stop delay, plus one watchdog tick,
    plus SCHEDULING: the stop's moment is when the pty server, a thread of this test process, handles the line,
    and on a loaded 2-core machine one server can lag the other by a scheduler slice or more (seen in CI: 0.606 s
    against a bound of 0.531 s, the other cycles 0.505 s). Before the watchdog had its own timer the slow driver
    stopped at its next poll, up to 5 s later: all three cycles under 0.7 s had a chance of about 0.3 % then.
    """
    from khepera.services.driver import WATCHDOG_TICK

    servers = {name: PtyServer(world(), link=tmp_path / name, faults=Faults(seed=0)) for name in ("slow", "fast")}
    seen = {name: timed_spy(server) for name, server in servers.items()}
    for server in servers.values():
        server.start()
    endpoints = {name: free_endpoint() for name in servers}
    procs = [driver_process(str(servers["slow"].link), endpoints["slow"], "--poll-hz", "0.2"),
             driver_process(str(servers["fast"].link), endpoints["fast"])]
    rows = []
    try:
        with session_to(*endpoints.values()) as session:
            for cycle in range(3):
                servers["slow"].faults.garble = 0.2 if cycle else 0.0  # then 20 % garbled replies: retries
                speed = 3 + cycle
                moving = f"D,{speed},{speed}".encode()
                first = time.monotonic()
                deadline = first + 20.0
                while time.monotonic() < deadline and not all(s.world.speeds == (speed, speed) for s in servers.values()):
                    session.put(key(WheelCommand), encode(WheelCommand(left=speed, right=speed, source="test")))
                    last = time.monotonic()
                    time.sleep(0.02)
                assert all(s.world.speeds == (speed, speed) for s in servers.values()), "the drivers did not drive"
                stop_by = time.monotonic() + 6.0
                while time.monotonic() < stop_by and any(s.world.speeds != (0, 0) for s in servers.values()):
                    time.sleep(0.01)
                stops = {n: first_after(seen[n], b"D,0,0", last) for n in servers}
                assert stops["fast"] is not None, "the control driver never stopped"
                control = max(stops["fast"] - last - 0.5, first_after(seen["fast"], moving, first) - first)
                slow = (stops["slow"] - last) if stops["slow"] is not None else math.inf
                rows.append((slow, 0.5 + max(control, 0.0) + WATCHDOG_TICK + SCHEDULING))
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.communicate(timeout=20)
        for server in servers.values():
            server.stop()
    with capsys.disabled():
        print("\nwatchdog stop after the last command at 0.2 polls/s: "
              + ", ".join(f"{s:.3f} s (bound {b:.3f} s)" for s, b in rows))
    assert all(s <= b for s, b in rows), rows
