"""Operator requests to the mission service, in terms of the mission state machine (pure).

``handle(core, ctx, now)`` takes one decoded ``MissionRequest`` (in ``ctx``, a
``mission.Request``) and returns the effects, like every entry point of
``mission.Missions``. The reply is a ``Reply`` effect: at once where the
service can answer alone (status, a bad destination, a robot offline), or
once the edge has acknowledged the command it was sent (goto, pause, resume,
cancel, stop, estop, reset), through ``Missions.on_ack``.

- goto: plan from the robot's filtered localisation, replace an active
  mission (canceled), save it planned, dispatch; "ok" once the edge took it.
- pause / cancel: only an active mission; the state follows the Ack.
- resume: a paused mission; an edge that refuses (it lost its route) gets a
  new route to the same destination; a mission paused by going offline or
  restored is re-planned and dispatched rather than resumed.
- stop: the edge stops, a planned/dispatched/underway mission is paused.
- estop: the mission fails at once (before the Ack: a person must look).
- close_hallway / open_hallway (robot ``all``): both directions; active
  missions whose remaining route uses a closed hallway are re-planned.
- A robot that is offline: cancel cancels here only, pause/stop of a paused
  mission is "ok", estop fails the mission; anything else is robot_offline.
"""

from __future__ import annotations

import json
import logging
import time
import uuid
from collections.abc import Callable

from hallnav.offboard.effects import Effect, Now, Request
from hallnav.offboard.mission import Mission, Missions, RobotState
from hallnav.offboard.telemetry import ACTIVE_STATES
from hallnav.shared import keys
from hallnav.shared import route as planner
from hallnav.shared.messages import Ack, MissionRequest

log = logging.getLogger(__name__)

# The robot name operator requests about the whole fleet (close/open hallway) use.
FLEET_ROBOT = "all"


def handle(core: Missions, ctx: Request, now: Now) -> list[Effect]:
    """One decoded operator request (``ctx.request``); its replies, now or later, are effects."""
    req = ctx.request
    if req is None:
        raise ValueError("requests.handle needs a decoded request; bad_request answers one that did not decode")
    if req.op in ("close_hallway", "open_hallway"):
        _op_hallway(core, ctx, req, now)
        return core.take()
    if not core.cfg.allows(req.robot):
        core.reply(ctx, req.robot, "unknown_robot", f"robot {req.robot!r} is not served by this mission service")
        return core.take()
    r = core.robots.get(req.robot)
    if req.op == "status":
        if r is None:
            core.reply(ctx, req.robot, "unknown_robot", f"robot {req.robot!r} has never been seen")
            return core.take()
        detail = json.dumps({"mission": json.loads(core.telemetry(r, "mission", now).to_json()),
                             "pose": json.loads(core.telemetry(r, "pose", now).to_json())})
        core.reply(ctx, r.name, "ok", "", r.mission, detail if len(detail) <= 4000 else "")
        return core.take()
    if r is None:
        core.reply(ctx, req.robot, "unknown_robot", f"robot {req.robot!r} has never been seen by this mission "
                                                    "service (no status, prediction or liveliness from it)")
        return core.take()
    if not r.alive:
        _offline(core, ctx, req, r)
        return core.take()
    OPS[req.op](core, ctx, r, req, now)
    return core.take()


def bad_request(core: Missions, ctx: Request, robot: str, problem: str) -> list[Effect]:
    """A request that did not decode, on the key of ``robot`` (``FLEET_ROBOT`` if that is not a name)."""
    known = robot in core.robots
    if known:
        core.robots[robot].decode_errors["request"] += 1
    else:
        core.unattributed_errors += 1
    core.bad_log.warning((robot if known else "?", "request"), "bad mission request for %s: %s",
                         robot if known else "an unknown robot", problem)
    core.reply(ctx, robot, "bad_request", problem)
    return core.take()


def _offline(core: Missions, ctx: Request, req: MissionRequest, r: RobotState | None) -> None:
    m = r.mission if r is not None else None
    if r is not None and m is not None:
        if req.op == "cancel" and m.state in ACTIVE_STATES:
            core.set_state(r, "canceled", "canceled while the robot was offline", wait=True)
            core.reply(ctx, r.name, "ok", "robot offline: mission canceled here only", m)
            return
        if req.op in ("pause", "stop") and m.state == "paused":
            core.reply(ctx, r.name, "ok", "robot offline: mission already paused", m)
            return
        if req.op == "estop" and m.state in ACTIVE_STATES:
            core.set_state(r, "failed", "emergency stop", wait=True)
    core.reply(ctx, req.robot, "robot_offline",
               f"robot {req.robot} is offline (no liveliness token {keys.edge_alive(req.robot)})", m)


def _op_goto(core: Missions, ctx: Request, r: RobotState, req: MissionRequest, now: Now) -> None:
    if not req.dest:
        core.reply(ctx, r.name, "bad_request", "goto needs a destination (hallway ID or place name)")
        return
    if r.hallway is None:
        core.reply(ctx, r.name, "refused", f"robot {r.name}'s hallway is not known yet (no filtered localisation)")
        return
    start, start_at = r.hallway, core.position(r, r.hallway)
    if core.closed.blocked_way(start):  # it stands before the block: the way is back, as a replan's
        start, start_at = core.map.directed[start].reverse_id, None if start_at is None else 1.0 - start_at
    try:
        plan = planner.plan_route(core.map, start, req.dest, core.closed, start_at=start_at)
    except planner.PlanError as exc:
        core.reply(ctx, r.name, exc.code, str(exc))
        return
    old = r.mission
    if old is not None and old.state in ACTIVE_STATES:
        core.set_state(r, "canceled", f"replaced by a goto {req.dest}")
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now.wall))
    m = Mission(id=req.id or f"{r.name}-{stamp}-{uuid.uuid4().hex[:6]}", robot=r.name, dest=req.dest,
                dest_hallway=plan.dest, stop_at=plan.stop_at, state="planned", steps=plan.steps, step=0, replans=0,
                created=now.wall, updated=now.wall, agree_odom=r.odometry)
    r.mission = m
    core.set_state(r, "planned", "", wait=True)
    core.dispatch(r, m, now, reply_to=ctx)


def _edge_op(core: Missions, ctx: Request, r: RobotState, kind: str, now: Now,
             on_accept: Callable[[], None] | None, on_refuse: Callable[[Ack, Now], bool] | None = None) -> None:
    """Send a plain command; reply with what the edge said."""
    m = r.mission

    def done(ack: Ack | None, error: str, now: Now) -> None:
        if ack is None:
            core.reply(ctx, r.name, "timeout", f"robot {r.name} did not acknowledge {kind}: {error}", r.mission)
        elif not ack.accepted:
            if on_refuse is not None and on_refuse(ack, now):
                return
            core.reply(ctx, r.name, "refused", f"robot {r.name} refused {kind}: {ack.reason}", r.mission)
        else:
            if on_accept is not None:
                on_accept()
            core.store.flush()
            core.reply(ctx, r.name, "ok", ack.reason, r.mission)

    core.send(r.name, kind, done, now, mission=m.id if m is not None and m.state in ACTIVE_STATES else None)


def _active(core: Missions, ctx: Request, r: RobotState, op: str, states: tuple[str, ...]) -> Mission | None:
    m = r.mission
    if m is None or m.state not in states:
        what = f"its mission is {m.state}" if m is not None else "it has no mission"
        core.reply(ctx, r.name, "refused", f"cannot {op} robot {r.name}: {what}", m)
        return None
    return m


def _op_pause(core: Missions, ctx: Request, r: RobotState, req: MissionRequest, now: Now) -> None:
    if _active(core, ctx, r, "pause", ("dispatched", "underway")) is not None:
        _edge_op(core, ctx, r, "pause", now, lambda: core.set_state(r, "paused", "paused by operator"))


def _op_resume(core: Missions, ctx: Request, r: RobotState, req: MissionRequest, now: Now) -> None:
    m = _active(core, ctx, r, "resume", ("paused",))
    if m is None:
        return

    def refused(ack: Ack, now: Now) -> bool:
        start = r.hallway
        if start is None:
            return False
        log.info("%s: edge refused resume (%s); sending the route again", r.name, ack.reason)
        core.replan(r, m, start, "resume", now, reply_to=ctx, count=False)
        return True

    if m.resume_on_alive or m.need_dispatch:
        core.replan(r, m, r.hallway or m.steps[m.step].hallway, "resume", now, reply_to=ctx, count=False)
        return
    _edge_op(core, ctx, r, "resume", now, lambda: core.set_state(r, "underway", ""), refused)


def _op_cancel(core: Missions, ctx: Request, r: RobotState, req: MissionRequest, now: Now) -> None:
    if _active(core, ctx, r, "cancel", ACTIVE_STATES) is not None:
        _edge_op(core, ctx, r, "cancel", now, lambda: core.set_state(r, "canceled", "canceled by operator"))


def _op_stop(core: Missions, ctx: Request, r: RobotState, req: MissionRequest, now: Now) -> None:
    def stopped() -> None:
        if r.mission is not None and r.mission.state in ("planned", "dispatched", "underway"):
            core.set_state(r, "paused", "stopped by operator")
    _edge_op(core, ctx, r, "stop", now, stopped)


def _op_estop(core: Missions, ctx: Request, r: RobotState, req: MissionRequest, now: Now) -> None:
    if r.mission is not None and r.mission.state in ACTIVE_STATES:
        core.set_state(r, "failed", "emergency stop by operator")
    _edge_op(core, ctx, r, "estop", now, None)


def _op_reset(core: Missions, ctx: Request, r: RobotState, req: MissionRequest, now: Now) -> None:
    _edge_op(core, ctx, r, "reset", now, None)


def _op_hallway(core: Missions, ctx: Request, req: MissionRequest, now: Now) -> None:
    hid = req.hallway
    if hid is None and req.dest is not None and req.dest.strip().isdigit():
        hid = int(req.dest)
    if hid is None or hid not in core.map.directed:
        core.reply(ctx, req.robot, "bad_request",
                   f"{req.op} needs a directed hallway ID of map {core.map.name!r}, "
                   f"got {hid if hid is not None else req.dest!r}")
        return
    h = core.map.directed[hid]
    both = (h.id, h.reverse_id)
    closing = req.op == "close_hallway"
    for x in both:
        core.store.set_closed(x, closing, wait=False)
    if closing:
        core.closed.update(both)
    else:
        core.closed.difference_update(both)
    core.store.flush()
    replanned: list[str] = []
    failed: list[str] = []
    if closing:
        for r in core.robots.values():
            m = r.mission
            if m is None or m.state not in ("dispatched", "underway") or m.inflight:
                continue
            if planner.uses_closed(core.map, m.steps[m.step:], core.closed):
                core.replan(r, m, r.hallway or m.steps[m.step].hallway, f"hallway {h.id}/{h.reverse_id} closed", now)
                (replanned if m.state in ACTIVE_STATES else failed).append(r.name)
    what = "closed" if closing else "opened"
    detail = json.dumps({"closed": sorted(core.closed), "replanned": replanned, "failed": failed})
    core.reply(ctx, req.robot, "ok", f"hallway {h.id}/{h.reverse_id} {what}", detail=detail)


OPS = {"goto": _op_goto, "pause": _op_pause, "resume": _op_resume, "cancel": _op_cancel, "stop": _op_stop,
       "estop": _op_estop, "reset": _op_reset}
