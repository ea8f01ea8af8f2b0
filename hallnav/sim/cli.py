"""Simulator commands: ``hallnav bench sim``.

Usage:
    hallnav bench sim                      # 300 frames at 640x360 on one core
    hallnav bench sim --frames 1000 --pedestrians 20 --map deploy/maps/default.yaml

The dataset commands (``hallnav dataset ...``) live in hallnav/sim/dataset_cli.py
and are registered from here when that module exists.
"""

from __future__ import annotations


def register(groups) -> None:
    from hallnav.sim import bench

    p = groups["bench"].add_parser(
        "sim", help="simulator: frames rendered and labelled per second (one core)",
        description=bench.__doc__, formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=300, help="frames to render (default 300)")
    p.add_argument("--map", default=None, help="map file (default: deploy/maps/default.yaml)")
    p.add_argument("--seed", type=int, default=0, help="world and crowd seed (default 0)")
    p.add_argument("--pedestrians", type=int, default=12, help="pedestrians in the world (default 12)")
    p.add_argument("--no-uyvy", action="store_true", help="skip the separate 1080p UYVY conversion timing")
    p.set_defaults(func=bench.run)
    try:
        from hallnav.sim import dataset_cli
    except ModuleNotFoundError as exc:
        if exc.name != "hallnav.sim.dataset_cli":
            raise
    else:
        dataset_cli.register(groups)
