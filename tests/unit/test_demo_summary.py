"""``khepera demo``'s summary: the test judged on ground truth and where the robot stopped itself."""

from khepera import protocol as P
from khepera.sim.arena import load_arena
from khepera.tools.cli.demo import Watch, print_summary, summarise


def _watch(end, odometry_reached: bool) -> Watch:
    """A test phase that drives from the start toward ``end`` in 10 poses, then the goal manager's episode."""
    arena = load_arena("open")
    (x0, y0, _), (x1, y1) = arena.start, end
    w = Watch(phase="test")
    for i in range(11):
        t = i / 10
        w.on_pose(P.SimPose(stamp=0.1 * i, x=x0 + t * (x1 - x0), y=y0 + t * (y1 - y0), theta=0.0, collided=False), "")
    w.episodes.append(P.Episode(goal_id=0, phase="test", success=odometry_reached, steps=10, path_length=0.3,
                                collisions=0))
    return w


def test_the_summary_says_whether_the_robot_stopped_itself_inside_the_circle(capsys):
    arena = load_arena("open")
    gx, gy = arena.goal
    inside = summarise(_watch((gx - 0.01, gy), True), arena, arena.goal_tolerance)
    assert inside["reached"] and inside["stopped_inside"]
    beyond = summarise(_watch((gx + 0.05, gy + 0.05), True), arena, arena.goal_tolerance)  # passes through, stops beyond
    assert beyond["reached"] and not beyond["stopped_inside"]
    never = summarise(_watch((gx - 0.01, gy), False), arena, arena.goal_tolerance)  # inside, but the odometry disagrees
    assert never["reached"] and not never["stopped_inside"]
    print_summary(beyond, "open", "graph")
    assert "outside the 3-cm circle" in capsys.readouterr().out
    print_summary(never, "open", "graph")
    assert "did not stop itself" in capsys.readouterr().out


def test_the_summary_spl_takes_l_star_to_the_tolerance_circle_as_the_bench_does(capsys):
    from khepera.services.robot.constants import BODY_RADIUS
    from khepera.tools.bench.planner import path_length, shortest_path, until_circle

    arena = load_arena("open")
    gx, gy = arena.goal
    route = shortest_path(arena, arena.start, arena.goal, BODY_RADIUS)
    s = summarise(_watch((gx, gy), True), arena, arena.goal_tolerance)  # a straight run onto the goal's centre
    to_circle = path_length(until_circle(route, arena.goal, arena.goal_tolerance))
    assert s["lstar_m"] == round(to_circle, 4)
    assert s["shortest_path_m"] == round(path_length(route), 4)
    # the control: the route to the centre is one tolerance longer on this open arena, so SPL against it
    # would be higher than the bench's
    assert s["shortest_path_m"] - s["lstar_m"] > 0.9 * arena.goal_tolerance
    assert s["spl"] == round(s["lstar_m"] / max(s["lstar_m"], s["path_length_m"]), 3)
    assert s["spl"] < round(s["shortest_path_m"] / max(s["shortest_path_m"], s["path_length_m"]), 3)
    print_summary(s, "open", "graph")
    assert f"shortest possible {s['lstar_m'] * 100:.1f} cm to the circle" in capsys.readouterr().out
