"""The operator CLI as real subprocesses: exit codes, estop without the offboard, status/watch."""

from __future__ import annotations

import json

from hallnav.offboard import operator
from hallnav.shared.localhost import free_port

from offboard_peer import hallnav, wait_alive, wait_until


def cli(port, *args, timeout="3"):
    return hallnav(*args, "--connect", f"tcp/127.0.0.1:{port}", "--timeout", timeout)


def test_exit_codes(zenoh_hub, service, make_robot):
    _, port = zenoh_hub
    robot = make_robot("r1", hallway=1)
    wait_alive(service, "r1")

    ok = cli(port, "goto", "r1", "office")
    assert ok.returncode == 0, ok.stderr
    assert "dispatched" in ok.stdout and "1 left -> 3" in ok.stdout
    assert robot.wait_command("route").steps[-1].stop_at == 0.5

    unknown = cli(port, "goto", "r1", "nowhere")
    assert unknown.returncode == operator.EXIT_UNKNOWN_DESTINATION, unknown.stderr
    assert "unknown destination" in unknown.stderr and "nowhere" in unknown.stderr
    assert len(unknown.stderr.strip().splitlines()) == 1

    never_seen = cli(port, "goto", "r9", "office")     # not "offline": it never was online
    assert never_seen.returncode == operator.EXIT_UNKNOWN_ROBOT, never_seen.stderr
    assert "never been seen" in never_seen.stderr

    assert cli(port, "close-hallway", "4").returncode == 0  # closes 3 and 4: office is on 3
    no_route = cli(port, "goto", "r1", "office")
    assert no_route.returncode == operator.EXIT_NO_ROUTE, no_route.stderr
    assert cli(port, "open-hallway", "3").returncode == 0

    robot.refuse["route"] = "map mismatch"
    refused = cli(port, "goto", "r1", "office")
    assert refused.returncode == operator.EXIT_REFUSED and "map mismatch" in refused.stderr

    robot.silent = True
    timed_out = cli(port, "goto", "r1", "office")
    assert timed_out.returncode == operator.EXIT_TIMEOUT, timed_out.stderr

    unknown_robot = cli(port, "status", "r9")
    assert unknown_robot.returncode == operator.EXIT_UNKNOWN_ROBOT, unknown_robot.stderr

    usage = cli(port, "goto", "r1")
    assert usage.returncode == 2


def test_offboard_unreachable(zenoh_hub):
    _, port = zenoh_hub  # a hub, but no mission service
    result = cli(port, "goto", "r1", "office", timeout="1")
    assert result.returncode == operator.EXIT_OFFBOARD_UNREACHABLE, result.stderr
    assert "offboard unreachable" in result.stderr
    nothing = cli(free_port(), "status", timeout="1")  # no router at all: the client cannot open
    assert nothing.returncode == operator.EXIT_OFFBOARD_UNREACHABLE, nothing.stderr


def test_estop_reaches_the_edge_with_the_offboard_down(zenoh_hub, make_robot):
    _, port = zenoh_hub
    robot = make_robot("r1", hallway=1)
    result = cli(port, "estop", "r1", timeout="2")
    assert result.returncode == 0, result.stderr
    assert robot.wait_command("estop", timeout=1.0).sender == "cli"
    assert "mission service" in result.stderr  # noted, not fatal

    robot.refuse["estop"] = "already latched"
    refused = cli(port, "estop", "r1", timeout="2")
    assert refused.returncode == operator.EXIT_REFUSED

    gone = cli(port, "estop", "r7", timeout="1")
    assert gone.returncode == operator.EXIT_ROBOT_OFFLINE, gone.stderr


def test_reset_reaches_the_edge_with_the_offboard_down(zenoh_hub, make_robot):
    """A latched e-stop can be cleared while the mission service is down, as estop can be sent."""
    _, port = zenoh_hub
    robot = make_robot("r1", hallway=1)
    result = cli(port, "reset", "r1", timeout="2")
    assert result.returncode == 0, result.stderr
    assert robot.wait_command("reset", timeout=1.0).sender == "cli"
    assert "straight to the edge" in result.stderr
    robot.refuse["reset"] = "not e-stopped"
    assert cli(port, "reset", "r1", timeout="2").returncode == operator.EXIT_REFUSED


def test_estop_with_the_service_fails_the_mission(zenoh_hub, service, make_robot):
    _, port = zenoh_hub
    robot = make_robot("r1", hallway=1)
    wait_alive(service, "r1")
    assert cli(port, "goto", "r1", "5").returncode == 0
    result = cli(port, "estop", "r1")
    assert result.returncode == 0, result.stderr
    wait_until(lambda: len(robot.commands_of("estop")) == 2, 3.0, "estop from the CLI and the service")
    assert service.robots["r1"].mission.state == "failed"
    assert cli(port, "reset", "r1").returncode == 0
    robot.wait_command("reset")


def test_status_and_watch(zenoh_hub, service, make_robot):
    _, port = zenoh_hub
    make_robot("r1", hallway=1)
    wait_alive(service, "r1")
    status = cli(port, "status", "r1")
    assert status.returncode == 0, status.stderr
    assert status.stdout.startswith("r1") and "alive" in status.stdout and "hallway  1" in status.stdout
    as_json = cli(port, "status", "--json")
    kinds = {json.loads(line)["kind"] for line in as_json.stdout.splitlines()}
    assert kinds == {"pose", "mission", "safety", "health"}
    watch = cli(port, "watch", "r1", "--count", "3")
    assert watch.returncode == 0, watch.stderr
    lines = [json.loads(line) for line in watch.stdout.splitlines()]
    assert len(lines) == 3 and all(line["key"].startswith("hallnav/r1/telemetry/") for line in lines)
    once = cli(port, "watch", "--once")
    assert once.returncode == 0 and once.stdout.startswith("r1")
