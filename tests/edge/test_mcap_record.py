"""MCAP recordings of the edge: a 60-s sim run read back with the mcap library, rosbags and OpenCV;
a cut file; ``hallnav edge --record-mcap`` closed by SIGTERM."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from hallnav.shared import paths
from hallnav.shared.mcaplog import McapFileError, McapLog, read_mcap, summary
from tests.conftest import REPO
from tests.edge.test_process import ORACLE_CONFIG

SIM_SECONDS = 60.0


def record_sim_run(path, seconds: float = SIM_SECONDS) -> dict:
    """``seconds`` simulated seconds of the edge loop (oracle perception, lockstep) driving a route,
    recorded into ``path`` as ``hallnav edge --record-mcap`` does (the loop's recorder, the node's
    outbox tee)."""
    from hallnav.edge.build import make_parts
    from hallnav.edge.config import load_edge_config
    from hallnav.edge.loop import EdgeLoop, ListOutbox
    from hallnav.edge.mcap_record import McapRecorder
    from hallnav.shared.mapfile import load_map
    from hallnav.shared.messages import Command
    from hallnav.sim.evaluate import route_steps
    from hallnav.sim.simulation import make_sim

    cfg = load_edge_config(str(paths.shipped("deploy/config/edge.yaml")), {"perception": {"type": "sim_oracle"}})
    map_ = load_map(cfg.map)
    sim = make_sim(cfg, map_, start=(1, 0.1), seed=1, pedestrians=2)
    parts = make_parts(cfg, map_, sim=sim)
    rec = McapRecorder(path, map_, cfg.geometry.model(), cfg.robot)
    outbox = ListOutbox(keep_predictions=True)
    loop = EdgeLoop(cfg, map_, parts.camera, parts.source, parts.drive, rec.tee(outbox), lockstep=True,
                    model_hash=parts.model_hash, recorder=rec)
    loop.submit_command(Command(robot=cfg.robot, kind="route", id="m1", mission="m1",
                                steps=tuple(route_steps(map_, 1, 9, None)), map=map_.hash))
    frames, truth = 0, []
    while loop.sim_time < seconds:
        result = loop.step()
        frames += result.frame
        truth.append(sim.body.pose)
    loop.close()
    assert rec.close() == path and not path.with_name(path.name + ".part").exists()
    return {"path": path, "frames": frames, "outbox": outbox, "truth": truth, "robot": cfg.robot, "map": map_}


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    return record_sim_run(tmp_path_factory.mktemp("mcap") / "run.mcap")


def test_every_channel_is_there_with_the_runs_counts(sim_run):
    r, out = sim_run["robot"], sim_run["outbox"]
    s = summary(sim_run["path"])
    counts = {t: v["count"] for t, v in s["topics"].items()}
    frames = sim_run["frames"]
    assert frames >= SIM_SECONDS / 0.15 - 1
    assert counts == {
        f"/{r}/camera/image/compressed": frames, f"/{r}/prediction": len(out.predictions),
        f"/{r}/scan": len(out.predictions), f"/{r}/cmd_vel": frames, f"/{r}/sim/pose": frames,
        f"/{r}/pose": frames, "/tf": frames,
        f"/{r}/event": len(out.events), f"/{r}/status": len(out.statuses)}
    assert len(out.predictions) == frames and out.events and out.statuses
    assert s["topics"][f"/{r}/camera/image/compressed"]["schema"] == "sensor_msgs/msg/CompressedImage"
    assert s["topics"][f"/{r}/prediction"]["encoding"] == "json"
    meta = s["metadata"]["hallnav"]
    assert meta["robot"] == r and meta["map_hash"] == sim_run["map"].hash


def test_messages_decode_and_match_what_the_loop_sent(sim_run):
    r, out = sim_run["robot"], sim_run["outbox"]
    by_topic: dict[str, list] = {}
    for m in read_mcap(sim_run["path"]):
        by_topic.setdefault(m.topic, []).append(m)
    images = by_topic[f"/{r}/camera/image/compressed"]
    for m in images[:: max(1, len(images) // 20)]:   # a sample: every image decodes
        msg = m.value
        assert msg.format == "jpeg"
        bgr = cv2.imdecode(np.asarray(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
        assert bgr is not None and bgr.shape == (360, 640, 3)
    preds = [m.value for m in by_topic[f"/{r}/prediction"]]
    assert [p["seq"] for p in preds] == [p.seq for p in out.predictions]
    assert [p["t_capture_ns"] for p in preds] == [p.t_capture_ns for p in out.predictions]
    assert all(len(p["driveable"]) == 64 for p in preds)
    assert [m.value["kind"] for m in by_topic[f"/{r}/event"]] == [e.kind for e in out.events]
    scan = by_topic[f"/{r}/scan"][-1].value
    assert len(scan.ranges) == 64 and scan.angle_increment > 0 and scan.header.frame_id == f"{r}/base_link"
    odom = by_topic[f"/{r}/pose"][-1].value
    assert odom.header.frame_id == "odom" and (odom.pose.position.x, odom.pose.position.y) != (0.0, 0.0)
    poses = [m.value.pose.position for m in by_topic[f"/{r}/sim/pose"]]
    truth = sim_run["truth"]
    assert (poses[0].x, poses[0].y) != (poses[-1].x, poses[-1].y)   # it drove
    assert math.hypot(poses[-1].x - truth[-1][0], poses[-1].y - truth[-1][1]) < 1.0
    assert max(m.value.twist.linear.x for m in by_topic[f"/{r}/cmd_vel"]) > 0.2


def test_ros2_schemas_are_valid_message_definitions(sim_run):
    """What ROS 2 tooling needs: each CDR channel's schema parses as a ros2msg definition of its type."""
    from mcap.reader import make_reader
    from rosbags.typesys import get_types_from_msg

    with open(sim_run["path"], "rb") as f:
        s = make_reader(f).get_summary()
    ros = [sch for sch in s.schemas.values() if sch.encoding == "ros2msg"]
    assert {sch.name for sch in ros} >= {"sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/LaserScan",
                                        "geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/PoseStamped",
                                        "tf2_msgs/msg/TFMessage"}
    for sch in ros:
        main = sch.data.decode().split("\n" + "=" * 80 + "\n")[0]
        assert sch.name in get_types_from_msg(main, sch.name)
    assert all(c.message_encoding in ("cdr", "json") for c in s.channels.values())


def test_a_cut_file_is_refused_naming_it_and_readable_up_to_its_last_chunk(sim_run, tmp_path):
    data = sim_run["path"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(McapFileError, match=r"cut\.mcap: truncated"):
        list(read_mcap(cut))
    got = list(read_mcap(cut, partial=True))
    assert 0 < len(got) < sum(v["count"] for v in summary(sim_run["path"])["topics"].values())
    junk = tmp_path / "junk.mcap"
    junk.write_text("not an mcap")
    with pytest.raises(McapFileError, match=r"junk\.mcap: not an MCAP file"):
        list(read_mcap(junk))


def test_a_file_never_closed_is_readable_up_to_its_last_flushed_chunk(tmp_path):
    """What a SIGKILL leaves: FILE.part with the chunks finished so far, no summary."""
    log = McapLog(tmp_path / "x.mcap", flush_s=0.0)
    ch = log.json_channel("/t", "T", {"type": "object"})
    for i in range(10):
        log.write_json(ch, 1000 + i, {"i": i})
    part = tmp_path / "x.mcap.part"
    assert part.exists() and not (tmp_path / "x.mcap").exists()
    assert [m.value["i"] for m in read_mcap(part, partial=True)] == list(range(10))
    with pytest.raises(McapFileError, match="truncated"):
        list(read_mcap(part))
    log.close()
    assert (tmp_path / "x.mcap").exists() and not part.exists()


def test_record_mcap_process_closes_the_file_on_sigterm(tmp_path, zenoh_hub, default_map_path):
    _, port = zenoh_hub
    cfg = tmp_path / "edge.yaml"
    cfg.write_text(ORACLE_CONFIG.format(map=default_map_path, port=port).replace("lockstep: false", "lockstep: true"))
    out = tmp_path / "rec.mcap"
    part = tmp_path / "rec.mcap.part"
    proc = subprocess.Popen([sys.executable, "-m", "hallnav.cli", "edge", "--config", str(cfg), "--record-mcap",
                             str(out), "--quiet"], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 45
        while not (part.exists() and part.stat().st_size > 100_000):   # a chunk of frames is on disk
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, "the edge wrote no frames"
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
    assert out.exists() and not part.exists()
    counts = {t: v["count"] for t, v in summary(out)["topics"].items()}
    assert counts["/r1/camera/image/compressed"] > 0
    assert counts["/r1/camera/image/compressed"] == counts["/r1/prediction"] == counts["/r1/cmd_vel"] \
        == counts["/r1/pose"]
    assert counts["/r1/status"] > 0   # the node records what its outbox sends


def test_record_mcap_and_record_together_are_refused(tmp_path):
    done = subprocess.run([sys.executable, "-m", "hallnav.cli", "edge", "--record", str(tmp_path / "d"),
                           "--record-mcap", str(tmp_path / "f.mcap"), "--max-seconds", "1"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "choose one" in done.stderr.strip().splitlines()[-1]
