"""``khepera perf`` section: one learner step against MiniSom's ``winner`` + ``update`` on the same map."""

from __future__ import annotations

from khepera.services.somq_perf import learner_step_benchmark


def measure(quick: bool = False) -> list[dict]:
    r = learner_step_benchmark(steps=500 if quick else 2000)
    mini = r["minisom_us"]
    note = f"MiniSom {r['minisom_version']}" if mini else "MiniSom not installed (pip install minisom): no baseline"
    return [
        {"figure": "learner core step (winner+Kohonen+Q)", "value": r["ours_core_us"], "baseline": mini, "unit": "us",
         "note": f"16x16 map, 9 weights; baseline: {note} winner + update"},
        {"figure": "learner act() (whole step)", "value": r["ours_act_us"], "baseline": mini, "unit": "us",
         "note": "paper configuration: probe, reward, update, action"},
    ]
