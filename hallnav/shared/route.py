"""Shortest routes over the directed hallways of a topological map (pure).

A route is the list of ``RouteStep``s the edge executes: step 0 is the
hallway the robot is in now -- or the reverse of it, see "Turning back" --
each step's ``turn`` is the turn to take at that hallway's end into the next
step, and the last step has turn ``none`` and the ``stop_at`` fraction of the
destination (None: drive to the hallway's end).

Cost is length in metres. Where the robot is inside its current hallway is
often not known (the map is topological): then (``start_at`` None) the
current hallway counts in full, every intermediate hallway in full, and the
destination hallway up to ``stop_at``. Where the caller knows the fraction
``start_at`` of the start hallway the robot is at, the first hallway counts
from there only.

Turning back. With ``start_at`` the planner also considers turning round in
place and starting on the start hallway's reverse, at fraction
``1 - start_at`` of it, for ``turn_back_cost_m`` more. Such a plan's step 0
is ``reverse(start)`` (``Plan.turns_back``): the contract with the edge is
that a robot whose localisation says it is in the reverse of step 0's
hallway turns round in place, then follows step 0.

Places. A place ``{hallway: h, at: f}`` is a point of the physical hallway:
it is also at fraction ``1 - f`` of ``reverse(h)``, and the route arrives
from whichever direction is shorter (the last step's ``stop_at`` is then
``f`` on ``h`` or ``1 - f`` on ``reverse(h)``). A directed hallway ID as the
destination stays directed.

A closed physical hallway closes both of its directed IDs (``closed`` takes
either ID, so blocked hallways and closed ones are simply passed together);
the robot may still leave the hallway it is in when that one is closed (it
is already there), but only the way it is facing: no turning back into a
closed hallway's other direction. A caller that wants the robot away from a
hallway it cannot get through passes that hallway's reverse as ``start``.

Usage::

    from hallnav.shared.route import plan_route
    plan = plan_route(m, start=1, dest="library", closed={25})
    print(plan.length, [s.hallway for s in plan.steps])
    plan = plan_route(m, start=1, dest="library", closed={25} | blocked, start_at=0.4)
"""

from __future__ import annotations

import heapq
import math
import weakref
from collections.abc import Iterable
from dataclasses import dataclass

from hallnav.shared.mapfile import Map, MapError
from hallnav.shared.messages import RouteStep

# Turning round in place costs as much as driving this far: pi at the edge's 0.6 rad/s in-place turn
# rate is about 5 s, which is about 4 m at its 0.8 m/s cruise speed.
TURN_BACK_COST_M = 4.0


class PlanError(ValueError):
    """No route could be planned; ``code`` is the MissionReply code that says why."""

    code = "no_route"


class UnknownDestination(PlanError):
    code = "unknown_destination"


class UnknownStart(PlanError):
    code = "bad_request"


class NoRoute(PlanError):
    code = "no_route"


@dataclass(frozen=True)
class Plan:
    start: int  # the hallway the robot is in (step 0 is its reverse when the plan turns back)
    dest: int  # directed hallway ID of the destination, as the route arrives (a place: either direction)
    stop_at: float | None
    steps: tuple[RouteStep, ...]
    length: float  # metres, counted as the module docstring says (a turn back included)
    start_at: float | None = None  # the robot's fraction along step 0's hallway (None: not known)

    @property
    def hallways(self) -> list[int]:
        return [s.hallway for s in self.steps]

    @property
    def turns_back(self) -> bool:
        """Step 0 is the reverse of the robot's hallway: it turns round in place first."""
        return self.steps[0].hallway != self.start


def closed_directed(m: Map, closed: Iterable[int]) -> set[int]:
    """Both directed IDs of every physical hallway named (by either ID) in ``closed``."""
    out: set[int] = set()
    for hid in closed:
        hallway = m.directed.get(int(hid))
        if hallway is not None:
            out.update((hallway.id, hallway.reverse_id))
    return out


_GRAPHS: weakref.WeakKeyDictionary[Map, tuple[dict, dict]] = weakref.WeakKeyDictionary()


def _graph(m: Map) -> tuple[dict[int, float], dict[int, list[tuple[int, str]]]]:
    """(length per hallway, successors per hallway) of a map, computed once per Map."""
    graph = _GRAPHS.get(m)
    if graph is None:
        graph = ({hid: h.length for hid, h in m.directed.items()}, {hid: m.successors(hid) for hid in m.directed})
        _GRAPHS[m] = graph
    return graph


def _fraction(stop_at: float | None) -> float:
    return 1.0 if stop_at is None else stop_at


def plan_route(m: Map, start: int, dest: str | int, closed: Iterable[int] = (), start_at: float | None = None,
               turn_back_cost_m: float = TURN_BACK_COST_M) -> Plan:
    """Dijkstra from directed hallway ``start`` to ``dest`` (directed ID or place name).

    ``start_at``: the fraction of ``start`` the robot is at, if known; it counts the first hallway from
    there and lets the plan begin by turning back (step 0 then is ``reverse(start)``, which the edge takes
    as "turn round in place"). None keeps the first hallway counted in full and never turns back.
    """
    if start not in m.directed:
        raise UnknownStart(f"the robot's hallway {start} is not in map {m.name!r}")
    if start_at is not None and not (math.isfinite(start_at) and 0.0 <= start_at <= 1.0):
        raise ValueError(f"start_at must be a fraction 0..1 of hallway {start}, got {start_at}")
    if not turn_back_cost_m >= 0.0:
        raise ValueError(f"turn_back_cost_m must be >= 0 m, got {turn_back_cost_m}")
    try:
        goal, stop_at = m.resolve(dest)
    except MapError as exc:
        raise UnknownDestination(str(exc)) from None
    shut = closed_directed(m, closed)
    length, successors = _graph(m)
    back = m.directed[start].reverse_id

    # Where the robot may begin: (hallway, fraction along it, metres already spent getting there).
    sources = [(start, start_at or 0.0, 0.0)]
    if start_at is not None and start not in shut and math.isfinite(turn_back_cost_m):
        sources.append((back, 1.0 - start_at, turn_back_cost_m))
    # Where it may stop: (hallway, stop_at); a place from both directions, its own first (it wins a tie).
    arrivals = {goal: stop_at}
    if stop_at is not None:
        arrivals[m.directed[goal].reverse_id] = 1.0 - stop_at
    begun = {hid for hid, _, _ in sources}
    if all(g in shut and g not in begun for g in arrivals):
        raise NoRoute(f"destination hallway {goal} is closed")

    # The best arrival so far: (metres, [hallways], stop_at). Straight along a source hallway first.
    best: tuple[float, list[int], float | None] = (math.inf, [], None)
    for hid, at, spent in sources:
        if hid in arrivals and _fraction(arrivals[hid]) >= at - 1e-9:
            cost = spent + length[hid] * max(0.0, _fraction(arrivals[hid]) - at)
            if cost < best[0]:
                best = (cost, [hid], arrivals[hid])

    # dist[h]: metres to the end of h (each hallway after the first in full).
    dist: dict[int, float] = {}
    for hid, at, spent in sources:
        dist[hid] = min(dist.get(hid, math.inf), spent + length[hid] * (1.0 - at))
    prev: dict[int, int] = {}
    heap = [(d, hid) for hid, d in dist.items()]
    heapq.heapify(heap)
    done: set[int] = set()
    while heap:
        d, here = heapq.heappop(heap)
        if d >= best[0]:
            break  # every arrival from here on costs at least d
        if here in done:
            continue
        done.add(here)
        for nxt, _turn in successors[here]:
            if nxt in shut:
                continue
            if nxt in arrivals:
                cost = d + length[nxt] * _fraction(arrivals[nxt])
                if cost < best[0]:
                    best = (cost, [*_path(prev, here), nxt], arrivals[nxt])
            nd = d + length[nxt]
            if nd < dist.get(nxt, math.inf):
                dist[nxt] = nd
                prev[nxt] = here
                heapq.heappush(heap, (nd, nxt))
    total, path, arrive_at = best
    if not path:
        why = f" (closed: {', '.join(map(str, sorted(shut)))})" if shut else ""
        raise NoRoute(f"no route from hallway {start} to hallway {goal}{why}")

    steps = [RouteStep(a, dict(successors[a])[b]) for a, b in zip(path, path[1:])]
    steps.append(RouteStep(path[-1], "none", arrive_at))
    first_at = None if start_at is None else (start_at if path[0] == start else 1.0 - start_at)
    return Plan(start, path[-1], arrive_at, tuple(steps), total, first_at)


def _path(prev: dict[int, int], last: int) -> list[int]:
    """The hallways from a source to ``last``, in driving order."""
    path = [last]
    while path[-1] in prev:
        path.append(prev[path[-1]])
    path.reverse()
    return path


def route_length(m: Map, steps: Iterable[RouteStep], start_at: float | None = None) -> float:
    """Length of a route as ``plan_route`` counts it (for checking and display).

    ``start_at``: the fraction of step 0's hallway the robot starts at (None: it counts in full). A plan
    that turns back is this plus ``turn_back_cost_m``."""
    steps = list(steps)
    length, _ = _graph(m)
    total = 0.0
    for i, step in enumerate(steps):
        end = _fraction(step.stop_at) if i == len(steps) - 1 else 1.0
        begin = (start_at or 0.0) if i == 0 else 0.0
        total += length[step.hallway] * (end - begin)
    return total


def uses_closed(m: Map, steps: Iterable[RouteStep], closed: Iterable[int]) -> bool:
    """True if any step after the first runs along a closed hallway."""
    shut = closed_directed(m, closed)
    return any(s.hallway in shut for s in list(steps)[1:])


def format_plan(m: Map, plan: Plan) -> str:
    """The plan as the lines ``hallnav route`` prints."""
    here = ""
    if plan.start_at is not None:   # plan.start_at is along step 0: the reverse of the start if it turns back
        here = f" at {1.0 - plan.start_at if plan.turns_back else plan.start_at:.2f}"
    lines = [f"route on map {m.name!r} ({m.hash}) from hallway {plan.start}{here} to hallway {plan.dest}"
             + (f" at {plan.stop_at:.2f}" if plan.stop_at is not None else " (its end)")]
    if plan.turns_back:
        lines.append(f"  turn back in place into hallway {plan.steps[0].hallway}")
    for i, step in enumerate(plan.steps):
        h = m.directed[step.hallway]
        what = f"then {step.turn}" if step.turn != "none" else (
            f"stop at {step.stop_at:.2f} of it" if step.stop_at is not None else "stop at its end")
        lines.append(f"  {i:2d}. hallway {step.hallway:2d}  {h.start:>2} -> {h.end:<2}  {h.length:6.1f} m  {what}")
    lines.append(f"total {plan.length:.1f} m, {len(plan.steps)} steps")
    return "\n".join(lines)
