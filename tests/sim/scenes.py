"""Scenes the simulator tests share: a plain corridor map and a light without noise."""

from hallnav.shared.mapfile import parse_map
from hallnav.sim.lighting import Lighting
from hallnav.sim.render import Renderer
from hallnav.sim.world import World

CORRIDOR = {"map": "corridor", "intersections": [{"id": 1, "xy": [0.0, 0.0]}, {"id": 2, "xy": [12.0, 0.0]}],
            "hallways": [{"ids": [1, 2], "from": 1, "to": 2, "width": 3.0}]}
CLEAN = Lighting(noise_sigma=0.0)


def scene(map_) -> tuple[World, Renderer]:
    """The world of ``map_`` (world seed 0) and its renderer."""
    w = World.from_map(map_, seed=0)
    return w, Renderer(w)


def corridor_scene() -> tuple[World, Renderer]:
    return scene(parse_map(CORRIDOR))
