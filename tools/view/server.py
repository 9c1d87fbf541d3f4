"""The view's web server (aiohttp): the page, its assets and one WebSocket per page.

Live: a :class:`~khepera.tools.view.model.Coalescer` filled from zenoh callback
threads is emptied every ``flush_period`` by a task on the event loop and sent
to every page as one ``batch``; a page that connects late first gets the
history. Replay: each page gets the whole (thinned) recording at once and plays
it itself. A page that does not take a batch within ``SEND_TIMEOUT`` is
dropped, so one stuck browser never holds up the others.
"""

from __future__ import annotations

import asyncio
import json
import logging
import signal
from importlib import resources
from typing import Any

from aiohttp import WSMsgType, web

from khepera.tools.view.model import Coalescer, Entry

log = logging.getLogger("khepera.view")
ASSETS = {"view.js": "text/javascript", "view.css": "text/css", "index.html": "text/html"}
SEND_TIMEOUT = 2.0  # [s]


def asset(name: str) -> bytes:
    return (resources.files("khepera.tools.view") / "page" / name).read_bytes()


def dumps(data: Any) -> str:
    return json.dumps(data, separators=(",", ":"))


class ViewServer:
    """One page, many browsers; ``coalescer`` (live) or ``recording`` (replay) feeds them."""

    def __init__(self, hello: dict[str, Any], *, coalescer: Coalescer | None = None,
                 recording: list[Entry] | None = None, flush_period: float = 0.05):  # [s]
        self.hello, self.coalescer, self.recording = hello, coalescer, recording
        self.flush_period = flush_period
        self.clients: set[web.WebSocketResponse] = set()
        self.app = web.Application()
        self.app.router.add_get("/", self._index)
        self.app.router.add_get("/ws", self._socket)
        self.app.router.add_get("/favicon.ico", lambda request: web.Response(status=204))
        self.app.router.add_get("/{name}", self._asset)

    async def _index(self, request: web.Request) -> web.Response:
        return web.Response(body=asset("index.html"), content_type="text/html")

    async def _asset(self, request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in ASSETS:
            raise web.HTTPNotFound()
        return web.Response(body=asset(name), content_type=ASSETS[name])

    async def _socket(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=20.0)
        await ws.prepare(request)
        await ws.send_str(dumps(self.hello))
        if self.recording is not None:
            await ws.send_str(dumps({"type": "recording", "entries": self.recording}))
        elif self.coalescer is not None:
            await ws.send_str(dumps({"type": "batch", "entries": list(self.coalescer.history)}))
            self.clients.add(ws)
        try:
            async for msg in ws:  # the page sends nothing we need; read until it closes
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            self.clients.discard(ws)
        return ws

    async def _flush_forever(self) -> None:
        while True:
            await asyncio.sleep(self.flush_period)
            entries = self.coalescer.take()
            if entries and self.clients:
                await self.broadcast(dumps({"type": "batch", "entries": entries}))

    async def broadcast(self, text: str) -> None:
        for ws in list(self.clients):
            try:
                await asyncio.wait_for(ws.send_str(text), SEND_TIMEOUT)
            except (asyncio.TimeoutError, ConnectionError, RuntimeError) as exc:
                log.warning("dropped a page that did not take its update: %s", type(exc).__name__)
                self.clients.discard(ws)
                await ws.close()

    async def run(self, host: str, port: int, announce) -> None:
        """Serve until SIGINT / SIGTERM; ``announce(url)`` once listening."""
        runner = web.AppRunner(self.app, handle_signals=False, access_log=None)
        await runner.setup()
        try:
            site = web.TCPSite(runner, host, port)
            await site.start()
            bound = runner.addresses[0]
            announce(f"http://{'[' + host + ']' if ':' in host else host}:{bound[1]}/")
            stop = asyncio.Event()
            loop = asyncio.get_running_loop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, stop.set)
            flusher = asyncio.create_task(self._flush_forever()) if self.coalescer is not None else None
            await stop.wait()
            if flusher:
                flusher.cancel()
            for ws in list(self.clients):
                await ws.close()
        finally:
            await runner.cleanup()
