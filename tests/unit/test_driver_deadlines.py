"""DriverCore's tick period, poll cadence, watchdog deadlines handed to the link, and stale commands.

Exact to the value (fake robot and clock, no sleeps): times are sums of powers of two, so every
boundary (``<`` against ``<=``) is hit exactly. Written against the mutants that survived the
driver's own-timer rewrite (docs/testing.md).
"""

from __future__ import annotations

import logging

import pytest

from khepera.protocol import WheelCommand
from khepera.services.node.core import FakeBus
from khepera.services.robot.link import Preempted
from khepera.services.driver import WATCHDOG_TICK, measure_poll_rate

from .test_driver import FakeRobot, make_core
from .test_driver_states import ticks


@pytest.fixture
def robot():
    from .test_driver import Clock

    return FakeRobot(Clock())


def record(core, robot, *names):
    """Wrap link methods: each call is logged as (name, args, until, link clock at the call)."""
    calls = []
    for name in names:
        real = getattr(core.link, name)

        def spy(*args, _real=real, _name=name, until=None, **kw):
            calls.append((_name, args, until, robot.clock.t))
            return _real(*args, until=until, **kw)

        setattr(core.link, name, spy)
    return calls


# ---- the tick period ----------------------------------------------------------------------------

@pytest.mark.parametrize("poll_hz, cmd_timeout, period", [
    (20.0, 0.5, WATCHDOG_TICK),  # the watchdog tick bounds it
    (128.0, 0.5, 1 / 128),  # a poll period shorter than the watchdog tick
    (20.0, 0.0625, 0.0125),  # a fifth of a short watchdog period
])
def test_tick_period_is_the_shortest_of_poll_watchdog_tick_and_a_fifth_of_the_timeout(robot, poll_hz, cmd_timeout,
                                                                                        period):
    assert make_core(robot, poll_hz=poll_hz, cmd_timeout=cmd_timeout).tick_period == pytest.approx(period, rel=1e-12)


def test_measure_poll_rate_sleeps_the_rest_of_each_tick_period(robot):
    core = make_core(robot, poll_hz=64.0)  # tick period 1/64 s
    clock = robot.clock
    clock.t = 100.0
    tick, slept = core.on_tick, []

    def quick_tick(now):  # each tick takes 1/256 s of the 1/64 s period
        clock.t += 1 / 256
        return tick(now)

    def sleep(s):
        slept.append(s)
        clock.t += s

    core.on_tick = quick_tick
    measure_poll_rate(core, seconds=0.25, clock=clock, sleep=sleep)
    assert slept == [1 / 64 - 1 / 256] * 16


# ---- the poll cadence ---------------------------------------------------------------------------

def polled_at(bus, times):
    return [t for t in times if bus.tick(t)]


def test_a_late_poll_keeps_the_cadence(robot):
    bus = FakeBus(make_core(robot, poll_hz=4.0))  # due at 0, 0.25, 0.5, ...
    assert polled_at(bus, [0.0, 0.375, 0.5, 0.625, 0.75]) == [0.0, 0.375, 0.5, 0.75]


def test_a_poll_a_period_or_more_late_restarts_the_cadence_from_now(robot):
    bus = FakeBus(make_core(robot, poll_hz=4.0))
    assert polled_at(bus, [0.0, 1.0, 1.125, 1.25]) == [0.0, 1.0, 1.25]  # 0.75 s late: next due at 1.25
    bus = FakeBus(make_core(robot, poll_hz=4.0))
    assert polled_at(bus, [0.0, 0.5, 0.625, 0.75]) == [0.0, 0.5, 0.75]  # exactly one period late: from now


def test_a_tick_a_nanosecond_before_the_due_time_polls(robot):
    bus = FakeBus(make_core(robot, poll_hz=4.0))
    due = 0.25
    assert polled_at(bus, [0.0, due - 2e-9, due - 1e-9]) == [0.0, due - 1e-9]


# ---- the watchdog deadline ------------------------------------------------------------------------

def test_the_watchdog_fires_when_the_deadline_is_within_a_microsecond(robot):
    # cmd_timeout 2e-6 is exactly twice 1e-6 (a power-of-two scaling), so at 1e-6 the deadline is exactly 1e-6 away
    core = make_core(robot, cmd_timeout=2e-6)
    bus = FakeBus(core)
    bus.send(WheelCommand(left=3, right=3), now=0.0)
    bus.tick(0.0)
    bus.tick(0.5e-6)
    assert core.watchdog_stops == 0  # 1.5e-6 away: the control
    bus.tick(1e-6)
    assert core.watchdog_stops == 1 and robot.received[-1] == b"D,0,0"


@pytest.mark.parametrize("left, right", [(3, 3), (1, 0), (0, 1), (0, 0)])
def test_a_moving_command_and_the_poll_carry_the_watchdog_deadline_and_the_stop_none(robot, left, right):
    core = make_core(robot, poll_hz=4.0, cmd_timeout=1.0)
    calls = record(core, robot, "set_speeds", "read_proximity", "read_encoders")
    bus = FakeBus(core)
    robot.clock.t = 10.0
    bus.send(WheelCommand(left=left, right=right), now=0.0)
    bus.tick(0.25)  # deadline 1.0: 0.75 s away, 10.75 on the link's clock
    until = None if (left, right) == (0, 0) else 10.75
    assert [(c[0], c[1], c[2]) for c in calls] == [
        ("set_speeds", (left, right), until), ("read_proximity", (), until), ("read_encoders", (), until)], calls


def test_a_recovery_handshake_carries_the_watchdog_deadline(robot):
    core = make_core(robot, cmd_timeout=2.0, reconnect_backoff=(0.25, 0.25))
    bus = FakeBus(core)
    bus.send(WheelCommand(left=3, right=3), now=0.0)
    bus.tick(0.0)
    robot.silent = True
    bus.tick(0.25)  # mute; the next attempt at 0.5
    calls = record(core, robot, "handshake")
    bus.tick(0.5)
    assert [(c[0], c[2] - c[3]) for c in calls] == [("handshake", 1.5)]  # 1.5 s before the deadline


@pytest.mark.parametrize("fault, state", [("present", "lost"), ("silent", "mute")])
def test_a_preempted_poll_whose_stop_fails_falls_to_the_right_state(robot, fault, state):
    core = make_core(robot, poll_hz=4.0)
    bus = FakeBus(core)
    bus.send(WheelCommand(left=3, right=3), now=0.0)
    bus.tick(0.0)

    def preempted(until=None):
        setattr(robot, fault, fault == "silent")  # the port vanishes, or the robot stops answering
        raise Preempted("poll still running at the deadline")

    core.link.read_proximity = preempted
    bus.tick(0.25)
    assert core.state == state and core.watchdog_stops == 1


# ---- stale commands ---------------------------------------------------------------------------------

def test_stale_commands_are_counted_and_warned_about_once_per_period(robot, caplog):
    core = make_core(robot, cmd_timeout=0.5)
    bus = FakeBus(core)
    assert core.stats()["stale_commands"] == 0
    with caplog.at_level(logging.WARNING, "khepera.driver"):
        bus.send(WheelCommand(stamp=100.0, left=3, right=3, source="learner"), now=101.5)
        bus.send(WheelCommand(stamp=100.0, left=3, right=3, source="learner"), now=102.0)  # held back: same period
        bus.send(WheelCommand(stamp=200.0, left=3, right=3, source="teleop"), now=200.75)
    lines = [r.getMessage() for r in caplog.records if "stale" in r.getMessage()]
    assert lines == ["dropped a stale cmd/wheels from learner: 1.50 s old (1 so far)",
                     "dropped a stale cmd/wheels from teleop: 0.75 s old (3 so far) (+1 more)"]
    assert core.stats()["stale_commands"] == core.stale_commands == 3
    ticks(bus, 201.0, 201.0)
    assert b"D,3,3" not in robot.received


def test_stats_round_the_rate_to_two_decimals(robot):
    core = make_core(robot, poll_hz=4.0)
    bus = FakeBus(core)
    bus.tick(0.0)
    bus.tick(0.375)  # one interval of 0.375 s: 2.666... Hz
    assert core.stats()["poll_hz"] == 2.67
