"""The codec's helpers (overrides, replies, plain maps, size limit) and the field specs' own behaviour
(required and default, range text, type names, JSON-schema fragments), each against hand-written values."""

from __future__ import annotations

import dataclasses

import msgpack
import pytest

from khepera import protocol as P
from khepera.protocol import codec
from khepera.protocol.fields import Spec, check, json_type, spec, specs


def wire(payload: bytes):
    return msgpack.unpackb(payload, raw=False)


# ---- encode with overrides ---------------------------------------------------------

def test_encode_override_replaces_fields_and_seq():
    msg = P.WheelCommand(stamp=1.0, seq=4, left=1, right=2, source="me")
    assert wire(P.encode(msg, seq=7, left=-3)) == {"stamp": 1.0, "seq": 7, "left": -3, "right": 2, "source": "me"}
    assert wire(P.encode(msg, right=5))["seq"] == 4  # no seq given: the message's own


def test_encode_override_is_validated_and_arrays_go_as_lists():
    msg = P.Proximity(stamp=0.0, values=(0,) * 8)
    assert wire(P.encode(msg, values=(1, 2, 3, 4, 5, 6, 7, 8)))["values"] == [1, 2, 3, 4, 5, 6, 7, 8]
    with pytest.raises(P.ProtocolError) as err:
        P.encode(msg, values=(0,) * 7 + (5000,))
    assert err.value.field == "values[7]"
    with pytest.raises(P.ProtocolError):
        P.encode(P.WheelCommand(left=0, right=0), left=128)


def test_encode_refuses_what_msgpack_cannot_hold():
    with pytest.raises(P.ProtocolError, match="cannot pack"):
        P.encode(P.Stats(service="x", counters={"k": object()}))


def test_checked_normalises_a_wire_map():
    data = {"stamp": 1, "seq": 0, "values": [1] * 8}
    assert codec.checked(P.Proximity, data) == {"stamp": 1.0, "seq": 0, "values": (1,) * 8}


def test_to_dict_and_validate_and_replace():
    msg = P.Proximity(stamp=2.0, values=[3] * 8)
    assert codec.to_dict(P.Proximity(stamp=2.0, values=(3,) * 8)) == {"stamp": 2.0, "seq": 0, "values": [3] * 8}
    assert P.validate(msg).values == (3,) * 8
    moved = codec.replace(P.WheelCommand(left=1, right=1), left=4)
    assert (moved.left, moved.right) == (4, 1)


# ---- plain maps and replies ------------------------------------------------------------

def test_pack_and_replies():
    assert wire(codec.pack({"a": [1, 2]})) == {"a": [1, 2]}
    with pytest.raises(P.ProtocolError, match="cannot pack"):
        codec.pack({"a": object()})
    assert wire(codec.reply_ok(path="m.npz")) == {"ok": True, "path": "m.npz"}
    assert wire(codec.reply_error("no map")) == {"ok": False, "error": "no map"}
    assert codec.decode_reply(codec.reply_ok(n=1)) == {"ok": True, "n": 1}
    assert codec.decode_reply(codec.reply_error("e")) == {"ok": False, "error": "e"}


@pytest.mark.parametrize("reply", [[True], {"ok": 1}, {"error": "x"}, "ok"])
def test_a_reply_must_be_a_map_with_a_bool_ok(reply):
    with pytest.raises(P.ProtocolError, match="bool 'ok'"):
        codec.decode_reply(codec.pack(reply))


def test_unpack_limits_the_size_and_takes_buffers():
    assert codec.unpack(bytearray(codec.pack({"a": 1}))) == {"a": 1}
    assert codec.unpack(memoryview(codec.pack([1]))) == [1]
    assert codec.unpack(codec.pack("x" * (codec.MAX_PAYLOAD - 8))) == "x" * (codec.MAX_PAYLOAD - 8)
    with pytest.raises(P.ProtocolError, match="exceeds"):
        codec.unpack(b"\x00" * (codec.MAX_PAYLOAD + 1))


def test_decode_errors_name_the_schema():
    with pytest.raises(P.ProtocolError) as err:
        P.decode(P.WheelCommand, b"\xc1")
    assert err.value.schema == "khepera.WheelCommand/1"
    with pytest.raises(P.ProtocolError) as err:
        P.decode(P.WheelCommand, codec.pack({"stamp": 0.0, "seq": 0, "left": 1}))
    assert (err.value.schema, err.value.field) == ("khepera.WheelCommand/1", "right")


# ---- field specs ----------------------------------------------------------------------

def sample_class() -> type:
    """Built inside each test, so that spec() runs under the test (mutation runs fork after the imports)."""

    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Sample:
        a: int = spec("int", "an int", unit="m", lo=0, hi=5)
        b: str = spec("str", "optional", default="x")
        c: float = spec("float", "required on the wire, defaulted in code", default=0.0, required=True)
        d: tuple = spec("int[]", "a list default", default=[1, 2], length=2, lo=-1, hi=9)
        m: dict = spec("map", "a map default", default={"k": 1})
        e: str = spec("enum", "a choice", choices=("p", "q"), default="p", required=False)

    return Sample


def test_spec_sets_required_and_defaults():
    Sample = sample_class()
    s = dict(specs(sample_class()))
    assert [n for n, _ in specs(Sample)] == ["a", "b", "c", "d", "m", "e"]
    assert (s["a"].required, s["b"].required, s["c"].required, s["d"].required, s["e"].required) == \
        (True, False, True, False, False)
    assert (s["a"].kind, s["a"].doc, s["a"].unit, s["a"].lo, s["a"].hi) == ("int", "an int", "m", 0, 5)
    one, two = Sample(a=1), Sample(a=1)
    assert (one.b, one.c, one.d, one.m, one.e) == ("x", 0.0, [1, 2], {"k": 1}, "p")
    assert one.d is not two.d and one.m is not two.m  # a fresh list and map per instance
    assert type(one.d) is list and type(one.m) is dict
    with pytest.raises(AssertionError, match="unknown field kind"):
        spec("complex", "no such kind")


def test_describe_range_and_type_name():
    assert Spec("enum", "", choices=("a", "b")).describe_range() == "a / b"
    assert Spec("float", "").describe_range() == "finite"
    assert Spec("float[]", "").describe_range() == "finite"
    assert Spec("int", "").describe_range() == ""
    assert Spec("int", "", lo=0, hi=5).describe_range() == "0 .. 5"
    assert Spec("float", "", lo=0.25).describe_range() == "0.25 .. "
    assert Spec("float", "", hi=2.0).describe_range() == " .. 2"
    assert Spec("int[]", "", length=8).type_name() == "array[8] of int"
    assert Spec("float[]", "").type_name() == "array of float"
    assert Spec("enum", "").type_name() == "str (enum)"
    assert Spec("bool", "").type_name() == "bool"


def test_json_type_fragments():
    s = dict(specs(sample_class()))
    assert json_type(s["a"]) == {"type": "integer", "minimum": 0, "maximum": 5, "description": "an int [m]"}
    assert json_type(s["b"]) == {"type": "string", "description": "optional"}
    assert json_type(s["d"]) == {"type": "array", "items": {"type": "integer", "minimum": -1, "maximum": 9},
                                 "minItems": 2, "maxItems": 2, "description": "a list default"}
    assert json_type(s["m"]) == {"type": "object", "description": "a map default"}
    assert json_type(s["e"]) == {"type": "string", "enum": ["p", "q"], "description": "a choice"}
    assert json_type(Spec("float[]", "f", hi=1.0)) == {"type": "array", "items": {"type": "number", "maximum": 1.0},
                                                      "description": "f"}
    assert json_type(Spec("bool", "b")) == {"type": "boolean", "description": "b"}


def test_check_maps_and_arrays():
    s = dict(specs(sample_class()))
    assert check("S", "m", s["m"], {"k": 1}) == {"k": 1}
    for bad in ([1], {1: 2}):
        with pytest.raises(P.ProtocolError, match="string keys"):
            check("S", "m", s["m"], bad)
    assert check("S", "d", s["d"], [0, 9]) == (0, 9)
    with pytest.raises(P.ProtocolError, match="expected an array, got int"):
        check("S", "d", s["d"], 3)
    with pytest.raises(P.ProtocolError, match="expected 2 items, got 3"):
        check("S", "d", s["d"], [0, 0, 0])
    with pytest.raises(P.ProtocolError, match="10 is outside -1 .. 9") as err:
        check("S", "d", s["d"], [0, 10])
    assert err.value.field == "d[1]"


def test_check_scalars():
    s = dict(specs(sample_class()))
    assert check("S", "c", s["c"], 2) == 2.0 and type(check("S", "c", s["c"], 2)) is float
    for bad, text in ((True, "expected a number, got bool"), ("1", "expected a number, got str"),
                      (float("inf"), "expected a finite number")):
        with pytest.raises(P.ProtocolError, match=text):
            check("S", "c", s["c"], bad)
    for bad, text in ((True, "expected an int, got bool"), (1.0, "expected an int, got float"),
                      (2**63, "does not fit in 64 bits"), (-1, "-1 is outside 0 .. 5"), (6, "6 is outside 0 .. 5")):
        with pytest.raises(P.ProtocolError, match=text):
            check("S", "a", s["a"], bad)
    assert check("S", "a", s["a"], 0) == 0 and check("S", "a", s["a"], 5) == 5
    assert check("S", "e", s["e"], "q") == "q"
    with pytest.raises(P.ProtocolError, match=r"'r' is not one of \['p', 'q'\]"):
        check("S", "e", s["e"], "r")
    with pytest.raises(P.ProtocolError, match="expected a string, got int"):
        check("S", "b", s["b"], 1)
    with pytest.raises(P.ProtocolError, match="expected a bool, got int"):
        check("S", "x", Spec("bool", ""), 1)
    assert check("S", "x", Spec("bool", ""), False) is False


def test_error_texts_say_what_failed():
    with pytest.raises(P.ProtocolError, match=r"^cannot pack: TypeError: "):
        codec.pack({"a": object()})
    with pytest.raises(P.ProtocolError, match=r"cannot pack: TypeError: "):
        P.encode(P.Stats(service="x", counters={"k": object()}))
    with pytest.raises(P.ProtocolError, match=r"^khepera\.WheelCommand/1: not msgpack: "):
        P.decode(P.WheelCommand, b"\xc1")
    with pytest.raises(P.ProtocolError, match=r"^a service reply must be a map with a bool 'ok'$"):
        codec.decode_reply(codec.pack([]))


def test_bytes_stay_bytes():
    assert codec.unpack(codec.pack({"raw": b"\x00\xff"})) == {"raw": b"\x00\xff"}


# ---- every refusal names its schema and field; 64-bit ints -------------------------------

def unbounded_class() -> type:
    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Unbounded:
        SCHEMA = "test.Unbounded/1"
        n: int = spec("int", "no declared range")
        ns: tuple = spec("int[]", "no declared range", length=2)
        f: float = spec("float", "no declared range")

    return Unbounded


@pytest.mark.parametrize("field, value", [("n", 2**63), ("n", -(2**63) - 1), ("ns", (0, 2**63)), ("ns", (-(2**63) - 1, 0))])
def test_ints_beyond_64_bits_are_refused_without_a_declared_range(field, value):
    cls = unbounded_class()
    data = {"n": 0, "ns": [0, 0], "f": 0.0, field: value}
    with pytest.raises(P.ProtocolError, match="does not fit in 64 bits"):
        codec.from_dict(cls, data)
    edge = {"n": 2**63 - 1, "ns": [-(2**63), 2**63 - 1], "f": -1e300}
    assert codec.checked(cls, edge) == {"n": 2**63 - 1, "ns": (-(2**63), 2**63 - 1), "f": -1e300}


@pytest.mark.parametrize("s, value, field", [
    (Spec("int[]", ""), 3, "x"), (Spec("int[]", "", length=2), [1], "x"), (Spec("int[]", "", lo=0), [0, -1], "x[1]"),
    (Spec("map", ""), [1], "x"), (Spec("int", ""), "1", "x"), (Spec("int", ""), 2**64, "x"), (Spec("float", ""), "1", "x"),
    (Spec("float", ""), float("nan"), "x"), (Spec("bool", ""), 0, "x"), (Spec("str", ""), 0, "x"),
    (Spec("enum", "", choices=("a",)), "b", "x"), (Spec("int", "", hi=1), 2, "x"),
])
def test_every_refusal_names_its_schema_and_field(s, value, field):
    with pytest.raises(P.ProtocolError) as err:
        check("S/1", "x", s, value)
    assert (err.value.schema, err.value.field) == ("S/1", field)


def test_decode_turns_any_other_failure_into_a_protocol_error():
    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Checked:
        SCHEMA = "test.Checked/1"
        n: int = spec("int", "must be even")

        def __post_init__(self):
            if self.n % 2:
                raise ValueError("odd")

    assert P.decode(Checked, codec.pack({"n": 2})).n == 2
    with pytest.raises(P.ProtocolError, match=r"^test\.Checked/1: ValueError: odd$") as err:
        P.decode(Checked, codec.pack({"n": 3}))
    assert err.value.schema == "test.Checked/1"


def test_unpack_takes_exactly_the_limit_and_int_keys():
    exact = codec.pack("x" * (codec.MAX_PAYLOAD - 5))  # str 32 header: 5 bytes
    assert len(exact) == codec.MAX_PAYLOAD and len(codec.unpack(exact)) == codec.MAX_PAYLOAD - 5
    assert codec.unpack(codec.pack({1: "a"})) == {1: "a"}  # keys need not be strings on the wire
    with pytest.raises(P.ProtocolError, match=r"^not msgpack: (?!NoneType)\w+: "):
        codec.unpack(b"\xc1")
