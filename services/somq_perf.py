"""Speed of one learner step (winner search + update) against MiniSom's ``winner`` + ``update``.

A perf function, not a test: ``learner_step_benchmark()`` returns microseconds per
step and the ratio to MiniSom on the same 16x16 map with 9 weights, measured in
the same run. MiniSom is optional (``pip install minisom``); without it the
comparison fields are None.
"""

from __future__ import annotations

import time

import numpy as np

from .somq import PAPER, SomQ


def _per_call(fn, n: int, repeats: int = 3) -> float:
    """Best of ``repeats`` mean times of ``fn(i)`` over n calls. [us]"""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(n):
            fn(i)
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def learner_step_benchmark(steps: int = 2000, seed: int = 0) -> dict:
    """{ours_act_us, ours_core_us, minisom_us, ratio_core_vs_minisom, ...}; core = winner + Kohonen + Q rule."""
    rng = np.random.default_rng(seed)
    poses = rng.uniform(0.02, 0.28, (steps, 3))
    m = SomQ(PAPER, seed=seed, bounds=(0.0, 0.0, 0.3, 0.3))

    def act(i):
        x, y, th = poses[i]
        m.act(x, y, th, 0.25, 0.25, False, 5, 5, "learn")

    probes = [m.situation(x, y, th, 0.25, 0.25) for x, y, th in poses]

    def core(i):
        j = m.winner(probes[i])
        x = probes[i].copy()
        x[6:8] = 0.2
        m._kohonen(j, x)
        m._q_update(j, 1.0, float(m.weights[m.winner(probes[i - 1]), 8]))

    out = {"steps": steps, "ours_act_us": _per_call(act, steps), "ours_core_us": _per_call(core, steps),
           "minisom_us": None, "ratio_core_vs_minisom": None, "minisom_version": None}
    try:
        import minisom
    except ImportError:
        return out
    som = minisom.MiniSom(16, 16, 9, sigma=1.0, learning_rate=0.34, neighborhood_function="bubble",
                          random_seed=seed)
    som._weights = m.weights.reshape(16, 16, 9).copy()

    def mini(i):
        win = som.winner(probes[i])
        som.update(probes[i], win, i, steps)

    out["minisom_us"] = _per_call(mini, steps)
    out["ratio_core_vs_minisom"] = out["ours_core_us"] / out["minisom_us"]
    from importlib.metadata import PackageNotFoundError, version

    try:
        out["minisom_version"] = version("minisom")
    except PackageNotFoundError:
        out["minisom_version"] = getattr(minisom, "__version__", "unknown")
    return out
