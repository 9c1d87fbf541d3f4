"""Field specifications: type, unit and range of each wire field, and their check.

A message field is a dataclass field whose metadata holds a :class:`Spec`
(made with :func:`spec`). The spec is the single source for validation,
JSON schemas and the generated ``docs/protocol.md``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

from khepera.protocol.errors import ProtocolError

KINDS = ("int", "float", "bool", "str", "enum", "int[]", "float[]", "map")
INT64 = (-(2**63), 2**63 - 1)


@dataclass(frozen=True)
class Spec:
    """What a field may hold. ``lo``/``hi`` are inclusive bounds."""

    kind: str
    doc: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()
    length: int | None = None
    required: bool = True

    def describe_range(self) -> str:
        if self.kind == "enum":
            return " / ".join(self.choices)
        if self.lo is None and self.hi is None:
            return "finite" if self.kind.startswith("float") else ""
        lo = "" if self.lo is None else _fmt(self.lo)
        hi = "" if self.hi is None else _fmt(self.hi)
        return f"{lo} .. {hi}"

    def type_name(self) -> str:
        if self.kind.endswith("[]"):
            base = self.kind[:-2]
            return f"array[{self.length}] of {base}" if self.length else f"array of {base}"
        if self.kind == "enum":
            return "str (enum)"
        return self.kind


def _fmt(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else f"{v:g}"


def spec(kind: str, doc: str, *, default: Any = dataclasses.MISSING, required: bool | None = None, **kw: Any) -> Any:
    """A dataclass field carrying a :class:`Spec`; optional on the wire when given a default
    (unless ``required=True``: then the default only serves constructors in code)."""
    assert kind in KINDS, f"unknown field kind {kind!r}; use one of {KINDS}"
    s = Spec(kind, doc, required=default is dataclasses.MISSING if required is None else required, **kw)
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda d=default: type(d)(d), metadata={"spec": s})
    return dataclasses.field(default=default, metadata={"spec": s})


@functools.cache
def specs(cls: type) -> tuple[tuple[str, Spec], ...]:
    """The (name, spec) pairs of a message class, in declaration order."""
    return tuple((f.name, f.metadata["spec"]) for f in dataclasses.fields(cls) if "spec" in f.metadata)


def check(schema: str, name: str, s: Spec, value: Any) -> Any:
    """Return ``value`` normalised (tuples for arrays) or raise ProtocolError."""
    if s.kind.endswith("[]"):
        if not isinstance(value, (list, tuple)):
            raise ProtocolError(f"expected an array, got {type(value).__name__}", schema=schema, field=name)
        if s.length is not None and len(value) != s.length:
            raise ProtocolError(f"expected {s.length} items, got {len(value)}", schema=schema, field=name)
        base = s.kind[:-2]
        return tuple(_check_scalar(schema, f"{name}[{i}]", base, s, v) for i, v in enumerate(value))
    if s.kind == "map":
        if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
            raise ProtocolError("expected a map with string keys", schema=schema, field=name)
        return value
    return _check_scalar(schema, name, s.kind, s, value)


def _check_scalar(schema: str, name: str, kind: str, s: Spec, value: Any) -> Any:
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ProtocolError(f"expected an int, got {type(value).__name__}", schema=schema, field=name)
        if not INT64[0] <= value <= INT64[1]:
            raise ProtocolError(f"{value} does not fit in 64 bits", schema=schema, field=name)
    elif kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ProtocolError(f"expected a number, got {type(value).__name__}", schema=schema, field=name)
        value = float(value)
        if not math.isfinite(value):
            raise ProtocolError(f"expected a finite number, got {value}", schema=schema, field=name)
    elif kind == "bool":
        if not isinstance(value, bool):
            raise ProtocolError(f"expected a bool, got {type(value).__name__}", schema=schema, field=name)
        return value
    elif kind in ("str", "enum"):
        if not isinstance(value, str):
            raise ProtocolError(f"expected a string, got {type(value).__name__}", schema=schema, field=name)
        if kind == "enum" and value not in s.choices:
            raise ProtocolError(f"{value!r} is not one of {list(s.choices)}", schema=schema, field=name)
        return value
    if s.lo is not None and value < s.lo or s.hi is not None and value > s.hi:
        raise ProtocolError(f"{value} is outside {s.describe_range()}", schema=schema, field=name)
    return value


def json_type(s: Spec) -> dict[str, Any]:
    """The JSON-schema fragment of one field."""
    scalar = {"int": "integer", "float": "number", "bool": "boolean", "str": "string", "enum": "string"}
    if s.kind.endswith("[]"):
        item: dict[str, Any] = {"type": scalar[s.kind[:-2]]}
        _bounds(item, s)
        out: dict[str, Any] = {"type": "array", "items": item}
        if s.length is not None:
            out["minItems"] = out["maxItems"] = s.length
    elif s.kind == "map":
        out = {"type": "object"}
    else:
        out = {"type": scalar[s.kind]}
        if s.kind == "enum":
            out["enum"] = list(s.choices)
        _bounds(out, s)
    out["description"] = s.doc + (f" [{s.unit}]" if s.unit else "")
    return out


def _bounds(out: dict[str, Any], s: Spec) -> None:
    if s.lo is not None:
        out["minimum"] = s.lo
    if s.hi is not None:
        out["maximum"] = s.hi
