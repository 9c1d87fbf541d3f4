"""Simulator speed: simulated seconds per wall second, headless, in-process.

    python -m khepera.tools.perf.sim
"""
from __future__ import annotations

import time

import numpy as np

from khepera.sim.arena import load_arena
from khepera.sim.world import World


def measure(seconds: float = 2.0, arena: str = "paper", seed: int = 0, noise: bool = True,
            wheel_limit: int = 10, control_period: float = 0.1) -> dict:
    """Random wheel commands (one per control period, IR read each time) for about
    `seconds` of wall time -> figures."""
    world = World(load_arena(arena), seed=seed, noise=noise, wheel_limit=wheel_limit,
                  control_period=control_period)
    rng = np.random.default_rng(seed)
    cmds = rng.integers(-wheel_limit, wheel_limit + 1, (4096, 2)).tolist()
    steps, t0, c0 = 0, time.perf_counter(), time.process_time()
    while True:
        for left, right in cmds[:256]:
            world.step(left, right)
        steps += 256
        cmds = cmds[256:] + cmds[:256]
        wall = time.perf_counter() - t0
        if wall >= seconds:
            break
    cpu = time.process_time() - c0
    return {"arena": arena, "steps": steps, "sim_s": world.time, "wall_s": wall,
            "realtime_factor": world.time / wall, "step_us": 1e6 * wall / steps,
            "cpu_realtime_factor": world.time / cpu,  # less sensitive to a shared CPU
            "collisions": world.collisions}


def realtime_factor(seconds: float = 2.0, **kwargs) -> float:
    """Simulated seconds per wall second on the paper arena with random commands."""
    return measure(seconds, **kwargs)["realtime_factor"]


def main() -> None:
    for arena in ("paper", "open", "maze"):
        r = measure(2.0, arena=arena)
        print(f"{arena:6} real-time factor {r['realtime_factor']:6.0f}x wall, "
              f"{r['cpu_realtime_factor']:6.0f}x CPU ({r['step_us']:.0f} us per 100 ms step, "
              f"{r['collisions']} contacts)")


if __name__ == "__main__":
    main()
