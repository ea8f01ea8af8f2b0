"""LabelMe import (hallnav/training/labelme.py) on hand-made files with known column values."""

from __future__ import annotations

import base64
import json

import cv2
import numpy as np
import pytest

from hallnav.cli import main
from hallnav.shared.dataset_check import check_dataset
from hallnav.shared.dataset_dense import CLASS_ID, decode_classes, walkable_mask
from hallnav.shared.dataset_reader import read_dataset
from hallnav.shared.mapfile import load_map
from hallnav.training.labelme import LabelmeError, convert, convert_dense, convert_file, polygon_mask


def _png(w: int, h: int, value: int = 100) -> bytes:
    img = np.full((h, w, 3), value, np.uint8)
    img[: h // 2] = (200, 150, 90)
    return cv2.imencode(".png", img)[1].tobytes()


def _doc(shapes: list, flags: dict | None = None, w: int = 640, h: int = 360, embed: bool = True,
         image_path: str = "frame.png") -> dict:
    return {"version": "5.4.1", "flags": flags or {}, "shapes": shapes, "imagePath": image_path,
            "imageData": base64.b64encode(_png(w, h)).decode() if embed else None,
            "imageHeight": h, "imageWidth": w}


def _poly(label: str, pts, kind: str = "polygon") -> dict:
    return {"label": label, "points": [list(map(float, p)) for p in pts], "group_id": None,
            "shape_type": kind, "flags": {}}


def test_rectangle_half_height_gives_half(tmp_path):
    doc = _doc([_poly("driveable", [(0, 180), (640, 180), (640, 360), (0, 360)])], {"hallway:12": True})
    rgb, labels, meta = convert(doc, tmp_path / "a.json")
    assert rgb.shape == (360, 640, 3)
    assert labels["driveable"] == pytest.approx([0.5] * 64)
    assert labels["hallway"] == 12 and labels["intersection"] is None and labels["goal"] is None
    assert meta["original_size"] == [640, 360]


def test_points_near_the_border_snap_onto_it(tmp_path):
    # An annotator's polygon stops 2 px short of the bottom and sides (and 1 px past the top).
    doc = _doc([_poly("driveable", [(2, -1), (637, -1), (637, 358), (2, 358)])])
    _, labels, _ = convert(doc, tmp_path / "s.json")
    assert labels["driveable"] == pytest.approx([1.0] * 64)
    doc = _doc([_poly("driveable", [(0, 180), (640, 180), (640, 350), (0, 350)])])  # 10 px short: not snapped
    _, labels, _ = convert(doc, tmp_path / "t.json")
    assert labels["driveable"] == pytest.approx([0.0] * 64)


def test_known_polygon_columns_and_exclusions(tmp_path):
    # Left half free to y=90 (3/4 of the height), right half free to y=270 (1/4);
    # a table cut out of slices 20..24 (x 200..250) down to y=300 (1/6 of the height).
    free = _poly("driveable", [(0, 90), (320, 90), (320, 270), (640, 270), (640, 360), (0, 360)])
    table = _poly("not_driveable", [(200, 0), (250, 0)], kind="rectangle")
    table["points"] = [[200.0, 150.0], [250.0, 300.0]]
    goal = _poly("goal", [(320, 144)], kind="point")
    doc = _doc([free, table, goal], {"intersection": True, "hallway_7": True})
    _, labels, _ = convert(doc, tmp_path / "b.json")
    d = np.array(labels["driveable"])
    assert np.allclose(d[:20], 0.75) and np.allclose(d[25:32], 0.75)
    assert np.allclose(d[20:25], 60 / 360)          # below the table only
    assert np.allclose(d[32:], 0.25)
    assert labels["goal"] == pytest.approx([0.5, 0.4])
    assert labels["intersection"] == 1 and labels["hallway"] == 7


def test_slanted_edge_takes_the_slice_minimum(tmp_path):
    # Boundary falls linearly from y=0 at x=0 to y=320 at x=640: column c (centre c+0.5)
    # is free below y = (c+0.5)/2; slice k's minimum is its rightmost column 10k+9.
    doc = _doc([_poly("free", [(0, 0), (640, 320), (640, 360), (0, 360)])], {"intersection": False})
    _, labels, _ = convert(doc, tmp_path / "c.json")
    expect = [(360 - np.ceil((10 * k + 9.5) / 2 - 0.5)) / 360 for k in range(64)]
    assert labels["driveable"] == pytest.approx(expect, abs=1 / 360 + 1e-9)
    assert labels["driveable"][0] > labels["driveable"][63]
    assert labels["intersection"] == 0


def test_resized_image_scales_labels(tmp_path):
    # A 1920x1080 frame (the robot's camera) with an image file next to the JSON.
    (tmp_path / "big.png").write_bytes(_png(1920, 1080))
    doc = _doc([_poly("driveable", [(0, 540), (1920, 540), (1920, 1080), (0, 1080)]),
                _poly("goal", [(960, 432)], kind="point"),
                _poly("hallway:3", [(10, 10)], kind="point")],
               w=1920, h=1080, embed=False, image_path="big.png")
    path = tmp_path / "big.json"
    path.write_text(json.dumps(doc))
    rgb, labels, meta = convert_file(path)
    assert rgb.shape == (360, 640, 3)
    assert labels["driveable"] == pytest.approx([0.5] * 64)
    assert labels["goal"] == pytest.approx([0.5, 0.4]) and labels["hallway"] == 3
    assert meta["original_size"] == [1920, 1080]


@pytest.mark.parametrize("doc_changes, message", [
    ({"shapes": [_poly("driveable", [(0, 0), (10, 10)])]}, r"shape 0 \('driveable'\): a polygon needs at least 3"),
    ({"flags": {"hallway:12": True, "hallway:13": True}}, "several hallways labelled"),
    ({"flags": {"hallway:40": True}}, "hallway 40 is not a directed ID of map 'small'"),
    ({"flags": {"intersection": True, "no_intersection": True}}, "both true"),
    ({"shapes": [_poly("goal", [(1, 1)], "point"), _poly("goal", [(2, 2)], "point")]}, "2 points labelled 'goal'"),
    ({"imageData": None, "imagePath": "missing.png"}, r"missing.png \(from 'imagePath'\) missing"),
    ({"imageData": base64.b64encode(_png(640, 480)).decode(), "imageHeight": 480}, "expected a 16:9 frame"),
])
def test_bad_files_name_file_and_fault(tmp_path, small_map_path, doc_changes, message):
    doc = _doc([])
    doc.update(doc_changes)
    with pytest.raises(LabelmeError, match=message):
        convert(doc, tmp_path / "bad.json", load_map(small_map_path))


def test_polygon_mask_pixel_centres():
    m = polygon_mask([np.array([[2, 1], [5, 1], [5, 3], [2, 3]])], 8, 4)
    assert m.sum() == 6 and m[1:3, 2:5].all()


def test_import_command_writes_a_dataset(tmp_path, small_map_path, capsys):
    src = tmp_path / "labelme"
    src.mkdir()
    for i, hid in enumerate((1, 2, 5)):
        doc = _doc([_poly("driveable", [(0, 200), (640, 200), (640, 360), (0, 360)])], {f"hallway:{hid}": True})
        (src / f"f{i}.json").write_text(json.dumps(doc))
    out = tmp_path / "real"
    assert main(["dataset", "import-labelme", "--map", str(small_map_path), "--out", str(out), str(src)]) == 0
    ds = read_dataset(out)
    assert ds.manifest["source"] == "labelme" and ds.manifest["map"] == "small"
    assert [r["hallway"] for r in ds.records] == [1, 2, 5]
    assert ds.records[0]["driveable"] == pytest.approx([160 / 360] * 64, abs=1e-5)
    assert ds.records[2]["meta"]["file"] == "f2.json"
    assert main(["dataset", "check", str(out)]) == 0

    # A bad file anywhere: one line naming it, non-zero exit, nothing written.
    (src / "f9.json").write_text("{not json")
    capsys.readouterr()
    assert main(["dataset", "import-labelme", "--map", str(small_map_path), "--out", str(tmp_path / "r2"),
                 str(src)]) == 2   # bad input: exit 2, as every command's
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "f9.json: not valid JSON" in err
    assert not (tmp_path / "r2").exists() and not (tmp_path / "r2.partial").exists()


def test_import_missing_input(tmp_path, capsys):
    assert main(["dataset", "import-labelme", "--out", str(tmp_path / "o"), str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nope: no such file or folder" in err


def _rect(label: str, x0: float, y0: float, x1: float, y1: float) -> dict:
    return _poly(label, [(x0, y0), (x1, y1)], kind="rectangle")


def _segmented_doc() -> dict:
    # A person drawn before the floor it stands on, a wall above, a table cut out with "obstacle", a stairwell
    # cut out with "not_driveable"; nothing covers the top 40 rows.
    return _doc([_rect("person", 300, 120, 340, 300), _poly("walkable", [(0, 180), (640, 180), (640, 360), (0, 360)]),
                 _rect("wall", 0, 40, 640, 180), _rect("not_driveable", 500, 250, 560, 360),
                 _rect("obstacle", 100, 200, 140, 330), _rect("Chair", 420, 220, 450, 290)],
                {"hallway:4": True})


def test_class_polygons_make_the_class_map_boxes_and_driveable(tmp_path):
    _, labels, meta, dense = convert_dense(_segmented_doc(), tmp_path / "seg.json")
    classes = decode_classes(dense.classes_png)
    assert classes.shape == (360, 640) and dense.depth_png is None
    assert (classes[:40] == 255).all()                                    # no shape: unlabelled
    assert (classes[40:180, :300] == CLASS_ID["wall"]).all()
    assert (classes[120:300, 300:340] == CLASS_ID["person"]).all()        # over the floor drawn after it
    assert (classes[300:, 300:340] == CLASS_ID["floor"]).all()
    assert (classes[250:, 500:560] == 255).all()                          # floor cut out: not walkable, no class
    assert (classes[200:330, 100:140] == CLASS_ID["obstacle"]).all() and (classes[220:290, 420:450] == 6).all()
    assert [(o["class"], o["box"]) for o in dense.objects] == [
        ("person", [300, 120, 340, 300]), ("obstacle", [100, 200, 140, 330]), ("chair", [420, 220, 450, 290])]
    assert all(o["distance_m"] is None and o["contact"] is None for o in dense.objects)
    # The driveable label is the walkable mask's: cut by the person, table, chair and stairwell.
    d = np.array(labels["driveable"])
    assert np.allclose(d[30:34], 60 / 360) and np.allclose(d[10:14], 30 / 360) and np.allclose(d[42:45], 70 / 360)
    assert np.allclose(d[50:56], 0.0) and np.allclose(d[:10], 0.5) and np.allclose(d[60:], 0.5)
    walk = walkable_mask(classes)
    assert walk[359].sum() == 640 - 60 and walk[250].sum() == 640 - 40 - 40 - 30 - 60


def test_files_labelled_for_paper_a_only_get_no_class_map(tmp_path):
    doc = _doc([_poly("driveable", [(0, 180), (640, 180), (640, 360), (0, 360)]),
                _rect("obstacle", 100, 200, 140, 330), _rect("not_driveable", 500, 250, 560, 360)])
    _, labels, _, dense = convert_dense(doc, tmp_path / "a.json")
    assert dense is None
    assert np.array_equal(labels["driveable"], convert(doc, tmp_path / "a.json")[1]["driveable"])
    assert np.allclose(np.array(labels["driveable"])[10:14], 30 / 360)
    with pytest.raises(LabelmeError, match=r"shape 0 \('person'\): shape_type 'point' for an area"):
        convert(_doc([_poly("person", [(1, 1)], "point")]), tmp_path / "p.json")


def test_import_command_writes_the_class_maps(tmp_path, small_map_path):
    src = tmp_path / "labelme"
    src.mkdir()
    (src / "a.json").write_text(json.dumps(_segmented_doc()))
    (src / "b.json").write_text(json.dumps(_doc([_poly("driveable", [(0, 200), (640, 200), (640, 360), (0, 360)])])))
    out = tmp_path / "real"
    assert main(["dataset", "import-labelme", "--map", str(small_map_path), "--out", str(out), str(src)]) == 0
    ds = read_dataset(out)
    assert ds.load_classes(0)[200, 320] == CLASS_ID["person"] and ds.load_classes(1) is None
    assert [o["class"] for o in ds.objects(0)] == ["person", "obstacle", "chair"] and ds.load_depth(0) is None
    assert ds.manifest["dense"]["frames"] == 1 and ds.manifest["dense"]["objects"] == 3
    check_dataset(out)
