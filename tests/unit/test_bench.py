"""Bench: the metrics of small runs through the in-process stack, the statistics, curves, goal dependence, the CLI."""

import io
import json
import math
from dataclasses import replace

import pytest
from click.testing import CliRunner

from khepera.tools.bench import bench
from khepera.services.somq.policy import Percept

from khepera.tools.bench import stats as bench_stats
from khepera.tools.bench.episode import Conditions
from khepera.tools.bench.runs import Task, run_task

PLAIN = Conditions(wheel_bias=0.0, wall_lines=False)  # exact wheels, plain dead reckoning


def test_wilson_known_values():
    assert bench_stats.wilson(10, 10) == pytest.approx((10 / (10 + 1.959963984540054 ** 2), 1.0))
    lo, hi = bench_stats.wilson(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    lo, hi = bench_stats.wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    assert bench_stats.wilson(0, 0) == (0.0, 1.0)


def test_mean_ci_uses_student_t_for_small_samples():
    m, h = bench_stats.mean_ci([1.0, 2.0, 3.0])
    assert m == 2.0 and h == pytest.approx(4.303 / math.sqrt(3))  # t(0.975, 2 df); sd = 1
    assert bench_stats.mean_ci([0.0, 2.0])[1] == pytest.approx(12.706 * math.sqrt(2) / math.sqrt(2))
    assert bench_stats.t95(35) == 2.042 and bench_stats.t95(5000) == bench_stats.Z95
    assert math.isnan(bench_stats.mean_ci([])[0]) and math.isnan(bench_stats.mean_ci([1.0])[1])


def test_two_seed_run_returns_the_metrics(tmp_path):
    result = bench.bench(["open"], ["paper", "graph", "graph@0"], seeds=2, learn_steps=60, test_steps=40,
                         jobs=1, progress=False, goal_dependence=False)
    rows = {(r["protocol"], r["policy"]): r for r in result["rows"]}
    for policy in ("paper", "graph", "graph@0", "random", "avoid", "reactive", "tabq", "planner"):
        row = rows[("fixed", policy)]
        assert row["n"] == 2 and 0.0 <= row["success"] <= 1.0 and row["wheel_bias"] == 0.01
        lo, hi = row["success_ci"]
        assert 0.0 <= lo <= row["success"] <= hi <= 1.0
        for key in ("steps", "spl", "path_ratio", "contacts", "takeovers"):
            assert len(row[key]) == 2
        # fair L*: the straight line to the 3 cm tolerance circle, not to the goal's centre
        assert row["lstar"] == pytest.approx(math.dist((0.04, 0.04), (0.26, 0.26)) - 0.03, rel=1e-6)
    for policy in ("graph", "reactive", "tabq", "planner"):
        assert ("changing", policy) in rows
    learned = {r["policy"]: r["learn_steps"] for r in result["records"] if r["protocol"] == "fixed"}
    assert learned["graph"] == 60 and learned["graph@0"] == 0 and learned["reactive"] == 0 and learned["tabq"] == 60
    for leg in result["records"]:
        assert set(leg) >= {"success", "steps", "path_length", "lstar", "lstar_centre", "spl", "contacts", "goal"}
        assert 0.0 <= leg["spl"] <= 1.0 and leg["steps"] <= 40
        assert leg["success"] or leg["spl"] == 0.0
        assert leg["lstar_centre"] == pytest.approx(leg["lstar"] + 0.03)
    assert "reactive" in bench_stats.table(result["rows"])
    from khepera.tools.bench.plot import plot_bench
    paths = plot_bench(result, tmp_path / "plots")
    assert sorted(p.rsplit("/", 1)[-1] for p in paths) == ["bench_changing.png", "bench_fixed.png"]


def test_the_trap_arenas_hold_the_reactive_baseline_and_not_the_planner():
    """Four seeds per trap, no wheel bias: reactive (go-to-goal + avoidance) reaches the goal at most once, the
    planner's path follower always (with bias, its open-loop following drifts: the bench reports that)."""
    for arena in ("u_trap", "long_wall", "zigzag"):
        exact = Conditions(wheel_bias=0.0)
        reached = {p: sum(run_task(Task("fixed", arena, p, s, 0, 300, conditions=exact))[0]["success"]
                          for s in range(4)) for p in ("reactive", "planner")}
        assert reached["reactive"] <= 1 and reached["planner"] == 4, (arena, reached)


def test_maze_held_out_goals_are_not_its_fixed_goal():
    from khepera.tools.bench.runs import arena_of, held_out_goals
    maze = arena_of("maze")
    assert len(held_out_goals(maze)) >= 4 and tuple(maze.goal) not in held_out_goals(maze)


def test_held_out_goals_are_never_learning_goals():
    import numpy as np
    from khepera.tools.bench.runs import arena_of, goal_sampler, held_out_goals
    a = arena_of("wall")
    held = held_out_goals(a)
    draw = goal_sampler(a, np.random.default_rng(0), held, a.goal_tolerance)
    for _ in range(200):
        g = draw(None)
        assert all(math.dist(g, h) > 2 * a.goal_tolerance for h in held)
        assert a.is_free(*g, 0.035)


def test_wheel_bias_draws_the_configured_spread():
    from khepera.tools.bench.runs import build_stack
    scales = {b: [build_stack(Task("fixed", "open", "reactive", s, 0, 1,
                                   conditions=Conditions(wheel_bias=b))).sim.world.wheel_scale
                  for s in range(40)] for b in (0.0, 0.02)}
    assert all(list(s) == [1.0, 1.0] for s in scales[0.0])
    spread = math.sqrt(sum((v - 1.0) ** 2 for s in scales[0.02] for v in s) / 80)
    assert 0.014 < spread < 0.026  # SD 2 %, 80 draws


def test_the_records_report_the_odometry_drift_that_the_wheel_bias_causes():
    """The odometry error at the end of learning grows with the wheel bias (same seeds and policy, bias 0 as the
    control), and the test leg's error is measured from the reset at the start, so it is the smaller one."""
    def drift(bias):
        records = [run_task(Task("fixed", "open", "avoid", s, 0, 300,
                                 conditions=replace(PLAIN, wheel_bias=bias)))[0] for s in range(4)]
        return [r["odometry_error"] for r in records]

    exact, biased = drift(0.0), drift(0.03)
    assert max(exact) < 0.01  # slip only: millimetres over 300 steps
    assert sorted(biased)[2] > 3 * sorted(exact)[2] and max(biased) > 0.01
    from khepera.tools.bench.runs import build_stack
    from khepera.tools.bench.episode import run_learning, run_test
    stack = build_stack(Task("fixed", "open", "reactive", 1, 400, 20, conditions=replace(PLAIN, wheel_bias=0.03)))
    info = run_learning(stack, 400)
    leg = run_test(stack, stack.arena.goal, 20)
    assert info["learn_odometry_error"] > leg.odometry_error and info["learn_heading_error"] >= 0.0


def test_a_leg_reports_the_robots_own_stop_apart_from_the_truth_entering_the_circle():
    """The bench's rule (success: the true centre enters the circle) and the robot's own stop (stopped: the
    odometry said "reached", the learner halted, and the robot came to rest inside) agree with exact wheels; with
    wheels that travel 20 % more than counted the robot passes through the circle before its odometry says so
    and stops beyond it, and with 20 % less it stops short (the positive controls). Each fork leaves the stack
    where the first rule ended the leg."""
    import numpy as np
    from khepera.tools.bench.runs import build_stack
    from khepera.tools.bench.episode import run_test

    def leg(scale):
        stack = build_stack(Task("fixed", "open", "reactive", 1, 0, 300, conditions=PLAIN))
        stack.sim.world.wheel_scale = np.array([scale, scale])
        out = run_test(stack, stack.arena.goal, 300)
        return out, stack

    exact, stack = leg(1.0)
    assert exact.success and exact.stopped and abs(exact.stop_steps - exact.steps) <= 2
    assert stack.steps == exact.steps and stack.path_length == exact.path_length  # the stack is at the first rule's end
    far, stack = leg(1.2)
    assert far.success and not far.stopped and far.stop_steps > far.steps
    assert stack.steps == far.steps and stack.path_length == far.path_length
    short, stack = leg(0.8)
    assert not short.stopped and 0 < short.stop_steps < 300 and short.stop_path_length < exact.stop_path_length
    assert stack.steps == short.steps == 300  # the first rule's run went on after the odometry said "reached"
    record = run_task(Task("fixed", "open", "reactive", 1, 0, 300, conditions=PLAIN))[0]
    assert record["stopped"] and record["stop_steps"] > 0 and 0.0 < record["stop_spl"] <= 1.0
    row = bench_stats.row_of([record, {**record, "stopped": False, "stop_spl": 0.0}])
    assert row["stopped_successes"] == 1 and row["stopped"] == 0.5 and row["stopped_ci"] == bench_stats.wilson(1, 2)
    assert "stopped" in bench_stats.table([{"protocol": "fixed", "arena": "open", "policy": "reactive", **row}])
    unmeasured = {k: v for k, v in record.items() if k not in ("stopped", "stop_steps", "stop_spl")}
    old = bench_stats.row_of([unmeasured])  # a record made before the robot's own stop was measured
    assert old["successes"] == 1 and math.isnan(old["stopped"]) and bench_stats._rate(old, "stopped") == "-"


def test_held_out_legs_are_judged_by_the_fixed_goals_rule_whatever_the_robot_stops_at():
    """Changing goals, two held-out goals on one stack: each leg's success, steps and path are those of a run that
    never lets the robot stop itself (the goal manager keeping the goal active) and ends when the truth enters the
    circle, the second leg going on from where that rule ended the first. The control: in the first leg the
    odometry says "reached" a step before the truth enters, so a robot that stopped itself would have failed
    there (stopped False), and a rule that let it would differ."""
    from dataclasses import replace
    from khepera.tools.bench.runs import arena_of, build_stack, test_goals_of
    from khepera.tools.bench.episode import run_test

    task = Task("changing", "wall", "reactive", 0, 0, 300)
    goals = test_goals_of(task, arena_of("wall"))
    stack = build_stack(task, goals)
    legs = [run_test(stack, g, 300) for g in goals]
    expected = build_stack(task, goals)
    for g, leg in zip(goals, legs):
        expected.start_test(g)
        expected.goals.config = replace(expected.goals.config, at_goal="continue")
        while expected.steps < 300 and not expected.at(g, 0.03) and expected.step():
            pass
        assert (leg.success, leg.steps, leg.path_length) == (expected.at(g, 0.03), expected.steps,
                                                              expected.path_length)
    first = legs[0]
    assert first.success and 0 < first.stop_steps < first.steps and not first.stopped


@pytest.mark.parametrize("arena, policy, scale", [("open", "reactive", 0.8), ("paper", "somq", 0.8)])
def test_the_robots_own_stop_parted_at_its_step_is_the_one_run_again_from_the_start(monkeypatch, arena, policy,
                                                                                     scale):
    """The second run of a leg goes on from a copy taken at the start of the step in which the odometry said
    "reached" (PARTING_MARGIN); with no such copy (a margin below any distance) it runs the leg again from the
    leg's start. Both give the same leg, field for field; the control: the parted run simulates fewer steps."""
    import numpy as np
    from khepera.tools.bench import episode
    from khepera.tools.bench.runs import build_stack

    steps = {"n": 0}
    step = episode.Stack.step

    def counted(self):
        steps["n"] += 1
        return step(self)

    monkeypatch.setattr(episode.Stack, "step", counted)

    def leg(margin):
        monkeypatch.setattr(episode, "PARTING_MARGIN", margin)
        stack = build_stack(Task("fixed", arena, policy, 1, 300 if policy == "somq" else 0, 300, conditions=PLAIN))
        stack.sim.world.wheel_scale = np.array([scale, scale])
        episode.run_learning(stack, 300 if policy == "somq" else 0)
        steps["n"] = 0
        out = episode.run_test(stack, stack.arena.goal, 300)
        return out, steps["n"]

    parted, fewer = leg(episode.PARTING_MARGIN)
    again, more = leg(-math.inf)
    assert parted.stop_steps > 0  # the odometry said "reached": there was a second run
    assert {**parted.__dict__, "trace": None} == {**again.__dict__, "trace": None}
    assert fewer < more


def test_the_stop_tolerance_moves_only_the_robots_own_stop():
    """A tighter stop tolerance is what the goal manager is asked for, and the robot then stops itself later and
    nearer the goal; the first rule's run (success, its steps and path) is the same (the control: the default)."""
    from khepera.tools.bench.runs import build_stack
    from khepera.tools.bench.episode import run_test

    def leg(stop):
        stack = build_stack(Task("fixed", "open", "reactive", 1, 0, 300,
                                 conditions=replace(PLAIN, stop_tolerance=stop)))
        return run_test(stack, stack.arena.goal, 300), stack

    wide, _ = leg(0.0)
    tight, stack = leg(0.015)
    assert stack.goals.goal.tolerance == 0.015 and stack.stop_tolerance == 0.015
    assert (tight.success, tight.steps, tight.path_length) == (wide.success, wide.steps, wide.path_length)
    assert tight.stopped and tight.stop_steps > wide.stop_steps and tight.stop_path_length > wide.stop_path_length


def test_the_odometry_error_compares_the_pose_of_the_stamp_the_odometry_integrated():
    """A step ends when the sim has published its pose, before the odometry has its encoders: the error is taken
    against the previous true pose. Exact wheels: millirad; against the newest pose (the control) a turning robot
    is a whole step ahead."""
    from khepera.services.odometry import pose_error
    from khepera.tools.bench.runs import build_stack
    from khepera.tools.bench.episode import to_frame
    stack = build_stack(Task("fixed", "open", "random", 2, 0, 60, conditions=PLAIN))
    stack.settle()
    errors, ahead = [], []
    for _ in range(60):
        stack.step()
        errors.append(stack.odometry_error()[1])
        i, p = stack.odometry.integrator, stack.pose
        ahead.append(pose_error((i.x, i.y, i.theta), (*to_frame(stack.start, (p.x, p.y)), p.theta - stack.start[2]))[1])
    assert max(errors) < 0.02
    assert max(ahead) > 0.05


def test_the_wall_lines_take_out_most_of_the_heading_drift():
    """The same wandering runs (seeds, bias 1.5 %) with and without the odometry's wall-line corrections: with them
    the heading error after 600 steps is smaller in most runs, and its median less than half."""
    from khepera.tools.bench.runs import build_stack
    from khepera.tools.bench.episode import run_learning

    def heading_errors(wall_lines):
        conditions = Conditions(wheel_bias=0.015, wall_lines=wall_lines)
        return [run_learning(build_stack(Task("fixed", "wall", "avoid", s, 600, 20, conditions=conditions)),
                             600)["learn_heading_error"] for s in range(8)]

    plain, corrected = heading_errors(False), heading_errors(True)
    assert sum(c < p for c, p in zip(corrected, plain)) >= 6
    assert sorted(corrected)[4] < 0.5 * sorted(plain)[4]


def test_a_curve_point_is_the_run_learned_that_long():
    """Learning once and testing copies gives what separate runs of each budget give."""
    from khepera.tools.bench.curve import CurveTask, curve_rows, run_curve_task
    points = run_curve_task(CurveTask("open", "graph", 1, (0, 40, 80), 60, Conditions(wheel_bias=0.01)))
    assert [p["learn_steps"] for p in points] == [0, 40, 80]
    for p in points:
        alone = run_task(Task("fixed", "open", "graph", 1, p["learn_steps"], 60))[0]
        assert (p["success"], p["steps"], p["path_length"]) == (alone["success"], alone["steps"], alone["path_length"])
    rows = curve_rows(points)
    assert [r["learn_steps"] for r in rows] == [0, 40, 80] and all(r["n"] == 1 for r in rows)


def test_a_bench_with_curves_takes_its_fixed_goal_runs_from_the_curves_points():
    """The curve's point at the bench's budget is the bench's fixed-goal run: made once, the same legs."""
    kw = dict(seeds=1, learn_steps=40, test_steps=30, baselines=False, changing_goals=False, goal_dependence=False,
              jobs=1, progress=False)
    alone = bench.bench(["paper"], ["graph"], **kw)
    both = bench.bench(["paper"], ["graph"], curves=True, curve_budgets=(0, 40), **kw)
    apart = bench.bench(["paper"], ["graph"], curves=True, curve_budgets=(0, 30), **kw)  # 40 is no point of that curve
    assert "curve" not in alone and both["shared"] == 1 and apart["shared"] == 0
    assert both["records"] == alone["records"] == apart["records"] and len(alone["records"]) == 1
    point = [r for r in both["curve"]["records"] if r["learn_steps"] == 40]
    assert [{**r, "protocol": "fixed"} for r in point] == alone["records"]
    assert alone["records"][0]["learn_takeovers"] > 0  # the learning phase's figures come with the point too
    assert [r["learn_steps"] for r in both["curve"]["rows"]] == [0, 40]


def test_goal_dependence_tells_a_goal_blind_learner_from_a_rewarded_one():
    from khepera.tools.bench.goals import GoalDepTask, goal_lines, run_goal_dependence
    graph = run_goal_dependence(GoalDepTask("paper", "graph", 0, 80, Conditions(wheel_bias=0.01)))[0]
    paper = run_goal_dependence(GoalDepTask("paper", "paper", 0, 80, Conditions(wheel_bias=0.01)))[0]
    assert not graph["differs"] and set(graph["mean_abs_difference"].values()) == {0.0}  # goal-blind exploration
    assert paper["differs"] and paper["mean_abs_difference"]["Wq"] > 0  # the reward uses the goal
    assert "differ in 0/1 seeds" in goal_lines([graph])[0]


def test_progress_without_a_terminal_prints_status_lines_in_runs():
    from khepera.tools.bench.progress import Progress
    out = io.StringIO()
    bar = Progress(3, "bench", stream=out, period=0.0)
    for _ in range(3):
        bar.update()
    bar.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 3 and lines[-1].startswith("bench: 3/3 runs")


def test_reactive_steers_at_the_goal_and_avoids_when_near():
    from khepera.tools.bench.baselines import Reactive
    r = Reactive()
    ahead = r.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, False, 5, 5, "test"))  # the vehicle cruises: nothing in sight
    assert ahead.left == ahead.right > 0 and not ahead.avoiding
    near = r.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, True, -5, 5, "test"))
    assert (near.left, near.right, near.avoiding) == (-5, 5, True)


def test_reactive_has_the_learners_early_avoidance_and_its_hold():
    """Not near, but the vehicle turns hard (|l - r| >= 4): the avoidance drives, then 4 more steps (graph's rule)."""
    from khepera.tools.bench.baselines import Reactive
    r = Reactive()
    turning = r.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, False, -2, 3, "test"))
    assert (turning.left, turning.right, turning.avoiding) == (-2, 3, True)
    held = [r.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, False, 4, 5, "test")).avoiding for _ in range(5)]
    assert held == [True, True, True, True, False]  # avoid_hold = 4, then steering again
    braking = r.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, False, 1, 1, "test"))  # l + r <= 2: braking
    assert braking.avoiding
    r.reset_episode()
    assert not r.act(Percept(0.0, 0.0, 0.0, 0.2, 0.0, False, 5, 5, "test")).avoiding  # a new episode: no hold


def test_path_pursuit_follows_the_route_nearest_the_goal():
    from khepera.tools.bench.baselines import PurePursuit
    pp = PurePursuit(routes=[[(0.0, 0.0), (0.2, 0.0)], [(0.0, 0.0), (0.0, 0.2)]])
    pp.act(Percept(0.0, 0.0, 0.0, 0.0, 0.21, False, 0, 0, "test"))
    assert pp.path[-1] == (0.0, 0.2)  # the route that ends nearest the goal asked for


def test_cli_json_bad_config_and_bad_bias():
    runner = CliRunner()
    out = runner.invoke(bench.command, ["--arenas", "open", "--configs", "paper", "--seeds", "1", "--learn-steps",
                                        "20", "--test-steps", "10", "--no-baselines", "--no-changing-goals",
                                        "--no-goal-dependence", "--wheel-bias", "0,2", "--jobs", "1", "--json", "-"])
    assert out.exit_code == 0, out.output
    data = json.loads(out.stdout)
    assert data["settings"]["seeds"] == 1 and data["settings"]["wheel_biases"] == [0.0, 0.02]
    assert [(r["policy"], r["wheel_bias"]) for r in data["rows"]] == [("paper", 0.0), ("paper", 0.02)]
    bad = runner.invoke(bench.command, ["--configs", "nope"])
    assert bad.exit_code == 2 and "unknown configuration" in bad.output
    bad = runner.invoke(bench.command, ["--wheel-bias", "one"])
    assert bad.exit_code == 2 and "percentages" in bad.output
    bad = runner.invoke(bench.command, ["--stop-tolerance", "0.0005"])
    assert bad.exit_code == 2 and "--stop-tolerance" in bad.output
    bad = runner.invoke(bench.command, ["--stop-tolerance", "-0.01"])
    assert bad.exit_code == 2


def test_cli_default_run_makes_the_curves_and_no_curves_leaves_them_out(tmp_path):
    args = ["--quick", "--arenas", "paper", "--configs", "graph", "--no-baselines",  # --quick: 2 seeds
            "--no-changing-goals", "--no-goal-dependence", "--jobs", "1", "--no-progress"]
    both = CliRunner().invoke(bench.command, [*args, "--json", str(tmp_path / "both.json"), "--plot", str(tmp_path)])
    assert both.exit_code == 0, both.output
    data = json.loads((tmp_path / "both.json").read_text())
    assert data["shared"] == 2 and [r["learn_steps"] for r in data["curve"]["rows"]] == [0, 100, 200]
    assert "learning curves" in both.stdout and (tmp_path / "bench_curve.png").stat().st_size > 0
    alone = CliRunner().invoke(bench.command, [*args, "--no-curves", "--json", "-"])
    assert alone.exit_code == 0, alone.output
    plain = json.loads(alone.stdout)
    by_seed = sorted(data["records"], key=lambda r: r["seed"])
    assert "curve" not in plain and sorted(plain["records"], key=lambda r: r["seed"]) == by_seed  # the same legs


def test_cli_curve_writes_table_json_and_png(tmp_path):
    out = CliRunner().invoke(bench.command, ["--curve", "--quick", "--arenas", "open", "--configs", "graph,tabq",
                                             "--seeds", "1", "--jobs", "1", "--no-progress", "--plot", str(tmp_path),
                                             "--json", str(tmp_path / "curve.json")])
    assert out.exit_code == 0, out.output
    data = json.loads((tmp_path / "curve.json").read_text())
    assert {(r["policy"], r["learn_steps"]) for r in data["rows"]} == {(p, n) for p in ("graph", "tabq")
                                                                       for n in (0, 100, 200)}
    assert (tmp_path / "bench_curve.png").stat().st_size > 0 and "100 steps" in out.stdout
    assert all(0.0 <= r["stopped"] <= 1.0 and len(r["stopped_ci"]) == 2 for r in data["rows"])
    from khepera.tools.bench.curve import plot_curve
    import matplotlib.image as mpimg
    three = mpimg.imread(plot_curve(data["rows"], str(tmp_path / "with.png")))  # success, SPL and stopped rows
    older = [{k: v for k, v in r.items() if not k.startswith("stop")} for r in data["rows"]]
    two = mpimg.imread(plot_curve(older, str(tmp_path / "without.png")))  # records from before the second rule
    assert three.shape[0] > 1.3 * two.shape[0]


def test_the_first_test_step_sees_the_start_pose_not_the_last_learning_pose(monkeypatch):
    from khepera.services.somq.td import SomQTD
    from khepera.tools.bench.runs import build_stack
    from khepera.tools.bench.episode import run_learning, run_test

    seen = []
    act = SomQTD.act
    monkeypatch.setattr(SomQTD, "act", lambda self, p: (seen.append(p), act(self, p))[1])
    stack = build_stack(Task("fixed", "wall", "somq", 0, 200, 5, None))
    run_learning(stack, 200)
    last_learn = next(p for p in reversed(seen) if p.phase == "learn")
    assert (last_learn.x, last_learn.y) != (0.0, 0.0)  # control: learning ended away from the start
    run_test(stack, stack.arena.goal, 5)
    first_test = next(p for p in seen if p.phase == "test")
    assert (first_test.x, first_test.y, first_test.theta) == (0.0, 0.0, 0.0)  # odometry origin: the start
