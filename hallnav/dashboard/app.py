"""The dashboard's web application (Starlette): the page, its WebSocket stream, logins and actions.

``Dashboard`` owns what the server shares between requests: the ``Hub`` of
telemetry, the browsers connected (each a ``Client`` with at most one frame in
flight), and the operators logged in (a token in an HttpOnly cookie mapped to
that operator's own Zenoh session). One broadcast task sends every browser
the changes since what it last took, ten times a second; a browser still busy
with its previous frame is skipped and gets the coalesced changes next time.

Imported by ``server.run`` only (it imports starlette).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from hallnav.dashboard.actions import MAX_BODY, ActionError, parse_action, parse_json_body
from hallnav.dashboard.hub import Hub
from hallnav.dashboard.server import COOKIE, MAX_OPERATORS, SEND_TIMEOUT_S, STATIC, WS_MAX_FRAME
from hallnav.shared import systemd

if TYPE_CHECKING:   # the adapter imports zenoh: at run time only where an operator logs in
    from hallnav.dashboard.adapter import OperatorLink

log = logging.getLogger("hallnav.dashboard")


@dataclass(eq=False)
class Client:
    """One browser's WebSocket: the hub seq it has taken, and whether a frame is on its way."""

    ws: WebSocket
    cursor: int = 0
    sent: int = 0
    skipped: int = 0
    closed: bool = False
    lock: asyncio.Lock = field(default_factory=asyncio.Lock)   # one frame in flight at a time

    @property
    def busy(self) -> bool:
        return self.lock.locked()


class Dashboard:
    def __init__(self, hub: Hub, session_cfg, action_timeout: float = 5.0, tick_s: float = 0.1,
                 operator_factory: Callable[[str, str], OperatorLink] | None = None):
        self.hub = hub
        self.session_cfg = session_cfg
        self.action_timeout = action_timeout
        self.tick_s = tick_s
        self.clients: set[Client] = set()
        self.operators: dict[str, OperatorLink] = {}  # token -> the operator's session
        self.started: Callable[[], bool] = lambda: True
        self._operator_factory = operator_factory
        self._tasks: set[asyncio.Task] = set()
        self._watchdog = systemd.Watchdog()
        self._ready = False
        self.refused_frames = 0

    # --- the stream ---------------------------------------------------------------

    async def broadcast(self) -> None:
        """Every tick: the changes since the last tick, once, to every browser that took the last one."""
        last = self.hub.seq
        while True:
            await asyncio.sleep(self.tick_s)
            self._watchdog.kick()
            if not self._ready and self.started():
                self._ready = systemd.notify_ready(f"serving {len(self.clients)} browsers") or True
            seq, shared = self.hub.frame_since(last)
            for client in list(self.clients):
                if client.busy or client.closed:
                    client.skipped += 1
                    continue
                if client.cursor == last:
                    frame, upto = shared, seq
                else:
                    upto, frame = self.hub.frame_since(client.cursor)
                if frame is None:
                    client.cursor = upto
                    continue
                self._spawn(self._send(client, frame, upto))
            last = seq

    def _spawn(self, coro) -> None:
        task = asyncio.ensure_future(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _send(self, client: Client, frame: str, upto: int) -> None:
        try:
            async with client.lock:
                await asyncio.wait_for(client.ws.send_text(frame), SEND_TIMEOUT_S)
            client.cursor = upto
            client.sent += 1
        except Exception as exc:   # a browser gone or too slow: drop it, never the server
            log.info("dropping a browser: %s", type(exc).__name__)
            client.closed = True
            self.clients.discard(client)
            with contextlib.suppress(Exception):
                await client.ws.close(code=1011)

    async def websocket(self, ws: WebSocket) -> None:
        await ws.accept()
        client = Client(ws)
        upto, frame = self.hub.frame_since(0, kind="snapshot")
        try:
            await ws.send_text(frame or "")
            client.cursor = upto
            self.clients.add(client)
            while True:
                message = await ws.receive()
                if message["type"] == "websocket.disconnect":
                    break
                text = message.get("text")
                if text is None:
                    self.refused_frames += 1
                    reply: dict | None = {"type": "error", "error": "binary frame refused: send JSON text"}
                else:
                    reply = self.client_frame(text)
                if reply is not None:
                    async with client.lock:
                        await asyncio.wait_for(ws.send_text(json.dumps(reply)), SEND_TIMEOUT_S)
        except (WebSocketDisconnect, RuntimeError, asyncio.TimeoutError):
            pass   # the browser is gone, or too slow to take a pong
        finally:
            client.closed = True
            self.clients.discard(client)

    def client_frame(self, text: str) -> dict | None:
        """A browser's frame: a ping gets a pong; anything else an error frame (the socket stays open)."""
        if len(text) > WS_MAX_FRAME:
            self.refused_frames += 1
            return {"type": "error", "error": f"frame of {len(text)} characters is over {WS_MAX_FRAME}"}
        try:
            value = json.loads(text)
        except ValueError as exc:
            self.refused_frames += 1
            return {"type": "error", "error": f"frame is not JSON: {exc}"}
        if not isinstance(value, dict) or value.get("type") != "ping":
            self.refused_frames += 1
            return {"type": "error", "error": 'expected {"type": "ping"}; actions go to POST /api/action'}
        return {"type": "pong", "t": time.time(), "echo": value.get("t") if isinstance(value.get("t"), float | int)
                else None}

    # --- logins and actions -----------------------------------------------------

    def _operator(self, request: Request) -> OperatorLink | None:
        token = request.cookies.get(COOKIE)
        return self.operators.get(token) if token else None

    async def login(self, request: Request) -> Response:
        try:
            value = parse_json_body(await _body(request))
            user, password = _credential(value, "user"), _credential(value, "password")
        except ActionError as exc:
            return _refusal(exc.status, "bad_request" if exc.status == 400 else "too_large", exc.reason)
        if len(self.operators) >= MAX_OPERATORS:
            return _refusal(429, "too_many", f"{MAX_OPERATORS} operators are logged in; log one out first")
        link = self._new_operator(user, password)
        try:
            await run_in_threadpool(link.open)
        except RuntimeError as exc:
            return _refusal(401, "login_refused", f"login refused: {exc}")
        old = self._operator(request)
        token = secrets.token_urlsafe(24)
        self.operators[token] = link
        response = JSONResponse({"ok": True, "operator": user})
        response.set_cookie(COOKIE, token, httponly=True, samesite="strict", path="/")
        if old is not None:
            await run_in_threadpool(self._close_operator, request.cookies.get(COOKIE))
        log.info("operator %r logged in", user)
        return response

    def _new_operator(self, user: str, password: str) -> OperatorLink:
        if self._operator_factory is not None:
            return self._operator_factory(user, password)
        from hallnav.dashboard.adapter import OperatorLink
        return OperatorLink(self.session_cfg, user, password, timeout=self.action_timeout)

    def _close_operator(self, token: str | None) -> None:
        link = self.operators.pop(token, None) if token else None
        if link is not None:
            link.close()

    async def logout(self, request: Request) -> Response:
        await run_in_threadpool(self._close_operator, request.cookies.get(COOKIE))
        response = JSONResponse({"ok": True, "operator": None})
        response.delete_cookie(COOKIE, path="/")
        return response

    async def whoami(self, request: Request) -> Response:
        link = self._operator(request)
        return JSONResponse({"operator": link.user if link is not None else None})

    async def action(self, request: Request) -> Response:
        link = self._operator(request)
        if link is None:
            return _refusal(403, "not_logged_in", "read-only: log in as an operator to act")
        try:
            action = parse_action(parse_json_body(await _body(request)), self.hub.robots(), self.hub.get("map"))
        except ActionError as exc:
            code = {404: "unknown_robot", 413: "too_large"}.get(exc.status, "bad_request")
            return _refusal(exc.status, code, exc.reason)
        log.info("operator %r: %s", link.user, action)
        status, body = await run_in_threadpool(link.perform, action)
        body["action"] = action.action
        return JSONResponse(body, status_code=status)

    # --- reading ---------------------------------------------------------------

    async def state(self, request: Request) -> Response:
        seq, changes = self.hub.changes_since(0)
        return Response(f'{{"seq":{seq},"values":{{{",".join(f"{json.dumps(t)}:{v}" for t, v in changes)}}}}}',
                        media_type="application/json")

    async def health(self, request: Request) -> Response:
        s = self.hub.stats
        return JSONResponse({"ok": True, "topics": self.hub.topics(), "received": s.received,
                             "refused": s.refused, "last_problem": s.last_problem, "browsers": len(self.clients),
                             "operators": len(self.operators), "refused_frames": self.refused_frames,
                             "map": self.hub.get("map") is not None})

    def close(self) -> None:
        for token in list(self.operators):
            self._close_operator(token)


async def _body(request: Request) -> bytes:
    """The request body, refused (413) past MAX_BODY without reading the rest."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > MAX_BODY:
        raise ActionError(413, f"request body of {declared} bytes is over the {MAX_BODY}-byte limit")
    body = b""
    async for chunk in request.stream():
        body += chunk
        if len(body) > MAX_BODY:
            raise ActionError(413, f"request body is over the {MAX_BODY}-byte limit")
    return body


def _credential(value: dict, name: str) -> str:
    """``value[name]`` if it is a non-empty string of at most 128 characters, else ActionError 400."""
    given = value.get(name)
    if not isinstance(given, str) or not given or len(given) > 128:
        raise ActionError(400, f"{name} must be a non-empty string of at most 128 characters")
    return given


def _refusal(status: int, code: str, reason: str) -> JSONResponse:
    return JSONResponse({"ok": False, "code": code, "reason": reason}, status_code=status)


def _same_origin(request: Request) -> bool:
    origin = request.headers.get("origin")
    return origin is None or origin.split("://", 1)[-1] == request.headers.get("host")


def build_app(dash: Dashboard) -> Starlette:
    def post(handler):
        async def guarded(request: Request) -> Response:
            if not _same_origin(request):
                return _refusal(403, "cross_origin", "cross-origin request refused")
            try:
                return await handler(request)
            except ActionError as exc:
                return _refusal(exc.status, "too_large" if exc.status == 413 else "bad_request", exc.reason)
        return guarded

    async def index(request: Request) -> Response:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    @contextlib.asynccontextmanager
    async def lifespan(app):
        task = asyncio.ensure_future(dash.broadcast())
        try:
            yield
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            await run_in_threadpool(dash.close)

    return Starlette(routes=[
        Route("/", index),
        Route("/api/state", dash.state),
        Route("/api/whoami", dash.whoami),
        Route("/healthz", dash.health),
        Route("/api/login", post(dash.login), methods=["POST"]),
        Route("/api/logout", post(dash.logout), methods=["POST"]),
        Route("/api/action", post(dash.action), methods=["POST"]),
        WebSocketRoute("/ws", dash.websocket),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ], lifespan=lifespan)
