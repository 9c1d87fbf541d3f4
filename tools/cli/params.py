"""Service parameters: defaults, a ``--params FILE.toml``, ``--set key=value`` and explicit flags, in that order.

One precedence rule for every service command: an explicit flag beats ``--set``,
which beats the ``--params`` file, which beats the default. ``--dump-params``
prints the effective parameters as TOML that ``--params`` reads back.

A field whose metadata names a ``table`` class (the learner's ``somq``) holds
overrides of that class's fields: a ``[somq]`` table in the file, or
``--set somq.beta=0.5``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import tomllib
from collections.abc import Callable
from typing import Any

import click

from khepera.tools.cli.toml_out import dumps


@dataclasses.dataclass(frozen=True)
class ParamArgs:
    """What ``params_options`` collects: the file, the --set items, whether to dump and exit."""

    file: str | None = None
    sets: tuple[str, ...] = ()
    dump: bool = False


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


def _prototype(f: dataclasses.Field) -> Any:
    """The field's default, or a value of its declared type (a required ``port: str``, ``x: float | None``)."""
    if f.default is not dataclasses.MISSING and f.default is not None:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    kind = str(f.type)
    for name, proto in (("bool", False), ("int", 0), ("float", 0.0), ("str", "")):
        if kind.split("|")[0].strip() == name:
            return proto
    return None


def _table(f: dataclasses.Field) -> type | None:
    return f.metadata.get("table")


def _table_values(cls_name: str, table: type, items: Any, where: str) -> dict[str, Any]:
    """Checked overrides of ``table``'s fields."""
    if not isinstance(items, dict):
        raise click.BadParameter(f"[{cls_name}] must be a table", param_hint=where)
    protos = {f.name: _prototype(f) for f in dataclasses.fields(table)}
    unknown = sorted(set(items) - set(protos))
    if unknown:
        raise click.BadParameter(f"unknown {cls_name} option(s) {', '.join(unknown)}; known: {', '.join(protos)}",
                                 param_hint=where)
    return {k: _checked(f"{cls_name}.{k}", protos[k], v) for k, v in items.items()}


class Layers:
    """The values of one config class, gathered layer by layer (later layers win)."""

    def __init__(self, cls: type):
        self.cls = cls
        self.fields = {f.name: f for f in dataclasses.fields(cls)}
        self.values: dict[str, Any] = {}

    def proto(self, name: str) -> Any:
        return self.values.get(name, _prototype(self.fields[name]))

    def known(self) -> str:
        return ", ".join(sorted(self.fields))

    def set(self, name: str, value: Any, where: str) -> None:
        f = self.fields.get(name)
        if f is None:
            raise click.BadParameter(f"unknown parameter {name!r}; known: {self.known()}", param_hint=where)
        table = _table(f)
        if table is not None:
            merged = {**dict(self.values.get(name, ())), **_table_values(name, table, value, where)}
            self.values[name] = tuple(sorted(merged.items()))
        else:
            self.values[name] = _checked(name, _prototype(f), value)

    def load_file(self, path: str) -> None:
        with open(path, "rb") as fh:
            try:
                loaded = tomllib.load(fh)
            except tomllib.TOMLDecodeError as exc:
                raise click.BadParameter(f"{path}: {exc}", param_hint="--params") from None
        for k, v in loaded.items():
            self.set(k, v, "--params")

    def apply_set(self, item: str) -> None:
        key, sep, text = item.partition("=")
        if not sep:
            raise click.BadParameter(f"{item!r} is not key=value", param_hint="--set")
        name, dot, sub = key.partition(".")
        f = self.fields.get(name)
        if f is None:
            raise click.BadParameter(f"unknown parameter {key!r}; known: {self.known()}", param_hint="--set")
        table = _table(f)
        if dot and table is not None:
            protos = {t.name: _prototype(t) for t in dataclasses.fields(table)}
            if sub not in protos:
                raise click.BadParameter(f"unknown {name} option {sub!r}; known: {', '.join(protos)}",
                                         param_hint="--set")
            self.set(name, {sub: _convert(key, protos[sub], text)}, "--set")
        elif dot or table is not None:
            raise click.BadParameter(f"{key!r}: use {name}.OPTION=VALUE" if table else f"unknown parameter {key!r}",
                                     param_hint="--set")
        else:
            self.set(name, _convert(key, self.proto(name), text), "--set")

    def build(self) -> Any:
        try:
            return self.cls(**self.values)
        except (TypeError, ValueError, AssertionError) as exc:
            raise click.BadParameter(str(exc) or "invalid value", param_hint="--params / --set") from None


def build(cls: type, params: ParamArgs = ParamArgs(), **given: Any) -> Any:
    """``cls`` from its defaults, then the --params file, then --set, then the flags ``given`` (None: not given)."""
    layers = Layers(cls)
    if params.file:
        layers.load_file(params.file)
    for item in params.sets:
        layers.apply_set(item)
    layers.values.update({k: v for k, v in given.items() if v is not None})
    return layers.build()


def plain(config: Any) -> dict[str, Any]:
    """A config as the map ``--params`` reads (tables as maps, None left out): for --dump-params and srv/params."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        v = getattr(config, f.name)
        if _table(f) is not None:
            out[f.name] = dict(v)
        elif v is not None:
            out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


def dump_params(config: Any) -> str:
    """The effective parameters as TOML (``--params`` reads it back to the same config)."""
    return dumps(plain(config))


def effective(cls: type, params: ParamArgs, check: Callable[[Any], Any] | None = None, **given: Any) -> Any:
    """The config of a service command (``check`` raises ValueError on what the dataclass cannot see); with
    ``--dump-params`` it is printed and the command exits 0."""
    config = build(cls, params, **given)
    if check is not None:
        try:
            check(config)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--params / --set") from None
    if params.dump:
        click.echo(dump_params(config), nl=False)
        click.get_current_context().exit(0)
    return config


def params_options(fn):
    """Adds ``--params FILE``, ``--set key=value`` and ``--dump-params`` (passed as ``params: ParamArgs``)."""

    @click.option("--params", "params_file", type=click.Path(exists=True, dir_okay=False),
                  help="TOML file of service parameters (flags and --set win over it).")
    @click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
                  help="Set one service parameter (repeatable; wins over --params, loses to a flag).")
    @click.option("--dump-params", is_flag=True, help="Print the effective parameters as TOML and exit.")
    @functools.wraps(fn)
    def wrapper(*args, params_file, sets, dump_params, **kwargs):
        return fn(*args, params=ParamArgs(params_file, tuple(sets), dump_params), **kwargs)

    return wrapper
