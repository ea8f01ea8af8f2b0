"""Edge events are not lost while the mission service is down: the edge sends them again on request.

Real EdgeNode (synthetic camera, scripted perception) and real MissionService on a
loopback hub: events the edge publishes with no service up, or while one is
away, reach the SQLite log when it comes (back), each stored once.
"""

from __future__ import annotations

import signal
import sqlite3
import threading

import pytest

from hallnav.edge.node import EdgeNode
from hallnav.offboard.store import Store
from hallnav.shared import messages as M
from tests.edge.scripted import ScriptedPerception, scripted_config, scripted_factory

from offboard_peer import start_service_process, wait_until, write_config


@pytest.fixture
def edge(zenoh_hub, small_map):
    _, port = zenoh_hub
    node = EdgeNode(scripted_config(port), small_map, lockstep=False,
                    parts_factory=scripted_factory(ScriptedPerception()))
    node.open()
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    yield node
    node.stop_event.set()
    thread.join(5.0)
    node.close()


def _estop_and_reset(node: EdgeNode) -> None:
    loop = node._opened_loop()
    for kind in ("estop", "reset"):
        loop.submit_command(M.Command(robot="r1", kind=kind, id=f"t-{kind}-{len(loop.recent_events)}"))


def _stored(db) -> list[tuple]:
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as conn:
        return conn.execute("SELECT boot, seq, kind FROM events WHERE robot = 'r1' ORDER BY seq").fetchall()


def test_events_sent_with_no_service_up_are_stored_once_it_comes(edge, make_service, tmp_path):
    _estop_and_reset(edge)
    wait_until(lambda: len(edge._opened_loop().recent_events) >= 2, 5.0, "the edge's events")
    sent = [(e.boot, e.seq, e.kind) for e in edge._opened_loop().recent_events]
    assert all(boot and seq for boot, seq, _ in sent)
    service = make_service()
    wait_until(lambda: service.store.flush() and len(_stored(service.store.path)) >= len(sent), 20.0,
               "the missed events in the log")
    assert _stored(service.store.path)[: len(sent)] == sent


def test_a_killed_service_restarted_fetches_what_it_missed_and_stores_nothing_twice(edge, zenoh_hub, small_map_path,
                                                                                 tmp_path):
    _, port = zenoh_hub
    config = write_config(tmp_path, small_map_path, port)
    db = tmp_path / "offboard.db"
    proc = start_service_process(config)
    try:
        wait_until(lambda: db.is_file() and edge._opened_loop().safety.link.alive, 20.0, "the service up")
        _estop_and_reset(edge)
        wait_until(lambda: len(_stored(db)) >= 2, 10.0, "live events in the log")
        proc.send_signal(signal.SIGKILL)                 # the service dies ...
        proc.wait(5.0)
        _estop_and_reset(edge)                           # ... the edge goes on
        wait_until(lambda: len(edge._opened_loop().recent_events) >= 4, 5.0, "more events")
        proc = start_service_process(config)             # restarted, as systemd would, on the same log

        def sent() -> list[tuple]:                       # all the edge sent, link_lost/_restored included
            return [(e.boot, e.seq, e.kind) for e in list(edge._opened_loop().recent_events)]

        wait_until(lambda: "link_restored" in {kind for *_, kind in sent()}, 20.0, "the edge to see it back")
        wait_until(lambda: _stored(db) == sent(), 20.0, "every event of the edge in the log, once")
        assert {"estop", "link_lost", "link_restored"} <= {kind for *_, kind in _stored(db)}
    finally:
        proc.kill()
        proc.wait()


def test_the_store_keeps_an_event_sent_twice_once(tmp_path):
    forwarded = []
    store = Store(tmp_path / "log.db", forward=forwarded.append)
    event = M.Event(robot="r1", t_ns=1, kind="estop", seq=3, boot=77)
    store.add_event(event)
    store.add_event(event)
    store.add_event(M.Event(robot="r1", t_ns=2, kind="estop", seq=3, boot=78))   # another run of the edge
    store.flush()
    assert store.query("SELECT boot, seq FROM events") == [(77, 3), (78, 3)]
    assert len(forwarded) == 2 and store.last_event("r1") == (78, 3)
    store.close()
