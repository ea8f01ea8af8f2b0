"""The dataset format: atomic writer, strict reader, checker (hallnav/shared/dataset.py)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hallnav.shared.camera import CameraModel
from hallnav.shared.dataset import DatasetError, driveable_from_mask, encode_jpeg
from hallnav.shared.dataset_check import check_dataset, format_summary
from hallnav.shared.dataset_reader import read_dataset
from hallnav.shared.dataset_writer import DatasetWriter


def _frame(i: int) -> np.ndarray:
    rng = np.random.default_rng(i)
    img = np.zeros((360, 640, 3), np.uint8)
    img[:180] = (90, 120, 200)
    img[180:] = rng.integers(60, 120, (180, 640, 3), dtype=np.uint8)
    return img


def _labels(i: int) -> dict:
    return {"hallway": 1 + i % 3, "driveable": np.linspace(0.2, 0.6, 64), "intersection": [0, 1, None][i % 3],
            "goal": (0.5, 0.42)}


def _write(root: Path, n: int = 5) -> Path:
    with DatasetWriter(root, camera=CameraModel(), map_name="small", map_hash="abcd1234", seed=3) as w:
        for i in range(n):
            w.add(_frame(i), _labels(i), meta={"pedestrians": i % 2, "source": "sim"},
                  pose={"x": i, "y": 0, "theta": 0})
    return root


def test_roundtrip_and_manifest(tmp_path):
    root = _write(tmp_path / "ds")
    assert not (tmp_path / "ds.partial").exists()
    ds = read_dataset(root)
    assert len(ds) == 5
    m = ds.manifest
    assert m["format"] == "hallnav-dataset" and m["version"] == 1 and m["count"] == 5
    assert m["counts"] == {"hallway": 5, "driveable": 5, "intersection": 4, "goal": 5}
    assert m["per_hallway"] == {"1": 2, "2": 2, "3": 1}
    assert CameraModel.from_dict(m["camera"]) == CameraModel()
    r = ds.records[2]
    assert r["image"] == "images/000002.jpg" and r["intersection"] is None and r["hallway"] == 3
    assert r["driveable"][0] == pytest.approx(0.2) and r["driveable"][-1] == pytest.approx(0.6)
    assert r["pose"] == {"x": 2, "y": 0, "theta": 0} and r["meta"]["pedestrians"] == 0
    img = ds.load_image(1)
    assert img.shape == (360, 640, 3) and img.dtype == np.uint8
    # JPEG q95: the smooth sky half comes back within a grey level or two.
    assert np.abs(img[:170].astype(int) - _frame(1)[:170].astype(int)).max() <= 3


def test_jpeg_bytes_are_deterministic():
    assert encode_jpeg(_frame(4)) == encode_jpeg(_frame(4))
    assert encode_jpeg(_frame(4)) != encode_jpeg(_frame(5))


def test_wrong_frame_size_is_refused(tmp_path):
    with pytest.raises(DatasetError, match=r"expected \(360, 640, 3\) uint8"):
        with DatasetWriter(tmp_path / "ds") as w:
            w.add(np.zeros((480, 640, 3), np.uint8), {})
    assert not (tmp_path / "ds").exists()


def test_bad_label_names_the_field(tmp_path):
    with DatasetWriter(tmp_path / "ds") as w:
        with pytest.raises(DatasetError, match="'hallway' is 64"):
            w.add(_frame(0), {"hallway": 64})
        with pytest.raises(DatasetError, match=r"'driveable'\[3\] is 1.5"):
            w.add(_frame(0), {"driveable": [0.1] * 3 + [1.5] + [0.1] * 60})
        with pytest.raises(DatasetError, match="unknown label 'hall'"):
            w.add(_frame(0), {"hall": 3})
        w.add(_frame(0), {})  # all unlabelled is a valid frame (e.g. a recording)
    ds = read_dataset(tmp_path / "ds")
    assert len(ds) == 1 and ds.records[0]["hallway"] is None
    assert sorted(p.name for p in (tmp_path / "ds" / "images").iterdir()) == ["000000.jpg"]


CRASH = textwrap.dedent("""
    import os, sys, numpy as np
    from hallnav.shared.dataset_writer import DatasetWriter
    with DatasetWriter(sys.argv[1], seed=1) as w:
        for i in range(3):
            w.add(np.zeros((360, 640, 3), np.uint8), {"hallway": 1})
        os._exit(9)   # the process dies mid-write: no cleanup, no exception handling
""")


def test_crash_mid_write_leaves_only_partial(tmp_path):
    root = tmp_path / "ds"
    proc = subprocess.run([sys.executable, "-c", CRASH, str(root)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 9
    assert not root.exists()
    partial = tmp_path / "ds.partial"
    assert partial.is_dir() and len(list((partial / "images").iterdir())) == 3
    assert not (partial / "manifest.json").exists()
    with pytest.raises(DatasetError, match=r"incomplete dataset \(only ds.partial exists"):
        read_dataset(root)
    with pytest.raises(DatasetError, match="no manifest.json"):
        read_dataset(partial)
    # A later run replaces the stale .partial and finishes.
    _write(root, 2)
    assert not partial.exists() and len(read_dataset(root)) == 2


def test_exception_inside_with_leaves_no_dataset(tmp_path):
    root = tmp_path / "ds"
    with pytest.raises(RuntimeError):
        with DatasetWriter(root) as w:
            w.add(_frame(0), _labels(0))
            raise RuntimeError("renderer failed")
    assert not root.exists() and (tmp_path / "ds.partial").is_dir()


def test_existing_folder_needs_overwrite(tmp_path):
    root = _write(tmp_path / "ds", 3)
    with pytest.raises(DatasetError, match="already exists"):
        DatasetWriter(root)
    with DatasetWriter(root, overwrite=True) as w:
        w.add(_frame(9), {"hallway": 5})
    assert len(read_dataset(root)) == 1 and not (tmp_path / "ds.old").exists()


def _rewrite_line(root: Path, line: int, **changes) -> None:
    path = root / "labels.jsonl"
    lines = path.read_text().splitlines()
    rec = json.loads(lines[line - 1])
    rec.update(changes)
    lines[line - 1] = json.dumps(rec)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("changes, message", [
    ({"intersection": 2}, r"labels.jsonl:3: field 'intersection' is 2, expected 0 or 1 or null"),
    ({"goal": [0.5]}, r"labels.jsonl:3: field 'goal' is \[0.5\]"),
    ({"driveable": [0.5] * 63}, r"labels.jsonl:3: field 'driveable' is .*64 floats"),
    ({"index": 7}, r"labels.jsonl:3: field 'index' is 7, expected 2"),
    ({"image": "../x.jpg"}, r"labels.jsonl:3: field 'image' is '../x.jpg'"),
    ({"colour": 1}, r"labels.jsonl:3: unknown field 'colour'"),
])
def test_reader_names_the_bad_record_and_field(tmp_path, changes, message):
    root = _write(tmp_path / "ds")
    _rewrite_line(root, 3, **changes)
    with pytest.raises(DatasetError, match=message):
        read_dataset(root)


def test_count_mismatch_is_refused(tmp_path):
    root = _write(tmp_path / "ds")
    lines = (root / "labels.jsonl").read_text().splitlines()
    (root / "labels.jsonl").write_text("\n".join(lines[:4]) + "\n")
    with pytest.raises(DatasetError, match="manifest says 5 frames but labels.jsonl has 4"):
        read_dataset(root)


def test_check_catches_tallies_and_images(tmp_path):
    root = _write(tmp_path / "ds")
    s = check_dataset(root)
    assert s.counts["intersection"] == 4
    assert s.intersection == {"positive": 2, "negative": 2, "unlabelled": 1}
    assert s.per_hallway[1]["frames"] == 2 and s.per_hallway[2]["positive"] == 2
    text = format_summary(s)
    assert "intersection: 2 positive, 2 negative, 1 unlabelled" in text
    assert "balance: 3 hallways, 1..2 frames each" in text
    # A label changed consistently in the record but not in the manifest tallies.
    _rewrite_line(root, 2, hallway=None)
    with pytest.raises(DatasetError, match=r"counts.hallway is 5 but 4 frames have that label"):
        check_dataset(root)
    root2 = _write(tmp_path / "ds2")
    (root2 / "images" / "000003.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(DatasetError, match=r"labels.jsonl:4: field 'image': .*000003.jpg: not a decodable image"):
        check_dataset(root2)
    check_dataset(root2, images=False)  # exists; not decoded


def test_driveable_from_mask():
    mask = np.zeros((360, 640), bool)
    mask[180:, :] = True                   # bottom half free everywhere
    mask[300:, 100] = False                # one blocked column inside slice 10
    mask[90:, 600:] = True                 # last 4 slices free up to a quarter of the height
    mask[0:20, 320:330] = True             # free patch not connected to the bottom: does not count
    d = driveable_from_mask(mask)
    assert d.shape == (64,)
    assert d[0] == pytest.approx(0.5) and d[32] == pytest.approx(0.5)
    assert d[10] == pytest.approx(0.0)     # minimum over the slice: the blocked column wins
    assert driveable_from_mask(mask, reduce="centre")[10] == pytest.approx(0.5)
    assert np.allclose(d[60:], 270 / 360)
    with pytest.raises(ValueError, match="multiple of 64"):
        driveable_from_mask(np.ones((10, 100), bool))


def test_label_arrays_mark_unlabelled_frames(tmp_path):
    from hallnav.shared.dataset_reader import iter_label_arrays

    root = _write(tmp_path / "ds", 3)
    a = iter_label_arrays(read_dataset(root))
    assert a["hallway"].tolist() == [1, 2, 3]
    assert a["intersection"][:2].tolist() == [0.0, 1.0] and np.isnan(a["intersection"][2])
    assert a["driveable"].shape == (3, 64) and a["goal"].shape == (3, 2)
    with DatasetWriter(tmp_path / "rec", source="recorded") as w:
        w.add(_frame(0), None)
    b = iter_label_arrays(read_dataset(tmp_path / "rec"))
    assert b["hallway"].tolist() == [-1] and np.isnan(b["driveable"]).all() and np.isnan(b["goal"]).all()
