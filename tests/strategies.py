"""Hypothesis strategies built from the protocol's field specs."""

from __future__ import annotations

import math

from hypothesis import strategies as st

from khepera.protocol.fields import Spec, specs


def _scalar(kind: str, s: Spec):
    if kind == "int":
        lo = int(s.lo) if s.lo is not None else -(2**40)
        hi = int(s.hi) if s.hi is not None else 2**40
        return st.integers(lo, hi)
    if kind == "float":
        return st.floats(s.lo if s.lo is not None else -1e9, s.hi if s.hi is not None else 1e9,
                         allow_nan=False, allow_infinity=False)
    if kind == "bool":
        return st.booleans()
    if kind == "enum":
        return st.sampled_from(s.choices)
    return st.text(max_size=20)


def value_for(s: Spec):
    if s.kind.endswith("[]"):
        n = s.length
        return st.lists(_scalar(s.kind[:-2], s), min_size=n or 0, max_size=n or 5).map(tuple)
    if s.kind == "map":
        return st.dictionaries(st.text(max_size=8), st.integers(-(2**62), 2**62) | st.floats(allow_nan=False) | st.text(max_size=8),
                               max_size=4)
    return _scalar(s.kind, s)


def messages(cls):
    """Valid instances of a message or request class."""
    return st.fixed_dictionaries({name: value_for(s) for name, s in specs(cls)}).map(lambda d: cls(**d))


def nearly_equal(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=0, abs_tol=0) or a == b
    return a == b
