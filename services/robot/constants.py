"""Khepera I physical constants, each with its source (see shared facts/khepera.md).

Lengths are in metres unless the name says otherwise; speeds in the robot's unit,
pulses per 10 ms.
"""
from __future__ import annotations

import math
import numpy as np

# Distance travelled by a wheel per encoder pulse [m].
# 0.08 mm: RoadNarrows KheOdometerMmpt, Pyro deadReckon, pykhepera to_mm (three
# independent drivers for the real robot). kMatlab/Player say 1/12 mm, KiKS 0.082 mm;
# 0.08 mm is also the value that makes 127 units ~= 1 m/s, the documented top speed.
MM_PER_PULSE = 0.08  # [mm]
METRES_PER_PULSE = MM_PER_PULSE / 1000.0  # [m]

# Distance between the wheel contact points [m].
# 53 mm: KiKS (a Khepera I emulator, validated against the robot) and pykhepera
# `axel_l` (a driver for the real Khepera I). 52 mm comes from simulation models
# (Webots proto, Enki) and the RoadNarrows Khepera II code; we model the Khepera I.
WHEEL_BASE = 0.053  # [m]

# Body radius [m]: diameter 55 mm (Olivier Michel's simulator; Enki 52, Webots 57).
BODY_RADIUS = 0.0275  # [m]

# Wheel diameter [m] (Webots radius 7.5 mm); informational only.
WHEEL_DIAMETER = 0.015  # [m]

# Speed unit: 1 unit = 1 pulse / 10 ms (= 8 mm/s at 0.08 mm/pulse). The motor PID
# runs on a 10 ms period, which is also the simulator's integration tick.
SPEED_PERIOD = 0.010  # [s] per pulse-per-period unit
METRES_PER_SECOND_PER_UNIT = METRES_PER_PULSE / SPEED_PERIOD  # [m/s] = 0.008
SPEED_MAX = 127  # [pulse/10 ms] hardware range of D (RoadNarrows KheSpeedPp10msMax)

# IR sensor poses on the body, N-reply order 0..7: left 90, left 45, front-left,
# front-right, right 45, right 90, back-right, back-left. Columns: x forward [mm],
# y left [mm], pointing angle CCW from forward [deg]. Source: Olivier Michel's
# Khepera Simulator (robot.c), the same model as the 55 mm body above; Player's
# defaults differ by <= 1 mm.
SENSOR_POSES_MM = np.array(
    [
        [9.5, 23.0, 90.0],
        [18.0, 17.5, 45.0],
        [24.5, 5.5, 0.0],
        [24.5, -5.5, 0.0],
        [18.0, -17.5, -45.0],
        [9.5, -23.0, -90.0],
        [-23.0, -9.5, 180.0],
        [-23.0, 9.5, 180.0],
    ]
)
N_SENSORS = 8

# IR proximity response, measured: RoadNarrows white-paper calibration for the
# Khepera (pairs value, distance [mm], "see Khepera User Manual 3.1.8"). The last
# pair of the source is (0, infinity); we keep the measured pairs and taper to 0
# past the last one (see sim/ir.py).
IR_TABLE = np.array(
    [
        [1023, 8],
        [1000, 10],
        [450, 20],
        [275, 30],
        [190, 40],
        [150, 50],
        [125, 60],
        [110, 70],
        [100, 80],
        [90, 90],
        [80, 100],
    ],
    dtype=float,
)
IR_MAX = 1023

# Ambient light: ~500 means dark, lower is brighter (Michel simulator, Webots).
AMBIENT_DARK = 500

# Firmware version reported by B (K-Team FAQ: `b,5.02,5.01`).
BIOS_VERSION = "5.02"
PROTOCOL_VERSION = "5.01"


def sensors() -> list[list[float]]:
    """The IR sensors on the body: [x forward, y left (m), angle (rad)] in N-reply order."""
    return [[x / 1000.0, y / 1000.0, math.radians(a)] for x, y, a in SENSOR_POSES_MM]


def ir_table() -> list[list[float]]:
    """The IR calibration as [reading, distance (m)] pairs, readings falling with distance."""
    return [[float(v), float(d) / 1000.0] for v, d in IR_TABLE]
