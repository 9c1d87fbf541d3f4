"""Speed of one learner step (winner search + update) against MiniSom's ``winner`` + ``update``.

A perf function, not a test: ``learner_step_benchmark()`` returns microseconds per
step and the ratio to MiniSom on the same 16x16 map with 9 weights, measured in
the same run. MiniSom is optional (``pip install minisom``); without it the
comparison fields are None.
"""

from __future__ import annotations

import time

import numpy as np

from khepera.services.somq.map import PAPER, SomQ
from khepera.services.somq.config import SomQConfig
from khepera.services.somq.policy import Percept


def _per_call(fn, n: int, repeats: int = 3) -> float:
    """Best of ``repeats`` mean times of ``fn(i)`` over n calls. [us]"""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(n):
            fn(i)
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def _in_turns(fns: dict, n: int, rounds: int = 5) -> dict[str, float]:
    """{name: best mean time of n calls [us]}, the functions timed in turns so a load that comes and goes
    hits each alike."""
    best = {name: float("inf") for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            best[name] = min(best[name], _per_call(fn, n, repeats=1))
    return best


def learner_step_benchmark(steps: int = 2000, seed: int = 0, config: SomQConfig = PAPER) -> dict:
    """{ours_act_us, ours_core_us, minisom_us, ratio_core_vs_minisom, ...} for the learner of ``config``.

    core: the map's winner and update of one step as ``act`` does them: for the paper's rule ``_learn``
    (``paper``: the next state's winner for Wq', Kohonen and Q rule on the previous winner; ``graph``:
    recruit or Kohonen) and the new winner; for the td rule (``somq``) the visit of the neuron nearest in
    (p, d) (winner, recruit or running-mean move).
    act: the whole learning step. A growing map (``graph``, ``somq``) is first grown over the same poses.
    """
    rng = np.random.default_rng(seed)
    poses = rng.uniform(0.02, 0.28, (steps, 3))
    m = SomQ(config, seed=seed, bounds=(0.0, 0.0, 0.3, 0.3))

    def act(i):
        x, y, th = poses[i]
        m.act(Percept(x, y, th, 0.25, 0.25, False, 5, 5, "learn"))

    if config.growth != "none":
        for i in range(steps):  # grow the map first: a step on an empty map is not a step
            act(i)
    probes = [m.situation(x, y, th, 0.25, 0.25) for x, y, th in poses]

    actions = rng.uniform(config.a_low, config.a_high, (steps, 2))
    last = [m.winner(probes[-1])]  # the winner of the previous step: the neuron its transition updates

    def paper_core(i):  # SomQ.act's map work in the learning phase: _learn (for the paper's rule the next
        # state's winner, Kohonen and the Q rule), then the winner of the new situation (the next transition's)
        tiled = m._tiled(probes[i])
        m._pending = (probes[i - 1], actions[i], last[0], 0.0)
        m._learn(probes[i], 1.0, tiled)
        last[0] = m.winner(probes[i], tiled)

    def td_core(i):  # the td learner's own map step
        m._visit(probes[i], *poses[i])

    core = td_core if config.rule == "td" else paper_core
    out = {"steps": steps, "config": config.name, "active": int(m.active.sum()), "minisom_us": None,
           "ratio_core_vs_minisom": None, "minisom_version": None}
    timed = {"ours_act_us": act, "ours_core_us": core}
    try:
        import minisom
    except ImportError:
        out.update(_in_turns(timed, steps))
        return out
    som = minisom.MiniSom(16, 16, 9, sigma=1.0, learning_rate=0.34, neighborhood_function="bubble",
                          random_seed=seed)
    som._weights = m.weights.reshape(16, 16, 9).copy()

    def mini(i):
        win = som.winner(probes[i])
        som.update(probes[i], win, i, steps)

    out.update(_in_turns({**timed, "minisom_us": mini}, steps))
    out["ratio_core_vs_minisom"] = out["ours_core_us"] / out["minisom_us"]
    from importlib.metadata import PackageNotFoundError, version

    try:
        out["minisom_version"] = version("minisom")
    except PackageNotFoundError:
        out["minisom_version"] = getattr(minisom, "__version__", "unknown")
    return out
