"""The edge node over real Zenoh sessions on loopback: publishing, commands, and the fault rules.

Each test runs the real EdgeNode (loop thread, camera thread, inference
worker, Zenoh session) against a hub session on a free port; the observer is
another real session. Only the network's outputs are scripted (tests/edge/scripted.py).
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict

import pytest

from hallnav.edge.node import EdgeNode
from hallnav.shared import keys
from hallnav.shared import messages as M
from hallnav.shared.session import SessionConfig, open_session, payload_bytes
from tests.edge.scripted import ScriptedPerception, scripted_config, scripted_factory, wait_until

ROBOT = "r1"
PERIOD = 0.1  # loop.rate_hz 10 in scripted_config


class Observer:
    """Everything the edge publishes, with arrival times (monotonic)."""

    def __init__(self, session):
        self.session = session
        self.lock = threading.Lock()
        self.got = defaultdict(list)
        self.subs = [
            session.declare_subscriber(keys.event(ROBOT), self._cb("event", M.Event)),
            session.declare_subscriber(keys.status(ROBOT), self._cb("status", M.EdgeStatus)),
            session.declare_subscriber(keys.prediction(ROBOT), self._cb("prediction", M.Prediction)),
            session.declare_subscriber(keys.cmd_vel(ROBOT), self._cb("cmd_vel", M.CmdVel)),
        ]

    def _cb(self, name, cls):
        def on(sample):
            msg = cls.unpack(payload_bytes(sample))
            with self.lock:
                self.got[name].append((time.monotonic(), msg))
        return on

    def items(self, name, since=0.0):
        with self.lock:
            return [(t, m) for t, m in self.got[name] if t >= since]

    def events(self, kind, since=0.0):
        return [(t, m) for t, m in self.items("event", since) if m.kind == kind]

    def wait(self, predicate, timeout=5.0, what="condition"):
        return wait_until(predicate, timeout, what)

    def last_status(self):
        items = self.items("status")
        return items[-1][1] if items else None

    def last_cmd_vel(self):
        items = self.items("cmd_vel")
        return items[-1][1] if items else None

    def moving(self):
        c = self.last_cmd_vel()
        return c is not None and c.linear > 0.2

    def stopped_since(self, t):
        """First time at or after t from which every CmdVel is zero (None if not yet)."""
        items = self.items("cmd_vel", t)
        first = None
        for when, msg in items:
            if msg.linear == 0.0 and msg.angular == 0.0:
                first = first or when
            else:
                first = None
        return first


def command(session, kind, **fields):
    cmd = M.Command(robot=fields.pop("robot", ROBOT), kind=kind, id=f"t-{kind}-{time.monotonic_ns()}",
                    sender="test", **fields)
    return query(session, cmd.pack())


def query(session, payload: bytes) -> M.Ack:
    replies = list(session.get(keys.cmd(ROBOT), payload=payload, timeout=5.0))
    assert replies, "the edge did not answer the command"
    return M.Ack.unpack(payload_bytes(replies[0].ok))


@pytest.fixture
def node_factory(zenoh_hub, small_map):
    hub, port = zenoh_hub
    started = []

    def start(perception=None, **cfg_sections):
        perception = perception or ScriptedPerception()
        cfg = scripted_config(port, **cfg_sections)
        node = EdgeNode(cfg, small_map, lockstep=False, parts_factory=scripted_factory(perception))
        node.open()
        thread = threading.Thread(target=node.run, daemon=True)
        thread.start()
        started.append((node, thread))
        return node, perception

    yield start
    for node, thread in started:
        node.stop_event.set()
        thread.join(timeout=5.0)
        node.close()
        assert not thread.is_alive()


@pytest.fixture
def observer(zenoh_hub):
    hub, _ = zenoh_hub
    obs = Observer(hub)
    yield obs
    for s in obs.subs:
        s.undeclare()


def route_cmd(small_map, stop_at=None):
    return dict(mission="m1", map=small_map.hash,
                steps=(M.RouteStep(1, "left"), M.RouteStep(3, "none", stop_at)))


def start_route(hub, observer, small_map):
    observer.wait(lambda: observer.items("prediction"), 5.0, "the node to be up")
    ack = command(hub, "route", **route_cmd(small_map))
    assert ack.accepted, ack.reason
    observer.wait(observer.moving, 5.0, "the robot to drive")


def test_node_publishes_predictions_status_liveliness(node_factory, observer, zenoh_hub, small_map):
    hub, _ = zenoh_hub
    node, _ = node_factory()
    observer.wait(lambda: len(observer.items("prediction")) >= 5, 5.0, "predictions")
    observer.wait(lambda: observer.items("status"), 5.0, "a status")
    p = observer.items("prediction")[-1][1]
    assert p.robot == ROBOT and p.map == small_map.hash and p.hallway == 1 and p.hallway_filtered == 1
    assert len(p.pack()) <= 160
    s = observer.last_status()
    assert s.mode == "idle" and s.map == small_map.hash
    alive = list(hub.liveliness().get(keys.edge_alive(ROBOT), timeout=2.0))
    assert [str(r.ok.key_expr) for r in alive] == [keys.edge_alive(ROBOT)]
    t0 = time.monotonic()
    time.sleep(2.0)
    n = len(observer.items("status", t0))
    assert 4 <= n <= 20  # 5 Hz plus changes; wide enough for a loaded machine, still not a flood


def test_route_is_executed_and_commands_are_acknowledged(node_factory, observer, zenoh_hub, small_map):
    hub, _ = zenoh_hub
    node_factory()
    start_route(hub, observer, small_map)
    observer.wait(lambda: observer.last_status().mode == "following", 3.0, "mode following")
    assert observer.events("mission_started")
    ack = command(hub, "pause")
    assert ack.accepted and ack.mode in ("following", "stopped")
    observer.wait(lambda: observer.last_cmd_vel().linear == 0.0, 3.0, "the pause to stop the robot")
    observer.wait(lambda: observer.last_status().mode == "stopped", 3.0, "mode stopped")
    assert command(hub, "resume").accepted
    observer.wait(observer.moving, 3.0, "moving again")
    assert command(hub, "cancel").accepted
    observer.wait(lambda: observer.last_status().mode == "idle", 3.0, "idle after cancel")
    assert not command(hub, "cancel").accepted


@pytest.mark.parametrize("payload, reason", [
    (b"\x93garbage", "bad command"),
    (b'{"v": 1, "robot": "r1", "kind": "fly"}', "Command.kind"),
    (b'{"v": 9, "robot": "r1", "kind": "stop"}', "Command.v"),
    (b"", "bad command"),
])
def test_malformed_commands_are_refused_with_the_reason(node_factory, observer, zenoh_hub, payload, reason):
    hub, _ = zenoh_hub
    node, _ = node_factory()
    observer.wait(lambda: observer.items("prediction"), 5.0, "predictions")
    ack = query(hub, payload)
    assert not ack.accepted and reason in ack.reason
    n = len(observer.items("prediction"))
    observer.wait(lambda: len(observer.items("prediction")) > n + 3, 3.0, "the loop to keep running")
    assert node.decode_errors == 1


def test_foreign_and_mismatched_commands_are_refused(node_factory, observer, zenoh_hub, small_map):
    hub, _ = zenoh_hub
    node, _ = node_factory()
    observer.wait(lambda: observer.items("prediction"), 5.0, "predictions")
    foreign = M.Command(robot="r2", kind="route", id="x", steps=(M.RouteStep(1, "none"),)).pack()
    ack = query(hub, foreign)
    assert not ack.accepted and "for robot 'r2'" in ack.reason
    assert node.decode_errors == 1                     # refused and counted (hallnav bench fuzz found it uncounted)
    wrong_map = dict(route_cmd(small_map), map="deadbeef")
    ack = command(hub, "route", **wrong_map)
    assert not ack.accepted and "map deadbeef" in ack.reason and small_map.hash in ack.reason
    bad_turn = dict(route_cmd(small_map), steps=(M.RouteStep(1, "right"), M.RouteStep(3, "none")))
    ack = command(hub, "route", **bad_turn)
    assert not ack.accepted and "is left" in ack.reason
    observer.wait(lambda: observer.last_status() is not None, 5.0, "a status")   # published at its own rate
    assert observer.last_status().mode == "idle"


def test_camera_stall_stops_within_three_frame_periods(node_factory, observer, zenoh_hub, small_map):
    hub, _ = zenoh_hub
    node, _ = node_factory()
    start_route(hub, observer, small_map)
    time.sleep(0.5)
    t_stall = time.monotonic()
    node.parts.camera.stall()
    (t_event, ev), = observer.wait(lambda: observer.events("safety_stop", t_stall), 3.0, "a safety stop")
    assert "stale" in ev.detail
    assert t_event - t_stall <= 3 * PERIOD + 2 * PERIOD  # 3 periods, plus a loop period and delivery
    stopped = observer.wait(lambda: observer.stopped_since(t_stall), 3.0, "zero velocity")
    assert stopped - t_stall <= 3 * PERIOD + 0.8 / 1.5 + 2 * PERIOD  # + braking from 0.8 m/s at 1.5 m/s²
    node.parts.camera.unstall()
    observer.wait(lambda: observer.events("safety_clear", t_stall), 3.0, "the stop to clear")
    observer.wait(observer.moving, 3.0, "moving again")


def test_inference_stall_stops_the_robot_not_the_loop(node_factory, observer, zenoh_hub, small_map):
    hub, _ = zenoh_hub
    node, perception = node_factory()
    start_route(hub, observer, small_map)
    t_stall = time.monotonic()
    perception.stall()
    (t_event, ev), = observer.wait(lambda: observer.events("safety_stop", t_stall), 3.0, "a safety stop")
    assert "stale" in ev.detail and t_event - t_stall <= 5 * PERIOD
    observer.wait(lambda: observer.stopped_since(t_stall), 3.0, "zero velocity")
    t1 = time.monotonic()
    observer.wait(lambda: len(observer.items("status", t1)) >= 3, 3.0, "status while inference hangs")
    assert command(hub, "pause").accepted  # the loop still answers
    perception.unstall()
    assert command(hub, "resume").accepted
    observer.wait(observer.moving, 3.0, "moving again")


def test_offboard_lost_mid_route_stops_and_resumes_after_resume(node_factory, observer, zenoh_hub, small_map):
    hub, port = zenoh_hub
    offboard = open_session(SessionConfig.loopback(port, mode="client"))
    token = offboard.liveliness().declare_token(keys.OFFBOARD_ALIVE)
    try:
        node_factory()
        time.sleep(0.3)
        start_route(hub, observer, small_map)
        t_kill = time.monotonic()
        offboard.close()  # the offboard dies: its liveliness token goes with its session
        observer.wait(lambda: observer.events("link_lost", t_kill), 5.0, "link_lost")
        observer.wait(lambda: observer.stopped_since(t_kill), 3.0, "zero velocity")
        ack = command(hub, "resume")
        assert not ack.accepted and "link is down" in ack.reason
        time.sleep(0.5)
        assert observer.last_cmd_vel().linear == 0.0 and observer.last_status().mode == "stopped"
        offboard = open_session(SessionConfig.loopback(port, mode="client"))
        token = offboard.liveliness().declare_token(keys.OFFBOARD_ALIVE)
        observer.wait(lambda: observer.events("link_restored", t_kill), 5.0, "link_restored")
        time.sleep(0.3)
        assert observer.last_cmd_vel().linear == 0.0  # back, but not moving until told
        assert command(hub, "resume").accepted
        observer.wait(observer.moving, 3.0, "moving again")
    finally:
        token.undeclare()
        offboard.close()


def test_finish_hallway_policy_drives_to_the_intersection_then_holds(node_factory, observer, zenoh_hub, small_map):
    hub, port = zenoh_hub
    offboard = open_session(SessionConfig.loopback(port, mode="client"))
    token = offboard.liveliness().declare_token(keys.OFFBOARD_ALIVE)  # noqa: F841 - held until the close
    node, perception = node_factory(ScriptedPerception(leg_m=1.5), offboard_link_policy="finish_hallway")
    time.sleep(0.3)
    start_route(hub, observer, small_map)
    t_kill = time.monotonic()
    offboard.close()
    observer.wait(lambda: observer.events("link_lost", t_kill), 5.0, "link_lost")
    assert not observer.events("safety_stop", t_kill)
    observer.wait(lambda: observer.events("intersection", t_kill), 8.0, "the end of the hallway")
    observer.wait(lambda: observer.stopped_since(t_kill), 3.0, "a hold at the hallway's end")
    assert not observer.events("turn_start", t_kill)
    assert observer.last_status().mode == "stopped"


def test_estop_during_a_turn_latches_until_reset(node_factory, observer, zenoh_hub, small_map):
    hub, _ = zenoh_hub
    node, perception = node_factory(ScriptedPerception(leg_m=1.0, turn_deg=80.0))
    start_route(hub, observer, small_map)
    observer.wait(lambda: observer.events("turn_start"), 10.0, "the turn to start")
    observer.wait(lambda: observer.last_cmd_vel().angular > 0.3, 3.0, "turning")
    t_e = time.monotonic()
    ack = command(hub, "estop")
    assert ack.accepted and ack.mode == "estop"
    observer.wait(lambda: observer.events("estop", t_e), 3.0, "an estop event")
    observer.wait(lambda: observer.stopped_since(t_e), 1.0, "zero velocity")
    yaw = node.parts.drive.yaw_rad
    for kind, fields in (("resume", {}), ("route", route_cmd(small_map)),
                         ("teleop", {"teleop_v": 0.3, "deadman": True})):
        ack = command(hub, kind, **fields)
        assert not ack.accepted and "e-stopped" in ack.reason
    time.sleep(1.0)
    assert observer.last_status().mode == "estop" and observer.stopped_since(t_e)
    assert node.parts.drive.yaw_rad == yaw
    assert command(hub, "reset").accepted
    time.sleep(0.3)
    assert observer.last_status().mode == "stopped" and observer.last_cmd_vel().angular == 0.0
    assert command(hub, "resume").accepted
    observer.wait(lambda: observer.last_cmd_vel().angular > 0.3, 3.0, "the turn to continue")
    observer.wait(lambda: observer.events("turn_done"), 10.0, "the turn to finish")


def test_teleop_expires_without_deadman(node_factory, observer, zenoh_hub):
    hub, _ = zenoh_hub
    node_factory()
    observer.wait(lambda: observer.items("prediction"), 5.0, "predictions")
    t0 = time.monotonic()
    assert command(hub, "teleop", teleop_v=0.4, teleop_w=0.0, deadman=True).accepted
    observer.wait(lambda: observer.last_cmd_vel().linear > 0.2, 3.0, "teleop motion")
    observer.wait(lambda: observer.events("safety_stop", t0), 2.0, "the deadman to expire")
    assert "deadman" in observer.events("safety_stop", t0)[0][1].detail
    observer.wait(lambda: observer.stopped_since(t0), 3.0, "zero velocity")


def test_an_estop_put_on_the_command_key_latches_and_other_puts_are_refused(node_factory, observer, zenoh_hub,
                                                                             small_map):
    """deploy/zenoh/README.md lets an operator *put* on edge/cmd: an e-stop that needs no reply."""
    hub, _ = zenoh_hub
    node, _ = node_factory()
    start_route(hub, observer, small_map)
    hub.put(keys.cmd(ROBOT), M.Command(robot=ROBOT, kind="resume", id="p1").pack())       # not by put
    hub.put(keys.cmd(ROBOT), b"\x91" * 1000 + b"\xc0")                                     # garbage
    t_e = time.monotonic()
    hub.put(keys.cmd(ROBOT), M.Command(robot=ROBOT, kind="estop", id="p2", sender="button").pack())
    observer.wait(lambda: observer.events("estop", t_e), 3.0, "an estop event")
    observer.wait(lambda: observer.stopped_since(t_e), 1.0, "zero velocity")
    observer.wait(lambda: observer.last_status().bad_commands == 2, 3.0, "the two refused puts counted")
    assert observer.last_status().mode == "estop"
