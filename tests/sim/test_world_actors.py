"""Pedestrians and furniture: they stay on the walkways, walk, yield, and never walk into the robot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hallnav.shared.mapfile import default_map_path, load_map
from hallnav.sim.actors import Crowd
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
