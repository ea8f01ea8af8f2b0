"""Fixtures of the simulator tests: the corridor and the default building, each rendered by one Renderer."""

import pytest
from scenes import corridor_scene, scene

from hallnav.shared.mapfile import load_map
from hallnav.shared.paths import shipped


@pytest.fixture(scope="module")
def corridor():
    return corridor_scene()


@pytest.fixture(scope="module")
def default():
    return scene(load_map(shipped("deploy/maps/default.yaml")))
