"""The deployment end to end: every part a separate OS process, logins and access control on.

router (deploy/zenoh/router.json5) + offboard (deploy/config/offboard.yaml with
offboard.json5) + edge on the sim (deploy/config/edge.yaml with edge.json5),
then `hallnav goto` as the operator and a telemetry subscriber logged in as a
dashboard, each its own process. The subscriber must see the mission arrive.
Then SIGTERM to each service, and no process may be left behind.

The edge perceives with the simulator's ground truth here (perception type
sim_oracle): this test is about the deployment's wiring; the network's own
closed-loop navigation is tested in tests/edge.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from hallnav.deploy.procs import ProcessGroup, hallnav_argv, wait_listening
from hallnav.shared.localhost import free_port

REPO = Path(__file__).resolve().parents[2]
ZENOH = REPO / "deploy" / "zenoh"

SUBSCRIBER = r"""
import json, sys, time
from hallnav.shared import keys
from hallnav.shared.session import SessionConfig, open_session
cfg = SessionConfig(config_file=sys.argv[1], connect=[sys.argv[2]])
session = open_session(cfg)
seen = []
sub = session.declare_subscriber(keys.telemetry("r1", "mission"),
                                 lambda s: seen.append(json.loads(s.payload.to_bytes())))
deadline = time.time() + float(sys.argv[3])
try:
    while time.time() < deadline:
        if any(m.get("state") == "arrived" for m in list(seen)):
            last = [m for m in seen if m.get("state") == "arrived"][-1]
            print("ARRIVED", json.dumps(last), flush=True)
            sys.exit(0)
        time.sleep(0.2)
    print("STATES", [m.get("state") for m in seen][-20:], flush=True)
    sys.exit(1)
finally:
    session.close()
"""




def _configs(tmp: Path, endpoint: str) -> tuple[Path, Path]:
    offboard = yaml.safe_load((REPO / "deploy/config/offboard.yaml").read_text())
    offboard["offboard"].update(map=str(REPO / "deploy/maps/default.yaml"), db=str(tmp / "offboard.db"),
                                zenoh={"config_file": str(ZENOH / "offboard.json5"), "connect": [endpoint]})
    edge = yaml.safe_load((REPO / "deploy/config/edge.yaml").read_text())
    edge["edge"].update(map=str(REPO / "deploy/maps/default.yaml"), perception={"type": "sim_oracle"},
                        zenoh={"config_file": str(ZENOH / "edge.json5"), "connect": [endpoint]})
    edge["edge"]["sim"].update(pedestrians=0, start=[1, 0.4], lockstep=True)
    paths = tmp / "offboard.yaml", tmp / "edge.yaml"
    paths[0].write_text(yaml.safe_dump(offboard))
    paths[1].write_text(yaml.safe_dump(edge))
    return paths


def _descendants_alive(pids: list[int]) -> list[int]:
    alive = []
    for pid in pids:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        stat = Path(f"/proc/{pid}/stat")
        state = stat.read_text().split(")")[-1].split()[0] if stat.exists() else "X"
        if state not in ("Z", "X"):
            alive.append(pid)
    return alive


@pytest.mark.timeout(240)
def test_goto_arrives_through_authenticated_router_and_everything_stops(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    offboard_cfg, edge_cfg = _configs(tmp_path, endpoint)
    with ProcessGroup(tmp_path / "logs") as procs:
        router = procs.start("router", hallnav_argv("router", "--config", str(ZENOH / "router.json5"),
                                                    "--listen", endpoint))
        wait_listening(port, procs)   # readiness, not a fixed wait: the subscriber below needs the router
        offboard = procs.start("offboard", hallnav_argv("offboard", "--config", str(offboard_cfg)))
        edge = procs.start("edge", hallnav_argv("edge", "--config", str(edge_cfg), "--quiet"))
        subscriber = subprocess.Popen(
            [sys.executable, "-c", SUBSCRIBER, str(ZENOH / "dashboard.json5"), endpoint, "150"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        goto = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # until the offboard sees the robot and plans from its hallway
            procs.check_alive()
            goto = subprocess.run(hallnav_argv("goto", "r1", "library", "--zenoh-config", str(ZENOH / "operator.json5"),
                                               "--connect", endpoint, "--timeout", "5"),
                                  capture_output=True, text=True)
            if goto.returncode == 0:
                break
            time.sleep(1.0)
        assert goto is not None and goto.returncode == 0, (goto.stdout, goto.stderr,
                                                           offboard.log_tail(), edge.log_tail())
        out, _ = subscriber.communicate(timeout=170)
        assert subscriber.returncode == 0 and "ARRIVED" in out, (out, edge.log_tail(30), offboard.log_tail(30))
        arrived = json.loads(out.split("ARRIVED", 1)[1])
        assert arrived["dest"] == "library" and arrived["dest_hallway"] == 3

        pids = [c.popen.pid for c in procs.children]
        for child in (edge, offboard, router):  # the order systemd would stop them in
            os.kill(child.popen.pid, signal.SIGTERM)
            try:
                child.popen.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.kill(child.popen.pid, signal.SIGUSR1)  # its threads' stacks into its log
                time.sleep(1.0)
                pytest.fail(f"{child.name} still running 15 s after SIGTERM; its log ends:\n{child.log_tail(80)}")
        codes = {c.name: c.popen.returncode for c in procs.children}
        assert all(code in (0, -signal.SIGTERM) for code in codes.values()), (codes, edge.log_tail(),
                                                                              offboard.log_tail())
        assert _descendants_alive(pids) == []
