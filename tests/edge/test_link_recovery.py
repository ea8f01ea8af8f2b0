"""After the offboard comes back, its new route moves the robot again (issue finding 9).

The offboard restarted mid-mission re-plans and sends the route again (same
mission id); the edge, held by the link-loss policy, must take that route as
the decision to go on, not wait for a ``resume`` the service will not send.
Real loop, synthetic camera, scripted perception, the real CmdVel drive.
"""

from __future__ import annotations

from hallnav.edge.loop import EdgeLoop, ListOutbox
from hallnav.shared.messages import Command, RouteStep
from tests.edge.scripted import ScriptedPerception, scripted_config, scripted_factory


def _loop(small_map):
    cfg = scripted_config(7447)
    perception = ScriptedPerception()
    sent: list[bytes] = []
    parts = scripted_factory(perception)(cfg, small_map, publish_cmd_vel=sent.append)
    parts.camera.connect()
    loop = EdgeLoop(cfg, small_map, parts.camera, parts.source, parts.drive, ListOutbox(), lockstep=True,
                    model_hash="scripted", inline_inference=True)
    return loop, parts


def _route(small_map, mission: str = "m1") -> Command:
    return Command(robot="r1", kind="route", id=f"{mission}-route", mission=mission, map=small_map.hash,
                   steps=(RouteStep(1, "left"), RouteStep(3, "none")))


def _run(loop, frames: int = 15) -> float:
    for _ in range(frames):
        result = loop.step()
    return result.v


def test_a_route_from_the_offboard_after_its_restart_releases_the_link_hold(small_map):
    loop, parts = _loop(small_map)
    try:
        loop.set_offboard_alive(True)
        acks = []
        loop.submit_command(_route(small_map), acks.append)
        assert _run(loop) > 0.1                            # driving the route
        loop.set_offboard_alive(False)                     # the offboard dies mid-mission
        assert _run(loop) == 0.0 and loop.safety.link.holding
        loop.set_offboard_alive(True)                      # it is back (systemd restarted it) ...
        assert _run(loop, 5) == 0.0                        # ... the hold stays until it decides
        loop.submit_command(_route(small_map), acks.append)   # its replan: the same mission again
        assert _run(loop) > 0.1 and not loop.safety.link.holding
        assert all(a.accepted for a in acks)
    finally:
        loop.close()
        parts.camera.disconnect()


def test_resume_after_the_link_is_back_goes_on_with_the_route_it_kept(small_map):
    """What a restarted service sends to an edge that still runs its mission (mid-turn, say)."""
    loop, parts = _loop(small_map)
    try:
        loop.set_offboard_alive(True)
        acks = []
        loop.submit_command(_route(small_map), acks.append)
        assert _run(loop) > 0.1
        loop.set_offboard_alive(False)
        assert _run(loop) == 0.0
        loop.set_offboard_alive(True)
        loop.submit_command(Command(robot="r1", kind="resume", id="go-on"), acks.append)
        assert _run(loop) > 0.1 and acks[-1].accepted and loop.executor.mission == "m1"
    finally:
        loop.close()
        parts.camera.disconnect()
