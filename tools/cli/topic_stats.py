"""Pure helpers of the inspection commands: rates and periods, value formatting, field paths, the contract's
keys and services, and what ``show`` prints. No zenoh here."""

from __future__ import annotations

import math
import statistics
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from khepera import protocol as P
from khepera.protocol import graph
from khepera.protocol.fields import specs


@dataclass
class RateMeter:
    """Arrival times [s] and sizes [bytes] of one key's samples, over the last ``window`` samples."""

    window: int = 1000
    count: int = 0
    total_bytes: int = 0
    times: deque = field(default_factory=deque)
    sizes: deque = field(default_factory=deque)

    def add(self, t: float, size: int) -> None:
        self.count += 1
        self.total_bytes += size
        self.times.append(t)
        self.sizes.append(size)
        while len(self.times) > self.window:
            self.times.popleft()
            self.sizes.popleft()

    def periods(self) -> list[float]:
        t = list(self.times)
        return [b - a for a, b in zip(t, t[1:])]

    def rate(self) -> float:
        """Samples per second over the window (0 with fewer than two samples)."""
        p = self.periods()
        return len(p) / sum(p) if p and sum(p) > 0 else 0.0

    def hz_line(self) -> str:
        p = self.periods()
        if not p:
            return f"{self.count} sample(s): no rate yet"
        std = statistics.pstdev(p) if len(p) > 1 else 0.0
        return (f"average rate: {self.rate():.3f} Hz  min: {min(p):.4f} s  max: {max(p):.4f} s  "
                f"std dev: {std:.5f} s  window: {len(p) + 1}")

    def bw_line(self) -> str:
        span = self.times[-1] - self.times[0] if len(self.times) > 1 else 0.0
        sizes = list(self.sizes)
        if not sizes:
            return "no samples"
        per_s = sum(sizes[1:]) / span if span > 0 else 0.0
        return (f"{human_bytes(per_s)}/s from {len(sizes)} samples  mean: {human_bytes(statistics.fmean(sizes))}  "
                f"min: {human_bytes(min(sizes))}  max: {human_bytes(max(sizes))}")


def human_bytes(n: float) -> str:
    for unit in ("B", "KB", "MB"):
        if abs(n) < 1000 or unit == "MB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.2f} {unit}"
        n /= 1000
    return f"{n:.2f} MB"  # pragma: no cover


def fmt_float(v: float) -> str:
    """A float at a readable precision: 142.70000000000002 -> 142.7, a wall-clock stamp to the microsecond."""
    if not math.isfinite(v):
        return str(v)
    if v == 0:
        return "0.0"
    if abs(v) < 1e-4:
        return f"{v:.4g}"
    text = f"{v:.6f}".rstrip("0")
    return text + "0" if text.endswith(".") else text


def fmt_value(v: Any) -> str:
    if isinstance(v, float):
        return fmt_float(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {fmt_value(x)}" for k, x in v.items()) + "}"
    return repr(v) if isinstance(v, str) else str(v)


def rounded(v: Any) -> Any:
    """``v`` with floats rounded as :func:`fmt_float` shows them (for --json)."""
    if isinstance(v, float):
        return float(fmt_float(v)) if math.isfinite(v) else None
    if isinstance(v, (list, tuple)):
        return [rounded(x) for x in v]
    if isinstance(v, dict):
        return {k: rounded(x) for k, x in v.items()}
    return v


def get_field(data: Any, path: str) -> Any:
    """``values.2``, ``counters.steps``: a dotted path through maps and arrays; KeyError if absent."""
    for part in path.split("."):
        if isinstance(data, dict) and part in data:
            data = data[part]
        elif isinstance(data, (list, tuple)) and part.lstrip("-").isdigit() and -len(data) <= int(part) < len(data):
            data = data[int(part)]
        else:
            raise KeyError(path)
    return data


def line(key: str, data: dict, fields: tuple[str, ...] = ()) -> str:
    """One printed sample: ``key: a=1 b=2.5`` (only ``fields`` when given)."""
    items = [(f, get_field(data, f)) for f in fields] if fields else list(data.items())
    return f"{key}: " + " ".join(f"{k}={fmt_value(v)}" for k, v in items)


def schema_of(encoding: str) -> str:
    """The schema of a zenoh encoding ``application/msgpack;khepera.Odometry/1`` ('' if none)."""
    return encoding.partition(";")[2]


def topic_names() -> list[str]:
    """Every message key of the contract, relative to the robot (stats/<service> as a template)."""
    return [("stats/<service>" if cls is P.Stats else cls.SUFFIX) for cls in P.TOPICS]


def service_names() -> list[str]:
    return [r.SUFFIX.split("/", 1)[1] for r in P.REQUESTS]


def unknown_key(name: str) -> str:
    return f"no message is published on {name!r}; known keys: {', '.join(topic_names())} (wildcards: '*', '**')"


def lookup(name: str) -> list[type]:
    """The message and request classes a user's name means (``odometry``, ``srv/goal``, ``goal``, a schema)."""
    name = name.strip().strip("/")
    suffix = P.keys.split(name)[1] if name.startswith(P.keys.ROOT + "/") else name
    found: list[type] = [c for c in P.TOPICS if c.SUFFIX == suffix or c.SCHEMA == name or c.__name__ == name
                         or (c is P.Stats and suffix.startswith("stats/"))]
    found += [r for r in P.REQUESTS if r.SUFFIX in (suffix, f"srv/{suffix}") or r.SCHEMA == name
              or r.__name__ == name]
    return found


def describe(cls: type) -> list[str]:
    """What ``khepera show`` prints of one message or request: its key, doc and every field."""
    is_request = issubclass(cls, P.Request)
    head = [f"{cls.SCHEMA}  on khepera/<robot>/{cls.SUFFIX}" + ("  (service)" if is_request else ""), f"  {cls.DOC}"]
    if is_request:
        head.append(f"  served by: {', '.join(graph.servers(cls))}")
    else:
        pubs = [graph.STATS_NOTE] if cls is P.Stats else graph.publishers(cls)
        head.append(f"  published by: {', '.join(pubs) or '-'}; read by: {', '.join(graph.subscribers(cls)) or '-'}")
    rows = [(n, s.type_name(), s.unit, s.describe_range(), "" if s.required else "optional", s.doc)
            for n, s in specs(cls)]
    if not rows:
        return head + ["  (no fields)"]
    titles = ("field", "type", "unit", "range", "", "meaning")
    widths = [max(len(str(r[i])) for r in [titles, *rows]) for i in range(5)]
    table = ["  " + "  ".join(str(r[i]).ljust(widths[i]) for i in range(5)) + "  " + r[5] for r in [titles, *rows]]
    return head + [t.rstrip() for t in table]


def key_rates(prev: P.Stats | None, cur: P.Stats, what: str) -> dict[str, float]:
    """Per-key rate [1/s] of one counter (``published``, ``received``) between two stats of a service."""
    keys = cur.counters.get("keys") or {}
    before = (prev.counters.get("keys") or {}) if prev else {}
    dt = cur.stamp - prev.stamp if prev else 0.0
    out = {}
    for k, c in keys.items():
        if not isinstance(c, dict) or not c.get(what):
            continue
        old = before.get(k, {}) if isinstance(before.get(k), dict) else {}
        out[k] = (c[what] - old.get(what, 0)) / dt if dt > 0 else math.nan
    return out


def _rates_text(rates: dict[str, float]) -> str:
    return ", ".join(f"{P.keys.split(k)[1] if k.startswith('khepera/') else k} "
                     f"{'?' if math.isnan(r) else f'{r:.1f}'}/s" for k, r in sorted(rates.items())) or "-"


def service_line(prev: P.Stats | None, cur: P.Stats) -> str:
    """``khepera ps --stats``: a service's rates out and in (from two stats), invalid input, and its state."""
    c = cur.counters
    invalid = sum(int(v.get("invalid", 0)) for v in (c.get("keys") or {}).values() if isinstance(v, dict))
    state = {k: v for k, v in c.items() if k not in ("pid", "host", "keys") and not isinstance(v, (dict, list))}
    shown = " ".join(f"{k}={fmt_value(v)}" for k, v in list(state.items())[:10])
    return (f"pid {c.get('pid')}@{c.get('host')}  out: {_rates_text(key_rates(prev, cur, 'published'))}  "
            f"in: {_rates_text(key_rates(prev, cur, 'received'))}  invalid {invalid}  state: {shown}")
