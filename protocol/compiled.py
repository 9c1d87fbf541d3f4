"""Per-schema validators compiled once from the field specs: the hot path of encode and decode.

For each message or request class, :func:`compiled` builds (with ``exec``,
once per class) two straight-line functions from its :class:`~.fields.Spec`
list, so that a valid value costs one type test and one range test per field
and no per-field Python dispatch:

- ``values(data)``: a wire map to the validated, normalised field values
  (unknown keys ignored, arrays as tuples, ints accepted for floats);
- ``wire(msg, seq)``: a constructed message to the validated wire map (arrays
  as lists), with ``seq`` replaced when given.

Any value that fails the fast test goes to :func:`~.fields.check`, which
either accepts it (e.g. a tuple where a list was expected) or raises the same
``ProtocolError`` as before, so errors are unchanged.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from collections.abc import Callable
from typing import Any, NamedTuple

from khepera.protocol.errors import ProtocolError
from khepera.protocol.fields import INT64, check, specs

_MISSING = object()


class Compiled(NamedTuple):
    values: Callable[[Any], dict[str, Any]]  # every field: absent optional ones take their default
    wire: Callable[[Any, Any], dict[str, Any]]
    build: Callable[[dict[str, Any]], Any]  # the message from ``values``' output


def _bounds(s) -> tuple[float, float]:
    lo = -sys.float_info.max if s.lo is None else s.lo  # finite bounds: inf and NaN fail the fast test
    hi = sys.float_info.max if s.hi is None else s.hi
    if s.kind in ("int", "int[]"):
        lo, hi = max(lo, INT64[0]), min(hi, INT64[1])
    return lo, hi


def _fast_test(i: int, s) -> str | None:
    """A Python expression true when ``v`` is valid and already in its normal form (None: always slow)."""
    lo, hi = f"lo{i}", f"hi{i}"
    if s.kind == "int":
        return f"type(v) is int and {lo} <= v <= {hi}"
    if s.kind == "float":
        return f"type(v) is float and {lo} <= v <= {hi}"
    if s.kind == "bool":
        return "type(v) is bool"
    if s.kind == "str":
        return "type(v) is str"
    if s.kind == "enum":
        return f"type(v) is str and v in choices{i}"
    if s.kind in ("int[]", "float[]"):
        base = s.kind[:-2]
        head = "(type(v) is list or type(v) is tuple)"
        if s.length is not None and s.length <= 16:  # unrolled: no generator per message
            items = " and ".join(f"type(v[{k}]) is {base} and {lo} <= v[{k}] <= {hi}" for k in range(s.length))
            return f"{head} and len(v) == {s.length}" + (f" and {items}" if items else "")
        n = "" if s.length is None else f"len(v) == {s.length} and "
        return f"{head} and {n}all(type(x) is {base} and {lo} <= x <= {hi} for x in v)"
    return None


def _field_lines(i: int, name: str, s, source: str, required: bool, arrays_as: str) -> list[str]:
    """Lines that validate ``source`` into ``out[name]`` (an absent optional field takes ``default{i}()``)."""
    lines = [f"    v = {source}"]
    indent = "    "
    if source.startswith("data.get"):
        if required:
            lines.append(f"    if v is MISSING: raise ProtocolError('missing', schema=SCHEMA, field={name!r})")
        else:
            lines += [f"    if v is MISSING: out[{name!r}] = default{i}()", "    else:"]
            indent = "        "
    test = _fast_test(i, s)
    arr = s.kind.endswith("[]")
    fast = f"{arrays_as}(v)" if arr else "v"
    slow = f"slow{i}(v)" if not arr or arrays_as == "tuple" else f"list(slow{i}(v))"
    if test is None:
        lines.append(f"{indent}out[{name!r}] = {slow}")
    else:
        lines.append(f"{indent}out[{name!r}] = {fast} if {test} else {slow}")
    return lines


def _default(f: dataclasses.Field) -> Callable[[], Any]:
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory
    return lambda d=f.default: d


def _builder(cls: type) -> Callable[[dict[str, Any]], Any]:
    """Construct ``cls`` from a complete field map: without ``__init__`` when that is safe (frozen
    dataclasses whose every field has a spec and no ``__post_init__``), else through it."""
    plain = (not hasattr(cls, "__post_init__") and not hasattr(cls, "__slots__")
             and len(dataclasses.fields(cls)) == len(specs(cls)))
    if not plain:
        return lambda values: cls(**values)
    new = object.__new__

    def build(values: dict[str, Any]) -> Any:
        msg = new(cls)
        msg.__dict__.update(values)
        return msg

    return build


def _build(cls: type) -> Compiled:
    schema = getattr(cls, "SCHEMA", cls.__name__)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    env: dict[str, Any] = {"MISSING": _MISSING, "ProtocolError": ProtocolError, "SCHEMA": schema}
    dec = ["def values(data):",
           "    if type(data) is not dict:",
           "        if not isinstance(data, dict):",
           "            raise ProtocolError(f'expected a map, got {type(data).__name__}', schema=SCHEMA)",
           "        data = dict(data)",
           "    out = {}"]
    enc = ["def wire(msg, seq):", "    out = {}"]
    for i, (name, s) in enumerate(specs(cls)):
        env[f"lo{i}"], env[f"hi{i}"] = _bounds(s)
        env[f"choices{i}"] = frozenset(s.choices)
        env[f"slow{i}"] = functools.partial(check, schema, name, s)
        env[f"default{i}"] = _default(fields[name])
        dec += _field_lines(i, name, s, f"data.get({name!r}, MISSING)", s.required, "tuple")
        source = f"msg.{name}" if name != "seq" else "msg.seq if seq is None else seq"
        enc += _field_lines(i, name, s, source, True, "list")
    dec.append("    return out")
    enc.append("    return out")
    exec("\n".join(dec) + "\n\n" + "\n".join(enc), env)  # noqa: S102 - source built above from the specs only
    return Compiled(env["values"], env["wire"], _builder(cls))


@functools.cache
def compiled(cls: type) -> Compiled:
    """The compiled validators of ``cls`` (built on first use)."""
    return _build(cls)
