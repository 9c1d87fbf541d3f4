"""The odometry against the simulator's ground truth (the sim's encoders count motor pulses)."""

import math

import numpy as np
import pytest

arena_mod = pytest.importorskip("khepera.sim.arena")
world_mod = pytest.importorskip("khepera.sim.world")

from khepera.services.odometry import OdometryIntegrator  # noqa: E402


def run(noise, steps=300, seed=1):
    """Random wheel commands in the open arena; max position error [m] and final heading error [rad]."""
    world = world_mod.World(arena_mod.load_arena("open"), seed=seed, noise=noise)
    obs = world.reset((0.15, 0.15, 0.3))
    x0, y0, th0 = obs.pose
    integ = OdometryIntegrator()
    integ.update(*obs.encoders, obs.time)
    rng = np.random.default_rng(seed)
    err = 0.0
    for k in range(steps):
        obs = world.step(*(int(v) for v in rng.integers(-4, 6, 2)))
        x, y, theta, _, _ = integ.update(*obs.encoders, obs.time)
        dx, dy = obs.pose[0] - x0, obs.pose[1] - y0
        c, s = math.cos(th0), math.sin(th0)
        err = max(err, math.hypot(c * dx + s * dy - x, -s * dx + c * dy - y))
    assert world.collisions == 0, "the test wants free motion"
    return err, abs(math.remainder(theta - (obs.pose[2] - th0), math.tau))


def test_matches_noise_free_sim():
    err, th_err = run(noise=False)
    assert err < 1e-6 and th_err < 1e-6  # same kinematic model: exact up to rounding


def test_drift_small_with_wheel_noise():
    err, th_err = run(noise=True)
    assert err < 0.02 and th_err < 0.2
