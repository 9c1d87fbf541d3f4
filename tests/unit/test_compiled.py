"""The compiled validators accept, normalise and refuse exactly what the per-field reference check does."""

import dataclasses

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from khepera import protocol as P
from khepera.protocol.compiled import compiled
from khepera.protocol.fields import check, specs
from tests.strategies import messages, value_for

ALL = P.TOPICS + P.REQUESTS


def reference(cls, data):
    """The field-by-field reading of a wire map: ``fields.check`` on each present field, defaults for the rest."""
    schema = getattr(cls, "SCHEMA", cls.__name__)
    if not isinstance(data, dict):
        raise P.ProtocolError(f"expected a map, got {type(data).__name__}", schema=schema)
    defaults = {f.name: f for f in dataclasses.fields(cls)}
    out = {}
    for name, s in specs(cls):
        if name in data:
            out[name] = check(schema, name, s, data[name])
        elif s.required:
            raise P.ProtocolError("missing", schema=schema, field=name)
        else:
            f = defaults[name]
            out[name] = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
    return out


def outcome(fn, *args):
    try:
        return "ok", fn(*args)
    except P.ProtocolError as exc:
        return "error", str(exc)


def _wire_maps(cls):
    """Valid maps with each field sometimes replaced by junk, dropped, or at a range edge."""
    junk = (st.none() | st.booleans() | st.integers(-(2**64), 2**64) | st.floats() | st.text(max_size=4)
            | st.lists(st.integers(-2000, 2000) | st.floats(), max_size=9))
    fields = {name: st.one_of(value_for(s).map(lambda v: list(v) if isinstance(v, tuple) else v), junk)
              for name, s in specs(cls)}
    return st.fixed_dictionaries({}, optional=fields)


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_values_agree_with_the_reference(cls, data):
    wire = data.draw(_wire_maps(cls))
    assert outcome(compiled(cls).values, wire) == outcome(reference, cls, wire)


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_built_message_equals_the_constructed_one(cls, data):
    msg = data.draw(messages(cls))
    values = reference(cls, P.to_dict(msg))
    built = compiled(cls).build(compiled(cls).values(P.to_dict(msg)))
    assert built == cls(**values) and type(built) is cls


def test_array_element_out_of_range_is_refused():
    """Positive control of the unrolled array test: one bad element among eight valid ones."""
    good = {"stamp": 1.0, "seq": 0, "values": [0] * 8}
    assert compiled(P.Proximity).values(good)["values"] == (0,) * 8
    for i, bad in enumerate((5000, -1, 1.5, True)):
        wire = dict(good, values=[0] * i + [bad] + [0] * (7 - i))
        with pytest.raises(P.ProtocolError, match=r"values\[\d\]"):
            compiled(P.Proximity).values(wire)


def test_encode_refuses_what_decode_refuses():
    with pytest.raises(P.ProtocolError, match="values"):
        P.encode(P.Proximity(stamp=1.0, values=(0,) * 7 + (1024,)))
    with pytest.raises(P.ProtocolError, match="stamp"):
        P.encode(P.Odometry(stamp=float("nan"), x=0.0, y=0.0, theta=0.0, v=0.0, omega=0.0))
    assert P.decode(P.Proximity, P.encode(P.Proximity(stamp=1, values=(1,) * 8), seq=7)).seq == 7
