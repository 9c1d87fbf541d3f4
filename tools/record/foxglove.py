"""The stack's keys as standard Foxglove messages: one mapping for the live bridge and for recordings.

:meth:`FoxgloveMapper.map` turns one decoded message into ``(topic, message)``
pairs of ``foxglove.messages`` types (protobuf, schema from ``get_schema()``),
on topics ``khepera/<robot>/viz/...``; the sinks also keep every key as JSON
with its JSON Schema from ``protocol/``. Frames:

- ``arena``: the arena (the sim's frame; the odometry frame without an arena);
- ``odom``: the odometry frame, placed in ``arena`` at the arena's start pose
  (``viz/tf``, sent with every goal and odometry message);
- ``base_link``: the robot. Its parent is ``arena`` from ``sim/pose`` (ground
  truth); until a ``sim/pose`` has been seen (a real robot) it is ``odom``
  from ``odometry``.

Timestamps of the standard messages are the receive time (MCAP ``log_time``),
one clock for every key; each key's own ``stamp`` (sim time for sim keys, wall
time for goal and stats) stays in its JSON channel.
"""

from __future__ import annotations

import math
from typing import Any

from foxglove import messages as F

from khepera.protocol.keys import split

ARENA, ODOM, BASE = "arena", "odom", "base_link"
VIZ = "viz"
WALL_HEIGHT = 0.02  # [m] drawn height of the arena walls
Pair = tuple[str, Any]  # (topic, foxglove message)


def _quat(theta: float) -> F.Quaternion:
    return F.Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def _pose(x: float, y: float, theta: float, z: float = 0.0) -> F.Pose:
    return F.Pose(position=F.Vector3(x=x, y=y, z=z), orientation=_quat(theta))


def _tf(ts: F.Timestamp, parent: str, child: str, x: float, y: float, theta: float) -> F.FrameTransform:
    return F.FrameTransform(timestamp=ts, parent_frame_id=parent, child_frame_id=child,
                            translation=F.Vector3(x=x, y=y, z=0.0), rotation=_quat(theta))


def _colour(f: float, a: float = 1.0) -> F.Color:
    """Blue (0) to red (1), as on the view's page."""
    f = max(0.0, min(1.0, f))
    return F.Color(r=(59 + f * 121) / 255, g=(76 - f * 72) / 255, b=(192 - f * 154) / 255, a=a)


def _entity(ts: F.Timestamp, frame: str, ident: str, **shapes: Any) -> F.SceneEntity:
    return F.SceneEntity(timestamp=ts, frame_id=frame, id=ident, **shapes)


def _line(points: list[tuple[float, float]], kind: F.LinePrimitiveLineType, colour: F.Color, thickness: float,
          z: float = 0.0, colours: list[F.Color] | None = None) -> F.LinePrimitive:
    return F.LinePrimitive(type=kind, thickness=thickness, scale_invariant=True, pose=_pose(0, 0, 0),
                           points=[F.Point3(x=x, y=y, z=z) for x, y in points], color=colour, colors=colours)


class FoxgloveMapper:
    """Per stream state: the arena (walls, start pose) and whether ground truth drives ``base_link``."""

    def __init__(self, arena: Any = None):
        from khepera.services.robot.constants import ir_table, sensors

        self.arena = arena
        self.ir_table = ir_table()
        self.start = tuple(float(v) for v in arena.start) if arena is not None else (0.0, 0.0, 0.0)
        self.sensors = sensors()
        self.truth_seen = False

    def topic(self, robot: str, name: str) -> str:
        return f"khepera/{robot}/{VIZ}/{name}"

    def map(self, key: str, fields: dict[str, Any], log_ns: int) -> list[Pair]:
        """The standard Foxglove messages of one decoded message (none for keys without one)."""
        try:
            robot, suffix = split(key)
        except ValueError:
            return []
        handler = self.HANDLERS.get(suffix)
        if handler is None:
            return []
        ts = F.Timestamp(sec=log_ns // 10**9, nsec=log_ns % 10**9)
        return [(self.topic(robot, name), msg) for name, msg in handler(self, fields, ts)]

    # ---- per key ---------------------------------------------------------------------------------------
    def _odom_tf(self, ts: F.Timestamp) -> F.FrameTransform:
        return _tf(ts, ARENA, ODOM, *self.start)

    def _sim_pose(self, m: dict, ts: F.Timestamp) -> list[tuple[str, Any]]:
        self.truth_seen = True
        return [("tf", F.FrameTransforms(transforms=[_tf(ts, ARENA, BASE, m["x"], m["y"], m["theta"])])),
                ("truth", F.PoseInFrame(timestamp=ts, frame_id=ARENA, pose=_pose(m["x"], m["y"], m["theta"])))]

    def _odometry(self, m: dict, ts: F.Timestamp) -> list[tuple[str, Any]]:
        tfs = [self._odom_tf(ts)]
        if not self.truth_seen:
            tfs.append(_tf(ts, ODOM, BASE, m["x"], m["y"], m["theta"]))
        return [("tf", F.FrameTransforms(transforms=tfs)),
                ("odometry", F.PoseInFrame(timestamp=ts, frame_id=ODOM, pose=_pose(m["x"], m["y"], m["theta"])))]

    def _proximity(self, m: dict, ts: F.Timestamp) -> list[tuple[str, Any]]:
        points, colours = [], []
        for (sx, sy, sa), v in zip(self.sensors, m["values"]):
            d = _ir_distance(v, self.ir_table)
            length = 0.03 if d is None else d
            points += [(sx, sy), (sx + length * math.cos(sa), sy + length * math.sin(sa))]
            c = F.Color(r=1.0, g=0.55, b=0.0, a=0.3) if d is None else F.Color(r=0.86, g=0.24, b=0.0, a=0.95)
            colours += [c, c]
        line = _line(points, F.LinePrimitiveLineType.LineList, F.Color(r=1, g=0.5, b=0, a=1), 2.0, 0.01, colours)
        return [("ir", F.SceneUpdate(entities=[_entity(ts, BASE, "ir", lines=[line])]))]

    def _goal(self, m: dict, ts: F.Timestamp) -> list[tuple[str, Any]]:
        out: list[tuple[str, Any]] = [("tf", F.FrameTransforms(transforms=[self._odom_tf(ts)]))]
        if m["status"] == "cancelled":
            deletion = F.SceneEntityDeletion(timestamp=ts, type=F.SceneEntityDeletionType.MatchingId, id="goal")
            out.append(("goal", F.SceneUpdate(deletions=[deletion])))
        else:
            tol = 2 * m["tolerance"]
            disc = F.CylinderPrimitive(pose=_pose(m["x"], m["y"], 0.0, 0.001), size=F.Vector3(x=tol, y=tol, z=0.002),
                                       bottom_scale=1.0, top_scale=1.0, color=F.Color(r=0.17, g=0.63, b=0.17, a=0.4))
            mark = F.SpherePrimitive(pose=_pose(m["x"], m["y"], 0.0, 0.005), size=F.Vector3(x=0.01, y=0.01, z=0.01),
                                     color=F.Color(r=0.17, g=0.63, b=0.17, a=1.0))
            out.append(("goal", F.SceneUpdate(entities=[_entity(ts, ODOM, "goal", cylinders=[disc], spheres=[mark])])))
        if self.arena is not None:
            out.append(("arena", self.arena_scene(ts)))
        return out

    def arena_scene(self, ts: F.Timestamp) -> F.SceneUpdate:
        """The arena's walls as one line list in ``arena`` (sent with every goal: the goal is latched at 1 Hz)."""
        points = []
        for x1, y1, x2, y2 in self.arena.segments:
            points += [(float(x1), float(y1)), (float(x2), float(y2))]
        grey = F.Color(r=0.2, g=0.2, b=0.2, a=1.0)
        lines = [_line(points, F.LinePrimitiveLineType.LineList, grey, 3.0, z) for z in (0.0, WALL_HEIGHT)]
        return F.SceneUpdate(entities=[_entity(ts, ARENA, "arena", lines=lines)])

    def _map(self, m: dict, ts: F.Timestamp) -> list[tuple[str, Any]]:
        pts = list(zip(m["x"], m["y"]))
        u = m["value"] if len(m.get("value", ())) == len(m["q"]) else m["q"]  # the planned utility if any
        rank = _ranks(u)  # planned utilities fall off geometrically: colour by rank, as the page does
        size = F.Vector3(x=0.008, y=0.008, z=0.008)
        spheres = [F.SpherePrimitive(pose=_pose(x, y, 0, 0.004), size=size, color=_colour(r / max(1, len(u) - 1)))
                   for (x, y), r in zip(pts, rank)]
        links = [p for a, b in zip(m["link_from"], m["link_to"]) for p in (pts[a], pts[b])]
        lines = [_line(links, F.LinePrimitiveLineType.LineList, F.Color(r=0.5, g=0.5, b=0.5, a=0.5), 1.0, 0.002)]
        if len(m["route"]) > 1:
            route = [pts[i] for i in m["route"]]
            lines.append(_line(route, F.LinePrimitiveLineType.LineStrip, F.Color(r=0.58, g=0.4, b=0.74, a=1), 3.0, 0.006))
        return [("map", F.SceneUpdate(entities=[_entity(ts, ODOM, "map", spheres=spheres, lines=lines)]))]

    HANDLERS = {"sim/pose": _sim_pose, "odometry": _odometry, "sensors/proximity": _proximity, "goal": _goal,
                "learner/map": _map}


def _ranks(values: list[float]) -> list[int]:
    """Each value's rank from 0 (ties share the lowest)."""
    ordered = sorted(values)
    first = {}
    for r, v in enumerate(ordered):
        first.setdefault(v, r)
    return [first[v] for v in values]


def _ir_distance(value: int, table: list[list[float]]) -> float | None:
    """An IR reading as a distance [m] from the calibration pairs (None: nothing within range)."""
    if value >= table[0][0]:
        return table[0][1]
    for (v1, d1), (v0, d0) in zip(table[1:], table[:-1]):
        if value >= v1:
            return d1 + (value - v1) / (v0 - v1) * (d0 - d1)
    return None


def schema_of(msg: Any) -> tuple[str, str, bytes]:
    """(name, encoding, data) of a foxglove message's schema, for an MCAP schema record."""
    s = type(msg).get_schema()
    return s.name, s.encoding, bytes(s.data)
