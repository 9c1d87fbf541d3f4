"""``khepera bridge`` speaks the Foxglove WebSocket protocol: standard schemas for poses, scenes for the rest.

Control, in the same run: a bridge for a robot nobody publishes on advertises no pose channel, so the pose
checks can fail.
"""

from __future__ import annotations

import asyncio
import json
import math

import pytest

from khepera.services.node.zconfig import free_port
from khepera.tools.cli.up import wait_for_port
from tests.foxglove_ws import collect, pose_in_frame
from tests.integration.conftest import Proc

pytestmark = pytest.mark.integration
STACK = ("sim --arena paper", "odometry", "obstacles", "goals --arena paper", "learner")
STANDARD = {"viz/truth": "foxglove.PoseInFrame", "viz/odometry": "foxglove.PoseInFrame",
            "viz/tf": "foxglove.FrameTransforms", "viz/ir": "foxglove.SceneUpdate", "viz/goal": "foxglove.SceneUpdate",
            "viz/arena": "foxglove.SceneUpdate", "viz/map": "foxglove.SceneUpdate"}


def test_bridge_streams_standard_foxglove_schemas_and_moving_poses():
    router, ws, ghost = free_port(), free_port(), free_port()
    up = Proc(["up", *STACK, "--foxglove", "--ws", f"127.0.0.1:{ws}", "--router-port", str(router)])
    control = None
    try:
        assert wait_for_port("127.0.0.1", ws, 30.0), "the bridge did not open its port"
        want = {"khepera/k1/viz/truth", "khepera/k1/viz/odometry", "khepera/k1/odometry"}
        channels, got, ended = asyncio.run(collect(f"ws://127.0.0.1:{ws}", want, 60.0))
        control = Proc(["bridge", "--connect", f"tcp/127.0.0.1:{router}", "--robot", "ghost", "--ws",
                        f"127.0.0.1:{ghost}"])
        assert wait_for_port("127.0.0.1", ghost, 30.0)
        ghost_channels, _, _ = asyncio.run(collect(f"ws://127.0.0.1:{ghost}", set(), 3.0))
    finally:
        if control:
            control.stop()
        out = up.stop()
    for suffix, schema in STANDARD.items():
        ch = channels.get(f"khepera/k1/{suffix}")
        assert ch and ch["schemaName"] == schema and ch["encoding"] == "protobuf", (suffix, ch)
    odom = channels["khepera/k1/odometry"]
    assert odom["encoding"] == "json" and odom["schemaEncoding"] == "jsonschema"
    assert json.loads(odom["schema"])["title"] == "khepera.Odometry/1"
    counts = {t: len(v) for t, v in got.items()}
    if min(counts.values()) < 20:
        print(ended, counts, out[-3000:], sep="\n")
    assert min(counts.values()) >= 20, counts
    truth = [pose_in_frame(b) for b in got["khepera/k1/viz/truth"]]
    assert {f for f, _, _ in truth} == {"arena"}
    assert math.dist(truth[0][1:], truth[-1][1:]) > 0.005, f"the pose did not move: {truth[0]} .. {truth[-1]}"
    assert {pose_in_frame(b)[0] for b in got["khepera/k1/viz/odometry"]} == {"odom"}
    assert "x" in json.loads(got["khepera/k1/odometry"][0])
    assert not any("/viz/" in t for t in ghost_channels), sorted(ghost_channels)
    assert "Traceback" not in out, out
