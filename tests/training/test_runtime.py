"""The runtimes: the edge's ONNX Runtime and training's torch agree, the export cache, and bad input."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from hallnav.edge.inference import ModelError, PerceptionModel
from hallnav.training.checkpoint import load_model
from hallnav.training.export import GRAPH


@pytest.fixture(scope="module")
def loaded(model_file):
    return load_model(model_file, backend="torch"), load_model(model_file, backend="onnxruntime")


@pytest.fixture(scope="module")
def frames():
    rng = np.random.default_rng(3)
    return [rng.integers(0, 256, (360, 640, 3), dtype=np.uint8) for _ in range(2)]


def test_onnxruntime_matches_torch(loaded, frames):
    eager, fast = loaded
    assert (eager.backend, fast.backend) == ("torch", "onnxruntime")
    for f in frames:
        a, b = eager.infer(f), fast.infer(f)
        assert np.max(np.abs(a.hallway_probs - b.hallway_probs)) < 1e-4
        assert np.max(np.abs(a.driveable - b.driveable)) < 1e-4
        assert abs(a.intersection - b.intersection) < 1e-4
        assert np.max(np.abs(a.goal - b.goal)) < 1e-4
    p = fast.infer(frames[0])
    assert p.hallway_probs.shape == (64,) and p.hallway_probs.dtype == np.float32
    assert abs(float(p.hallway_probs.sum()) - 1) < 1e-4
    assert p.driveable.shape == (64,) and 0 <= p.driveable.min() and p.driveable.max() <= 1
    assert 0 <= p.intersection <= 1 and p.goal.shape == (2,)


def test_metadata_and_onnx_cache(model_file, cache):
    m = load_model(model_file)
    assert m.backend == "onnxruntime"
    for key in ("map", "map_hash", "model_hash", "input_size", "hallway_ids", "created", "metrics"):
        assert key in m.meta
    assert m.meta["input_size"] == [640, 360]
    cached = cache / f"{m.meta['model_hash']}.g{GRAPH}.onnx"
    assert cached.is_file()
    stamp = cached.stat().st_mtime_ns
    load_model(model_file)
    assert cached.stat().st_mtime_ns == stamp            # exported once, then reused
    cached.write_bytes(b"garbage")                        # a damaged cache entry is rebuilt
    again = load_model(model_file)
    assert again.infer(np.zeros((360, 640, 3), np.uint8)).goal.shape == (2,)


def test_onnx_file_loads_without_torch(model_file, cache, tmp_path):
    m = load_model(model_file)
    onnx_path = cache / f"{m.meta['model_hash']}.g{GRAPH}.onnx"
    code = (
        "import sys; sys.modules['torch'] = None\n"       # any 'import torch' now fails
        "import numpy as np\n"
        "from hallnav.edge.inference import PerceptionModel\n"
        f"m = PerceptionModel.load({str(onnx_path)!r}, expect_map_hash='0badc0de')\n"
        "p = m.infer(np.zeros((360, 640, 3), np.uint8))\n"
        "print(m.backend, m.meta['model_hash'], p.hallway_probs.shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["onnxruntime", m.meta["model_hash"], "(64,)"]


def test_model_for_another_map_is_refused(model_file, cache):
    with pytest.raises(ModelError, match="trained for map 'toy'.*hash 0badc0de.*deadbeef"):
        load_model(model_file, backend="torch", expect_map_hash="deadbeef")
    with pytest.raises(ModelError, match="trained for map"):
        load_model(model_file, backend="onnxruntime", expect_map_hash="deadbeef")


@pytest.mark.parametrize("damage", ["garbage", "truncated", "flipped", "missing", "not-hallnav"])
def test_damaged_model_file_is_one_clear_error(model_file, tmp_path, cache, damage):
    import torch

    bad = tmp_path / "bad.pt"
    data = model_file.read_bytes()
    if damage == "garbage":
        bad.write_bytes(b"this is not a model\n" * 100)
    elif damage == "truncated":
        bad.write_bytes(data[: len(data) // 2])
    elif damage == "flipped":
        ck = torch.load(model_file, weights_only=True)
        ck["state_dict"]["hallway_head.0.weight"][0, 0] += 1      # silent corruption of one weight
        torch.save(ck, bad)
    elif damage == "not-hallnav":
        torch.save({"weights": torch.zeros(3)}, bad)
    for backend in ("torch", "onnxruntime"):
        with pytest.raises(ModelError) as err:
            load_model(bad, backend=backend)
        msg = str(err.value)
        assert "\n" not in msg and str(bad) in msg
        expected = {"garbage": "corrupt", "truncated": "corrupt", "flipped": "damaged", "missing": "not found",
                    "not-hallnav": "not a hallnav model"}[damage]
        assert expected in msg


def test_the_edge_runtime_refuses_a_training_checkpoint_and_names_the_export(model_file):
    with pytest.raises(ModelError, match=r"a training checkpoint; .*hallnav export --model .*\.pt --out .*\.onnx"):
        PerceptionModel.load(model_file)


def test_damaged_onnx_file_is_one_clear_error(tmp_path):
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"\x08\x07garbage")
    with pytest.raises(ModelError, match="not a loadable ONNX model"):
        PerceptionModel.load(bad)


@pytest.mark.parametrize("frame,expected", [
    (np.zeros((480, 640, 3), np.uint8), r"shape \(480, 640, 3\), expected \(360, 640, 3\)"),
    (np.zeros((360, 640), np.uint8), r"shape \(360, 640\)"),
    (np.zeros((360, 640, 4), np.uint8), r"shape \(360, 640, 4\)"),
    (np.zeros((360, 640, 3), np.float32), "dtype float32, expected uint8"),
    ([[0]], "numpy array"),
])
def test_bad_frame_is_one_clear_error(loaded, frame, expected):
    for m in loaded:
        with pytest.raises(ModelError, match=expected):
            m.infer(frame)


def test_unknown_backend(model_file):
    with pytest.raises(ModelError, match="unknown inference backend 'tensorrt'"):
        load_model(model_file, backend="tensorrt")


def test_export_command_writes_onnx_with_parity(model_file, tmp_path):
    from hallnav.cli import main

    out = tmp_path / "m.onnx"
    assert main(["export", "--model", str(model_file), "--out", str(out)]) == 0
    assert PerceptionModel.load(out).meta["model_hash"] == load_model(model_file, backend="torch").meta["model_hash"]


def test_the_exported_pads_fold_into_their_convolutions(model_file, tmp_path):
    """SAME padding exports folded into the strided convolutions' own pads: no Pad is left to run (each
    cost a Pad and two layout reorders in ONNX Runtime), and no shape arithmetic either."""
    import onnx

    from hallnav.cli import main

    out = tmp_path / "m.onnx"
    assert main(["export", "--model", str(model_file), "--out", str(out)]) == 0   # parity checked too
    graph = onnx.load(str(out)).graph
    ops = [n.op_type for n in graph.node]
    assert "Pad" not in ops and "Shape" not in ops
    strided = [n for n in graph.node if n.op_type == "Conv" and any(a.name == "strides" and a.ints[0] == 2
                                                                    for a in n.attribute)]
    assert len(strided) == 10                                   # the stem and four blocks, in each backbone
    assert all(list(next(a.ints for a in n.attribute if a.name == "pads")) != [0, 0, 0, 0] for n in strided)
