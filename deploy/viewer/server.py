"""The viewer's web server (aiohttp): the page, a recording's data, a live run's WebSocket.

Routes: ``/`` the page and ``/static/*`` its ES modules (shipped in the package, nothing from
the network); ``/api/meta`` (JSON), ``/api/frames`` and ``/api/codes`` (a recording's packed
arrays, ``deploy.viewer.data``); ``/api/robot/<id>?frame=F`` (a robot's state: from the
recording, or in a live run from its host's ``robot/<id>/state``); ``/ws`` (live: binary
frames and JSON meta updates).

Live frames go out at most ``max_fps`` per second, latest wins: the feed is pumped once per
period whether or not anyone watches (so statuses are kept up to date), and each browser has
one pending-frame slot that a newer frame overwrites, so a slow browser gets fewer frames and
never holds up the others or the run. :class:`ViewerServer` runs the server on its own event
loop in a background thread (for ``smartswarm run --view``) or in the caller's.
"""
from __future__ import annotations

import asyncio
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web

from deploy.viewer.data import RecordingView
from deploy.viewer.live import LiveFeed
from world.recording import dumps

STATIC = Path(__file__).with_name("static")
MAX_FPS = 10.0  # live frames per second at most
NICE = 10  # the viewer's threads run at this niceness: the run's processes come first


def lower_priority() -> None:
    """Lower the calling thread's CPU priority (Linux nice is per thread; best effort)."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), NICE)
    except (AttributeError, OSError):
        pass


class _Client:
    """One browser's WebSocket with a latest-wins slot for frames."""

    def __init__(self, ws: web.WebSocketResponse) -> None:
        self.ws = ws
        self.frame: bytes | None = None
        self.meta: str | None = None
        self.ready = asyncio.Event()

    def offer(self, frame: bytes | None, meta: str | None) -> None:
        if frame is not None:
            self.frame = frame  # an unsent older frame is dropped
        if meta is not None:
            self.meta = meta
        self.ready.set()

    async def sender(self) -> None:
        while not self.ws.closed:
            await self.ready.wait()
            self.ready.clear()
            meta, self.meta = self.meta, None
            frame, self.frame = self.frame, None
            if meta is not None:
                await self.ws.send_str(meta)
            if frame is not None:
                await self.ws.send_bytes(frame)


def make_app(source: RecordingView | LiveFeed, max_fps: float = MAX_FPS) -> web.Application:
    """The aiohttp application serving ``source`` (a recording or a live feed)."""
    app = web.Application()
    live = isinstance(source, LiveFeed)
    clients: set[_Client] = set()
    last: list[bytes | None] = [None]  # the newest live frame, for a browser that connects
    page = (STATIC / "index.html").read_bytes()

    async def index(_: web.Request) -> web.Response:
        return web.Response(body=page, content_type="text/html")

    async def meta(_: web.Request) -> web.Response:
        return web.Response(text=dumps(source.meta()), content_type="application/json")

    async def frames(_: web.Request) -> web.Response:
        if live:
            raise web.HTTPNotFound(text="a live run has no recorded frames: use /ws")
        return web.Response(body=source.frames_bytes(), content_type="application/octet-stream")

    async def codes(_: web.Request) -> web.Response:
        if live:
            raise web.HTTPNotFound(text="a live run has no recorded frames: use /ws")
        return web.Response(body=source.codes_bytes(), content_type="application/octet-stream")

    async def robot(request: web.Request) -> web.Response:
        try:
            rid = int(request.match_info["id"])
            frame = int(request.query.get("frame", "0"))
        except ValueError:
            raise web.HTTPBadRequest(text="robot id and frame: integers") from None
        if live:
            out = await asyncio.get_running_loop().run_in_executor(None, source.robot, rid)
        else:
            out = source.robot(rid, frame)
        if out is None:
            raise web.HTTPNotFound(text=f"robot {rid}: no state (unknown robot, or its host "
                                   "did not answer)")
        return web.Response(text=dumps(out), content_type="application/json")

    async def ws(request: web.Request) -> web.WebSocketResponse:
        if not live:
            raise web.HTTPNotFound(text="a recording has no live feed")
        sock = web.WebSocketResponse(heartbeat=20.0)
        await sock.prepare(request)
        client = _Client(sock)
        client.offer(last[0], dumps(source.meta()))
        clients.add(client)
        task = asyncio.create_task(client.sender())
        try:
            async for msg in sock:
                if msg.type in (WSMsgType.ERROR, WSMsgType.CLOSE):
                    break
        finally:
            clients.discard(client)
            task.cancel()
        return sock

    async def pump() -> None:
        loop = asyncio.get_running_loop()
        version = -1
        # decoding a 1000-robot frame takes a fraction of a ms: off the event loop, in a thread that
        # yields the CPU to the run
        pool = ThreadPoolExecutor(1, thread_name_prefix="viewer-pump", initializer=lower_priority)
        try:
            while True:
                frame = await loop.run_in_executor(pool, source.pump)
                meta_text = None
                if source.version != version:
                    version = source.version
                    meta_text = dumps(source.meta())
                if frame is not None:
                    last[0] = frame
                if frame is not None or meta_text is not None:
                    for c in list(clients):
                        c.offer(frame, meta_text)
                await asyncio.sleep(1.0 / max_fps)
        finally:
            pool.shutdown(wait=False)

    async def start_pump(app_: web.Application) -> Any:
        task = asyncio.create_task(pump())
        yield
        task.cancel()

    app.router.add_get("/", index)
    app.router.add_get("/api/meta", meta)
    app.router.add_get("/api/frames", frames)
    app.router.add_get("/api/codes", codes)
    app.router.add_get(r"/api/robot/{id}", robot)
    app.router.add_get("/ws", ws)
    app.router.add_static("/static", STATIC)
    if live:
        app.cleanup_ctx.append(start_pump)
    return app


class ViewerServer:
    """The viewer on ``127.0.0.1:port`` in a background thread (``port`` 0: any free one)."""

    def __init__(self, source: RecordingView | LiveFeed, port: int = 0,
                 host: str = "127.0.0.1", max_fps: float = MAX_FPS) -> None:
        self.source = source
        self.host = host
        self.port = port
        self.max_fps = max_fps
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: web.AppRunner | None = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def start(self) -> str:
        """Start serving; the URL. Raises OSError if the port is taken."""
        started = threading.Event()
        error: list[BaseException] = []

        def main() -> None:
            lower_priority()
            loop = asyncio.new_event_loop()
            self._loop = loop
            try:
                loop.run_until_complete(self._serve())
            except BaseException as exc:  # reported to start()'s caller
                error.append(exc)
                started.set()
                return
            started.set()
            loop.run_forever()
            loop.run_until_complete(self._runner.cleanup())
            loop.close()

        self._thread = threading.Thread(target=main, name="viewer", daemon=True)
        self._thread.start()
        started.wait()
        if error:
            raise error[0]
        return self.url

    async def _serve(self) -> None:
        self._runner = web.AppRunner(make_app(self.source, self.max_fps), access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        self.port = int(self._runner.addresses[0][1])  # the port taken when 0

    def stop(self) -> None:
        """Stop serving and join the thread (idempotent)."""
        if self._loop is not None and self._thread is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=5.0)

