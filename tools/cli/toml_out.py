"""A small TOML writer for flat parameter maps: scalars, arrays of scalars, one level of tables."""

from __future__ import annotations

import json
import math
from typing import Any


def value(v: Any) -> str:
    """One TOML value (bool, int, finite float, str, or an array of those)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"{v} has no place in a parameter file")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string: JSON's escapes are TOML's
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(value(x) for x in v) + "]"
    raise TypeError(f"cannot write a {type(v).__name__} as TOML")


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() and k.isascii() else json.dumps(k)


def dumps(data: dict[str, Any]) -> str:
    """``data`` as TOML: plain keys first, then each dict value as a ``[table]``."""
    lines = [f"{_key(k)} = {value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, table in data.items():
        if isinstance(table, dict):
            lines += ["", f"[{_key(k)}]"] + [f"{_key(tk)} = {value(tv)}" for tk, tv in table.items()]
    return "\n".join(lines) + "\n"
