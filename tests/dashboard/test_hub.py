"""The hub: latest value per topic, deltas since a browser's cursor, bad payloads refused (pure)."""

from __future__ import annotations

import json

import pytest

from hallnav.dashboard import hub as hub_mod
from hallnav.dashboard.hub import Hub, topic_of


def pose(robot: str, hallway: int, t: float = 1.0) -> bytes:
    return json.dumps({"v": 1, "robot": robot, "t": t, "hallway": hallway}).encode()


def test_topics_of_the_telemetry_keys():
    assert topic_of("hallnav/r1/telemetry/pose") == "r1/pose"
    assert topic_of("hallnav/fleet/telemetry") == "fleet"
    assert topic_of("hallnav/map") == "map"
    for bad in ("hallnav/r1/edge/status", "hallnav/r1/telemetry/weather", "other/r1/telemetry/pose",
                "hallnav/r*1/telemetry/pose"):
        with pytest.raises(ValueError):
            topic_of(bad)


def test_a_delta_holds_only_the_latest_value_of_each_changed_topic():
    hub = Hub(clock=lambda: 100.0)
    for hallway in (1, 2, 3):
        assert hub.put_payload("hallnav/r1/telemetry/pose", pose("r1", hallway))
    hub.put_payload("hallnav/r2/telemetry/pose", pose("r2", 7))
    seq, frame = hub.frame_since(0)
    value = json.loads(frame)
    assert value["type"] == "delta" and value["seq"] == seq == 4 and value["t"] == 100.0
    assert value["values"] == {"r1/pose": json.loads(pose("r1", 3)), "r2/pose": json.loads(pose("r2", 7))}

    hub.put_payload("hallnav/r2/telemetry/pose", pose("r2", 8))
    seq2, frame2 = hub.frame_since(seq)
    assert list(json.loads(frame2)["values"]) == ["r2/pose"]       # r1 did not change since
    assert hub.frame_since(seq2) == (seq2, None)                  # nothing new: no frame at all
    snapshot = json.loads(hub.frame_since(seq2, kind="snapshot")[1])
    assert snapshot["type"] == "snapshot" and snapshot["values"] == {}


def test_a_browser_far_behind_gets_each_topic_once_however_many_values_it_missed():
    hub = Hub()
    for i in range(10_000):
        hub.put_payload(f"hallnav/r{i % 50}/telemetry/pose", pose(f"r{i % 50}", 1 + i % 63))
    _, frame = hub.frame_since(0)
    values = json.loads(frame)["values"]
    assert len(values) == 50 == hub.topics()
    assert values["r49/pose"]["hallway"] == 1 + 9999 % 63


@pytest.mark.parametrize("key, payload, problem", [
    ("hallnav/r1/telemetry/pose", b"{not json", "JSONDecodeError"),
    ("hallnav/r1/telemetry/pose", b"[1, 2]", "ValueError"),
    ("hallnav/r1/telemetry/pose", pose("r2", 1), "ValueError"),              # another robot's value
    ("hallnav/r1/telemetry/pose", b"\xff\xfe", "JSONDecodeError"),                 # not UTF-8
    ("hallnav/r1/edge/status", pose("r1", 1), "ValueError"),                 # not a telemetry key
])
def test_bad_payloads_are_counted_and_change_nothing(key, payload, problem):
    hub = Hub()
    assert hub.put_payload(key, payload) is False
    assert hub.seq == 0 and hub.topics() == 0
    assert hub.stats.refused == 1 and hub.stats.by_problem == {problem: 1}
    assert hub.stats.last_problem


def test_oversized_payloads_and_too_many_topics_are_refused(monkeypatch):
    hub = Hub()
    big = json.dumps({"robot": "r1", "pad": "x" * hub_mod.MAX_PAYLOAD}).encode()
    assert not hub.put_payload("hallnav/r1/telemetry/pose", big)
    monkeypatch.setattr(hub_mod, "MAX_TOPICS", 3)
    for i in range(5):
        hub.put_payload(f"hallnav/r{i}/telemetry/pose", pose(f"r{i}", 1))
    assert hub.topics() == 3 and hub.stats.refused == 3
    assert hub.put_payload("hallnav/r0/telemetry/pose", pose("r0", 2))   # a known topic still updates


def test_robots_are_those_with_telemetry_or_in_the_fleet_line():
    hub = Hub()
    hub.put_payload("hallnav/r1/telemetry/health", json.dumps({"robot": "r1"}).encode())
    hub.put_payload("hallnav/fleet/telemetry", json.dumps({"robots": [{"robot": "r9"}, "junk"]}).encode())
    assert hub.robots() == {"r1", "r9"}
