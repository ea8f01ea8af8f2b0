"""Held-out simulated frames: new poses in the *same* simulated building.

Usage:
    hallnav dataset generate-test --n 600 --seed 9001 --out data/test        # world seed 0, like the demo
    hallnav dataset generate-test --n 300 --seed 73313 --world-seed 0 --out /tmp/t

``hallnav dataset generate --seed S`` draws both the building's appearance and
the poses from S, so a "new seed" there is a new building — a localisation
network, like paper A's, learns one building and cannot be tested on another.
This command keeps the world of ``--world-seed`` (the training set's, 0 by
default, which is also the world ``hallnav demo`` and ``hallnav sim`` build)
and draws poses, crowds and lighting from ``--seed``.
"""

from __future__ import annotations

import time
from pathlib import Path


def generate_heldout(map_path: str | Path, out: str | Path, n: int, seed: int, world_seed: int = 0,
                     workers: int = 1, overwrite: bool = False, dense: bool = False) -> tuple[Path, float]:
    """Render ``n`` frames of world ``world_seed`` at poses drawn from ``seed`` (with ``dense``, with dense
    labels too, as ``hallnav dataset generate --dense-labels``); returns (folder, fps)."""
    from hallnav.shared.camera import CameraModel
    from hallnav.shared.dataset_writer import DatasetWriter
    from hallnav.shared.mapfile import load_map
    from hallnav.shared.progress import Progress
    from hallnav.sim.collect import APPROACH_SHARE, make_frames, plan_samples

    map_ = load_map(map_path)
    camera = CameraModel()
    specs = plan_samples(map_, n, seed, 0.5, APPROACH_SHARE)
    extra = {"generator": {"world_seed": world_seed, "pose_seed": seed, "pedestrians_share": 0.5,
                           "approach_share": APPROACH_SHARE}}
    t0 = time.monotonic()
    with Progress(n, f"generate {Path(out).name}", unit="frames") as bar, \
            DatasetWriter(out, map=map_, camera=camera, seed=seed, source="sim", overwrite=overwrite,
                          extra=extra) as writer:
        for jpeg, labels, meta, pose, frame_dense in make_frames(map_path, world_seed, specs, workers, camera, dense):
            writer.add_encoded(jpeg, labels, meta, pose=pose, dense=frame_dense)
            bar.update()
    return Path(out), n / max(time.monotonic() - t0, 1e-9)
