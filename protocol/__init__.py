"""The wire contract of ``PROTOCOL.md`` in code: messages, requests, keys, codec."""

from khepera.protocol.codec import decode, decode_reply, encode, from_dict, pack, reply_error, reply_ok, to_dict, unpack, validate
from khepera.protocol.errors import ConfigError, KheperaError, ProtocolError
from khepera.protocol.keys import DEFAULT_ROBOT, alive_key, alive_pattern, key, message_type, ns, request_type, resolve, stats_key
from khepera.protocol.messages import (
    BY_SCHEMA, TOPICS, Encoders, Episode, Goal, LearnerMap, LearnerStep, Message, Obstacle, Odometry, Proximity,
    SimPose, Stats, WheelCommand,
)
from khepera.protocol.requests import (
    REQUESTS, GoalRequest, LoadRequest, ParamsRequest, PhaseRequest, Request, ResetRequest, SaveRequest,
)

MSGPACK = "application/msgpack"

__all__ = [
    "BY_SCHEMA", "DEFAULT_ROBOT", "MSGPACK", "REQUESTS", "TOPICS", "Encoders", "Episode", "Goal", "GoalRequest",
    "LearnerMap", "LearnerStep", "LoadRequest", "Message", "Obstacle", "Odometry", "ParamsRequest", "PhaseRequest", "ProtocolError", "KheperaError", "ConfigError", "Proximity",
    "Request", "ResetRequest", "SaveRequest", "SimPose", "Stats", "WheelCommand", "alive_key", "alive_pattern",
    "decode", "decode_reply", "encode", "from_dict", "key", "message_type", "ns", "pack", "reply_error", "reply_ok",
    "request_type", "resolve", "stats_key", "to_dict", "unpack", "validate",
]
