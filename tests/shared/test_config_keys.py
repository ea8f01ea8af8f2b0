"""Typed config loading and the key space."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from hallnav.shared import keys
from hallnav.shared.config import ConfigError, Registry, build, load_config
from hallnav.shared.session import SessionConfig


@dataclass
class Source:
    type: str = ""


SOURCES = Registry(Source)


@SOURCES.register("v4l2")
@dataclass
class V4l2(Source):
    device: str = "/dev/video0"


@SOURCES.register("file")
@dataclass
class File(Source):
    path: str = ""
    fps: float = 10.0

    def __post_init__(self):
        if self.fps <= 0:
            raise ValueError(f"fps must be > 0, got {self.fps}")


@dataclass
class Node:
    robot: str
    camera: Source = field(default_factory=V4l2)
    zenoh: SessionConfig = field(default_factory=SessionConfig)
    rate: float = 10.0
    tags: list[str] = field(default_factory=list)


def test_build_nested_and_typed():
    node = build(Node, {"robot": "r1", "camera": {"type": "file", "path": "a.mp4", "fps": 5},
                        "zenoh": {"mode": "client", "connect": ["tcp/127.0.0.1:7447"]}, "rate": 20})
    assert isinstance(node.camera, File) and node.camera.fps == 5.0 and node.rate == 20.0
    assert node.zenoh.mode == "client"


@pytest.mark.parametrize("data,message", [
    ({"robot": "r1", "camera": {"type": "usb"}}, "node.camera.type: unknown type 'usb' (expected one of: file, v4l2)"),
    ({"robot": "r1", "rate": "fast"}, "node.rate: expected a number, got 'fast'"),
    ({"robot": "r1", "camera": {"type": "file", "fps": -1}}, "node.camera.fps: must be > 0, got -1.0"),
    ({"robot": "r1", "colour": "red"}, "node.colour: unknown key"),
    ({}, "node.robot: missing"),
    ({"robot": "r1", "zenoh": {"mode": "mesh"}}, "node.zenoh.mode: expected one of peer, client, router"),
    ({"robot": "r1", "tags": "a"}, "node.tags: expected a list"),
])
def test_errors_name_the_key(data, message):
    with pytest.raises(ConfigError) as err:
        build(Node, data, "node")
    assert message in str(err.value)


def test_load_config_names_the_file(tmp_path):
    p = tmp_path / "edge.yaml"
    p.write_text("robot: r1\nrate: [1\n")
    with pytest.raises(ConfigError, match=r"edge.yaml:\d+: not valid YAML"):
        load_config(Node, p)
    p.write_text("robot: r1\nrate: x\n")
    with pytest.raises(ConfigError, match=r"edge.yaml: edge.rate: expected a number"):
        load_config(Node, p)


def test_keys():
    assert keys.prediction("r1") == "hallnav/r1/edge/prediction"
    assert keys.telemetry("r1", "pose") == "hallnav/r1/telemetry/pose"
    assert keys.robot_of(keys.cmd("bot-7")) == "bot-7"
    assert keys.telemetry_kind_of(keys.telemetry("r1", "health")) == "health"
    for bad in ("", "a/b", "*", "fleet", "x y", "a" * 64):
        with pytest.raises(ValueError, match="bad robot name"):
            keys.prediction(bad)
    with pytest.raises(ValueError, match="unknown telemetry kind"):
        keys.telemetry("r1", "weather")


def test_loopback_session_pair_exchanges_data(zenoh_hub, zenoh_client):
    """The session helper opens real, connected sessions (the fixture pair every test uses)."""
    import queue
    import time

    from hallnav.shared.session import declare_publisher, payload_bytes

    hub, _ = zenoh_hub
    got: queue.Queue = queue.Queue()
    sub = zenoh_client.declare_subscriber(keys.ANY_EVENT, lambda s: got.put(payload_bytes(s)))
    pub = declare_publisher(hub, keys.event("r1"), "event")
    deadline = time.time() + 5
    while time.time() < deadline:
        pub.put(b"ping")
        try:
            assert got.get(timeout=0.2) == b"ping"
            break
        except queue.Empty:
            continue
    else:
        pytest.fail("no sample crossed the loopback link")
    sub.undeclare()
