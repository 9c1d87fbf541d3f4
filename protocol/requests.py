"""Service requests: zenoh queryables under ``<ns>/srv/...`` (``PROTOCOL.md``).

Each request is a msgpack map in the query payload; each reply a msgpack map
``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}``, with ``service``: the
name of the service that answered (services/node/runtime.py adds it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from khepera.protocol.fields import spec
from khepera.protocol.messages import ARENA_LIMIT, PI, TOLERANCE_RANGE

_XY = {"unit": "m", "lo": -ARENA_LIMIT, "hi": ARENA_LIMIT}


@dataclass(frozen=True, kw_only=True)
class Request:
    SUFFIX: ClassVar[str] = ""
    SCHEMA: ClassVar[str] = ""
    DOC: ClassVar[str] = ""


@dataclass(frozen=True, kw_only=True)
class GoalRequest(Request):
    SUFFIX = "srv/goal"
    SCHEMA = "khepera.GoalRequest/1"
    DOC = "Set the active goal (odometry frame). Reply: the Goal's fields."
    x: float = spec("float", "goal position", **_XY)
    y: float = spec("float", "goal position", **_XY)
    tolerance: float = spec("float", "reach tolerance; 0 keeps the manager's default", unit="m", lo=0.0,
                            hi=TOLERANCE_RANGE[1], default=0.0)


@dataclass(frozen=True, kw_only=True)
class PhaseRequest(Request):
    SUFFIX = "srv/phase"
    SCHEMA = "khepera.PhaseRequest/1"
    DOC = "Switch the learner between learning and test (an empty request just reads the phase)."
    phase: str = spec("enum", "the phase to switch to ('' reads)", choices=("learn", "test", ""), default="")


@dataclass(frozen=True, kw_only=True)
class SaveRequest(Request):
    SUFFIX = "srv/save"
    SCHEMA = "khepera.SaveRequest/1"
    DOC = "Save the learner's map atomically. Reply: {path}."
    path: str = spec("str", "file to write ('' = the learner's --map file)", default="")


@dataclass(frozen=True, kw_only=True)
class LoadRequest(Request):
    SUFFIX = "srv/load"
    SCHEMA = "khepera.LoadRequest/1"
    DOC = "Load a saved map into the learner; a map of another configuration is refused."
    path: str = spec("str", "file to read ('' = the learner's --map file)", default="")


@dataclass(frozen=True, kw_only=True)
class ResetRequest(Request):
    SUFFIX = "srv/reset"
    SCHEMA = "khepera.ResetRequest/1"
    DOC = (
        "Place the simulated robot (arena frame; no pose = the arena's start) and reset the odometry origin"
        " to the robot's pose. Served by the sim and the odometry: query it with target ALL. All or nothing:"
        " Bus.call first sends it with check=true, and only when every server accepts sends it for real."
        " The sim's clock moves on by one 10-ms tick at a reset, so the observation after it has a stamp of its"
        " own (receivers pair the sim's messages by stamp)."
    )
    x: float = spec("float", "arena position (with use_pose)", default=0.0, **_XY)
    y: float = spec("float", "arena position (with use_pose)", default=0.0, **_XY)
    theta: float = spec("float", "arena heading (with use_pose)", unit="rad", lo=-2 * PI, hi=2 * PI, default=0.0)
    use_pose: bool = spec("bool", "place at x, y, theta instead of the arena's start", default=False)
    check: bool = spec("bool", "only say whether the reset would be carried out; change nothing", default=False)


@dataclass(frozen=True, kw_only=True)
class ParamsRequest(Request):
    SUFFIX = "srv/params"
    SCHEMA = "khepera.ParamsRequest/1"
    DOC = (
        "Read a running service's effective parameters (read-only). Served by every service: query it with"
        " target ALL. Reply: {service, params} (params: the map --params reads, tables as maps)."
    )


REQUESTS: tuple[type[Request], ...] = (GoalRequest, PhaseRequest, SaveRequest, LoadRequest, ResetRequest,
                                       ParamsRequest)
