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


def check_route(m, plan, start, goal, closed, successors=None):
    """The plan is a legal walk with the map's turns; ``successors`` caches m.successors (slow)."""
    successors = successors or {hid: dict(m.successors(hid)) for hid in m.directed}
    steps = plan.steps
    assert steps[0].hallway == start and steps[-1].hallway == goal
    assert steps[-1].turn == "none" and all(s.turn != "none" for s in steps[:-1])
    for a, b in zip(steps, steps[1:]):
        assert b.hallway in successors[a.hallway], f"{b.hallway} does not follow {a.hallway}"
        assert a.turn == successors[a.hallway][b.hallway]
        assert b.hallway not in closed
    assert plan.length == pytest.approx(planner.route_length(m, steps))


def test_against_floyd_warshall_on_random_maps():
    rng = random.Random(20261212)
    checked = unreachable = 0
    for _ in range(300):
        m = parse_map(random_map(rng))
        ids = sorted(m.directed)
        closed: set[int] = set()
        if rng.random() < 0.5:
            closed = planner.closed_directed(m, rng.sample(ids, rng.randint(1, max(1, len(ids) // 4))))
        d = floyd_warshall(m, closed)
        successors = {hid: dict(m.successors(hid)) for hid in ids}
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
        # The place: the destination hallway counts up to its fraction.
        first = m.places["spot"].hallway
        for start in ids:
            if start != first and d[start, first] < math.inf and first not in closed:
                plan = planner.plan_route(m, start, "spot", closed)
                assert plan.steps[-1].stop_at == 0.25
                assert plan.length == pytest.approx(d[start, first] - 0.75 * m.directed[first].length)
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
