"""The driver over a real pseudo-terminal (pyserial 8N2), with faults injected by the robot side.

The robot side here is a minimal Khepera emulation written for this test
(B D H N, replies in CR LF), served on a pty behind a stable symlink so it
can vanish and come back under the same path, as a USB-serial adapter does.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty

import pytest

from khepera.protocol import Encoders, Proximity, WheelCommand
from khepera.services.core import FakeBus
from khepera.services.driver import DriverConfig, KheperaLink, LinkError, PortNotFound
from khepera.services.driver_core import DriverCore, measure_poll_rate

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

IR = (5, 10, 300, 1023, 0, 7, 150, 36)


class PtyRobot:
    """A Khepera on a pty: answers B D H N; ``garble``, ``silent``, ``delay`` [s]; ``vanish``/``reappear``."""

    def __init__(self, path: str):
        self.path = path  # a symlink to the current /dev/pts/N
        self.garble = 0
        self.silent = False
        self.delay = 0.0  # [s] before each reply
        self.received: list[bytes] = []
        self.speeds = (0, 0)
        self._thread: threading.Thread | None = None
        self.appear()

    def appear(self) -> None:
        self.received = []
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        if os.path.lexists(self.path):
            os.unlink(self.path)
        os.symlink(os.ttyname(self._slave), self.path)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def vanish(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        os.unlink(self.path)
        os.close(self._master)
        os.close(self._slave)

    def answer(self, line: bytes) -> bytes:
        letter, *args = line.decode(errors="replace").split(",")
        if letter == "D" and len(args) == 2:
            self.speeds = (int(args[0]), int(args[1]))
            return b"d\r\n"
        return {"B": b"b,5.02,5.01\r\n", "H": b"h,1000,-2000\r\n",
                "N": ("n," + ",".join(map(str, IR)) + "\r\n").encode()}.get(letter, b"z,Protocol error\r\n")

    def _serve(self) -> None:
        buf = b""
        while not self._stop.is_set():
            if not select.select([self._master], [], [], 0.02)[0]:
                continue
            try:
                buf += os.read(self._master, 1024)
            except OSError:  # no slave open at the moment
                time.sleep(0.01)
                continue
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                self._reply(line.rstrip(b"\r"))

    def _reply(self, line: bytes) -> None:
        self.received.append(line)
        out = self.answer(line)
        if self.silent:
            return
        if self.garble:
            self.garble -= 1
            out = b"\x00n,#" + out[5:]
        time.sleep(self.delay)
        os.write(self._master, out)


@pytest.fixture
def robot(tmp_path):
    r = PtyRobot(str(tmp_path / "khepera"))
    yield r
    if os.path.lexists(r.path):
        r.vanish()


def config(robot: PtyRobot, **kw) -> DriverConfig:
    return DriverConfig(port=robot.path, **{"reply_timeout": 0.05, **kw})


def run(core: DriverCore, bus: FakeBus, seconds: float, until=None) -> float:
    """Tick ``core`` at its period for ``seconds`` (or until ``until()``), like the runner; returns the end time."""
    end = time.monotonic() + seconds
    now = time.monotonic()
    while now < end and not (until and until()):
        bus.tick(now)
        time.sleep(max(0.0, core.tick_period - (time.monotonic() - now)))
        now = time.monotonic()
    return now


def test_handshake_names_the_firmware_over_8n2(robot):
    link = KheperaLink(config(robot))
    link.open()
    assert link.handshake() == "BIOS 5.02, protocol 5.01"
    ser = link._ser
    assert (ser.bytesize, ser.parity, ser.stopbits) == (8, "N", 2)
    link.close()
    assert robot.received[-1] == b"D,0,0"


def test_polls_n_and_h_every_tick_and_publishes(robot):
    core = DriverCore(config(robot, poll_hz=50.0))
    bus = FakeBus(core)
    run(core, bus, 0.5)
    ticks = core.stats()["polls"]
    assert ticks > 0
    assert robot.received.count(b"N") == robot.received.count(b"H") == ticks
    assert bus.of_type(Proximity)[-1].values == IR
    assert (bus.of_type(Encoders)[-1].left, bus.of_type(Encoders)[-1].right) == (1000, -2000)
    assert core.stats()["poll_hz"] > 0 and core.stats()["poll_hz_target"] == 50.0
    core.on_stop(time.monotonic())


def test_poll_rate_perf(robot, capsys):
    core = DriverCore(config(robot, poll_hz=20.0))
    hz = measure_poll_rate(core, seconds=1.0)
    core.on_stop(time.monotonic())
    with capsys.disabled():
        print(f"\ndriver over a pty: {hz:.1f} polls/s for a 20 Hz target (stats: {core.stats()['poll_hz']} Hz)")
    assert hz > 0 and core.stats()["poll_hz"] > 0


def test_command_is_clamped_then_watchdog_stops(robot):
    core = DriverCore(config(robot, wheel_limit=10, cmd_timeout=0.3))
    bus = FakeBus(core)
    bus.tick(time.monotonic())
    bus.send(WheelCommand(left=60, right=-8), now=time.monotonic())
    run(core, bus, 5.0, until=lambda: robot.speeds == (10, -8))
    assert robot.speeds == (10, -8)
    run(core, bus, 5.0, until=lambda: robot.speeds == (0, 0))
    assert robot.received[-3:] == [b"D,0,0", b"N", b"H"]
    assert core.stats()["watchdog_stops"] == 1
    core.on_stop(time.monotonic())


def test_garbled_replies_are_counted_and_resynchronised(robot):
    core = DriverCore(config(robot))
    bus = FakeBus(core)
    bus.tick(time.monotonic())
    robot.garble = 3  # within the 3 retries of one transaction
    run(core, bus, 0.5)
    stats = core.stats()
    assert stats["garbled"] == 3 and stats["resyncs"] == 3 and stats["failures"] == 0 and stats["link"] == "up"
    assert bus.of_type(Proximity)[-1].values == IR
    core.on_stop(time.monotonic())


def test_late_replies_are_resynchronised(robot):
    core = DriverCore(config(robot, reply_timeout=0.05))
    bus = FakeBus(core)
    bus.tick(time.monotonic())
    robot.delay = 0.08
    run(core, bus, 0.6)
    robot.delay = 0.0
    run(core, bus, 1.0, until=lambda: core.state == "up" and core.stats()["polls"] > 0)
    run(core, bus, 0.3)
    stats = core.stats()
    assert stats["timeouts"] >= 1 and core.state == "up"
    assert bus.of_type(Proximity)[-1].values == IR
    core.on_stop(time.monotonic())


def test_silent_robot_counts_timeouts_without_crashing(robot):
    core = DriverCore(config(robot, reconnect_backoff=(0.1, 0.2)))
    bus = FakeBus(core)
    bus.tick(time.monotonic())
    robot.silent = True
    polls = core.stats()["polls"]
    run(core, bus, 0.8)
    assert core.state == "mute" and core.stats()["polls"] == polls
    assert core.stats()["timeouts"] >= 4
    robot.silent = False
    run(core, bus, 3.0, until=lambda: core.state == "up")
    assert core.state == "up"
    core.on_stop(time.monotonic())


def test_vanishing_pty_is_reopened(robot):
    core = DriverCore(config(robot, reconnect_backoff=(0.1, 0.4)))
    bus = FakeBus(core)
    bus.tick(time.monotonic())
    robot.vanish()
    run(core, bus, 0.6)
    assert core.state == "lost"
    robot.appear()
    bus.send(WheelCommand(left=2, right=2), now=time.monotonic())
    run(core, bus, 5.0, until=lambda: robot.speeds == (2, 2))
    assert core.state == "up" and core.stats()["reconnects"] == 1
    assert robot.received[0] == b"B"  # re-handshake on the new pty
    core.on_stop(time.monotonic())


def test_on_stop_sends_stop(robot):
    core = DriverCore(config(robot))
    bus = FakeBus(core)
    bus.send(WheelCommand(left=7, right=7), now=time.monotonic())
    run(core, bus, 5.0, until=lambda: robot.speeds == (7, 7))
    core.on_stop(time.monotonic())
    assert robot.speeds == (0, 0) and robot.received[-1] == b"D,0,0"


def test_give_up_sends_a_last_stop(robot):
    core = DriverCore(config(robot, give_up_after=0.5, reconnect_backoff=(0.1, 0.1)))
    bus = FakeBus(core)
    bus.send(WheelCommand(left=7, right=7), now=time.monotonic())
    bus.tick(time.monotonic())
    robot.silent = True
    with pytest.raises(LinkError, match="giving up"):
        run(core, bus, 5.0)
    assert robot.received[-1] == b"D,0,0"


def test_missing_port_is_port_not_found(tmp_path):
    with pytest.raises(PortNotFound, match="check --port"):
        DriverCore(DriverConfig(port=str(tmp_path / "no-robot"))).connect()
