"""Simulator benchmark: frames rendered *and labelled* per second at 640x360 on ONE core.

Pins OpenCV, OpenMP and BLAS to one thread, builds the world (timed
separately), then renders frames along the hallways with walking pedestrians
and random lighting, each with its semantic buffer and all four labels, as a
dataset generator would. Prints world build time, frames/s, ms per frame
(median and 95th percentile) and, separately, the 1080p UYVY conversion.

Example:
    hallnav bench sim --frames 500
"""

from __future__ import annotations

import os
import platform
import sys
import time


def _one_core() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
        os.environ[var] = "1"
    import cv2

    cv2.setNumThreads(1)


def run(args) -> int:
    from hallnav.shared.cpu import machine_line
    from hallnav.shared.errors import CommandError

    if args.frames < 1:
        raise CommandError(f"--frames must be >= 1, got {args.frames}")
    if args.pedestrians < 0:
        raise CommandError(f"--pedestrians must be >= 0, got {args.pedestrians}")
    _one_core()
    import numpy as np

    from hallnav.shared.mapfile import MapError, default_map_path, load_map
    from hallnav.sim.lighting import Lighting
    from hallnav.sim.render import rgb_to_uyvy_1080p
    from hallnav.sim.simulation import Simulation

    try:
        m = load_map(args.map or default_map_path())
    except MapError as exc:
        raise CommandError(str(exc)) from None
    t0 = time.perf_counter()
    sim = Simulation(m, seed=args.seed, pedestrians=args.pedestrians)
    build_s = time.perf_counter() - t0
    rng = np.random.default_rng(args.seed)
    ids = sorted(m.directed)
    poses = []
    for i in range(args.frames):
        hid = ids[i % len(ids)]
        poses.append(sim.world.pose_at(hid, float(rng.uniform(0.05, 0.95)), float(rng.uniform(-0.5, 0.5)),
                                       float(rng.uniform(-0.5, 0.5))))
    lights = [Lighting.random(rng) for _ in range(16)]
    renderer = sim.renderer
    for light in lights:  # warm the per-world caches (sky, sun shadows) that a long run reuses
        renderer.render(poses[0], sim.crowd.obstacles(), light, rng)
    times = []
    start = time.perf_counter()
    cpu0 = time.process_time()
    for i, pose in enumerate(poses):
        t = time.perf_counter()
        sim.crowd.step(0.05)
        renderer.render(pose, sim.crowd.obstacles(), lights[i % len(lights)], rng)
        times.append(time.perf_counter() - t)
        if sys.stderr.isatty() and i % 20 == 0:
            print(f"\r{i}/{len(poses)}", end="", file=sys.stderr)
    total = time.perf_counter() - start
    cpu = time.process_time() - cpu0
    if sys.stderr.isatty():
        print("\r", end="", file=sys.stderr)
    ms = np.array(times) * 1000
    cam = renderer.camera
    print(f"hallnav bench sim: map {m.name} ({len(m.directed)} directed hallways), seed {args.seed}, "
          f"{args.pedestrians} pedestrians + {len(sim.crowd.static)} furniture, {cam.width}x{cam.height}, "
          f"{cam.hfov_deg:g} deg HFOV")
    print(f"{machine_line()}; python {platform.python_version()}, 1 thread (cv2/OMP/BLAS)")
    print(f"world build: {build_s:.2f} s ({len(sim.world.walls)} wall segments, {len(sim.world.rails)} rail segments)")
    print(f"frames: {len(poses)} in {total:.2f} s = {len(poses) / total:.1f} frames/s wall clock "
          f"(median {np.median(ms):.1f} ms, p95 {np.percentile(ms, 95):.1f} ms per frame, render + semantic + labels); "
          f"{len(poses) / max(cpu, 1e-9):.1f} frames per CPU-second")
    if not args.no_uyvy:
        frame = renderer.render(poses[0], sim.crowd.obstacles(), lights[0], rng)
        t = time.perf_counter()
        n = 20
        for _ in range(n):
            rgb_to_uyvy_1080p(frame.rgb)
        print(f"rgb -> 1920x1080 UYVY: {(time.perf_counter() - t) / n * 1000:.1f} ms per frame (optional path)")
    return 0
