"""Simulated data collection the way paper A collects real data (§3.1, §3.3).

Usage:
    hallnav dataset generate --map deploy/maps/default.yaml --n 6000 --seed 1 --out data/sim-train
    hallnav dataset generate --n 20 --seed 7 --out /tmp/tiny --workers 2 --pedestrians-share 0.3

Paper A drives the robot down every hallway, steering up to 30 degrees off the
hallway axis, with and without pedestrians, at several times of day. Here the
same is a *plan* of poses, drawn from the seed alone (``plan_samples``):

* every directed hallway gets the same number of frames (±1), so the
  localisation classes are balanced;
* along a hallway, arclength is uniform over the part outside the two
  intersection areas; a share of frames (``approach_share``) is instead drawn
  close to the hallway's end, from 1.2 m before the intersection marker to
  0.8 m past it (measured at the robot's front, as ``World.locate`` labels
  it), so the intersection task sees positives, the 40 cm buffer and near
  negatives; the labels themselves come from the renderer / ``World.locate``;
* lateral offset is uniform within the walkway minus the robot radius,
  heading uniform within ±30 degrees of the local hallway axis;
* a share of frames (``pedestrians_share``, stratified per hallway) has
  pedestrians, sometimes tables and chairs, placed in front of the robot, the
  first one close and near the centre line so that it occludes the boundary;
* every frame draws its own lighting (``Lighting.random``);
* each frame's ``pose`` says where it was taken: x, y, theta, and for paper
  B's positioning the directed hallway, metres along it and its block;
* with ``dense`` (``--dense-labels``) each frame also gets paper B's dense
  labels (render_labels.DenseLabels, stored as dataset_dense.py describes):
  the class map at 640x360, the depth at 320x180 (``DEPTH_STEP``) and the
  object boxes. Without it the dataset is byte for byte what it was.

Each frame has its own random generator derived from ``(seed, index)``, so the
output does not depend on the number of workers and the same seed gives the
same bytes.
"""

from __future__ import annotations

import math
import multiprocessing
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hallnav.shared.dataset import encode_jpeg
from hallnav.shared.dataset_dense import EncodedDense, encode_dense
from hallnav.shared.dataset_writer import DatasetWriter
from hallnav.shared.progress import Progress

ROBOT_RADIUS_M = 0.30
MAX_HEADING_DEG = 30.0          # paper A: images more than 30 degrees off-axis are not collected
APPROACH_BEFORE_M = 1.2         # approach zone: this far before the marker ...
APPROACH_AFTER_M = 0.8          # ... to this far past it ("slightly after that location")
APPROACH_SHARE = 0.35
DEPTH_STEP = 2                  # dense labels: the depth image keeps every 2nd row and column (320x180)


@dataclass(frozen=True)
class SampleSpec:
    """One planned frame: where the robot stands and what is around it."""

    index: int
    hallway: int                # directed hallway the pose is drawn on
    s: float                    # arclength along it, metres from its start intersection centre
    lateral: float              # metres, + = left of the centre line
    heading_offset_deg: float   # off the local hallway axis, + = turned left
    zone: str                   # "hallway" (uniform along) or "approach" (near the end marker)
    pedestrians: bool
    seed: int                   # this frame's own random stream


def frame_seed(seed: int, index: int) -> int:
    """A 63-bit seed for frame ``index``, independent of how frames are split across workers."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(2, np.uint64)[0] >> np.uint64(1))


def marker_s(map_, hallway_id: int) -> float:
    """Arclength of the intersection marker at the end of a directed hallway.

    The marker is the edge of the end intersection's square area
    (``Map.intersection_radius``); ``World.locate`` has the final word on the
    label, this only aims the approach-zone samples at it.
    """
    dh = map_.directed[hallway_id]
    return dh.length - map_.intersection_radius(dh.end)


def _stratified(k: int, share: float) -> bool:
    """True for the visits k = 0, 1, 2 ... that make the running share closest to ``share``."""
    return math.floor((k + 1) * share + 1e-9) > math.floor(k * share + 1e-9)


def plan_samples(map_, n: int, seed: int, pedestrians_share: float = 0.5, approach_share: float = APPROACH_SHARE,
                 robot_radius: float = ROBOT_RADIUS_M, max_heading_deg: float = MAX_HEADING_DEG) -> list[SampleSpec]:
    """The poses of a dataset of ``n`` frames, balanced across directed hallways."""
    if n < 1:
        raise ValueError(f"--n must be >= 1, got {n}")
    for name, v in (("pedestrians share", pedestrians_share), ("approach share", approach_share)):
        if not 0.0 <= v <= 1.0:
            raise ValueError(f"{name} must be in 0..1, got {v}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5A3C]))
    ids = sorted(map_.directed)
    order: list[int] = []
    while len(order) < n:  # each cycle visits every hallway once, in a fresh order
        order.extend(int(h) for h in rng.permutation(ids))
    visits: dict[int, int] = {}
    phase = {h: float(rng.random()) for h in ids}  # so hallways don't all start with the same stratum
    specs = []
    for index in range(n):
        h = order[index]
        k = visits.get(h, 0)
        visits[h] = k + 1
        dh = map_.directed[h]
        r_start = map_.intersection_radius(dh.start)
        m = marker_s(map_, h)
        approach = _stratified(k + int(phase[h] * 7), approach_share)
        if approach:  # the label follows the robot's front, which is robot_radius ahead of the centre
            s = rng.uniform(m - APPROACH_BEFORE_M, m + APPROACH_AFTER_M) - robot_radius
        else:
            lo, hi = r_start + robot_radius, m - robot_radius
            s = rng.uniform(lo, hi) if hi > lo else 0.5 * (lo + hi)
        half = max(dh.width / 2.0 - robot_radius, 0.0)
        specs.append(SampleSpec(
            index=index, hallway=h, s=float(s),
            lateral=float(rng.uniform(-half, half)),
            heading_offset_deg=float(rng.uniform(-max_heading_deg, max_heading_deg)),
            zone="approach" if approach else "hallway",
            pedestrians=_stratified(k + int(phase[h] * 11), pedestrians_share),
            seed=frame_seed(seed, index)))
    return specs


# ---------------------------------------------------------------- rendering


class FrameMaker:
    """Builds the world and renderer once (per process) and turns specs into labelled frames."""

    def __init__(self, map_path: str | Path, seed: int, camera: Any = None):
        from hallnav.shared.camera import CameraModel
        from hallnav.shared.mapfile import load_map
        from hallnav.sim.render import Renderer
        from hallnav.sim.world import World

        self.map = load_map(map_path)
        self.camera = camera if camera is not None else CameraModel()
        self.world = World.from_map(self.map, seed=seed)
        self.renderer = Renderer(self.world, self.camera)

    def pose_of(self, spec: SampleSpec) -> tuple[tuple[float, float, float], float]:
        """(pose, lateral used) of a spec, nudged toward the centre line if it would stand in an obstacle."""
        dh = self.map.directed[spec.hallway]
        lateral = spec.lateral
        for _ in range(8):
            p = dh.point_at(spec.s)
            axis = dh.heading_at(spec.s)
            x = float(p[0] - math.sin(axis) * lateral)
            y = float(p[1] + math.cos(axis) * lateral)
            if self.world.is_free((x, y), ROBOT_RADIUS_M):
                break
            lateral *= 0.5
        theta = axis + math.radians(spec.heading_offset_deg)
        return (x, y, math.atan2(math.sin(theta), math.cos(theta))), lateral

    def _ahead(self, pose, distance: float, lateral: float) -> np.ndarray:
        x, y, th = pose
        return np.array([x + distance * math.cos(th) - lateral * math.sin(th),
                         y + distance * math.sin(th) + lateral * math.cos(th)])

    def _spot_in_front(self, crowd, pose, radius: float, rng: np.random.Generator, near: bool,
                       width: float) -> tuple[float, float] | None:
        """(distance, lateral) of a free spot ahead; ``near``: close and near the axis, to occlude."""
        taken = [(o.xy, o.radius) for o in crowd.obstacles()]
        closest = ROBOT_RADIUS_M + radius + 0.2
        for _ in range(12):
            if near:
                dist, lat = float(rng.uniform(closest, closest + 3.0)), float(rng.uniform(-0.6, 0.6))
            else:
                dist, lat = float(rng.uniform(closest, 14.0)), float(rng.uniform(-width / 2, width / 2))
            p = self._ahead(pose, dist, lat)
            if not self.world.is_free(p, radius):
                continue
            if any(math.hypot(p[0] - q[0], p[1] - q[1]) < radius + r + 0.1 for q, r in taken):
                continue
            return dist, lat
        return None

    def obstacles_for(self, pose, spec: SampleSpec, rng: np.random.Generator) -> list:
        """Pedestrians (facing toward, away or across), in half the frames a table with chairs and in
        a third a lone chair close ahead, in front of the robot.

        The first pedestrian stands close to the robot's axis, so it cuts the
        driveable boundary (paper A's frames "with pedestrians"); the others
        and the furniture are anywhere ahead on the walkway.
        """
        if not spec.pedestrians:
            return []
        from hallnav.sim.actors import Crowd

        width = self.map.directed[spec.hallway].width
        crowd = Crowd(self.world, rng=rng, n=0, furniture=0)
        for k in range(1 + int(rng.integers(0, 4))):
            spot = self._spot_in_front(crowd, pose, 0.3, rng, near=k == 0, width=width)
            if spot is not None:
                ped = crowd.spawn_in_front_of(pose, distance=spot[0], lateral=spot[1], walking=False)
                # Coming toward the robot, walking away from it, or standing at an angle.
                ped.heading = float(pose[2] + rng.choice([math.pi, 0.0, rng.uniform(-math.pi, math.pi)])
                                    + rng.normal(0.0, 0.2))
        if rng.random() < 0.5:
            spot = self._spot_in_front(crowd, pose, 1.0, rng, near=rng.random() < 0.5, width=width)
            if spot is not None:
                c = self._ahead(pose, *spot)
                r = float(rng.uniform(0.35, 0.5))
                crowd.add_static(c, "table", r)
                colour = tuple(int(v) for v in rng.integers(30, 230, 3))
                a0 = float(rng.uniform(-math.pi, math.pi))
                for j in range(int(rng.integers(1, 4))):
                    a = a0 + j * math.pi / 2
                    p = c + (r + 0.22) * np.array([math.cos(a), math.sin(a)])
                    if self.world.is_free(p, 0.2):
                        crowd.add_static(p, "chair", 0.22, 0.88, colour, heading=a + math.pi)
        if rng.random() < 0.3:
            # A lone chair close ahead: small, low and open below the seat, the obstacle the
            # closed loop hit most often before these frames were added.
            spot = self._spot_in_front(crowd, pose, 0.22, rng, near=True, width=width)
            if spot is not None:
                colour = tuple(int(v) for v in rng.integers(30, 230, 3))
                crowd.add_static(self._ahead(pose, *spot), "chair", 0.22, 0.88, colour,
                                 heading=float(rng.uniform(-math.pi, math.pi)))
        return crowd.obstacles()

    def make(self, spec: SampleSpec) -> tuple[np.ndarray, dict, dict, dict]:
        """(rgb, labels, meta, pose) of one planned frame."""
        return self._make(spec, False)[:4]

    def make_dense(self, spec: SampleSpec) -> tuple[np.ndarray, dict, dict, dict, Any]:
        """(rgb, labels, meta, pose, dense) of one planned frame: ``make``'s, the same bytes, and its
        ``render_labels.DenseLabels``."""
        return self._make(spec, True)

    def _make(self, spec: SampleSpec, dense: bool) -> tuple[np.ndarray, dict, dict, dict, Any]:
        from hallnav.sim.lighting import Lighting

        rng = np.random.default_rng(spec.seed)
        pose, lateral = self.pose_of(spec)
        obstacles = self.obstacles_for(pose, spec, rng)
        lighting = Lighting.random(rng)
        # Renderer._sky caches the sky by rounded sun elevation but paints it with the exact
        # elevation of whichever frame came first, so a frame's pixels would depend on the
        # frames rendered before it in this process (and so on --workers). Until that cache is
        # keyed exactly, start every frame with an empty one: same spec, same bytes.
        sky_cache = getattr(self.renderer, "_sky_cache", None)
        if isinstance(sky_cache, dict):
            sky_cache.clear()
        frame = self.renderer.render(pose, obstacles=obstacles, lighting=lighting, rng=rng, with_dense=dense)
        labels = labels_dict(frame.labels)
        meta = {
            "source": "sim",
            "zone": spec.zone,
            "planned_hallway": spec.hallway,
            "heading_offset_deg": round(spec.heading_offset_deg, 2),
            "lateral_m": round(lateral, 3),
            "pedestrians": sum(1 for o in obstacles if _kind(o) == "pedestrian"),
            "furniture": sum(1 for o in obstacles if _kind(o) != "pedestrian"),
            "lighting": _plain(lighting),
        }
        where = {**_pose_dict(pose), **self.where(pose, labels["hallway"], spec)}
        return frame.rgb, labels, meta, where, frame.dense

    def where(self, pose, hallway: int | None, spec: SampleSpec) -> dict:
        """Paper B's positioning labels: the directed hallway, metres along it and the block (``Map.blocks``)."""
        hid = hallway if hallway in self.map.directed else spec.hallway
        along = spec.s if hid == spec.hallway else self.map.directed[hid].project(np.array(pose[:2]))[0]
        return {"hallway": hid, "along_m": round(float(along), 3), "block": self.map.block_at(hid, along)}


def _kind(obstacle: Any) -> str:
    from hallnav.sim.actors import Pedestrian

    return "pedestrian" if isinstance(obstacle, Pedestrian) else str(obstacle.kind)


def _plain(obj: Any) -> Any:
    """A compact JSON-able description of a small dataclass-like object (lighting)."""
    if hasattr(obj, "to_dict"):
        d = obj.to_dict()
    elif hasattr(obj, "__dataclass_fields__"):
        d = asdict(obj)
    else:
        return str(obj)
    return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in d.items()}


def _pose_dict(pose: Any) -> dict:
    x, y, theta = (float(v) for v in pose)
    return {"x": round(x, 4), "y": round(y, 4), "theta": round(theta, 5)}


def encode_frame_dense(dense: Any) -> EncodedDense:
    """A frame's ``DenseLabels`` as the dataset stores them (depth every ``DEPTH_STEP``-th pixel)."""
    return encode_dense(dense.classes, dense.depth[::DEPTH_STEP, ::DEPTH_STEP], dense.objects)


def labels_dict(labels: Any) -> dict:
    """The renderer's ``Labels`` (goal already normalised) as the dataset's label dict."""
    driveable, goal = labels.driveable, labels.goal
    return {
        "hallway": labels.hallway,
        "driveable": None if driveable is None else np.clip(np.asarray(driveable, float), 0.0, 1.0),
        "intersection": labels.intersection,
        "goal": None if goal is None else [float(goal[0]), float(goal[1])],
    }


# ------------------------------------------------------------ parallel driver

_WORKER: FrameMaker | None = None
_WORKER_ERROR: BaseException | None = None
_WORKER_DENSE = False


def _worker_init(map_path: str, seed: int, camera: dict | None, single_thread: bool = False,
                 dense: bool = False) -> None:
    """Build this process's world and renderer; a failure is kept and raised by the first task.

    (An initializer that raises makes multiprocessing.Pool respawn workers forever.)
    """
    global _WORKER, _WORKER_ERROR, _WORKER_DENSE
    from hallnav.shared.camera import CameraModel

    _WORKER_DENSE = dense

    if single_thread:  # K processes x OpenCV's own thread pool would oversubscribe the cores
        import cv2

        cv2.setNumThreads(1)
    try:
        _WORKER = FrameMaker(map_path, seed, CameraModel.from_dict(camera) if camera else None)
        _WORKER_ERROR = None
    except Exception as exc:  # noqa: BLE001 - re-raised in _worker_make
        _WORKER, _WORKER_ERROR = None, exc


def _encoded(maker: FrameMaker, spec: SampleSpec, dense: bool) -> tuple[bytes, dict, dict, dict, Any]:
    if not dense:
        rgb, labels, meta, pose = maker.make(spec)
        return encode_jpeg(rgb), labels, meta, pose, None
    rgb, labels, meta, pose, frame_dense = maker.make_dense(spec)
    return encode_jpeg(rgb), labels, meta, pose, encode_frame_dense(frame_dense)


def _worker_make(spec: SampleSpec) -> tuple[bytes, dict, dict, dict, Any]:
    if _WORKER is None:
        raise _WORKER_ERROR or RuntimeError("frame worker not initialised")
    return _encoded(_WORKER, spec, _WORKER_DENSE)


def make_frames(map_path: str | Path, seed: int, specs: list[SampleSpec], workers: int = 1,
                camera: Any = None, dense: bool = False) -> Iterator[tuple[bytes, dict, dict, dict, Any]]:
    """(jpeg, labels, meta, pose, dense) in spec order, rendered by ``workers`` processes (1 = in this
    process); dense is an ``EncodedDense`` with ``dense``, else None."""
    cam = camera.to_dict() if camera is not None else None
    if workers <= 1:
        maker = FrameMaker(map_path, seed, camera)
        for spec in specs:
            yield _encoded(maker, spec, dense)
        return
    # "spawn", not "fork": a parent that has already used OpenCV has a thread pool that a
    # forked child inherits half of, and cv2 calls in the child can then hang forever.
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(workers, initializer=_worker_init, initargs=(str(map_path), seed, cam, True, dense)) as pool:
        # imap keeps spec order whatever worker finishes first: the output is worker-count independent.
        yield from pool.imap(_worker_make, specs, chunksize=4)


def generate(map_path: str | Path, out: str | Path, n: int, seed: int, pedestrians_share: float = 0.5,
             approach_share: float = APPROACH_SHARE, workers: int = 1, overwrite: bool = False,
             progress: bool = True, camera: Any = None, dense: bool = False) -> tuple[Path, float]:
    """Render and write a dataset (with ``dense``, with dense labels too); returns (folder, frames per second)."""
    from hallnav.shared.camera import CameraModel
    from hallnav.shared.mapfile import load_map

    map_ = load_map(map_path)
    camera = camera if camera is not None else CameraModel()
    specs = plan_samples(map_, n, seed, pedestrians_share, approach_share)
    extra = {"generator": {"pedestrians_share": pedestrians_share, "approach_share": approach_share,
                           "robot_radius_m": ROBOT_RADIUS_M, "max_heading_deg": MAX_HEADING_DEG}}
    bar = Progress(n, f"generate {Path(out).name}", unit="frames") if progress else None
    t0 = time.monotonic()
    with DatasetWriter(out, map=map_, camera=camera, seed=seed, source="sim", overwrite=overwrite,
                       extra=extra) as writer:
        for jpeg, labels, meta, pose, frame_dense in make_frames(map_path, seed, specs, workers, camera, dense):
            writer.add_encoded(jpeg, labels, meta, pose=pose, dense=frame_dense)
            if bar:
                bar.update()
    if bar:
        bar.close()
    elapsed = time.monotonic() - t0
    return Path(out), n / elapsed if elapsed > 0 else float("inf")
