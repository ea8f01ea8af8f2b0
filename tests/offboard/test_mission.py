"""The mission service against a scripted robot, over real Zenoh sessions on loopback."""

from __future__ import annotations

import json
import sqlite3
import time

from hallnav.offboard.telemetry import HealthTelemetry, MissionTelemetry, PoseTelemetry, SafetyTelemetry
from hallnav.shared import keys
from hallnav.shared.session import payload_bytes

from offboard_peer import request, telemetry, wait_alive, wait_until


def mission_state(session, robot):
    value = telemetry(session, robot, "mission")
    return value and value["state"]


def test_goto_underway_replan_arrived(service, make_robot, operator_session, small_map, tmp_path):
    robot = make_robot("r1", hallway=1)
    wait_alive(service, "r1")

    reply = request(operator_session, "r1", "goto", dest="5")
    assert reply.ok and reply.code == "ok", reply
    assert reply.state == "dispatched"
    assert [s.hallway for s in reply.steps] == [1, 3, 5]
    assert [s.turn for s in reply.steps] == ["left", "left", "none"]
    route = robot.wait_command("route")
    assert route.mission == reply.mission and route.map == small_map.hash
    assert [s.hallway for s in route.steps] == [1, 3, 5]

    # The robot reports it drives the mission: underway.
    wait_until(lambda: mission_state(operator_session, "r1") == "underway", 3.0, "underway")

    # It turns into hallway 3 (step 1).
    robot.hallway = 3
    robot.route_step = 1
    robot.event("turn_done", hallway=3)
    wait_until(lambda: telemetry(operator_session, "r1", "mission")["step"] == 1, 3.0, "step 1")

    # Off route but not confident: no replan.
    robot.conf = 0.5
    robot.hallway = 4
    wait_until(lambda: service.robots["r1"].predictions > 40, 5.0, "predictions")
    n = service.robots["r1"].predictions
    wait_until(lambda: service.robots["r1"].predictions > n + 10, 3.0, "more predictions")
    assert len(robot.commands_of("route")) == 1

    # Confidently off route (a U-turn into hallway 4): replanned with the same mission id.
    robot.conf = 0.95
    replan = robot.wait_command("route", count=2, timeout=3.0)
    assert replan.mission == reply.mission
    assert [s.hallway for s in replan.steps] == [4, 3, 5]
    mission = telemetry(operator_session, "r1", "mission")
    assert mission["replans"] == 1 and mission["id"] == reply.mission and mission["dest"] == "5"
    # The edge reports the old route "canceled" (replaced by the new one): the mission goes on.
    robot.event("canceled", detail=f"mission {reply.mission} replaced by {reply.mission}")

    # Back on route to the destination, and arrived.
    robot.hallway = 5
    robot.route_step = 2
    robot.event("arrived", hallway=5)
    wait_until(lambda: mission_state(operator_session, "r1") == "arrived", 3.0, "arrived")
    assert len(robot.commands_of("route")) == 2  # no replan once back on the route

    service.store.flush()
    db = sqlite3.connect(service.store.path)
    assert db.execute("SELECT state, replans FROM missions WHERE id = ?", (reply.mission,)).fetchone() == ("arrived", 1)
    kinds = [row[0] for row in db.execute("SELECT kind FROM events WHERE robot = 'r1' ORDER BY n")]
    assert kinds == ["turn_done", "canceled", "arrived"]
    ops = [row[0] for row in db.execute("SELECT op FROM commands WHERE robot = 'r1'")]
    assert ops == ["goto"]


def test_pause_resume_keeps_destination(service, make_robot, operator_session):
    robot = make_robot("r1", hallway=1)
    wait_alive(service, "r1")
    reply = request(operator_session, "r1", "goto", dest="office")
    assert reply.ok and [s.hallway for s in reply.steps] == [1, 3] and reply.steps[-1].stop_at == 0.5

    paused = request(operator_session, "r1", "pause")
    assert paused.ok and paused.state == "paused", paused
    assert robot.wait_command("pause").mission == reply.mission
    assert request(operator_session, "r1", "pause").code == "refused"  # nothing to pause now

    resumed = request(operator_session, "r1", "resume")
    assert resumed.ok and resumed.mission == reply.mission, resumed
    robot.wait_command("resume")
    mission = telemetry(operator_session, "r1", "mission")
    assert mission["dest"] == "office" and mission["id"] == reply.mission and mission["state"] in ("underway",)

    # An edge that lost its route refuses resume: the service re-sends a route to the same place.
    assert request(operator_session, "r1", "pause").ok
    robot.refuse["resume"] = "no route"
    robot.hallway = 3
    wait_until(lambda: service.robots["r1"].hallway == 3, 3.0, "hallway 3")
    resumed = request(operator_session, "r1", "resume")
    assert resumed.ok and resumed.mission == reply.mission, resumed
    again = robot.wait_command("route", count=2)
    assert again.mission == reply.mission and [s.hallway for s in again.steps] == [3]
    assert again.steps[-1].stop_at == 0.5


def test_cancel_and_json_requests(service, make_robot, operator_session):
    robot = make_robot("r1", hallway=1)
    wait_alive(service, "r1")
    reply = request(operator_session, "r1", "goto", as_json=True, dest="5")
    assert reply.ok
    canceled = request(operator_session, "r1", "cancel", as_json=True)
    assert canceled.ok and canceled.state == "canceled"
    assert robot.wait_command("cancel").mission == reply.mission
    assert mission_state(operator_session, "r1") == "canceled"
    assert request(operator_session, "r1", "cancel").code == "refused"

    status = request(operator_session, "r1", "status")
    assert status.ok and json.loads(status.detail)["mission"]["state"] == "canceled"


def test_reply_codes(service, make_robot, operator_session):
    robot = make_robot("r1", hallway=1)
    wait_alive(service, "r1")
    assert request(operator_session, "r1", "goto", dest="nowhere").code == "unknown_destination"
    assert request(operator_session, "r1", "goto", dest="40").code == "unknown_destination"
    assert request(operator_session, "r9", "goto", dest="5").code == "unknown_robot"   # never seen: not "offline"
    assert request(operator_session, "r9", "status").code == "unknown_robot"

    # Closing 3/4 and 5/6: the destination itself is closed.
    for hid in (3, 6):
        closed = request(operator_session, "all", "close_hallway", hallway=hid)
        assert closed.ok, closed
    assert request(operator_session, "r1", "goto", dest="5").code == "no_route"
    assert request(operator_session, "all", "open_hallway", hallway=5).ok
    ok = request(operator_session, "r1", "goto", dest="5")
    assert ok.ok and [s.hallway for s in ok.steps] == [1, 2, 8, 6, 5]  # 3/4 still closed

    robot.refuse["route"] = "map mismatch"
    refused = request(operator_session, "r1", "goto", dest="8")
    assert refused.code == "refused" and "map mismatch" in refused.reason and refused.state == "failed"

    robot.silent = True
    timed_out = request(operator_session, "r1", "goto", dest="8")
    assert timed_out.code == "timeout", timed_out


def test_close_hallway_replans_underway_mission(service, make_robot, operator_session):
    robot = make_robot("r1", hallway=1)
    wait_alive(service, "r1")
    reply = request(operator_session, "r1", "goto", dest="5")
    assert [s.hallway for s in reply.steps] == [1, 3, 5]
    closed = request(operator_session, "all", "close_hallway", hallway=4)  # closes 3 as well
    assert closed.ok and json.loads(closed.detail)["replanned"] == ["r1"]
    again = robot.wait_command("route", count=2)
    assert again.mission == reply.mission
    assert [s.hallway for s in again.steps] == [1, 2, 8, 6, 5]  # back round the other way


def test_offline_pauses_and_reconnect_redispatches(service, make_robot, operator_session):
    robot = make_robot("r1", hallway=1)
    wait_alive(service, "r1")
    reply = request(operator_session, "r1", "goto", dest="5")
    assert reply.ok
    wait_until(lambda: mission_state(operator_session, "r1") == "underway", 3.0, "underway")
    robot.offline()
    wait_until(lambda: mission_state(operator_session, "r1") == "paused", 3.0, "paused when offline")
    assert telemetry(operator_session, "r1", "mission")["reason"] == "robot offline"
    assert request(operator_session, "r1", "goto", dest="office").code == "robot_offline"
    robot.hallway = 3
    robot.mission, robot.mode = None, "idle"   # it rebooted while away: its route is gone, so it is sent again
    robot.online()
    again = robot.wait_command("route", count=2, timeout=5.0)
    assert again.mission == reply.mission and [s.hallway for s in again.steps] == [3, 5]
    wait_until(lambda: mission_state(operator_session, "r1") in ("dispatched", "underway"), 3.0, "resumed")


def test_telemetry_schemas_map_and_fleet(service, make_robot, operator_session, small_map):
    make_robot("r1", hallway=1)
    make_robot("r2", hallway=6)
    wait_alive(service, "r1")
    wait_alive(service, "r2")
    for robot in ("r1", "r2"):
        values = {kind: telemetry(operator_session, robot, kind) for kind in ("pose", "mission", "safety", "health")}
        PoseTelemetry.from_dict(values["pose"])
        MissionTelemetry.from_dict(values["mission"])
        SafetyTelemetry.from_dict(values["safety"])
        health = HealthTelemetry.from_dict(values["health"])
        assert health.edge_alive and health.predictions > 0 and health.map_match is True
    assert telemetry(operator_session, "r2", "pose")["hallway"] == 6

    got = {}
    sub = operator_session.declare_subscriber(keys.FLEET_TELEMETRY, lambda s: got.setdefault("fleet", payload_bytes(s)))
    live = []
    sub2 = operator_session.declare_subscriber(keys.telemetry("r1", "pose"), lambda s: live.append(s.encoding))
    try:
        wait_until(lambda: "fleet" in got and live, 3.0, "fleet and pose telemetry")
    finally:
        sub.undeclare()
        sub2.undeclare()
    fleet = json.loads(got["fleet"])
    assert fleet["map"] == small_map.hash and {e["robot"] for e in fleet["robots"]} == {"r1", "r2"}
    assert str(live[0]).startswith("application/json")

    replies = list(operator_session.get(keys.MAP, timeout=3.0))
    assert json.loads(payload_bytes(replies[0].ok)) == small_map.to_dict()


def test_prediction_latency_counts(service, make_robot, operator_session):
    robot = make_robot("r1", hallway=1, stream=False)
    wait_alive(service, "r1", hallway=False)
    for _ in range(30):
        robot.predict()
        time.sleep(0.01)  # 100 Hz: best-effort predictions may be dropped in a burst
    wait_until(lambda: service.robots["r1"].predictions == 30, 3.0,
               f"30 predictions (got {service.robots['r1'].predictions})")
    health = telemetry(operator_session, "r1", "health")
    assert health["predictions"] == 30 and health["seq_gaps"] == 0
    assert 0.0 <= health["latency_p50_ms"] <= health["latency_p99_ms"] < 1000.0


def test_off_route_event_replans_from_the_localisation(service, make_robot, operator_session):
    robot = make_robot("r1", hallway=1)
    wait_alive(service, "r1")
    reply = request(operator_session, "r1", "goto", dest="5")
    assert reply.ok
    robot.conf = 0.5  # not confident enough for the service's own off-route rule: the event must do it
    robot.hallway = 2  # turned back: the localisation says 2 ...
    wait_until(lambda: service.robots["r1"].hallway == 2, 3.0, "hallway 2")
    robot.event("off_route", hallway=1, detail="localised in hallway 2, route step 0 expects 1")  # ... the step says 1
    again = robot.wait_command("route", count=2, timeout=3.0)
    assert again.mission == reply.mission and again.steps[0].hallway == 2
    assert [s.hallway for s in again.steps] in ([2, 8, 6, 5], [2, 1, 3, 5])


def test_no_replan_while_the_robot_is_at_an_intersection(service, make_robot, operator_session):
    """At an intersection the camera sees the hallways beyond the square; a confident
    localisation there is not "off route", nor is the filter's memory of the hallway just left."""
    robot = make_robot("r1", hallway=1)
    wait_alive(service, "r1")
    reply = request(operator_session, "r1", "goto", dest="5")
    assert [s.hallway for s in reply.steps] == [1, 3, 5]
    robot.wait_command("route")
    wait_until(lambda: mission_state(operator_session, "r1") == "underway", 3.0, "underway")

    robot.event("intersection", hallway=1)   # end of hallway 1: the view shows hallway 7 straight on
    robot.hallway = 7
    n = service.robots["r1"].predictions
    wait_until(lambda: service.robots["r1"].predictions > n + 20, 5.0, "predictions at the intersection")
    robot.mode = "turning"
    robot.event("turn_start", hallway=1)
    n = service.robots["r1"].predictions
    wait_until(lambda: service.robots["r1"].predictions > n + 20, 5.0, "predictions while turning")
    assert len(robot.commands_of("route")) == 1

    robot.mode, robot.route_step, robot.hallway = "following", 1, 1  # turned; the filter still says 1
    robot.event("turn_done", hallway=3)
    n = service.robots["r1"].predictions
    wait_until(lambda: service.robots["r1"].predictions > n + 20, 5.0, "predictions after the turn")
    assert len(robot.commands_of("route")) == 1

    robot.hallway = 4  # now following, confidently in the wrong hallway: that is off route
    replan = robot.wait_command("route", count=2, timeout=3.0)
    assert [s.hallway for s in replan.steps][0] == 4


def test_no_replan_while_the_robot_has_not_driven_since_its_localisation_agreed(service, make_robot,
                                                                                 operator_session):
    """Blocked before a chair, turning in place to look round it, the network may say another hallway:
    the robot cannot have left its hallway without driving, so that is not off route. Once it drives
    ``replan.travel_m`` with that localisation, it is."""
    robot = make_robot("r1", hallway=1)
    wait_alive(service, "r1")
    request(operator_session, "r1", "goto", dest="5")
    robot.wait_command("route")
    wait_until(lambda: mission_state(operator_session, "r1") == "underway", 3.0, "underway")
    n = service.robots["r1"].predictions
    wait_until(lambda: service.robots["r1"].predictions > n + 5, 3.0, "predictions in hallway 1")

    robot.speed = 0.0  # following, but blocked: sweeping in place
    robot.hallway = 4
    n = service.robots["r1"].predictions
    wait_until(lambda: service.robots["r1"].predictions > n + 40, 5.0, "predictions while sweeping in place")
    assert len(robot.commands_of("route")) == 1
    assert service.robots["r1"].mission.off_count == 0

    robot.speed = 2.0  # drives on, still localised in 4: off route after travel_m (1 m: half a second)
    replan = robot.wait_command("route", count=2, timeout=5.0)
    assert [s.hallway for s in replan.steps][0] == 4
