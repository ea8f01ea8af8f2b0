"""The offboard config: the shipped file loads; bad values name the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from hallnav.offboard.config import load
from hallnav.shared.config import ConfigError

from offboard_peer import request, wait_alive

REPO = Path(__file__).resolve().parents[2]


def test_shipped_config_loads(monkeypatch):
    monkeypatch.chdir(REPO)  # its paths are relative to the repository root
    cfg = load(REPO / "deploy" / "config" / "offboard.yaml")
    assert cfg.robots == "any" and cfg.telemetry_hz == 2.0 and cfg.fleet_hz == 1.0
    assert cfg.db == "/var/lib/hallnav/offboard.db" and cfg.replan.persistence >= 1


@pytest.mark.parametrize("text, where", [
    ("offboard: {telemetry_hz: 0}", "offboard.telemetry_hz"),
    ("offboard: {robots: some}", "offboard.robots"),
    ("offboard: {robots: [r1, 'bad/name']}", "offboard.robots"),
    ("offboard: {replan: {confidence: 2}}", "offboard.replan.confidence"),
    ("offboard: {dispatch_timeout: 1}", "offboard.dispatch_timeout"),
    ("offboard: {zenoh: {mode: bridge}}", "offboard.zenoh.mode"),
])
def test_bad_values_name_the_key(tmp_path, text, where):
    path = tmp_path / "offboard.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=f"{where}"):
        load(path)


def test_robot_list_limits_the_fleet(make_service, make_robot, operator_session):
    service = make_service(robots=["r1"])
    make_robot("r1", hallway=1)
    make_robot("r2", hallway=1)
    wait_alive(service, "r1")
    assert request(operator_session, "r1", "goto", dest="office").ok
    assert request(operator_session, "r2", "goto", dest="office").code == "unknown_robot"
    assert "r2" not in service.robots
