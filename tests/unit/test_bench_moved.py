"""The moved-goal protocol (learned for another goal, tested on the arena's), its pairing and sign test, and the
goal-blind direction walk."""

import math

import pytest

from khepera.services.somq.config import SOMQ
from khepera.services.somq.plan import along
from khepera.services.somq.policy import Percept
from khepera.tools.bench import bench
from khepera.tools.bench.baselines import DirectionWalk, Reactive
from khepera.tools.bench.moved import moved_arenas, moved_lines, moved_policies, moved_rows
from khepera.tools.bench import runs
from khepera.tools.bench.runs import Task, arena_of, learning_goals, moved_goal
from khepera.tools.bench.stats import sign_test


def test_sign_test_known_values():
    assert sign_test(0, 0) == 1.0
    assert sign_test(5, 0) == pytest.approx(2 / 32)  # all five pairs one way
    assert sign_test(0, 10) == pytest.approx(2 / 1024)
    assert sign_test(3, 1) == pytest.approx(2 * (1 + 4) / 16)
    assert sign_test(4, 4) == 1.0  # capped
    assert sign_test(21, 45) == pytest.approx(0.00427, abs=5e-6)
    assert sign_test(0, 35) == pytest.approx(2 / 2 ** 35)
    assert sign_test(500, 600) == pytest.approx(0.00283, rel=0.02)  # many pairs: no overflow (normal approx. 0.00283)


def test_the_moved_goal_is_the_held_out_goal_farthest_from_the_arenas_and_only_the_learning_moves():
    arena = arena_of("maze")
    b = moved_goal(arena)
    assert b != tuple(arena.goal)
    assert math.dist(b, arena.goal) == max(math.dist(g, arena.goal) for g in arena.goals)
    task = Task("moved", "maze", "somq", 0, 10, 10)
    assert learning_goals(task, arena)() == b
    assert runs.test_goals_of(task, arena) == [tuple(arena.goal)]  # tested on the arena's goal, as the fixed protocol
    fixed = Task("fixed", "maze", "somq", 0, 10, 10)
    assert learning_goals(fixed, arena)() == tuple(arena.goal)


def test_the_moved_protocol_runs_the_td_configurations_only():
    assert moved_policies(["somq", "somq-shuffled", "somq-zero", "graph", "paper", "graph@0", "somq@0"]) == [
        "somq", "somq-shuffled", "somq-zero"]
    tasks = bench.build_tasks(["paper", "maze"], ["somq", "graph"], 2, 10, 10, baselines=False, changing_goals=False,
                              moved_goal=True)
    moved = [(t.arena, t.policy, t.seed) for t in tasks if t.protocol == "moved"]
    assert moved == [("paper", "somq", 0), ("paper", "somq", 1), ("maze", "somq", 0), ("maze", "somq", 1)]
    off = bench.build_tasks(["paper"], ["somq"], 2, 10, 10, baselines=False, changing_goals=False)
    assert not [t for t in off if t.protocol == "moved"]  # off by default (``--moved-goal`` turns it on)


def test_moved_arenas_leave_out_an_arena_whose_only_goal_is_its_own(monkeypatch):
    import khepera.tools.bench.moved as moved

    class Lone:
        goal, goals = (0.2, 0.2), ()

    monkeypatch.setattr(moved, "arena_of", lambda name: Lone() if name == "lone" else arena_of(name))
    assert moved_arenas(["lone", "paper"]) == ["paper"]


def _leg(protocol, seed, success, policy="somq", arena="paper", bias=0.01):
    return {"protocol": protocol, "arena": arena, "policy": policy, "seed": seed, "wheel_bias": bias,
            "success": success}


def test_moved_rows_pair_each_moved_leg_with_the_fixed_leg_of_its_seed():
    legs = ([_leg("fixed", s, True) for s in range(6)] + [_leg("moved", s, s == 5) for s in range(5)]
            + [_leg("fixed", 9, False), _leg("changing", 0, True)]
            + [_leg("fixed", s, s < 2, policy="somq-zero") for s in range(4)]
            + [_leg("moved", s, s in (1, 3), policy="somq-zero") for s in range(4)]
            + [_leg("moved", s, True, bias=0.02) for s in range(3)])  # another bias: no fixed legs to pair with
    rows = {r["policy"]: r for r in moved_rows(legs)}
    assert len(moved_rows(legs)) == 2
    somq = rows["somq"]
    assert (somq["n"], somq["fixed"], somq["moved"], somq["gained"], somq["lost"]) == (5, 5, 0, 0, 5)  # seed 5, 9 unpaired
    assert somq["p"] == pytest.approx(2 / 32)
    zero = rows["somq-zero"]
    assert (zero["n"], zero["fixed"], zero["moved"], zero["gained"], zero["lost"]) == (4, 2, 2, 1, 1)
    assert zero["p"] == 1.0
    line = moved_lines([somq])[0]
    assert "somq: 5/5 learned for the goal, 0/5 learned for another (+0 -5, sign test p = 0.062)" in line


def test_the_direction_walk_holds_a_random_direction_and_ignores_the_goal():
    def run(gx, gy, seed=3, steps=70):
        walk = DirectionWalk(seed)
        out = []
        for i in range(steps):
            near = i == 40  # one obstacle: the avoidance drives, then a new direction
            out.append(walk.act(Percept(0.0, 0.0, 0.0, gx, gy, near, -5 if near else 5, 5, "test")))
        return out

    a, b = run(0.2, 0.0), run(-0.3, 0.25)
    assert [(r.left, r.right) for r in a] == [(r.left, r.right) for r in b]  # the goal plays no part
    walk = DirectionWalk(3)
    chosen, draws = [], []
    pose = (0.05, -0.02, 0.7)
    for _ in range(3 * SOMQ.hold_steps):
        draws.append(walk._left == 0)
        res = walk.act(Percept(*pose, 0.2, 0.0, False, 5, 5, "test"))
        chosen.append(walk._direction)
        # the wheels follow the drawn direction as somq's test steers along it (an error in the aim fails this)
        want = tuple(max(-10, min(10, int(round(10 * v)))) for v in along(SOMQ, walk._direction, *pose, test=True))
        assert (res.left, res.right) == want
    assert [i for i, d in enumerate(draws) if d] == [0, SOMQ.hold_steps, 2 * SOMQ.hold_steps]  # a draw each hold
    assert len(set(chosen[:SOMQ.hold_steps])) == 1  # one direction held for hold_steps steps
    assert len(set(chosen)) > 1  # seed 3 draws different ones
    assert a[40].avoiding and (a[40].left, a[40].right) == (-5, 5)
    # a positive control: the reactive baseline does steer by the goal
    r1 = Reactive().act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, False, 5, 5, "test"))
    r2 = Reactive().act(Percept(0.0, 0.0, 0.0, -0.3, 0.25, False, 5, 5, "test"))
    assert (r1.left, r1.right) != (r2.left, r2.right)


def test_the_direction_walk_draws_a_new_direction_after_an_avoidance_stretch():
    walk = DirectionWalk(0)
    free = Percept(0.0, 0.0, 0.0, 0.2, 0.0, False, 5, 5, "test")
    walk.act(free)
    assert walk._left == SOMQ.hold_steps - 1
    walk.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, True, -5, 5, "test"))
    for _ in range(SOMQ.avoid_hold):  # the avoidance's hold
        assert walk.act(free).avoiding
    walk.act(free)
    assert walk._left == SOMQ.hold_steps - 1  # drawn again when the avoidance handed back control


def test_cli_moved_goal_prints_the_pairs_and_writes_them_to_json(tmp_path):
    import json

    from click.testing import CliRunner
    out = tmp_path / "b.json"
    res = CliRunner().invoke(bench.command, ["--arenas", "paper", "--configs", "somq", "--seeds", "1", "--learn-steps",
                                             "30", "--test-steps", "20", "--no-baselines", "--no-changing-goals",
                                             "--no-goal-dependence", "--no-curves", "--no-progress", "--moved-goal",
                                             "--jobs", "1", "--json", str(out)])
    assert res.exit_code == 0, res.output
    assert "learning goal moved (paper, bias 1%): somq: " in res.output
    data = json.loads(out.read_text())
    assert [(r["arena"], r["policy"], r["n"]) for r in data["moved"]] == [("paper", "somq", 1)]
    assert {r["protocol"] for r in data["records"]} == {"fixed", "moved"}
    assert data["settings"]["moved_goal"] is True


@pytest.mark.parametrize("extra", [["--curve"], ["--learn-steps", "0"]])
def test_cli_moved_goal_without_learning_is_a_usage_error(extra):
    from click.testing import CliRunner
    res = CliRunner().invoke(bench.command, ["--moved-goal", "--no-progress", *extra])
    assert res.exit_code == 2 and "--moved-goal" in res.output
