"""``hallnav bench offboard``: one mission service under N simulated robots.

Usage::

    hallnav bench offboard --robots 50 --hz 20 --seconds 10

The mission service runs as a subprocess (``hallnav offboard``, listening on a
free loopback port) so that its CPU time can be read from /proc/<pid>/stat
apart from the load generator. This process opens one Zenoh client session
per robot (``--sessions`` fewer to share them), declares each robot's
liveliness token, and publishes predictions at ``--hz`` with the edge's QoS
(best effort, drop, express) and status at 5 Hz. The service is configured
to take every bench robot (``max_robots``), and a shared session gets the
transmit queue its robots' own sessions would have (``_client_config``). After the run it asks the
service for its health telemetry and reports:

- messages/s handled (predictions counted by the service, per second of run),
- drops: predictions published minus those the service counted, and how
  many of them were lost on the way (gaps in the robots' seq: dropped by a
  publisher under congestion, as the edge's QoS says it may),
- the service's CPU use in cores (user + system time over wall time),
- prediction latency, capture time to handling in the service's loop
  (p50 median over robots, p99 of the worst robot).
"""

from __future__ import annotations

import json
import platform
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


def _client_config(workdir: Path, robots: int, sessions: int) -> Path:
    """A Zenoh config for the bench's client sessions, each of which stands in for several robots.

    An edge's prediction publisher drops a frame (congestion DROP, express) when its session's transmit
    queue has no free batch for 1 ms. Zenoh's default queue is 2 batches per priority: enough for one
    robot's one frame per period, but a bench session puts a frame and a status for each of its robots
    within a millisecond or two. With the default queue those bursts were where the drops came from (the
    service had counted all it received: each drop was a gap in a robot's seq, and a queue of 16 made them
    go). So the queue gets two batches (frame, status) per robot it carries, up to Zenoh's limit of 16.
    """
    per_session = -(-robots // sessions)
    path = workdir / "bench-client.json5"
    path.write_text(json.dumps({"transport": {"link": {"tx": {"queue": {"size": {
        "data": max(2, min(16, 2 * per_session))}}}}}}))
    return path


def run_bench(args) -> int:
    from hallnav.shared import keys
    from hallnav.shared.mapfile import default_map_path, load_map
    from hallnav.shared.messages import EdgeStatus, Prediction
    from hallnav.shared.session import SessionConfig, declare_publisher, open_session, payload_bytes

    if args.robots < 1 or args.hz <= 0 or args.seconds <= 0:
        raise CommandError("--robots, --hz and --seconds must be positive", 2)
    if args.robots > 4096:
        raise CommandError(f"--robots: at most 4096 (the service's max_robots), got {args.robots}", 2)
    map_path = Path(args.map) if args.map else default_map_path()
    m = load_map(map_path)
    map_hash = m.hash
    hallways = sorted(m.directed)
    port = free_port()
    workdir = Path(tempfile.mkdtemp(prefix="hallnav-bench-"))
    config = workdir / "offboard.yaml"
    config.write_text(json.dumps({"offboard": {
        "map": str(map_path), "db": str(workdir / "offboard.db"),
        "max_robots": max(100, args.robots),   # the default (100) would refuse the rest, counted as drops
        "zenoh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{port}"]}}}))
    service = subprocess.Popen([sys.executable, "-m", "hallnav.cli", "offboard", "--config", str(config),
                                "--log-level", "warning"], stderr=subprocess.PIPE, text=True)
    assert service.stderr is not None  # stderr=PIPE
    sessions = []
    try:
        n_sessions = max(1, min(args.sessions or args.robots, args.robots))
        client = SessionConfig.loopback(port, mode="client", config_file=str(_client_config(workdir, args.robots,
                                                                                            n_sessions)))
        deadline = time.monotonic() + 20.0
        while True:
            try:
                sessions = [open_session(client) for _ in range(n_sessions)]
                break
            except RuntimeError:
                for s in sessions:
                    s.close()
                sessions = []
                if service.poll() is not None or time.monotonic() > deadline:
                    raise CommandError(f"mission service did not start: {service.stderr.read()[-500:]}", 1) from None
                time.sleep(0.2)
        robots = [f"bench{i:03d}" for i in range(args.robots)]
        tokens, pred_pubs, status_pubs = [], [], []
        for i, robot in enumerate(robots):
            s = sessions[i % n_sessions]
            tokens.append(s.liveliness().declare_token(keys.edge_alive(robot)))
            pred_pubs.append(declare_publisher(s, keys.prediction(robot), "latest"))
            status_pubs.append(declare_publisher(s, keys.status(robot), "reliable"))
        time.sleep(1.5)  # liveliness and subscriptions settle

        published = 0
        stop = threading.Event()
        period = 1.0 / args.hz
        status_every = max(1, int(round(args.hz / 5.0)))

        def publish() -> None:
            nonlocal published
            tick = 0
            next_t = time.monotonic()
            while not stop.is_set():
                for i, robot in enumerate(robots):
                    h = hallways[i % len(hallways)]
                    p = Prediction(robot=robot, seq=tick + 1, t_capture_ns=time.time_ns(), hallway=h,
                                   hallway_conf=0.93, hallway_filtered=h, driveable=bytes(range(64)),
                                   intersection=0.05, goal=(0.5, 0.45), infer_ms=25.0, model="bench", map=map_hash)
                    pred_pubs[i].put(p.pack())
                    published += 1
                    if tick % status_every == 0:
                        st = EdgeStatus(robot=robot, t_ns=time.time_ns(), mode="following", safety="ok",
                                        safety_reason="", v_cmd=0.5, w_cmd=0.0, mission=None, route_step=None,
                                        hallway=h, frame_hz=args.hz, infer_ms=25.0, e2e_ms=40.0, drops=0,
                                        map=map_hash, model="bench")
                        status_pubs[i].put(st.pack())
                tick += 1
                next_t += period
                delay = next_t - time.monotonic()
                if delay > 0:
                    time.sleep(delay)

        cpu0, wall0 = cpu_seconds(service.pid), time.monotonic()
        thread = threading.Thread(target=publish, daemon=True)
        thread.start()
        time.sleep(args.seconds)
        stop.set()
        thread.join()
        cpu1, wall1 = cpu_seconds(service.pid), time.monotonic()
        time.sleep(1.0)  # let the last messages drain into the service

        health = {}
        for reply in sessions[0].get(keys.ANY_TELEMETRY, timeout=5.0):
            if reply.ok is not None:
                if keys.telemetry_kind_of(str(reply.ok.key_expr)) == "health":
                    value = json.loads(payload_bytes(reply.ok))
                    health[value["robot"]] = value
    finally:
        for s in sessions:
            s.close()
        service.terminate()
        try:
            service.wait(10.0)
        except subprocess.TimeoutExpired:
            service.kill()
            service.wait()

    handled = sum(h["predictions"] for h in health.values())
    seconds = wall1 - wall0
    p50s = [h["latency_p50_ms"] for h in health.values() if h["latency_p50_ms"] is not None]
    p99s = [h["latency_p99_ms"] for h in health.values() if h["latency_p99_ms"] is not None]
    decode = sum(h["decode_errors"] for h in health.values())
    gaps = sum(h["seq_gaps"] for h in health.values())
    print(f"hallnav bench offboard: {args.robots} robots x {args.hz:g} Hz for {args.seconds:g} s "
          f"({n_sessions} Zenoh client sessions), Python {platform.python_version()}")
    print(machine_line())
    print(f"  robots seen by the service  {len(health)} of {args.robots}")
    print(f"  predictions published       {published} ({published / seconds:.0f}/s)")
    print(f"  predictions handled         {handled} ({handled / seconds:.0f}/s)")
    dropped = published - handled
    print(f"  drops                       {dropped} ({100.0 * dropped / max(1, published):.2f} %), "
          f"{gaps} of them lost in transit (gaps in seq)")
    print(f"  decode errors               {decode}")
    print(f"  service CPU                 {(cpu1 - cpu0) / seconds:.2f} cores")
    if p50s:
        print(f"  latency capture->handled    p50 {statistics.median(p50s):.2f} ms (median over robots), "
              f"p99 {max(p99s):.2f} ms (worst robot)")
    return 0 if len(health) == args.robots else 1
