"""Synthetic samples of a short run (learn then test phase) for the MCAP and plot tests."""

from __future__ import annotations

import math

import numpy as np

from khepera.protocol import Goal, LearnerStep, Odometry, Proximity, SimPose, WheelCommand, encode, key
from khepera.tools.record.writer import Recorder

T0 = 1_700_000_000 * 10**9  # [ns] receive time of the first sample
START = (0.04, 0.04, 0.0)  # arena pose of the odometry origin [m, m, rad]


def _path(n_learn: int, n_test: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Arena poses (N, 3): a bounded random walk while learning, then along the corridor to the goal."""
    walk = np.cumsum(rng.normal(0, 0.004, size=(n_learn, 2)), axis=0) + START[:2]
    walk = np.clip(walk, 0.03, 0.27)
    s = np.linspace(0, 1, n_test)
    corridor = np.where(s[:, None] < 0.5, np.column_stack([0.04 + 0.44 * s, np.full(n_test, 0.04)]),
                        np.column_stack([np.full(n_test, 0.26), 0.04 + 0.44 * (s - 0.5)]))
    xy = np.vstack([walk, corridor])
    d = np.diff(xy, axis=0, prepend=xy[:1])
    theta = np.arctan2(d[:, 1], d[:, 0])
    return np.column_stack([xy, theta]), np.array(["learn"] * n_learn + ["test"] * n_test)


def _ir(t: float, rng: np.random.Generator) -> tuple[int, ...]:
    """Smooth bumps (walls passing by) plus sensor noise, in IR units."""
    bumps = 900 * np.maximum(0, np.sin(0.7 * t + np.arange(8) * 0.9)) ** 6
    return tuple(int(v) for v in np.clip(bumps + rng.normal(10, 4, 8), 0, 1023))


def samples(n_learn: int = 120, n_test: int = 60, seed: int = 0) -> list[tuple[str, bytes, str, int]]:
    """(key, payload, schema name, receive time [ns]) of every message at 10 Hz, in receive order."""
    rng = np.random.default_rng(seed)
    poses, phases = _path(n_learn, n_test, rng)
    out, ret, gamma = [], 0.0, 0.98
    c, s = math.cos(START[2]), math.sin(START[2])
    for i, ((x, y, th), phase) in enumerate(zip(poses, phases)):
        step = i if phase == "learn" else i - n_learn
        ret = 0.0 if step == 0 else ret
        r = float(rng.choice([-1.0, 1.0])) if phase == "learn" else (1.0 if rng.random() < 0.9 else -1.0)
        ret += gamma**step * r
        t = i * 0.1  # [s]
        ox, oy = c * (x - START[0]) + s * (y - START[1]), -s * (x - START[0]) + c * (y - START[1])
        avoiding = bool(rng.random() < 0.15)
        left, right = int(rng.integers(-10, 11)), int(rng.integers(-10, 11))
        msgs = [
            SimPose(stamp=t, seq=i, x=float(x), y=float(y), theta=float(th), collided=False),
            Odometry(stamp=t, seq=i, x=ox * 1.02, y=oy, theta=float(th), v=0.05, omega=0.0),
            Proximity(stamp=t, seq=i, values=_ir(t, rng)),
            LearnerStep(stamp=t, seq=i, phase=str(phase), step=step, reward=r, q=0.1, winner=3,
                        action=(left / 10, right / 10), avoiding=avoiding, discounted_return=ret, goal_id=0),
            WheelCommand(stamp=t, seq=i, left=left, right=right, source="learner"),
        ]
        if i % 10 == 0:
            msgs.append(Goal(stamp=t, seq=i // 10, id=0, x=0.22, y=0.22, tolerance=0.03, status="active"))
        out += [(key(type(m)), encode(m), m.SCHEMA, T0 + int(t * 1e9) + j * 1000) for j, m in enumerate(msgs)]
    return out


def record(path: str, rows: list[tuple[str, bytes, str, int]], **kw) -> object:
    """Record ``rows`` into ``path`` and return the summary."""
    kw.setdefault("metadata", {"run": {"robot": "k1", "arena": "paper"}})
    rec = Recorder(path, **kw)
    for row in rows:
        rec.on_sample(*row)
    return rec.close()
