"""The edge loop's guide stage: steps every frame, announcements on change, the voice, mute.

``GuideStage.frame`` runs once per iteration after control, so it speaks of what the
robot does this frame (a stop, a turn) and of what the camera saw. It returns the
frame's ``GuideSteps`` message (None without a new perception) and the announcements
to publish; the voice, when there is one, has already been handed them. Muted, the
announcements are still published (a phone or a wearable decides for itself) with
``muted`` set, and the voice says nothing.
"""

from __future__ import annotations

import time

from hallnav.edge.guide import announce as A
from hallnav.edge.guide.steps import NamedObstacle, Steps, step_distances, to_steps
from hallnav.shared import messages as M

STOP_WORDS = (("obstacle", "something is in the way"), ("walkable", "the floor ends ahead"),
              ("perception", "the camera cannot see"), ("offboard", "waiting for the operator"),
              ("e-stop", "emergency stop"), ("teleop", ""))


def stop_reason(reason: str) -> str:
    """The safety decision's reason in a few spoken words."""
    for prefix, words in STOP_WORDS:
        if reason.startswith(prefix):
            return words
    return ""


class GuideStage:
    def __init__(self, cfg, robot: str, map_, camera_x_m: float, voice=None) -> None:
        self.cfg = cfg
        self.robot = robot
        self.map = map_
        self.camera_x_m = camera_x_m
        self.voice = voice
        self.muted = bool(cfg.muted)
        self.announcer = A.Announcer(cfg.min_interval_s, cfg.repeat_s, cfg.change_steps, cfg.obstacle_steps)
        self.seq = 0
        self.last_steps: Steps | None = None
        self._stopped = False
        self._turn_told: tuple | None = None
        self._arrival_told: tuple | None = None

    # -- commands -------------------------------------------------------------------------------

    def set_muted(self, muted: bool) -> None:
        self.muted = muted

    # -- one frame ----------------------------------------------------------------------------------

    def frame(self, now: float, perceived, obstacle_xy, decision, moving: bool, events, executor,
              odometry_m: float) -> tuple[M.GuideSteps | None, list[M.Announcement]]:
        ann = self.announcer
        out = None
        if perceived is not None:
            floor = perceived.walkable_xy if perceived.walkable_xy is not None else perceived.scan.xy
            steps = step_distances(floor, obstacle_xy, perceived.objects, step_m=self.cfg.step_m,
                                   camera_x_m=self.camera_x_m, half_width_m=self.cfg.half_width_m,
                                   side_deg=self.cfg.side_deg, max_range_m=self.cfg.max_range_m)
            self.last_steps = steps
            out = M.GuideSteps(robot=self.robot, seq=perceived.seq, t_capture_ns=perceived.t_capture_ns,
                               step_m=self.cfg.step_m, ahead=steps.ahead, left=steps.left, right=steps.right,
                               obstacle_steps=steps.obstacle_steps, obstacle_side=steps.obstacle_side,
                               obstacle=steps.obstacle[:32] if steps.obstacle else None, muted=self.muted)
            if moving:
                ann.offer_steps(steps, now)
        stopped = decision.state in ("stop", "estop") and (moving or decision.state == "estop")
        if stopped and not self._stopped:
            ann.offer(A.stop_line(stop_reason(decision.reason)), now)
        elif self._stopped and not stopped and moving:
            ann.offer(A.progress_line("going on"), now)
        self._stopped = stopped
        self._route(now, events, executor, odometry_m)
        said = []
        line = ann.next(now)
        if line is not None:
            self.seq += 1
            msg = M.Announcement(robot=self.robot, t_ns=time.time_ns(), seq=self.seq, text=line.text,
                                 kind=line.kind, priority=line.priority, steps=line.steps, muted=self.muted)
            said.append(msg)
            if self.voice is not None and not self.muted:
                self.voice.say(msg)
        return out, said

    def _route(self, now: float, events, executor, odometry_m: float) -> None:
        ann = self.announcer
        for kind, detail in events:
            if kind == "mission_started":
                place = self.place_name(executor)
                ann.offer(A.progress_line(f"going to the {place}" if place else "starting the route"), now)
                ann.reset_floor()
            elif kind == "arrived":
                place = self.place_name(executor, finished=True)
                ann.offer(A.progress_line(f"arrived at the {place}" if place else "arrived"), now)
            elif kind == "turn_start" and detail.split(" ", 1)[0] in A.TURN_WORDS:
                ann.offer(A.turn_line(detail.split(" ", 1)[0], None), now)
            elif kind == "turn_done":
                ann.reset_floor()
            elif kind in ("canceled", "paused", "blocked"):
                ann.offer(A.progress_line({"canceled": "the route is canceled", "paused": "waiting",
                                           "blocked": "the way is blocked, finding another way"}[kind]), now)
        ahead = executor.next_manoeuvre(odometry_m) if executor.active else None
        if ahead is None:
            return
        what, metres = ahead
        n = to_steps(metres, self.cfg.step_m)
        tag = (executor.mission, executor.index, what)
        if what in A.TURN_WORDS and 0 < n <= self.cfg.turn_notice_steps and self._turn_told != tag:
            self._turn_told = tag
            ann.offer(A.turn_line(what, n), now)
        elif what == "arrive" and 0 < n <= self.cfg.turn_notice_steps and self._arrival_told != tag:
            self._arrival_told = tag
            place = self.place_name(executor)
            ann.offer(A.progress_line(f"the {place} is {A.steps_word(n)} ahead" if place else
                                      f"the stop is {A.steps_word(n)} ahead", n), now)

    def place_name(self, executor, finished: bool = False) -> str | None:
        """The map's place where the route ends, if it ends at one."""
        steps = executor.steps if (executor.active or finished) else []
        if not steps:
            return None
        last = steps[-1]
        for place in self.map.places.values():
            if place.hallway == last.hallway and last.stop_at is not None and abs(place.at - last.stop_at) < 0.02:
                return place.name
        return None

    def close(self) -> None:
        if self.voice is not None:
            self.voice.close()


__all__ = ["GuideStage", "NamedObstacle"]
