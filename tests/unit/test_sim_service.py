"""The sim service core: lockstep steps per command, idle repeats draw nothing, reset, real-time watchdog."""

from khepera import protocol as P
from khepera.services.node.core import FakeBus
from khepera.sim.service import SimConfig, SimCore


def _poses(out):
    return [m for m in out if isinstance(m, P.SimPose)]


def test_lockstep_one_period_per_command_and_idle_repeats_are_identical():
    core = SimCore(SimConfig(arena="open", seed=1))
    bus = FakeBus(core)
    first = bus.send(P.WheelCommand(left=5, right=5), now=0.0)
    assert {type(m) for m in first} == {P.Proximity, P.Encoders, P.SimPose}
    assert _poses(first)[0].stamp == 0.1
    again = bus.tick(now=5.0)  # no command for longer than idle_period: the same observation once more
    assert [P.to_dict(m) for m in again] == [P.to_dict(m) for m in first]
    assert core.world.time == 0.1


def test_same_seed_same_run_whatever_the_idle_repeats():
    def run(idle_ticks):
        core, out = SimCore(SimConfig(arena="paper", seed=7)), []
        for i in range(30):
            if i in idle_ticks:
                FakeBus(core).tick(now=100.0 + i)
            out = FakeBus(core).send(P.WheelCommand(left=4, right=6), now=float(i))
        return [P.to_dict(m) for m in out]

    assert run(set()) == run({3, 10, 11, 20})


def test_reset_places_the_robot_and_zeroes_contacts():
    core = SimCore(SimConfig(arena="open"))
    bus = FakeBus(core)
    for _ in range(5):
        bus.send(P.WheelCommand(left=10, right=10))
    reply = bus.call(P.ResetRequest())
    assert reply["ok"] and (reply["x"], reply["y"]) == core.world.arena.start[:2]
    assert not bus.call(P.ResetRequest(x=-1.0, y=-1.0, use_pose=True))["ok"]


def test_real_time_watchdog_stops_the_wheels():
    core = SimCore(SimConfig(arena="open", lockstep=False, rate=20.0, cmd_timeout=0.5))
    bus = FakeBus(core)
    bus.send(P.WheelCommand(left=5, right=5), now=0.0)
    bus.tick(now=0.05)
    assert core.world.speeds == (5, 5)
    bus.tick(now=0.6)
    assert core.world.speeds == (0, 0) and core.counts["watchdog_stops"] == 1
