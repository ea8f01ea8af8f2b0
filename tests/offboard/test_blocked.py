"""Hallways an edge finds blocked: marked, avoided, gone round, expired -- the pure mission core, no network.

The map is the 4-hallway square of tests/conftest.py (1: 1->2 12 m, 3: 2->3 10 m, 5: 3->4, 7: 4->1 10 m,
the even IDs the other way); from hallway 1 the route to 5 is 1, 3, 5. In the tests r1 turns into 3
(a ``turn_done`` at a known odometry), drives 4 m of its 10 and reports 3 blocked: the way on is back
along 4, then 2, 8, 6 and the U-turn into 5.
"""

from __future__ import annotations

import pytest

from hallnav.offboard.blocked import Avoided, Block
from hallnav.offboard.config import load
from hallnav.offboard.effects import PublishFleet
from hallnav.offboard.store import Store
from hallnav.offboard.telemetry import FleetTelemetry, PoseTelemetry
from hallnav.shared.config import ConfigError
from hallnav.shared.messages import EdgeStatus, Event, Prediction

from mission_rig import Rig, hallways, make_cfg, off_route, replies, sends

DETAIL = "no path within 4 m ahead for 20 s"
TTL = 300.0


@pytest.fixture
def rig(cfg, small_map, store):
    rig = Rig(cfg, small_map, store)
    rig.online(hallway=1)
    return rig


def in_hallway_3(rig, drove: float = 4.0):
    """r1, underway to 5 (1, 3, 5), has turned into 3 and driven ``drove`` metres along it."""
    route = rig.underway("5")
    rig.status(mode="following", step=0, drove=12.0)
    rig.event("turn_done", hallway=3, detail="into hallway 3 after 90 deg")
    rig.status(mode="following", step=1, drove=drove)
    return route


def fleet(rig) -> FleetTelemetry:
    rig.wait(1.0 / rig.cfg.fleet_hz)
    [line] = [e.value for e in rig.tick() if isinstance(e, PublishFleet)]
    return FleetTelemetry.from_json(line.to_json())   # what a dashboard decodes


class Other:
    """A second robot fed straight into the core (the rig drives r1 only)."""

    def __init__(self, rig, name: str, hallway: int):
        self.rig, self.name, self.seq = rig, name, 0
        rig.core.on_alive(name, True, rig.now)
        self.predict(hallway)

    def predict(self, hallway: int):
        self.seq += 1
        p = Prediction(robot=self.name, seq=self.seq, t_capture_ns=int(self.rig.now.wall * 1e9), hallway=hallway,
                       hallway_conf=0.95, hallway_filtered=hallway, driveable=bytes(64), intersection=0.1,
                       goal=(0.5, 0.4), infer_ms=20.0, model="m0", map=self.rig.map.hash)
        return self.rig.core.on_prediction(self.name, p, self.rig.now)

    def status(self, mode: str = "following", step: int | None = 0):
        m = self.rig.core.robots[self.name].mission
        st = EdgeStatus(robot=self.name, t_ns=int(self.rig.now.wall * 1e9), mode=mode, safety="ok",
                        safety_reason="", v_cmd=0.5, w_cmd=0.0, mission=m.id if m else None, route_step=step,
                        hallway=None, frame_hz=20.0, infer_ms=20.0, e2e_ms=45.0, drops=0, map=self.rig.map.hash,
                        model="m0", odometry_m=0.0)
        return self.rig.core.on_status(self.name, st, self.rig.now)

    def event(self, kind: str, hallway: int | None = None, detail: str = ""):
        ev = Event(robot=self.name, t_ns=int(self.rig.now.wall * 1e9), kind=kind, detail=detail, hallway=hallway)
        return self.rig.core.on_event(ev, self.rig.now)

    def underway(self, dest: str):
        _, effects = self.rig.request("goto", robot=self.name, dest=dest)
        [route] = sends(effects, "route")
        self.rig.ack(route)
        self.status()
        assert self.rig.core.robots[self.name].mission.state == "underway"
        return route


# --- the robot that found it ----------------------------------------------------------------------------------
def test_blocked_event_replans_around_it_turning_back_first(rig):
    route = in_hallway_3(rig)
    assert rig.core.position(rig.robot, 3) == pytest.approx(0.4)
    effects = rig.event("blocked", hallway=3, detail=DETAIL)
    [again] = sends(effects, "route")
    assert again.mission == route.mission and hallways(again) == [4, 2, 8, 6, 5]
    assert again.steps[0].hallway == rig.map.directed[3].reverse_id   # the edge turns round in place first
    m = rig.mission
    assert m.replans == 1 and m.reason == f"blocked: {DETAIL}" and m.step == 0
    assert rig.core.position(rig.robot, 4) == pytest.approx(0.6)     # the same spot, facing the other way
    rig.ack(again)
    assert m.state == "underway" and m.reason == f"blocked: {DETAIL}"
    assert rig.saved(m.id) == ("underway", f"blocked: {DETAIL}", 1)   # the mission log says so too
    mission_telemetry = rig.core.telemetry(rig.robot, "mission", rig.now)
    assert mission_telemetry.reason == f"blocked: {DETAIL}" and mission_telemetry.replans == 1
    assert 3 in rig.core.closed and 4 in rig.core.closed and rig.store.closed_hallways() == set()   # memory only
    # Still facing the blocked way while it turns: that is the route, not off it.
    assert sends(off_route(rig, 3, 10)) == [] and rig.mission.off_count == 0
    rig.event("arrived", hallway=5)
    assert rig.mission.state == "arrived" and rig.mission.reason == ""


def test_the_edges_turn_round_keeps_the_position(rig):
    """The edge turns back in place and says turn_done into step 0's hallway: not "at its start"."""
    in_hallway_3(rig)
    rig.ack(sends(rig.event("blocked", hallway=3, detail=DETAIL))[0])
    rig.status(mode="turning", step=0)
    rig.event("turn_start", hallway=4, detail="back: localised in hallway 3, the route starts the other way in 4")
    rig.event("turn_done", hallway=4, detail="back into hallway 4")
    assert rig.core.position(rig.robot, 4) == pytest.approx(0.6)
    rig.status(mode="following", step=0, drove=2.0)
    assert rig.core.position(rig.robot, 4) == pytest.approx(0.8)
    rig.status(mode="following", step=1, drove=2.0)
    rig.event("turn_done", hallway=2)                   # a real turn into the next hallway: at its start
    assert rig.core.position(rig.robot, 2) == pytest.approx(0.0) and rig.core.position(rig.robot, 4) is None


def test_without_a_position_the_route_starts_on_the_reverse_from_its_start(rig):
    rig.underway("5")
    rig.predict(3)                      # localised in 3, but no turn_done: where in 3 is not known
    [again] = sends(rig.event("blocked", hallway=3, detail=DETAIL))
    assert hallways(again) == [4, 2, 8, 6, 5] and rig.mission.reason == f"blocked: {DETAIL}"
    assert rig.core.position(rig.robot, 4) is None


def test_blocked_event_without_a_hallway_takes_the_step_it_drives(rig):
    in_hallway_3(rig)
    [again] = sends(rig.event("blocked", detail=""))
    assert hallways(again)[0] == 4 and rig.mission.reason == "blocked: hallway 3"


def test_blocked_with_no_other_way_fails_and_cancels(rig):
    in_hallway_3(rig)
    assert replies(rig.request("close_hallway", robot="all", hallway=7)[1])[0].ok   # not on the route
    effects = rig.event("blocked", hallway=3, detail=DETAIL)
    assert sends(effects, "route") == []
    assert rig.mission.state == "failed" and rig.mission.reason == "blocked: hallway 3, no other way"
    [cancel] = sends(effects, "cancel")
    assert cancel.robot == "r1"
    assert rig.saved(rig.mission.id)[:2] == ("failed", "blocked: hallway 3, no other way")


def test_a_blocked_event_mid_dispatch_replans_once_the_route_is_taken(rig):
    in_hallway_3(rig)
    rig.status(mode="following", drove=5.0)
    [pending] = sends(rig.event("off_route", hallway=3))            # a route in flight
    assert sends(rig.event("blocked", hallway=3, detail=DETAIL)) == [] and 3 in rig.core.closed
    rig.ack(pending)
    [again] = sends(rig.tick())
    assert hallways(again)[0] == 4 and rig.mission.reason == f"blocked: {DETAIL}"


def test_a_paused_mission_is_not_replanned_but_the_mark_stands(rig):
    in_hallway_3(rig)
    rig.event("paused", detail="operator button")
    assert sends(rig.event("blocked", hallway=3, detail=DETAIL)) == [] and rig.mission.state == "paused"
    assert 3 in rig.core.closed


# --- the mark: telemetry, expiry, open_hallway ------------------------------------------------------------------
def test_the_mark_is_in_the_fleet_telemetry_next_to_the_closed_hallways(rig):
    in_hallway_3(rig)
    rig.request("close_hallway", robot="all", hallway=7)
    rig.event("blocked", hallway=3, detail=DETAIL)
    line = fleet(rig)
    assert line.closed == (7, 8)
    [mark] = line.blocked
    assert (mark.hallway, mark.reverse, mark.robot, mark.detail) == (3, 4, "r1", DETAIL)
    assert mark.left_s == pytest.approx(TTL - 1.0)
    rig.wait(100.0)
    assert fleet(rig).blocked[0].left_s == pytest.approx(TTL - 102.0)


def test_the_mark_expires_after_blocked_ttl_s(rig):
    in_hallway_3(rig)
    rig.event("blocked", hallway=3, detail=DETAIL)
    rig.wait(TTL - 1.0)
    rig.tick()
    assert 3 in rig.core.closed
    rig.wait(1.0)
    assert fleet(rig).blocked == () and 3 not in rig.core.closed and 4 not in rig.core.closed
    rig.robot.hallway = 1      # (wherever it went:) a new goto from 1 goes through 3 again
    route, reply = rig.goto("5")
    assert reply.ok and hallways(route) == [1, 3, 5]


def test_blocked_ttl_s_comes_from_the_config(tmp_path, small_map_path, small_map):
    cfg = make_cfg(tmp_path, small_map_path)
    cfg.replan.blocked_ttl_s = 10.0
    store = Store(cfg.db)
    try:
        rig = Rig(cfg, small_map, store)
        rig.online(hallway=1)
        in_hallway_3(rig)
        rig.event("blocked", hallway=3, detail=DETAIL)
        assert fleet(rig).blocked[0].left_s == pytest.approx(9.0)
        rig.wait(9.5)
        assert fleet(rig).blocked == ()
    finally:
        store.close()


def test_open_hallway_clears_the_mark(rig):
    in_hallway_3(rig)
    rig.event("blocked", hallway=3, detail=DETAIL)
    [reply] = replies(rig.request("open_hallway", robot="all", hallway=4)[1])   # either ID
    assert reply.ok and 3 not in rig.core.closed and rig.core.closed == set()
    assert fleet(rig).blocked == ()


# --- everybody else's planning ---------------------------------------------------------------------------------
def test_gotos_avoid_a_blocked_hallway(rig):
    r2 = Other(rig, "r2", 3)
    r2.event("blocked", hallway=3, detail=DETAIL)       # r2 has no mission here: the mark stands all the same
    assert 3 in rig.core.closed
    route, reply = rig.goto("5")
    assert reply.ok and hallways(route) == [1, 2, 8, 6, 5]


def test_replans_avoid_a_blocked_hallway(rig):
    Other(rig, "r2", 3).event("blocked", hallway=4, detail=DETAIL)   # the other direction: both are avoided
    assert hallways(rig.underway("5")) == [1, 2, 8, 6, 5]
    rig.status(mode="following", drove=5.0)
    [again] = sends(off_route(rig, 7, 5))
    assert hallways(again) == [7, 8, 6, 5]              # not 7, 1, 3, 5 (0.6 m shorter)


def test_other_missions_through_the_blocked_hallway_are_replanned(rig):
    in_hallway_3(rig)
    r2 = Other(rig, "r2", 1)
    r2_route = r2.underway("5")
    assert hallways(r2_route) == [1, 3, 5]
    effects = rig.event("blocked", hallway=3, detail=DETAIL)
    routes = {c.robot: c for c in sends(effects, "route")}
    assert set(routes) == {"r1", "r2"}
    assert hallways(routes["r2"]) == [1, 2, 8, 6, 5] and routes["r2"].mission == r2_route.mission
    assert rig.core.robots["r2"].mission.replans == 1 and rig.core.robots["r2"].mission.reason == ""


# --- the pieces -------------------------------------------------------------------------------------------------
def test_avoided_holds_closed_and_blocked_hallways():
    avoided = Avoided({7, 8})
    avoided.block(Block(3, 4, "r1", "crowd", until=10.0))
    assert set(avoided) == {3, 4, 7, 8} and len(avoided) == 4 and 4 in avoided
    assert avoided.blocked_way(3) and not avoided.blocked_way(4)
    avoided.difference_update((7, 8))
    assert avoided == {3, 4} and avoided.closures == set()
    avoided.update((3, 4))                      # closed as well as blocked
    assert avoided.expire(9.0) == [] and [b.hallway for b in avoided.expire(10.0)] == [3]
    assert avoided == {3, 4}                    # still closed
    avoided.block(Block(4, 3, "r2", "cart", until=20.0))
    avoided.difference_update((3, 4))           # what open_hallway does
    assert avoided == set() and avoided.marks() == []
    avoided.block(Block(4, 3, "r2", "cart", until=20.0))
    avoided.discard(3)                          # one ID opens the mark of the whole hallway
    assert avoided == set()


def test_blocked_ttl_s_is_checked_at_load(tmp_path):
    path = tmp_path / "offboard.yaml"
    path.write_text("offboard: {replan: {blocked_ttl_s: 0}}")
    with pytest.raises(ConfigError, match="offboard.replan.blocked_ttl_s"):
        load(path)


# --- a known position in ordinary replans ------------------------------------------------------------------------
@pytest.mark.parametrize("drove, expected", [(1.2, [2, 8]), (11.0, [1, 2, 8])])
def test_a_replan_from_a_known_place_turns_back_when_that_is_shorter(rig, drove, expected):
    """To 8 (1 -> 4) from 1 the route U-turns at 2: 10 % along 1, turning round where it is is shorter."""
    route = rig.underway("8")
    assert hallways(route) == [1, 2, 8]
    rig.event("turn_done", hallway=1)
    rig.status(mode="following", step=0, drove=drove)
    [again] = sends(rig.event("off_route", hallway=1))
    assert hallways(again) == expected and rig.mission.reason == ""


def test_pose_telemetry_places_the_robot_on_the_map(rig):
    """Where the service knows how far along its hallway the robot is, the pose has the map point."""
    before = PoseTelemetry.from_json(rig.core.telemetry(rig.robot, "pose", rig.now).to_json())
    assert before.source == "none" and before.x is None and before.along_m is None
    in_hallway_3(rig)
    pose = PoseTelemetry.from_json(rig.core.telemetry(rig.robot, "pose", rig.now).to_json())
    d = rig.map.directed[3]
    assert pose.hallway == pose.along_hallway == 3 and pose.source == "odometry" and pose.sigma_m is None
    assert pose.along_m == pytest.approx(0.4 * d.length)
    assert (pose.x, pose.y) == pytest.approx(tuple(d.point_at(0.4 * d.length)))
    assert pose.heading == pytest.approx(d.heading_at(0.4 * d.length))
    rig.predict(3)
    assert PoseTelemetry.from_json(rig.core.telemetry(rig.robot, "pose", rig.now).to_json()).driveable == (0,) * 64


def test_pose_telemetry_prefers_the_edges_fused_position(rig):
    in_hallway_3(rig)
    rig.status(mode="following", step=1, hallway=3, along_hallway=3, along_m=2.5, along_sigma_m=0.4)
    pose = PoseTelemetry.from_json(rig.core.telemetry(rig.robot, "pose", rig.now).to_json())
    d = rig.map.directed[3]
    assert pose.source == "fused" and pose.along_m == 2.5 and pose.sigma_m == 0.4
    assert (pose.x, pose.y) == pytest.approx(tuple(d.point_at(2.5)))
