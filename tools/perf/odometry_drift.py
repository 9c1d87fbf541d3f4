"""Odometry drift on scripted 1 m paths: the odometry service's integrator against the sim's ground truth.

    python -m khepera.tools.perf.odometry_drift [--seeds 20]

A straight metre and a 1 m square (4 x 25 cm, spins in place between sides) in a
2 x 2 m empty arena, with the simulator's wheel noise and slip off and on.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from khepera.services.odometry import OdometryIntegrator, pose_error
from khepera.services.robot import constants as K
from khepera.sim.arena import arena_from_spec
from khepera.sim.world import World

BIG = {"name": "big", "size": [2.0, 2.0], "start": [0.5, 0.5, 0.0], "goal": [1.5, 1.5]}
SPEED, SPIN = 5, 3  # [pulse / 10 ms]


def plans() -> dict[str, list[tuple[int, int, int]]]:
    step = SPEED * K.METRES_PER_PULSE * 10  # [m] per 0.1 s step
    side = round(0.25 / step)
    quarter = round((math.pi / 2) * K.WHEEL_BASE / 2 / (SPIN * K.METRES_PER_PULSE * 10))
    return {"1 m straight": [(SPEED, SPEED, 4 * side)], "1 m square": [(SPEED, SPEED, side), (-SPIN, SPIN, quarter)] * 4}


def drift(plan, noise: bool, seed: int) -> tuple[float, float]:
    """(position error [m], heading error [rad]) at the end of the plan."""
    world = World(arena_from_spec(BIG), seed=seed, noise=noise)
    odo = OdometryIntegrator()
    est = odo.update(*world.encoders, world.time)
    x0, y0, th0 = world.pose
    for left, right, n in plan:
        for _ in range(n):
            obs = world.step(left, right)
            est = odo.update(*obs.encoders, obs.time)
    x, y, th = world.pose
    return pose_error(est, (x - x0, y - y0, th - th0))  # the start heading is 0: no rotation needed


def main(argv: list[str]) -> int:
    seeds = int(argv[argv.index("--seeds") + 1]) if "--seeds" in argv else 20
    for name, plan in plans().items():
        for noise in (False, True):
            errs = np.array([drift(plan, noise, s) for s in range(seeds)])
            pos, head = errs[:, 0] * 1000, np.degrees(errs[:, 1])
            print(f"{name:13} noise {'on ' if noise else 'off'} ({seeds} seeds): position error median "
                  f"{np.median(pos):.1f} mm, max {pos.max():.1f} mm; heading median {np.median(head):.2f} deg, "
                  f"max {head.max():.2f} deg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
