"""``khepera info``: what a recording holds, like ``mcap info``, plus seq gaps and metadata.

Reads the file in one tolerant pass, so it also describes a file a crash left
unfinished (and says to run ``khepera recover``).
"""

from __future__ import annotations

import json
from collections import defaultdict
from datetime import datetime, timezone
from typing import Any

from mcap.records import Channel, Header, Message, Metadata, Schema

from khepera.protocol import BY_SCHEMA, ProtocolError, unpack

from khepera.tools.record.reader import JSON, MSGPACK, Damage, Scan, SeqGaps


class _ChannelStats:
    def __init__(self, channel: Channel, schema: Schema | None):
        self.channel, self.schema = channel, schema
        self.count = self.invalid = 0
        self.first = self.last = 0  # [ns]
        self.silence = 0  # [ns] longest time between two consecutive messages (a link down shows here)
        cls = BY_SCHEMA.get(schema.name) if schema else None
        self.by_source = cls is not None and "source" in cls.__dataclass_fields__

    def add(self, msg: Message, gaps: SeqGaps) -> None:
        if self.count:
            self.silence = max(self.silence, msg.log_time - self.last)
        self.first = msg.log_time if not self.count else min(self.first, msg.log_time)
        self.last = max(self.last, msg.log_time)
        self.count += 1
        if self.channel.message_encoding not in (JSON, MSGPACK):  # e.g. the standard Foxglove channels (protobuf)
            return
        data = _peek(self.channel.message_encoding, msg.data)
        if data is None:
            self.invalid += 1
            return
        source = data.get("source") if self.by_source else None
        gaps.observe((self.channel.id, source) if self.by_source else (self.channel.id,), msg.sequence)

    def row(self, gaps: SeqGaps) -> dict[str, Any]:
        span = (self.last - self.first) * 1e-9
        mine = [s for s in gaps.missing if s[0] == self.channel.id]
        return {
            "id": self.channel.id, "topic": self.channel.topic,
            "schema": self.schema.name if self.schema else self.channel.metadata.get("schema", ""),
            "schema_encoding": self.schema.encoding if self.schema else "",
            "encoding": self.channel.message_encoding, "count": self.count,
            "rate": (self.count - 1) / span if span > 0 else 0.0,  # [Hz]
            "gaps": sum(gaps.missing[s] for s in mine), "invalid": self.invalid,
            "longest_silence": self.silence * 1e-9,  # [s]
            "metadata": dict(self.channel.metadata),
        }


def _peek(encoding: str, payload: bytes) -> dict[str, Any] | None:
    """The payload's map if it is one with an int ``seq``, else None (cheap: no validation)."""
    try:
        data = json.loads(payload) if encoding == JSON else unpack(payload) if encoding == MSGPACK else None
    except (ProtocolError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("seq"), int) else None


def info(path: str, damage: Damage | None = None) -> dict[str, Any]:
    """Duration, times, counts, channels (count, rate [Hz], seq gaps), metadata of a recording.

    ``damage`` collects what a damaged file did not let read (also under ``"damage"``).
    """
    damage = damage if damage is not None else Damage()
    with open(path, "rb") as f:
        scan = Scan(f, damage)
        header, schemas, channels, metadata, gaps = None, {}, {}, {}, SeqGaps()
        for r in scan:
            if isinstance(r, Header):
                header = r
            elif isinstance(r, Schema):
                schemas[r.id] = r
            elif isinstance(r, Channel):
                channels[r.id] = _ChannelStats(r, schemas.get(r.schema_id))
            elif isinstance(r, Message) and r.channel_id in channels:
                channels[r.channel_id].add(r, gaps)
            elif isinstance(r, Metadata):
                metadata[r.name] = dict(r.metadata)
    if header is None:
        raise ValueError(f"{path} is not an MCAP file ({scan.error or 'empty'})")
    stats = [c for c in channels.values() if c.count]
    start = min((c.first for c in stats), default=0)
    end = max((c.last for c in stats), default=0)
    return {
        "path": path, "finished": scan.finished, "error": scan.error,
        "profile": header.profile, "library": header.library,
        "messages": sum(c.count for c in stats), "start_ns": start, "end_ns": end,
        "duration": (end - start) * 1e-9, "chunks": dict(scan.chunks),
        "schemas": len(schemas), "channels": [c.row(gaps) for c in channels.values()],
        "gaps": sum(gaps.missing.values()), "metadata": metadata, "damage": list(damage.problems),
    }


def _time(ns: int) -> str:
    return datetime.fromtimestamp(ns * 1e-9, timezone.utc).isoformat(timespec="milliseconds") + f" ({ns * 1e-9:.3f})"


def format_info(d: dict[str, Any]) -> str:
    """``mcap info``-like text."""
    state = "finished" if d["finished"] else (
        f"UNFINISHED ({d['error'] or 'no footer'}): run `khepera recover {d['path']} OUT.mcap`")
    if d.get("damage"):
        state = f"DAMAGED ({len(d['damage'])} problem(s)); " + state
    chunks = ", ".join(f"{k or 'none'}: {n}" for k, n in d["chunks"].items()) or "none"
    lines = [f"file:        {d['path']} [{state}]", f"library:     {d['library']} (profile {d['profile'] or '-'})",
             f"messages:    {d['messages']}", f"duration:    {d['duration']:.3f} s",
             f"start:       {_time(d['start_ns'])}", f"end:         {_time(d['end_ns'])}",
             f"chunks:      {chunks}", f"seq gaps:    {d['gaps']} missing messages",
             f"channels:    {len(d['channels'])}"]
    width = max((len(c["topic"]) for c in d["channels"]), default=0)
    for c in d["channels"]:
        extra = "".join(f", {c[k]} {k}" for k in ("gaps", "invalid") if c[k])
        if c["count"] > 2 and c["rate"] > 0 and c["longest_silence"] > max(1.0, 5.0 / c["rate"]):
            extra += f", silent for {c['longest_silence']:.1f} s"
        schema = f"{c['schema']} [{c['schema_encoding'] or 'no schema'}]" if c["schema"] else "[no schema]"
        lines.append(f"  ({c['id']}) {c['topic']:<{width}}  {c['count']:>8} msgs ({c['rate']:8.2f} Hz)  "
                     f"{schema}  {c['encoding']}{extra}")
    if d["metadata"]:
        lines.append("metadata:")
        for name, values in d["metadata"].items():
            lines.append(f"  {name}: " + ", ".join(f"{k}={v}" for k, v in values.items()))
    return "\n".join(lines)


def per_key(d: dict[str, Any]) -> dict[str, int]:
    """Message counts per topic (channels of a topic summed)."""
    out: dict[str, int] = defaultdict(int)
    for c in d["channels"]:
        out[c["topic"]] += c["count"]
    return dict(out)
