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


def mean_ci(values) -> tuple[float, float]:
    """Mean and half-width of its normal-approximation 95 % interval (nan for no values)."""
    values = [float(v) for v in values]
    n = len(values)
    if n == 0:
        return (float("nan"), float("nan"))
    m = sum(values) / n
    if n == 1:
        return (m, float("nan"))
    sd = math.sqrt(sum((v - m) ** 2 for v in values) / (n - 1))
    return (m, Z95 * sd / math.sqrt(n))


def summarise(records: list[dict]) -> list[dict]:
    """One row per (protocol, arena, policy) over its legs (a leg = one test attempt)."""
    groups = defaultdict(list)
    for r in records:
        groups[(r["protocol"], r["arena"], r["policy"])].append(r)
    rows = []
    for (protocol, arena, policy), legs in sorted(groups.items()):
        k, n = sum(r["success"] for r in legs), len(legs)
        ok = [r for r in legs if r["success"]]
        rows.append({
            "protocol": protocol, "arena": arena, "policy": policy, "n": n, "successes": k,
            "success": k / n if n else float("nan"), "success_ci": wilson(k, n),
            "steps": mean_ci([r["steps"] for r in ok]),
            "spl": mean_ci([r["spl"] for r in legs]),
            "path_ratio": mean_ci([r["path_length"] / r["lstar"] for r in ok]),
            "contacts": mean_ci([r["contacts"] for r in legs]),
            "runs_with_contact": sum(r["contacts"] > 0 for r in legs),
            "takeovers": mean_ci([r["takeovers"] for r in legs]),
            "lstar": legs[0]["lstar"] if protocol == "fixed" else float("nan"),
        })
    return rows


def _pm(pair, digits=2) -> str:
    m, h = pair
    if math.isnan(m):
        return "-"
    return f"{m:.{digits}f}" if math.isnan(h) else f"{m:.{digits}f}±{h:.{digits}f}"


HEADER = ("protocol", "arena", "policy", "n", "success [95% CI]", "steps", "SPL", "P/L*", "contacts", "w/contact",
          "takeovers")


def table(rows: list[dict]) -> str:
    """Plain-text table of ``summarise`` rows."""
    lines = []
    for r in rows:
        lo, hi = r["success_ci"]
        lines.append((r["protocol"], r["arena"], r["policy"], str(r["n"]),
                      f"{100 * r['success']:5.1f}% [{100 * lo:.0f}-{100 * hi:.0f}]",
                      _pm(r["steps"], 0), _pm(r["spl"]), _pm(r["path_ratio"]), _pm(r["contacts"]),
                      str(r["runs_with_contact"]), _pm(r["takeovers"], 1)))
    widths = [max(len(h), *(len(line[i]) for line in lines)) if lines else len(h) for i, h in enumerate(HEADER)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    out = [fmt.format(*HEADER), fmt.format(*("-" * w for w in widths))]
    out += [fmt.format(*line) for line in lines]
    return "\n".join(out)
