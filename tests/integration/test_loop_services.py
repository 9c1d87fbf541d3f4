"""sim + odometry + obstacles + goals as processes: odometry tracks the sim, walls are seen, goals reached."""

from __future__ import annotations

import math
import threading
import time

import pytest

from khepera import protocol as P
from khepera.services.node.runtime import Bus
from khepera.services.node.zconfig import ZenohOptions
from khepera.sim.arena import load_arena
from tests.integration.conftest import start_up, wait_until

pytestmark = pytest.mark.integration
STEPS = 110  # at 5 units (4 cm/s) and 0.1 s a step: 44 cm, from the start corner into the opposite one


def test_odometry_obstacles_and_goals_on_the_sim():
    up, endpoint = start_up("sim --arena open --seed 3", "odometry", "obstacles", "goals --arena open --at-goal stop")
    seen: dict[str, list] = {"odo": [], "pose": [], "obst": [], "ep": [], "goal": []}
    stepped = threading.Event()
    try:
        with Bus(ZenohOptions(connect=(endpoint,))) as bus:
            assert wait_until(lambda: len(bus.alive_services(timeout=0.5)) == 4, 20.0)
            bus.subscribe(P.Odometry, lambda m, k: (seen["odo"].append(m), stepped.set()))
            bus.subscribe(P.SimPose, lambda m, k: seen["pose"].append(m))
            bus.subscribe(P.Obstacle, lambda m, k: seen["obst"].append(m))
            bus.subscribe(P.Episode, lambda m, k: seen["ep"].append(m))
            bus.subscribe(P.Goal, lambda m, k: seen["goal"].append(m))
            assert wait_until(lambda: seen["odo"], 10.0)  # the sim's idle step: odometry has its origin
            for _ in range(STEPS):
                stepped.clear()
                bus.publish(P.WheelCommand(stamp=time.time(), left=5, right=5, source="test"))
                assert stepped.wait(5.0), "no odometry after a wheel command"
            wait_until(lambda: any(e.success for e in seen["ep"]) and seen["goal"] and seen["goal"][-1].status == "reached",
                       5.0, 0.05)  # the goal manager's verdict on the last step
            # on a loaded machine the obstacle detector may lag the odometry: wait until it has seen the last step
            assert wait_until(lambda: seen["obst"] and seen["obst"][-1].stamp >= seen["odo"][-1].stamp, 30.0), \
                f"obstacles stopped at t={seen['obst'][-1].stamp if seen['obst'] else None}, odometry at {seen['odo'][-1].stamp}"
    finally:
        up.stop()
    arena = load_arena("open")
    x0, y0, th0 = arena.start
    truth = {p.stamp: p for p in seen["pose"]}
    errors, free = [], []  # odometry error; and while no wall was touched yet (blocked wheels slip)
    for o in seen["odo"]:
        p = truth.get(o.stamp)
        if p is not None:
            ax, ay = x0 + math.cos(th0) * o.x - math.sin(th0) * o.y, y0 + math.sin(th0) * o.x + math.cos(th0) * o.y
            errors.append(math.hypot(ax - p.x, ay - p.y))
            if p.collisions == 0:
                free.append(errors[-1])
    assert len(errors) >= STEPS, len(errors)
    assert max(free) < 0.01, f"odometry vs sim before any contact: max error {max(free):.4f} m"
    assert max(errors) < 0.04, f"odometry vs sim: max error {max(errors):.4f} m"
    assert not seen["obst"][0].near and seen["obst"][-1].near, "obstacle.near should go true at the far walls"
    assert any(e.success and e.reason == "reached" for e in seen["ep"]), seen["ep"]
    assert seen["goal"][-1].status == "reached"
    assert seen["pose"][-1].collisions >= 0
