"""DriverCore's link states, counters, stats and timing, exact to the tick (fake robot and clock, no sleeps).

Times are multiples of 0.25 s, exact in binary, so boundaries (``>=`` against ``>``) are tested exactly.
"""

from __future__ import annotations

import logging

import pytest

from khepera.protocol import Encoders, Proximity, WheelCommand
from khepera.services import driver as driver_core
from khepera.services.node.core import FakeBus
from khepera.services.robot.link import DriverConfig, KheperaLink, LinkError
from khepera.services.driver import DriverCore, RateMeter, measure_poll_rate

from .test_driver import IR, Clock, FakeRobot, driving, make_core


@pytest.fixture
def robot():
    return FakeRobot(Clock())


def ticks(bus, start, stop, step=0.25):
    """Tick at start, start + step, ... up to stop inclusive; the outputs of each tick."""
    out, k = [], 0
    while start + k * step <= stop:
        out.append(bus.tick(start + k * step))
        k += 1
    return out


def stops(robot):
    return robot.received.count(b"D,0,0")


# ---- construction and first contact ------------------------------------------------

def test_a_core_without_a_link_makes_its_own():
    config = DriverConfig(port="/dev/null-khepera")
    core = DriverCore(config)
    assert isinstance(core.link, KheperaLink) and core.link.config is config


def test_stats_before_the_first_tick():
    stats = make_core(FakeRobot(Clock())).stats()
    assert (stats["link"], stats["firmware"], stats["wheels"], stats["polls"]) == ("new", "", None, 0)
    assert (stats["cmd_rejected"], stats["cmd_clamped"], stats["watchdog_stops"]) == (0, 0, 0)


def test_silent_robot_at_connect_is_mute_then_answers(robot):
    robot.silent = True
    core = make_core(robot)
    assert core.connect() == "" and core.state == "mute" and core.firmware == ""
    bus = FakeBus(core)
    assert bus.tick(0.0) == []  # the first retry is due at once
    robot.silent = False
    out = bus.tick(0.25)  # the retry after the back-off answered, and the robot is polled at once
    assert core.state == "up" and sorted(type(m).__name__ for m in out) == ["Encoders", "Proximity"]
    assert core.firmware == "BIOS 5.02, protocol 5.01"
    assert len(bus.tick(0.5)) == 2


def test_port_lost_during_the_first_handshake_is_lost(robot):
    core = make_core(robot)
    core.link.open()
    robot.present = False
    core.link.open = lambda: None  # the port opened, then vanished before B was answered
    assert core.connect() == "" and core.state == "lost"


def test_silent_robot_at_connect_gives_up_on_time(robot):
    robot.silent = True
    core = make_core(robot, give_up_after=1.0, reconnect_backoff=(0.25, 0.25))
    core.connect()
    bus = FakeBus(core)
    ticks(bus, 0.0, 0.75)  # down since the first tick at 0.0
    with pytest.raises(LinkError, match=r"down for 1\.0 s: giving up"):
        bus.tick(1.0)


# ---- counters ------------------------------------------------------------------------

def test_counters_count_every_event(robot):
    core = make_core(robot, wheel_limit=10, cmd_timeout=0.5)
    bus = FakeBus(core)
    for now in (0.0, 2.0):
        bus.send(WheelCommand(left=50, right=0), now=now)  # clamped
        bus.send(WheelCommand(left=0, right=-50), now=now)  # clamped
        bus.send(WheelCommand(left=1.5, right=0), now=now)  # rejected
        bus.send(WheelCommand(left=3, right=3), now=now)  # neither
        ticks(bus, now, now + 1.0)  # the watchdog stops it once per silence
    stats = core.stats()
    assert (stats["cmd_clamped"], stats["cmd_rejected"], stats["watchdog_stops"]) == (4, 2, 2)


# ---- outputs and stats -----------------------------------------------------------------

def test_readings_carry_the_tick_time(robot):
    bus = FakeBus(make_core(robot))
    bus.tick(0.0)
    assert bus.tick(1.25) == [Proximity(stamp=1.25, values=IR), Encoders(stamp=1.25, left=100, right=-200)]


def test_stats_report_the_wheels_and_a_rounded_rate(robot):
    core, bus = driving(robot, poll_hz=30.0)
    assert core.stats()["wheels"] == [3, 3] and core.stats()["link"] == "up"
    for k in range(1, 10):  # ticks slower than the 30 Hz poll period: one poll a tick, 25 Hz achieved
        bus.tick(k * 0.04)
    assert core.stats()["poll_hz"] == 25.0
    assert core.stats()["firmware"] == "BIOS 5.02, protocol 5.01"


def test_rate_meter_weights_the_newest_interval():
    m = RateMeter(smoothing=0.5)
    for t in (0.0, 0.125, 0.375):  # intervals 0.125 then 0.25: average 0.1875
        m.tick(t)
    assert m.hz == pytest.approx(1 / 0.1875)


def test_rate_meter_ignores_a_repeated_time():
    m = RateMeter(smoothing=0.5)
    for t in (0.0, 0.125, 0.125, 0.25):
        m.tick(t)
    assert m.hz == pytest.approx(8.0)


def test_rate_is_logged_once_per_log_period(robot, caplog):
    bus = FakeBus(make_core(robot, log_period=1.0))
    logged_at = []
    with caplog.at_level(logging.INFO, "khepera.driver"):
        for k in range(12):  # ticks at 0, 0.25, ..., 2.75 s
            before = len(caplog.records)
            bus.tick(k * 0.25)
            if any(r.getMessage().startswith("poll rate") for r in caplog.records[before:]):
                logged_at.append(k * 0.25)
    assert logged_at == [1.0, 2.0]  # one period after the first tick, then every period


def test_measure_poll_rate_ticks_at_the_period(robot):
    core = make_core(robot, poll_hz=4.0)
    clock = robot.clock
    clock.t = 100.0
    core.on_tick(clock.t)  # polls before the measurement do not count
    before = core.polls
    tick, slept = core.on_tick, []

    def slow_tick(now):  # each tick takes an eighth of a second
        clock.t += 0.125
        return tick(now)

    def sleep(s):
        slept.append(s)
        clock.t += s

    core.on_tick = slow_tick
    hz = measure_poll_rate(core, clock=clock, sleep=sleep)  # 2 s by default
    # the driver ticks every 20 ms and polls by time: ticks of 0.125 s poll every other tick (the 0.25 s period),
    # at 100.25 .. 101.75: 7 polls in the 2 s window after the one at its start
    assert (core.polls - before, hz) == (7, 3.5), (core.polls - before, hz, slept)
    assert slept == [0.0] * len(slept) and len(slept) == 16  # each tick outlasts the 20 ms tick period


# ---- stopping and giving up ----------------------------------------------------------------

def test_on_stop_sends_one_stop_and_unregisters_the_exit_hook(robot, monkeypatch):
    hooks = []
    monkeypatch.setattr(driver_core.atexit, "register", hooks.append)
    monkeypatch.setattr(driver_core.atexit, "unregister", hooks.remove)
    core, bus = driving(robot)
    assert len(hooks) == 1
    before = stops(robot)
    core.on_stop(0.25)
    assert stops(robot) == before + 1 and hooks == []


def test_exit_hook_stops_the_wheels_of_an_open_link(robot):
    core, _ = driving(robot)
    before = stops(robot)
    core._at_exit()
    assert stops(robot) == before + 1 and not core.link.is_open
    core._at_exit()  # closed: nothing more
    assert stops(robot) == before + 1


def test_give_up_reopens_a_lost_port_for_its_last_stop(robot):
    core, bus = driving(robot, give_up_after=1.0, reconnect_backoff=(10.0, 10.0))
    robot.present = False
    bus.tick(0.25)  # lost at 0.25; the next reopen is not before 10.25
    assert core.state == "lost"
    robot.present = True  # back, but nobody looks before the give-up
    ticks(bus, 0.5, 1.0)
    before = stops(robot)
    with pytest.raises(LinkError, match=r"down for 1\.0 s"):
        bus.tick(1.25)
    assert stops(robot) == before + 1 and not core.link.is_open


def test_give_up_is_exactly_at_the_limit_and_final(robot):
    core, bus = driving(robot, give_up_after=1.0, reconnect_backoff=(0.25, 0.25))
    robot.silent = True
    bus.tick(0.25)  # mute since 0.25
    ticks(bus, 0.5, 1.0)
    assert core.state == "mute"
    before = stops(robot)
    with pytest.raises(LinkError, match=r"down for 1\.0 s"):
        bus.tick(1.25)
    assert stops(robot) == before + 2  # one D,0,0 with its one retry; the close adds none
    opens = len(robot.opens)
    robot.silent = False
    assert bus.tick(1.5) == [] and core.state == "failed" and len(robot.opens) == opens


def test_each_recovery_attempt_asks_twice(robot):
    core, bus = driving(robot, reconnect_backoff=(0.25, 0.25))
    robot.silent = True
    bus.tick(0.25)  # falls mute
    before = robot.received.count(b"B")
    bus.tick(0.5)  # one attempt
    assert robot.received.count(b"B") == before + 2  # B and its one retry
