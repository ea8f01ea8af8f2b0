"""Shortest routes over the directed hallways of a topological map (pure).

A route is the list of ``RouteStep``s the edge executes: step 0 is the
hallway the robot is in now, each step's ``turn`` is the turn to take at that
hallway's end into the next step, and the last step has turn ``none`` and the
``stop_at`` fraction of the destination (None: drive to the hallway's end).

Cost is length in metres. The map is topological: where the robot is inside
its current hallway is not known, so the current hallway counts in full, every
intermediate hallway in full, and the destination hallway up to ``stop_at``.
A closed physical hallway closes both of its directed IDs; the robot may still
leave the hallway it is in when that one is closed (it is already there).

Usage::

    from hallnav.shared.route import plan_route
    plan = plan_route(m, start=1, dest="library", closed={25})
    print(plan.length, [s.hallway for s in plan.steps])
"""

from __future__ import annotations

import heapq
import weakref
from collections.abc import Iterable
from dataclasses import dataclass

from hallnav.shared.mapfile import Map, MapError
from hallnav.shared.messages import RouteStep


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
    start: int
    dest: int  # directed hallway ID of the destination
    stop_at: float | None
    steps: tuple[RouteStep, ...]
    length: float  # metres, counted as the module docstring says

    @property
    def hallways(self) -> list[int]:
        return [s.hallway for s in self.steps]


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


def plan_route(m: Map, start: int, dest: str | int, closed: Iterable[int] = ()) -> Plan:
    """Dijkstra from directed hallway ``start`` to ``dest`` (directed ID or place name)."""
    if start not in m.directed:
        raise UnknownStart(f"the robot's hallway {start} is not in map {m.name!r}")
    try:
        goal, stop_at = m.resolve(dest)
    except MapError as exc:
        raise UnknownDestination(str(exc)) from None
    shut = closed_directed(m, closed)
    if goal in shut and goal != start:
        raise NoRoute(f"destination hallway {goal} is closed")
    length, successors = _graph(m)
    if goal == start:
        return Plan(start, goal, stop_at, (RouteStep(start, "none", stop_at),), length[start] * _fraction(stop_at))

    # dist[h]: metres to the end of h, counting every hallway on the way in full.
    dist = {start: length[start]}
    prev: dict[int, int] = {}
    heap = [(length[start], start)]
    done: set[int] = set()
    while heap:
        d, here = heapq.heappop(heap)
        if here in done:
            continue
        done.add(here)
        if here == goal:
            break
        for nxt, _turn in successors[here]:
            if nxt in shut:
                continue
            nd = d + length[nxt]
            if nd < dist.get(nxt, float("inf")):
                dist[nxt] = nd
                prev[nxt] = here
                heapq.heappush(heap, (nd, nxt))
    if goal not in done:
        why = f" (closed: {', '.join(map(str, sorted(shut)))})" if shut else ""
        raise NoRoute(f"no route from hallway {start} to hallway {goal}{why}")

    path = [goal]
    while path[-1] != start:
        path.append(prev[path[-1]])
    path.reverse()
    steps = [RouteStep(a, dict(successors[a])[b]) for a, b in zip(path, path[1:])]
    steps.append(RouteStep(goal, "none", stop_at))
    total = dist[goal] - length[goal] * (1.0 - _fraction(stop_at))
    return Plan(start, goal, stop_at, tuple(steps), total)


def route_length(m: Map, steps: Iterable[RouteStep]) -> float:
    """Length of a route as ``plan_route`` counts it (for checking and display)."""
    steps = list(steps)
    length, _ = _graph(m)
    total = 0.0
    for i, step in enumerate(steps):
        total += length[step.hallway] * (_fraction(step.stop_at) if i == len(steps) - 1 else 1.0)
    return total


def uses_closed(m: Map, steps: Iterable[RouteStep], closed: Iterable[int]) -> bool:
    """True if any step after the first runs along a closed hallway."""
    shut = closed_directed(m, closed)
    return any(s.hallway in shut for s in list(steps)[1:])


def format_plan(m: Map, plan: Plan) -> str:
    """The plan as the lines ``hallnav route`` prints."""
    lines = [f"route on map {m.name!r} ({m.hash}) from hallway {plan.start} to hallway {plan.dest}"
             + (f" at {plan.stop_at:.2f}" if plan.stop_at is not None else " (its end)")]
    for i, step in enumerate(plan.steps):
        h = m.directed[step.hallway]
        what = f"then {step.turn}" if step.turn != "none" else (
            f"stop at {step.stop_at:.2f} of it" if step.stop_at is not None else "stop at its end")
        lines.append(f"  {i:2d}. hallway {step.hallway:2d}  {h.start:>2} -> {h.end:<2}  {h.length:6.1f} m  {what}")
    lines.append(f"total {plan.length:.1f} m, {len(plan.steps)} steps")
    return "\n".join(lines)
