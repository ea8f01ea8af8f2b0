"""``hallnav bench offboard``: its own setup must not be what it measures (issue #28)."""

from __future__ import annotations

import argparse
import json

import pytest

from hallnav.offboard.bench import _client_config, run_bench
from hallnav.shared.errors import CommandError
from hallnav.shared.session import SessionConfig


@pytest.mark.parametrize("robots,sessions,queue", [(1, 1, 2), (200, 200, 2), (200, 20, 16), (30, 10, 6), (7, 2, 8)])
def test_a_shared_session_gets_the_transmit_queue_of_the_robots_it_carries(tmp_path, robots, sessions, queue):
    path = _client_config(tmp_path, robots, sessions)
    assert json.loads(path.read_text())["transport"]["link"]["tx"]["queue"]["size"]["data"] == queue
    config = SessionConfig.loopback(7447, mode="client", config_file=str(path)).to_zenoh()   # zenoh takes it
    assert json.loads(config.get_json("transport/link/tx/queue/size/data")) == queue


def test_every_robot_is_served_and_nothing_is_lost_in_a_small_run(capsys):
    args = argparse.Namespace(robots=3, hz=20.0, sessions=1, seconds=1.0, map=None)
    assert run_bench(args) == 0
    out = capsys.readouterr().out
    assert "robots seen by the service  3 of 3" in out
    assert "drops                       0 (0.00 %), 0 of them lost in transit" in out
    assert "service CPU" in out and "p99" in out and " x " in out.splitlines()[0]   # the machine's CPU line


def test_more_robots_than_the_service_may_serve_is_refused():
    with pytest.raises(CommandError, match="at most 4096"):
        run_bench(argparse.Namespace(robots=5000, hz=20.0, sessions=0, seconds=1.0, map=None))
