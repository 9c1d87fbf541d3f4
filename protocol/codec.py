"""msgpack encode / validated decode: the only place that touches msgpack."""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import msgpack

from khepera.protocol.compiled import compiled
from khepera.protocol.errors import ProtocolError
from khepera.protocol.fields import specs

T = TypeVar("T")
MAX_PAYLOAD = 1 << 20  # bytes; nothing in the contract comes near it


def to_dict(msg: Any) -> dict[str, Any]:
    """The wire map of a message or request (tuples as lists)."""
    out = {}
    for name, _ in specs(type(msg)):
        v = getattr(msg, name)
        out[name] = list(v) if type(v) is tuple else v
    return out


def checked(cls: type, data: Any) -> dict[str, Any]:
    """The validated, normalised field values of a wire map; unknown keys are ignored."""
    return compiled(cls).values(data)


def from_dict(cls: type[T], data: Any) -> T:
    """Validate a wire map into ``cls``; unknown keys are ignored."""
    c = compiled(cls)
    return c.build(c.values(data))


def validate(msg: T) -> T:
    """Check a constructed message (for publishers); returns it normalised."""
    return from_dict(type(msg), to_dict(msg))


_PACKER = msgpack.Packer(use_bin_type=True)


def encode(msg: Any, seq: int | None = None, **override: Any) -> bytes:
    """Validate and pack a message or request to msgpack bytes (``seq`` and ``override`` replace fields)."""
    if override:
        data = to_dict(msg)
        data.update(override)
        if seq is not None:
            data["seq"] = seq
        values = checked(type(msg), data)
        return pack({k: list(v) if isinstance(v, tuple) else v for k, v in values.items()})
    wire = compiled(type(msg)).wire(msg, seq)
    try:
        return _PACKER.pack(wire)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ProtocolError(f"cannot pack: {type(exc).__name__}: {exc}") from None


def unpack(payload: bytes | bytearray | memoryview) -> Any:
    """msgpack bytes to Python values, any failure as ProtocolError."""
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    try:
        return msgpack.unpackb(bytes(payload), raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises many types (ExtraData, ValueError, ...)
        raise ProtocolError(f"not msgpack: {type(exc).__name__}: {exc}") from None


def pack(data: Any) -> bytes:
    """Pack a plain map (service replies); values msgpack cannot hold are a ProtocolError."""
    try:
        return msgpack.packb(data, use_bin_type=True)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ProtocolError(f"cannot pack: {type(exc).__name__}: {exc}") from None


def decode(cls: type[T], payload: bytes | bytearray | memoryview) -> T:
    """Bytes to a validated ``cls``; raises only ProtocolError."""
    try:
        return from_dict(cls, unpack(payload))
    except ProtocolError as exc:
        if not exc.schema and getattr(cls, "SCHEMA", ""):
            raise ProtocolError(str(exc), schema=cls.SCHEMA) from None
        raise
    except (TypeError, ValueError, RecursionError) as exc:  # belt and braces: never let another type out
        raise ProtocolError(f"{type(exc).__name__}: {exc}", schema=getattr(cls, "SCHEMA", "")) from None


def replace(msg: T, **changes: Any) -> T:
    return dataclasses.replace(msg, **changes)


def reply_ok(**fields: Any) -> bytes:
    return pack({"ok": True, **fields})


def reply_error(error: str, **fields: Any) -> bytes:
    return pack({"ok": False, "error": error, **{k: v for k, v in fields.items() if v}})


def decode_reply(payload: bytes) -> dict[str, Any]:
    data = unpack(payload)
    if not isinstance(data, dict) or not isinstance(data.get("ok"), bool):
        raise ProtocolError("a service reply must be a map with a bool 'ok'")
    return data
