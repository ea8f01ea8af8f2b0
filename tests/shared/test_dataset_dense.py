"""The dataset's optional dense labels (hallnav/shared/dataset_dense.py): writing, reading, checking."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hallnav.shared.camera import CameraModel
from hallnav.shared.contract import SEG_CLASSES, SEG_UNLABELLED
from hallnav.shared.dataset import DatasetError
from hallnav.shared.dataset_check import check_dataset, format_summary
from hallnav.shared.dataset_dense import (
    CLASS_ID,
    contact_distance_m,
    decode_classes,
    decode_depth,
    encode_classes,
    encode_dense,
    encode_depth,
    normalise_object,
    to_frame_size,
    walkable_mask,
)
from hallnav.shared.dataset_reader import read_dataset
from hallnav.shared.dataset_writer import DatasetWriter

LABELS = {"hallway": 3, "driveable": np.full(64, 0.5), "intersection": 0, "goal": (0.5, 0.4)}


def _frame() -> np.ndarray:
    img = np.zeros((360, 640, 3), np.uint8)
    img[180:] = (90, 120, 90)
    return img


def _classes() -> np.ndarray:
    c = np.full((360, 640), CLASS_ID["wall"], np.uint8)
    c[:60] = CLASS_ID["sky"]
    c[180:] = CLASS_ID["floor"]
    c[150:300, 200:240] = CLASS_ID["person"]
    c[350:, :10] = SEG_UNLABELLED
    return c


def _depth() -> np.ndarray:
    rows = np.arange(180, dtype=np.float32)[:, None]
    d = np.broadcast_to(1.0 + rows * 0.05, (180, 320)).astype(np.float32).copy()
    d[:30] = np.inf  # sky
    return d


PERSON = {"class": "person", "box": np.array([200, 150, 240, 300]), "contact": (220.0, 300.0),
          "ground": (1.6, 0.3), "distance_m": np.float64(1.43251), "pixels": 6000}


def _write(root: Path, dense_on=(0, 2)) -> Path:
    with DatasetWriter(root, camera=CameraModel(), map_name="small", map_hash="abcd1234", seed=1) as w:
        for i in range(3):
            dense = encode_dense(_classes(), _depth(), [PERSON]) if i in dense_on else None
            w.add(_frame(), LABELS, meta={"source": "sim"}, dense=dense)
    return root


def test_roundtrip_of_class_map_depth_and_objects(tmp_path):
    root = _write(tmp_path / "ds")
    ds = read_dataset(root)
    assert sorted(p.name for p in (root / "dense").iterdir()) == [
        "000000_classes.png", "000000_depth.png", "000002_classes.png", "000002_depth.png"]
    assert ds.records[0]["dense"] == {"classes": "dense/000000_classes.png", "depth": "dense/000000_depth.png",
                                      "objects": [{"class": "person", "box": [200, 150, 240, 300],
                                                   "contact": [220.0, 300.0], "ground": [1.6, 0.3],
                                                   "distance_m": 1.433, "pixels": 6000}]}
    assert "dense" not in ds.records[1]
    assert np.array_equal(ds.load_classes(0), _classes())
    assert np.array_equal(ds.load_walkable(0), _classes() == CLASS_ID["floor"])
    depth = ds.load_depth(0)
    assert depth.shape == (180, 320) and np.isnan(depth[:30]).all()
    assert np.allclose(depth[30:], _depth()[30:], atol=0.0006)  # millimetres
    assert ds.load_depth(0, frame_size=True).shape == (360, 640)
    assert ds.objects(2)[0]["class"] == "person"
    assert ds.load_classes(1) is None and ds.load_depth(1) is None and ds.objects(1) == []
    m = ds.manifest["dense"]
    assert m["classes"] == list(SEG_CLASSES) and m["walkable"] == ["floor"] and m["unlabelled"] == 255
    assert m["frames"] == 2 and m["objects"] == 2
    summary = check_dataset(root)
    assert "dense labels: 2 frames" in format_summary(summary)


def test_a_dataset_without_dense_labels_is_unchanged(tmp_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    root = _write(tmp_path / "ds", dense_on=())
    assert not (root / "dense").exists()
    manifest = json.loads((root / "manifest.json").read_text())
    assert "dense" not in manifest
    assert all(set(json.loads(line)) == {"index", "image", "hallway", "driveable", "intersection", "goal", "meta"}
               for line in (root / "labels.jsonl").read_text().splitlines())
    assert "dense" not in format_summary(check_dataset(root))


def test_check_names_a_missing_file_and_wrong_tallies(tmp_path):
    root = _write(tmp_path / "ds")
    (root / "dense" / "000002_depth.png").unlink()
    with pytest.raises(DatasetError, match=r"labels.jsonl:3: field 'dense.depth'.*000002_depth.png"):
        check_dataset(root)
    with pytest.raises(DatasetError, match="000002_depth.png"):
        read_dataset(root).load_depth(2)
    root = _write(tmp_path / "ds2")
    m = json.loads((root / "manifest.json").read_text())
    m["dense"]["frames"] = 3
    (root / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match=r"dense.frames is 3 but the labels have 2"):
        check_dataset(root)
    m["dense"]["frames"], m["dense"]["classes"] = 2, ["floor", "sky"]
    (root / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match=r"dense.classes is \['floor', 'sky'\]"):
        check_dataset(root)


def test_bad_records_name_the_field(tmp_path):
    root = _write(tmp_path / "ds")
    lines = (root / "labels.jsonl").read_text().splitlines()
    for change, message in (
            ({"objects": [{**PERSON, "box": [240, 150, 200, 300], "distance_m": 1.0, "contact": None}]},
             r"labels.jsonl:1: dense.objects\[0\]: object box is \[240, 150, 200, 300\]"),
            ({"objects": [{"class": "sofa", "box": [0, 0, 5, 5]}]}, "object class is 'sofa'"),
            ({"classes": "/etc/passwd"}, "'dense.classes' is '/etc/passwd', expected a relative path"),
            ({"colour": "x"}, "unknown field 'dense.colour'")):
        rec = json.loads(lines[0])
        rec["dense"] = {**rec["dense"], **change}
        (root / "labels.jsonl").write_text("\n".join([json.dumps(rec)] + lines[1:]) + "\n")
        with pytest.raises(DatasetError, match=message):
            read_dataset(root)


def test_encoding_refuses_what_the_format_cannot_hold():
    with pytest.raises(DatasetError, match=r"class map holds ID 9"):
        encode_classes(np.full((360, 640), 9, np.uint8))
    with pytest.raises(DatasetError, match=r"class map is 100x50, expected 640x360 or a whole fraction"):
        encode_classes(np.zeros((50, 100), np.uint8))
    with pytest.raises(DatasetError, match=r"expected 640x360 or a whole fraction of it no smaller than 160x90"):
        encode_depth(np.zeros((45, 80), np.float32))
    with pytest.raises(DatasetError, match="class map is int64"):
        encode_classes(np.zeros((360, 640), np.int64))
    with pytest.raises(DatasetError, match="unknown object field 'colour'"):
        normalise_object({**PERSON, "colour": 3})
    with pytest.raises(DatasetError, match="expected a one-channel uint8 PNG"):
        decode_classes(encode_depth(np.ones((90, 160), np.float32)))
    assert np.array_equal(decode_classes(encode_classes(_classes()[::4, ::4])), _classes()[::4, ::4])
    # Depth: millimetres, 0 = none (inf, NaN, negative, beyond 65.535 m).
    d = decode_depth(encode_depth(np.array([[0.0004, 1.2345, 65.5, 70.0, np.inf, np.nan, -1.0] + [1.0] * 153]
                                           * 90, np.float32)))
    assert d[0, 0] == pytest.approx(0.001, rel=1e-6) and d[0, 1] == pytest.approx(1.2345, abs=6e-4)
    assert d[0, 2] == pytest.approx(65.5) and np.isnan(d[0, 3:7]).all()


def test_walkable_mask_frame_size_and_contact_distance():
    c = _classes()
    assert walkable_mask(c).sum() == (c == CLASS_ID["floor"]).sum() and not walkable_mask(c)[359, 0]
    half = c[::2, ::2]
    up = to_frame_size(half)
    assert up.shape == (360, 640) and np.array_equal(up[::2, ::2], half) and np.array_equal(up[1::2, 1::2], half)
    with pytest.raises(DatasetError, match="does not tile"):
        to_frame_size(np.zeros((100, 100), np.uint8))
    cam = CameraModel()
    x, y = 2.0, -0.5
    u, v = cam.ground_to_pixel(x, y)
    assert contact_distance_m(cam, (float(u) + 0.5, float(v) + 0.5)) == pytest.approx(
        np.hypot(x - cam.forward_offset_m, y), rel=1e-9)
