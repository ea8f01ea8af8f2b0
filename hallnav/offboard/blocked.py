"""The hallways the mission service plans around, and where in its hallway a robot is (pure).

``Avoided`` is the set of directed hallway IDs planning avoids: those an
operator closed (``close_hallway``; the store keeps them across a restart) and
those an edge found blocked (a ``blocked`` event: no path through the hallway
for a while). Blocked marks are kept in memory only: they are short-lived
observations -- a crowd, a cart across a corridor -- that expire after
``replan.blocked_ttl_s`` and would be stale after a restart anyway.

The set holds both kinds, so that planning (``route.plan_route``,
``route.uses_closed``) and the operator's requests treat a blocked hallway
exactly like a closed one: ``add`` / ``update`` close, ``discard`` /
``difference_update`` open, and opening a hallway clears its blocked mark too.

``on_blocked`` is what an edge's ``blocked`` event does, in terms of the
mission state machine (as ``requests`` is for operator requests): mark the
hallway, re-plan the robot's mission from the hallway's reverse (it turns
round where it is) with reason ``blocked: <detail>``, or fail it with
``blocked: hallway H, no other way`` (and cancel it on the edge); and
re-plan the other missions whose remaining route runs along it.

``position`` is the service's estimate of how far along a hallway a robot is:
its odometry since it turned into it (the edge's ``turn_done`` event), which
lets a re-planned route start by turning back.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator, MutableSet
from dataclasses import dataclass
from typing import TYPE_CHECKING

from hallnav.offboard.effects import Now
from hallnav.offboard.telemetry import BlockedHallway
from hallnav.shared import route as planner
from hallnav.shared.mapfile import Map
from hallnav.shared.messages import Event, clip

if TYPE_CHECKING:
    from hallnav.offboard.mission import Missions
    from hallnav.offboard.state import Mission, RobotState

log = logging.getLogger(__name__)


@dataclass
class Block:
    """A hallway an edge reported it finds no path through; avoided both ways until ``until``."""

    hallway: int  # the directed ID the robot was driving
    reverse: int
    robot: str
    detail: str
    until: float  # monotonic s


class Avoided(MutableSet[int]):
    """The directed hallways planning avoids: closed by an operator, or blocked (see the module docstring)."""

    def __init__(self, closed: Iterable[int] = ()):
        self.closures: set[int] = set(closed)
        self.blocks: dict[int, Block] = {}  # by both directed IDs of the hallway

    def __contains__(self, hid: object) -> bool:
        return hid in self.closures or hid in self.blocks

    def __iter__(self) -> Iterator[int]:
        return iter(self.closures | self.blocks.keys())

    def __len__(self) -> int:
        return len(self.closures | self.blocks.keys())

    def add(self, hid: int) -> None:
        self.closures.add(hid)

    def discard(self, hid: int) -> None:
        self.closures.discard(hid)
        self.unblock(hid)

    def update(self, hids: Iterable[int]) -> None:
        for hid in hids:
            self.add(hid)

    def difference_update(self, hids: Iterable[int]) -> None:
        for hid in hids:
            self.discard(hid)

    def block(self, block: Block) -> None:
        """Mark ``block.hallway`` (both ways) blocked; a new report of a marked hallway replaces the old."""
        self.unblock(block.hallway)
        self.blocks[block.hallway] = self.blocks[block.reverse] = block

    def unblock(self, hid: int) -> None:
        """Clear the blocked mark of the hallway of directed ID ``hid`` (either), if it has one."""
        block = self.blocks.get(hid)
        if block is not None:
            del self.blocks[block.hallway], self.blocks[block.reverse]

    def blocked_way(self, hid: int) -> bool:
        """Whether ``hid`` is the very direction a robot found no path through."""
        block = self.blocks.get(hid)
        return block is not None and block.hallway == hid

    def marks(self) -> list[Block]:
        """Each blocked mark once, in order of hallway."""
        return sorted({id(b): b for b in self.blocks.values()}.values(), key=lambda b: b.hallway)

    def expire(self, mono: float) -> list[Block]:
        """Drop the marks whose time is up at monotonic ``mono``; the dropped ones."""
        gone = [b for b in self.marks() if b.until <= mono]
        for b in gone:
            self.unblock(b.hallway)
        return gone

    def telemetry(self, mono: float) -> tuple[BlockedHallway, ...]:
        """The marks as the fleet telemetry lists them, with the seconds left at monotonic ``mono``."""
        return tuple(BlockedHallway(hallway=b.hallway, reverse=b.reverse, robot=b.robot, detail=b.detail,
                                    left_s=max(0.0, b.until - mono)) for b in self.marks())


def position(m: Map, entered: tuple[int, float] | None, odometry: float | None, hallway: int) -> float | None:
    """The fraction of directed ``hallway`` a robot is at (None: not known).

    ``entered``: (hallway, odometry at its start) as the service last learnt it; ``odometry``: the robot's
    odometry now. A reading well past the hallway's end (a turn the service did not hear of) or behind
    its start (the edge restarted, its odometry with it) says the anchor is stale."""
    if entered is None or odometry is None or entered[0] != hallway or hallway not in m.directed:
        return None
    length = m.directed[hallway].length
    travelled = odometry - entered[1]
    if not -0.5 <= travelled <= 1.2 * length + 2.0:
        return None
    return min(1.0, max(0.0, travelled / length))


def on_blocked(core: Missions, r: RobotState, event: Event, active: bool, now: Now) -> None:
    """Robot ``r``'s edge finds no path through the hallway it drives (``active``: its mission's event)."""
    m = r.mission
    hid = event.hallway or (m.steps[m.step].hallway if m is not None and active else None)
    if hid not in core.map.directed:
        core.bad_log.warning((r.name, "blocked"), "%s: blocked event of no hallway of the map (%s): %s",
                             r.name, event.hallway, event.detail)
        return
    h, ttl = core.map.directed[hid], core.cfg.replan.blocked_ttl_s
    core.closed.block(Block(hid, h.reverse_id, r.name, event.detail, now.mono + ttl))
    log.warning("%s: hallway %d/%d blocked (%s); avoiding it for %g s", r.name, hid, h.reverse_id,
                event.detail or "no detail", ttl)
    if m is not None and active and m.state in ("dispatched", "underway"):
        if m.inflight:
            m.blocked_pending = (hid, event.detail)   # once the route on its way is acknowledged: Missions.tick
        else:
            go_round(core, r, m, hid, event.detail, now)
    for other in core.robots.values():
        om = other.mission
        if other is not r and om is not None and om.state in ("dispatched", "underway") and not om.inflight \
                and planner.uses_closed(core.map, om.steps[om.step:], (hid,)):
            core.replan(other, om, other.hallway or om.steps[om.step].hallway,
                        f"hallway {hid}/{h.reverse_id} blocked (seen by {r.name})", now)


def go_round(core: Missions, r: RobotState, m: Mission, hid: int, detail: str, now: Now) -> None:
    """Re-plan ``m`` from blocked ``hid``: ``Missions.replan`` starts it on the reverse, turning round."""
    core.replan(r, m, hid, clip(f"blocked: {detail or f'hallway {hid}'}"), now, show_reason=True,
                fail_reason=f"blocked: hallway {hid}, no other way")
