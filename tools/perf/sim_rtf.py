"""``khepera perf`` section: the simulator's real-time factor, headless, in-process."""

from __future__ import annotations

from khepera.tools.perf.sim import measure as sim_measure


def measure(quick: bool = False) -> list[dict]:
    rows = []
    for arena in ("paper", "maze"):
        r = sim_measure(0.5 if quick else 2.0, arena=arena)
        rows.append({"figure": f"sim real-time factor ({arena})", "value": r["realtime_factor"], "baseline": 1.0,
                     "unit": "x", "note": f"{r['step_us']:.0f} us per 100 ms step (8 IR sensors x 3 rays, walls, 10 ticks); "
                                          f"CPU-time factor {r['cpu_realtime_factor']:.0f}x; target >= 1000x"})
    return rows
