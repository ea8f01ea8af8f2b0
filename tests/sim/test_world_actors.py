"""Pedestrians and furniture: they stay on the walkways, walk, yield, never walk into the robot, and leave
a way through (unless a hallway is blocked on purpose); generated maps build worlds."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from scenes import CORRIDOR  # tests/sim/scenes.py

from hallnav.shared.mapfile import default_map_path, load_map, parse_map
from hallnav.sim.actors import Crowd
from hallnav.sim.simulation import WALKER_CLEARANCE_M, Simulation
from hallnav.sim.world import World


@pytest.fixture(scope="module")
def world():
    return World.from_map(load_map(default_map_path()), seed=1)


def test_crowd_walks_on_walkways_and_keeps_clear_of_the_robot(world):
    crowd = Crowd(world, np.random.default_rng(4), n=20, furniture=4)
    assert len(crowd.pedestrians) == 20 and len(crowd.static) >= 4
    sizes = {(round(p.height, 2), p.shirt) for p in crowd.pedestrians}
    assert len(sizes) == 20  # different sizes and clothing
    robot = (np.array(world.pose_at(9, 0.5)[:2]), 0.4)
    crowd.pedestrians = [p for p in crowd.pedestrians if math.hypot(*(p.xy - robot[0])) > robot[1] + p.radius]
    walkers = [p for p in crowd.pedestrians if p.walking]
    start = [p.xy.copy() for p in walkers]
    travelled = np.zeros(len(walkers))
    for _ in range(300):
        crowd.step(0.1, avoid=[robot])
        for k, p in enumerate(walkers):
            travelled[k] += math.hypot(*(p.xy - start[k]))
            start[k] = p.xy.copy()
            assert world.is_walkable(p.xy)
            assert math.hypot(*(p.xy - robot[0])) >= robot[1] + p.radius
    assert np.median(travelled) > 15.0  # 30 s of walking at 0.7..1.5 m/s, with some waiting
    for ob in crowd.static:
        assert world.is_free(ob.xy, ob.radius * 0.5)


def test_a_walker_beside_the_robot_keeps_clear_of_where_it_is_going():
    """Walkers move first in a step. Level with the robot, out of its camera's view, a walker that kept
    clear only of where it was would let it close the gap by a step's travel as it veers toward her."""
    sim = Simulation(parse_map(CORRIDOR), seed=0, pedestrians=0, furniture=0, start=(1, 0.2))
    th = sim.body.pose[2]
    ped = sim.crowd.spawn_in_front_of(sim.body.pose, 0.05, lateral=-0.75, walking=True, radius=0.2)
    info = sim.world.locate((ped.xy[0], ped.xy[1], th))   # walking the robot's way, at its speed
    ped.hallway, ped.s, ped.lateral, ped.heading, ped.speed = info.hallway, info.s, info.lateral, th, 0.8
    gaps = []
    for _ in range(20):
        before = ped.xy.copy()
        sim.step(0.8, -0.15, 0.15)
        if not np.array_equal(before, ped.xy):   # a step she walked: where both ended, she kept clear
            gaps.append(math.hypot(*(ped.xy - sim.body.pose[:2])) - sim.body.config.radius_m - ped.radius)
    assert len(gaps) >= 10 and ped.blocked   # she walked beside it, then gave way
    assert min(gaps) >= WALKER_CLEARANCE_M - 1e-3


def test_spawn_in_front_and_bad_arguments(world):
    crowd = Crowd(world, np.random.default_rng(0), n=0, furniture=0)
    pose = world.pose_at(1, 0.3)
    ped = crowd.spawn_in_front_of(pose, 2.0, lateral=0.5)
    assert ped.xy == pytest.approx([pose[0] + 2.0 * math.cos(pose[2]) - 0.5 * math.sin(pose[2]),
                                    pose[1] + 2.0 * math.sin(pose[2]) + 0.5 * math.cos(pose[2])])
    assert crowd.obstacles() == [ped]
    with pytest.raises(ValueError, match="distance"):
        crowd.spawn_in_front_of(pose, -1.0)
    with pytest.raises(ValueError, match="unknown static obstacle kind 'sofa'"):
        crowd.add_static((0, 0), "sofa")
    with pytest.raises(ValueError, match="pedestrian count"):
        Crowd(world, n=-1)
    with pytest.raises(ValueError, match="dt"):
        crowd.step(math.nan)


@functools.cache
def _cross_sections(m) -> list:
    """Per physical hallway: (hallway, centre points, tangents, normals) every 5 cm outside the squares."""
    out = []
    for h in m.hallways:
        d = m.directed[h.ids[0]]
        ss = np.arange(m.intersection_radius(h.start), d.length - m.intersection_radius(h.end), 0.05)
        heads = np.array([d.heading_at(s) for s in ss])
        u = np.stack([np.cos(heads), np.sin(heads)], 1)
        out.append((h, np.array([d.point_at(s) for s in ss]), u, np.stack([-u[:, 1], u[:, 0]], 1)))
    return out


def _narrowest(m, static) -> float:
    """The narrowest widest-free-gap over every hallway cross-section outside the intersection squares,
    found independently of actors.py: cross-sections every 5 cm, each sampled every 1 cm across."""
    if not static:
        return math.inf
    xy = np.array([o.xy for o in static])
    rad = np.array([o.radius for o in static])
    worst = math.inf
    for h, pts, u, n in _cross_sections(m):
        rel = xy[None] - pts[:, None]
        along = np.einsum("skc,sc->sk", rel, u)
        lat = np.einsum("skc,sc->sk", rel, n)
        rows = np.flatnonzero(np.any((np.abs(along) < rad) & (np.abs(lat) < h.width / 2 + rad), axis=1))
        t = np.arange(-h.width / 2, h.width / 2 + 1e-9, 0.01)
        for k in rows:
            probe = pts[k] + t[:, None] * n[k]
            blocked = np.any(np.hypot(*(probe[:, None] - xy[None]).transpose(2, 0, 1)) < rad, axis=1)
            walls = np.flatnonzero(np.concatenate([[True], blocked, [True]]))
            best = int(np.max(np.diff(walls) - 1))  # longest run of free samples
            worst = min(worst, (best - 1) * 0.01 if best else 0.0)
    return worst


@pytest.fixture(scope="module")
def campus(tmp_path_factory):
    from hallnav.shared.mapgen import generate_yaml

    path = tmp_path_factory.mktemp("campus") / "campus4.yaml"
    path.write_text(generate_yaml(4))
    return World.from_map(load_map(path), seed=0)


def test_furniture_always_leaves_a_passage(world, campus):
    narrow_without = 0
    for w in (world, campus):
        for seed in range(20):
            crowd = Crowd(w, np.random.default_rng(seed), n=0, furniture=6)
            assert sum(o.kind == "table" for o in crowd.static) == 6
            assert _narrowest(w.map, crowd.static) >= 1.2 - 0.02, (w.map.name, seed)
            unchecked = Crowd(w, np.random.default_rng(seed), n=0, furniture=6, min_passage_m=0.0)
            narrow_without += _narrowest(w.map, unchecked.static) < 1.2 - 0.02
    assert narrow_without >= 2  # without the rule, some of these very worlds are squeezed
    with pytest.raises(ValueError, match="min_passage_m"):
        Crowd(world, n=0, min_passage_m=-1.0)


def test_a_slalom_is_fine_a_squeeze_is_not(world):
    crowd = Crowd(world, np.random.default_rng(0), n=0, furniture=0)
    d = world.map.directed[1]  # 3.0 m wide, straight along +x from (0, 0)
    assert d.width == 3.0 and crowd.passage_width(1, 6.0) == pytest.approx(3.0)
    crowd.add_static((6.0, 0.65), "table", 0.5)  # left side: leaves 1.65 m on the right
    assert crowd.passage_width(1, 6.0) == pytest.approx(1.65)
    assert crowd._keeps_passage([(np.array([8.0, -0.65]), 0.5)])  # right side, 2 m on: a slalom
    assert not crowd._keeps_passage([(np.array([7.2, -0.65]), 0.5)])  # 1.2 m on: its diagonal gap is 0.77 m
    assert not crowd._keeps_passage([(np.array([6.4, -0.65]), 0.5)])  # overlapping the first: 0.6 m left
    assert not Crowd(world, n=0, furniture=0, min_passage_m=3.1)._keeps_passage([(np.array([6.0, 0.0]), 0.1)])


def test_block_hallway_lets_nothing_past(world):
    from hallnav.sim.body import RobotBody

    crowd = Crowd(world, np.random.default_rng(2), n=30, furniture=0)
    state = crowd.rng.bit_generator.state
    row = crowd.block_hallway(13, 7.0)  # hallway 13: 14 m north from intersection 1, 3.0 m wide
    assert crowd.rng.bit_generator.state == state  # the crowd's random stream is left as it was
    assert len(row) >= 4 and all(any(o is s for s in crowd.static) for o in row)
    assert crowd.passage_width(13, 7.0) == 0.0 and crowd.passage_width(14, 7.0) == 0.0
    assert all(math.hypot(*(p.xy - o.xy)) >= p.radius + o.radius for p in crowd.pedestrians for o in row)
    for lateral in np.linspace(-1.15, 1.15, 9):  # drive straight at the row, anywhere across the hallway
        body = RobotBody(world, world.pose_at(13, 3.0 / 14.0, lateral=float(lateral)))
        for _ in range(100):
            if body.step(1.0, 0.0, 0.1, crowd.static).collision:
                break
        assert body.collided and body.last_hit == "table", lateral
        assert world.locate(body.pose).s < 7.0
    with pytest.raises(ValueError, match="unknown hallway 99"):
        crowd.block_hallway(99, 5.0)
    with pytest.raises(ValueError, match="outside its intersection squares"):
        crowd.block_hallway(13, 0.5)


@pytest.mark.parametrize("seed", [0, 1, 2, *(pytest.param(s, marks=pytest.mark.slow) for s in range(3, 10))])
def test_generated_maps_build_worlds(tmp_path, seed):
    from hallnav.shared.mapgen import generate_yaml

    path = tmp_path / "campus.yaml"
    path.write_text(generate_yaml(seed))
    m = load_map(path)
    w = World.from_map(m, seed)
    assert len(w.walls) > 0
    for iid, inter in m.intersections.items():
        assert w.is_walkable(inter.xy) and w.locate((*inter.xy, 0.0)).intersection_id == iid
    for hid in m.directed:
        info = w.locate(w.pose_at(hid, 0.5))
        assert info.hallway == hid, (seed, hid, info)
    crowd = Crowd(w, np.random.default_rng(seed), n=10, furniture=6)
    assert sum(o.kind == "table" for o in crowd.static) >= 1
    assert _narrowest(m, crowd.static) >= 1.2 - 0.02
