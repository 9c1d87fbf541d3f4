"""The in-process bus: routing by inputs, seq per publisher and key, the runner's validation and guard, requests, ticks."""
import pytest

from khepera import protocol as P
from khepera.services.node.core import Core, ServiceError
from khepera.services.node.inprocess import InProcessBus
from khepera.services.obstacles import ObstacleCore
from khepera.services.odometry import OdometryCore


class Echo(Core):
    """Takes odometry, publishes what ``make`` returns; records what it got."""

    name = "echo"
    inputs = (P.Odometry,)

    def __init__(self, make=lambda msg: [], tick_period=None):
        self.make, self.got, self.ticks = make, [], []
        self.tick_period = tick_period

    def on_message(self, msg, now):
        self.got.append(msg)
        return self.make(msg)

    def on_tick(self, now):
        self.ticks.append(now)
        return []

    def requests(self):
        return {P.GoalRequest: self._goal}

    def _goal(self, req):
        if req.x < 0:
            raise ServiceError("no negative goals")
        return {"x": req.x}


def encoders(i):
    return P.Encoders(stamp=0.1 * i, left=10 * i, right=10 * i)


def test_messages_reach_the_cores_whose_inputs_take_them_with_seq_per_publisher():
    echo = Echo()
    bus = InProcessBus([OdometryCore(), ObstacleCore(), echo])
    bus.publish([encoders(i) for i in range(3)], source="test")
    assert bus.run() is False and not bus.queue
    assert [m.seq for m in echo.got] == [0, 1, 2]  # odometry's seq on its key, from 0
    assert [m.stamp for m in echo.got] == pytest.approx([0.0, 0.1, 0.2])
    snap = bus.snapshot()
    assert snap[P.key(P.Encoders)] == {"published": 3, "received": 3}
    assert snap[P.key(P.Odometry)] == {"published": 3, "received": 3}
    assert P.key(P.Proximity) not in snap  # nothing published there, so nothing delivered


def test_run_until_stops_at_the_first_matching_message_and_keeps_the_rest():
    echo = Echo()
    bus = InProcessBus([OdometryCore(), echo])
    bus.publish([encoders(i) for i in range(3)])
    assert bus.run(until=lambda m: isinstance(m, P.Odometry)) is True
    assert len(echo.got) == 0 and len(bus.queue) == 3  # the odometry and two encoder readings wait
    assert bus.run() is False and len(echo.got) == 3


def test_an_invalid_message_from_a_core_is_dropped_and_counted():
    bad = Echo(make=lambda m: [P.Goal(id=0, x=m.x, y=m.y, tolerance=0.03, status="lost")])
    good = Echo(make=lambda m: [P.Goal(id=0, x=m.x, y=m.y, tolerance=0.03, status="active")])
    for core, expected in ((bad, 0), (good, 1)):  # the valid one is the positive control
        bus = InProcessBus([core])
        bus.publish([P.Odometry(x=0.1, y=0.2, theta=0.0, v=0.0, omega=0.0)])
        bus.run()
        assert bus.snapshot().get(P.key(P.Goal), {}).get("published", 0) == expected
        assert bus.snapshot().get(P.key(P.Goal), {}).get("invalid_published", 0) == 1 - expected


def test_an_unvalidating_bus_only_stamps_seq_on_a_copy():
    bad = Echo(make=lambda m: [P.Goal(id=0, x=m.x, y=m.y, tolerance=0.03, status="lost")])
    seen = []
    bus = InProcessBus([bad], validate=False)
    bus.taps.append(lambda msg, source: seen.append(msg))
    sent = [P.Odometry(stamp=0.1 * i, x=0.1, y=0.2, theta=0.0, v=0.0, omega=0.0) for i in range(2)]
    assert bus.publish(sent, source="test") == seen
    bus.run()
    assert [m.seq for m in seen] == [0, 1, 0, 1] and all(m.seq == 0 for m in sent)  # the originals are not touched
    assert seen[:2] == [P.Odometry(stamp=0.1 * i, seq=i, x=0.1, y=0.2, theta=0.0, v=0.0, omega=0.0) for i in range(2)]
    assert [m.status for m in seen[2:]] == ["lost", "lost"]  # not checked: delivered as they are
    assert bus.snapshot()[P.key(P.Goal)] == {"published": 2}


def test_a_raising_core_is_counted_and_the_others_go_on_unless_unguarded():
    def boom(_msg):
        raise RuntimeError("core bug")
    after = Echo()
    bus = InProcessBus([Echo(make=boom), after])
    bus.publish([P.Odometry(x=0.0, y=0.0, theta=0.0, v=0.0, omega=0.0)])
    bus.run()
    assert bus.core_errors == 1 and len(after.got) == 1
    strict = InProcessBus([Echo(make=boom)], guard=False)
    strict.publish([P.Odometry(x=0.0, y=0.0, theta=0.0, v=0.0, omega=0.0)])
    with pytest.raises(RuntimeError, match="core bug"):
        strict.run()


def test_requests_are_answered_by_every_server_and_errors_are_replies():
    from khepera.sim.service import SimConfig, SimCore
    bus = InProcessBus([SimCore(SimConfig(arena="open")), OdometryCore(), Echo()])
    replies = bus.call(P.ResetRequest())
    assert len(replies) == 2 and all(r["ok"] for r in replies)
    assert bus.call(P.GoalRequest(x=0.2, y=0.1)) == [{"ok": True, "x": 0.2}]
    assert bus.call(P.GoalRequest(x=-0.2, y=0.1)) == [{"ok": False, "error": "no negative goals"}]
    bad = bus.call(P.GoalRequest(x=float("nan"), y=0.1))  # fails validation, as on the wire
    assert bad[0]["ok"] is False and "finite" in bad[0]["error"]
    assert bus.call(P.SaveRequest()) == []  # nobody serves it here


def test_advance_ticks_the_cores_whose_period_is_due():
    slow, never = Echo(tick_period=1.0), Echo()
    bus = InProcessBus([slow, never])
    for _ in range(25):
        bus.advance(0.1)
    assert len(slow.ticks) == 2 and never.ticks == []
    assert slow.ticks[0] == pytest.approx(1.0)


def test_the_stack_runs_in_lockstep_one_wheel_command_per_observation():
    from khepera.tools.bench.runs import Task, build_stack
    stack = build_stack(Task("fixed", "open", "reactive", 0, 0, 10))
    stack.settle()
    for _ in range(40):
        assert stack.step()
    assert stack.sim.counts["steps"] == 40 == stack.learner.counts["steps"] == stack.steps
    assert stack.bus.core_errors == 0 and stack.learner.counts["unpaired"] == 0


def test_the_bench_stack_publishes_what_the_validating_bus_passes_unchanged():
    """The bench's bus does not validate (``validate=False``): what its cores publish is valid and already in the
    validated form, the same field objects, so the validation it skips would change nothing."""
    from khepera.services.node.inprocess import stamped, with_seq
    from khepera.tools.bench.runs import Task, build_stack
    checked = []

    def validating(msg, seq):
        valid, copy = stamped(msg, seq), with_seq(msg, seq)
        assert vars(valid).keys() == vars(copy).keys()
        assert all(vars(valid)[k] is v for k, v in vars(copy).items() if k != "seq"), msg
        checked.append(type(msg))
        return copy

    for policy in ("somq", "tabq"):
        stack = build_stack(Task("fixed", "wall", policy, 0, 0, 10))
        assert stack.bus.validate is False
        stack.bus._stamp = validating
        stack.settle()
        for _ in range(150):
            assert stack.step()
        stack.start_test((0.3, 0.3))
        for _ in range(20):
            stack.step()
    assert {P.Proximity, P.Encoders, P.SimPose, P.Odometry, P.Obstacle, P.WheelCommand, P.LearnerStep,
            P.Goal, P.Episode} <= set(checked)
