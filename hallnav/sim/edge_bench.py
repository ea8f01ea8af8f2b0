"""``hallnav bench edge``: what one edge-loop iteration costs, stage by stage, and the link latency.

The loop is the node's own ``EdgeLoop`` with inference on the loop thread, fed
1920x1080 UYVY buffers (sim renders packed like a Jetson camera delivers
them) that each iteration converts to 640x360 RGB, running a route with the
configured perception, sending CmdVel and publishing every prediction over a
real Zenoh loopback link to a subscriber in a second session. The figures are
the loop timer's (hallnav.edge.timing), the same numbers EdgeStatus reports.
"""

from __future__ import annotations

import math
import platform
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hallnav.edge import config as C
from hallnav.edge.camera import CameraFrame, CameraSource, uyvy_to_rgb
from hallnav.shared.cpu import machine_line
from hallnav.shared.errors import CommandError

TARGET_NON_INFERENCE_MS = 8.0   # with local planning (costmap, A*, pure pursuit) in the loop
TARGET_ASTAR_P50_MS, TARGET_ASTAR_P95_MS = 3.0, 6.0
TARGET_UYVY_MS = 3.0
TARGET_LATENCY_OVER_INFER_MS = 5.0

# A subscriber process: prints (now - t_capture) in ms for each prediction, until stdin closes.
_SUBSCRIBER = """
import sys, time
from hallnav.shared import keys, messages as M
from hallnav.shared.session import SessionConfig, open_session, payload_bytes
s = open_session(SessionConfig.loopback(int(sys.argv[1]), mode="client"))
def on(sample):
    now = time.time_ns()
    try:
        p = M.Prediction.unpack(payload_bytes(sample))
    except M.DecodeError:
        return
    print((now - p.t_capture_ns) / 1e6, flush=True)
sub = s.declare_subscriber(keys.prediction(sys.argv[2]), on)
print("ready", flush=True)
sys.stdin.read()
s.close()
"""


class UyvyReplayCamera(CameraSource):
    """Replays packed UYVY 1080p buffers; every ``read`` converts one (the robot's capture cost)."""

    name = "uyvy-replay"

    def __init__(self, buffers: list[bytes], labels: list | None = None, poses: list | None = None,
                 convert: str = "decimate") -> None:
        self.buffers = buffers
        self.labels = labels or [None] * len(buffers)
        self.poses = poses or [None] * len(buffers)
        self.convert = convert
        self.seq = 0
        self.convert_ms: list[float] = []

    def connect(self) -> None:
        pass

    def disconnect(self) -> None:
        pass

    def read(self, timeout: float) -> CameraFrame | None:
        i = self.seq % len(self.buffers)
        t_ns = time.time_ns()
        t0 = time.perf_counter()
        rgb = uyvy_to_rgb(self.buffers[i], method=self.convert)
        ms = (time.perf_counter() - t0) * 1000.0
        self.convert_ms.append(ms)
        self.seq += 1
        return CameraFrame(rgb, t_ns, self.seq, labels=self.labels[i], pose=self.poses[i], convert_ms=ms)


def _sim_frames(cfg: C.EdgeConfig, map_, n: int = 6):
    from hallnav.shared.camera import rgb_to_uyvy_1080p
    from hallnav.sim.simulation import make_sim

    sim = make_sim(cfg, map_, start=(min(map_.directed), 0.2), pedestrians=3)
    buffers, labels, poses = [], [], []
    for _ in range(n):
        frame = sim.camera_frame()
        buffers.append(rgb_to_uyvy_1080p(frame.rgb))
        labels.append(frame.labels)
        poses.append(frame.pose)
        sim.step(0.8, 0.0, 0.3)
    return buffers, labels, poses


def _astar_problems(cfg: C.EdgeConfig, map_, frames: int = 200) -> list[tuple]:
    """The A* searches the loop makes on its own costmaps: a lockstep route with the simulator's
    ground truth (pedestrians, furniture, a person stepping into the path), every call recorded."""
    import copy

    from hallnav.shared import gridplan
    from hallnav.sim.evaluate import random_route, run_route

    oracle = copy.deepcopy(cfg)
    oracle.perception = C.SimOraclePerceptionConfig()
    oracle.camera = C.SimCameraConfig()
    problems: list[tuple] = []
    real = gridplan.astar

    def recording(cost, start, goal, alpha=0.9, heuristic="octile"):
        if min(cost.shape) >= 20:  # not the planner's warm-up search
            problems.append((cost.copy(), start, goal, alpha, heuristic))
        return real(cost, start, goal, alpha, heuristic)

    gridplan.astar = recording
    try:
        spec = random_route(map_, np.random.default_rng(7), max_steps=3)
        run_route(oracle, map_, spec, pedestrians=4, max_sim_s=frames * oracle.sim.dt)
    finally:
        gridplan.astar = real
    return problems


def _time_astar(problems: list[tuple], python_every: int = 4) -> dict:
    """Compiled A* on every recorded search (best of 3 each), pure Python on every ``python_every``-th."""
    from hallnav.shared import gridplan

    fast, slow, ratio = [], [], []
    for k, (cost, start, goal, alpha, heuristic) in enumerate(problems):
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            gridplan.astar(cost, start, goal, alpha, heuristic)
            best = min(best, time.perf_counter() - t0)
        fast.append(best * 1000.0)
        if k % python_every == 0:
            t0 = time.perf_counter()
            gridplan.astar_python(cost, start, goal, alpha, heuristic)
            slow.append((time.perf_counter() - t0) * 1000.0)
            ratio.append(slow[-1] / max(fast[-1], 1e-6))
    shape = problems[0][0].shape if problems else (0, 0)
    return {"searches": len(problems), "grid": f"{shape[0]}x{shape[1]}",
            "p50_ms": float(np.percentile(fast, 50)) if fast else 0.0,
            "p95_ms": float(np.percentile(fast, 95)) if fast else 0.0,
            "python_p50_ms": float(np.percentile(slow, 50)) if slow else 0.0,
            "python_searches": len(slow), "ratio_p50": float(np.percentile(ratio, 50)) if ratio else 0.0}


def _perception_name(source) -> str:
    """The source and, for the network, the file it runs (``precision: auto`` may have picked the int8 one)."""
    model = getattr(source, "model", None)
    name = getattr(source, "name", "?")
    return f"{name} ({Path(model.path).name})" if model is not None and hasattr(model, "path") else name


@dataclass
class BenchReport:
    data: dict

    def text(self) -> str:
        d = self.data
        lines = [f"hallnav bench edge: {d['frames']} frames, perception {d['perception']}, UYVY {d['convert']}, "
                 f"{d['machine']}"]
        lines.append(f"  {'stage':<22}{'p50 ms':>9}{'p95 ms':>9}{'mean ms':>9}")
        for name, label in (("capture", "capture/convert"), ("inference", "inference"),
                            ("filters", "filters+projection"), ("control", "control+drive"),
                            ("publish", "publish"), ("total", "iteration")):
            s = d["stages"].get(name)
            if s:
                lines.append(f"  {label:<22}{s['p50_ms']:9.2f}{s['p95_ms']:9.2f}{s['mean_ms']:9.2f}")
        t = d["targets"]
        lines.append(f"  non-inference p50 {d['non_inference_p50_ms']:.2f} ms (target <= {TARGET_NON_INFERENCE_MS:g}): "
                     f"{'ok' if t['non_inference'] else 'MISSED'}")
        a = d.get("astar")
        if a:
            lines.append(f"  A* (paper B, numba) on the loop's {a['grid']} costmaps: p50 {a['p50_ms']:.2f} ms, p95 "
                         f"{a['p95_ms']:.2f} ms over {a['searches']} searches (target <= {TARGET_ASTAR_P50_MS:g} / "
                         f"{TARGET_ASTAR_P95_MS:g}): {'ok' if t['astar'] else 'MISSED'}; pure Python p50 "
                         f"{a['python_p50_ms']:.1f} ms on {a['python_searches']} of them: {a['ratio_p50']:.0f}x slower")
        lines.append(f"  UYVY 1080p -> 640x360 RGB p50 {d['uyvy_p50_ms']:.2f} ms (target <= {TARGET_UYVY_MS:g}): "
                     f"{'ok' if t['uyvy'] else 'MISSED'}")
        lat = d["latency"]
        lines.append(f"  capture -> subscriber p50 {lat['p50_ms']:.1f} ms, p95 {lat['p95_ms']:.1f} ms over "
                     f"{lat['n']} predictions (target p50 <= inference {d['stages']['inference']['p50_ms']:.1f} + "
                     f"{TARGET_LATENCY_OVER_INFER_MS:g} ms): {'ok' if t['latency'] else 'MISSED'}")
        return "\n".join(lines)


def run_bench(cfg: C.EdgeConfig, map_, frames: int = 100, convert: str = "decimate", warmup: int = 10,
              astar: bool = True) -> BenchReport:
    import socket

    from hallnav.edge.build import make_source
    from hallnav.edge.drive import CmdVelDrive
    from hallnav.edge.loop import EdgeLoop
    from hallnav.edge.node import ZenohOutbox
    from hallnav.shared import keys
    from hallnav.shared import messages as M
    from hallnav.shared.session import SessionConfig, declare_publisher, open_session

    if isinstance(cfg.perception, C.SimOraclePerceptionConfig):
        cfg.camera = C.SimCameraConfig()  # the oracle reads labels; the replay camera carries them
    source = make_source(cfg, map_)
    buffers, labels, poses = _sim_frames(cfg, map_)
    camera = UyvyReplayCamera(buffers, labels, poses, convert)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    edge = open_session(SessionConfig.loopback(port, listen=True))
    # The subscriber is another process, as a dashboard or the offboard would be: its callbacks
    # then compete with the loop for CPU only, not for this interpreter's GIL.
    sub_proc = subprocess.Popen([sys.executable, "-c", _SUBSCRIBER, str(port), cfg.robot], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, text=True)
    latencies: list[float] = []
    lock = threading.Lock()
    ready = threading.Event()

    def read_latencies() -> None:
        for line in sub_proc.stdout:
            if line.startswith("ready"):
                ready.set()
                continue
            with lock:
                latencies.append(float(line))

    reader = threading.Thread(target=read_latencies, daemon=True)
    reader.start()
    try:
        if not ready.wait(20.0):
            raise CommandError("bench edge: the subscriber process did not start")
        cmd_vel = declare_publisher(edge, keys.cmd_vel(cfg.robot), "latest")
        drive = CmdVelDrive(cfg.robot, cmd_vel.put)
        loop = EdgeLoop(cfg, map_, camera, source, drive, ZenohOutbox(edge, cfg.robot), lockstep=False,
                        model_hash=getattr(source, "model_hash", "none"), inline_inference=True)
        loop.timer.deadline_s = None
        first = min(map_.directed)
        nxt = map_.successors(first)[0][0]
        steps = (M.RouteStep(first, map_.turn_between(first, nxt)), M.RouteStep(nxt, "none"))
        loop.submit_command(M.Command(robot=cfg.robot, kind="route", id="bench", mission="bench", steps=steps,
                                      map=map_.hash))
        time.sleep(0.5)  # let the subscriber's declaration reach the publisher
        for _ in range(warmup):
            loop.step()
        time.sleep(0.2)
        loop.timer.samples.clear()
        loop.timer.totals.clear()
        camera.convert_ms.clear()
        with lock:
            latencies.clear()
        for _ in range(frames):
            loop.step()
        time.sleep(0.5)
        summary = loop.timer.summary()
        loop.close()
    finally:
        sub_proc.stdin.close()
        try:
            sub_proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            sub_proc.kill()
        edge.close()
    with lock:
        lat = np.asarray(latencies, dtype=float)
    if lat.size == 0:
        raise CommandError("bench edge: no prediction reached the subscriber over Zenoh loopback")
    non_inference = sum(summary[s]["p50_ms"] for s in ("capture", "filters", "control", "publish") if s in summary)
    uyvy = float(np.percentile(camera.convert_ms, 50))
    infer_p50 = summary["inference"]["p50_ms"]
    data = {
        "frames": frames, "perception": _perception_name(source), "convert": convert,
        "machine": f"{machine_line()}; {platform.python_implementation()} {platform.python_version()}",
        "stages": summary,
        "non_inference_p50_ms": non_inference,
        "uyvy_p50_ms": uyvy,
        "latency": {"n": int(lat.size), "p50_ms": float(np.percentile(lat, 50)),
                    "p95_ms": float(np.percentile(lat, 95)), "max_ms": float(lat.max())},
    }
    data["astar"] = _time_astar(_astar_problems(cfg, map_)) if astar else None
    data["targets"] = {"non_inference": non_inference <= TARGET_NON_INFERENCE_MS, "uyvy": uyvy <= TARGET_UYVY_MS,
                       "latency": data["latency"]["p50_ms"] <= infer_p50 + TARGET_LATENCY_OVER_INFER_MS,
                       "astar": not astar or (data["astar"]["p50_ms"] <= TARGET_ASTAR_P50_MS
                                              and data["astar"]["p95_ms"] <= TARGET_ASTAR_P95_MS)}
    return BenchReport(data)
