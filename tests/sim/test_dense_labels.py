"""Paper B's dense labels from the renderer (render_labels.DenseLabels) and `dataset generate --dense-labels`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scenes import CLEAN  # tests/sim/scenes.py; the fixtures: conftest.py

from hallnav.cli import main
from hallnav.shared.contract import OBJECT_CLASSES, SEG_CLASSES
from hallnav.shared.dataset import driveable_from_mask
from hallnav.shared.dataset_check import check_dataset
from hallnav.shared.dataset_dense import (
    CLASS_ID,
    contact_distance_m,
    decode_depth,
    encode_depth,
    walkable_mask,
)
from hallnav.shared.dataset_reader import read_dataset
from hallnav.sim.actors import Crowd, Pedestrian
from hallnav.sim.collect import generate
from hallnav.sim.lighting import Lighting


def _person(xy, radius=0.25, height=1.7) -> Pedestrian:
    return Pedestrian(np.array(xy, float), 0.0, 0.0, radius, height, (200, 30, 30), (30, 30, 90), (220, 180, 150),
                      (40, 30, 20), walking=False)


def _slice_px(walkable: np.ndarray, driveable: np.ndarray) -> np.ndarray:
    """Per column slice, how many pixels the walkable mask's driveable value is off the label's."""
    return np.abs(driveable_from_mask(walkable) - np.asarray(driveable, float)) * walkable.shape[0]


def test_walkable_mask_agrees_with_the_driveable_label(default):
    w, r = default
    rng = np.random.default_rng(3)
    crowd = Crowd(w, np.random.default_rng(0), n=0, furniture=0)
    for k, hid in enumerate(sorted(w.map.directed)[:6]):
        pose = w.pose_at(hid, float(rng.uniform(0.2, 0.8)), float(rng.uniform(-0.4, 0.4)),
                         float(rng.uniform(-0.4, 0.4)))
        obstacles = [] if k % 2 == 0 else [crowd.add_static((pose[0] + 2.0 * math.cos(pose[2]),
                                                             pose[1] + 2.0 * math.sin(pose[2])), "table")]
        f = r.render(pose, obstacles, CLEAN, with_dense=True)
        d = f.dense
        assert d.classes.shape == (360, 640) and d.classes.dtype == np.uint8
        assert d.classes.max() < len(SEG_CLASSES)
        assert _slice_px(walkable_mask(d.classes), f.labels.driveable).max() <= 1.0, (hid, k)
        # The grass verges and walls are their own classes, not walkable.
        assert {CLASS_ID["floor"], CLASS_ID["wall"]} <= set(np.unique(d.classes).tolist())


def test_dense_rendering_keeps_the_frame_bytes(default):
    w, r = default
    pose = w.pose_at(3, 0.4)
    crowd = Crowd(w, np.random.default_rng(0), n=0, furniture=0)
    ped = crowd.spawn_in_front_of(pose, 2.5)
    plain = r.render(pose, [ped], Lighting(), np.random.default_rng(1))
    dense = r.render(pose, [ped], Lighting(), np.random.default_rng(1), with_dense=True)
    assert plain.dense is None and plain.instances is None and plain.depth is None
    assert dense.rgb.tobytes() == plain.rgb.tobytes() and dense.semantic.tobytes() == plain.semantic.tobytes()
    assert np.array_equal(dense.labels.driveable, plain.labels.driveable) and dense.labels.goal == plain.labels.goal


def _projected_box(cam, pose, ob) -> tuple[float, float, float, float]:
    """Pixel-edge bounding box of an actor's cylinder projected from the geometry (many outline points)."""
    a = np.linspace(0, 2 * np.pi, 720)[:, None]
    zs = np.linspace(0, ob.height, 40)[None]
    X = (ob.xy[0] - pose[0]) + ob.radius * np.cos(a) + 0 * zs
    Y = (ob.xy[1] - pose[1]) + ob.radius * np.sin(a) + 0 * zs
    u, v = cam.point_to_pixel(X, Y, np.broadcast_to(zs, X.shape))
    return np.nanmin(u) + 0.5, np.nanmin(v) + 0.5, np.nanmax(u) + 0.5, np.nanmax(v) + 0.5


def test_every_object_has_its_class_box_and_distance(corridor):
    w, r = corridor
    cam = r.camera
    pose = (2.0, 0.0, 0.0)
    crowd = Crowd(w, np.random.default_rng(0), n=0, furniture=0)
    person = _person((6.0, 0.55))
    table = crowd.add_static((5.0, -0.75), "table", radius=0.4)
    chair = crowd.add_static((4.0, 0.9), "chair", radius=0.22, height=0.88, heading=math.pi)
    pillar = crowd.add_static((9.0, -1.0), "pillar")
    behind = _person((0.5, 0.0))  # behind the camera: no box
    obstacles = [person, table, behind, chair, pillar]
    f = r.render(pose, obstacles, CLEAN, with_dense=True)
    d = f.dense
    by_class = {o["class"]: o for o in d.objects}
    assert sorted(by_class) == ["chair", "person", "pillar", "table"] and len(d.objects) == 4
    for name, ob in (("person", person), ("table", table), ("chair", chair), ("pillar", pillar)):
        o = by_class[name]
        x0, y0, x1, y1 = o["box"]
        rows, cols = np.nonzero(d.classes == CLASS_ID[name])
        assert len(rows) == o["pixels"] > 50, name
        # All the class's pixels lie in its box, and the box is no larger than the cylinder's projection.
        assert x0 <= cols.min() and cols.max() < x1 and y0 <= rows.min() and rows.max() < y1, name
        assert (x0, y0, x1, y1) == (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1), name
        px0, py0, px1, py1 = _projected_box(cam, pose, ob)
        assert px0 - 1 <= x0 and x1 <= px1 + 1 and py0 - 1 <= y0 and y1 <= min(py1, 360) + 1, (name, o["box"])
        assert x1 - x0 >= 0.6 * (px1 - px0), name
        # The true distance: camera to the nearest point of the footprint, and the homography agrees with it.
        qx, qy = ob.xy[0] - pose[0] - cam.forward_offset_m, ob.xy[1] - pose[1]
        assert o["distance_m"] == pytest.approx(math.hypot(qx, qy) - ob.radius, abs=1e-6), name
        assert contact_distance_m(cam, o["contact"]) == pytest.approx(o["distance_m"], rel=0.02), name
        gx, gy = o["ground"]
        assert math.hypot(gx - cam.forward_offset_m, gy) == pytest.approx(o["distance_m"], abs=1e-6)
        # The depth of the object's own pixels: from its near side to its far side.
        depth = d.depth[d.classes == CLASS_ID[name]]
        assert depth.min() >= o["distance_m"] - 0.01 and np.median(depth) <= o["distance_m"] + 2 * ob.radius
    assert not np.isin(d.classes, [CLASS_ID["obstacle"]]).any()  # every actor has its own kind


def test_depth_matches_the_ground_homography_and_a_wall_at_known_distance(corridor):
    w, r = corridor
    cam = r.camera
    f = r.render((11.8, 0.0, 0.0), (), CLEAN, with_dense=True)
    depth = f.dense.depth
    assert depth.dtype == np.float32 and depth.shape == (360, 640)
    for u, v in ((320, 359), (100, 340), (540, 300)):
        x, y = cam.pixel_to_ground(u, v)
        assert depth[v, u] == pytest.approx(math.hypot(float(x) - cam.forward_offset_m, float(y)), rel=0.01)
    # The stored form (half size, millimetres): pixel (i, j) is the frame's (2i, 2j).
    stored = decode_depth(encode_depth(depth[::2, ::2]))
    assert stored.shape == (180, 320)
    x, y = cam.pixel_to_ground(320, 358)
    assert stored[179, 160] == pytest.approx(math.hypot(float(x) - cam.forward_offset_m, float(y)), rel=0.01)
    # The wall closing the corridor, straight ahead: horizontal distance from the camera, not along the ray.
    ends = [p0[0] for p0, p1, n in zip(w.walls.p0, w.walls.p1, w.walls.normal)
            if n[0] < -0.99 and min(p0[1], p1[1]) < 0 < max(p0[1], p1[1]) and p0[0] > 12.0]
    row = int(cam.horizon_row) - 40  # above the horizon, so the wall's
    assert f.dense.classes[row, 320] == CLASS_ID["wall"]
    assert depth[row, 320] == pytest.approx(ends[0] - 11.8 - cam.forward_offset_m, abs=0.02)
    assert np.isinf(depth[f.dense.classes == CLASS_ID["sky"]]).all()


def _strip_dense(text: str) -> list[dict]:
    out = []
    for line in text.splitlines():
        rec = json.loads(line)
        rec.pop("dense", None)
        out.append(rec)
    return out


def test_generate_dense_labels_adds_files_and_keeps_the_rest(tmp_path, small_map_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    plain, _ = generate(small_map_path, tmp_path / "plain", 4, seed=3, pedestrians_share=1.0, progress=False)
    dense, _ = generate(small_map_path, tmp_path / "dense", 4, seed=3, pedestrians_share=1.0, progress=False,
                        dense=True)
    two, _ = generate(small_map_path, tmp_path / "two", 4, seed=3, pedestrians_share=1.0, progress=False,
                      dense=True, workers=2)
    assert not (plain / "dense").exists() and "dense" not in (plain / "labels.jsonl").read_text()
    for name in sorted(p.name for p in (plain / "images").iterdir()):
        assert (plain / "images" / name).read_bytes() == (dense / "images" / name).read_bytes()
    assert _strip_dense((dense / "labels.jsonl").read_text()) == _strip_dense((plain / "labels.jsonl").read_text())
    m_plain, m_dense = (json.loads((p / "manifest.json").read_text()) for p in (plain, dense))
    assert "dense" not in m_plain and {k: v for k, v in m_dense.items() if k != "dense"} == m_plain
    for rel in ["labels.jsonl", "manifest.json"] + [f"dense/{p.name}" for p in (dense / "dense").iterdir()]:
        assert (dense / rel).read_bytes() == (two / rel).read_bytes(), rel  # worker-count independent

    check_dataset(dense)
    ds = read_dataset(dense)
    assert ds.manifest["dense"]["classes"] == list(SEG_CLASSES) and ds.manifest["dense"]["frames"] == 4
    n_objects = 0
    for i, rec in enumerate(ds.records):
        classes, depth = ds.load_classes(i), ds.load_depth(i)
        assert classes.shape == (360, 640) and depth.shape == (180, 320)
        assert ds.load_depth(i, frame_size=True).shape == (360, 640)
        assert _slice_px(ds.load_walkable(i), rec["driveable"]).max() <= 1.0
        for o in ds.objects(i):
            assert o["class"] in OBJECT_CLASSES and o["distance_m"] > 0
            x0, y0, x1, y1 = o["box"]
            assert np.count_nonzero(classes[y0:y1, x0:x1] == CLASS_ID[o["class"]]) >= o["pixels"] > 0
        n_objects += len(ds.objects(i))
    assert n_objects == ds.manifest["dense"]["objects"] >= 4
    plain_ds = read_dataset(plain)
    assert plain_ds.load_classes(0) is None and plain_ds.load_depth(0) is None and plain_ds.objects(0) == []


def test_generate_flag_and_show_draw_the_mask_and_boxes(tmp_path, small_map_path):
    out = tmp_path / "ds"
    assert main(["dataset", "generate", "--map", str(small_map_path), "--n", "2", "--seed", "3",
                 "--pedestrians-share", "1", "--out", str(out), "--dense-labels"]) == 0
    ds = read_dataset(out)
    k = max(range(len(ds)), key=lambda i: len(ds.objects(i)))
    assert ds.objects(k)
    import cv2

    images = {}
    for extra in ([], ["--classes"]):
        png = tmp_path / f"show{len(extra)}.png"
        assert main(["dataset", "show", str(out), "--index", str(k), "-o", str(png), *extra]) == 0
        images[len(extra)] = cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB).astype(int)
    raw = ds.load_image(k).astype(int)
    walk = ds.load_walkable(k)
    # The walkable floor is tinted green (away from the drawn boundary line and boxes), the rest is not.
    low = np.zeros_like(walk)
    low[330:] = True
    sel = walk & low
    assert sel.sum() > 1000
    assert (images[0][sel][:, 1] - raw[sel][:, 1]).mean() > 10
    rest = ~walk  # walls, grass, sky
    rest[:60, :] = False  # the hallway label and the frame number are drawn there
    for o in ds.objects(k):  # ... and the boxes with their names
        x0, y0, x1, y1 = o["box"]
        rest[max(y0 - 25, 0):y1 + 25, max(x0 - 5, 0):x1 + 120] = False
    assert rest.sum() > 2000
    assert np.median(np.abs(images[0][rest] - raw[rest]).sum(axis=1)) == 0
    assert np.median(np.abs(images[1][rest] - raw[rest]).sum(axis=1)) > 10
    # Each box's outline is drawn in its class colour.
    from hallnav.sim.figures import CLASS_COLOURS

    o = ds.objects(k)[0]
    x0, y0, x1, y1 = o["box"]
    edge = images[0][y0:y1, x0]
    colour = np.array(CLASS_COLOURS[SEG_CLASSES.index(o["class"])])
    assert (np.abs(edge - colour).sum(axis=1) < 30).mean() > 0.5
