"""``khepera perf`` section: one learner step against MiniSom's ``winner`` + ``update`` on the same map.

For each configuration the demo runs (``paper``, ``graph``, ``somq``): the map step (winner and
update, ``somq_perf``) and the whole learning step ``act()``, each against MiniSom on a 16x16 map
with 9 weights, measured in the same run.
"""

from __future__ import annotations

from khepera.services.somq.config import CONFIGS
from khepera.tools.perf.learner_step import learner_step_benchmark

MEASURED = ("paper", "graph", "somq")


def measure(quick: bool = False) -> list[dict]:
    rows = []
    for name in MEASURED:
        r = learner_step_benchmark(steps=200 if quick else 2000, config=CONFIGS[name])
        mini = r["minisom_us"]
        note = f"MiniSom {r['minisom_version']}" if mini else "MiniSom not installed (pip install minisom): no baseline"
        rows += [
            {"figure": f"learner {name}: winner + update", "value": r["ours_core_us"], "baseline": mini,
             "unit": "us", "note": f"16x16 map ({r['active']} neurons active), 9 weights; baseline: {note} "
                                   "winner + update"},
            {"figure": f"learner {name}: act() (whole step)", "value": r["ours_act_us"], "baseline": mini,
             "unit": "us", "note": "learning phase: probe, reward, update, action"},
        ]
    return rows
