"""KheperaLink and DriverCore against an in-test fake robot (no pty, no sleeps: a fake clock)."""

from __future__ import annotations

import errno
import logging
import math

import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from khepera.protocol import Encoders, Proximity, WheelCommand
from khepera.services.node.core import FakeBus
from khepera.services.robot.link import READ_SLICE, DriverConfig, KheperaLink, LinkError, PortLost, PortNotFound, open_serial
from khepera.services.driver import WATCHDOG_TICK, Backoff, DriverCore, RateMeter

IR = (12, 0, 3, 1023, 45, 7, 150, 36)


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class FakeRobot:
    """Answers the Khepera protocol (B D H N), with injectable faults."""

    def __init__(self, clock: Clock):
        self.clock = clock
        self.present = True  # the port exists
        self.silent = False
        self.ignore: set[bytes] = set()  # command letters not answered
        self.forged: list[bytes] = []  # replies that parse but lie, sent instead of the next ones to their letter
        self.garble = 0  # replies to garble
        self.cut = 0  # replies to cut (no CR LF, then silence)
        self.late = 0  # replies to deliver only after the next command
        self.error = 0  # replies replaced by z,Protocol error
        self.received: list[bytes] = []
        self.at: list[float] = []  # clock time each command line arrived
        self.speeds = (0, 0)
        self.counters = [100, -200]
        self.opens = []  # clock times of open attempts
        self.port: FakeSerial | None = None

    def answer(self, line: bytes) -> bytes:
        letter, *args = line.decode().split(",")
        if letter == "B":
            return b"b,5.02,5.01\r\n"
        if letter == "D":
            self.speeds = (int(args[0]), int(args[1]))
            return b"d\r\n"
        if letter == "H":
            return ("h,%d,%d\r\n" % tuple(self.counters)).encode()
        if letter == "N":
            return ("n," + ",".join(map(str, IR)) + "\r\n").encode()
        return b"Command not found\r\n"

    def reply(self, line: bytes) -> bytes:
        self.received.append(line)
        self.at.append(self.clock.t)
        out = self.answer(line)
        if self.forged and self.forged[0][:1] == line[:1].lower():
            return self.forged.pop(0)
        if self.silent or line[:1] in self.ignore:
            return b""
        for fault, make in (("garble", lambda b: b"n,\x00#?" + b[3:]), ("cut", lambda b: b[:3]),
                            ("error", lambda b: b"z,Protocol error\r\n")):
            if getattr(self, fault):
                setattr(self, fault, getattr(self, fault) - 1)
                return make(out)
        return out

    def opener(self, config: DriverConfig) -> FakeSerial:
        self.opens.append(self.clock.t)
        if not self.present:
            raise serial.SerialException(errno.ENOENT, f"could not open port {config.port}: No such file or directory")
        self.port = FakeSerial(self)
        return self.port


class FakeSerial:
    """The pyserial methods KheperaLink uses; a read with nothing to give advances the clock."""

    def __init__(self, robot: FakeRobot):
        self.robot = robot
        self.inbox = bytearray()
        self.held = b""  # a late reply
        self.closed = False

    def _check(self):
        if self.closed or not self.robot.present:
            raise serial.SerialException("device reports readiness to read but returned no data")

    def write(self, data: bytes) -> int:
        self._check()
        assert data.endswith(b"\n") and data.count(b"\n") == 1
        self.inbox += self.held
        self.held = b""
        out = self.robot.reply(data[:-1])
        if self.robot.late:
            self.robot.late -= 1
            self.held = out
        else:
            self.inbox += out
        return len(data)

    @property
    def in_waiting(self) -> int:
        self._check()
        return len(self.inbox)

    def read(self, size: int = 1) -> bytes:
        self._check()
        if not self.inbox:
            self.robot.clock.t += READ_SLICE
            return b""
        out = bytes(self.inbox[:size])
        del self.inbox[:size]
        return out

    def reset_input_buffer(self) -> None:
        self._check()
        self.inbox.clear()

    def close(self) -> None:
        self.closed = True


@pytest.fixture
def clock():
    return Clock()


@pytest.fixture
def robot(clock):
    return FakeRobot(clock)


def make_link(robot, **kw) -> KheperaLink:
    return KheperaLink(DriverConfig(port="fake", **kw), opener=robot.opener, clock=robot.clock)


def make_core(robot, **kw) -> DriverCore:
    link = make_link(robot, **kw)
    return DriverCore(link.config, link=link)


def driving(robot, **kw) -> tuple[DriverCore, FakeBus]:
    """A core that has connected and sent D,3,3 at t = 0."""
    core = make_core(robot, **kw)
    bus = FakeBus(core)
    bus.send(WheelCommand(left=3, right=3), now=0.0)
    bus.tick(0.0)
    return core, bus


# --- the link ---------------------------------------------------------------

def test_handshake_names_the_firmware(robot):
    with make_link(robot) as link:
        assert link.handshake() == "BIOS 5.02, protocol 5.01"
        assert link.firmware == ("5.02", "5.01")
        assert (link.tx, link.rx, link.garbled, link.timeouts) == (1, 1, 0, 0)
    assert robot.received[-1] == b"D,0,0"  # closing stops the wheels


def test_reads_and_speeds(robot):
    link = make_link(robot)
    link.open()
    assert link.read_proximity() == IR
    assert link.read_encoders() == (100, -200)
    link.set_speeds(5, -5)
    assert robot.speeds == (5, -5)
    assert robot.received == [b"N", b"H", b"D,5,-5"]


@pytest.mark.parametrize("fault, counter", [("garble", "garbled"), ("error", "garbled"), ("cut", "garbled")])
def test_bad_replies_are_counted_and_resynchronised(robot, fault, counter):
    link = make_link(robot)
    link.open()
    setattr(robot, fault, 2)
    assert link.read_proximity() == IR
    assert getattr(link, counter) == 2
    assert link.resyncs == 2
    assert robot.received == [b"N"] * 3


def test_late_reply_is_flushed_not_mistaken(robot):
    link = make_link(robot)
    link.open()
    robot.late = 1
    assert link.read_proximity() == IR  # retry gets the late n, its own arrives later
    assert link.timeouts == 1
    assert link.read_encoders() == (100, -200)  # the stray n is dropped first
    assert link.stale == 1


def test_silent_robot_raises_link_error_after_the_retries(robot):
    link = make_link(robot, retries=3)
    link.open()
    robot.silent = True
    with pytest.raises(LinkError, match="no valid reply in 4 tries"):
        link.read_encoders()
    assert (link.timeouts, link.resyncs, link.failures) == (4, 3, 1)
    assert link.is_open  # a silent robot is not a lost port


def test_garbage_flood_cannot_hang_or_grow(robot):
    link = make_link(robot)
    link.open()
    robot.port.inbox += b"\x00\xff" * 5000
    assert link.read_encoders() == (100, -200)
    assert link.stale == 1


def test_vanishing_port_raises_port_lost_and_closes(robot):
    link = make_link(robot)
    link.open()
    robot.present = False
    with pytest.raises(PortLost):
        link.read_proximity()
    assert not link.is_open
    with pytest.raises(PortLost):
        link.read_proximity()


def test_close_survives_a_port_that_broke(robot):
    link = make_link(robot)
    link.open()
    robot.present = False
    link.close()  # the D,0,0 attempt finds the port gone: no exception
    assert not link.is_open


def test_missing_port_at_open(robot):
    robot.present = False
    with pytest.raises(PortNotFound, match="cannot open serial port 'fake'"):
        make_link(robot).open()


@pytest.mark.parametrize("port, reason", [
    ("/dev/does-not-exist-khepera", "No such file or directory"), ("socket://127.0.0.1:1", "Connection refused"),
    ("nosuchscheme://x", "invalid URL"), ("/", "Is a directory"),
])
def test_real_pyserial_unopenable_ports_are_one_clear_error(port, reason):
    with pytest.raises(PortNotFound) as info:
        KheperaLink(DriverConfig(port=port)).open()
    text = str(info.value)
    assert text.startswith(f"cannot open serial port {port!r}: {reason}") and text.endswith("(check --port)")
    assert "[Errno" not in text


def test_open_serial_uses_8n2():
    ser = open_serial(DriverConfig(port="loop://", baud=9600))
    try:
        assert (ser.baudrate, ser.bytesize, ser.parity, ser.stopbits) == (9600, 8, "N", 2)
        assert ser.timeout <= 0.1
    finally:
        ser.close()


def test_loop_url_echo_is_garbage_not_a_reply():
    link = KheperaLink(DriverConfig(port="loop://", reply_timeout=0.05, retries=1))
    link.open()
    with pytest.raises(LinkError):
        link.read_proximity()  # loop:// echoes "N": a line, but never a valid reply
    assert link.garbled == 2
    link.close()


# --- the core ---------------------------------------------------------------

def test_first_tick_handshakes_stops_and_publishes(robot):
    core = make_core(robot)
    out = FakeBus(core).tick(0.0)
    assert robot.received == [b"B", b"D,0,0", b"N", b"H"]
    assert out == [Proximity(stamp=0.0, values=IR), Encoders(stamp=0.0, left=100, right=-200)]
    assert core.firmware == "BIOS 5.02, protocol 5.01"
    assert core.poll_period == pytest.approx(0.05)
    assert core.tick_period == pytest.approx(WATCHDOG_TICK)  # the watchdog's own timer, not the poll's


def test_missing_port_is_one_clear_error(robot):
    robot.present = False
    core = make_core(robot)
    with pytest.raises(PortNotFound):
        core.connect()
    with pytest.raises(PortNotFound):
        core.on_tick(0.0)


def test_command_is_clamped_and_sent_once(robot):
    core = make_core(robot, wheel_limit=10)
    bus = FakeBus(core)
    bus.tick(0.0)
    bus.send(WheelCommand(left=50, right=-127), now=0.01)
    bus.tick(0.05)
    bus.tick(0.10)
    assert robot.speeds == (10, -10)
    assert robot.received.count(b"D,10,-10") == 1
    assert core.stats()["cmd_clamped"] == 1


@pytest.mark.parametrize("left, right", [(1.5, 0), (math.nan, 0), (0, math.inf), (True, 0), ("3", 0)])
def test_non_integer_commands_are_rejected(robot, left, right):
    core = make_core(robot)
    bus = FakeBus(core)
    bus.tick(0.0)
    bus.send(WheelCommand(left=3, right=3), now=0.0)
    bus.send(WheelCommand(left=left, right=right), now=0.01)
    bus.tick(0.05)
    assert robot.speeds == (3, 3)
    assert core.stats()["cmd_rejected"] == 1


def test_watchdog_stops_the_wheels_once(robot, caplog):
    core = make_core(robot, cmd_timeout=0.5)
    bus = FakeBus(core)
    bus.send(WheelCommand(left=4, right=4), now=0.0)
    with caplog.at_level(logging.WARNING, "khepera.driver"):
        for i in range(15):
            bus.tick(i * 0.05)
            assert robot.speeds == ((4, 4) if i * 0.05 < 0.5 else (0, 0))
    assert [r.getMessage() for r in caplog.records] == ["no cmd/wheels for 0.5 s: stopping"]
    assert core.stats()["watchdog_stops"] == 1


def test_unchanged_command_is_refreshed_periodically(robot):
    core = make_core(robot, refresh=1.0, cmd_timeout=10.0)
    bus = FakeBus(core)
    bus.send(WheelCommand(left=2, right=2), now=0.0)
    for i in range(41):
        bus.tick(i * 0.05)
    assert robot.received.count(b"D,2,2") == 3  # at 0, 1 and 2 s


def test_on_stop_sends_stop_and_closes(robot):
    core = make_core(robot)
    bus = FakeBus(core)
    bus.send(WheelCommand(left=5, right=5), now=0.0)
    bus.tick(0.0)
    assert core.on_stop(0.1) == []
    assert robot.received[-1] == b"D,0,0" and robot.speeds == (0, 0)
    assert not core.link.is_open
    assert bus.tick(0.2) == [] and len(robot.opens) == 1  # a late tick does not reopen


def test_garbled_replies_do_not_interrupt_the_stream(robot):
    core = make_core(robot)
    bus = FakeBus(core)
    bus.tick(0.0)
    robot.garble = 3
    assert len(bus.tick(0.05)) == 2
    assert core.stats()["garbled"] == 3 and core.state == "up"


def test_lost_port_reopens_with_backoff_and_says_so(robot, caplog):
    core, bus = driving(robot, reconnect_backoff=(0.2, 1.0))
    robot.present = False
    with caplog.at_level(logging.INFO, "khepera.driver"):
        t = 0.0
        while t < 3.0:
            t = robot.clock.t = round(t + 0.05, 2)
            assert bus.tick(t) == []
    assert core.state == "lost"
    opens = robot.opens[1:]  # lost at 0.05; then 0.2, 0.4, 0.8, 1.0 s apart, each kept to the next 0.05 s tick
    assert opens[0] == pytest.approx(0.25) and len(opens) == 4
    assert all(d <= b - a <= d + 0.051 for a, b, d in zip(opens, opens[1:], [0.4, 0.8, 1.0]))
    assert any("port lost" in r.getMessage() and "reopening in 0.2 s" in r.getMessage() for r in caplog.records)
    robot.present = True
    bus.send(WheelCommand(left=3, right=3), now=3.3)
    with caplog.at_level(logging.WARNING, "khepera.driver"):
        while not robot.opens[-1] > 3.0:
            t = robot.clock.t = round(t + 0.05, 2)
            bus.tick(t)
        out = bus.tick(round(t + 0.05, 2))
    assert core.state == "up" and len(out) == 2
    assert any(r.getMessage().startswith("port back") for r in caplog.records)
    assert core.stats()["reconnects"] == 1  # successful reopens
    # the command is resent to the new port in the tick that reopened it, before that tick's poll
    assert robot.received[-5:] == [b"D,3,3", b"N", b"H", b"N", b"H"]


def test_silent_robot_is_retried_and_stopped_blind(robot, caplog):
    core, bus = driving(robot, reconnect_backoff=(0.2, 0.2))
    robot.silent = True
    with caplog.at_level(logging.WARNING, "khepera.driver"):
        for i in range(1, 20):
            assert bus.tick(i * 0.05) == []
        robot.silent = False
        for i in range(20, 30):
            bus.tick(i * 0.05)
    assert core.state == "up"
    assert robot.speeds == (0, 0)  # the blind D,0,0, then the watchdog
    stats = core.stats()
    assert stats["timeouts"] >= 4 and stats["failures"] >= 1 and stats["reconnects"] == 0
    messages = [r.getMessage() for r in caplog.records]
    assert any(m.startswith("robot not answering") for m in messages)
    assert any(m.startswith("robot answering again") for m in messages)


def test_gives_up_after_a_stop_attempt(robot):
    core, bus = driving(robot, give_up_after=1.0)
    robot.silent = True
    bus.tick(0.05)
    before = len(robot.received)
    with pytest.raises(LinkError, match="giving up"):
        for i in range(2, 40):
            bus.tick(i * 0.05)
    assert robot.received[before:][-1] == b"D,0,0"
    assert core.state == "failed" and not core.link.is_open


def test_poll_rate_is_measured_into_stats(robot):
    core = make_core(robot, poll_hz=20.0)
    bus = FakeBus(core)
    for i in range(40):
        bus.tick(i * 0.05)
    stats = core.stats()
    assert stats["poll_hz"] == pytest.approx(20.0, rel=1e-6)
    assert stats["poll_hz_target"] == 20.0 and stats["polls"] == 40
    assert {"tx", "rx", "garbled", "timeouts", "resyncs", "reconnects"} <= stats.keys()


def test_backoff_doubles_up_to_its_cap():
    b = Backoff(0.2, 1.0)
    assert [b.next() for _ in range(5)] == [0.2, 0.4, 0.8, 1.0, 1.0]
    b.reset()
    assert b.next() == 0.2


def test_rate_meter_averages_and_pauses():
    m = RateMeter(smoothing=0.5)
    for t in (0.0, 0.1, 0.2):
        m.tick(t)
    assert m.hz == pytest.approx(10.0)
    m.pause()
    m.tick(10.0)
    assert m.hz == pytest.approx(10.0)


@pytest.mark.parametrize("kw", [{"wheel_limit": 128}, {"wheel_limit": -1}, {"poll_hz": 0}, {"poll_hz": math.nan},
                                {"cmd_timeout": 0}, {"baud": 0}, {"reply_timeout": -1}, {"retries": -1},
                                {"reconnect_backoff": (1.0, 0.5)}, {"reconnect_backoff": (0, 1)},
                                {"give_up_after": 0}, {"refresh": 0}, {"port": ""}])
def test_bad_config_is_refused(kw):
    with pytest.raises(ValueError, match="DriverConfig: "):
        DriverConfig(**{"port": "x", **kw})


# --- properties: the clamp and the watchdog ------------------------------------

@settings(max_examples=300, deadline=None)
@given(limit=st.integers(0, 127), left=st.integers(-(2**40), 2**40), right=st.integers(-(2**40), 2**40))
def test_clamp_bounds_both_wheels_on_both_sides(limit, left, right):
    robot = FakeRobot(Clock())
    core = make_core(robot, wheel_limit=limit)
    bus = FakeBus(core)
    bus.send(WheelCommand(left=left, right=right), now=0.0)
    bus.tick(0.0)
    want = tuple(max(-limit, min(limit, v)) for v in (left, right))
    assert robot.speeds == want
    assert core.stats()["cmd_clamped"] == (want != (left, right))


@settings(max_examples=60, deadline=None)
@given(cycles=st.lists(st.tuples(st.integers(-10, 10).filter(bool), st.integers(1, 20), st.integers(0, 30)),
                       min_size=2, max_size=8),
       poll_hz=st.sampled_from([0.2, 1.0, 20.0]))
def test_watchdog_fires_on_time_every_cycle(cycles, poll_hz):
    """Cycles of commands (every 0.1 s for a while), then silence: each silence of cmd_timeout stops the wheels,
    at the first tick at or after the deadline, whatever the poll rate."""
    clock = Clock()
    robot = FakeRobot(clock)
    core = make_core(robot, cmd_timeout=0.5, poll_hz=poll_hz)
    bus = FakeBus(core)
    tick = core.tick_period
    t, stops = 0.0, 0
    for speed, commands, idle_ticks in cycles:
        last = t
        for _ in range(commands):
            bus.send(WheelCommand(left=speed, right=-speed), now=t)
            last = t
            for _ in range(5):
                bus.tick(t)
                t = clock.t = round(t + tick, 6)
        assert robot.speeds == (speed, -speed)
        deadline = last + 0.5
        while t < deadline + tick + idle_ticks * tick:
            bus.tick(t)
            assert robot.speeds == ((speed, -speed) if t < deadline - 1e-9 else (0, 0)), (t, deadline)
            t = clock.t = round(t + tick, 6)
        stops += 1
        assert core.stats()["watchdog_stops"] == stops
        stop_at = robot.at[len(robot.received) - 1 - robot.received[::-1].index(b"D,0,0")]
        assert deadline - 1e-9 <= stop_at <= deadline + tick + 1e-9


def test_commands_and_the_stop_do_not_wait_for_a_slow_poll(robot):
    """At 1 poll/s a command goes out at the next tick and the stop at the deadline, not at the next poll."""
    core = make_core(robot, poll_hz=1.0, cmd_timeout=0.5)
    bus = FakeBus(core)
    t = 0.0
    while t < 0.3:
        bus.tick(t)
        t = robot.clock.t = round(t + core.tick_period, 6)
    bus.send(WheelCommand(left=5, right=5), now=0.3)
    bus.tick(0.3)
    assert robot.speeds == (5, 5) and robot.received.count(b"N") == 1  # sent, with no poll in between
    for i in range(1, 40):
        bus.tick(round(0.3 + i * core.tick_period, 6))
        if robot.speeds == (0, 0):
            break
    assert 0.8 - 1e-9 <= 0.3 + i * core.tick_period <= 0.8 + core.tick_period
    assert robot.received.count(b"N") == 1 and core.stats()["watchdog_stops"] == 1


def test_watchdog_pre_empts_a_poll_stuck_in_retries(robot):
    """The N poll gets no reply and is retried (4 x 0.3 s): the deadline passes inside it, D,0,0 goes out then."""
    core = make_core(robot, cmd_timeout=0.5, reply_timeout=0.3, retries=3)
    bus = FakeBus(core)
    bus.tick(0.0)
    bus.send(WheelCommand(left=6, right=6), now=0.0)
    bus.tick(0.05)  # D,6,6, then a poll
    assert robot.speeds == (6, 6)
    robot.ignore = {b"N"}
    robot.clock.t = 0.1
    bus.tick(0.1)  # the poll starts at 0.1 and waits in vain; the watchdog deadline is 0.5
    assert robot.received[-1] == b"D,0,0" and robot.speeds == (0, 0)
    assert robot.received[-3:] == [b"N", b"N", b"D,0,0"]  # the 2nd of 4 tries was waiting at the deadline
    assert 0.5 <= robot.at[-1] <= 0.5 + 2 * READ_SLICE  # link clock: pre-empted within a read slice of it
    assert core.stats()["watchdog_stops"] == 1 and core.state == "up"
    robot.ignore = set()
    out = bus.tick(0.6)
    assert [type(m) for m in out] == [Proximity, Encoders]  # the pre-empted poll runs at the next tick


def test_watchdog_sends_a_blind_stop_to_a_robot_that_stopped_answering(robot):
    core = make_core(robot, cmd_timeout=0.5, reconnect_backoff=(5.0, 5.0))
    bus = FakeBus(core)
    bus.tick(0.0)
    robot.silent = True
    bus.send(WheelCommand(left=4, right=4), now=0.0)
    bus.tick(0.0)  # D,4,4 reaches the robot; its reply does not come back
    assert core.state == "mute"
    robot.speeds = (4, 4)  # as if the blind stop sent on falling mute had been lost
    t = 0.0
    while robot.speeds != (0, 0) and t < 1.0:
        t = robot.clock.t = round(t + core.tick_period, 6)
        bus.tick(t)
    assert 0.5 <= t <= 0.5 + core.tick_period and core.stats()["watchdog_stops"] == 1


# --- plausibility of replies that parse ----------------------------------------

def test_a_corrupt_counter_that_parses_is_refused_and_retried(robot):
    """h,9922,-200 for h,1922,-200 one poll after: 8000 pulses in 50 ms is 12x the top speed."""
    core = make_core(robot)
    bus = FakeBus(core)
    robot.counters = [1922, -200]
    bus.tick(0.0)
    robot.clock.t = 0.05
    robot.counters = [1930, -192]
    robot.forged = [b"h,9922,-200\r\n"]  # a digit changed on the line
    out = bus.tick(0.05)
    assert out[1] == Encoders(stamp=0.05, left=1930, right=-192)  # the retry's true reading
    assert core.stats()["implausible"] == 1 and core.stats()["resyncs"] == 1


def test_counters_that_really_jumped_are_accepted_on_a_second_reading(robot):
    link = make_link(robot)
    link.open()
    assert link.read_encoders() == (100, -200)
    robot.counters = [0, 0]  # reset (G,0,0 from elsewhere, a power cycle): the same reading twice
    assert link.read_encoders() == (0, 0)
    assert link.implausible == 1
    robot.clock.t += 1.0
    robot.counters = [12_000, -12_000]  # ~ the top speed for a second: plausible
    assert link.read_encoders() == (12_000, -12_000) and link.implausible == 1


def test_counter_plausibility_wraps_at_32_bits(robot):
    link = make_link(robot)
    link.open()
    robot.counters = [2**31 - 10, -(2**31) + 10]
    link.read_encoders()
    robot.counters = [-(2**31) + 10, 2**31 - 10]  # 20 pulses forward and back across the wrap
    assert link.read_encoders() == (-(2**31) + 10, 2**31 - 10) and link.implausible == 0
