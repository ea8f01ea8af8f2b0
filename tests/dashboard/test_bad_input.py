"""Bad input to the dashboard server gets a clear error and nothing else: the server keeps serving.

The app runs on uvicorn in this process, logged in to a real `hallnav router`
(the shipped logins); the hub is filled directly with telemetry of robot r1,
which nothing serves.
"""

from __future__ import annotations

import asyncio
import http.cookiejar
import json
import urllib.error
import urllib.request

import pytest

websockets = pytest.importorskip("websockets")


class Browser:
    """HTTP with a cookie jar, as a page's fetch() does."""

    def __init__(self, url: str):
        self.url = url
        self.opener = urllib.request.build_opener(urllib.request.HTTPCookieProcessor(http.cookiejar.CookieJar()))

    def request(self, path: str, body: bytes | dict | None = None, headers: dict | None = None) -> tuple[int, dict]:
        data = json.dumps(body).encode() if isinstance(body, dict) else body
        req = urllib.request.Request(self.url + path, data=data, method="POST" if data is not None else "GET",
                                     headers={"Content-Type": "application/json", **(headers or {})})
        try:
            with self.opener.open(req, timeout=10) as response:
                return response.status, json.loads(response.read())
        except urllib.error.HTTPError as err:
            return err.code, json.loads(err.read())


def _fill(hub) -> None:
    hub.put_payload("hallnav/r1/telemetry/pose", json.dumps({"v": 1, "robot": "r1", "t": 1.0, "hallway": 1}).encode())


def test_actions_need_a_login_and_bad_ones_are_refused_with_a_reason(served):
    _fill(served.hub)
    page = Browser(served.url)
    status, body = page.request("/api/action", {"action": "pause", "robot": "r1"})
    assert status == 403 and body["code"] == "not_logged_in" and "log in" in body["reason"]

    status, body = page.request("/api/login", {"user": "operator"})
    assert status == 400 and "password must be" in body["reason"]
    assert page.request("/api/login", b"x" * 100_000)[0] == 413
    status, body = page.request("/api/login", {"user": "operator", "password": "wrong"})
    assert status == 401 and body["code"] == "login_refused" and "refused it with user 'operator'" in body["reason"]
    assert page.request("/api/action", {"action": "pause", "robot": "r1"})[0] == 403
    status, body = page.request("/api/login", {"user": "operator", "password": "CHANGE-ME-operator-demo"})
    assert status == 200 and body == {"ok": True, "operator": "operator"}
    assert page.request("/api/whoami") == (200, {"operator": "operator"})

    for request, code, words in [
        ({"action": "pause", "robot": "r7"}, 404, "unknown robot 'r7'"),
        ({"action": "close_hallway", "hallway": 64}, 400, "1..63"),
        ({"action": "close_hallway", "hallway": "x"}, 400, "1..63"),
        ({"action": "fly", "robot": "r1"}, 400, "unknown action"),
        (b"{not json", 400, "not JSON"),
        (b"[1]", 400, "JSON object"),
        (b"x" * 5000, 413, "over the 4096-byte limit"),
    ]:
        status, body = page.request("/api/action", request)
        assert (status, body["ok"]) == (code, False) and words in body["reason"], (request, status, body)
    status, body = page.request("/api/action", {"action": "pause", "robot": "r1"},
                                headers={"Origin": "http://evil.example"})
    assert status == 403 and body["code"] == "cross_origin"

    # A valid action with nobody serving the robot: a timeout, said so, not a hang or a crash.
    status, body = page.request("/api/action", {"action": "pause", "robot": "r1"})
    assert status in (503, 504) and body["ok"] is False and body["reason"]

    assert page.request("/api/logout", {})[0] == 200
    assert page.request("/api/action", {"action": "pause", "robot": "r1"})[0] == 403
    status, health = page.request("/healthz")
    assert status == 200 and health["ok"] and health["operators"] == 0


def test_malformed_websocket_frames_get_an_error_frame_and_the_stream_goes_on(served):
    _fill(served.hub)

    async def session() -> list[dict]:
        got = []
        async with websockets.connect(served.url.replace("http", "ws") + "/ws") as ws:
            got.append(json.loads(await ws.recv()))                  # the snapshot
            for frame in ("{not json", "[1, 2]", json.dumps({"type": "goto", "robot": "r1"}), b"\x00\x01",
                          "x" * 5000, json.dumps({"type": "ping", "t": 5})):
                await ws.send(frame)
            while len([g for g in got if g["type"] in ("error", "pong")]) < 6:
                got.append(json.loads(await asyncio.wait_for(ws.recv(), 10)))
            served.hub.put_payload("hallnav/r1/telemetry/pose",
                                   json.dumps({"v": 1, "robot": "r1", "t": 2.0, "hallway": 2}).encode())
            while got[-1]["type"] != "delta":
                got.append(json.loads(await asyncio.wait_for(ws.recv(), 10)))
        return got

    got = asyncio.run(session())
    assert got[0]["type"] == "snapshot" and got[0]["values"]["r1/pose"]["hallway"] == 1
    errors = [g["error"] for g in got if g["type"] == "error"]
    assert len(errors) == 5
    assert "not JSON" in errors[0] and 'expected {"type": "ping"}' in errors[1] and "binary" in errors[3]
    assert "over 4096" in errors[4]
    assert [g["echo"] for g in got if g["type"] == "pong"] == [5]
    assert got[-1]["values"]["r1/pose"]["hallway"] == 2


def test_a_huge_websocket_frame_closes_that_socket_only(served):
    async def huge() -> int | None:
        async with websockets.connect(served.url.replace("http", "ws") + "/ws", max_size=None) as ws:
            await ws.recv()
            await ws.send("x" * 200_000)
            try:
                while True:
                    await asyncio.wait_for(ws.recv(), 10)
            except websockets.ConnectionClosed as closed:
                return closed.rcvd.code if closed.rcvd else None

    assert asyncio.run(huge()) == 1009        # "message too big"

    async def again() -> str:
        async with websockets.connect(served.url.replace("http", "ws") + "/ws") as ws:
            return json.loads(await ws.recv())["type"]

    assert asyncio.run(again()) == "snapshot"
