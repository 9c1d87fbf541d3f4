"""Bench statistics: Wilson intervals, means with 95 % intervals, the summary table."""

from __future__ import annotations

import math
from collections import defaultdict

Z95 = 1.959963984540054


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a success rate (0, 0 for n = 0... returns (0, 1))."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


# Student's t, two-sided 95 % (0.975 quantile), by degrees of freedom; beyond the table the next
# smaller entry is kept (conservative), and from 1000 on the normal quantile.
T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228,
       11: 2.201, 12: 2.179, 13: 2.160, 14: 2.145, 15: 2.131, 16: 2.120, 17: 2.110, 18: 2.101, 19: 2.093,
       20: 2.086, 21: 2.080, 22: 2.074, 23: 2.069, 24: 2.064, 25: 2.060, 26: 2.056, 27: 2.052, 28: 2.048,
       29: 2.045, 30: 2.042, 40: 2.021, 50: 2.009, 60: 2.000, 80: 1.990, 100: 1.984, 120: 1.980}


def t95(df: int) -> float:
    """The 0.975 quantile of Student's t with ``df`` degrees of freedom (table above)."""
    if df >= 1000:
        return Z95
    return T95[max(k for k in T95 if k <= df)]


def sign_test(gained: int, lost: int) -> float:
    """Two-sided exact sign test (binomial, p = 1/2) of paired outcomes that differ: ``gained`` one way, ``lost``
    the other (1.0 when none differ)."""
    n = gained + lost
    tail = sum(math.comb(n, i) for i in range(min(gained, lost) + 1)) / 2 ** n  # exact: no float overflow
    return min(1.0, 2.0 * tail)


def mean_ci(values) -> tuple[float, float]:
    """Mean and half-width of its 95 % interval (Student's t; nan for no values, and for one)."""
    values = [float(v) for v in values]
    n = len(values)
    if n == 0:
        return (float("nan"), float("nan"))
    m = sum(values) / n
    if n == 1:
        return (m, float("nan"))
    sd = math.sqrt(sum((v - m) ** 2 for v in values) / (n - 1))
    return (m, t95(n - 1) * sd / math.sqrt(n))


def row_of(legs: list[dict]) -> dict:
    """Success (Wilson 95 %) and the means (Student 95 %) of a group of legs (a leg = one test attempt)."""
    k, n = sum(r["success"] for r in legs), len(legs)
    ok = [r for r in legs if r["success"]]
    judged = [r for r in legs if "stopped" in r]  # the robot's own stop (records made before it was measured have none)
    s, m = sum(r["stopped"] for r in judged), len(judged)
    return {
        "n": n, "successes": k, "success": k / n if n else float("nan"), "success_ci": wilson(k, n),
        "stopped_successes": s, "stopped": s / m if m else float("nan"), "stopped_ci": wilson(s, m),
        "stop_spl": mean_ci([r["stop_spl"] for r in judged]),
        "steps": mean_ci([r["steps"] for r in ok]),
        "spl": mean_ci([r["spl"] for r in legs]),
        "path_ratio": mean_ci([r["path_length"] / r["lstar"] for r in ok]),
        "contacts": mean_ci([r["contacts"] for r in legs]),
        "runs_with_contact": sum(r["contacts"] > 0 for r in legs),
        "takeovers": mean_ci([r["takeovers"] for r in legs]),
    }


def summarise(records: list[dict]) -> list[dict]:
    """One row per (protocol, arena, policy, wheel bias) over its legs."""
    groups = defaultdict(list)
    for r in records:
        groups[(r["protocol"], r["arena"], r["policy"], r.get("wheel_bias", 0.0))].append(r)
    rows = []
    for (protocol, arena, policy, bias), legs in sorted(groups.items()):
        rows.append({"protocol": protocol, "arena": arena, "policy": policy, "wheel_bias": bias, **row_of(legs),
                     "lstar": legs[0]["lstar"] if protocol in ("fixed", "moved") else float("nan")})
    return rows


def _pm(pair, digits=2) -> str:
    m, h = pair
    if math.isnan(m):
        return "-"
    return f"{m:.{digits}f}" if math.isnan(h) else f"{m:.{digits}f}±{h:.{digits}f}"


HEADER = ("protocol", "arena", "policy", "bias", "n", "success [95% CI]", "steps", "SPL", "P/L*", "contacts", "w/contact",
          "takeovers", "stopped [95% CI]", "stop SPL")


def _rate(row: dict, name: str) -> str:
    """A success rate with its Wilson 95 % interval, e.g. ``92.0% [81-97]``."""
    if math.isnan(row[name]):
        return "-"
    lo, hi = row[f"{name}_ci"]
    return f"{100 * row[name]:5.1f}% [{100 * lo:.0f}-{100 * hi:.0f}]"


def table(rows: list[dict]) -> str:
    """Plain-text table of ``summarise`` rows."""
    lines = []
    for r in rows:
        lines.append((r["protocol"], r["arena"], r["policy"], f"{100 * r.get('wheel_bias', 0.0):g}%", str(r["n"]),
                      _rate(r, "success"),
                      _pm(r["steps"], 0), _pm(r["spl"]), _pm(r["path_ratio"]), _pm(r["contacts"]),
                      str(r["runs_with_contact"]), _pm(r["takeovers"], 1), _rate(r, "stopped"), _pm(r["stop_spl"])))
    widths = [max(len(h), *(len(line[i]) for line in lines)) if lines else len(h) for i, h in enumerate(HEADER)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    out = [fmt.format(*HEADER), fmt.format(*("-" * w for w in widths))]
    out += [fmt.format(*line) for line in lines]
    return "\n".join(out)
