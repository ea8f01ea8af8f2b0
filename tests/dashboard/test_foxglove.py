"""``hallnav foxglove`` as a real process behind the real router, logged in as the dashboard role:
a plain Foxglove WebSocket client lists its channels and receives poses while a robot drives."""

from __future__ import annotations

import base64
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time

import pytest

from hallnav.dashboard.foxglove import robot_pose
from hallnav.shared import keys
from hallnav.shared.mapfile import load_map
from tests.conftest import DEFAULT_MAP, REPO

pytest.importorskip("foxglove", reason="hallnav foxglove needs the 'web' extra (foxglove-sdk)")
websockets_sync = pytest.importorskip("websockets.sync.client")
pytest.importorskip("google.protobuf", reason="decoding Foxglove's protobuf schemas needs protobuf")

# The Foxglove WebSocket protocol: foxglove-sdk 0.30 answers only its new name, foxglove.sdk.v1 (same
# messages); the client offers both, as the Foxglove app does.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


class Offboard:
    """Stands in for the mission service, logged in as it: serves the map, publishes telemetry built
    with hallnav.offboard.telemetry -- r1 drives along hallway 1 with x/y, r2 only says its hallway."""

    def __init__(self, session, map_):
        self.session, self.map = session, map_
        self.stop = threading.Event()
        self.queryable = session.declare_queryable(keys.MAP, self._map, complete=True)
        self.thread = threading.Thread(target=self._drive, daemon=True)

    def _map(self, query) -> None:
        from hallnav.shared.session import JSON

        query.reply(keys.MAP, json.dumps(self.map.to_dict()), encoding=JSON)

    def _drive(self) -> None:
        from hallnav.offboard.telemetry import (
            FleetEntry,
            FleetTelemetry,
            MissionTelemetry,
            PoseTelemetry,
            SafetyTelemetry,
        )
        from hallnav.shared.messages import RouteStep
        from hallnav.shared.session import JSON

        d = self.map.directed[1]
        steps = (RouteStep(1, "left"), RouteStep(17, "none"))
        along, seq = 0.0, 0
        while not self.stop.wait(0.05):
            seq += 1
            along = (along + 0.1) % d.length
            x, y = d.point_at(along)
            t = time.time()
            values = {
                keys.telemetry("r1", "pose"): PoseTelemetry(
                    robot="r1", t=t, hallway=1, hallway_raw=1, hallway_conf=0.9, intersection=0.1, goal=(0.5, 0.4),
                    seq=seq, age_s=0.01, along_m=along, x=float(x), y=float(y), heading=float(d.heading_at(along)),
                    source="odometry", driveable=tuple([128] * 64)),
                keys.telemetry("r2", "pose"): PoseTelemetry(robot="r2", t=t, hallway=3, hallway_raw=3,
                                                            hallway_conf=0.8, intersection=0.0, goal=None, seq=seq,
                                                            age_s=None),
                keys.telemetry("r1", "mission"): MissionTelemetry(robot="r1", t=t, id="m1", state="underway",
                                                                  dest="library", dest_hallway=17, steps=steps, step=0,
                                                                  replans=0, reason=""),
                keys.telemetry("r1", "safety"): SafetyTelemetry(robot="r1", t=t, state="slow", reason="person ahead",
                                                                mode="following", last_events=()),
                keys.FLEET_TELEMETRY: FleetTelemetry(t=t, map=self.map.hash, robots=tuple(
                    FleetEntry(robot=r, alive=True, link="up", mode="following", safety="ok", hallway=h, mission=None,
                               state="idle", dest=None, step=None) for r, h in (("r1", 1), ("r2", 3)))),
            }
            for key, value in values.items():
                self.session.put(key, value.to_json(), encoding=JSON)

    def __enter__(self) -> Offboard:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.queryable.undeclare()


def protobuf_class(channel: dict):
    """The message class of a protobuf channel, from the FileDescriptorSet it was advertised with."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def connect(port: int, proc: subprocess.Popen, deadline: float):
    """The WebSocket, once the bridge serves (it takes a moment to open its session and port)."""
    while True:
        assert proc.poll() is None, proc.stderr.read()
        try:
            return websockets_sync.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, open_timeout=2)
        except OSError:   # nothing listens yet
            assert time.monotonic() < deadline, "the bridge never served"
            time.sleep(0.1)


@pytest.fixture
def bridge(router, tmp_path):
    from deploy_helpers import free_port

    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "hallnav.cli", "foxglove", "--connect", router.endpoint,
                             "--zenoh-config", str(REPO / "deploy" / "zenoh" / "dashboard.json5"), "--port", str(port)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        yield proc, port
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()


def test_a_foxglove_client_sees_the_fleet_and_poses_that_move(router, bridge):
    from hallnav.shared.session import open_session

    from deploy_helpers import role_config

    proc, port = bridge
    map_ = load_map(DEFAULT_MAP)
    offboard_session = open_session(role_config("offboard", router.endpoint))
    try:
        with Offboard(offboard_session, map_):
            deadline = time.monotonic() + 40
            with connect(port, proc, deadline) as ws:
                assert ws.subprotocol in SUBPROTOCOLS
                info = json.loads(ws.recv(timeout=10))
                assert info["op"] == "serverInfo" and info["name"] == "hallnav"
                channels: dict[str, dict] = {}
                wanted = {"/map", "/robots", "/routes", "/tf", "/r1/pose", "/r2/pose", "/r1/prediction",
                          "/r1/telemetry/safety", "/r1/telemetry/mission", "/fleet/telemetry"}
                while not wanted <= set(channels):
                    assert time.monotonic() < deadline, f"channels so far: {sorted(channels)}"
                    msg = ws.recv(timeout=10)
                    if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
                        channels.update({c["topic"]: c for c in json.loads(msg)["channels"]})
                assert channels["/r1/pose"]["schemaName"] == "foxglove.PoseInFrame"
                assert channels["/map"]["schemaName"] == "foxglove.SceneUpdate"
                assert channels["/r1/telemetry/safety"]["encoding"] == "json"
                assert json.loads(channels["/r1/telemetry/safety"]["schema"])["title"] == "hallnav.SafetyTelemetry"
                topics = ["/map", "/r1/pose", "/r2/pose", "/r1/telemetry/safety", "/r1/prediction"]
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": i, "channelId": channels[t]["id"]} for i, t in enumerate(topics)]}))
                pose_cls = protobuf_class(channels["/r1/pose"])
                scene_cls = protobuf_class(channels["/map"])
                got: dict[str, list] = {t: [] for t in topics}
                while len({(p.pose.position.x, p.pose.position.y) for p in got["/r1/pose"]}) < 5 \
                        or not all(got.values()):
                    assert time.monotonic() < deadline, {t: len(v) for t, v in got.items()}
                    msg = ws.recv(timeout=10)
                    if isinstance(msg, bytes) and msg[0] == 0x01:
                        sub, _t = struct.unpack_from("<IQ", msg, 1)
                        topic, payload = topics[sub], msg[13:]
                        if topic in ("/r1/pose", "/r2/pose"):
                            got[topic].append(pose_cls.FromString(payload))
                        elif topic == "/map":
                            got[topic].append(scene_cls.FromString(payload))
                        else:
                            got[topic].append(json.loads(payload))
    finally:
        offboard_session.close()
    r1 = got["/r1/pose"]
    assert all(p.frame_id == "map" for p in r1)
    d1 = map_.directed[1]
    for p in r1:   # on hallway 1, where the telemetry said
        _, off = d1.project((p.pose.position.x, p.pose.position.y))
        assert abs(off) < 0.05
    mid = robot_pose(map_, {"hallway": 3})
    r2 = got["/r2/pose"][-1].pose.position
    assert (r2.x, r2.y) == pytest.approx(mid[:2])   # no x/y in its telemetry: the middle of its hallway
    scene = got["/map"][0]
    lines = sum(len(e.lines) for e in scene.entities)
    texts = [t.text for e in scene.entities for t in e.texts]
    assert lines == 2 * len(map_.hallways) and all(p in texts for p in map_.places)
    assert got["/r1/telemetry/safety"][-1]["state"] == "slow"
    assert got["/r1/prediction"][-1]["driveable"] == [round(128 / 255, 4)] * 64
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=15) == 0, proc.stderr.read()


def test_no_router_is_one_line_and_exit_1(tmp_path):
    from deploy_helpers import free_port

    done = subprocess.run([sys.executable, "-m", "hallnav.cli", "foxglove", "--connect",
                           f"tcp/127.0.0.1:{free_port()}", "--port", str(free_port())],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    lines = [ln for ln in done.stderr.strip().splitlines() if ln.startswith("hallnav")]
    assert done.returncode == 1 and lines and "nothing listens at" in lines[-1]


def test_pose_falls_back_to_the_middle_of_the_hallway():
    m = load_map(DEFAULT_MAP)
    d = m.directed[5]
    assert robot_pose(m, {"x": 1.0, "y": 2.0, "heading": 0.5}) == (1.0, 2.0, 0.5)
    x, y, h = robot_pose(m, {"hallway": 5, "x": None})
    assert (x, y) == pytest.approx(tuple(d.point_at(d.length / 2)))
    assert robot_pose(m, {"hallway": None}, fleet_hallway=5) == (x, y, h)
    assert robot_pose(m, {"hallway": None}) is None and robot_pose(None, {"hallway": 5}) is None
