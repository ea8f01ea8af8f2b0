"""The mission state machine and operator requests, driven as values: no network, no sleeps.

A fake clock (``Now``) is moved by hand; the edge's side is messages from
``hallnav.shared.messages``; what the core wants done comes back as effects
(``Send`` a command, ``Reply`` to a request, ``Publish`` telemetry). The store
is the real SQLite one, in a temporary directory. The map is the 4-hallway
square of tests/conftest.py: from hallway 1 the route to 5 is 1, 3, 5.
"""

from __future__ import annotations

import pytest

from hallnav.offboard.effects import Publish, PublishFleet, Reply
from hallnav.offboard.mission import RETRY_S, Missions
from hallnav.shared.messages import Event

from mission_rig import OFFLINE_FAIL_S, T0, Rig, hallways, make_cfg, off_route, replies, sends, stored


@pytest.fixture
def rig(cfg, small_map, store):
    return Rig(cfg, small_map, store)


@pytest.fixture
def online(rig):
    rig.online(hallway=1)
    return rig


# --- idle -> planned -> dispatched -----------------------------------------------------
def test_goto_plans_then_dispatches_once_the_edge_acks(online):
    rig = online
    assert rig.mission is None  # idle
    ctx, effects = rig.request("goto", dest="5")
    [route] = sends(effects)
    assert route.kind == "route" and route.mission == rig.mission.id and route.map == rig.map.hash
    assert hallways(route) == [1, 3, 5] and [s.turn for s in route.steps] == ["left", "left", "none"]
    assert rig.mission.state == "planned" and replies(effects) == []  # no "ok" before the edge took it
    assert rig.saved(rig.mission.id)[0] == "planned"

    effects = rig.ack(route)
    [reply] = replies(effects)
    assert [e.to for e in effects if isinstance(e, Reply)] == [ctx]
    assert reply.ok and reply.state == "dispatched" and reply.mission == rig.mission.id
    assert rig.mission.state == "dispatched" and rig.saved(rig.mission.id)[0] == "dispatched"
    assert rig.store.query("SELECT op, code FROM commands") == [("goto", "ok")]


def test_goto_to_a_place_stops_where_the_place_is(online):
    route, reply = online.goto("office")
    assert hallways(route) == [1, 3] and route.steps[-1].stop_at == 0.5 and online.mission.dest == "office"


def test_dispatch_refused_by_the_edge_fails_the_mission(online):
    rig = online
    _, effects = rig.request("goto", dest="5")
    [reply] = replies(rig.ack(sends(effects)[0], accepted=False, reason="map mismatch"))
    assert reply.code == "refused" and "map mismatch" in reply.reason and reply.state == "failed"
    assert rig.mission.state == "failed" and rig.saved(rig.mission.id)[0] == "failed"


def test_dispatch_not_acknowledged_in_time_fails_the_mission(online):
    rig = online
    _, effects = rig.request("goto", dest="5")
    rig.wait(rig.cfg.dispatch_timeout_s + 1.9)
    assert replies(rig.tick()) == [] and rig.mission.state == "planned"  # the Ack may still come
    rig.wait(0.2)
    [reply] = replies(rig.tick())
    assert reply.code == "timeout" and rig.mission.state == "failed"
    assert rig.core.pending == {}


def test_a_query_that_ended_without_an_ack_times_out_at_once(online):
    rig = online
    _, effects = rig.request("goto", dest="5")
    route = sends(effects)[0]
    rig.core.on_ack_done(route.id, rig.now)
    rig.wait(0.1)
    [reply] = replies(rig.tick())
    assert reply.code == "timeout" and rig.mission.state == "failed"


def test_goto_without_a_route_or_a_localisation_makes_no_mission(rig, small_map):
    rig.alive()
    _, effects = rig.request("goto", dest="5")
    [reply] = replies(effects)
    assert reply.code == "refused" and "not known" in reply.reason and rig.mission is None
    rig.predict(1)
    assert replies(rig.request("goto", dest="nowhere")[1])[0].code == "unknown_destination"
    assert replies(rig.request("close_hallway", robot="all", hallway=5)[1])[0].ok
    _, effects = rig.request("goto", dest="5")
    assert replies(effects)[0].code == "no_route" and sends(effects) == [] and rig.mission is None


def test_goto_while_underway_cancels_the_old_mission(online):
    rig = online
    rig.underway("5")
    old = rig.mission
    _, effects = rig.request("goto", dest="office")
    assert old.state == "canceled" and "replaced by a goto" in old.reason
    assert rig.mission is not old and rig.mission.state == "planned"
    assert sends(effects)[0].mission == rig.mission.id


# --- dispatched -> underway ------------------------------------------------------------------
def test_underway_when_the_edge_status_says_it_drives_this_mission(online):
    rig = online
    rig.goto("5")
    rig.status(mode="following", mission="someone-else")
    assert rig.mission.state == "dispatched"
    rig.status(mode="idle")
    assert rig.mission.state == "dispatched"
    rig.status(mode="following", step=0)
    assert rig.mission.state == "underway" and rig.saved(rig.mission.id)[0] == "underway"


@pytest.mark.parametrize("kind", ["intersection", "turn_start", "turn_done", "mission_started"])
def test_underway_on_a_mission_event(online, kind):
    rig = online
    rig.goto("5")
    rig.event(kind, hallway=1, mission="another-mission")
    assert rig.mission.state == "dispatched"
    rig.event(kind, hallway=1)
    assert rig.mission.state == "underway"


def test_progress_along_the_route_moves_the_step(online):
    rig = online
    rig.underway("5")
    rig.predict(3)
    assert rig.mission.step == 1
    rig.status(mode="following", step=2)
    assert rig.mission.step == 2


# --- underway -> paused -> underway ------------------------------------------------------------
def test_pause_and_resume(online):
    rig = online
    route = rig.underway("5")
    _, effects = rig.request("pause")
    [pause] = sends(effects)
    assert pause.kind == "pause" and pause.mission == route.mission and rig.mission.state == "underway"
    [reply] = replies(rig.ack(pause))
    assert reply.ok and reply.state == "paused" and rig.mission.reason == "paused by operator"
    assert rig.saved(rig.mission.id)[:2] == ("paused", "paused by operator")
    assert replies(rig.request("pause")[1])[0].code == "refused"  # nothing to pause now

    _, effects = rig.request("resume")
    [resume] = sends(effects)
    assert resume.kind == "resume"
    [reply] = replies(rig.ack(resume))
    assert reply.ok and rig.mission.state == "underway" and rig.mission.id == route.mission


def test_a_pause_the_edge_refuses_leaves_the_mission_underway(online):
    rig = online
    rig.underway("5")
    _, effects = rig.request("pause")
    [reply] = replies(rig.ack(sends(effects)[0], accepted=False, reason="busy"))
    assert reply.code == "refused" and rig.mission.state == "underway"


def test_stop_pauses_the_mission(online):
    rig = online
    rig.underway("5")
    _, effects = rig.request("stop")
    [stop] = sends(effects)
    assert stop.kind == "stop"
    [reply] = replies(rig.ack(stop))
    assert reply.ok and rig.mission.state == "paused" and rig.mission.reason == "stopped by operator"


def test_the_edge_pausing_and_resuming_on_its_own(online):
    rig = online
    rig.underway("5")
    rig.event("paused", detail="operator button")
    assert rig.mission.state == "paused" and rig.mission.reason == "operator button"
    rig.event("resumed")
    assert rig.mission.state == "underway"


def test_resume_refused_by_the_edge_sends_the_route_again_from_where_it_is(online):
    rig = online
    route, _ = rig.goto("office")
    rig.status(mode="following", step=0)
    rig.ack(sends(rig.request("pause")[1])[0])
    rig.predict(3)
    ctx, effects = rig.request("resume")
    effects = rig.ack(sends(effects)[0], accepted=False, reason="no route")
    [again] = sends(effects, "route")
    assert replies(effects) == []  # answered once the new route is taken
    assert again.mission == route.mission and hallways(again) == [3] and again.steps[-1].stop_at == 0.5
    [reply] = replies(rig.ack(again))
    assert reply.ok and rig.mission.state == "dispatched" and rig.mission.replans == 0


def test_resume_of_a_mission_paused_offline_sends_the_route_not_resume(online):
    """The edge may have rebooted while it was away: it gets the route again."""
    rig = online
    route = rig.underway("5")
    rig.alive(False)
    rig.alive(True)
    _, effects = rig.request("resume")
    [again] = sends(effects)
    assert again.kind == "route" and again.mission == route.mission and hallways(again) == [1, 3, 5]
    [reply] = replies(rig.ack(again))
    assert reply.ok and rig.mission.state == "dispatched"


def test_robot_offline_pauses_its_mission(online):
    rig = online
    rig.underway("5")
    rig.alive(False)
    assert rig.mission.state == "paused" and rig.mission.reason == "robot offline"
    assert rig.saved(rig.mission.id)[:2] == ("paused", "robot offline")
    [reply] = replies(rig.request("goto", dest="office")[1])
    assert reply.code == "robot_offline"
    [reply] = replies(rig.request("pause")[1])
    assert reply.ok and "already paused" in reply.reason


# --- arrived, canceled ---------------------------------------------------------------------------
def test_arrived(online):
    rig = online
    rig.underway("5")
    rig.event("arrived", hallway=5)
    assert rig.mission.state == "arrived" and rig.mission.step == 2
    assert rig.saved(rig.mission.id)[0] == "arrived"
    rig.event("estop")
    assert rig.mission.state == "arrived"  # over: nothing changes it


def test_cancel(online):
    rig = online
    rig.underway("5")
    _, effects = rig.request("cancel")
    [cancel] = sends(effects)
    assert cancel.kind == "cancel" and cancel.mission == rig.mission.id
    [reply] = replies(rig.ack(cancel))
    assert reply.ok and reply.state == "canceled" and rig.mission.reason == "canceled by operator"
    assert replies(rig.request("cancel")[1])[0].code == "refused"


def test_the_edges_own_canceled_event_does_not_cancel(online):
    rig = online
    rig.underway("5")
    rig.event("canceled", detail="replaced by a new route")
    assert rig.mission.state == "underway"


def test_cancel_while_the_robot_is_offline_cancels_here(online):
    rig = online
    rig.underway("5")
    rig.alive(False)
    _, effects = rig.request("cancel")
    [reply] = replies(effects)
    assert sends(effects) == [] and reply.ok and rig.mission.state == "canceled"


# --- failed ------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind, reason", [("estop", "emergency stop on the robot: button"),
                                          ("collision", "collision: bumper")])
def test_estop_or_collision_on_the_robot_fails_the_mission(online, kind, reason):
    rig = online
    rig.underway("5")
    rig.event(kind, detail=reason.split(": ")[1])
    assert rig.mission.state == "failed" and rig.mission.reason == reason
    assert rig.saved(rig.mission.id)[:2] == ("failed", reason)


def test_estop_by_the_operator_fails_the_mission_before_the_ack(online):
    rig = online
    rig.underway("5")
    _, effects = rig.request("estop")
    [estop] = sends(effects)
    assert estop.kind == "estop" and rig.mission.state == "failed"
    assert replies(rig.ack(estop))[0].ok
    assert sends(rig.request("reset")[1])[0].kind == "reset"


def test_estop_while_offline_fails_the_mission(online):
    rig = online
    rig.underway("5")
    rig.alive(False)
    [reply] = replies(rig.request("estop")[1])
    assert reply.code == "robot_offline" and rig.mission.state == "failed"


def test_offline_longer_than_offline_fail_s_fails(online):
    rig = online
    rig.underway("5")
    rig.alive(False)
    rig.wait(OFFLINE_FAIL_S - 1.0)
    rig.tick()
    assert rig.mission.state == "paused"
    rig.wait(1.5)
    rig.tick()
    assert rig.mission.state == "failed" and "offline for more than 60 s" in rig.mission.reason


def test_a_replan_with_no_route_fails_the_mission(online):
    rig = online
    rig.underway("5")
    _, effects = rig.request("close_hallway", robot="all", hallway=6)  # the destination itself
    [reply] = replies(effects)
    assert reply.ok and '"failed": ["r1"]' in reply.detail and '"replanned": []' in reply.detail
    assert rig.mission.state == "failed" and rig.mission.reason.startswith("replan failed")
    [cancel] = sends(effects, "cancel")          # the edge, still driving the old route, is told to stop
    assert cancel.robot == "r1"
    rig.ack(cancel)


# --- replanning --------------------------------------------------------------------------------------
def test_replan_after_persistence_confident_off_route_predictions(online):
    rig = online
    route = rig.underway("5")
    rig.status(mode="following", drove=5.0)
    assert sends(off_route(rig, 4, 4)) == []
    [again] = sends(off_route(rig, 4, 1))
    assert again.kind == "route" and again.mission == route.mission and hallways(again) == [4, 3, 5]
    assert rig.mission.replans == 1 and rig.mission.step == 0


def test_off_route_predictions_must_be_consecutive_and_confident(online):
    rig = online
    rig.underway("5")
    rig.status(mode="following", drove=5.0)
    assert sends(off_route(rig, 4, 10, conf=0.7)) == []  # not confident: does not count
    assert sends(off_route(rig, 4, 4) + off_route(rig, 1, 1)) == []  # back on route: the count starts again
    rig.status(mode="following", drove=5.0)
    assert sends(off_route(rig, 4, 4)) == [] and rig.mission.off_count == 4
    assert len(sends(off_route(rig, 4, 1))) == 1


def test_no_second_replan_within_the_cooldown(online):
    rig = online
    rig.underway("5")
    rig.status(mode="following", drove=5.0)
    [first] = sends(off_route(rig, 4, 5))
    rig.ack(first)
    rig.status(mode="following", drove=5.0)
    assert sends(off_route(rig, 7, 7)) == []  # persistent, but within 0.5 s of the replan
    assert rig.mission.off_count >= rig.cfg.replan.persistence
    rig.wait(0.2)
    [second] = sends(rig.predict(7))
    assert hallways(second) == [7, 1, 3, 5] and rig.mission.replans == 2


def test_no_off_route_count_until_the_robot_drove_travel_m(online):
    rig = online
    rig.underway("5")
    assert sends(off_route(rig, 4, 10)) == [] and rig.mission.off_count == 0  # stopped where it agreed
    rig.status(mode="following", drove=0.9)
    assert sends(off_route(rig, 4, 10)) == [] and rig.mission.off_count == 0
    rig.status(mode="following", drove=0.1)
    assert len(sends(off_route(rig, 4, 5))) == 1


def test_no_off_route_count_at_an_intersection_while_turning_or_for_the_hallway_just_left(online):
    rig = online
    rig.underway("5")
    rig.status(mode="following", drove=5.0)
    rig.event("intersection", hallway=1)
    assert sends(off_route(rig, 7, 10)) == []
    rig.status(mode="turning")
    rig.event("turn_start", hallway=1)
    assert sends(off_route(rig, 7, 10)) == []
    rig.status(mode="following", step=1)
    rig.event("turn_done", hallway=3)
    rig.status(mode="following", drove=5.0)
    assert sends(off_route(rig, 1, 10)) == []  # the filter still remembers hallway 1
    assert rig.mission.off_count == 0
    assert len(sends(off_route(rig, 4, 5))) == 1


def test_no_off_route_count_while_a_route_is_in_flight(online):
    rig = online
    rig.underway("5")
    rig.status(mode="following", drove=5.0)
    [first] = sends(off_route(rig, 4, 5))
    rig.wait(1.0)
    assert sends(off_route(rig, 7, 20)) == [] and rig.mission.off_count == 0


def test_off_route_event_replans_from_the_localisation(online):
    rig = online
    route = rig.underway("5")
    rig.predict(2, conf=0.5)  # too unsure for the service's own rule
    [again] = sends(rig.event("off_route", hallway=1, detail="localised in 2, step 0 expects 1"))
    assert again.mission == route.mission and hallways(again) == [2, 1, 3, 5] and rig.mission.replans == 1
    assert sends(rig.event("off_route", hallway=1)) == []  # the new route is still in flight


def test_closing_a_hallway_on_the_remaining_route_replans(online):
    rig = online
    route = rig.underway("5")  # 1, 3, 5
    _, effects = rig.request("close_hallway", robot="all", hallway=7)  # not on the route
    assert sends(effects) == [] and replies(effects)[0].detail == '{"closed": [7, 8], "replanned": [], "failed": []}'
    _, effects = rig.request("close_hallway", robot="all", hallway=2)  # the one it is in: it may leave it
    assert sends(effects) == [] and rig.store.closed_hallways() == {1, 2, 7, 8}
    for hid in (1, 8):
        assert replies(rig.request("open_hallway", robot="all", hallway=hid)[1])[0].ok
    assert rig.core.closed == set() and rig.store.closed_hallways() == set()

    _, effects = rig.request("close_hallway", robot="all", hallway=4)
    [again] = sends(effects)
    [reply] = replies(effects)
    assert reply.ok and reply.detail == '{"closed": [3, 4], "replanned": ["r1"], "failed": []}'
    assert again.mission == route.mission and hallways(again) == [1, 2, 8, 6, 5] and rig.mission.replans == 1
    assert rig.store.closed_hallways() == {3, 4}


# --- restart and reconnect ------------------------------------------------------------------------------
def test_restart_resumes_an_underway_mission_from_the_localisation(cfg, small_map, store):
    store.save_mission(stored("underway"), wait=True)
    rig = Rig(cfg, small_map, store)
    assert rig.mission.state == "underway" and rig.mission.need_dispatch
    assert sends(rig.tick()) == []  # the robot is not there yet
    rig.wait(1.0)
    rig.alive()
    rig.predict(3)
    rig.wait(0.05)
    rig.status(mode="idle", mission=None, hallway=3)   # an edge without it
    [again] = sends(rig.tick())
    assert again.mission == "r1-m1" and hallways(again) == [3, 5]
    rig.ack(again)
    assert rig.mission.state == "underway" and rig.mission.replans == 2  # a resume is not a replan


def test_restart_mid_turn_lets_the_edge_go_on_with_its_route_instead_of_replanning(cfg, small_map, store):
    """Mid-turn the hallway ahead is not the one the route leads to: a re-plan from it sent the robot
    the long way round (hallnav bench chaos --kill-on turn_start). The edge still runs the mission."""
    store.save_mission(stored("underway", step=0), wait=True)
    rig = Rig(cfg, small_map, store)
    rig.alive()
    rig.wait(0.1)
    rig.predict(7)                                               # what it sees ahead, mid-turn: not on the route
    rig.status(mode="stopped", mission="r1-m1", step=0)         # held by the link-loss policy, route kept
    [go_on] = sends(rig.tick())
    assert go_on.kind == "resume"
    rig.ack(go_on)
    assert rig.mission.state == "underway" and rig.mission.replans == 2 and hallways(rig.mission) == [1, 3, 5]


def test_restart_waits_for_a_status_before_deciding_not_for_the_first_prediction(cfg, small_map, store):
    """Predictions come first (10 Hz against 5): deciding on one re-planned from the hallway seen ahead."""
    store.save_mission(stored("underway", step=0), wait=True)
    rig = Rig(cfg, small_map, store)
    rig.alive()
    rig.wait(0.05)
    rig.predict(7)                                              # mid-turn: the hallway ahead, off the route
    assert sends(rig.tick()) == []                              # not yet: what does the edge say?
    rig.wait(0.1)
    rig.status(mode="stopped", mission="r1-m1", step=0, hallway=7)
    [go_on] = sends(rig.tick())
    assert go_on.kind == "resume"


def test_restart_mid_turn_does_not_take_the_hallway_ahead_for_off_route(cfg, small_map, store):
    """Killed just after the intersection event: after the restart, the predictions of the hallway straight
    ahead (7) must not count as off route (chaos run --kill-on intersection re-planned the long way)."""
    store.save_mission(stored("underway", step=0), wait=True)
    store.add_event(Event(robot="r1", t_ns=1, kind="intersection", mission="r1-m1", hallway=1, seq=5, boot=9))
    store.flush()
    rig = Rig(cfg, small_map, store)
    rig.alive()
    rig.wait(0.1)
    rig.status(mode="following", mission="r1-m1", step=0, hallway=1)
    rig.tick()
    effects = off_route(rig, 7, 10)
    assert sends(effects) == [] and rig.mission.replans == 2


def test_restart_replans_when_the_edge_will_not_go_on(cfg, small_map, store):
    store.save_mission(stored("underway", step=1), wait=True)
    rig = Rig(cfg, small_map, store)
    rig.alive()
    rig.wait(0.1)
    rig.predict(3)
    rig.status(mode="estop", mission="r1-m1", step=1)
    [go_on] = sends(rig.tick())
    effects = rig.ack(go_on, accepted=False, reason="e-stopped: send reset first")
    assert sends(effects) == [] and rig.mission.need_dispatch
    rig.wait(3.0)
    rig.status(mode="estop", mission="r1-m1", step=1)
    [route] = sends(rig.tick())
    assert route.kind == "route" and hallways(route) == [3, 5]


def test_restart_while_the_edge_drives_on_sends_nothing(cfg, small_map, store):
    store.save_mission(stored("underway", step=1), wait=True)
    rig = Rig(cfg, small_map, store)
    rig.alive()
    rig.wait(0.1)
    rig.status(mode="following", mission="r1-m1", step=1, hallway=3)
    assert sends(rig.tick()) == [] and rig.mission.state == "underway" and not rig.mission.need_dispatch


def test_restart_without_a_localisation_resends_the_remaining_steps(cfg, small_map, store):
    store.save_mission(stored("dispatched", step=1), wait=True)
    rig = Rig(cfg, small_map, store)
    rig.alive()
    rig.wait(cfg.resume_wait_s - 0.1)
    assert sends(rig.tick()) == []  # waiting for it to say where it is
    rig.wait(0.2)
    [again] = sends(rig.tick())
    assert hallways(again) == [3, 5] and rig.mission.step == 0


def test_restart_keeps_an_operator_pause_and_only_active_missions(cfg, small_map, store, tmp_path,
                                                                  small_map_path):
    store.save_mission(stored("paused", reason="paused by operator"), wait=True)
    rig = Rig(cfg, small_map, store)
    rig.alive()
    rig.predict(3)
    rig.wait(5.0)
    assert sends(rig.tick()) == [] and rig.mission.state == "paused"

    done = stored("arrived")
    done.robot = "r2"
    store.save_mission(done, wait=True)
    assert "r2" not in Missions(cfg, small_map, store, T0).robots
    only_r2 = make_cfg(tmp_path, small_map_path, robots=["r2"])
    assert "r1" not in Missions(only_r2, small_map, store, T0).robots


def test_restart_of_a_mission_paused_offline(cfg, small_map, store):
    store.save_mission(stored("paused", reason="robot offline"), wait=True)
    gone = Rig(cfg, small_map, store)
    gone.wait(OFFLINE_FAIL_S + 1.0)
    gone.tick()
    assert gone.mission.state == "failed"

    store.save_mission(stored("paused", reason="robot offline"), wait=True)
    back = Rig(cfg, small_map, store)
    back.alive()
    back.predict(3)
    back.wait(0.05)
    back.status(mode="idle", mission=None, hallway=3)   # an edge without it
    [again] = sends(back.tick())
    assert hallways(again) == [3, 5]
    back.ack(again)
    assert back.mission.state == "dispatched" and back.mission.reason == ""


def test_robot_back_online_is_dispatched_again_from_its_new_localisation(online):
    rig = online
    route = rig.underway("5")
    rig.alive(False)
    rig.wait(10.0)
    rig.alive(True)
    rig.wait(0.1)
    assert sends(rig.tick()) == []  # what it said before it went is no news
    rig.predict(3)
    rig.wait(0.05)
    rig.status(mode="idle", mission=None, hallway=3)   # an edge without it
    [again] = sends(rig.tick())
    assert again.mission == route.mission and hallways(again) == [3, 5]
    assert rig.mission.state == "paused"
    rig.ack(again)
    assert rig.mission.state == "dispatched" and not rig.mission.resume_on_alive
    rig.wait(OFFLINE_FAIL_S * 2)
    rig.tick()
    assert rig.mission.state == "dispatched"  # back: the offline clock stopped


def test_a_redispatch_the_edge_does_not_ack_is_retried(online):
    rig = online
    rig.underway("5")
    rig.alive(False)
    rig.alive(True)
    rig.predict(3)
    rig.wait(0.05)
    rig.status(mode="idle", mission=None, hallway=3)   # an edge without it
    [first] = sends(rig.tick())
    rig.wait(rig.cfg.dispatch_timeout_s + 2.1)
    assert sends(rig.tick()) == [] and rig.mission.state == "paused"
    rig.wait(RETRY_S - 0.5)
    assert sends(rig.tick()) == []
    rig.wait(0.6)
    [second] = sends(rig.tick())
    assert second.mission == first.mission and second.id != first.id


# --- telemetry -------------------------------------------------------------------------------------------
def test_a_state_change_is_published_on_the_next_tick(online):
    rig = online
    first = rig.tick()
    assert {e.kind for e in first if isinstance(e, Publish)} == {"pose", "mission", "safety", "health"}
    assert [e.value.robots[0].robot for e in first if isinstance(e, PublishFleet)] == ["r1"]
    rig.wait(0.01)
    assert rig.tick() == []  # nothing changed, nothing due
    rig.goto("5")
    rig.wait(0.01)
    [mission] = [e for e in rig.tick() if isinstance(e, Publish) and e.kind == "mission"]
    assert mission.robot == "r1" and mission.value.state == "dispatched" and mission.value.steps[0].hallway == 1
