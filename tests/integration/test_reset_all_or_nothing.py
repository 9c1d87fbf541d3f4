"""``srv/reset`` is all or nothing: a pose the sim refuses leaves the odometry's origin alone too."""

from __future__ import annotations

import json
import time

import pytest

from khepera import protocol as P
from khepera.services.node.runtime import Bus
from tests.integration.conftest import Proc, wait_until

pytestmark = pytest.mark.integration


class Seen:
    def __init__(self, bus: Bus):
        self.poses: list[P.SimPose] = []
        self.stats: dict[str, tuple[float, dict]] = {}
        bus.subscribe(P.SimPose, lambda m, k: self.poses.append(m))
        bus.subscribe(P.Stats, lambda m, k: self.stats.__setitem__(m.service, (time.monotonic(), m.counters)))

    def origin_resets(self, since: float) -> int | None:
        """The odometry's reset count in a stats message that arrived after ``since``."""
        assert wait_until(lambda: self.stats.get("odometry", (0,))[0] > since, 5.0), "no odometry stats"
        return self.stats["odometry"][1]["origin_resets"]


def _call(router: str, fields: dict) -> tuple[int, list[dict]]:
    code, out = Proc(["call", "reset", json.dumps(fields), "--connect", router]).wait()
    # each reply is a line "<service> (<zid>): {json}"
    return code, [json.loads(line[line.index("{"):]) for line in out.splitlines() if "): {" in line]


@pytest.mark.parametrize("case", ["outside the arena", "in a wall", "a free pose (control)"])
def test_a_refused_reset_changes_nothing(case, spawn, router, zopts):
    spawn("sim", "--realtime", "--rate", "20", "--arena", "paper", "--no-noise")
    spawn("odometry")
    fields = {"outside the arena": {"use_pose": True, "x": 5, "y": 5},
              "in a wall": {"use_pose": True, "x": 0.15, "y": 0.15},
              "a free pose (control)": {"use_pose": True, "x": 0.25, "y": 0.04}}[case]
    with Bus(zopts) as bus:
        seen = Seen(bus)
        assert wait_until(lambda: {s for _, s in bus.alive_services(timeout=0.5)} >= {"sim", "odometry"}
                          and seen.poses, 20.0)
        before_pose, before_resets = seen.poses[-1], seen.origin_resets(time.monotonic())
        code, replies = _call(router, fields)
        n = len(seen.poses)
        assert wait_until(lambda: len(seen.poses) > n, 5.0)
        pose, resets = seen.poses[-1], seen.origin_resets(time.monotonic())
    moved = abs(pose.x - before_pose.x) + abs(pose.y - before_pose.y)
    by = {r.get("service"): r for r in replies}
    if case.endswith("(control)"):
        assert code == 0 and set(by) == {"sim", "odometry"} and all(r["ok"] for r in replies), replies
        assert resets == before_resets + 1 and abs(pose.x - 0.25) < 1e-6, (resets, pose)
    else:
        assert code == 1 and set(by) == {"sim", "odometry"} and not any(r["ok"] for r in replies), replies
        assert "outside the arena" in by["sim"]["error"] and "not carried out" in by["odometry"]["error"]
        assert resets == before_resets and moved < 1e-9, (resets, moved)
