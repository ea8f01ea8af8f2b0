"""The dashboard in a real browser, on the real deployment: router, offboard, a sim edge, the dashboard.

Every service is its own process with the shipped logins and access control
(as tests/deploy/test_end_to_end.py starts them); the page runs in headless
Debian chromium driven by Playwright. A read-only page shows robot r1 and is
refused when it tries to act; an operator logs in on the page, clicks the
library, the mission arrives while the robot moves on the map, and an e-stop
from the page latches on the edge (its own status says mode estop) until a
reset from the page. Screenshots go to $HALLNAV_ARTEFACTS (or the test's tmp
folder). Every wait is on a condition, with a time-out, never a fixed sleep.
"""

from __future__ import annotations

import os
import queue
import signal
import sys
from pathlib import Path

import pytest
import yaml

from hallnav.deploy.procs import ProcessGroup, hallnav_argv, wait_listening

from deploy_helpers import REPO, ZENOH_DIR, free_port, role_config

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run"]
pytestmark = pytest.mark.skipif(not CHROMIUM.exists(), reason=f"{CHROMIUM} not installed "
                                "(Debian: apt-get install chromium): the browser test needs it")
sync_api = pytest.importorskip("playwright.sync_api", reason="playwright (python) not installed: the dev extra")

OPERATOR = ("operator", "CHANGE-ME-operator-demo")
LONG = 60_000   # ms: a robot driving on a loaded 2-core machine


def _configs(tmp: Path, endpoint: str) -> tuple[Path, Path]:
    offboard = yaml.safe_load((REPO / "deploy/config/offboard.yaml").read_text())
    offboard["offboard"].update(map=str(REPO / "deploy/maps/default.yaml"), db=str(tmp / "offboard.db"),
                                zenoh={"config_file": str(ZENOH_DIR / "offboard.json5"), "connect": [endpoint]})
    edge = yaml.safe_load((REPO / "deploy/config/edge.yaml").read_text())
    edge["edge"].update(map=str(REPO / "deploy/maps/default.yaml"), perception={"type": "sim_oracle"},
                        zenoh={"config_file": str(ZENOH_DIR / "edge.json5"), "connect": [endpoint]})
    # Near the end of hallway 1: one turn, then hallway 3 to the library (0.6 along it).
    edge["edge"]["sim"].update(pedestrians=0, furniture=0, start=[1, 0.75], lockstep=True)
    paths = tmp / "offboard.yaml", tmp / "edge.yaml"
    paths[0].write_text(yaml.safe_dump(offboard))
    paths[1].write_text(yaml.safe_dump(edge))
    return paths


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """router + offboard + sim edge + dashboard, each a process; yields (page URL, router endpoint, group)."""
    tmp = tmp_path_factory.mktemp("stack")
    port, http_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    offboard_cfg, edge_cfg = _configs(tmp, endpoint)
    with ProcessGroup(tmp / "logs") as procs:
        procs.start("router", hallnav_argv("router", "--config", str(ZENOH_DIR / "router.json5"), "--listen", endpoint))
        wait_listening(port, procs)
        procs.start("offboard", hallnav_argv("offboard", "--config", str(offboard_cfg)))
        procs.start("edge", hallnav_argv("edge", "--config", str(edge_cfg), "--quiet"))
        procs.start("dashboard", [sys.executable, "-m", "hallnav.dashboard", "--zenoh-config",
                                  str(ZENOH_DIR / "dashboard.json5"), "--connect", endpoint,
                                  "--port", str(http_port), "--timeout", "5"])
        wait_listening(http_port, procs)
        yield f"http://127.0.0.1:{http_port}/", endpoint, procs


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=ARGS)
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture
def artefacts(tmp_path) -> Path:
    folder = Path(os.environ.get("HALLNAV_ARTEFACTS") or tmp_path) / "dashboard"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _logs(procs) -> str:
    return "\n".join(f"--- {c.name}:\n{c.log_tail(20)}" for c in procs.children)


def _edge_status(endpoint: str):
    """An operator session on the edge's own status key: (session, queue of EdgeStatus)."""
    from hallnav.shared import keys
    from hallnav.shared.messages import EdgeStatus
    from hallnav.shared.session import open_session, payload_bytes

    session = open_session(role_config("operator", endpoint))
    statuses: queue.Queue = queue.Queue()
    session.declare_subscriber(keys.status("r1"), lambda s: statuses.put(EdgeStatus.unpack(payload_bytes(s))))
    return session, statuses


def _wait_mode(statuses: queue.Queue, mode: str, timeout: float = 20.0):
    import time
    deadline = time.monotonic() + timeout
    while True:
        status = statuses.get(timeout=max(0.01, deadline - time.monotonic()))
        if status.mode == mode:
            return status
        if time.monotonic() > deadline:
            raise AssertionError(f"edge mode {status.mode}, waited for {mode}")


ROBOT_SHOWN = """() => { const r = document.querySelector('#layer-robots .robot[data-robot="r1"]');
                         return r !== null && r.getAttribute('visibility') === 'visible'; }"""
REPLIED = "() => ['true', 'false'].includes(document.querySelector('#reply').dataset.ok)"


def _act(page, click) -> dict:
    """Click something that sends an action; the reply the page shows, once it shows one."""
    page.evaluate("document.querySelector('#reply').dataset.ok = ''")
    click()
    page.wait_for_function(REPLIED, timeout=20_000)
    return page.evaluate("({...document.querySelector('#reply').dataset, text: document.querySelector('#reply')"
                         ".textContent})")


def _robot_xy(page) -> tuple[float, float]:
    xy = page.evaluate("""() => { const r = document.querySelector('.robot[data-robot="r1"]');
                                  return [parseFloat(r.dataset.x), parseFloat(r.dataset.y)]; }""")
    return xy[0], xy[1]


@pytest.mark.timeout(180)
def test_the_page_shows_sends_and_estops_the_robot_and_a_read_only_page_cannot(stack, browser, artefacts):
    url, endpoint, procs = stack
    expect = sync_api.expect

    # A read-only page: the robot on the map, its actions refused by the server.
    viewer = browser.new_context(viewport={"width": 1100, "height": 720})
    ro = viewer.new_page()
    ro.goto(url)
    try:
        ro.wait_for_function(ROBOT_SHOWN, timeout=LONG)
    except sync_api.TimeoutError:
        pytest.fail(f"robot r1 never shown on the page\n{_logs(procs)}")
    reply = _act(ro, lambda: ro.click('circle.place[data-place="library"]'))
    assert reply["ok"] == "false" and reply["status"] == "403" and "log in as an operator" in reply["text"]
    status = ro.evaluate("""async () => { const r = await fetch('/api/action', {method: 'POST',
        headers: {'Content-Type': 'application/json'}, body: JSON.stringify({action: 'estop', robot: 'r1'})});
        return [r.status, await r.json()]; }""")
    assert status[0] == 403 and status[1]["code"] == "not_logged_in"
    ro.fill("#login-user", OPERATOR[0])
    ro.fill("#login-password", "not-the-password")
    ro.click("#login button")
    expect(ro.locator("#login-msg")).to_contain_text("login refused", timeout=20_000)
    expect(ro.locator("#login-msg")).to_contain_text("refused it with user 'operator'")

    # An operator's page: log in, click the library; the mission arrives and the robot moves.
    op = browser.new_context(viewport={"width": 1100, "height": 720}).new_page()
    op.goto(url)
    op.wait_for_function(ROBOT_SHOWN, timeout=LONG)
    op.fill("#login-user", OPERATOR[0])
    op.fill("#login-password", OPERATOR[1])
    op.click("#login button")
    expect(op.locator("#whoami-name")).to_have_text("operator operator", timeout=20_000)
    x0, y0 = _robot_xy(op)
    reply = _act(op, lambda: op.click('circle.place[data-place="library"]'))
    assert reply["ok"] == "true", reply
    assert "accepted" in reply["text"] and "route" in reply["text"]
    op.wait_for_function("""([x0, y0]) => { const r = document.querySelector('.robot[data-robot="r1"]');
        return Math.hypot(parseFloat(r.dataset.x) - x0, parseFloat(r.dataset.y) - y0) > 2; }""",
                         arg=[x0, y0], timeout=LONG)
    op.wait_for_function("() => (document.querySelector('.route[data-robot=\"r1\"]') || {dataset: {}}).dataset.steps"
                         " !== undefined", timeout=20_000)
    op.screenshot(path=str(artefacts / "dashboard-underway.png"))
    try:
        op.wait_for_function("""() => { const m = window.hallnav.values['r1/mission'];
                                        return m && m.state === 'arrived' && m.dest === 'library'; }""", timeout=LONG)
    except sync_api.TimeoutError:
        op.screenshot(path=str(artefacts / "dashboard-not-arrived.png"))
        pytest.fail(f"the mission to the library did not arrive\n{_logs(procs)}")
    expect(op.locator('dd[data-field="mission"]')).to_contain_text("arrived → library")
    # The library is 0.6 along hallway 3, at (28.8, 0); without a metric pose the page draws its middle (27, 0).
    # The robot stops there; the page draws it there once a pose from after the stop comes (2 Hz, or with the
    # mission's change), and the lockstep sim may run faster than the wall clock.
    near_library = """() => { const r = document.querySelector('.robot[data-robot="r1"]');
        return Math.abs(parseFloat(r.dataset.x) - 28.8) < 2.5 && Math.abs(parseFloat(r.dataset.y)) < 2.0; }"""
    try:
        op.wait_for_function(near_library, timeout=20_000)
    except sync_api.TimeoutError:
        pytest.fail(f"arrived, but the page draws the robot at {_robot_xy(op)}, not at the library (28.8, 0)")
    ro.wait_for_function("""() => { const m = window.hallnav.values['r1/mission'];
                                    return m && m.state === 'arrived'; }""", timeout=20_000)
    ro.screenshot(path=str(artefacts / "dashboard-read-only.png"))

    # E-stop from the page: the edge latches it (its own status), the page shows it, a reset clears it.
    session, statuses = _edge_status(endpoint)
    try:
        reply = _act(op, lambda: op.click('button[data-action="estop"]'))
        assert reply["ok"] == "true", reply
        _wait_mode(statuses, "estop")
        for _ in range(5):                                   # a second of status at 5 Hz: still latched
            assert statuses.get(timeout=5).mode == "estop"
        op.wait_for_function("document.querySelector('.robot[data-robot=\"r1\"]').classList.contains('estop')",
                             timeout=20_000)
        expect(op.locator('dd[data-field="mode"]')).to_have_text("estop")
        op.screenshot(path=str(artefacts / "dashboard-estop.png"))
        reply = _act(op, lambda: op.click('button[data-action="reset"]'))
        assert reply["ok"] == "true", reply
        assert _wait_mode(statuses, "idle").mode == "idle"
    finally:
        session.close()

    # Close a hallway from its menu on the map: the fleet line lists it and the page marks it; then reopen it.
    for action, closed in (("close_hallway", "true"), ("open_hallway", "false")):
        # force: a straight polyline's box has no height, which Playwright takes for "not visible"
        op.locator('polyline.hall[data-hallway="29"]').click(force=True)
        reply = _act(op, lambda a=action: op.click(f'#hall-menu button[data-hall="{a}"]'))
        assert reply["ok"] == "true", reply
        op.wait_for_function(f"document.querySelector('polyline.hall[data-hallway=\"29\"]').dataset.closed"
                             f" === '{closed}'", timeout=20_000)

    phone = browser.new_context(viewport={"width": 390, "height": 844}, is_mobile=True).new_page()
    phone.goto(url)
    phone.wait_for_function(ROBOT_SHOWN, timeout=LONG)
    phone.screenshot(path=str(artefacts / "dashboard-phone.png"), full_page=True)

    # systemd's stop: SIGTERM, and the dashboard closes its sessions and exits 0.
    dashboard = next(c for c in procs.children if c.name == "dashboard")
    dashboard.popen.send_signal(signal.SIGTERM)
    assert dashboard.popen.wait(timeout=15) == 0, dashboard.log_tail()
