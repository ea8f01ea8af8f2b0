"""`hallnav bench chaos` as CI runs it: each scenario short, as its own process, judged from its JSON.

The short runs kill the offboard twice during a mission, the router once, and
stall the camera three times; together they take about 2.5 minutes on a
2-core machine. The full 20-kill run is marked slow (docs/chaos.md has its
figures).
"""

from __future__ import annotations

import json
import subprocess

import pytest

from hallnav.deploy.procs import hallnav_argv


def _event(seq: int, boot: int = 7, t_ns: int | None = None, kind: str = "intersection"):
    from hallnav.shared.messages import Event

    return Event(robot="r1", t_ns=1_000 + seq if t_ns is None else t_ns, kind=kind, seq=seq, boot=boot)


def test_events_match_by_boot_and_seq_and_gaps_count_what_nobody_stored():
    from hallnav.deploy.chaos_checks import compare_events

    published = [_event(1), _event(2), _event(4)]   # 3 never reached this subscriber
    stored = [(7, 1, 1001, "intersection"), (7, 2, 1002, "intersection"), (7, 2, 1002, "intersection")]
    got = compare_events(published, stored, db_has_boot=True)
    assert got["matched_by"] == "(boot, seq)"
    assert (got["missing"], got["duplicated"], got["gaps"]) == (1, 1, 2)   # 4 missing; 3 and 4 never stored
    assert got["missing_kinds"] == {"intersection": 1}


def test_events_without_numbers_match_by_time_and_kind():
    from hallnav.deploy.chaos_checks import compare_events

    published = [_event(0, boot=0, t_ns=5, kind="arrived"), _event(0, boot=0, t_ns=6, kind="fault")]
    got = compare_events(published, [(0, 0, 5, "arrived"), (0, 0, 6, "link_lost")], db_has_boot=False)
    assert got["matched_by"] == "(t_ns, kind)"
    assert (got["missing"], got["unexpected"], got["gaps"]) == (1, 1, 0)


def _chaos(tmp_path, *args: str, timeout: float) -> tuple[subprocess.CompletedProcess, dict]:
    report = tmp_path / "chaos.json"
    run = subprocess.run(hallnav_argv("bench", "chaos", "--logs", str(tmp_path / "work"), "--json", str(report),
                                      *args), capture_output=True, text=True, timeout=timeout)
    assert report.exists(), (run.returncode, run.stdout[-3000:], run.stderr[-3000:])
    return run, json.loads(report.read_text())


def _failed(run: subprocess.CompletedProcess, data: dict) -> str:
    bad = [c for c in data["checks"] if not c["ok"]]
    return "\n".join(f"{c['name']}: {c['figures']}" for c in bad) + "\n" + run.stdout[-4000:]


@pytest.mark.timeout(200)
def test_offboard_killed_twice_mid_mission_resumes_arrives_and_logs_every_event(tmp_path):
    run, data = _chaos(tmp_path, "--scenario", "offboard", "--kills", "2", "--kills-per-mission", "2",
                       "--kill-after", "2", "5", "--max-route", "30", "--mission-timeout", "150", timeout=190)
    assert run.returncode == 0 and data["ok"], _failed(run, data)
    offboard = data["scenarios"]["offboard"]
    assert len(offboard["kills"]) == 2 and all(k["resume_s"] is not None and k["held"] for k in offboard["kills"])
    assert offboard["missions"] and all(m["state"] == "arrived" for m in offboard["missions"])
    events = offboard["events"]
    assert events["published"] > 0 and events["missing"] == 0 and events["duplicated"] == 0
    assert sum(code == -9 for code in offboard["exit_codes"].values()) == 2   # the two it killed, nothing else


@pytest.mark.timeout(200)
def test_router_killed_mid_mission_edge_holds_then_mission_arrives(tmp_path):
    run, data = _chaos(tmp_path, "--scenario", "router", "--outage", "3", "--kill-after", "2", "4",
                       "--max-route", "30", "--mission-timeout", "150", timeout=190)
    assert run.returncode == 0 and data["ok"], _failed(run, data)
    router = data["scenarios"]["router"]
    assert router["state"] == "arrived" and router["odometry_gain_m"] < 1.5
    assert router["driving_after_s"] is not None


@pytest.mark.timeout(120)
def test_camera_stall_stops_within_three_missing_frames(tmp_path):
    run, data = _chaos(tmp_path, "--scenario", "camera", "--stalls", "3", timeout=110)
    assert run.returncode == 0 and data["ok"], _failed(run, data)
    runs = data["scenarios"]["camera"]["runs"]
    assert len(runs) == 3 and all(r["missed_frames_at_stop"] <= 3 and r["recovered"] for r in runs)


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_offboard_killed_twenty_times(tmp_path):
    run, data = _chaos(tmp_path, "--scenario", "offboard", "--kills", "20", timeout=1790)
    assert run.returncode == 0 and data["ok"], _failed(run, data)
    assert len(data["scenarios"]["offboard"]["kills"]) == 20
