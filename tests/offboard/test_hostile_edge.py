"""Valid-looking input from an edge must not silence a robot's telemetry (issue findings 1 and 3).

Driven as values through the pure mission core, as tests/offboard/test_mission_machine.py does.
"""

from __future__ import annotations

import pytest

from hallnav.offboard.effects import Publish, PublishFleet
from hallnav.offboard.store import Store
from hallnav.shared.messages import INT64_MAX, TEXT_MAX, Prediction

from mission_rig import Rig, make_cfg


@pytest.fixture
def rig(tmp_path, small_map_path, small_map):
    store = Store(make_cfg(tmp_path, small_map_path).db)
    yield Rig(make_cfg(tmp_path, small_map_path), small_map, store)
    store.close()


def published(effects) -> set[str]:
    return {e.kind for e in effects if isinstance(e, Publish)}


@pytest.mark.parametrize("kind", ["estop", "collision", "paused"])
def test_the_longest_event_detail_keeps_mission_and_health_telemetry_flowing(rig, kind):
    rig.online(hallway=1)
    rig.underway()
    rig.wait(0.1)
    rig.event(kind, detail="x" * TEXT_MAX)
    assert len(rig.mission.reason) <= TEXT_MAX
    rig.wait(1.0)
    kinds = published(rig.tick())
    assert {"mission", "health", "pose", "safety"} <= kinds
    rig.store.flush()


def test_a_sequence_number_at_the_top_of_int64_does_not_overflow_health(rig):
    rig.online(hallway=1)
    for seq in (INT64_MAX, 5, INT64_MAX, 6):
        p = Prediction(robot="r1", seq=seq, t_capture_ns=int(rig.now.wall * 1e9), hallway=1, hallway_conf=0.9,
                       hallway_filtered=1, driveable=bytes(64), intersection=0.1, goal=(0.5, 0.4), infer_ms=20.0,
                       model="m0", map=rig.map.hash)
        rig.core.on_prediction("r1", p, rig.now)
    rig.wait(1.0)
    assert "health" in published(rig.tick())
    assert 0 <= rig.robot.seq_gaps <= INT64_MAX
    rig.wait(1.0)
    assert "health" in published(rig.tick())        # and still, a second later


def test_one_edge_login_cannot_create_unlimited_robots_and_silent_ones_are_forgotten(tmp_path, small_map_path,
                                                                                     small_map):
    cfg = make_cfg(tmp_path, small_map_path, max_robots=5, forget_after_s=30.0)
    store = Store(cfg.db)
    try:
        rig = Rig(cfg, small_map, store)
        rig.online(hallway=1)                                  # r1, the real robot
        for k in range(500):
            status = rig.core.robots["r1"].status.replace(robot=f"fake{k}")
            rig.core.on_status(f"fake{k}", status, rig.now)
        assert len(rig.core.robots) == 5 and rig.core.robots_refused == 496
        rig.core.on_bad("fake0", "prediction", "not msgpack")   # a known robot's bad payloads...
        rig.core.on_bad("fake0", "event", "not msgpack")
        rig.core.on_bad("nobody", "status", "not msgpack")      # ...and one of a robot never admitted
        rig.wait(1.0)
        fleet = [e.value for e in rig.tick() if isinstance(e, PublishFleet)][0]
        assert len(fleet.robots) == 5 and fleet.robots_refused == 496
        for _ in range(40):                                    # r1 keeps talking; the fakes are silent
            rig.wait(1.0)
            rig.status(mode="idle", mission=None)
            rig.tick()
        assert list(rig.core.robots) == ["r1"]
        assert rig.core.unattributed_errors == 3               # forgotten, its bad payloads still counted
        rig.core.on_status("fake9", status.replace(robot="fake9"), rig.now)   # room again
        assert "fake9" in rig.core.robots
    finally:
        store.close()
