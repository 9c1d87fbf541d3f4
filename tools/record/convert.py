"""``khepera convert``: a recording rewritten as json + jsonschema, with the standard Foxglove channels.

Every message goes through the recorder again (same channels, schemas, seq and
stamps), with its original ``log_time``; metadata records are carried over. The
Foxglove channels of the input (if any) are rebuilt, not copied.
"""

from __future__ import annotations

import os

from khepera.protocol import ProtocolError
from khepera.protocol.errors import KheperaError

from khepera.tools.record.reader import iter_messages, read_metadata, to_msgpack
from khepera.tools.record.writer import Recorder, RecordError


class ConvertError(KheperaError):
    """The input cannot be read or the output cannot be written."""


def convert(src: str, dst: str, *, arena: str | None = None, foxglove: bool = True) -> str:
    """Write ``dst`` from ``src``; returns a one-line report."""
    from khepera.tools.record.foxglove import FoxgloveMapper

    if os.path.abspath(src) == os.path.abspath(dst):
        raise ConvertError("write the converted recording to another file")
    try:
        meta = read_metadata(src)
    except (ValueError, OSError) as exc:
        raise ConvertError(f"cannot read {src}: {exc}") from None
    meta.pop("recording", None)  # the recorder writes its own
    meta.setdefault("run", {})["converted_from"] = src
    mapper = FoxgloveMapper(_arena(arena or meta["run"].get("arena"))) if foxglove else None
    try:
        rec = Recorder(dst, json=True, metadata=meta, foxglove=mapper)
    except RecordError as exc:
        raise ConvertError(str(exc)) from None
    try:
        skipped = _copy(src, rec)
        summary = rec.close()
    except (RecordError, ValueError, OSError) as exc:
        raise ConvertError(f"converting {src} failed: {exc}") from None
    finally:
        try:
            rec.close()  # idempotent; finishes the file if reading the input failed
        except RecordError:
            pass
    return f"{dst}: {summary.messages} messages as json" + (" with the Foxglove channels" if mapper else "") + \
        f", {skipped} not carried over (Foxglove channels are rebuilt), {summary.invalid} invalid kept raw"


def _copy(src: str, rec: Recorder) -> int:
    """Every message of ``src`` through ``rec`` with its log time; returns how many were not carried over."""
    skipped = 0
    for log_time, key, schema, encoding, payload in iter_messages(src):
        try:
            wire = to_msgpack(schema, encoding, payload)
        except ProtocolError:  # a Foxglove channel of the input, or a corrupt json message
            skipped += 1
            continue
        rec.on_sample(key, wire, schema or None, log_time)
    return skipped


def _arena(name: str | None):
    if not name:
        return None
    from khepera.sim.arena import load_arena

    try:
        return load_arena(name)
    except (FileNotFoundError, ValueError, KeyError, TypeError) as exc:
        raise ConvertError(f"cannot load the arena {name!r}: {exc}") from None
