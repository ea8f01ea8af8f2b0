"""The renderer's bytes are frozen: frames hash to values recorded from the renderer before its speed-ups.

A dataset is only reproducible if the same seed gives the same bytes, so a
change that makes the renderer faster must not move a single pixel or label.
The frames below cover walls, floor, soffits, handrails, pedestrians and
furniture, sun shadows and overcast, noise and vignette; a hash covers the
RGB, the semantic buffer and all four labels (and the depth, for one frame).

The hashes were recorded with numpy 2.4 and OpenCV 5.1 on x86-64: other
versions may round a float differently, so there the test is skipped, not
failed. To re-record after an intended change of the picture, run this file
with HALLNAV_RECORD_GOLDEN=1 and paste what it prints into GOLDEN.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform

import numpy as np
import pytest

from hallnav.shared.mapfile import default_map_path, load_map
from hallnav.sim.actors import Crowd
from hallnav.sim.lighting import Lighting
from hallnav.sim.render import Renderer
from hallnav.sim.world import World

RECORDED_WITH = ("2.4", "5.1", "x86_64")  # numpy, OpenCV, machine

# (hallway, fraction along, lateral, heading offset, lighting, with depth)
FRAMES = [
    (1, 0.30, 0.2, 0.10, Lighting(time_of_day=9.0, noise_sigma=3.0, shadow=0.8, vignette=0.3), False),
    (4, 0.55, -0.3, -0.25, Lighting(time_of_day=16.5, brightness=0.7, colour_temperature_k=4200, shadow=0.0), False),
    (7, 0.80, 0.0, 0.40, Lighting(time_of_day=12.0, noise_sigma=6.0, shadow=1.0, vignette=0.1), False),
    (12, 0.15, 0.4, -0.45, Lighting(time_of_day=18.5, noise_sigma=0.0, shadow=0.4, vignette=0.0), False),
    (21, 0.65, -0.1, 0.05, Lighting(time_of_day=7.5, noise_sigma=1.5, shadow=0.6, vignette=0.2), False),
    (10, 0.45, 0.1, 0.00, Lighting(time_of_day=11.0, noise_sigma=2.0), True),
]

GOLDEN = [
    "d9e1253aca80ca35552b7f8e72ecb2337f15de8f2dcec167949c1aed9adcf8fd",
    "196386be42845900d89b0136f09701e79018e26010af61a86892b54f0807a25e",
    "9425b0a9e63b0b666002f399864a7efecedda1b68ef9d13a4b0c0f390eaeea2e",
    "229bf6253cfa88e831cede6ecac6a2a2f367eb20bdd4adc147c424c5feb56448",
    "43d744d434666ec1a13ec82fa6a77796dd8538980921895c0fb37260b3ed08e8",
    "920d4874f7ab8e379069c030fabd47eabe2923b723befc412b18e45f50a66c9f",
]


def _frame_hashes() -> list[str]:
    m = load_map(default_map_path())
    world = World.from_map(m, seed=3)
    crowd = Crowd(world, np.random.default_rng(11), n=24, furniture=10)
    renderer = Renderer(world)
    out = []
    for k, (hid, frac, lat, dth, light, with_depth) in enumerate(FRAMES):
        pose = world.pose_at(hid, frac, lat, dth)
        crowd.step(0.05)
        f = renderer.render(pose, crowd.obstacles(), light, np.random.default_rng(k), with_depth=with_depth)
        h = hashlib.sha256(f.rgb.tobytes() + f.semantic.tobytes())
        lab = f.labels
        h.update(json.dumps([lab.hallway, lab.intersection, lab.goal, lab.driveable.tolist()]).encode())
        if f.depth is not None:
            h.update(f.depth.tobytes())
        out.append(h.hexdigest())
    return out


def _versions() -> tuple[str, str, str]:
    import cv2

    return (".".join(np.__version__.split(".")[:2]), ".".join(cv2.__version__.split(".")[:2]), platform.machine())


@pytest.mark.skipif(_versions() != RECORDED_WITH and not os.environ.get("HALLNAV_RECORD_GOLDEN"),
                    reason=f"golden frames recorded with numpy/OpenCV/machine {RECORDED_WITH}, not {_versions()}")
def test_frames_match_the_recorded_bytes():
    got = _frame_hashes()
    if os.environ.get("HALLNAV_RECORD_GOLDEN"):
        print("GOLDEN = [\n" + "".join(f'    "{h}",\n' for h in got) + "]")
        return
    assert got == GOLDEN, "rendered bytes changed: frames " + ", ".join(
        str(k) for k, (a, b) in enumerate(zip(got, GOLDEN)) if a != b)
