"""The compiled validators at every edge of every field of every message: the same verdict, value and type as
the per-field reference check (``fields.check``), for decode (``values``) and encode (``wire``).

Deterministic and exhaustive where the hypothesis tests of test_compiled.py sample: each field of each class
is set, one at a time, to its range edges, one step outside them, the 64-bit limits, non-finite floats and
values of the wrong type; each element of an array likewise, at every position. A fast test that is laxer
than the reference (a bound dropped, an element not checked) accepts a value the reference refuses.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import types
from collections import OrderedDict

import pytest

from khepera import protocol as P
from khepera.protocol.compiled import compiled
from khepera.protocol.fields import INT64, check, specs

from .test_compiled import outcome, reference

ALL = P.TOPICS + P.REQUESTS
WRONG = (None, "x", b"x", [], {}, True, 1, 1.5)  # each kind refuses most of these; the reference says which


def typed(value):
    """A value with the type of every part, so that 1, 1.0, True and (1,), [1] compare unequal."""
    if isinstance(value, dict):
        return {k: typed(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value).__name__, [typed(v) for v in value]
    return type(value).__name__, value


def scalar_edges(kind: str, s) -> list:
    if kind == "int":
        lo, hi = (INT64[0] if s.lo is None else int(s.lo)), (INT64[1] if s.hi is None else int(s.hi))
        return [lo, hi, lo - 1, hi + 1, INT64[0] - 1, INT64[1] + 1, 0, *WRONG]
    if kind == "float":
        out = [0.0, 2, -3, sys.float_info.max, -sys.float_info.max, math.inf, -math.inf, math.nan, *WRONG]
        for b in (s.lo, s.hi):
            if b is not None:
                out += [float(b), math.nextafter(b, -math.inf), math.nextafter(b, math.inf), int(b)]
        return out
    if kind == "bool":
        return [False, True, 0, 1, None]
    if kind == "enum":
        return [*s.choices, "not-a-choice", *WRONG]
    if kind == "map":
        return [{}, {"a": 1}, {1: 2}, *WRONG]
    return ["", "a", *WRONG]  # str


def valid(kind: str, s):
    """A value every check accepts (in range, of the field's kind)."""
    if kind.endswith("[]"):
        return [valid(kind[:-2], s)] * (s.length or 2)
    if kind in ("int", "float"):
        v = 0 if s.lo is None else s.lo
        return int(v) if kind == "int" else float(v)
    return {"bool": False, "str": "", "enum": s.choices[0] if s.choices else "", "map": {}}[kind]


def field_edges(s) -> list:
    if not s.kind.endswith("[]"):
        return scalar_edges(s.kind, s)
    base, good = s.kind[:-2], valid(s.kind, s)
    n = len(good)
    out = [good, tuple(good), good[:-1], good + good[:1], [], 5, "ab", None]
    every = scalar_edges(base, s)
    few = every[2:4] + [True, "x"] if base == "int" else [math.inf, math.nan, True, "x"]  # outside, wrong type
    for k in range(n):  # every edge at the ends, the essential ones in between
        out += [good[:k] + [e] + good[k + 1:] for e in (every if k in (0, n - 1) else few)]
    return out


def base_map(cls) -> dict:
    return {name: valid(s.kind, s) for name, s in specs(cls)}


def _cases():
    for cls in ALL:
        for name, s in specs(cls):
            yield pytest.param(cls, name, s, id=f"{cls.__name__}.{name}")


CASES = list(_cases())


def wire_reference(cls, values: dict) -> dict:
    out = reference(cls, values)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}


@pytest.mark.parametrize("cls, name, s", CASES)
def test_every_edge_of_every_field_decodes_and_encodes_as_the_reference(cls, name, s):
    fast, base = compiled(cls), base_map(cls)
    for value in field_edges(s):
        wire = dict(base, **{name: value})
        got, want = outcome(fast.values, wire), outcome(reference, cls, wire)
        assert typed(got) == typed(want), (name, value)
        got = outcome(fast.wire, types.SimpleNamespace(**wire), None)
        assert typed(got) == typed(outcome(wire_reference, cls, wire)), (name, value)


@pytest.mark.parametrize("cls, name, s", CASES)
def test_an_absent_field_is_missing_or_its_default(cls, name, s):
    wire = base_map(cls)
    del wire[name]
    got, want = outcome(compiled(cls).values, wire), outcome(reference, cls, wire)
    assert typed(got) == typed(want)
    assert (got[0] == "error") == s.required


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_a_map_of_another_type_is_read_and_a_non_map_refused(cls):
    fast = compiled(cls)
    assert typed(fast.values(OrderedDict(base_map(cls)))) == typed(reference(cls, base_map(cls)))
    for data in ([], None, "x", 1):
        with pytest.raises(P.ProtocolError, match=f"expected a map, got {type(data).__name__}") as exc:
            fast.values(data)
        assert exc.value.schema == getattr(cls, "SCHEMA", cls.__name__)


def test_encode_replaces_seq_only_when_given():
    fast = compiled(P.Proximity)
    msg = P.Proximity(stamp=1.0, seq=3, values=(1,) * 8)
    assert fast.wire(msg, None)["seq"] == 3 and fast.wire(msg, 9)["seq"] == 9
    assert fast.wire(msg, None)["values"] == [1] * 8 and type(fast.wire(msg, None)["values"]) is list


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_build_makes_the_message_the_constructor_makes(cls):
    values = reference(cls, base_map(cls))
    built = compiled(cls).build(values)
    assert type(built) is cls and built == cls(**values)
    assert {f.name: getattr(built, f.name) for f in dataclasses.fields(cls)} == dataclasses.asdict(cls(**values))


@pytest.fixture
def slow_calls(monkeypatch):
    """Count the calls of the slow check by validators compiled while the test runs."""
    from khepera.protocol import compiled as module

    calls = []

    def spy(schema, name, s, value):
        calls.append((schema, name))
        return check(schema, name, s, value)

    monkeypatch.setattr(module, "check", spy)
    compiled.cache_clear()
    yield calls
    compiled.cache_clear()  # the next tests compile with the real check


def edge_maps(cls):
    """The base map, then each field at its lower and upper range edge (valid values in normal form)."""
    yield base_map(cls)
    for name, s in specs(cls):
        kind = s.kind[:-2] if s.kind.endswith("[]") else s.kind
        if kind not in ("int", "float"):
            continue
        for b, inf in ((s.lo, INT64[0]), (s.hi, INT64[1])):
            v = (inf if b is None else int(b)) if kind == "int" else (sys.float_info.max * (1 if inf > 0 else -1)
                                                                      if b is None else float(b))
            yield dict(base_map(cls), **{name: [v] * len(base_map(cls)[name]) if kind != s.kind else v})


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_valid_values_in_normal_form_never_take_the_slow_check(cls, slow_calls):
    fast = compiled(cls)
    for wire in edge_maps(cls):
        assert typed(fast.values(wire)) == typed(reference(cls, wire))
        fast.wire(types.SimpleNamespace(**wire), None)
    assert [c for c in slow_calls if not dict(specs(cls))[c[1]].kind == "map"] == []  # maps have no fast test


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_build_of_a_plain_message_does_not_run_init(cls, monkeypatch):
    values = reference(cls, base_map(cls))
    want = cls(**values)

    def no_init(self, *args, **kwargs):
        raise AssertionError("the plain build must not call __init__")

    monkeypatch.setattr(cls, "__init__", no_init)
    assert compiled(cls).build(values) == want


def test_build_of_a_slotted_message_goes_through_init():
    from khepera.protocol.fields import spec

    @dataclasses.dataclass(frozen=True, slots=True)
    class Slotted:
        a: int = spec("int", "a digit", lo=0, hi=9)

    assert compiled(Slotted).build({"a": 3}) == Slotted(a=3)
    with pytest.raises(P.ProtocolError) as exc:  # a class without SCHEMA is named by its class name
        compiled(Slotted).values({"a": 10})
    assert (exc.value.schema, exc.value.field) == ("Slotted", "a")


def test_the_reference_check_takes_the_64_bit_limits_and_says_why_a_map_is_refused():
    from khepera.protocol.fields import Spec

    plain = Spec("int", "an int without a declared range")
    assert check("S", "i", plain, INT64[0]) == INT64[0] and check("S", "i", plain, INT64[1]) == INT64[1]
    for outside in (INT64[0] - 1, INT64[1] + 1):
        with pytest.raises(P.ProtocolError, match="does not fit in 64 bits"):
            check("S", "i", plain, outside)
    with pytest.raises(P.ProtocolError, match="expected a map with string keys$"):
        check("S", "m", Spec("map", "a map"), {1: 2})
