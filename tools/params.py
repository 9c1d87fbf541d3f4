"""Service parameters from ``--params FILE.toml`` and ``--set key=value`` onto a frozen config dataclass."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import tomllib
from typing import Any

import click


def _convert(name: str, current: Any, text: str) -> Any:
    if isinstance(current, bool):
        if text.lower() in ("1", "true", "yes", "on"):
            return True
        if text.lower() in ("0", "false", "no", "off"):
            return False
        raise click.BadParameter(f"{name}: {text!r} is not a bool", param_hint="--set")
    try:
        if isinstance(current, int):
            return int(text)
        if isinstance(current, float):
            return float(text)
        if isinstance(current, (tuple, list)):
            return tuple(json.loads(text)) if text.startswith("[") else tuple(type(current[0])(v) for v in text.split(","))
    except (ValueError, IndexError, json.JSONDecodeError):
        raise click.BadParameter(f"{name}: {text!r} is not a {type(current).__name__}", param_hint="--set") from None
    return text


def _number_ok(kind: type, v: Any) -> bool:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    return isinstance(v, int) if kind is int else math.isfinite(v)


def _checked(name: str, current: Any, value: Any) -> Any:
    """A value (from --params or --set) of the type of the field's current value; NaN and inf refused."""
    if current is None:
        return value
    if isinstance(current, str):
        ok = isinstance(value, str)
    elif isinstance(current, bool):
        ok = isinstance(value, bool)
    elif isinstance(current, (int, float)):
        ok = _number_ok(type(current), value)
        value = float(value) if ok and isinstance(current, float) else value
    elif isinstance(current, (tuple, list)):
        kind = type(current[0]) if current else None
        ok = isinstance(value, (tuple, list)) and (
            kind not in (int, float) or all(_number_ok(kind, v) for v in value))
        value = tuple(float(v) if kind is float else v for v in value) if ok else value
    else:
        ok = True
    if not ok:
        raise click.BadParameter(f"{name}: {value!r} is not a valid {type(current).__name__}",
                                 param_hint="--params / --set")
    return value


def build(cls: type, base: Any = None, params_file: str | None = None, sets: tuple[str, ...] = ()) -> Any:
    """``base`` (or ``cls()``) with the file's then the --set values applied, type-checked."""
    config = base if base is not None else cls()
    names = {f.name for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    if params_file:
        with open(params_file, "rb") as f:
            try:
                loaded = tomllib.load(f)
            except tomllib.TOMLDecodeError as exc:
                raise click.BadParameter(f"{params_file}: {exc}", param_hint="--params") from None
        values.update({k: _checked(k, getattr(config, k), v) if k in names else v for k, v in loaded.items()})
    for item in sets:
        key, sep, text = item.partition("=")
        if not sep:
            raise click.BadParameter(f"{item!r} is not key=value", param_hint="--set")
        if key not in names:
            raise click.BadParameter(f"unknown parameter {key!r}; known: {', '.join(sorted(names))}", param_hint="--set")
        values[key] = _checked(key, getattr(config, key), _convert(key, getattr(config, key), text))
    unknown = set(values) - names
    if unknown:
        raise click.BadParameter(f"unknown parameter(s) {', '.join(sorted(unknown))}", param_hint="--params")
    try:
        return dataclasses.replace(config, **values)
    except (TypeError, ValueError, AssertionError) as exc:
        raise click.BadParameter(str(exc) or "invalid value", param_hint="--params / --set") from None


def params_options(fn):
    """Adds ``--params FILE`` and ``--set key=value`` (passed as ``params_file``, ``sets``)."""

    @click.option("--params", "params_file", type=click.Path(exists=True, dir_okay=False),
                  help="TOML file of service parameters.")
    @click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Set one service parameter (repeatable).")
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        return fn(*args, **kwargs)

    return wrapper
