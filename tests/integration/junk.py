"""Malformed payloads for the bad-input tests: a seeded generator, and hypothesis strategies.

Every payload handed out fails validation for the class it targets (checked
with the codec, as a receiver does), so a receiver must count each one as
invalid and act on none.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import msgpack
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from khepera import protocol as P
from khepera.protocol.fields import specs
from tests.strategies import messages

BASE = {
    P.Proximity: P.Proximity(values=(0,) * 8), P.Encoders: P.Encoders(left=0, right=0),
    P.WheelCommand: P.WheelCommand(left=0, right=0, source="fuzz"),
    P.Odometry: P.Odometry(x=0.0, y=0.0, theta=0.0, v=0.0, omega=0.0),
    P.Obstacle: P.Obstacle(near=False, front_sum=0, back_sum=0, avoid_left=0, avoid_right=0),
    P.Goal: P.Goal(id=0, x=0.1, y=0.1, tolerance=0.03, status="active"),
    P.LearnerStep: P.LearnerStep(phase="learn", step=0, reward=0.0, q=0.0, winner=0, action=(0.0, 0.0),
                                 avoiding=False, discounted_return=0.0),
    P.SimPose: P.SimPose(x=0.1, y=0.1, theta=0.0, collided=False),
    P.GoalRequest: P.GoalRequest(x=0.1, y=0.1), P.PhaseRequest: P.PhaseRequest(),
    P.SaveRequest: P.SaveRequest(), P.LoadRequest: P.LoadRequest(), P.ResetRequest: P.ResetRequest(),
}
BAD_VALUES = (None, "x", "", True, False, math.nan, math.inf, -math.inf, 2**64 - 1, -(2**63), 3.5, -1, 10**6,
              [1, 2], [], {"a": 1}, b"\x00\xff", msgpack.ExtType(7, b"junk"), [math.nan] * 8, ["x"] * 8)
MSGPACK_INTS = st.integers(-(2**63), 2**64 - 1)


def is_invalid(cls: type, payload: bytes) -> bool:
    """What a receiver decides: messages by ``decode``; requests as ``Bus.serve`` (empty = defaults)."""
    try:
        P.decode(cls, payload) if payload or not issubclass(cls, P.Request) else P.from_dict(cls, {})
    except P.ProtocolError:
        return True
    return False


def _pack(value) -> bytes:
    return msgpack.packb(value, use_bin_type=True)


def _nested(rng: np.random.Generator, depth: int):
    value = {"stamp": 0.0, "seq": 0}
    for _ in range(depth):
        value = [value, 1] if rng.random() < 0.5 else {"values": value, "left": "x"}
    return value


def _one(rng: np.random.Generator, cls: type, i: int) -> bytes:
    base = P.to_dict(BASE[cls])
    names = [n for n, _ in specs(cls)] or ["stamp"]
    kind = i % 8
    if kind == 0:  # random bytes
        return rng.bytes(int(rng.integers(0, 64)))
    if kind == 1:  # truncated msgpack of a valid message
        full = P.encode(BASE[cls])
        return full[: int(rng.integers(1, len(full)))]
    if kind in (2, 3):  # one field of a wrong type, NaN, infinite, huge
        base[names[int(rng.integers(len(names)))]] = BAD_VALUES[int(rng.integers(len(BAD_VALUES)))]
        return _pack(base)
    if kind == 4:  # a required field missing
        base.pop(names[int(rng.integers(len(names)))], None)
        return _pack(base)
    if kind == 5:  # not a map at all
        return _pack([None, 1, "x", [1, 2], 3.5, True][int(rng.integers(6))])
    if kind == 6:  # nested junk
        return _pack(_nested(rng, int(rng.integers(1, 60))))
    return _pack({**base, **{n: list(range(int(rng.integers(9, 3000)))) for n in names[-2:]}})  # long arrays


def huge_junk(cls: type) -> list[bytes]:
    """A huge array (~0.9 MB) in the last field, and a payload over the codec's size limit."""
    last = specs(cls)[-1][0]
    out = [_pack({**P.to_dict(BASE[cls]), last: list(range(200_000))}), b"\x91" + b"\x00" * (P.codec.MAX_PAYLOAD + 1)]
    assert all(is_invalid(cls, p) for p in out)
    return out


def seeded_junk(cls: type, n: int, seed: int = 0) -> Iterator[bytes]:
    """``n`` payloads of at most a few kB that fail validation for ``cls``."""
    rng = np.random.default_rng(seed)
    sent, i = 0, 0
    while sent < n:
        payload = _one(rng, cls, i)
        i += 1
        if is_invalid(cls, payload):
            sent += 1
            yield payload


def _replace(msg, name: str, value) -> bytes:
    data = P.to_dict(msg)
    data[name] = value
    return _pack(data)


def junk_strategy(cls: type) -> st.SearchStrategy[bytes]:
    """Hypothesis payloads: bytes, wrong-typed / missing fields, nested values, non-maps."""
    names = [n for n, _ in specs(cls)]
    bad = st.sampled_from(BAD_VALUES) | st.text(max_size=5) | MSGPACK_INTS | st.floats() | st.binary(max_size=8)
    leaves = st.none() | st.booleans() | st.floats() | MSGPACK_INTS | st.text(max_size=8) | st.binary(max_size=8)
    tree = st.recursive(leaves, lambda ch: st.lists(ch, max_size=5) | st.dictionaries(st.text(max_size=6), ch, max_size=5),
                        max_leaves=25)
    return st.one_of(
        st.binary(max_size=100),
        st.tuples(messages(cls), st.sampled_from(names), bad).map(lambda t: _replace(*t)),
        st.tuples(messages(cls), st.sampled_from(names)).map(lambda t: _pack({k: v for k, v in P.to_dict(t[0]).items()
                                                                                if k != t[1]})),
        tree.map(_pack),
        st.dictionaries(st.sampled_from(names), tree, max_size=len(names)).map(_pack),
    )


def hypothesis_junk(cls: type, n: int) -> list[bytes]:
    """Up to ``n`` hypothesis-drawn payloads for ``cls``, those that fail validation (reproducible)."""
    drawn: list[bytes] = []

    @settings(max_examples=n, database=None, derandomize=True, deadline=None,
              suppress_health_check=list(HealthCheck))
    @given(junk_strategy(cls))
    def draw(payload: bytes) -> None:
        if is_invalid(cls, payload):
            drawn.append(payload)

    draw()
    return drawn
