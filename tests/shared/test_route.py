"""The planner against an independent reference: Floyd–Warshall on random maps."""

from __future__ import annotations

import itertools
import math
import random

import pytest

from hallnav.shared import route as planner
from hallnav.shared.mapfile import load_map, parse_map


def random_map(rng: random.Random) -> dict:
    """A connected random map: a random spanning tree plus a few extra hallways."""
    n = rng.randint(2, 7)
    points = []
    while len(points) < n:
        p = [round(rng.uniform(0, 50), 1), round(rng.uniform(0, 50), 1)]
        if all(math.dist(p, q) > 2.0 for q in points):
            points.append(p)
    edges = set()
    for i in range(1, n):
        edges.add((rng.randrange(i), i))
    for _ in range(rng.randint(0, n)):
        a, b = rng.sample(range(n), 2)
        if (a, b) not in edges and (b, a) not in edges:
            edges.add((a, b))
    ids = rng.sample(range(1, 64), 2 * len(edges))
    hallways = []
    for k, (a, b) in enumerate(sorted(edges)):
        h = {"ids": [ids[2 * k], ids[2 * k + 1]], "from": a + 1, "to": b + 1, "width": 3.0}
        if rng.random() < 0.3:  # a curved one
            mid = [(points[a][0] + points[b][0]) / 2 + rng.uniform(-5, 5),
                   (points[a][1] + points[b][1]) / 2 + rng.uniform(-5, 5)]
            if min(math.dist(mid, points[a]), math.dist(mid, points[b])) > 0.5:
                h["via"] = [mid]
        hallways.append(h)
    first = hallways[0]["ids"][0]
    return {"map": "random", "intersections": [{"id": i + 1, "xy": p} for i, p in enumerate(points)],
            "hallways": hallways, "places": [{"name": "spot", "hallway": first, "at": 0.25}]}


def floyd_warshall(m, closed: set[int]) -> dict[tuple[int, int], float]:
    """dist[a, b]: metres from the start of a to the end of b, both counted in full."""
    ids = sorted(m.directed)
    length = {a: float(sum(math.dist(p, q) for p, q in zip(m.directed[a].polyline, m.directed[a].polyline[1:])))
              for a in ids}
    d = {(a, b): math.inf for a in ids for b in ids}
    for a in ids:
        d[a, a] = length[a]
        for b in ids:
            if b != a and b not in closed and m.directed[b].start == m.directed[a].end:
                d[a, b] = length[a] + length[b]
    for k, i, j in itertools.product(ids, ids, ids):
        if d[i, k] + d[k, j] - length[k] < d[i, j]:
            d[i, j] = d[i, k] + d[k, j] - length[k]
    return d


def check_route(m, plan, start, goal, closed, successors=None, start_at=None, turn_back_m=0.0):
    """The plan is a legal walk with the map's turns; ``successors`` caches m.successors (slow)."""
    successors = successors or {hid: dict(m.successors(hid)) for hid in m.directed}
    steps = plan.steps
    assert steps[0].hallway == start and steps[-1].hallway == goal
    assert steps[-1].turn == "none" and all(s.turn != "none" for s in steps[:-1])
    for a, b in zip(steps, steps[1:]):
        assert b.hallway in successors[a.hallway], f"{b.hallway} does not follow {a.hallway}"
        assert a.turn == successors[a.hallway][b.hallway]
        assert b.hallway not in closed
    assert plan.length == pytest.approx(planner.route_length(m, steps, start_at) + turn_back_m)


def random_case(rng: random.Random):
    """A random map, half the time with some hallways closed: (map, ids, closed, Floyd-Warshall, successors)."""
    m = parse_map(random_map(rng))
    ids = sorted(m.directed)
    closed: set[int] = set()
    if rng.random() < 0.5:
        closed = planner.closed_directed(m, rng.sample(ids, rng.randint(1, max(1, len(ids) // 4))))
    return m, ids, closed, floyd_warshall(m, closed), {hid: dict(m.successors(hid)) for hid in ids}


def test_against_floyd_warshall_on_random_maps():
    rng = random.Random(20261212)
    checked = unreachable = 0
    for _ in range(300):
        m, ids, closed, d, successors = random_case(rng)
        for start in ids:
            for goal in ids:
                if goal == start:
                    plan = planner.plan_route(m, start, goal, closed)
                    assert [s.hallway for s in plan.steps] == [start]
                    continue
                if goal in closed or d[start, goal] == math.inf:
                    with pytest.raises(planner.NoRoute):
                        planner.plan_route(m, start, goal, closed)
                    unreachable += 1
                    continue
                plan = planner.plan_route(m, start, goal, closed)
                check_route(m, plan, start, goal, closed, successors)
                assert plan.length == pytest.approx(d[start, goal])
                checked += 1
        # The place (0.25 along ``first``, so 0.75 along its reverse): the destination hallway counts up to its
        # fraction, from whichever direction is shorter.
        first = m.places["spot"].hallway
        other, length = m.directed[first].reverse_id, m.directed[first].length
        for start in ids:
            best = min(d[start, first] - 0.75 * length, d[start, other] - 0.25 * length)
            if best == math.inf:
                with pytest.raises(planner.NoRoute):
                    planner.plan_route(m, start, "spot", closed)
                continue
            plan = planner.plan_route(m, start, "spot", closed)
            assert (plan.dest, plan.steps[-1].stop_at) in ((first, 0.25), (other, 0.75))
            check_route(m, plan, start, plan.dest, closed, successors)
            assert plan.length == pytest.approx(best)
    assert checked > 3000 and unreachable > 100


def test_places_stop_at_and_length(default_map_path):
    m = load_map(default_map_path)
    plan = planner.plan_route(m, 1, "library")
    assert [(s.hallway, s.turn, s.stop_at) for s in plan.steps] == [(1, "straight", None), (3, "none", 0.6)]
    assert plan.length == pytest.approx(m.directed[1].length + 0.6 * m.directed[3].length)
    same = planner.plan_route(m, 3, "library")
    assert len(same.steps) == 1 and same.steps[0].stop_at == 0.6


def test_closed_hallway_closes_both_directions(default_map_path):
    m = load_map(default_map_path)
    base = planner.plan_route(m, 21, 28)
    assert 25 not in base.hallways and 26 not in base.hallways
    to_plaza = planner.plan_route(m, 4, "plaza")
    assert 25 in to_plaza.hallways
    detour = planner.plan_route(m, 4, "plaza", closed={26})  # 26 is the reverse of 25
    assert 25 not in detour.hallways and detour.length > to_plaza.length
    check_route(m, detour, 4, 29, planner.closed_directed(m, {26}))


def test_errors_name_the_problem(default_map_path):
    m = load_map(default_map_path)
    with pytest.raises(planner.UnknownDestination, match="nowhere"):
        planner.plan_route(m, 1, "nowhere")
    with pytest.raises(planner.UnknownDestination, match="unknown hallway 40"):
        planner.plan_route(m, 1, 40)
    with pytest.raises(planner.UnknownStart, match="hallway 40"):
        planner.plan_route(m, 40, "library")
    with pytest.raises(planner.NoRoute, match="closed"):
        planner.plan_route(m, 1, "plaza", closed={29})
    # The plaza spur is reachable only through intersection 10: closing both ways in cuts it off.
    with pytest.raises(planner.NoRoute, match="no route from hallway 1 to hallway 29"):
        planner.plan_route(m, 1, "plaza", closed={25, 27})


def test_route_cli(default_map_path):
    from hallnav.cli import main
    assert main(["route", str(default_map_path), "1", "library"]) == 0
    assert main(["route", str(default_map_path), "1", "nowhere"]) == 3
    assert main(["route", str(default_map_path), "1", "plaza", "--closed", "25", "27"]) == 5


# --- a known position in the first hallway: partial distances and turning back ---------------------------
def to_point(m, d, closed, src: int, at: float, goal: int, f: float) -> float:
    """Reference metres from fraction ``at`` of ``src`` to fraction ``f`` of ``goal`` (Floyd-Warshall's d)."""
    length = m.directed
    best = (f - at) * length[src].length if src == goal and f >= at else math.inf
    if goal not in closed:
        for p in m.directed:
            if m.directed[p].end == m.directed[goal].start:
                best = min(best, d[src, p] - at * length[src].length + f * length[goal].length)
    return best


def test_start_at_against_floyd_warshall_on_random_maps():
    rng = random.Random(20261216)
    checked = turned = 0
    for _ in range(120):
        m, ids, closed, d, successors = random_case(rng)
        spot = m.places["spot"]
        for start in ids:
            at = rng.choice([0.0, 1.0, round(rng.random(), 3)])
            cost = rng.choice([0.0, 4.0, 30.0])
            back = m.directed[start].reverse_id
            for dest in [*rng.sample(ids, min(4, len(ids))), "spot"]:
                if dest == "spot":
                    arrivals = [(spot.hallway, spot.at), (m.directed[spot.hallway].reverse_id, 1.0 - spot.at)]
                else:
                    arrivals = [(dest, 1.0)]
                best = min(to_point(m, d, closed, start, at, g, fg) for g, fg in arrivals)
                if start not in closed:
                    best = min(best, cost + min(to_point(m, d, closed, back, 1.0 - at, g, fg) for g, fg in arrivals))
                if best == math.inf:
                    with pytest.raises(planner.NoRoute):
                        planner.plan_route(m, start, dest, closed, start_at=at, turn_back_cost_m=cost)
                    continue
                plan = planner.plan_route(m, start, dest, closed, start_at=at, turn_back_cost_m=cost)
                assert plan.steps[0].hallway in (start, back)
                assert plan.start_at == pytest.approx(1.0 - at if plan.turns_back else at)
                check_route(m, plan, plan.steps[0].hallway, plan.dest, closed, successors, plan.start_at,
                            cost if plan.turns_back else 0.0)
                assert plan.length == pytest.approx(best)
                checked += 1
                turned += plan.turns_back
    assert checked > 1000 and turned > 100


def test_start_at_none_is_the_old_count(default_map_path):
    m = load_map(default_map_path)
    old = planner.plan_route(m, 1, "entrance")
    assert old.hallways[0] == 1 and not old.turns_back and old.start_at is None
    assert old.length == pytest.approx(planner.route_length(m, old.steps))   # hallway 1 counted in full


def test_partial_first_hallway(default_map_path):
    m = load_map(default_map_path)
    length = {hid: h.length for hid, h in m.directed.items()}
    plan = planner.plan_route(m, 1, 3, start_at=0.25)
    assert plan.hallways == [1, 3] and plan.length == pytest.approx(0.75 * length[1] + length[3])
    plan = planner.plan_route(m, 1, "library", start_at=0.25)
    assert plan.hallways == [1, 3] and plan.length == pytest.approx(0.75 * length[1] + 0.6 * length[3])
    ahead = planner.plan_route(m, 3, "library", start_at=0.2)   # the place is ahead in this hallway
    assert [(s.hallway, s.stop_at) for s in ahead.steps] == [(3, 0.6)]
    assert ahead.length == pytest.approx(0.4 * length[3]) and ahead.start_at == 0.2


def test_turn_back_when_shorter(default_map_path):
    m = load_map(default_map_path)
    length = {hid: h.length for hid, h in m.directed.items()}
    # 20 % along 1 (intersection 1 -> 2); the entrance is 30 % along 13, which leaves intersection 1.
    plan = planner.plan_route(m, 1, "entrance", start_at=0.2)
    assert plan.turns_back and plan.start == 1 and plan.start_at == pytest.approx(0.8)
    assert plan.hallways == [2, 13] and plan.steps[-1].stop_at == 0.3
    assert plan.length == pytest.approx(planner.TURN_BACK_COST_M + 0.2 * length[1] + 0.3 * length[13])
    assert plan.length == pytest.approx(planner.route_length(m, plan.steps, plan.start_at) + planner.TURN_BACK_COST_M)
    # The library is behind the robot in its own hallway: turn round and stop at 1 - 0.6 of the reverse.
    behind = planner.plan_route(m, 3, "library", start_at=0.8)
    assert [(s.hallway, s.stop_at) for s in behind.steps] == [(4, pytest.approx(0.4))]
    assert behind.length == pytest.approx(planner.TURN_BACK_COST_M + 0.2 * length[3])
    assert "turn back in place into hallway 4" in planner.format_plan(m, behind)


def test_no_turn_back_when_longer(default_map_path):
    m = load_map(default_map_path)
    length = {hid: h.length for hid, h in m.directed.items()}
    plan = planner.plan_route(m, 1, "library", start_at=0.9)
    assert plan.hallways == [1, 3] and not plan.turns_back
    assert plan.length == pytest.approx(0.1 * length[1] + 0.6 * length[3])
    # The same start as in test_turn_back_when_shorter, with a turn that costs more than the way round.
    costly = planner.plan_route(m, 1, "entrance", start_at=0.2, turn_back_cost_m=1000.0)
    assert not costly.turns_back and costly.hallways[0] == 1
    assert costly.length < 1000.0
    assert not planner.plan_route(m, 1, "entrance", start_at=0.2, turn_back_cost_m=math.inf).turns_back


def test_a_place_from_the_reverse_direction(default_map_path):
    m = load_map(default_map_path)
    length = {hid: h.length for hid, h in m.directed.items()}
    # The cafe is 50 % along 10 (8 -> 7): from 9 (7 -> 8) it is half-way along this very hallway.
    plan = planner.plan_route(m, 9, "cafe")
    assert [(s.hallway, s.turn, s.stop_at) for s in plan.steps] == [(9, "none", 0.5)]
    assert plan.dest == 9 and plan.length == pytest.approx(0.5 * length[9])
    # The lab is 40 % along 19 (5 -> 8): from 12 (9 -> 8) turn into 20 (8 -> 5) and stop at 0.6 of it,
    # rather than drive 20 to its end and turn back up 19.
    via = planner.plan_route(m, 12, "lab")
    assert [(s.hallway, s.stop_at) for s in via.steps] == [(12, None), (20, pytest.approx(0.6))] and via.dest == 20
    assert via.length == pytest.approx(length[12] + 0.6 * length[20])
    assert via.length < planner.plan_route(m, 12, 19).length - length[19] * 0.6
    # A hallway destination stays directed.
    assert planner.plan_route(m, 9, 10).hallways == [9, 10]


def test_blocked_and_closed_together(default_map_path):
    """A robot that cannot get through 1 plans from its reverse, with 1 among the closed: no turn back into it."""
    m = load_map(default_map_path)
    blocked, closed = {1}, {17}
    plan = planner.plan_route(m, 2, "library", closed | blocked, start_at=0.1)
    assert plan.hallways[0] == 2 and not plan.turns_back
    assert not set(plan.hallways[1:]) & planner.closed_directed(m, closed | blocked)
    assert planner.plan_route(m, 2, "library", planner.closed_directed(m, closed) | blocked, start_at=0.1) == plan
    with pytest.raises(planner.NoRoute, match="closed"):
        planner.plan_route(m, 2, "library", {3}, start_at=0.1)   # the library's hallway itself
