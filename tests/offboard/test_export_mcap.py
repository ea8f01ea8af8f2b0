"""``hallnav offboard export-mcap``: the SQLite mission log as MCAP JSON channels with their times."""

from __future__ import annotations

import sqlite3
import subprocess
import sys

import pytest

from hallnav.offboard.store import MissionRow, Store
from hallnav.shared.mcaplog import read_mcap, summary
from hallnav.shared.messages import Event, RouteStep
from tests.conftest import REPO

T0 = 1_700_000_000.0   # the events' edge times (missions and commands get the time they are stored)


def hallnav(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hallnav.cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=60)


@pytest.fixture
def mission_log(tmp_path):
    """A log written by the service's own Store: two robots' missions, events, operator commands."""
    db = tmp_path / "offboard.db"
    store = Store(db)
    steps = (RouteStep(1, "left"), RouteStep(17, "none", 0.5))
    store.save_mission(MissionRow("m1", "r1", "library", 17, 0.5, "arrived", steps, 1, 0, "", T0, T0 + 30),
                       wait=True)
    store.save_mission(MissionRow("m2", "r2", "3", 3, None, "failed", steps[:1], 0, 1, "no route", T0 + 5, T0 + 9),
                       wait=True)
    for i, (robot, kind) in enumerate([("r1", "mission_started"), ("r2", "mission_started"), ("r1", "intersection"),
                                       ("r1", "arrived")]):
        store.add_event(Event(robot=robot, t_ns=int((T0 + 1 + i) * 1e9), kind=kind, detail=f"d{i}", mission="m1",
                              hallway=1, seq=i + 1, boot=7))
    store.add_command("r1", "goto", {"dest": "library"}, "operator", "ok", "")
    store.add_command("r2", "goto", {"dest": "3"}, "operator", "no_route", "hallway 3 closed")
    assert store.flush()
    store.close()
    return db


def test_export_writes_missions_events_and_commands_with_their_times(mission_log, tmp_path):
    out = tmp_path / "log.mcap"
    done = hallnav("offboard", "export-mcap", "--db", str(mission_log), "-o", str(out))
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"{out}: ")
    topics = summary(out)["topics"]
    assert {t: v["count"] for t, v in topics.items()} == {
        "/offboard/missions": 2, "/offboard/commands": 2, "/r1/event": 3, "/r2/event": 1}
    assert {v["schema"] for v in topics.values()} == {"hallnav.Mission", "hallnav.OperatorCommand", "hallnav.Event"}
    assert all(v["encoding"] == "json" for v in topics.values())
    msgs = list(read_mcap(out))
    missions = [m for m in msgs if m.topic == "/offboard/missions"]
    with sqlite3.connect(mission_log) as conn:
        stored = conn.execute("SELECT id, updated FROM missions ORDER BY updated").fetchall()
        command_times = [t for (t,) in conn.execute("SELECT t FROM commands ORDER BY n")]
    assert [(m.value["id"], m.log_time_ns) for m in missions] == [(i, round(u * 1e9)) for i, u in stored]
    assert [m.value["id"] for m in missions] == ["m1", "m2"]
    assert missions[0].value["steps"] == [{"hallway": 1, "turn": "left", "stop_at": None},
                                          {"hallway": 17, "turn": "none", "stop_at": 0.5}]
    r1 = [m for m in msgs if m.topic == "/r1/event"]
    assert [m.value["kind"] for m in r1] == ["mission_started", "intersection", "arrived"]
    assert [m.log_time_ns for m in r1] == [m.value["t_ns"] for m in r1]
    commands = [m.value for m in msgs if m.topic == "/offboard/commands"]
    assert [(c["robot"], c["code"], c["args"]) for c in commands] == [("r1", "ok", {"dest": "library"}),
                                                                    ("r2", "no_route", {"dest": "3"})]
    assert [m.log_time_ns for m in msgs if m.topic == "/offboard/commands"] == [round(t * 1e9) for t in command_times]


def test_robot_and_time_filters(mission_log, tmp_path):
    from hallnav.offboard.export import export_mcap

    counts = export_mcap(mission_log, tmp_path / "r2.mcap", robot="r2")
    assert counts == {"/offboard/missions": 1, "/offboard/commands": 1, "/r2/event": 1}
    counts = export_mcap(mission_log, tmp_path / "events.mcap", since=T0 + 2.5, until=T0 + 10)
    assert counts == {"/offboard/missions": 0, "/offboard/commands": 0, "/r1/event": 2}   # stored later


def test_bad_databases_get_one_line_naming_them(tmp_path):
    junk = tmp_path / "junk.db"
    junk.write_text("not sqlite at all, just text that is long enough to have a header" * 10)
    other = tmp_path / "other.db"
    sqlite3.connect(other).execute("CREATE TABLE t (x)").connection.commit()
    for db, why in [(junk, "not a SQLite mission log"), (other, "not a hallnav mission log (no table 'missions')"),
                    (tmp_path / "none.db", "no such mission log")]:
        out = tmp_path / "o.mcap"
        done = hallnav("offboard", "export-mcap", "--db", str(db), "-o", str(out))
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1, done.stderr
        assert lines[0].startswith(f"hallnav offboard: {db}: {why}")
        assert not out.exists() and not (tmp_path / "o.mcap.part").exists()
