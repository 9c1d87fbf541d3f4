"""A small Foxglove WebSocket protocol client for tests, and a protobuf wire decoder (no protobuf package).

Protocol (foxglove ws-protocol, subprotocol ``foxglove.sdk.v1``; the older ``foxglove.websocket.v1`` is
tried too): JSON text frames ``serverInfo``, ``advertise`` {channels: [{id, topic, encoding, schemaName,
schemaEncoding, schema}]}; the client sends ``subscribe`` {subscriptions: [{id, channelId}]}; binary
frames of op 0x01 carry [op u8][subscription id u32 LE][log time u64 LE][payload].
"""

from __future__ import annotations

import asyncio
import json
import re
import struct
import time
from typing import Any

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    out = shift = 0
    while True:
        b = buf[i]
        i += 1
        out |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return out, i


def protobuf_fields(buf: bytes) -> dict[int, list[Any]]:
    """Field number -> values (ints for varints, floats for fixed64 doubles, bytes for length-delimited)."""
    out: dict[int, list[Any]] = {}
    i = 0
    while i < len(buf):
        tag, i = _varint(buf, i)
        number, wire = tag >> 3, tag & 7
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 1:
            value, i = struct.unpack_from("<d", buf, i)[0], i + 8
        elif wire == 2:
            n, i = _varint(buf, i)
            value, i = buf[i:i + n], i + n
        elif wire == 5:
            value, i = struct.unpack_from("<f", buf, i)[0], i + 4
        else:
            raise ValueError(f"wire type {wire}")
        out.setdefault(number, []).append(value)
    return out


def pose_in_frame(buf: bytes) -> tuple[str, float, float]:
    """(frame_id, x, y) of a foxglove.PoseInFrame (2: frame_id, 3: pose{1: position{1: x, 2: y}})."""
    f = protobuf_fields(buf)
    pose = protobuf_fields(f[3][0])
    pos = protobuf_fields(pose[1][0])
    return f[2][0].decode(), pos.get(1, [0.0])[0], pos.get(2, [0.0])[0]


UNKNOWN = re.compile(r"Unknown channel ID: (\d+)")


async def collect(url: str, topics: set[str], seconds: float) -> tuple[dict[str, dict], dict[str, list[bytes]], str]:
    """Advertised channels by topic, the payloads received on ``topics`` within ``seconds``, and how it ended.

    It ends at the deadline (``"deadline"``), when every topic has 20 payloads (``"enough"``), or when the
    server closes the connection or it fails (``"closed: ..."``); the server's status messages follow, so a
    failing test can say which. A subscription the server answers with "Unknown channel ID" is sent again:
    foxglove-sdk can advertise a channel created while a client is connected an instant before that
    client's subscription to it is accepted (docs/foxglove.md).
    """
    import aiohttp

    channels: dict[str, dict] = {}
    by_id: dict[int, str] = {}
    got: dict[str, list[bytes]] = {t: [] for t in topics}
    subscribed: dict[int, str] = {}
    ended = "deadline"
    status: list[str] = []

    async def subscribe(ws, ids: list[int]) -> None:
        subs = []
        for cid in ids:
            sid = len(subscribed) + 1
            subscribed[sid] = by_id[cid]
            subs.append({"id": sid, "channelId": cid})
        if subs:
            await ws.send_str(json.dumps({"op": "subscribe", "subscriptions": subs}))

    async with aiohttp.ClientSession() as session:
        async with session.ws_connect(url, protocols=SUBPROTOCOLS) as ws:
            deadline = time.monotonic() + seconds
            while time.monotonic() < deadline:
                try:
                    msg = await ws.receive(timeout=max(0.05, deadline - time.monotonic()))
                except asyncio.TimeoutError:
                    break
                if msg.type == aiohttp.WSMsgType.TEXT:
                    data = json.loads(msg.data)
                    if data.get("op") == "advertise":
                        for ch in data["channels"]:
                            channels[ch["topic"]] = ch
                            by_id[ch["id"]] = ch["topic"]
                        await subscribe(ws, [ch["id"] for ch in data["channels"] if ch["topic"] in topics])
                    elif data.get("op") == "status":
                        status.append(data.get("message", ""))
                        unknown = UNKNOWN.search(data.get("message", ""))
                        if unknown and int(unknown.group(1)) in by_id and len(status) < 100:
                            await asyncio.sleep(0.05)
                            await subscribe(ws, [int(unknown.group(1))])
                elif msg.type == aiohttp.WSMsgType.BINARY and msg.data[0] == 1:
                    sid = struct.unpack_from("<I", msg.data, 1)[0]
                    if sid in subscribed:
                        got[subscribed[sid]].append(bytes(msg.data[13:]))
                elif msg.type in (aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.ERROR):
                    ended = f"closed: {msg.type.name} {ws.close_code} {ws.exception()!r}"
                    break
                if all(len(v) >= 20 for v in got.values()):
                    ended = "enough"
                    break
    return channels, got, f"{ended}; server status messages: {status[:20]}"
