"""A cmd/wheels older than the watchdog period by its stamp is dropped where the clocks allow (services/stale.py)."""

from __future__ import annotations

from khepera import protocol as P
from khepera.services.node.core import FakeBus
from khepera.services.stale import is_stale
from khepera.sim.service import SimConfig, SimCore
from tests.unit.test_driver import Clock, FakeRobot, make_core


def test_the_rule():
    assert is_stale(10.0, 10.6, 0.5) and not is_stale(10.0, 10.4, 0.5)
    assert not is_stale(0.0, 1e9, 0.5), "0 = unstamped: taken as fresh"
    assert not is_stale(20.0, 10.0, 0.5), "a stamp in the future (the receiver's clock went back) is fresh"


def test_the_driver_drops_a_command_stamped_before_its_watchdog_period():
    robot = FakeRobot(Clock())
    core = make_core(robot)
    bus = FakeBus(core)
    bus.send(P.WheelCommand(stamp=100.0, left=3, right=3), now=101.0)  # 1 s old: a learner that was stopped
    bus.tick(101.0)
    assert b"D,3,3" not in robot.received and core.stats()["stale_commands"] == 1
    bus.send(P.WheelCommand(stamp=100.8, left=3, right=3), now=101.0)  # 0.2 s old: the control
    bus.tick(101.05)
    assert b"D,3,3" in robot.received and core.stats()["stale_commands"] == 1


def test_the_real_time_sim_ages_commands_by_simulated_time():
    core = SimCore(SimConfig(arena="open", lockstep=False, rate=20.0, noise=False))
    bus = FakeBus(core)
    for i in range(41):  # 2 s of simulated time
        bus.tick(i * 0.05)
    t = core.world.time
    bus.send(P.WheelCommand(stamp=t - 1.0, left=5, right=5), now=2.0)
    assert core.world.speeds == (0, 0) and core.stats()["stale_commands"] == 1
    bus.send(P.WheelCommand(stamp=t, left=5, right=5), now=2.0)  # the control: the learner's fresh answer
    assert core.world.speeds == (5, 5)
    bus.send(P.WheelCommand(stamp=1.7e9, left=6, right=6), now=2.0)  # a wall-clock stamp: in the sim's future
    assert core.world.speeds == (6, 6) and core.stats()["stale_commands"] == 1


def test_a_stale_command_does_not_step_the_lockstep_sim():
    core = SimCore(SimConfig(arena="open", noise=False))
    bus = FakeBus(core)
    for _ in range(10):  # 1 s of simulated time, one period per command
        bus.send(P.WheelCommand(stamp=core.world.time, left=2, right=2), now=0.0)
    time_before = core.world.time
    assert bus.send(P.WheelCommand(stamp=time_before - 0.8, left=9, right=9), now=0.0) == []
    assert core.world.time == time_before and core.stats()["stale_commands"] == 1
