"""Guide mode on the real deployment: the announcements reach an independent Zenoh client, and mute works.

A router with the shipped logins and access control and a sim edge in guide mode (ground-truth
perception, the espeak-ng voice writing WAV files), each its own process. A dashboard login -- a
phone or a wearable would use one -- subscribes to hallnav/r1/guide/announce (JSON) and
hallnav/r1/edge/guide (msgpack) and reads them with nothing of the edge's; an operator sends the
route to the lab straight to the edge, then `hallnav mute r1` and `hallnav unmute r1` from the
command line. Muted, the lines still arrive, marked muted, and no WAV file is written for them.
Every wait is on a condition with a time-out.
"""

from __future__ import annotations

import json
import queue
import shutil
import subprocess
import time
from pathlib import Path

import msgpack
import pytest
import yaml

from hallnav.deploy.procs import ProcessGroup, hallnav_argv, wait_listening
from hallnav.shared import keys
from hallnav.shared.session import open_session, payload_bytes

from deploy_helpers import REPO, ZENOH_DIR, free_port, role_config

pytestmark = pytest.mark.skipif(shutil.which("espeak-ng") is None,
                                reason="espeak-ng not installed (Debian: apt-get install espeak-ng)")
LONG_S = 120.0   # a guided route at walking pace, sim in lockstep on a loaded 2-core machine


def _edge_config(tmp: Path, endpoint: str, wav: Path) -> Path:
    edge = yaml.safe_load((REPO / "deploy/config/edge.yaml").read_text())
    edge["edge"].update(map=str(REPO / "deploy/maps/default.yaml"), perception={"type": "sim_oracle"},
                        zenoh={"config_file": str(ZENOH_DIR / "edge.json5"), "connect": [endpoint]})
    edge["edge"]["sim"].update(pedestrians=2, furniture=4, start=[1, 0.3], lockstep=True, seed=3)
    edge["edge"]["guide"].update(enabled=True, voice="wav", wav_dir=str(wav))
    path = tmp / "edge.yaml"
    path.write_text(yaml.safe_dump(edge))
    return path


def _next(lines: queue.Queue, until, timeout: float = LONG_S) -> list[dict]:
    """Announcements as they come, up to and including the first for which ``until`` holds."""
    got, deadline = [], time.monotonic() + timeout
    while True:
        try:
            got.append(lines.get(timeout=max(0.01, deadline - time.monotonic())))
        except queue.Empty:
            raise AssertionError(f"waited {timeout:.0f} s; the announcements so far: "
                                 f"{[g['text'] for g in got]}") from None
        if until(got[-1]):
            return got


def _cli(endpoint: str, *argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(hallnav_argv(*argv, "r1", "--zenoh-config", str(ZENOH_DIR / "operator.json5"),
                                       "--connect", endpoint), capture_output=True, text=True, timeout=60)


@pytest.mark.timeout(300)
def test_a_phone_hears_the_guided_route_and_the_operator_mutes_the_voice(tmp_path):
    from hallnav.shared import messages as M
    from hallnav.shared.mapfile import load_map
    from hallnav.sim.evaluate import route_steps

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    wav = tmp_path / "voice"
    with ProcessGroup(tmp_path / "logs") as procs:
        procs.start("router", hallnav_argv("router", "--config", str(ZENOH_DIR / "router.json5"), "--listen", endpoint))
        wait_listening(port, procs)
        procs.start("edge", hallnav_argv("edge", "--config", str(_edge_config(tmp_path, endpoint, wav)), "--quiet"))
        phone = open_session(role_config("dashboard", endpoint))
        operator = open_session(role_config("operator", endpoint))
        lines: queue.Queue = queue.Queue()
        guides: queue.Queue = queue.Queue()
        try:
            phone.declare_subscriber(keys.announce("r1"), lambda s: lines.put(json.loads(payload_bytes(s))))
            phone.declare_subscriber(keys.guide("r1"), lambda s: guides.put(msgpack.unpackb(payload_bytes(s))))
            map_ = load_map(REPO / "deploy/maps/default.yaml")
            lab = map_.places["lab"]
            route = M.Command(robot="r1", kind="route", id="g1", mission="guided", map=map_.hash, sender="test",
                              steps=tuple(route_steps(map_, 1, lab.hallway, lab.at)))
            deadline, ack = time.monotonic() + LONG_S, None
            while ack is None and time.monotonic() < deadline:   # until the edge is up and answers
                procs.check_alive()
                for reply in operator.get(keys.cmd("r1"), payload=route.pack(), timeout=2.0):
                    if reply.ok is not None:
                        ack = M.Ack.unpack(payload_bytes(reply.ok))
            assert ack is not None and ack.accepted, ack

            before = _next(lines, lambda a: a["text"] == "going to the lab" or a["kind"] == "turn")
            assert all(a["v"] == M.SCHEMA_VERSION and not a["muted"] for a in before)
            step = guides.get(timeout=30)     # positional msgpack: [version, robot, seq, t, step_m, ahead, ...]
            assert step[1] == "r1" and step[4] == pytest.approx(0.4)

            muted = _cli(endpoint, "mute")
            assert muted.returncode == 0 and "voice muted" in muted.stdout, muted.stderr
            quiet = _next(lines, lambda a: a["muted"], timeout=60)[-1:]
            quiet += _next(lines, lambda a: True, timeout=60)
            assert all(a["muted"] for a in quiet)

            unmuted = _cli(endpoint, "unmute")
            assert unmuted.returncode == 0, unmuted.stderr
            after = _next(lines, lambda a: a["text"] == "arrived at the lab" and not a["muted"])

            heard = before + [a for a in after if not a["muted"]]
            files = {p.name for p in wav.glob("*.wav")}
            deadline = time.monotonic() + 30
            while not {f"{a['seq']:06d}-{a['kind']}.wav" for a in heard} <= files and time.monotonic() < deadline:
                time.sleep(0.2)   # the voice thread writes the last one after the line went out
                files = {p.name for p in wav.glob("*.wav")}
            assert {f"{a['seq']:06d}-{a['kind']}.wav" for a in heard} <= files
            assert not {f"{a['seq']:06d}-{a['kind']}.wav" for a in quiet} & files
            seqs = [a["seq"] for a in before + quiet + after]
            assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        finally:
            phone.close()
            operator.close()
