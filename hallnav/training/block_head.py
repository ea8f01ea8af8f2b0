"""A block head on backbone A (``hallnav train-block-head``): hallnav's alternative to paper B's scene CNN.

Usage:
    hallnav dataset generate-test --n 10000 --seed 2400 --world-seed 0 --out data/scene
    hallnav train-block-head --data data/scene --model models/default.pt --json block-head.json

Paper A's backbone A already looks at every frame to name the hallway; its pooled 1280 features also say
where along it. The head -- 1280 -> 512 -> one output per block of the map, LeakyReLU, dropout -- is
trained on those features (computed once per frame through ONNX Runtime, backbone frozen) with AdamW
and cosine decay, on the same frames and the same held-out fifth as ``hallnav train-scene`` (paper B's
scene CNN), and reports the same figures: block accuracy, right hallway, within one block, position
error in metres and paper B's pixels, and its cost per frame (the head only: backbone A runs anyway).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from hallnav.shared.progress import Progress
from hallnav.training.scene_cnn import SceneData, figures


class PooledA(nn.Module):
    """uint8 RGB (N,360,640,3) -> backbone A's pooled 1280 features."""

    def __init__(self, net):
        super().__init__()
        self.backbone = net.backbone_a

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        return self.backbone.forward_features(rgb.permute(0, 3, 1, 2).float() / 255.0)


def pooled_features(net, data_dir: str | Path, records: list[dict], threads: int | None = None,
                    batch: int = 8) -> np.ndarray:
    """Backbone A's pooled features of ``records`` (float32, N x 1280), through ONNX Runtime."""
    from hallnav.shared.dataset import decode_image
    from hallnav.training.export import part_session

    session = part_session(PooledA(net), ("fa",), threads)
    out = np.zeros((len(records), 1280), np.float32)
    with Progress(len(records), "backbone A features", unit="frames") as bar:
        for s in range(0, len(records), batch):
            rows = records[s:s + batch]
            frames = np.stack([decode_image((Path(data_dir) / r["image"]).read_bytes(), r["image"]) for r in rows])
            out[s:s + len(rows)] = session.run(None, {"rgb": frames})[0]
            bar.update(len(rows))
    return out


def train_block_head(feats: np.ndarray, data: SceneData, map_, epochs: int = 60, hidden: int = 512,
                     seed: int = 0) -> tuple[nn.Module, dict[str, Any]]:
    """Train on the frames that are not held out; the held-out figures (scene_cnn.figures) and the cost."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    test = data.held_out()
    train_rows = np.flatnonzero(~test)
    mu, sd = feats[~test].mean(0), feats[~test].std(0) + 1e-6
    x = torch.from_numpy(((feats - mu) / sd).astype(np.float32))
    y = torch.from_numpy(data.block)
    head = nn.Sequential(nn.Dropout(0.2), nn.Linear(feats.shape[1], hidden), nn.LeakyReLU(0.01), nn.Dropout(0.2),
                         nn.Linear(hidden, len(map_.blocks)))
    opt = torch.optim.AdamW(head.parameters(), lr=1e-3, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs)
    t0 = time.monotonic()
    batches = max(1, len(train_rows) // 128)
    with Progress(epochs * batches, "train block head", unit="steps") as bar:
        for _ in range(epochs):
            head.train()
            for rows in np.array_split(rng.permutation(train_rows), batches):
                loss = nn.functional.cross_entropy(head(x[rows] + 0.1 * torch.randn(len(rows), x.shape[1])), y[rows])
                opt.zero_grad()
                loss.backward()
                opt.step()
                bar.update()
            sched.step()
    train_s = time.monotonic() - t0
    head.eval()
    with torch.no_grad():
        pred = head(x[test]).argmax(1).numpy()
        one = x[:1]
        t1 = time.perf_counter()
        for _ in range(200):
            head(one)
        head_ms = (time.perf_counter() - t1) / 200 * 1000
    result = figures(pred, data.subset(test), map_)
    result.update(train_frames=int(len(train_rows)), epochs=epochs, train_s=round(train_s, 1),
                  head_ms=round(head_ms, 3), head_params=sum(p.numel() for p in head.parameters()))
    return head, result


def command(data: str, model: str, epochs: int, threads: int | None, limit: int | None) -> dict[str, Any]:
    from hallnav.shared.dataset_reader import read_dataset
    from hallnav.shared.mapfile import load_map
    from hallnav.shared.paths import shipped
    from hallnav.training.checkpoint import read_checkpoint, torch_net

    if threads:
        torch.set_num_threads(threads)
    map_ = load_map(shipped("deploy/maps/default.yaml"))
    ds = read_dataset(data)
    records = [r for r in ds.records if isinstance(r.get("pose"), dict) and "block" in r["pose"]][:limit]
    if not records:
        raise ValueError(f"{data}: no frame has a block label (hallnav dataset generate / generate-test)")
    ckpt = read_checkpoint(model)
    if ds.manifest.get("map_hash") != map_.hash or ckpt["meta"].get("map_hash") != map_.hash:
        raise ValueError(f"{data} and {model} must both be of the default map ({map_.hash})")
    poses = [r["pose"] for r in records]
    scene = SceneData(np.zeros((len(records), 1, 1, 3), np.uint8), np.array([p["block"] for p in poses]),
                      np.array([p["hallway"] for p in poses]), np.array([p["along_m"] for p in poses]),
                      np.array([[p["x"], p["y"]] for p in poses]), np.array([r["index"] for r in records]))
    t0 = time.monotonic()
    feats = pooled_features(torch_net(ckpt), data, records, threads)
    _, result = train_block_head(feats, scene, map_, epochs)
    result.update(features_s=round(time.monotonic() - t0 - result["train_s"], 1), model=model, data=data)
    return result
