"""Key expressions: ``khepera/<robot>/...``. Nothing else builds keys."""

from __future__ import annotations

import re

from khepera.protocol.errors import ProtocolError
from khepera.protocol.messages import TOPICS, Message, Stats
from khepera.protocol.requests import REQUESTS, Request

ROOT = "khepera"
DEFAULT_ROBOT = "k1"
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")


def check_name(name: str, what: str = "robot") -> str:
    if not _NAME.match(name or ""):
        raise ProtocolError(f"invalid {what} name {name!r}: use letters, digits, '_', '-', '.'")
    return name


def ns(robot: str = DEFAULT_ROBOT) -> str:
    return f"{ROOT}/{check_name(robot)}"


def key(cls: type[Message] | type[Request], robot: str = DEFAULT_ROBOT) -> str:
    assert "*" not in cls.SUFFIX, f"{cls.__name__} has a key template; use {cls.__name__} helpers"
    return f"{ns(robot)}/{cls.SUFFIX}"


def stats_key(service: str, robot: str = DEFAULT_ROBOT) -> str:
    return f"{ns(robot)}/stats/{check_name(service, 'service')}"


def alive_key(service: str, robot: str = DEFAULT_ROBOT) -> str:
    return f"{ns(robot)}/alive/{check_name(service, 'service')}"


def alive_pattern(robot: str = "*") -> str:
    return f"{ROOT}/{robot}/alive/*"


def split(key_expr: str) -> tuple[str, str]:
    """``khepera/<robot>/<suffix>`` to (robot, suffix)."""
    parts = str(key_expr).split("/", 2)
    if len(parts) < 3 or parts[0] != ROOT:
        raise ProtocolError(f"{key_expr!r} is not a {ROOT}/<robot>/... key")
    return parts[1], parts[2]


def message_type(key_expr: str) -> type[Message]:
    """The message class published on a key."""
    _, suffix = split(key_expr)
    for cls in TOPICS:
        if cls.SUFFIX == suffix or (cls is Stats and suffix.startswith("stats/")):
            return cls
    raise ProtocolError(f"no message is published on {key_expr!r}")


def request_type(key_expr: str) -> type[Request]:
    _, suffix = split(key_expr)
    for cls in REQUESTS:
        if cls.SUFFIX == suffix:
            return cls
    raise ProtocolError(f"no service is served on {key_expr!r}")


def resolve(name: str, robot: str = DEFAULT_ROBOT) -> str:
    """A user's key: full (``khepera/k1/odometry``) or relative to the namespace (``odometry``)."""
    name = name.strip().strip("/")
    if name.startswith(ROOT + "/"):
        return name
    return f"{ns(robot)}/{name}"
