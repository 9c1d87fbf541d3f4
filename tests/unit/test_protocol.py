import dataclasses
import math
from pathlib import Path

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from khepera import protocol as P
from khepera.protocol import docgen
from khepera.protocol.fields import specs
from tests.strategies import messages

ALL = P.TOPICS + P.REQUESTS
ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_round_trip(cls, data):
    msg = data.draw(messages(cls))
    assert P.decode(cls, P.encode(msg)) == P.validate(msg)


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
@settings(max_examples=50, deadline=None)
@given(payload=st.binary(max_size=200))
def test_random_bytes_only_raise_protocol_error(cls, payload):
    try:
        P.decode(cls, payload)
    except P.ProtocolError:
        pass


_leaf = st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=10) | st.binary(max_size=10)
_values = st.recursive(_leaf, lambda c: st.lists(c, max_size=9) | st.dictionaries(st.text(max_size=8), c, max_size=4),
                       max_leaves=20)


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
@settings(max_examples=50, deadline=None)
@given(data=st.data())
def test_random_maps_only_raise_protocol_error(cls, data):
    names = [n for n, _ in specs(cls)]
    known = st.sampled_from(names) if names else st.nothing()  # srv/params has no fields
    keys = known | st.text(max_size=8)
    base = P.to_dict(data.draw(messages(cls)))
    mutation = data.draw(st.dictionaries(keys, _values, max_size=len(names)))
    drop = data.draw(st.lists(known, max_size=2 if names else 0))
    wire = {k: v for k, v in {**base, **mutation}.items() if k not in drop}
    try:
        out = P.decode(cls, msgpack.packb(wire, use_bin_type=True))
    except P.ProtocolError:
        return
    assert isinstance(out, cls)


def test_missing_and_mistyped_fields_name_the_field():
    good = P.to_dict(P.WheelCommand(left=1, right=2, source="t"))
    with pytest.raises(P.ProtocolError, match="WheelCommand/1.left: missing"):
        P.decode(P.WheelCommand, msgpack.packb({k: v for k, v in good.items() if k != "left"}))
    for bad in (1.5, True, "3", None, math.nan):
        with pytest.raises(P.ProtocolError, match="right"):
            P.decode(P.WheelCommand, msgpack.packb({**good, "right": bad}))
    with pytest.raises(P.ProtocolError, match="outside"):
        P.decode(P.WheelCommand, msgpack.packb({**good, "right": 500}))


def test_stamp_and_seq_are_required_on_the_wire():
    wire = P.to_dict(P.Odometry(x=0, y=0, theta=0, v=0, omega=0))
    for name in ("stamp", "seq"):
        with pytest.raises(P.ProtocolError, match=name):
            P.decode(P.Odometry, msgpack.packb({k: v for k, v in wire.items() if k != name}))


def test_unknown_fields_are_ignored():
    wire = {**P.to_dict(P.Goal(id=1, x=0.1, y=0.2, tolerance=0.03, status="active")), "colour": "red"}
    assert P.decode(P.Goal, msgpack.packb(wire)).id == 1


def test_nan_is_rejected_everywhere_a_float_is():
    with pytest.raises(P.ProtocolError, match="finite"):
        P.encode(P.Odometry(x=math.nan, y=0, theta=0, v=0, omega=0))


def test_keys_and_lookup():
    assert P.key(P.Proximity, "k2") == "khepera/k2/sensors/proximity"
    assert P.message_type("khepera/k1/cmd/wheels") is P.WheelCommand
    assert P.message_type("khepera/x/stats/sim") is P.Stats
    assert P.resolve("odometry", "r") == "khepera/r/odometry"
    assert P.resolve("khepera/k1/goal") == "khepera/k1/goal"
    for bad in ("", "a/b", "k 1", "*"):
        with pytest.raises(P.ProtocolError):
            P.ns(bad)
    with pytest.raises(P.ProtocolError):
        P.message_type("khepera/k1/nothing")


def test_every_message_has_a_unique_schema_and_key():
    assert len({c.SCHEMA for c in ALL}) == len(ALL)
    assert len({c.SUFFIX for c in ALL}) == len(ALL)
    for cls in P.TOPICS:
        assert [n for n, _ in specs(cls)][:2] == ["stamp", "seq"]
        assert dataclasses.is_dataclass(cls)


def test_docs_protocol_md_is_current():
    committed = (ROOT / "docs" / "protocol.md").read_text(encoding="utf-8")
    assert committed == docgen.render(), "docs/protocol.md is stale: python -m khepera.protocol.docgen docs/protocol.md"


def _edges(s):
    """Values at, just beyond and far beyond a field's bounds, and non-finite ones (ints and floats)."""
    base = s.kind[:-2] if s.kind.endswith("[]") else s.kind
    edges = [math.nan, math.inf, -math.inf, 1e308, -1e308, 0, 0.0]
    for bound in (s.lo, s.hi):
        if bound is not None:
            edges += [bound, bound - 1, bound + 1, bound * 2 - 1, bound * 2 + 1, bound - 1e-6, bound + 1e-6]
    if base == "int":
        return st.sampled_from([int(v) for v in edges if math.isfinite(v) and v == int(v)] + [2**63, -(2**63) - 1])
    return st.sampled_from(edges) | st.floats()


def _within(s, v) -> bool:
    if isinstance(v, float) and not math.isfinite(v):
        return False
    return (s.lo is None or v >= s.lo) and (s.hi is None or v <= s.hi)


NUMERIC = [(cls, name, s) for cls in ALL for name, s in specs(cls) if s.kind in ("int", "float", "int[]", "float[]")]


@pytest.mark.parametrize("cls, name, s", NUMERIC, ids=lambda v: v.__name__ if isinstance(v, type) else str(v)[:20])
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_every_accepted_message_lies_within_every_declared_range(cls, name, s, data):
    """One field (or one element of an array field) set to an edge value: accepted only if within its range."""
    wire = P.to_dict(data.draw(messages(cls)))
    value = data.draw(_edges(s))
    if s.kind.endswith("[]"):
        if not wire[name]:
            return
        i = data.draw(st.integers(0, len(wire[name]) - 1))
        wire[name] = [*wire[name][:i], value, *wire[name][i + 1:]]
    else:
        wire[name] = value
    try:
        msg = P.from_dict(cls, wire)
    except P.ProtocolError:
        return
    for field, spec_ in specs(cls):
        got = getattr(msg, field)
        if spec_.kind in ("int", "float"):
            assert _within(spec_, got), (field, got)
        elif spec_.kind in ("int[]", "float[]"):
            assert all(_within(spec_, v) for v in got), (field, got)


@pytest.mark.parametrize("values", [(5000,) + (0,) * 7, (0,) * 7 + (-1,), (0, 1024, 0, 0, 0, 0, 0, 0)])
def test_an_out_of_range_proximity_element_is_refused(values):
    wire = P.to_dict(P.Proximity(values=(0,) * 8))
    wire["values"] = list(values)
    with pytest.raises(P.ProtocolError, match="values"):
        P.decode(P.Proximity, msgpack.packb(wire))
