"""`hallnav edge` as a real process: SIGTERM stops the robot and closes the session; CLI errors; --record."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from hallnav.shared import keys
from hallnav.shared import messages as M
from hallnav.shared.session import payload_bytes
from tests.conftest import REPO

ORACLE_CONFIG = """\
edge:
  robot: r1
  map: {map}
  zenoh: {{mode: client, connect: [tcp/127.0.0.1:{port}]}}
  camera: {{type: sim}}
  perception: {{type: sim_oracle}}
  drive: {{type: sim}}
  sim: {{seed: 1, pedestrians: 0, lockstep: false, start: [1, 0.3]}}
  loop: {{rate_hz: 10}}
"""


def run_cli(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "hallnav.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


def test_help_is_the_manual():
    out = run_cli("edge", "--help")
    assert out.returncode == 0 and "hallnav edge --config" in out.stdout and "eval-routes" in out.stdout


@pytest.mark.parametrize("yaml_text, message", [
    ("edge:\n  camera: {type: usb}\n", "edge.camera.type: unknown type 'usb'"),
    ("edge:\n  map: /nonexistent/map.yaml\n", "cannot read map file"),
    ("edge:\n  perception: {type: network, model: /nonexistent.onnx}\n  camera: {type: synthetic}\n"
     "  drive: {type: zenoh}\n  zenoh: {mode: peer}\n", "model file not found"),
])
def test_bad_config_exits_2_with_one_line(tmp_path, yaml_text, message):
    path = tmp_path / "edge.yaml"
    path.write_text(yaml_text)
    out = run_cli("edge", "--config", str(path), "--max-seconds", "1")
    assert out.returncode == 2, out.stderr
    last = out.stderr.strip().splitlines()[-1]
    assert message in last and last.startswith("hallnav edge:")


def test_sigterm_stops_the_robot_and_closes_the_session(tmp_path, zenoh_hub, default_map_path):
    hub, port = zenoh_hub
    cfg = tmp_path / "edge.yaml"
    cfg.write_text(ORACLE_CONFIG.format(map=default_map_path, port=port))
    statuses = []
    sub = hub.declare_subscriber(keys.status("r1"), lambda s: statuses.append(M.EdgeStatus.unpack(payload_bytes(s))))
    proc = subprocess.Popen([sys.executable, "-m", "hallnav.cli", "edge", "--config", str(cfg), "--quiet"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 40
        while not statuses and time.monotonic() < deadline:
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.1)
        assert statuses, "no status from the edge process"
        alive = list(hub.liveliness().get(keys.edge_alive("r1"), timeout=2.0))
        assert alive
        teleop = M.Command(robot="r1", kind="teleop", id="t", teleop_v=0.3, deadman=True).pack()
        replies = list(hub.get(keys.cmd("r1"), payload=teleop, timeout=5.0))
        assert M.Ack.unpack(payload_bytes(replies[0].ok)).accepted
        time.sleep(0.3)
        n = len(statuses)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0, proc.stderr.read()
        assert len(statuses) > n and statuses[-1].v_cmd == 0.0 and statuses[-1].w_cmd == 0.0
        time.sleep(0.3)
        assert not list(hub.liveliness().get(keys.edge_alive("r1"), timeout=1.0))
    finally:
        sub.undeclare()
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()


def test_record_writes_a_dataset(tmp_path, zenoh_hub, default_map_path):
    from hallnav.shared.dataset_reader import read_dataset

    _, port = zenoh_hub
    cfg = tmp_path / "edge.yaml"
    cfg.write_text(ORACLE_CONFIG.format(map=default_map_path, port=port).replace("lockstep: false", "lockstep: true"))
    out_dir = tmp_path / "rec"
    out = run_cli("edge", "--config", str(cfg), "--record", str(out_dir), "--max-seconds", "3", "--quiet")
    assert out.returncode == 0, out.stderr
    ds = read_dataset(out_dir)
    assert len(ds) >= 5 and ds.manifest["source"] == "recorded" and ds.manifest["robot"] == "r1"
    first = ds.records[0]
    assert first["hallway"] == 1  # sim frames carry the simulator's labels
    assert first["prediction"]["hallway"] == 1 and set(first["command"]) == {"v", "w", "mode"}
    assert ds.load_image(0).shape == (360, 640, 3)
