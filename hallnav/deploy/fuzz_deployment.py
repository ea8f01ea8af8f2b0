"""The deployment ``hallnav bench fuzz`` runs against, and the sender that fuzzes it.

``Deployment`` starts router, offboard and edge (robot r1 on the simulator) as
processes of a ``procs.ProcessGroup`` and opens the fuzzer's two logged-in
sessions (edge, operator); ``Sender`` sends the cases of both payload streams,
puts as fast as the link takes them (reliable, BLOCK: every payload that
passes the router arrives, so the services' counts can be compared exactly),
gets with a bound in flight; ``Tally`` keeps what was sent and answered.
"""

from __future__ import annotations

import json
import os
import platform
import queue
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hallnav.deploy.fuzz_payloads import ROBOT, Case, Fuzzer
from hallnav.deploy.procs import ProcessGroup, hallnav_argv, wait_listening
from hallnav.shared import cpu, keys, paths
from hallnav.shared import messages as M
from hallnav.shared.localhost import free_port


@dataclass
class Tally:
    """What was sent, by kind and verdict, and the answers to the gets (filled from several threads)."""

    sent: Counter = field(default_factory=Counter)             # (kind, verdict, why, key robot class)
    bytes_sent: int = 0
    biggest: int = 0
    strategies: Counter = field(default_factory=Counter)
    send_errors: Counter = field(default_factory=Counter)      # the local zenoh refused the operation
    gets_done: int = 0
    unanswered: list = field(default_factory=list)
    ok_invalid: list = field(default_factory=list)              # invalid requests/commands answered "ok"
    raising: list = field(default_factory=list)                 # payloads a decoder raised on (not DecodeError)
    bad_replies: list = field(default_factory=list)             # replies that do not decode
    reply_codes: Counter = field(default_factory=Counter)
    replies: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def count(self, case: Case) -> None:
        robot = case.key_robot
        robot_class = "r1" if robot == ROBOT else ("other" if robot is not None else "hostile")
        with self.lock:
            self.sent[case.kind, case.verdict, case.why, robot_class] += 1
            self.bytes_sent += len(case.payload)
            self.biggest = max(self.biggest, len(case.payload))
            self.strategies[case.strategy] += 1
            if case.why.startswith("raises") and len(self.raising) < 5:
                self.raising.append({**case.describe(), "payload_hex": case.payload[:2000].hex()})

    def total(self, kind: str | None = None, verdict: str | None = None, why: str | None = None,
              robot_class: str | None = None) -> int:
        return sum(n for (k, v, w, r), n in self.sent.items()
                   if (kind is None or k == kind) and (verdict is None or v == verdict)
                   and (why is None or w == why) and (robot_class is None or r == robot_class))


class _Get:
    """One outstanding query: its case and what came back."""

    __slots__ = ("case", "replies", "started")

    def __init__(self, case: Case):
        self.case = case
        self.replies: list[tuple[bool, bytes]] = []
        self.started = time.monotonic()


def _rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except (OSError, ValueError):
        return None
    return None




def machine_line() -> str:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    try:
        from importlib.metadata import version

        zenoh_version = version("eclipse-zenoh")
    except Exception:  # not installed as a distribution
        zenoh_version = "?"
    return f"{cpu.describe()}; load {load:.1f}; python {platform.python_version()}, zenoh {zenoh_version}"


def write_edge_config(folder: Path, endpoint: str) -> Path:
    """deploy/config/edge.yaml for r1 on the sim: ground-truth perception, nobody in the way, lockstep."""
    import yaml

    shipped = paths.shipped("deploy/config/edge.yaml")
    doc = yaml.safe_load(shipped.read_text())
    edge = doc["edge"]
    edge.update(robot=ROBOT, map=str(paths.shipped("deploy/maps/default.yaml")), perception={"type": "sim_oracle"},
                zenoh={"config_file": str(paths.shipped("deploy/zenoh/edge.json5")), "connect": [endpoint]})
    edge["sim"].update(pedestrians=0, furniture=0, lockstep=True, start=[1, 0.4])
    path = folder / "edge.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


# Fake robots are forgotten this long after they fall silent (deployed: 600 s), so that the robot table
# churns -- robots dropped, new ones admitted -- from the warm-up on, not first late in a long run.
FORGET_AFTER_S = 20.0


def write_offboard_config(folder: Path) -> Path:
    """deploy/config/offboard.yaml with forget_after_s FORGET_AFTER_S (paths made absolute)."""
    import yaml

    shipped = paths.shipped("deploy/config/offboard.yaml")
    doc = yaml.safe_load(shipped.read_text())
    off = doc["offboard"]
    off.update(map=str(paths.shipped("deploy/maps/default.yaml")), forget_after_s=FORGET_AFTER_S,
               zenoh=dict(off.get("zenoh") or {}, config_file=str(paths.shipped("deploy/zenoh/offboard.json5"))))
    path = folder / "offboard.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


class Deployment:
    """router + offboard + edge as child processes, and the fuzzer's two logged-in sessions."""

    def __init__(self, procs: ProcessGroup, folder: Path):
        self.procs = procs
        self.folder = folder
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.sessions: dict[str, Any] = {}

    def start(self, timeout: float, malloc_arena_max: int = 0) -> None:
        zenoh_dir = paths.shipped("deploy/zenoh")
        env = {"RUST_LOG": os.environ.get("RUST_LOG", "warn")}
        if malloc_arena_max > 0:
            env["MALLOC_ARENA_MAX"] = str(malloc_arena_max)
        self.procs.start("router", hallnav_argv("router", "--config", str(zenoh_dir / "router.json5"),
                                                "--listen", self.endpoint), env=env)
        wait_listening(self.port, self.procs, timeout=timeout)
        self.procs.start("offboard", hallnav_argv("offboard", "--config", str(write_offboard_config(self.folder)),
                                                  "--db", str(self.folder / "offboard.db"),
                                                  "--connect", self.endpoint), env=env)
        edge_cfg = write_edge_config(self.folder, self.endpoint)
        self.procs.start("edge", hallnav_argv("edge", "--config", str(edge_cfg), "--quiet"), env=env)

    def open_sessions(self) -> None:
        from hallnav.shared.session import SessionConfig, open_session

        for role in ("edge", "operator", "offboard"):
            cfg = SessionConfig(config_file=str(paths.shipped(f"deploy/zenoh/{role}.json5")),
                                connect=[self.endpoint])
            self.sessions[role] = open_session(cfg)

    def close_sessions(self) -> None:
        for session in self.sessions.values():
            try:
                session.close()
            except Exception:  # closing anyway
                pass
        self.sessions.clear()

    def child(self, name: str):
        return next(c for c in self.procs.children if c.name == name)

    def rss_kb(self) -> dict[str, int | None]:
        return {c.name: _rss_kb(c.popen.pid) for c in self.procs.children}

    # operator reads ---------------------------------------------------------------------------------------
    def query(self, key: str, payload: bytes | None = None, timeout: float = 5.0) -> list[tuple[str, bool, bytes]]:
        """Every reply to one get as the operator: (key, ok, payload)."""
        session = self.sessions["operator"]
        out = []
        for reply in session.get(key, payload=payload, timeout=timeout):
            if reply.ok is not None:
                out.append((str(reply.ok.key_expr), True, reply.ok.payload.to_bytes()))
            else:
                out.append((key, False, reply.err.payload.to_bytes()))
        return out

    def telemetry(self, key: str, timeout: float = 5.0) -> dict[str, dict]:
        """The offboard's latest telemetry values matching ``key``, by key."""
        values = {}
        for reply_key, ok, body in self.query(key, timeout=timeout):
            if ok:
                try:
                    values[reply_key] = json.loads(body)
                except ValueError:
                    values[reply_key] = {"undecodable": body[:200].hex()}
        return values

    def request(self, op: str, dest: str | None = None, timeout: float = 10.0) -> M.MissionReply | None:
        req = M.MissionRequest(robot=ROBOT, op=op, dest=dest, id=f"fuzz-{op}-{int(time.time())}", sender="fuzz")
        for _key, _ok, body in self.query(keys.mission_request(ROBOT), req.pack(), timeout=timeout):
            try:
                return M.MissionReply.decode(body)
            except M.DecodeError:
                return None
        return None

    def wait_robot_seen(self, timeout: float) -> dict:
        """Until the offboard knows r1: alive, link up, a hallway; returns its health then."""
        deadline = time.monotonic() + timeout
        last: dict = {}
        while time.monotonic() < deadline:
            self.procs.check_alive()
            values = self.telemetry(keys.telemetry_all(ROBOT), timeout=3.0)
            health = values.get(keys.telemetry(ROBOT, "health"), {})
            pose = values.get(keys.telemetry(ROBOT, "pose"), {})
            last = {"health": health, "pose": pose}
            if health.get("edge_alive") and health.get("link") == "up" and pose.get("hallway") is not None:
                return health
            time.sleep(0.5)
        raise RuntimeError(f"the offboard did not see robot {ROBOT} within {timeout:.0f} s: {last}")


class Sender:
    """Sends the cases of both streams: gets with a bound in flight, puts as fast as the link takes them but
    never more than 1 % of their share ahead of the gets. Paced so, the mix of traffic is the same from the
    warm-up to the end, and the memory check compares like with like: unpaced, the puts finished first and a
    gets-only stretch at the end raised the edge's RSS by a one-time step of 10-18 MB (flat after it)."""

    def __init__(self, dep: Deployment, tally: Tally, seed: int, n_put: int, n_get: int, in_flight: int,
                 get_timeout: float, deadline: float, stop: threading.Event):
        import zenoh

        self.z = zenoh
        self.dep, self.tally, self.seed = dep, tally, seed
        self.n_put, self.n_get = n_put, n_get
        self.get_timeout = get_timeout
        self.deadline = deadline
        self.stop = stop
        self.slots = threading.BoundedSemaphore(in_flight)
        self.in_flight = in_flight
        self.done: queue.SimpleQueue = queue.SimpleQueue()
        self.sent = {"put": 0, "get": 0}
        self.recent: dict[str, deque] = {"put": deque(maxlen=20), "get": deque(maxlen=20)}
        self._keyexprs: dict[str, Any] = {}
        self.gets_over = threading.Event()

    def progress(self) -> int:
        return self.sent["put"] + self.sent["get"]

    def _keyexpr(self, key: str):
        ke = self._keyexprs.get(key)
        if ke is None:
            ke = self._keyexprs[key] = self.z.KeyExpr(key)
        return ke

    def _puts_ahead(self) -> bool:
        if self.gets_over.is_set() or not self.n_get:
            return False
        return self.sent["put"] / self.n_put > self.sent["get"] / self.n_get + 0.01

    def run_puts(self) -> None:
        sessions = self.dep.sessions
        block = self.z.CongestionControl.BLOCK
        for case in Fuzzer(self.seed, "put").cases(self.n_put):
            while self._puts_ahead() and not self.stop.is_set():
                time.sleep(0.002)
            if self.stop.is_set() or time.monotonic() > self.deadline:
                return
            self.recent["put"].append(case)
            try:
                sessions[case.role].put(self._keyexpr(case.key), case.payload, congestion_control=block)
            except Exception as exc:  # zenoh.ZError: the local session refused it; count, go on
                with self.tally.lock:
                    self.tally.send_errors[f"put {case.kind}: {str(exc).splitlines()[0][:80]}"] += 1
                continue
            self.tally.count(case)
            self.sent["put"] += 1

    def run_gets(self) -> None:
        try:
            self._send_gets()
        finally:
            self.gets_over.set()

    def _send_gets(self) -> None:
        for case in Fuzzer(self.seed, "get").cases(self.n_get):
            while not self.slots.acquire(timeout=0.5):
                if self.stop.is_set() or time.monotonic() > self.deadline:
                    return
            if self.stop.is_set() or time.monotonic() > self.deadline:
                self.slots.release()
                return
            self.recent["get"].append(case)
            pending = _Get(case)
            handler = self.z.handlers.Callback(
                lambda reply, p=pending: p.replies.append(
                    (True, reply.ok.payload.to_bytes()) if reply.ok is not None
                    else (False, reply.err.payload.to_bytes())),
                lambda p=pending: self._finished(p))
            try:
                self.dep.sessions[case.role].get(self._keyexpr(case.key), handler, payload=case.payload,
                                                 timeout=self.get_timeout)
            except Exception as exc:  # the local session refused it
                with self.tally.lock:
                    self.tally.send_errors[f"get {case.kind}: {str(exc).splitlines()[0][:80]}"] += 1
                continue
            self.tally.count(case)
            self.sent["get"] += 1

    def _finished(self, pending: _Get) -> None:
        """A query is over (zenoh's drop callback): hand it to the collector, free its slot."""
        self.done.put(pending)
        self.slots.release()

    def drain(self, wait_s: float) -> bool:
        """Wait until every get is over (all slots free), then judge their replies; False if some hang."""
        deadline = time.monotonic() + wait_s
        taken = 0
        while taken < self.in_flight and time.monotonic() < deadline:
            if self.slots.acquire(timeout=0.2):
                taken += 1
        for _ in range(taken):
            self.slots.release()
        self.collect()
        return taken == self.in_flight

    def collect(self) -> None:
        while True:
            try:
                pending = self.done.get_nowait()
            except queue.Empty:
                return
            _judge(self.tally, pending)


def _judge(tally: Tally, pending: _Get) -> None:
    """An answered (or not) query: at least one reply; an invalid request or command never "ok"."""
    case = pending.case
    with tally.lock:
        tally.gets_done += 1
        tally.replies += len(pending.replies)
        if not pending.replies:
            if not (case.kind == "events" and case.verdict == "valid"):   # nothing newer: nothing to send
                tally.unanswered.append(case.describe())
            return
    for ok, body in pending.replies:
        if case.kind == "events":
            _judge_events(tally, case, ok, body)
            continue
        if case.kind not in ("request", "cmd"):
            with tally.lock:
                tally.reply_codes[f"{case.kind}: {'ok' if ok else 'err'}"] += 1
            continue
        try:
            reply = M.MissionReply.decode(body) if case.kind == "request" else M.Ack.unpack(body)
        except M.DecodeError as exc:
            with tally.lock:
                tally.bad_replies.append({**case.describe(), "reply": body[:200].hex(), "problem": str(exc)})
            continue
        accepted = reply.ok if isinstance(reply, M.MissionReply) else reply.accepted
        code = reply.code if isinstance(reply, M.MissionReply) else ("accepted" if reply.accepted else "refused")
        with tally.lock:
            tally.reply_codes[f"{case.kind} {case.verdict}: {code}"] += 1
            if accepted and case.verdict != "valid":
                tally.ok_invalid.append({**case.describe(), "reply": str(reply)[:300]})


def _judge_events(tally: Tally, case, ok: bool, body: bytes) -> None:
    """An events reply: an Event of r1 to a valid request, an error to an invalid one."""
    problem = None
    if ok and case.verdict != "valid":
        problem = "ok reply to an invalid events request"
    elif ok:
        try:
            if M.Event.unpack(body).robot != ROBOT:
                problem = "an event of another robot"
        except M.DecodeError as exc:
            problem = str(exc)
    with tally.lock:
        tally.reply_codes[f"events {case.verdict}: {'ok' if ok else 'err'}"] += 1
        if problem:
            tally.bad_replies.append({**case.describe(), "reply": body[:200].hex(), "problem": problem})


class Latest:
    """The newest sample of a subscription, decoded by ``decode`` (samples that do not decode are skipped)."""

    def __init__(self, session: Any, key: str, decode):
        self.value: Any = None
        self.at = 0.0
        self.count = 0
        self._decode = decode
        self._sub = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        try:
            value = self._decode(sample.payload.to_bytes())
        except Exception:  # a fuzz payload on the same key, or not for us
            return
        if value is not None:
            self.value, self.at, self.count = value, time.monotonic(), self.count + 1

    def wait_newer(self, than: float, timeout: float) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.at > than:
                return self.value
            time.sleep(0.05)
        return None

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # the session is closing
            pass


def decode_edge_status(payload: bytes) -> M.EdgeStatus | None:
    status = M.EdgeStatus.unpack(payload)
    return status if status.robot == ROBOT else None
