"""Generate ``docs/protocol.md`` from the message and request definitions.

``python -m khepera.protocol.docgen docs/protocol.md`` writes it; the test
suite fails when the committed file differs from what this produces.
"""

from __future__ import annotations

import sys

from khepera.protocol.fields import specs
from khepera.protocol.graph import GRAPH, describe_topic, servers
from khepera.protocol.messages import TOPICS
from khepera.protocol.requests import REQUESTS

HEADER = """# Wire protocol reference

Generated from `protocol/messages.py`, `protocol/requests.py` and `protocol/graph.py` by
`python -m khepera.protocol.docgen docs/protocol.md`; do not edit by hand.
The contract itself (transport, liveliness, safety) is `PROTOCOL.md`; this is
its full, current field reference.

- Keys are `khepera/<robot>/<suffix>`; `<robot>` defaults to `k1` (`--robot`).
- Payloads are msgpack maps with string keys; the zenoh encoding is
  `application/msgpack` with the schema name as its schema.
- Decoding checks presence, type and range of every field below and raises
  `ProtocolError`; fields not listed are ignored (the contract only adds fields).
  Ints must be msgpack ints (not bools, not floats); floats must be finite.
- Liveliness: every service declares `khepera/<robot>/alive/<service>`.
- Services reply `{"ok": true, ...}` or `{"ok": false, "error": "..."}`; every reply from a service names it in `service`.
"""


def _table(cls) -> list[str]:
    rows = ["| field | type | unit | range | required | meaning |", "|---|---|---|---|---|---|"]
    for name, s in specs(cls):
        rows.append(f"| `{name}` | {s.type_name()} | {s.unit} | {s.describe_range()} | "
                    f"{'yes' if s.required else 'no'} | {s.doc} |")
    return rows


def _names(classes) -> str:
    return ", ".join(f"`{c.SUFFIX}`" for c in classes) or "-"


def _dataflow() -> list[str]:
    rows = ["## Dataflow (`protocol/graph.py`)", "", "| service | subscribes | publishes | serves | what |",
            "|---|---|---|---|---|"]
    for n in GRAPH:
        takes = "every key" if n.name == "recorder" else _names(n.inputs)
        rows.append(f"| `{n.name}` | {takes} | {_names(n.outputs)} | {_names(n.serves)} | {n.doc} |")
    return rows + ["", "Every service also publishes its counters on `stats/<service>` once a second.", ""]


def render() -> str:
    out = [HEADER, *_dataflow(), "## Topics", "", "| key | schema | publishers → subscribers |", "|---|---|---|"]
    for cls in TOPICS:
        out.append(f"| `<ns>/{cls.SUFFIX}` | `{cls.SCHEMA}` | {describe_topic(cls)} |")
    for cls in TOPICS:
        out += ["", f"### `{cls.SUFFIX}` — `{cls.SCHEMA}`", "", cls.DOC, ""] + _table(cls)
    out += ["", "## Services (queryables)", "", "| key | request schema | served by |", "|---|---|---|"]
    for cls in REQUESTS:
        out.append(f"| `<ns>/{cls.SUFFIX}` | `{cls.SCHEMA}` | {', '.join(servers(cls))} |")
    for cls in REQUESTS:
        out += ["", f"### `{cls.SUFFIX}` — `{cls.SCHEMA}`", "", cls.DOC, ""] + _table(cls)
    return "\n".join(out) + "\n"


def main(argv: list[str]) -> int:
    text = render()
    if len(argv) > 1:
        with open(argv[1], "w", encoding="utf-8") as f:
            f.write(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
