"""``hallnav bench dashboard``: the dashboard server under N robots' telemetry and M browsers.

Usage::

    hallnav bench dashboard --robots 50 --browsers 5 --seconds 20

This process stands in for the mission service: it opens a listening Zenoh
session on a free loopback port, serves ``hallnav/map`` (the default map) and
publishes, for each of ``--robots`` simulated robots, the four telemetry keys
at ``--hz`` (2 Hz, the service's default) with realistic JSON (a pose with its
64-column driveable boundary, a six-step route, ten recent events, health),
and the fleet line at 1 Hz. The dashboard runs as a subprocess
(``python -m hallnav.dashboard``, as ``hallnav dashboard`` does) so its CPU
time can be read from /proc/<pid>/stat apart from the load generator; M
WebSocket clients (the ``websockets`` package, standing in for browsers) take
its stream. Reported, over the run after a 2 s warm-up:

- the server's CPU in cores (user + system time over wall time; target <= 0.2),
- telemetry-to-browser latency (the value's ``t``, stamped when published, to
  its arrival at a client) p50 / p95 / max (target p95 <= 500 ms),
- frames and bytes per second per browser, and how many published values a
  browser got (the rest were coalesced: a newer value of the same key replaced
  them before the next 100 ms delta).
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from hallnav.shared.cpu import machine_line
from hallnav.shared.errors import CommandError
from hallnav.shared.localhost import cpu_seconds, free_port

WARMUP_S = 2.0
KINDS = ("pose", "mission", "safety", "health")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robots", type=int, default=50, help="simulated robots (default 50)")
    p.add_argument("--browsers", type=int, default=5, help="WebSocket clients (default 5)")
    p.add_argument("--seconds", type=float, default=10.0, help="measured seconds, after a 2 s warm-up (default 10)")
    p.add_argument("--hz", type=float, default=2.0, help="per-robot telemetry rate of each key (default 2, "
                                                        "the mission service's telemetry_hz)")






def sample_values(robot: str, i: int, t: float, m: dict) -> dict[str, dict]:
    """Telemetry of robot number ``i`` at time ``t``, shaped as the mission service's (docs/telemetry.md)."""
    hall = m["hallways"][i % len(m["hallways"])]
    hallway = hall["ids"][0]
    phase = (t / 20.0 + i / 7.0) % 1.0
    steps = [{"hallway": h["ids"][0], "turn": "left", "stop_at": None} for h in m["hallways"][:6]]
    steps[-1].update(turn="none", stop_at=0.6)
    events = [{"t": t - k, "kind": "intersection", "detail": "", "hallway": hallway} for k in range(10)]
    return {
        "pose": {"v": 1, "robot": robot, "t": t, "hallway": hallway, "hallway_raw": hallway, "hallway_conf": 0.93,
                 "intersection": 0.02, "goal": [0.51, 0.42], "seq": int(t * 10), "age_s": 0.05,
                 "along_m": 10.0 * phase, "x": 18.0 * phase, "y": float(i % 3) * 14.0,
                 "heading": 0.0, "source": "odometry",
                 "driveable": [int(120 + 60 * math.sin(c / 9.0 + t)) for c in range(64)]},
        "mission": {"v": 1, "robot": robot, "t": t, "id": f"m{i:04d}", "state": "underway", "dest": "library",
                    "dest_hallway": 3, "steps": steps, "step": 2, "replans": 0, "reason": ""},
        "safety": {"v": 1, "robot": robot, "t": t, "state": "ok", "reason": "", "mode": "following",
                   "last_events": events},
        "health": {"v": 1, "robot": robot, "t": t, "frame_hz": 10.0, "infer_ms": 43.0, "e2e_ms": 80.0,
                   "edge_drops": 0, "predictions": int(t * 10) % 100000, "seq_gaps": 0, "events": 12,
                   "decode_errors": 0, "decode_errors_by_key": {}, "latency_p50_ms": 3.1, "latency_p99_ms": 9.0,
                   "link": "up", "link_changes": 1, "edge_alive": True, "map_match": True},
    }


def _fleet(robots: list[str], t: float) -> dict:
    return {"v": 1, "t": t, "map": "0123456789abcdef", "decode_errors": 0, "robots_refused": 0, "closed": [25, 26],
            "blocked": [], "robots": [{"robot": r, "alive": True, "link": "up", "mode": "following",
                                       "safety": "ok", "hallway": 1, "mission": "m", "state": "underway",
                                       "dest": "library", "step": 2} for r in robots]}


class Browsers:
    """M WebSocket clients in one asyncio loop (a thread), each recording its values' latencies."""

    def __init__(self, url: str, count: int):
        self.url, self.count = url, count
        self.latencies: list[float] = []
        self.frames = [0] * count
        self.bytes = [0] * count
        self.values = [0] * count
        self.errors: list[str] = []
        self.measuring = False
        self.connected = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _run(self) -> None:
        import asyncio  # here, not at import: `hallnav --help` loads this module
        asyncio.run(self._main())

    async def _main(self) -> None:
        import asyncio
        await asyncio.gather(*(self._client(k) for k in range(self.count)))

    async def _client(self, k: int) -> None:
        import asyncio

        import websockets
        try:
            async with websockets.connect(self.url, max_size=None) as ws:
                if k == self.count - 1:
                    self.connected.set()
                while not self._stop.is_set():
                    try:
                        text = await asyncio.wait_for(ws.recv(), 0.5)
                    except asyncio.TimeoutError:
                        continue
                    now = time.time()
                    frame = json.loads(text)
                    if not self.measuring or frame.get("type") != "delta":
                        continue
                    self.frames[k] += 1
                    self.bytes[k] += len(text)
                    for topic, value in frame["values"].items():
                        if "/" in topic:
                            self.values[k] += 1
                            self.latencies.append(now - value["t"])
        except Exception as exc:   # reported, not raised: the bench says what went wrong
            self.errors.append(f"browser {k}: {type(exc).__name__}: {exc}")
            self.connected.set()


def _publish(session, robots: list[str], hz: float, m: dict, stop: threading.Event, counts: dict) -> None:
    """Each robot's four keys at ``hz``, spread over the period; the fleet line at 1 Hz."""
    from hallnav.shared import keys
    from hallnav.shared.session import declare_publisher

    pubs = {(r, kind): declare_publisher(session, keys.telemetry(r, kind), "json") for r in robots for kind in KINDS}
    fleet = declare_publisher(session, keys.FLEET_TELEMETRY, "json")
    period = 1.0 / hz
    slots = [(r, i) for i, r in enumerate(robots)]
    start = time.monotonic()
    next_fleet = start
    n = 0
    while not stop.is_set():
        r, i = slots[n % len(slots)]
        due = start + (n // len(slots)) * period + (n % len(slots)) * period / len(slots)
        wait = due - time.monotonic()
        if wait > 0:
            stop.wait(wait)
        t = time.time()
        for kind, value in sample_values(r, i, t, m).items():
            pubs[(r, kind)].put(json.dumps(value, separators=(",", ":")))
            counts["published"] += 1
        if time.monotonic() >= next_fleet:
            fleet.put(json.dumps(_fleet(robots, time.time())))
            next_fleet += 1.0
        n += 1
    for p in [*pubs.values(), fleet]:
        p.undeclare()


def run(args: argparse.Namespace) -> int:
    from hallnav.shared import keys
    from hallnav.shared.mapfile import default_map_path, load_map
    from hallnav.shared.session import JSON, SessionConfig, open_session

    if args.robots < 1 or args.browsers < 1 or args.seconds <= 0 or args.hz <= 0:
        raise CommandError("--robots and --browsers must be >= 1, --seconds and --hz > 0", 2)
    m = load_map(default_map_path()).to_dict()
    zport, hport = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    session = open_session(SessionConfig.loopback(zport, listen=True))
    map_queryable = session.declare_queryable(keys.MAP)
    stop = threading.Event()

    def serve_map() -> None:   # replies from this thread, never from a callback
        while not stop.is_set():
            query = map_queryable.try_recv()
            if query is None:
                stop.wait(0.05)
                continue
            query.reply(keys.MAP, json.dumps(m), encoding=JSON)

    robots = [f"b{k:03d}" for k in range(args.robots)]
    counts = {"published": 0}
    threads = [threading.Thread(target=serve_map, daemon=True),
               threading.Thread(target=_publish, args=(session, robots, args.hz, m, stop, counts), daemon=True)]
    with tempfile.TemporaryDirectory(prefix="hallnav-bench-dashboard-") as tmp:
        plain = Path(tmp) / "client.json5"
        plain.write_text('{mode: "client"}')   # no router here: no login
        log_path = Path(tmp) / "server.log"
        log = open(log_path, "w")
        server = subprocess.Popen(
            [sys.executable, "-m", "hallnav.dashboard", "--connect", endpoint, "--zenoh-config", str(plain),
             "--port", str(hport), "--log-level", "warning"], stdout=log, stderr=subprocess.STDOUT)
        browsers = Browsers(f"ws://127.0.0.1:{hport}/ws", args.browsers)
        try:
            for t in threads:
                t.start()
            _wait_http(hport, server)
            browsers.start()
            if not browsers.connected.wait(20):
                raise CommandError("the WebSocket clients did not connect within 20 s", 1)
            time.sleep(WARMUP_S)   # the bench's own warm-up: sessions and the first map fetch settle
            browsers.measuring = True
            published0, cpu0, t0 = counts["published"], cpu_seconds(server.pid), time.monotonic()
            time.sleep(args.seconds)
            cpu1, t1, published1 = cpu_seconds(server.pid), time.monotonic(), counts["published"]
            browsers.measuring = False
            alive = server.poll() is None
        finally:
            browsers.stop()
            stop.set()
            for t in threads:
                t.join(timeout=5)
            server.terminate()
            try:
                server.wait(timeout=15)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
            log.close()
            out = log_path.read_text(errors="replace")
            session.close()
    wall = t1 - t0
    published = published1 - published0
    print(f"hallnav bench dashboard: {args.robots} robots x 4 keys at {args.hz:g} Hz + fleet 1 Hz, "
          f"{args.browsers} browsers, {wall:.1f} s (after {WARMUP_S:g} s warm-up)")
    print(machine_line())
    if browsers.errors or not alive:
        print("\n".join(browsers.errors) or "the dashboard server exited", file=sys.stderr)
        print(out[-2000:], file=sys.stderr)
        return 1
    lat = sorted(browsers.latencies)
    if not lat:
        print("no telemetry reached the browsers", file=sys.stderr)
        print(out[-2000:], file=sys.stderr)
        return 1
    cores = (cpu1 - cpu0) / wall
    p95 = lat[min(len(lat) - 1, int(0.95 * (len(lat) - 1)))] * 1000
    print(f"  telemetry published         {published} values ({published / wall:.0f}/s)")
    print(f"  per browser                 {statistics.mean(browsers.frames) / wall:.1f} frames/s, "
          f"{statistics.mean(browsers.bytes) / wall / 1024:.0f} KiB/s, "
          f"{statistics.mean(browsers.values) / max(1, published):.0%} of the values (the rest coalesced)")
    print(f"  server CPU                  {cores:.3f} cores (target <= 0.2: {'met' if cores <= 0.2 else 'NOT met'})")
    print(f"  latency telemetry->browser  p50 {statistics.median(lat) * 1000:.0f} ms, p95 {p95:.0f} ms, "
          f"max {lat[-1] * 1000:.0f} ms (target p95 <= 500 ms: {'met' if p95 <= 500 else 'NOT met'})")
    return 0


def _wait_http(port: int, server: subprocess.Popen, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise CommandError(f"the dashboard server exited with status {server.returncode}", 1)
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.1)
    raise CommandError(f"the dashboard server did not listen on port {port} within {timeout:.0f} s", 1)
