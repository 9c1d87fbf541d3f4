"""The bridge's pure part: one channel per topic, fast keys throttled per key, goals and maps always sent."""

from __future__ import annotations

import foxglove

from khepera.protocol import Goal, Odometry
from khepera.tools.cli.bridge_cmd import Bridge
from khepera.tools.record.foxglove import FoxgloveMapper


def _run(max_rate: float) -> Bridge:
    clock = iter(range(0, 10**9, 10**7))  # 100 messages over 1 s
    bridge = Bridge(foxglove.Context(), FoxgloveMapper(), max_rate, clock=lambda: next(clock))
    for i in range(50):
        bridge.on_message(Odometry, Odometry(stamp=i, seq=i, x=0.0, y=0.0, theta=0.0, v=0.0, omega=0.0),
                          "khepera/k1/odometry")
        bridge.on_message(Goal, Goal(stamp=i, seq=i, id=0, x=0.1, y=0.0, tolerance=0.03, status="active"),
                          "khepera/k1/goal")
    return bridge


def test_fast_keys_are_throttled_and_goals_are_not():
    assert _run(10.0).sent == 10 + 50  # odometry at 10 Hz over 1 s; every goal
    assert _run(0.0).sent == 100  # the control: no limit


def test_one_channel_per_topic():
    topics = sorted(_run(0.0)._channels)
    assert topics == ["khepera/k1/goal", "khepera/k1/odometry", "khepera/k1/viz/goal", "khepera/k1/viz/odometry",
                      "khepera/k1/viz/tf"]
