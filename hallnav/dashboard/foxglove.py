"""Serve the fleet to the Foxglove app, live, over Foxglove's WebSocket protocol (Foxglove's SDK).

Usage::

    hallnav foxglove --profile local          # on this machine; then in Foxglove: Open connection,
                                              # Foxglove WebSocket, ws://127.0.0.1:8765
    hallnav foxglove --connect tcp/10.0.0.5:7447 --zenoh-config /etc/hallnav/zenoh/dashboard.json5 \\
        --host 0.0.0.0 --port 8765

It is a dashboard like any other: it logs in as the read-only ``dashboard`` role, subscribes to
``hallnav/*/telemetry/**`` and ``hallnav/fleet/telemetry``, asks the ``hallnav/map`` queryable
for the map (again whenever the fleet line names another map hash), and serves:

    /map                      foxglove.SceneUpdate     hallways as corridors of their width with their
                                                       IDs, intersections, places as text (frame "map")
    /robots                   foxglove.SceneUpdate     each robot: an arrow and "name mode safety",
                                                       green ok, amber slow, red stop/estop, grey unknown
    /routes                   foxglove.SceneUpdate     each robot's route from the step it is on
    /tf                       foxglove.FrameTransform  map -> <r>/base_link
    /<r>/pose                 foxglove.PoseInFrame     the robot's pose in "map"
    /<r>/prediction           JSON (schema)            what its network sees: hallway, confidence,
                                                       intersection, goal point, driveable boundary
    /<r>/telemetry/<kind>     JSON (schema)            pose, mission, safety, health as published
    /fleet/telemetry          JSON (schema)            the fleet line

The pose is the telemetry's ``x``, ``y``, ``heading`` where the mission service sends them;
otherwise the robot is drawn at the middle of the hallway it has localised itself in. A client
that subscribes gets the latest value of a topic at once (the map is sent only when it changes).

Not shown: the virtual laser scan and camera frames. They are on the edge's keys, which the
dashboard role may not read (deploy/zenoh/router.json5); record them with ``hallnav edge
--record-mcap`` and open the file in Foxglove instead.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import queue
import time
from typing import Any

log = logging.getLogger(__name__)

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
MAP_RETRY_S = 3.0
SAFETY_COLOURS = {"ok": (0.1, 0.75, 0.2), "slow": (0.95, 0.65, 0.0), "stop": (0.9, 0.1, 0.1),
                  "estop": (0.9, 0.1, 0.1)}
UNKNOWN_COLOUR = (0.55, 0.55, 0.55)

_N = {"type": "number"}
_I = {"type": "integer"}
_S = {"type": "string"}
_B = {"type": "boolean"}


def _opt(t: dict) -> dict:
    return {"anyOf": [t, {"type": "null"}]}


def _obj(title: str, props: dict) -> dict:
    return {"title": title, "type": "object", "properties": props}


_STEP = _obj("RouteStep", {"hallway": _I, "turn": _S, "stop_at": _opt(_N)})
_PAIR = {"type": "array", "items": _N, "minItems": 2, "maxItems": 2}
SCHEMAS: dict[str, dict] = {   # docs/telemetry.md; hallnav.offboard.telemetry has the strict decoders
    "pose": _obj("hallnav.PoseTelemetry", {
        "robot": _S, "t": _N, "hallway": _opt(_I), "hallway_raw": _opt(_I), "hallway_conf": _N,
        "intersection": _N, "goal": _opt(_PAIR), "seq": _I, "age_s": _opt(_N), "along_m": _opt(_N),
        "x": _opt(_N), "y": _opt(_N), "heading": _opt(_N), "source": _S,
        "driveable": _opt({"type": "array", "items": _I})}),
    "mission": _obj("hallnav.MissionTelemetry", {
        "robot": _S, "t": _N, "id": _opt(_S), "state": _S, "dest": _opt(_S), "dest_hallway": _opt(_I),
        "steps": {"type": "array", "items": _STEP}, "step": _opt(_I), "replans": _I, "reason": _S}),
    "safety": _obj("hallnav.SafetyTelemetry", {
        "robot": _S, "t": _N, "state": _S, "reason": _S, "mode": _S,
        "last_events": {"type": "array", "items": _obj("EventSummary", {
            "t": _N, "kind": _S, "detail": _S, "hallway": _opt(_I)})}}),
    "health": _obj("hallnav.HealthTelemetry", {
        "robot": _S, "t": _N, "frame_hz": _N, "infer_ms": _N, "e2e_ms": _N, "edge_drops": _I, "predictions": _I,
        "seq_gaps": _I, "events": _I, "decode_errors": _I, "decode_errors_by_key": {"type": "object"},
        "latency_p50_ms": _opt(_N), "latency_p99_ms": _opt(_N), "link": _S, "link_changes": _I,
        "edge_alive": _B, "map_match": _opt(_B)}),
    "fleet": _obj("hallnav.FleetTelemetry", {
        "t": _N, "map": _S, "decode_errors": _I, "robots_refused": _I,
        "closed": {"type": "array", "items": _I}, "blocked": {"type": "array", "items": {"type": "object"}},
        "robots": {"type": "array", "items": _obj("FleetEntry", {
            "robot": _S, "alive": _B, "link": _S, "mode": _S, "safety": _S, "hallway": _opt(_I),
            "mission": _opt(_S), "state": _S, "dest": _opt(_S), "step": _opt(_I)})}}),
    "prediction": _obj("hallnav.LivePrediction", {
        "robot": _S, "t": _N, "seq": _I, "hallway": _opt(_I), "hallway_raw": _opt(_I), "hallway_conf": _N,
        "intersection": _N, "goal": _opt(_PAIR),
        "driveable": _opt({"type": "array", "items": _N, "description": "fraction of the image height"})}),
}


# -- pure: where a robot is, what the scene holds -------------------------------------------------------------


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def robot_pose(map_: Any, pose: dict | None, fleet_hallway: int | None = None) -> tuple[float, float, float] | None:
    """(x, y, heading) in map metres: the telemetry's own, else the middle of its hallway, else None."""
    pose = pose or {}
    x, y, h = _num(pose.get("x")), _num(pose.get("y")), _num(pose.get("heading"))
    if x is not None and y is not None:
        return x, y, h or 0.0
    hallway = pose.get("hallway") if isinstance(pose.get("hallway"), int) else fleet_hallway
    if map_ is None or hallway not in getattr(map_, "directed", {}):
        return None
    d = map_.directed[hallway]
    mid = d.length / 2.0
    px, py = d.point_at(mid)
    return float(px), float(py), float(d.heading_at(mid))


def live_prediction(pose: dict) -> dict:
    """The network's view out of pose telemetry: driveable as fractions of the image height."""
    drive = pose.get("driveable")
    return {"robot": pose.get("robot"), "t": pose.get("t"), "seq": pose.get("seq"), "hallway": pose.get("hallway"),
            "hallway_raw": pose.get("hallway_raw"), "hallway_conf": pose.get("hallway_conf"),
            "intersection": pose.get("intersection"), "goal": pose.get("goal"),
            "driveable": [round(b / 255.0, 4) for b in drive] if isinstance(drive, list) else None}


def route_polylines(map_: Any, mission: dict | None) -> list[list[tuple[float, float]]]:
    """The hallways of an active mission's route from the step the robot is on, as map polylines."""
    if map_ is None or not mission or mission.get("state") not in ("planned", "dispatched", "underway", "paused"):
        return []
    steps = mission.get("steps") or []
    first = mission.get("step") if isinstance(mission.get("step"), int) else 0
    out = []
    for s in steps[first:]:
        d = map_.directed.get(s.get("hallway")) if isinstance(s, dict) else None
        if d is not None:
            out.append([(float(p[0]), float(p[1])) for p in d.polyline])
    return out


class _Fox:
    """The foxglove SDK's message classes and channels, imported on first use (not at --help)."""

    def __init__(self) -> None:
        import foxglove
        from foxglove import channels, messages

        self.sdk, self.ch, self.m = foxglove, channels, messages

    def colour(self, rgb: tuple[float, float, float], a: float = 1.0):
        return self.m.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=a)

    def quat(self, heading: float):
        return self.m.Quaternion(x=0.0, y=0.0, z=math.sin(heading / 2), w=math.cos(heading / 2))

    def pose(self, x: float, y: float, heading: float = 0.0, z: float = 0.0):
        return self.m.Pose(position=self.m.Vector3(x=x, y=y, z=z), orientation=self.quat(heading))

    def text(self, x: float, y: float, text: str, size: float = 14.0, rgb=(1.0, 1.0, 1.0), z: float = 0.5):
        return self.m.TextPrimitive(pose=self.pose(x, y, z=z), billboard=True, font_size=size, scale_invariant=True,
                                    color=self.colour(rgb), text=text)

    def line(self, pts, thickness: float, rgb, a: float = 1.0, z: float = 0.0, scale_invariant: bool = False):
        return self.m.LinePrimitive(type=self.m.LinePrimitiveLineType.LineStrip, pose=self.pose(0.0, 0.0),
                                    thickness=thickness, scale_invariant=scale_invariant,
                                    points=[self.m.Point3(x=float(x), y=float(y), z=z) for x, y in pts],
                                    color=self.colour(rgb, a))

    def map_scene(self, map_: Any):
        """The map: each hallway a translucent corridor of its width, a centre line and its IDs;
        intersections as discs with their ID; places as text."""
        m = self.m
        lines, texts, discs = [], [], []
        for h in map_.hallways:
            d = map_.directed[h.ids[0]]
            pts = [(float(p[0]), float(p[1])) for p in d.polyline]
            lines.append(self.line(pts, h.width, (0.35, 0.45, 0.6), a=0.35))
            lines.append(self.line(pts, 1.5, (0.8, 0.85, 0.95), z=0.01, scale_invariant=True))
            mx, my = d.point_at(d.length / 2)
            texts.append(self.text(float(mx), float(my), f"{h.ids[0]}/{h.ids[1]}", 11.0, (0.7, 0.8, 1.0)))
        for i in map_.intersections.values():
            x, y = i.xy
            r = map_.intersection_radius(i.id)
            discs.append(m.CylinderPrimitive(pose=self.pose(x, y, z=0.02), size=m.Vector3(x=2 * r, y=2 * r, z=0.04),
                                             color=self.colour((0.9, 0.9, 0.9), 0.5)))
            texts.append(self.text(x, y, f"({i.id})", 12.0, (0.95, 0.95, 0.95)))
        for p in map_.places.values():
            d = map_.directed[p.hallway]
            x, y = d.point_at(p.at * d.length)
            texts.append(self.text(float(x), float(y), p.name, 15.0, (1.0, 0.85, 0.3), z=1.0))
        return m.SceneUpdate(entities=[m.SceneEntity(frame_id="map", id=f"map/{map_.name}", lines=lines, texts=texts,
                                                     cylinders=discs)])


# -- the bridge: Zenoh in, Foxglove out --------------------------------------------------------------------------


class Bridge:
    """Owns the Foxglove server and channels; ``step`` handles what the Zenoh callbacks queued."""

    def __init__(self, session, host: str, port: int) -> None:
        self.fox = fox = _Fox()
        self.session = session
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.ctx = fox.sdk.Context()
        inbox = self.inbox

        class Listener:   # SDK thread: only hand off
            def on_subscribe(self, client, channel) -> None:
                inbox.put(("subscribed", channel.topic, None))

        self.server = fox.sdk.start_server(name="hallnav", host=host, port=port, context=self.ctx,
                                           server_listener=Listener())
        self.port = self.server.port
        self.channels: dict[str, Any] = {}
        self.latest: dict[str, Any] = {}       # topic -> last message logged (sent again to a new subscriber)
        self.map: Any = None
        self.map_asked = -math.inf
        self.values: dict[tuple[str, str], dict] = {}   # (robot, kind) -> latest telemetry
        self.fleet: dict | None = None
        self.bad = 0
        self._declared: list = []
        for name in ("/map", "/robots", "/routes"):
            self.channels[name] = fox.ch.SceneUpdateChannel(name, context=self.ctx)
        self.channels["/tf"] = fox.ch.FrameTransformChannel("/tf", context=self.ctx)

    # Zenoh side (callbacks: decode-free hand-off) -----------------------------------------------

    def declare(self) -> None:
        from hallnav.shared import keys

        s = self.session
        self._declared.append(s.declare_subscriber(keys.ANY_TELEMETRY, self._on_sample))
        self._declared.append(s.declare_subscriber(keys.FLEET_TELEMETRY, self._on_sample))
        s.get(keys.ANY_TELEMETRY, handler=self._on_reply, timeout=5.0)   # the latest of each, at once
        self.ask_map()

    def _on_sample(self, sample) -> None:
        self.inbox.put(("sample", str(sample.key_expr), sample.payload.to_bytes()))

    def _on_reply(self, reply) -> None:
        if reply.ok is not None:
            self.inbox.put(("sample", str(reply.ok.key_expr), reply.ok.payload.to_bytes()))

    def ask_map(self) -> None:
        from hallnav.shared import keys

        self.map_asked = time.monotonic()
        self.session.get(keys.MAP, handler=self._on_reply, timeout=5.0)

    def close(self) -> None:
        for d in self._declared:
            try:
                d.undeclare()
            except Exception:
                pass
        self.server.stop()

    # the loop ------------------------------------------------------------------------------------------

    def step(self, timeout: float = 0.5) -> None:
        try:
            item = self.inbox.get(timeout=timeout)
        except queue.Empty:
            item = None
        changed: set[str] = set()
        while item is not None:
            what, key, payload = item
            if what == "subscribed":
                if key in self.latest:
                    self.channels[key].log(self.latest[key])
            else:
                changed |= self._handle(key, payload)
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                item = None
        if self.map is None and time.monotonic() - self.map_asked >= MAP_RETRY_S:
            self.ask_map()
        if changed:
            try:
                self._publish(changed)
            except (ValueError, TypeError, KeyError, AttributeError) as exc:   # odd but valid JSON: count, go on
                self.bad += 1
                log.warning("could not draw %s (%d bad so far): %s", sorted(changed), self.bad, exc)

    def _handle(self, key: str, payload: bytes) -> set[str]:
        """Store one sample; returns the robots whose view changed ("" for the map)."""
        from hallnav.shared import keys

        try:
            value = json.loads(payload)
            if not isinstance(value, dict):
                raise ValueError("expected a JSON object")
            if key == keys.MAP:
                return self._new_map(value)
            if key == keys.FLEET_TELEMETRY:
                self.fleet = value
                self._log_json("/fleet/telemetry", "fleet", value)
                if self.map is not None and value.get("map") not in (None, self.map.hash) \
                        and time.monotonic() - self.map_asked >= MAP_RETRY_S:
                    self.ask_map()   # the service plans on another map now
                return {e["robot"] for e in value.get("robots", []) if isinstance(e, dict) and "robot" in e}
            robot, kind = keys.robot_of(key), keys.telemetry_kind_of(key)
        except (ValueError, KeyError, TypeError) as exc:
            self.bad += 1
            if self.bad in (1, 10) or self.bad % 1000 == 0:
                log.warning("bad telemetry on %s (%d so far): %s", key, self.bad, exc)
            return set()
        self.values[(robot, kind)] = value
        self._log_json(f"/{robot}/telemetry/{kind}", kind, value)
        if kind == "pose":
            self._log_json(f"/{robot}/prediction", "prediction", live_prediction(value))
        return {robot}

    def _new_map(self, data: dict) -> set[str]:
        from hallnav.shared.mapfile import parse_map

        m = parse_map(data, "hallnav/map")
        if self.map is None or m.hash != self.map.hash:
            self.map = m
            log.info("map %s (%s): %d hallways", m.name, m.hash, len(m.hallways))
            self._log("/map", self.fox.map_scene(m))
            return {r for r, _ in self.values}
        return set()

    def _log(self, topic: str, msg: Any) -> None:
        self.latest[topic] = msg
        self.channels[topic].log(msg)

    def _log_json(self, topic: str, schema: str, value: dict) -> None:
        if topic not in self.channels:
            self.channels[topic] = self.fox.sdk.Channel(topic, schema=SCHEMAS[schema], context=self.ctx)
        self._log(topic, value)

    def _fleet_entry(self, robot: str) -> dict:
        for e in (self.fleet or {}).get("robots", []):
            if isinstance(e, dict) and e.get("robot") == robot:
                return e
        return {}

    def _publish(self, robots: set[str]) -> None:
        fox, m = self.fox, self.fox.m
        fleet_robots = {name for e in (self.fleet or {}).get("robots", [])
                        if isinstance(e, dict) and isinstance(name := e.get("robot"), str)}
        known = sorted({r for r, _ in self.values} | fleet_robots)
        entities, routes, tfs = [], [], []
        for r in known:
            fleet = self._fleet_entry(r)
            safety = self.values.get((r, "safety"), {})
            where = robot_pose(self.map, self.values.get((r, "pose")), fleet.get("hallway"))
            state = safety.get("state") or fleet.get("safety") or "unknown"
            mode = safety.get("mode") or fleet.get("mode") or "unknown"
            rgb = SAFETY_COLOURS.get(state, UNKNOWN_COLOUR)
            if where is not None:
                x, y, h = where
                entities.append(m.SceneEntity(
                    frame_id="map", id=f"robot/{r}",
                    arrows=[m.ArrowPrimitive(pose=fox.pose(x, y, h, z=0.1), shaft_length=0.7, shaft_diameter=0.25,
                                             head_length=0.4, head_diameter=0.6, color=fox.colour(rgb))],
                    texts=[fox.text(x, y, f"{r} {mode} {state}", 14.0, rgb, z=1.2)]))
                if r in robots:
                    self._log_pose(r, x, y, h)
                tfs.append((r, x, y, h))
            lines = [fox.line(pts, 4.0, rgb, z=0.05, scale_invariant=True)
                     for pts in route_polylines(self.map, self.values.get((r, "mission")))]
            routes.append(m.SceneEntity(frame_id="map", id=f"route/{r}", lines=lines))
        self._log("/robots", m.SceneUpdate(entities=entities))
        self._log("/routes", m.SceneUpdate(entities=routes))
        for r, x, y, h in tfs:
            if r in robots:
                self.channels["/tf"].log(m.FrameTransform(parent_frame_id="map", child_frame_id=f"{r}/base_link",
                                                          translation=m.Vector3(x=x, y=y, z=0.0),
                                                          rotation=fox.quat(h)))

    def _log_pose(self, robot: str, x: float, y: float, h: float) -> None:
        topic = f"/{robot}/pose"
        if topic not in self.channels:
            self.channels[topic] = self.fox.ch.PoseInFrameChannel(topic, context=self.ctx)
        now = time.time_ns()
        self._log(topic, self.fox.m.PoseInFrame(timestamp=self.fox.m.Timestamp(now // 10**9, now % 10**9),
                                                frame_id="map", pose=self.fox.pose(x, y, h)))


# -- the command ------------------------------------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    from hallnav.shared import profiles

    profiles.add_link_options(p, "dashboard")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default %(default)s; 0.0.0.0: all)")
    p.add_argument("--port", type=int, default=8765, help="WebSocket port (default %(default)s; 0: any free one)")


def run(args: argparse.Namespace) -> int:
    from hallnav.shared import profiles, systemd
    from hallnav.shared.errors import CommandError
    from hallnav.shared.session import SessionConfig, open_session

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        over = profiles.zenoh_overrides("dashboard", args.profile, args.connect, args.zenoh_config)
        over.setdefault("mode", "client")
        if not over.get("connect") and not over.get("config_file"):
            over["connect"] = [DEFAULT_CONNECT]
        cfg = SessionConfig(**over)
    except (ValueError, TypeError) as exc:
        raise CommandError(str(exc), 2) from None
    if not 0 <= args.port <= 65535:
        raise CommandError(f"--port {args.port}: expected 0..65535", 2)
    stop = systemd.install_stop_handlers()
    try:
        session = open_session(cfg)
    except RuntimeError as exc:
        raise CommandError(str(exc), 1) from None
    try:
        try:
            bridge = Bridge(session, args.host, args.port)
        except RuntimeError as exc:   # the port is taken, the address is not this machine's
            raise CommandError(f"cannot serve on {args.host}:{args.port}: {exc}", 1) from None
        try:
            bridge.declare()
            log.info("Foxglove WebSocket on ws://%s:%d (Foxglove: Open connection, Foxglove WebSocket)",
                     args.host, bridge.port)
            systemd.notify_ready(f"foxglove bridge on port {bridge.port}")
            while not stop.is_set():
                bridge.step()
        finally:
            bridge.close()
    finally:
        session.close()
    return 0
