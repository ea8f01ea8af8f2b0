"""A SIGKILLed mission service, restarted, resumes its missions from SQLite and lost no event."""

from __future__ import annotations

import signal
import sqlite3

from offboard_peer import request, start_service_process, telemetry, wait_until, write_config


def _service_up(session, robot):
    health = telemetry(session, robot, "health")
    return health is not None and health["edge_alive"] and health["predictions"] > 0


def test_sigkill_and_restart_resumes_the_mission(zenoh_hub, make_robot, operator_session, small_map_path, tmp_path):
    _, port = zenoh_hub
    config = write_config(tmp_path, small_map_path, port)
    robot = make_robot("r1", hallway=1)
    proc = start_service_process(config)
    try:
        wait_until(lambda: _service_up(operator_session, "r1"), 15.0, "service up")
        reply = request(operator_session, "r1", "goto", dest="5")
        assert reply.ok, reply
        robot.wait_command("route")
        wait_until(lambda: telemetry(operator_session, "r1", "mission")["state"] == "underway", 3.0, "underway")
        robot.hallway, robot.route_step = 3, 1
        robot.event("turn_done", hallway=3)
        for _ in range(200):
            robot.event("intersection", hallway=3, detail="p=0.9")
        wait_until(lambda: telemetry(operator_session, "r1", "health")["events"] == 201, 5.0, "201 events handled")
        proc.send_signal(signal.SIGKILL)
        proc.wait(5.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

    db = sqlite3.connect(tmp_path / "offboard.db")
    assert db.execute("SELECT COUNT(*) FROM events WHERE robot = 'r1'").fetchone() == (201,)
    state, steps = db.execute("SELECT state, steps FROM missions WHERE id = ?", (reply.mission,)).fetchone()
    assert state == "underway"
    db.close()

    proc = start_service_process(config)
    try:
        # Back: the robot still drives the mission (its status says so), so the service takes it up where
        # the robot is -- step 1 -- and sends nothing: a new route planned mid-turn could send it round.
        wait_until(lambda: (telemetry(operator_session, "r1", "mission") or {}).get("step") == 1, 15.0,
                   "the mission taken up at the robot's step")
        mission = telemetry(operator_session, "r1", "mission")
        assert mission["id"] == reply.mission and mission["state"] == "underway" and mission["dest"] == "5"
        assert len(robot.commands_of("route")) == 1
        robot.hallway, robot.route_step = 5, 1
        robot.event("arrived", hallway=5)
        wait_until(lambda: telemetry(operator_session, "r1", "mission")["state"] == "arrived", 3.0, "arrived")
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10.0) == 0  # a clean stop on SIGTERM
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    db = sqlite3.connect(tmp_path / "offboard.db")
    assert db.execute("SELECT state FROM missions WHERE id = ?", (reply.mission,)).fetchone() == ("arrived",)
    assert db.execute("SELECT COUNT(*) FROM events WHERE robot = 'r1'").fetchone() == (202,)
