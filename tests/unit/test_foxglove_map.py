"""The key -> standard Foxglove message mapping shared by the bridge and the recorder."""

from __future__ import annotations

from khepera.protocol import Goal, Odometry, SimPose, to_dict
from khepera.sim.arena import load_arena
from khepera.services.robot.constants import IR_TABLE
from khepera.tools.record.foxglove import FoxgloveMapper, _ir_distance, schema_of
from khepera.tools.view.model import ir_table
from tests.foxglove_ws import protobuf_fields


def _pb(msg, *path):
    """Repeated field values along ``path`` of a message's protobuf encoding (first item at each level)."""
    data = msg.encode()
    for number in path[:-1]:
        data = protobuf_fields(data)[number][0]
    return protobuf_fields(data).get(path[-1], [])


def _names(pairs):
    return [(t.rsplit("/", 1)[-1], schema_of(m)[0]) for t, m in pairs]


def test_ground_truth_drives_base_link_once_seen():
    m = FoxgloveMapper(load_arena("paper"))
    odom = to_dict(Odometry(x=0.1, y=0.0, theta=0.0, v=0.0, omega=0.0))
    before = m.map("khepera/k1/odometry", odom, 10**9)
    assert _names(before) == [("tf", "foxglove.FrameTransforms"), ("odometry", "foxglove.PoseInFrame")]
    assert len(_pb(before[0][1], 1)) == 2  # arena -> odom, odom -> base_link
    truth = m.map("khepera/k1/sim/pose", to_dict(SimPose(x=0.1, y=0.1, theta=1.0, collided=False)), 2 * 10**9)
    assert _names(truth) == [("tf", "foxglove.FrameTransforms"), ("truth", "foxglove.PoseInFrame")]
    assert len(_pb(m.map("khepera/k1/odometry", odom, 3 * 10**9)[0][1], 1)) == 1  # only arena -> odom now
    assert all(t.startswith("khepera/k1/viz/") for t, _ in before + truth)


def test_goal_brings_the_arena_and_a_cancelled_goal_is_deleted():
    m = FoxgloveMapper(load_arena("paper"))
    goal = to_dict(Goal(id=0, x=0.2, y=0.2, tolerance=0.03, status="active"))
    assert [n for n, _ in _names(m.map("khepera/k1/goal", goal, 1))] == ["tf", "goal", "arena"]
    cancelled = m.map("khepera/k1/goal", {**goal, "status": "cancelled"}, 1)[1][1]
    assert len(_pb(cancelled, 1)) == 1 and not _pb(cancelled, 2)
    assert [n for n, _ in _names(FoxgloveMapper().map("khepera/k1/goal", goal, 1))] == ["tf", "goal"]


def test_ir_map_and_unmapped_keys():
    m = FoxgloveMapper()
    ir = m.map("khepera/k1/sensors/proximity", {"values": [0, 100, 200, 300, 400, 500, 1023, 5]}, 1)
    assert _names(ir) == [("ir", "foxglove.SceneUpdate")] and len(_pb(ir[0][1], 2, 11, 5)) == 16
    lm = {"x": [0.0, 0.1], "y": [0.0, 0.1], "q": [0.1, 0.9], "link_from": [0], "link_to": [1], "route": [0, 1]}
    scene = m.map("khepera/k1/learner/map", lm, 1)[0][1]
    assert len(_pb(scene, 2, 9)) == 2 and len(_pb(scene, 2, 11)) == 2  # neurons; links and route
    assert m.map("khepera/k1/cmd/wheels", {}, 1) == [] and m.map("not/a/khepera/key", {}, 1) == []


def test_ir_distance_follows_the_calibration_table():
    table = ir_table()
    assert _ir_distance(1023, table) == 0.008 and _ir_distance(0, table) is None
    assert 0.02 < _ir_distance(300, table) < 0.03
    assert [_ir_distance(int(v), table) for v, _ in IR_TABLE] == [d / 1000 for _, d in IR_TABLE]


def test_the_shipped_layout_is_the_generated_one_and_names_mapped_topics():
    import json
    from pathlib import Path

    from khepera.tools.view.foxglove_layout import render

    committed = (Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "khepera.json").read_text()
    assert committed == render(), "stale: python -m khepera.tools.view.foxglove_layout docs/foxglove/khepera.json"
    data = json.loads(committed)
    mapped = {t.rsplit("/", 1)[-1] for t in data["configById"]["3D!arena"]["topics"]}
    assert mapped <= {"arena", "goal", "ir", "map", "truth", "odometry"}

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(data["layout"])) == sorted(data["configById"])  # every panel placed once


def test_ranks_share_ties():
    from khepera.tools.record.foxglove import _ranks

    assert _ranks([0.5, 0.0, 0.5, 1.0]) == [1, 0, 1, 3] and _ranks([]) == []
