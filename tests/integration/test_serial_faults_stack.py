"""Serial faults under a full running stack: the port vanishes and comes back, replies come garbled.

The robot is the simulator's serial emulation in this process (``PtyServer``
over a noiseless ``World``, so the test can pull the port and garble replies
and see the wheels' ground truth); ``khepera up`` runs the driver on its pty,
odometry and obstacles; a thread in the test plays the learner, sending
valid wheel commands at 20 Hz. A spy records every command line the robot got.
"""

from __future__ import annotations

import math
import threading
import time

import pytest

from khepera import protocol as P
from khepera.services.node.runtime import Bus
from khepera.services.node.zconfig import ZenohOptions
from khepera.sim.arena import load_arena
from khepera.sim.pty_server import Faults, PtyServer
from khepera.sim.world import World
from tests import reliability
from tests.integration.conftest import start_up, wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

POLL_HZ = 20.0
SENSORS = (P.Proximity, P.Encoders)


class Robot:
    """The emulated Khepera on a pty, its world kept at wall time, every command line it got, with times."""

    def __init__(self, link):
        self.server = PtyServer(World(load_arena("open"), seed=0, noise=False, wheel_limit=127), link=link,
                                faults=Faults(seed=0))
        self.protocol = self.server.protocol
        self.lines: list[tuple[float, bytes]] = []
        handle = self.protocol.handle
        self.protocol.handle = lambda line: (self.lines.append((time.monotonic(), bytes(line))), handle(line))[1]
        self.truth: list[tuple[float, tuple[int, int], float]] = []  # (time, wheel speeds, heading [rad])
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._follow_the_clock, daemon=True)

    def _follow_the_clock(self) -> None:
        """The world moves on while nobody talks to the robot (a real one keeps its last D)."""
        while not self._stop.wait(0.02):
            with self.protocol.lock:
                self.protocol.sync()
                self.truth.append((time.monotonic(), self.server.world.speeds, self.server.world.pose[2]))

    def start(self) -> Robot:
        self.server.start()
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.server.stop()

    def turned(self, t0: float, t1: float) -> float:
        """Heading change between two times [rad] (unwrapped)."""
        heads = [h for t, _, h in self.truth if t0 <= t <= t1]
        return sum(abs(math.remainder(b - a, math.tau)) for a, b in zip(heads, heads[1:]))

    def speeds_during(self, t0: float, t1: float) -> set[tuple[int, int]]:
        return {s for t, s, _ in self.truth if t0 <= t <= t1}

    def commands_after(self, t: float) -> list[bytes]:
        return [line for when, line in self.lines if when >= t]


class Learner:
    """Valid wheel commands at 20 Hz from a thread, until stopped."""

    def __init__(self, bus: Bus, left: int, right: int):
        self.bus, self.speeds = bus, (left, right)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            self.bus.publish(P.WheelCommand(stamp=time.time(), left=self.speeds[0], right=self.speeds[1],
                                            source="test-learner"))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


class Watch:
    """Receive times of the valid sensor messages, every raw sensor payload, the driver's stats."""

    def __init__(self, bus: Bus):
        self.sensors: dict[type, list[float]] = {cls: [] for cls in SENSORS}
        self.raw: list[bytes] = []
        self.driver: dict = {}
        self.driver_at: list[float] = []  # arrival times of the driver's stats
        for cls in SENSORS:
            bus.subscribe(cls, lambda m, k, c=cls: self.sensors[c].append(time.monotonic()))
            bus.subscribe_raw(P.key(cls), lambda k, payload, enc, t: self.raw.append((k, payload)))
        bus.subscribe(P.Stats, lambda m, k: (self.driver.update(m.counters), self.driver_at.append(time.monotonic())),
                      key=P.stats_key("driver"))

    def fresh_stats(self, timeout: float = 5.0) -> bool:
        """Wait for a stats message of the driver sent after now (the one after the next: one may be in flight)."""
        n = len(self.driver_at)
        return bool(wait_until(lambda: len(self.driver_at) >= n + 2, timeout, 0.05))

    def count(self, cls: type, t0: float, t1: float) -> int:
        return sum(t0 <= t <= t1 for t in self.sensors[cls])

    def invalid_raw(self) -> int:
        return sum(1 for k, payload in self.raw if _invalid(P.message_type(k), payload))


def _invalid(cls: type, payload: bytes) -> bool:
    try:
        P.decode(cls, payload)
    except P.ProtocolError:
        return True
    return False


@pytest.fixture
def stack(tmp_path):
    """(robot, bus, watch, up) with the driver up on the robot's pty."""
    robot = Robot(tmp_path / "k1.tty").start()
    up, endpoint = start_up(f"driver --port {robot.server.link} --poll-hz {POLL_HZ:g} --set reply_timeout=0.05 "
                            "--set reconnect_backoff=0.1,0.4", "odometry", "obstacles")
    bus = Bus(ZenohOptions(connect=(endpoint,)))
    try:
        watch = Watch(bus)
        alive = wait_until(lambda: {s for _, s in bus.alive_services(timeout=0.5)} >= {"driver", "odometry",
                                                                                          "obstacles"}, 40.0, 0.2)
        assert alive and wait_until(lambda: watch.driver.get("link") == "up" and watch.sensors[P.Encoders], 10.0)
        yield robot, bus, watch, up
    finally:
        bus.close()
        if up.proc.returncode is None:  # not stopped by the test
            up.stop()
        robot.stop()


def test_port_vanishes_and_comes_back_under_the_stack(stack):
    robot, bus, watch, up = stack
    learner = Learner(bus, 3, -3)  # spin in place: no wall is ever hit
    assert wait_until(lambda: robot.server.world.speeds == (3, -3), 5.0)
    gone = time.monotonic()
    robot.server.vanish()
    lost = wait_until(lambda: watch.driver.get("link") == "lost", 5.0, 0.05)
    time.sleep(1.5)
    back = time.monotonic()
    drove = robot.turned(gone, back)
    during = robot.speeds_during(gone + 0.1, back)
    silent = watch.count(P.Encoders, gone + 0.3, back)
    robot.server.reappear()
    resumed = wait_until(lambda: watch.count(P.Encoders, back, time.monotonic()) > 0, 10.0, 0.02)
    first = [t for t in watch.sensors[P.Encoders] if t >= back]
    resume_s = (first[0] - back) if first else math.inf
    after = robot.commands_after(back)
    alive_driver = ("k1", "driver") in bus.alive_services(timeout=0.5)
    learner.stop()
    stopped = wait_until(lambda: robot.server.world.speeds == (0, 0), 5.0, 0.02)
    reconnects = wait_until(lambda: watch.driver.get("reconnects", 0) >= 1, 3.0) and watch.driver["reconnects"]
    ok = bool(lost and resumed and alive_driver and stopped and silent == 0 and after[:2] == [b"B", b"D,3,-3"])
    reliability.record(
        "faults", "pty vanishes for 1.5 s under the stack (driver + odometry + obstacles)",
        f"driver stayed alive (link lost -> up, {reconnects} reconnect), sensors resumed {resume_s:.2f} s after the "
        f"port came back; first commands after it {[c.decode() for c in after[:2]]}; the robot kept its last "
        f"speeds {sorted(during)} while unreachable and turned {math.degrees(drove):.0f} deg uncontrolled",
        passed=ok, detail="the emulated robot has no watchdog: nothing can stop it while the port is gone",
        claim="the link seen lost and up again, the driver alive, no sensor message while the port was gone, "
        "sensors again <= 10 s after, the first commands after the handshake B then the current D,3,-3")
    out = up.stop()
    assert "port lost" in out and "port back after" in out, out[-3000:]
    assert "Traceback" not in out
    assert lost and alive_driver and silent == 0, (lost, alive_driver, silent)
    assert resumed and after[:2] == [b"B", b"D,3,-3"], after[:6]  # handshake, then the current command
    assert stopped and during == {(3, -3)}  # the wheels were NOT stopped while the link was down


def test_port_vanishes_while_the_commands_stop_reconnect_sends_stop(stack):
    """The learner dies during the outage: after the handshake the driver's first D is D,0,0 (its watchdog)."""
    robot, bus, watch, up = stack
    learner = Learner(bus, 2, -2)
    assert wait_until(lambda: robot.server.world.speeds == (2, -2), 5.0)
    robot.server.vanish()
    assert wait_until(lambda: watch.driver.get("link") == "lost", 5.0, 0.05)
    learner.stop()
    time.sleep(1.0)  # past cmd_timeout while the port is gone
    back = time.monotonic()
    robot.server.reappear()
    stopped = wait_until(lambda: robot.server.world.speeds == (0, 0), 10.0, 0.02)
    stop_s = time.monotonic() - back
    after = robot.commands_after(back)
    reliability.record("faults", "pty vanishes and the commands stop meanwhile",
                       f"on reconnect the driver sent {[c.decode() for c in after[:2]]}: wheels stopped "
                       f"{stop_s:.2f} s after the port came back (they ran at (2, -2) until then)",
                       passed=bool(stopped and after[:2] == [b"B", b"D,0,0"]),
                       claim="the first commands after the handshake are B then D,0,0; wheels (0, 0) <= 10 s after")
    assert stopped and after[:2] == [b"B", b"D,0,0"], after[:6]


def test_garbled_replies_are_counted_and_never_reach_zenoh(stack):
    robot, bus, watch, up = stack
    learner = Learner(bus, 2, -2)
    assert watch.fresh_stats(), "no stats from the driver"
    before, t0 = dict(watch.driver), time.monotonic()
    robot.server.faults.garble = 0.2
    time.sleep(4.0)
    robot.server.faults.garble = 0.0
    t1 = time.monotonic()
    assert watch.fresh_stats(), "no stats from the driver"
    learner.stop()
    stats = watch.driver
    garbled, resyncs = stats["garbled"] - before["garbled"], stats["resyncs"] - before["resyncs"]
    rates = {cls.__name__: watch.count(cls, t0, t1) / (t1 - t0) for cls in SENSORS}
    invalid, total = watch.invalid_raw(), len(watch.raw)
    ok = garbled > 0 and resyncs > 0 and invalid == 0 and min(rates.values()) > 0.25 * POLL_HZ
    reliability.record("faults", "20 % of serial replies garbled under the stack",
                       f"driver counted {garbled} garbled, {resyncs} resyncs, {stats['failures'] - before['failures']} "
                       f"failed transactions in {t1 - t0:.1f} s; sensors kept coming at "
                       + ", ".join(f"{k} {v:.1f} Hz" for k, v in rates.items())
                       + f" (target {POLL_HZ:g} Hz); {invalid} of {total} sensor payloads on zenoh invalid",
                       passed=ok, detail=f"link {stats['link']} after; poll_hz in stats {stats['poll_hz']}",
                       claim=f"> 0 garbled and > 0 resyncs counted; 0 invalid payloads on zenoh; every sensor stream "
                       f"> {0.25 * POLL_HZ:g} Hz throughout")
    assert garbled > 0 and resyncs > 0, (before, stats)
    assert invalid == 0, invalid
    assert min(rates.values()) > 0.25 * POLL_HZ, rates  # the stream went on (the figure is in the table)
    assert ("k1", "driver") in bus.alive_services(timeout=0.5) and stats["link"] == "up"
