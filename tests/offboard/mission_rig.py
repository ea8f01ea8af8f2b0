"""The mission core with a hand-moved clock and robot ``r1``'s side of the link, as values.

``Rig`` drives ``hallnav.offboard.mission.Missions`` (and ``requests``) the
way the Zenoh adapter does -- one call per message, the clock passed in --
with no network: the tests read the effects each call returns.
"""

from __future__ import annotations

from hallnav.offboard import requests
from hallnav.offboard.config import OffboardConfig, ReplanConfig
from hallnav.offboard.effects import Now, Reply, Request, Send
from hallnav.offboard.mission import Missions
from hallnav.offboard.store import MissionRow, Store
from hallnav.shared.messages import Ack, EdgeStatus, Event, MissionRequest, Prediction, RouteStep

T0 = Now(mono=1000.0, wall=1_700_000_000.0)
OFFLINE_FAIL_S = 60.0


def sends(effects, kind=None):
    return [e.command for e in effects if isinstance(e, Send) and kind in (None, e.command.kind)]


def replies(effects):
    return [e.reply for e in effects if isinstance(e, Reply)]


def hallways(command):
    return [s.hallway for s in command.steps]


class Rig:
    """The core, its clock and robot ``r1``'s side of the link, one call per message."""

    def __init__(self, cfg: OffboardConfig, small_map, store: Store, now: Now = T0):
        self.cfg, self.map, self.store = cfg, small_map, store
        self.now = now
        self.core = Missions(cfg, small_map, store, now)
        self.seq = 0
        self.odometry = 0.0

    @property
    def robot(self):
        return self.core.robots["r1"]

    @property
    def mission(self):
        return self.robot.mission

    def wait(self, seconds: float) -> Now:
        self.now = self.now.after(seconds)
        return self.now

    def alive(self, up: bool = True):
        return self.core.on_alive("r1", up, self.now)

    def predict(self, hallway: int, conf: float = 0.95):
        self.seq += 1
        p = Prediction(robot="r1", seq=self.seq, t_capture_ns=int(self.now.wall * 1e9) - 30_000_000,
                       hallway=hallway, hallway_conf=conf, hallway_filtered=hallway, driveable=bytes(64),
                       intersection=0.1, goal=(0.5, 0.4), infer_ms=20.0, model="m0", map=self.map.hash)
        return self.core.on_prediction("r1", p, self.now)

    def status(self, mode: str = "following", mission: str | None = "current", step: int | None = None,
               hallway: int | None = None, drove: float = 0.0, **fields):
        """An edge status; ``fields``: more EdgeStatus fields (e.g. the fused position)."""
        self.odometry += drove
        if mission == "current":
            mission = self.mission.id if self.mission else None
        st = EdgeStatus(robot="r1", t_ns=int(self.now.wall * 1e9), mode=mode, safety="ok", safety_reason="",
                        v_cmd=0.5, w_cmd=0.0, mission=mission, route_step=step, hallway=hallway, frame_hz=20.0,
                        infer_ms=20.0, e2e_ms=45.0, drops=0, map=self.map.hash, model="m0",
                        odometry_m=self.odometry, **fields)
        return self.core.on_status("r1", st, self.now)

    def event(self, kind: str, hallway: int | None = None, mission: str | None = "current", detail: str = ""):
        if mission == "current":
            mission = self.mission.id if self.mission else None
        ev = Event(robot="r1", t_ns=int(self.now.wall * 1e9), kind=kind, detail=detail, mission=mission,
                   hallway=hallway)
        self.store.add_event(ev)  # as the adapter does: on disk before the core acts on it
        return self.core.on_event(ev, self.now)

    def request(self, op: str, robot: str = "r1", **fields) -> tuple[Request, list]:
        ctx = Request(handle=object(), as_json=False, request=MissionRequest(robot=robot, op=op, **fields))
        return ctx, requests.handle(self.core, ctx, self.now)

    def ack(self, command, accepted: bool = True, reason: str = ""):
        ack = Ack(robot=command.robot, id=command.id, accepted=accepted, reason=reason)
        return self.core.on_ack(command.id, ack, "", self.now)

    def tick(self):
        return self.core.tick(self.now)

    def online(self, hallway: int = 1):
        """r1 appears and says where it is, and that it is idle."""
        self.alive()
        self.predict(hallway)
        self.status(mode="idle", mission=None)

    def goto(self, dest: str = "5"):
        """goto ``dest``, the edge takes the route: (route command, the reply)."""
        ctx, effects = self.request("goto", dest=dest)
        [route] = sends(effects, "route")
        [reply] = replies(self.ack(route))
        return route, reply

    def underway(self, dest: str = "5"):
        route, reply = self.goto(dest)
        self.status(mode="following", step=0)
        assert self.mission.state == "underway"
        return route

    def saved(self, mission_id: str) -> tuple:
        self.store.flush()
        return self.store.query("SELECT state, reason, replans FROM missions WHERE id = ?", (mission_id,))[0]


def make_cfg(tmp_path, small_map_path, **overrides) -> OffboardConfig:
    fields = dict(map=str(small_map_path), db=str(tmp_path / "offboard.db"), dispatch_timeout_s=1.0,
                  resume_wait_s=0.3, offline_fail_s=OFFLINE_FAIL_S,
                  replan=ReplanConfig(confidence=0.8, persistence=5, cooldown_s=0.5, travel_m=1.0))
    fields.update(overrides)
    return OffboardConfig(**fields)


def off_route(rig, hallway: int, n: int, conf: float = 0.95) -> list:
    """``n`` predictions of ``hallway``, 50 ms apart: the effects of them all."""
    effects = []
    for _ in range(n):
        rig.wait(0.05)
        effects += rig.predict(hallway, conf)
    return effects


def stored(state: str, step: int = 1, reason: str = "") -> MissionRow:
    """A mission to 5 as a service that died left it in the store (twice replanned, at ``step``)."""
    return MissionRow(id="r1-m1", robot="r1", dest="5", dest_hallway=5, stop_at=None, state=state,
                      steps=(RouteStep(1, "left"), RouteStep(3, "left"), RouteStep(5, "none")), step=step,
                      replans=2, reason=reason)
