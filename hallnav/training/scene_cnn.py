"""Paper B's scene-classification positioning: which block of the map a frame was taken in.

Usage::

    hallnav dataset generate --n 10000 --seed 24 --approach-share 0.1 --out data/scene
    hallnav train-scene --data data/scene --out models/scene.pt --epochs 30
    hallnav train-scene --data data/scene --out /tmp/s.pt --epochs 2 --limit 500   # a quick look

Paper B divides the floor into blocks 100-120 cm apart and classifies a 64x64
RGB image of the scene into its block with a small CNN: 3x3 convolutions with
32, 64 and 128 feature maps, two layers each (stride 1, ReLU), each pair
followed by 2x2 max-pooling, fully connected 1024 and 512, softmax over the
blocks; Adam, lr 0.001, cross-entropy. ``SceneCNN`` is that network; the blocks
are the map's (``Map.blocks``: every directed hallway cut into ~1.1 m blocks),
so a class is (directed hallway, block along it) and the view's direction is
part of the answer. The block's centre gives the position (x, y on the map,
and metres along its hallway); the error is reported in metres and in paper
B's pixels (0.705 cm per pixel).

The labels come from the simulator: every generated frame's ``pose`` carries
its ``block`` (``hallnav.sim.collect``). One dataset is split by frame index
(every ``HELD_OUT_EVERY``-th frame is held out), so the test frames are poses
the network never saw, in the same building -- as paper B tests on the place
it was trained for.

``export_onnx`` writes the network for the edge (``hallnav.edge.scene`` runs
it with ONNX Runtime; the robot never imports torch); its input is the
64x64 RGB image as uint8, its output the block logits.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from hallnav.shared import atomic
from hallnav.shared.dataset_reader import read_dataset
from hallnav.shared.mapfile import Map, load_map
from hallnav.shared.progress import Progress

FORMAT = "hallnav-scene"
ARCH = "paperb-scene64"
SIZE = 64  # paper B: 64x64 RGB input
PAPER_CM_PER_PX = 0.705  # paper B's map scale: its errors are in pixels of this size
PAPER_ACCURACY = 0.94
PAPER_ERROR_PX = (9.25, 3.65)
HELD_OUT_EVERY = 5  # frame index % 5 == 0: the held-out fifth


class SceneCNN(nn.Module):
    """Paper B's scene classifier: 3x(conv-conv-pool) with 32/64/128 maps, FC 1024, FC 512, blocks."""

    def __init__(self, num_blocks: int):
        super().__init__()
        layers: list[nn.Module] = []
        cin = 3
        for cout in (32, 64, 128):
            layers += [nn.Conv2d(cin, cout, 3, padding=1), nn.ReLU(inplace=True),
                       nn.Conv2d(cout, cout, 3, padding=1), nn.ReLU(inplace=True), nn.MaxPool2d(2)]
            cin = cout
        self.features = nn.Sequential(*layers)
        side = SIZE // 8
        self.classifier = nn.Sequential(nn.Flatten(), nn.Linear(128 * side * side, 1024), nn.ReLU(inplace=True),
                                        nn.Linear(1024, 512), nn.ReLU(inplace=True), nn.Linear(512, num_blocks))

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        """``rgb``: (N, 64, 64, 3) uint8 or float 0..255; returns block logits (N, blocks)."""
        x = rgb.float().permute(0, 3, 1, 2) / 127.5 - 1.0
        return self.classifier(self.features(x))


@dataclass
class SceneData:
    """The frames of a dataset at 64x64 with their positioning labels."""

    images: np.ndarray  # (N, 64, 64, 3) uint8
    block: np.ndarray  # (N,) int64: index into Map.blocks
    hallway: np.ndarray  # (N,) directed hallway
    along: np.ndarray  # (N,) metres along it
    xy: np.ndarray  # (N, 2) map metres
    index: np.ndarray  # (N,) frame index in the dataset

    def subset(self, rows: np.ndarray) -> SceneData:
        return SceneData(self.images[rows], self.block[rows], self.hallway[rows], self.along[rows], self.xy[rows],
                         self.index[rows])

    def held_out(self) -> np.ndarray:
        return self.index % HELD_OUT_EVERY == 0

    def __len__(self) -> int:
        return len(self.block)


def shrink(rgb: np.ndarray) -> np.ndarray:
    """A 640x360 frame as the scene network's 64x64 input (area averaging, the aspect not kept: paper B)."""
    import cv2

    return cv2.resize(rgb, (SIZE, SIZE), interpolation=cv2.INTER_AREA)


def load_scene_data(data_dir: str | Path, map_: Map, limit: int | None = None, progress: bool = True) -> SceneData:
    """Read a dataset whose frames carry ``pose.block`` (``hallnav dataset generate``) at 64x64."""
    from hallnav.shared.dataset import DatasetError, decode_image

    ds = read_dataset(data_dir)
    if ds.manifest.get("map_hash") not in (None, map_.hash):
        raise DatasetError(f"{data_dir}: made on map {ds.manifest.get('map_hash')}, not {map_.hash} ({map_.name})")
    records = [r for r in ds.records if isinstance(r.get("pose"), dict) and "block" in r["pose"]]
    if not records:
        raise DatasetError(f"{data_dir}: no frame has a pose with a block label (generate it with hallnav dataset "
                           f"generate)")
    if limit is not None:
        records = records[:limit]
    n = len(records)
    images = np.zeros((n, SIZE, SIZE, 3), np.uint8)
    bar = Progress(n, "load scene frames", unit="frames") if progress else None
    for k, rec in enumerate(records):
        images[k] = shrink(decode_image((Path(data_dir) / rec["image"]).read_bytes(), rec["image"]))
        if bar:
            bar.update()
    poses = [r["pose"] for r in records]
    block = np.array([p["block"] for p in poses], np.int64)
    if block.min() < 0 or block.max() >= len(map_.blocks):
        raise DatasetError(f"{data_dir}: block labels outside 0..{len(map_.blocks) - 1} of map {map_.name}")
    return SceneData(images, block, np.array([p["hallway"] for p in poses], np.int64),
                     np.array([p["along_m"] for p in poses], float), np.array([[p["x"], p["y"]] for p in poses]),
                     np.array([r["index"] for r in records], np.int64))


def block_points(map_: Map) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(hallway, along, xy) of every block's centre, indexed like ``Map.blocks``."""
    hallway, along, xy = [], [], []
    for b in range(len(map_.blocks)):
        hid, s = map_.block_centre(b)
        hallway.append(hid)
        along.append(s)
        xy.append(map_.directed[hid].point_at(s))
    return np.array(hallway), np.array(along), np.array(xy)


def figures(pred: np.ndarray, data: SceneData, map_: Map) -> dict[str, Any]:
    """Accuracy and position error of predicted blocks against the frames' true positions."""
    hallway, along, xy = block_points(map_)
    err = np.abs(xy[pred] - data.xy)
    dist = np.hypot(err[:, 0], err[:, 1])
    same = hallway[pred] == data.hallway
    along_err = np.abs(along[pred] - data.along)[same]
    return {
        "frames": int(len(data)), "blocks": len(map_.blocks),
        "accuracy": float(np.mean(pred == data.block)),
        "hallway_accuracy": float(np.mean(same)),
        "within_one_block": float(np.mean(same & (np.abs(along[pred] - data.along) <= 1.5 * map_.block_m))),
        "error_m": [float(err[:, 0].mean()), float(err[:, 1].mean())],
        "error_px": [float(err[:, 0].mean() * 100 / PAPER_CM_PER_PX), float(err[:, 1].mean() * 100 / PAPER_CM_PER_PX)],
        "median_m": float(np.median(dist)), "p90_m": float(np.quantile(dist, 0.9)),
        "along_rms_m": float(np.sqrt(np.mean(along_err ** 2))) if len(along_err) else None,
    }


def predict(net: nn.Module, images: np.ndarray, batch: int = 256) -> np.ndarray:
    net.eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(images), batch):
            out.append(net(torch.from_numpy(images[i:i + batch])).argmax(1).numpy())
    return np.concatenate(out) if out else np.zeros(0, np.int64)


def _augment(batch: np.ndarray, rng: np.random.Generator) -> torch.Tensor:
    """Brightness and noise, as the main network's training does (paper A): lighting varies, places do not."""
    x = batch.astype(np.float32) * rng.uniform(0.7, 1.3, (len(batch), 1, 1, 1)).astype(np.float32)
    x += rng.normal(0.0, 4.0, x.shape).astype(np.float32)
    return torch.from_numpy(np.clip(x, 0, 255))


def train_scene(data: SceneData, map_: Map, epochs: int = 30, batch: int = 64, lr: float = 1e-3, seed: int = 0,
                threads: int | None = None, progress: bool = True) -> tuple[SceneCNN, dict[str, Any]]:
    """Train on the frames that are not held out; returns the network and its held-out figures."""
    if threads:
        torch.set_num_threads(threads)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    test_rows = data.held_out()
    train, test = data.subset(~test_rows), data.subset(test_rows)
    if len(train) == 0 or len(test) == 0:
        raise ValueError(f"need frames both to train on and to hold out, got {len(train)} and {len(test)}")
    net = SceneCNN(len(map_.blocks))
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    loss_fn = nn.CrossEntropyLoss()
    steps = math.ceil(len(train) / batch)
    bar = Progress(epochs * steps, "train scene CNN", unit="steps") if progress else None
    t0 = time.monotonic()
    history = []
    for epoch in range(epochs):
        net.train()
        order = rng.permutation(len(train))
        total = 0.0
        for i in range(steps):
            rows = order[i * batch:(i + 1) * batch]
            loss = loss_fn(net(_augment(train.images[rows], rng)), torch.from_numpy(train.block[rows]))
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss) * len(rows)
            if bar:
                bar.update(note=f"epoch {epoch + 1} loss {float(loss):.3f}")
        history.append(round(total / len(train), 4))
    result = figures(predict(net, test.images), test, map_)
    result.update(train_frames=len(train), epochs=epochs, train_s=round(time.monotonic() - t0, 1),
                  loss=history, paper={"accuracy": PAPER_ACCURACY, "error_px": list(PAPER_ERROR_PX),
                                       "error_m": [PAPER_ERROR_PX[0] * PAPER_CM_PER_PX / 100,
                                                   PAPER_ERROR_PX[1] * PAPER_CM_PER_PX / 100]})
    return net, result


def save(net: SceneCNN, map_: Map, meta: dict[str, Any], out: str | Path) -> Path:
    """Write the checkpoint (weights + map hash, block count, figures) and its ONNX beside it."""
    out = Path(out)
    meta = {**meta, "map": map_.name, "map_hash": map_.hash, "blocks": len(map_.blocks), "block_m": map_.block_m}
    state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    with atomic.target(out, suffix=".pt") as tmp:
        torch.save({"format": FORMAT, "arch": ARCH, "state_dict": state, "meta": meta}, tmp)
    export_onnx(net, meta, out.with_suffix(".onnx"))
    return out


def load(path: str | Path) -> tuple[SceneCNN, dict[str, Any]]:
    from hallnav.shared.modelfile import ModelError

    try:
        ckpt = torch.load(Path(path), map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise ModelError(f"{path}: scene model not found") from None
    except Exception as exc:  # a damaged zip/pickle raises many types
        raise ModelError(f"{path}: not a readable scene model ({type(exc).__name__})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ModelError(f"{path}: not a hallnav scene model (expected format {FORMAT!r})")
    net = SceneCNN(int(ckpt["meta"]["blocks"]))
    net.load_state_dict(ckpt["state_dict"])
    return net.eval(), ckpt["meta"]


def export_onnx(net: SceneCNN, meta: dict[str, Any], out: str | Path) -> Path:
    """The network for the edge: input ``rgb`` (N, 64, 64, 3) uint8, output ``logits``; metadata as JSON."""
    import onnx

    out = Path(out)
    net = net.eval()
    dummy = torch.zeros(1, SIZE, SIZE, 3, dtype=torch.uint8)

    with atomic.target(out, suffix=".onnx") as tmp:
        torch.onnx.export(net, (dummy,), str(tmp), input_names=["rgb"], output_names=["logits"],
                          dynamic_axes={"rgb": {0: "n"}, "logits": {0: "n"}}, opset_version=17, dynamo=False)
        model = onnx.load(str(tmp))
        entry = model.metadata_props.add()
        entry.key, entry.value = "hallnav_scene", json.dumps(meta, sort_keys=True)
        onnx.save(model, str(tmp))
    return out


def train_command(data: str, out: str, map_path: str | None, epochs: int, batch: int, lr: float, seed: int,
                  limit: int | None, threads: int | None) -> dict[str, Any]:
    map_ = load_map(map_path) if map_path else None
    if map_ is None:
        from hallnav.shared.mapfile import default_map_path

        map_ = load_map(default_map_path())
    scene = load_scene_data(data, map_, limit)
    net, result = train_scene(scene, map_, epochs, batch, lr, seed, threads)
    save(net, map_, {"test": result, "data": str(data), "seed": seed}, out)
    return result
