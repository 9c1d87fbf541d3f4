"""Calibration figures of the simulator: IR response and encoder odometry error.

    python -m khepera.sim.calibration      # prints both tables
"""
from __future__ import annotations

import math

import numpy as np

from khepera.services.robot import constants as K
from khepera.sim.arena import arena_from_spec
from khepera.sim.geometry import SegmentSet
from khepera.sim.ir import IrModel
from khepera.sim.world import World

SENSOR = 2  # front-left, pointing straight ahead


def ir_curve(distances_mm, samples: int = 200, seed: int = 0, noise: bool = True):
    """Sensor 2 facing a wall at each distance [mm] -> [(d, table, sim_mean, sim_std)].

    `table` is the measured table linearly interpolated (exact at its own distances).
    """
    ir = IrModel(rng=np.random.default_rng(seed))
    sx = K.SENSOR_POSES_MM[SENSOR, 0]
    rows = []
    for d in distances_mm:
        x = (sx + float(d)) / 1000.0
        wall = SegmentSet(np.array([[x, -1.0, x, 1.0]]))
        vals = np.array([ir.read((0.0, 0.0, 0.0), wall, noise=noise)[SENSOR]
                         for _ in range(samples if noise else 1)], dtype=float)
        rows.append((float(d), float(ir.response(d)), float(vals.mean()), float(vals.std())))
    return rows


def _square_commands(side: float = 0.25, speed: int = 10, turn_speed: int = 5):
    """Per-tick (left, right) commands for a square, turning left in place."""
    ticks = []
    straight = side / K.METRES_PER_PULSE  # [pulse]
    turn = (math.pi / 2) * (K.WHEEL_BASE / 2) / K.METRES_PER_PULSE  # [pulse] per wheel
    for _ in range(4):
        ticks += _ramp(straight, speed, +1, +1)
        ticks += _ramp(turn, turn_speed, -1, +1)
    return ticks


def _ramp(pulses: float, speed: int, sl: int, sr: int):
    n, rest = divmod(int(round(pulses)), speed)
    cmds = [(sl * speed, sr * speed)] * n
    return cmds + ([(sl * rest, sr * rest)] if rest else [])


def _odometry(pose, d_left: float, d_right: float):
    """Standard differential-drive update from wheel travels [m], midpoint heading."""
    x, y, th = pose
    ds, dth = 0.5 * (d_left + d_right), (d_right - d_left) / K.WHEEL_BASE
    return (x + ds * math.cos(th + dth / 2), y + ds * math.sin(th + dth / 2), th + dth)


def square_path_error(noise: bool = True, seed: int = 0) -> dict:
    """Drive a 1 m square (4 x 25 cm, 90 deg turns in place) in a 2 x 2 m arena;
    dead-reckon from the encoders each 10 ms and compare with the true pose."""
    arena = arena_from_spec({"name": "calibration", "size": [2.0, 2.0],
                             "start": [0.8, 0.8, 0.0]})
    world = World(arena, seed=seed, noise=noise)
    world.reset()
    odo, enc = world.pose, world.encoders
    worst = 0.0
    for left, right in _square_commands():
        obs = world.step(left, right, duration=world.dt)
        dl, dr = (obs.encoders[i] - enc[i] for i in (0, 1))
        enc = obs.encoders
        odo = _odometry(odo, dl * K.METRES_PER_PULSE, dr * K.METRES_PER_PULSE)
        worst = max(worst, math.dist(odo[:2], obs.pose[:2]))
    true = world.pose
    return {
        "noise": noise, "seed": seed, "time_s": world.time,
        "true_final": true, "odometry_final": odo,
        "final_error_m": math.dist(odo[:2], true[:2]),
        "max_error_m": worst,
        "heading_error_deg": math.degrees(abs(math.remainder(odo[2] - true[2], 2 * math.pi))),
        "closure_error_m": math.dist(true[:2], arena.start[:2]),  # true end vs start
    }


def square_path_stats(seeds=range(20)) -> dict:
    """Median / mean / max of the noisy square-path errors over seeds."""
    runs = [square_path_error(True, s) for s in seeds]
    out = {}
    for key in ("final_error_m", "heading_error_deg"):
        v = np.array([r[key] for r in runs])
        out[key] = {"median": float(np.median(v)), "mean": float(v.mean()), "max": float(v.max())}
    return out


def main() -> None:
    print("IR sensor 2 facing a wall: d [mm], table, sim (noise off), sim mean, sd (noise on)")
    ds = [5, 8, 10, 15, 20, 30, 40, 50, 60, 80, 100, 110]
    for off, on in zip(ir_curve(ds, noise=False), ir_curve(ds, noise=True)):
        print(f"{off[0]:6.0f} {off[1]:7.1f} {off[2]:7.0f} {on[2]:8.1f} {on[3]:6.1f}")
    print("1 m square path, encoder odometry vs ground truth")
    for noise, seed in [(False, 0), (True, 0), (True, 1), (True, 2)]:
        r = square_path_error(noise, seed)
        print(f"noise={noise!s:5} seed={seed} final {1000 * r['final_error_m']:7.2f} mm "
              f"max {1000 * r['max_error_m']:7.2f} mm heading {r['heading_error_deg']:6.2f} deg")
    stats = square_path_stats()
    pos, head = stats["final_error_m"], stats["heading_error_deg"]
    print(f"20 seeds: final error median {1000 * pos['median']:.1f} mm, mean "
          f"{1000 * pos['mean']:.1f} mm, max {1000 * pos['max']:.1f} mm; heading median "
          f"{head['median']:.2f} deg, max {head['max']:.2f} deg")


if __name__ == "__main__":
    main()
