"""LearnerCore driven in-process through FakeBus: pairing, goals, budgets, halts, clock restarts, map files."""

import math

import pytest

from khepera import protocol as P
from khepera.protocol import (
    Goal, LearnerStep, LoadRequest, Obstacle, Odometry, PhaseRequest, SaveRequest, WheelCommand,
)
from khepera.services.node.core import FakeBus
from khepera.services.learner import CLOCK_RESTART, LearnerConfig, LearnerCore
from khepera.services.somq.map import CONFIGS, SomQ
from khepera.services.somq.store import MapFileError
from khepera.services.somq.policy import Percept


def odo(stamp, x=0.0, y=0.0):
    return Odometry(stamp=stamp, x=x, y=y, theta=0.0, v=0.0, omega=0.0)


def obst(stamp):
    return Obstacle(stamp=stamp, near=False, front_sum=0, back_sum=0, avoid_left=0, avoid_right=0)


def goal(id=0, x=0.3, y=0.0, status="active", stamp=0.0):
    return Goal(stamp=stamp, id=id, x=x, y=y, tolerance=0.03, status=status)


def observe(bus, stamp, x=0.0, y=0.0):
    """One observation: odometry then obstacle of the same stamp; the learner's reply."""
    bus.send(odo(stamp, x, y))
    return bus.send(obst(stamp))


def learner(goal_msg=goal(), **cfg):
    """A learner on a FakeBus; no learner/map (map_period 0: a viewer's key, tested in test_learner_map.py)
    unless the test asks for it."""
    bus = FakeBus(LearnerCore(LearnerConfig(**{"map_period": 0.0, **cfg})))
    if goal_msg is not None:
        bus.send(goal_msg)
    return bus


def is_stop(msg):
    return isinstance(msg, WheelCommand) and (msg.left, msg.right) == (0, 0)


class ResetSpy:
    """Counts somq.reset_episode calls (the start of a new episode)."""

    def __init__(self, core):
        self.calls, real = 0, core.somq.reset_episode

        def spy():
            self.calls += 1
            real()

        core.somq.reset_episode = spy


# ---- pairing ------------------------------------------------------------------

def test_acts_once_per_observation_with_a_command_and_a_step():
    bus = learner(source="me")
    assert bus.send(odo(1.0)) == []  # half an observation
    out = bus.send(obst(1.0))
    assert [type(m) for m in out] == [WheelCommand, LearnerStep]
    cmd, step = out
    assert (cmd.stamp, cmd.source, step.stamp, step.step, step.phase, step.goal_id) == (1.0, "me", 1.0, 0, "learn", 0)
    assert bus.core.stats()["steps"] == 1


def test_obstacle_first_pairs_too_and_mismatched_stamps_do_not():
    bus = learner()
    assert bus.send(obst(1.0)) == []
    assert len(bus.send(odo(1.0))) == 2
    assert bus.send(odo(2.0)) == [] and bus.send(obst(2.5)) == []  # stamps differ: no observation
    assert bus.core.stats()["steps"] == 1


def test_step_numbers_count_up_within_the_phase():
    bus = learner()
    for k in range(4):
        observe(bus, 1.0 + k)
    assert [s.step for s in bus.of_type(LearnerStep)] == [0, 1, 2, 3]


def test_repeated_stamp_is_counted_as_unpaired_and_not_acted_on():
    bus = learner()
    observe(bus, 5.0)
    assert bus.send(obst(5.0)) == []  # the same observation again (a duplicate obstacle message)
    assert observe(bus, 5.0 - CLOCK_RESTART / 2) == []  # a late one, not a restart
    assert observe(bus, 5.0 - CLOCK_RESTART) == []  # exactly CLOCK_RESTART back: still late
    assert bus.core.stats()["unpaired"] == 3 and bus.core.stats()["clock_restarts"] == 0
    assert len(bus.of_type(LearnerStep)) == 1


# ---- goals --------------------------------------------------------------------

def test_no_goal_no_action():
    bus = learner(goal_msg=None)
    assert observe(bus, 1.0) == []
    bus.send(goal())
    assert len(observe(bus, 2.0)) == 2  # the stamp 1.0 was never acted on, so 2.0 is new


def test_cancelled_goal_makes_it_idle_until_a_new_goal():
    bus = learner()
    assert len(observe(bus, 1.0)) == 2
    bus.send(goal(status="cancelled"))
    assert observe(bus, 2.0) == [] and observe(bus, 3.0) == []
    bus.send(goal(id=1, x=-0.2))
    assert len(observe(bus, 4.0)) == 2
    assert bus.of_type(LearnerStep)[-1].goal_id == 1


def test_goal_reached_in_test_stops_the_wheels_once():
    bus = learner(phase="test")
    observe(bus, 1.0)
    out = bus.send(goal(status="reached", stamp=1.0))  # the verdict on the observation just acted on
    assert len(out) == 1 and is_stop(out[0]) and out[0].stamp == 1.0
    assert bus.send(goal(status="reached", stamp=2.5)) == []  # latched republish: no second stop
    assert observe(bus, 3.0) == [] and bus.core.stats()["halted"] is True


def _commands(order):
    """The wheel commands of a test run whose goal manager judges the observation at 2.0 reached, with the
    verdict delivered in ``order`` among that observation's two messages."""
    bus = learner(phase="test")
    observe(bus, 1.0)
    for msg in order:
        bus.send(msg)
    observe(bus, 3.0)
    return [(m.stamp, m.left, m.right) for m in bus.of_type(WheelCommand)]


def test_the_stop_does_not_depend_on_whether_the_verdict_or_the_observation_comes_first():
    verdict = goal(status="reached", stamp=2.0)
    after = _commands([odo(2.0), obst(2.0), verdict])  # the usual order: the learner acts, then hears the verdict
    between = _commands([odo(2.0), verdict, obst(2.0)])  # the verdict overtakes the obstacle message
    before = _commands([verdict, odo(2.0), obst(2.0)])  # ... or both
    assert after == between == before
    assert len(after) == 3 and after[1][0] == 2.0 and (after[2][1], after[2][2]) == (0, 0)  # acted on 2.0, stopped


def test_a_republished_verdict_with_a_later_stamp_stops_at_the_next_observation():
    bus = learner(phase="test")
    observe(bus, 1.0)
    assert bus.send(goal(status="reached", stamp=50.0)) == []  # stamped later than any observation acted on
    out = observe(bus, 2.0)
    assert len(out) == 1 and is_stop(out[0]) and bus.core.stats()["halted"] is True


def test_goal_reached_while_learning_does_not_stop():
    bus = learner(phase="learn")
    observe(bus, 1.0)
    assert bus.send(goal(status="reached")) == []
    assert len(observe(bus, 2.0)) == 2 and bus.core.stats()["halted"] is False


def test_switching_to_test_on_a_reached_goal_stops_at_the_next_observation():
    bus = learner()
    bus.send(goal(status="reached"))
    observe(bus, 1.0)
    assert bus.call(PhaseRequest(phase="test")) == {"ok": True, "phase": "test", "step": 0}
    out = observe(bus, 2.0)
    assert len(out) == 1 and is_stop(out[0]) and out[0].stamp == 2.0
    assert observe(bus, 3.0) == []


def test_a_new_goal_starts_a_new_episode_and_a_republish_does_not():
    bus = learner()
    spy = ResetSpy(bus.core)
    observe(bus, 1.0)
    bus.send(goal())  # the latched republish of the same goal
    assert spy.calls == 0
    bus.send(goal(id=1))  # a new goal at the same place
    assert spy.calls == 1
    bus.send(goal(id=1, x=0.1))  # the same goal moved
    assert spy.calls == 2
    bus.send(goal(id=1, x=0.1, y=0.2))
    assert spy.calls == 3


# ---- budgets and phases ---------------------------------------------------------

@pytest.mark.parametrize("phase", ["learn", "test"])
def test_budget_gives_exactly_that_many_steps_then_one_stop(phase):
    budget = 3
    bus = learner(phase=phase, learn_steps=budget if phase == "learn" else 0,
                  test_steps=budget if phase == "test" else 0)
    outs = [observe(bus, 1.0 + k) for k in range(budget + 2)]
    assert [len(o) for o in outs] == [2, 2, 3, 0, 0]
    assert is_stop(outs[budget - 1][-1]) and outs[budget - 1][-1].stamp == float(budget)
    assert len(bus.of_type(LearnerStep)) == budget
    assert bus.core.stats()["halted"] is True


def test_zero_budget_means_no_limit():
    bus = learner(learn_steps=0, test_steps=2)
    for k in range(6):
        assert len(observe(bus, 1.0 + k)) == 2


def test_the_other_phase_budget_does_not_apply():
    bus = learner(phase="learn", learn_steps=0, test_steps=1)
    assert [len(observe(bus, 1.0 + k)) for k in range(3)] == [2, 2, 2]


def test_phase_request_restarts_a_spent_budget():
    bus = learner(learn_steps=1, test_steps=2)
    spy = ResetSpy(bus.core)
    assert len(observe(bus, 1.0)) == 3 and observe(bus, 2.0) == []
    assert bus.call(PhaseRequest(phase="test")) == {"ok": True, "phase": "test", "step": 0}
    assert spy.calls == 1
    assert [len(observe(bus, 3.0 + k)) for k in range(3)] == [2, 3, 0]
    assert [s.phase for s in bus.of_type(LearnerStep)] == ["learn", "test", "test"]


def test_empty_phase_request_only_reads():
    bus = learner()
    observe(bus, 1.0)
    observe(bus, 2.0)
    assert bus.call(PhaseRequest()) == {"ok": True, "phase": "learn", "step": 2}
    assert len(observe(bus, 3.0)) == 2 and bus.of_type(LearnerStep)[-1].step == 2


def test_wait_starts_halted_until_a_phase_is_started():
    bus = learner(wait=True)
    assert observe(bus, 1.0) == []
    bus.call(PhaseRequest(phase="learn"))
    assert len(observe(bus, 2.0)) == 2


# ---- clock restarts ---------------------------------------------------------------

def test_clock_restart_follows_the_new_clock_and_starts_a_new_episode():
    bus = learner()
    spy = ResetSpy(bus.core)
    observe(bus, 100.0)
    observe(bus, 101.0)
    out = observe(bus, 0.5)  # the sim restarted: far behind the last stamp
    assert len(out) == 2 and out[0].stamp == 0.5
    assert bus.core.stats()["clock_restarts"] == 1 and spy.calls == 1
    assert len(observe(bus, 0.6)) == 2  # the new clock is followed
    assert bus.core.stats()["unpaired"] == 0


# ---- configuration ---------------------------------------------------------------

def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="unknown learner configuration"):
        LearnerCore(LearnerConfig(algorithm="nope"))
    with pytest.raises(ValueError, match="phase must be learn or test"):
        LearnerCore(LearnerConfig(phase="play"))


def test_ticks_only_with_a_map_file(tmp_path):
    assert LearnerCore(LearnerConfig()).tick_period is None
    core = LearnerCore(LearnerConfig(map_path=str(tmp_path / "m.npz"), autosave_period=7.0))
    assert core.tick_period == 7.0


# ---- map files ----------------------------------------------------------------------

def test_save_request_writes_the_map(tmp_path):
    path = str(tmp_path / "map.npz")
    bus = learner(map_path=path)
    observe(bus, 1.0)
    assert bus.call(SaveRequest()) == {"ok": True, "path": path}
    other = str(tmp_path / "other.npz")  # srv/save names a file inside the map directory (that of --map)
    assert bus.call(SaveRequest(path="other.npz")) == {"ok": True, "path": other}
    assert (tmp_path / "map.npz").is_file() and (tmp_path / "other.npz").is_file()
    assert bus.core.stats()["saves"] == 2


def test_save_refusals_are_errors_not_crashes(tmp_path):
    bus = learner()
    reply = bus.call(SaveRequest())
    assert reply["ok"] is False and "no map file" in reply["error"]
    bus = learner(map_dir=str(tmp_path / "no" / "such" / "dir"))
    reply = bus.call(SaveRequest(path="m.npz"))
    assert reply["ok"] is False and "cannot save the map" in reply["error"], reply
    assert bus.core.stats()["saves"] == 0


def test_load_request_replaces_the_map_and_refusals_are_errors(tmp_path):
    path = tmp_path / "map.npz"
    bus = learner(map_path=str(path))
    observe(bus, 1.0)
    bus.call(SaveRequest())
    saved = bus.core.somq
    assert bus.call(LoadRequest()) == {"ok": True, "path": str(path)}
    assert bus.core.somq is not saved
    assert len(observe(bus, 2.0)) == 2  # it acts on the loaded map

    assert learner().call(LoadRequest())["ok"] is False  # no path at all
    reply = bus.call(LoadRequest(path=str(tmp_path / "missing.npz")))
    assert reply["ok"] is False and reply["error"]
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a map")
    reply = bus.call(LoadRequest(path=str(junk)))
    assert reply["ok"] is False and reply["error"]
    paper = learner(algorithm="paper")
    reply = paper.call(LoadRequest(path=str(path)))  # a map of another configuration
    assert reply["ok"] is False and reply["error"]


def test_a_map_file_is_loaded_at_start_and_a_corrupt_one_refused(tmp_path):
    path = tmp_path / "map.npz"
    first = learner(map_path=str(path))
    for k in range(5):
        observe(first, 1.0 + k)
    first.call(SaveRequest())
    again = LearnerCore(LearnerConfig(map_path=str(path)))
    fresh = LearnerCore(LearnerConfig(seed=123))
    assert (again.somq.weights == first.core.somq.weights).all()
    assert not (fresh.somq.weights.shape == again.somq.weights.shape and (fresh.somq.weights == again.somq.weights).all())
    path.write_bytes(b"corrupt")
    with pytest.raises(MapFileError):
        LearnerCore(LearnerConfig(map_path=str(path)))


def test_autosave_on_tick_only_after_learning(tmp_path):
    path = tmp_path / "map.npz"
    bus = learner(map_path=str(path))
    bus.tick(0.0)
    assert not path.exists()  # nothing learned yet
    observe(bus, 1.0)
    bus.tick(30.0)
    assert path.is_file() and bus.core.stats()["saves"] == 1
    bus.tick(60.0)
    assert bus.core.stats()["saves"] == 1  # not dirty again


def test_test_phase_steps_do_not_make_the_map_dirty(tmp_path):
    path = tmp_path / "map.npz"
    bus = learner(map_path=str(path), phase="test")
    observe(bus, 1.0)
    bus.tick(30.0)
    assert not path.exists()


def test_autosave_failure_is_logged_not_raised(tmp_path, caplog):
    bus = learner(map_path=str(tmp_path / "no" / "dir" / "m.npz"))
    observe(bus, 1.0)
    assert bus.tick(30.0) == []
    assert "autosave failed" in caplog.text and bus.core.stats()["saves"] == 0


def test_stop_saves_a_dirty_map_and_stops_the_wheels(tmp_path):
    path = tmp_path / "map.npz"
    bus = learner(map_path=str(path))
    observe(bus, 4.0)
    (cmd,) = bus.core.on_stop(5.0)
    assert is_stop(cmd) and cmd.stamp == 4.0 and path.is_file()
    (cmd,) = LearnerCore(LearnerConfig()).on_stop(1.0)
    assert is_stop(cmd) and cmd.stamp == 0.0  # never acted: no stamp to reuse


# ---- what it publishes ------------------------------------------------------------------

@pytest.mark.parametrize("config", ["paper", "graph"])
def test_outputs_are_the_maps_decisions_and_valid_on_the_wire(config):
    """Each step and command equals what a SomQ of the same seed and bounds decides on the same inputs."""
    bounds = (-0.7, -0.6, 0.9, 0.8)  # not the default: the learner must pass its own
    bus = learner(goal_msg=goal(x=0.4, y=-0.2), algorithm=config, seed=7, bounds=bounds, source="L")
    ref = SomQ(CONFIGS[config], seed=7, bounds=bounds)
    other = SomQ(CONFIGS[config], seed=8, bounds=bounds)
    ref.reset_episode()  # as the learner did when the goal arrived
    seen_nan, differs = False, False
    for k in range(12):
        near = k % 4 == 3
        o = Obstacle(stamp=1.0 + k, near=near, front_sum=900 if near else 0, back_sum=0,
                     avoid_left=-4 if near else 0, avoid_right=4 if near else 0)
        od = odo(1.0 + k, x=0.02 * k, y=-0.01 * k)
        bus.send(od)
        cmd, step = bus.send(o)
        res = ref.act(Percept(od.x, od.y, od.theta, 0.4, -0.2, near, o.avoid_left, o.avoid_right, "learn"))
        alt = other.act(Percept(od.x, od.y, od.theta, 0.4, -0.2, near, o.avoid_left, o.avoid_right, "learn"))
        seen_nan |= not math.isfinite(res.q)
        differs |= (alt.left, alt.right, alt.q) != (res.left, res.right, res.q)
        assert (cmd.left, cmd.right, cmd.source) == (res.left, res.right, "L")
        assert (step.reward, step.winner, step.action, step.avoiding, step.discounted_return) == \
            (res.reward, res.winner, tuple(res.action), res.avoiding, res.discounted_return)
        assert step.q == (res.q if math.isfinite(res.q) else 0.0)
        P.validate(cmd)  # every field within its declared range
        P.validate(step)
    if config == "graph":  # its map grows from nothing: steps without a winner
        assert seen_nan, "no step without a winner: the q fallback was not exercised"
    else:  # random initial weights: the seed matters
        assert differs, "another seed decides alike: the seed would go untested"
    assert bus.core.stats() == {"steps": 12, "saves": 0, "loads": 0, "unpaired": 0, "clock_restarts": 0,
                                "phase": "learn", "step": 12, "halted": False}


def test_stop_commands_carry_the_source():
    bus = learner(learn_steps=1, source="L")
    stop = observe(bus, 1.0)[-1]
    assert is_stop(stop) and stop.source == "L"
    (last,) = bus.core.on_stop(2.0)  # no map file: nothing to save, and no error
    assert last.source == "L"


def test_stamps_within_a_microsecond_pair():
    bus = learner()
    bus.send(odo(0.0))
    assert len(bus.send(obst(1e-6))) == 2


def test_clock_restarts_are_counted_each_time():
    bus = learner()
    for start in (100.0, 50.0, 10.0):
        observe(bus, start)
    assert bus.core.stats()["clock_restarts"] == 2


def test_error_texts_name_the_cause(tmp_path):
    known = ", ".join(CONFIGS)
    with pytest.raises(ValueError, match=f"known: {known}$"):
        LearnerCore(LearnerConfig(algorithm="nope"))
    bus = learner()
    hint = "no map file: give a path or start the learner with --map FILE"
    assert bus.call(SaveRequest()) == {"ok": False, "error": hint}
    assert bus.call(LoadRequest()) == {"ok": False, "error": hint}
    missing = str(tmp_path / "missing.npz")
    assert missing in bus.call(LoadRequest(path=missing))["error"]


def test_a_map_of_another_configuration_is_refused_at_start(tmp_path):
    path = str(tmp_path / "graph.npz")
    bus = learner(map_path=path)
    observe(bus, 1.0)
    bus.call(SaveRequest())
    with pytest.raises(MapFileError):
        LearnerCore(LearnerConfig(algorithm="paper", map_path=path))


def test_stop_at_goal_stops_after_the_command_for_the_first_observation_within_tolerance():
    for stop_at_goal in (True, False):  # off: the control, which goes on acting
        bus = learner(phase="test", stop_at_goal=stop_at_goal)  # goal (0.3, 0), tolerance 0.03, no verdict sent
        observe(bus, 1.0, x=0.25)
        observe(bus, 2.0, x=0.275)  # 2.5 cm away, within tolerance: acted on, then stopped
        observe(bus, 3.0, x=0.28)
        stamps = [c.stamp for c in bus.of_type(WheelCommand)]
        assert [s.stamp for s in bus.of_type(LearnerStep)] == ([1.0, 2.0] if stop_at_goal else [1.0, 2.0, 3.0])
        assert stamps == ([1.0, 2.0, 2.0] if stop_at_goal else [1.0, 2.0, 3.0])
        assert bus.core.stats()["halted"] is stop_at_goal


def test_stop_at_goal_uses_both_coordinates_and_a_strict_tolerance():
    bus = learner(goal(x=0.5, y=0.25), phase="test", stop_at_goal=True)  # 0.5 and 0.25: exact binary fractions
    observe(bus, 1.0, x=0.5, y=0.0)  # x on the goal, 25 cm off in y
    observe(bus, 2.0, x=0.5, y=-0.25)  # ... and on the other side
    assert bus.core.stats()["halted"] is False
    strict = learner(Goal(stamp=0.0, id=0, x=0.5, y=0.25, tolerance=0.25, status="active"), phase="test",
                     stop_at_goal=True)
    observe(strict, 1.0, x=0.5, y=0.0)  # exactly the tolerance away: not within it (the goal manager's "<")
    assert strict.core.stats()["halted"] is False
    observe(strict, 2.0, x=0.5, y=0.01)
    assert strict.core.stats()["halted"] is True


def test_a_verdict_stamped_between_two_observations_stops_at_the_next_one_without_acting():
    bus = learner(phase="test")
    observe(bus, 1.0)
    assert bus.send(goal(status="reached", stamp=1.5)) == []  # later than the last observation acted on
    out = observe(bus, 2.0)  # not the observation it judged: no command for it, only the stop
    assert len(out) == 1 and is_stop(out[0]) and [s.stamp for s in bus.of_type(LearnerStep)] == [1.0]


def test_the_ir_readings_of_an_obstacle_message_reach_the_policys_wall_map():
    bus = learner(algorithm="somq", somq=(("freespace", True),), learn_steps=50)
    m = bus.core.somq
    bus.send(odo(1.0))
    bus.send(Obstacle(stamp=1.0, near=False, front_sum=1200, back_sum=0, avoid_left=3, avoid_right=3,
                      proximity=(0, 0, 600, 600, 0, 0, 0, 0)))
    assert m.freespace.blocked.any()  # the two front readings marked a surface ahead
    blocked = int(m.freespace.blocked.sum())
    observe(bus, 2.0)  # an obstacle message without readings (an outside detector): nothing more is marked
    assert int(m.freespace.blocked.sum()) == blocked
