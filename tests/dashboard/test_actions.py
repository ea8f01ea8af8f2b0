"""Operator actions: what the page may ask, checked before anything reaches the network (pure)."""

from __future__ import annotations

import json

import pytest

from hallnav.dashboard.actions import (
    FLEET_ROBOT,
    MAX_BODY,
    Action,
    ActionError,
    edge_command,
    mission_request,
    parse_action,
    parse_json_body,
)
from hallnav.shared.mapfile import default_map_path, load_map
from hallnav.shared.messages import Command, MissionRequest

MAP = load_map(default_map_path()).to_dict()
ROBOTS = {"r1", "r2"}


@pytest.mark.parametrize("value, expected", [
    ({"action": "goto", "robot": "r1", "dest": "library"}, Action("goto", "r1", dest="library")),
    ({"action": "goto", "robot": "r1", "dest": "3"}, Action("goto", "r1", dest="3")),
    ({"action": "goto", "robot": "r1", "dest": 26}, Action("goto", "r1", dest="26")),
    ({"action": "estop", "robot": "r2"}, Action("estop", "r2")),
    ({"action": "reset", "robot": "r2"}, Action("reset", "r2")),
    ({"action": "close_hallway", "hallway": 25}, Action("close_hallway", FLEET_ROBOT, hallway=25)),
    ({"action": "open_hallway", "hallway": 30}, Action("open_hallway", FLEET_ROBOT, hallway=30)),
])
def test_good_actions(value, expected):
    assert parse_action(value, ROBOTS, MAP) == expected


@pytest.mark.parametrize("value, status, words", [
    ({"action": "teleport", "robot": "r1"}, 400, "unknown action 'teleport'"),
    ({"robot": "r1"}, 400, "unknown action None"),
    ({"action": "pause", "robot": "r7"}, 404, "unknown robot 'r7'"),
    ({"action": "pause", "robot": "r1/../r2"}, 400, "bad robot name"),
    ({"action": "pause", "robot": 5}, 400, "bad robot name"),
    ({"action": "pause", "robot": "r1", "dest": "lab"}, 400, "takes no dest"),
    ({"action": "pause", "robot": "r1", "speed": 9}, 400, "unknown field(s) speed"),
    ({"action": "goto", "robot": "r1"}, 400, "dest must be"),
    ({"action": "goto", "robot": "r1", "dest": "moon"}, 400, "unknown destination 'moon'"),
    ({"action": "goto", "robot": "r1", "dest": "44"}, 400, "hallway 44 is not in the map"),
    ({"action": "close_hallway", "hallway": 99}, 400, "1..63"),
    ({"action": "close_hallway", "hallway": 0}, 400, "1..63"),
    ({"action": "close_hallway", "hallway": True}, 400, "1..63"),
    ({"action": "close_hallway", "hallway": "25"}, 400, "1..63"),
    ({"action": "close_hallway", "hallway": 44}, 400, "hallway 44 is not in the map"),
])
def test_bad_actions_name_what_is_wrong(value, status, words):
    with pytest.raises(ActionError) as err:
        parse_action(value, ROBOTS, MAP)
    assert err.value.status == status and words in err.value.reason


def test_without_a_map_yet_destinations_go_to_the_service_to_judge():
    assert parse_action({"action": "goto", "robot": "r1", "dest": "anywhere"}, ROBOTS, None).dest == "anywhere"


@pytest.mark.parametrize("body, status", [
    (b"x" * (MAX_BODY + 1), 413), (b"{", 400), (b"[]", 400), (b"\xff", 400), (b'"goto"', 400)])
def test_bodies_that_are_not_a_small_json_object(body, status):
    with pytest.raises(ActionError) as err:
        parse_json_body(body)
    assert err.value.status == status


def test_requests_are_the_operator_clis_messages():
    request = mission_request(Action("goto", "r1", dest="library"), "dashboard:operator")
    assert MissionRequest.decode(request.pack()) == request
    assert (request.robot, request.op, request.dest, request.sender) == ("r1", "goto", "library", "dashboard:operator")
    hallway = mission_request(Action("close_hallway", FLEET_ROBOT, hallway=25), "dashboard:x")
    assert (hallway.robot, hallway.op, hallway.hallway) == ("all", "close_hallway", 25)
    command = edge_command("r1", "estop", "dashboard:operator")
    assert Command.unpack(command.pack()).kind == "estop" and command.id and command.t_ns > 0
    assert json.loads(MissionRequest.to_json(request))["op"] == "goto"
