"""The GUI's web server, a task of the run on the run's own loop (uvicorn serving a Starlette app).

``GuiServer`` binds its socket when made (so a taken port is found, and the address printed,
before any vehicle is touched), then is attached to the run like the terminal console: ``attach``
starts the server and the live source, ``detach`` ends both and awaits them. Nothing outlives the
run. A ``source`` gives the page its data: ``LiveSource`` (the run's event stream, commands through
the operator path) or ``hail.replay.ReplaySource``.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import socket
import sys
from importlib import resources
from typing import Any, Protocol, TextIO

from .. import clock
from ..errors import CommandRejected, ConfigError, HailError
from . import DEFAULT_PORT
from .access import COOKIE, DEFAULT_HOST, Access, needs_token, new_token
from .feed import Feed, dumps

try:
    import uvicorn
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import HTMLResponse, JSONResponse, PlainTextResponse, Response
    from starlette.routing import Mount, Route, WebSocketRoute
    from starlette.staticfiles import StaticFiles
    from starlette.websockets import WebSocket, WebSocketDisconnect
except ImportError as exc:  # pragma: no cover - the extra is missing
    raise ConfigError("--gui", f"the GUI needs the gui extra ({exc.name} is missing)", None,
                      "pip install 'hail-sdk[gui]'") from None

SEND_PERIOD_S = 0.1  # wall seconds between batches to one page: states at up to 10 Hz per vehicle
PORT_TRIES = 20  # a taken port falls back to one of the next ones
MAX_MESSAGE_CHARS = 4096  # a command from the page is a few words
SHUTDOWN_GRACE_S = 2.0  # at the end of the run, how long the pages' connections have to close


class Source(Protocol):
    feed: Feed

    def hello(self) -> dict: ...
    async def handle(self, message: dict) -> dict | None: ...


def bind(host: str, port: int, out: TextIO, tries: int = PORT_TRIES) -> socket.socket:
    """A listening socket on ``host``, on ``port`` or (taken) the next free one, said on ``out``."""
    for candidate in range(port, min(port + tries, 65536)):
        sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
        try:
            sock.bind((host, candidate))
        except OSError as exc:
            sock.close()
            if exc.errno == errno.EADDRINUSE:
                continue
            raise ConfigError("--gui-host", f"cannot listen on {host}:{candidate}: {exc.strerror or exc}",
                              host, "an address of this machine") from None
        if candidate != port:
            out.write(f"hail: GUI port {port} is taken; using {candidate} instead\n")
        sock.listen(64)
        sock.setblocking(False)
        return sock
    raise ConfigError("--gui-port", f"ports {port} to {port + tries - 1} are all taken", port,
                      "a free port (--gui-port)")


class _Server(uvicorn.Server):
    def capture_signals(self):  # the run owns Ctrl-C and SIGTERM (hail.runner)
        return contextlib.nullcontext()


class GuiServer:
    """The page and its live connection. ``time_scale``: run seconds per wall second on the loop
    it serves from (a paced virtual run's rate; 1 on the real-time loop)."""

    def __init__(self, source_factory, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 token: str | None = None, time_scale: float = 1.0, out: TextIO | None = None):
        self.out = out or sys.stderr
        self.host = host
        self.token = token if token is not None else (new_token() if needs_token(host) else None)
        self.sock = bind(host, port, self.out)
        self.port = self.sock.getsockname()[1]
        self.access = Access(host, self.port, self.token)
        self.time_scale = time_scale
        self._source_factory = source_factory
        self.source: Source | None = None
        self._server: _Server | None = None
        self._task: asyncio.Task | None = None
        self._tasks: set[asyncio.Task] = set()  # commands from pages, each awaited at detach
        self._senders: set[asyncio.Task] = set()  # each page's batches (awaited by its connection's handler)
        self.stop_requested = False

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/" + (f"?token={self.token}" if self.token else "")

    def announce(self) -> None:
        """Say where the page is, once (the token is in the address)."""
        self.out.write(f"hail: GUI at {self.url}\n")
        self.out.flush()

    # -- the run's operator surface ------------------------------------------------------
    def attach(self, swarm, cfg, stop=None) -> None:
        self.source = self._source_factory(swarm, cfg)
        start = getattr(self.source, "start", None)
        if start is not None:
            start()
        self.start()

    def start(self) -> None:
        config = uvicorn.Config(self.app(), lifespan="off", log_level="warning", ws="websockets-sansio",
                                access_log=False, ws_max_size=MAX_MESSAGE_CHARS * 4,
                                timeout_graceful_shutdown=SHUTDOWN_GRACE_S * self.time_scale)  # loop seconds
        self._server = _Server(config)
        self._task = asyncio.get_running_loop().create_task(self._server.serve(sockets=[self.sock]),
                                                            name="hail-gui-server")

    async def detach(self) -> None:
        """End the pages' connections, the server and the source; every task awaited."""
        for t in tuple(self._tasks):
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        if self.source is not None:
            self.source.feed.end()
            if self._senders:  # each page gets its last batch ("ended") before the connections close
                await asyncio.wait(set(self._senders), timeout=SHUTDOWN_GRACE_S * self.time_scale)
            stop = getattr(self.source, "stop", None)
            if stop is not None:
                await stop()
        if self._server is not None:
            self._server.should_exit = True  # the pages are told (close 1012); a page that never answers is cut
        if self._task is not None:
            try:
                await self._task
            finally:
                self._task = None
                if self._server is not None:  # what uvicorn cancelled at its shutdown timeout, awaited here
                    await asyncio.gather(*self._server.server_state.tasks, return_exceptions=True)
        self.sock.close()

    # -- the app --------------------------------------------------------------------------
    def app(self):
        static = resources.files("hail.gui") / "static"
        routes = [Route("/", self._index), Route("/api/hello", self._hello),
                  Route("/favicon.ico", self._no_icon),
                  WebSocketRoute("/ws", self._live),
                  Mount("/static", app=StaticFiles(directory=str(static)), name="static")]
        return _Guarded(Starlette(routes=routes), self.access)

    async def _index(self, request: Request) -> Response:
        html = (resources.files("hail.gui") / "static" / "index.html").read_text()
        response = HTMLResponse(html, headers={"Cache-Control": "no-store"})
        if self.token is not None:
            response.set_cookie(COOKIE, self.token, httponly=True, samesite="strict")
        return response

    async def _no_icon(self, request: Request) -> Response:
        return Response(status_code=204)

    async def _hello(self, request: Request) -> Response:
        return JSONResponse(self.source.hello() if self.source else {})

    async def _live(self, ws: WebSocket) -> None:
        await ws.accept()
        source = self.source
        lock = asyncio.Lock()  # one writer at a time: the batches and the replies

        async def send(obj) -> None:
            async with lock:
                await ws.send_text(dumps(obj))

        sender = asyncio.get_running_loop().create_task(self._send_batches(source, send), name="hail-gui-batches")
        self._senders.add(sender)
        sender.add_done_callback(self._senders.discard)
        try:
            await send({"type": "hello", **source.hello()})
            while True:
                text = await ws.receive_text()
                if len(text) > MAX_MESSAGE_CHARS:
                    await send({"type": "reply", "ok": False, "detail": "message too long"})
                    continue
                self._spawn(self._answer(source, text, send))
        except (WebSocketDisconnect, RuntimeError):
            pass  # the page went away
        finally:
            sender.cancel()
            await asyncio.gather(sender, return_exceptions=True)

    def _spawn(self, coro) -> None:
        task = asyncio.get_running_loop().create_task(coro, name="hail-gui-command")
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _answer(self, source: Source, text: str, send) -> None:
        import json
        try:
            message = json.loads(text)
            if not isinstance(message, dict):
                raise ValueError("a message is a JSON object")
        except ValueError as exc:
            reply = {"ok": False, "reason": "INVALID", "detail": f"not a message: {exc}"}
            message = {}
        else:
            reply = await source.handle(message)
        if reply is not None:
            try:
                await send({"type": "reply", "id": message.get("id"), **reply})
            except Exception:  # the page is gone: its reply with it
                pass

    async def _send_batches(self, source: Source, send) -> None:
        feed, version = source.feed, -1
        while True:
            await feed.wait_after(version)
            version, batch = feed.batch_since(version)
            await send(batch)
            if batch.get("ended"):
                return
            # coalescing happens here: whatever changes meanwhile goes in the next batch
            await asyncio.sleep(SEND_PERIOD_S * self.time_scale)


class _Guarded:
    """ASGI middleware: every request and live connection passes ``Access`` first."""

    def __init__(self, app, access: Access):
        self.app, self.access = app, access

    async def __call__(self, scope, receive, send):
        if scope["type"] in ("http", "websocket"):
            why = self.access.refusal(scope)
            if why is not None:
                if scope["type"] == "websocket":
                    await send({"type": "websocket.close", "code": 1008, "reason": why[:120]})
                else:
                    await PlainTextResponse(f"refused: {why}\n", status_code=403)(scope, receive, send)
                return
        await self.app(scope, receive, send)


class LiveSource:
    """A run as the page sees it: its event stream in, operator commands out."""

    def __init__(self, swarm, cfg, events, scene: dict, clock_info: dict):
        self.swarm, self.cfg, self.events = swarm, cfg, events
        self.scene, self.clock_info = scene, clock_info
        self.feed = Feed(now=clock.now)
        self._sub = None
        self._pump: asyncio.Task | None = None
        self._sampler: asyncio.Task | None = None
        self.sample_period_s = SEND_PERIOD_S * (clock_info.get("rate") or 1.0)  # run seconds

    def hello(self) -> dict:
        return {"mode": "live", "scene": self.scene, "clock": self.clock_info}

    def start(self) -> None:
        # Bounded, drop-oldest and coalescing: the run never waits for the page.
        self._sub = self.events.subscribe(maxlen=4096, coalesce_states=True)
        for v in self.swarm:  # the page starts from where each vehicle is
            if v.telemetry is not None:
                self.feed.put("state", {"vehicle": v.id, "state": v.state})
        loop = asyncio.get_running_loop()
        self._pump = loop.create_task(self._run(), name="hail-gui-feed")
        self._sampler = loop.create_task(self._sample(), name="hail-gui-sampler")

    async def _run(self) -> None:
        async for event in self._sub:
            self.feed.put(event.kind, event.record)

    async def _sample(self) -> None:
        """Each vehicle's state at the page's rate: drivers that report only on change (the
        simulator) move smoothly on the map too."""
        while True:
            for v in self.swarm:
                if v.telemetry is not None:
                    self.feed.put("state", {"vehicle": v.id, "state": v.state})
            await asyncio.sleep(self.sample_period_s)

    async def stop(self) -> None:
        if self._sub is not None:
            self._sub.close()
        for task in (self._pump, self._sampler):
            if task is not None:
                task.cancel()
        await asyncio.gather(*(t for t in (self._pump, self._sampler) if t is not None), return_exceptions=True)

    async def handle(self, message: dict) -> dict | None:
        from ..console import swarm_command

        words = message.get("words")
        if message.get("type") != "command" or not isinstance(words, list) or not words:
            return {"ok": False, "reason": "INVALID", "detail": "expected {type: command, words: [...]}"}
        words = [str(w) for w in words][:8]
        vehicle = words[1] if len(words) > 1 and words[1] in {v.id for v in self.swarm} else None
        base = {"vehicle": vehicle, "command": words[0], "words": words}
        try:
            text = await swarm_command(self.swarm, self.cfg, words)
        except CommandRejected as exc:
            return {**base, "ok": False, "reason": exc.reason.value, "detail": exc.detail}
        except KeyError as exc:
            return {**base, "ok": False, "reason": "INVALID", "detail": f"no vehicle {exc}"}
        except (HailError, ValueError, IndexError) as exc:
            return {**base, "ok": False, "reason": getattr(getattr(exc, "reason", None), "value", "INVALID"),
                    "detail": str(exc)}
        except asyncio.CancelledError:
            raise
        return {**base, "ok": True, "detail": text}


def live_gui(run, *, config_name: str, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
             token: str | None = None, rate: float | None = None, out: TextIO | None = None) -> GuiServer:
    """The GUI of a run from ``build_run``: attach it to the run as its console."""
    from .scene import scene_of

    scene = scene_of(run, config_name)
    clock_info = {"virtual": rate is not None, "rate": rate}
    return GuiServer(lambda swarm, cfg: LiveSource(swarm, cfg, run.events, scene, clock_info),
                     host=host, port=port, token=token, time_scale=rate or 1.0, out=out)
