"""Paper B's PSPNet as a network of its own (``hallnav train-pspnet``), measured beside the walkable head.

    hallnav train-pspnet --data data/guide-train --test data/guide-test --model models/default.pt

The guide's walkable segmentation is a head on backbone B (hallnav.training.guide_heads): the frame's
features are paper A's, so the floor costs a head. Paper B runs PSPNet as a second network. This is that
design, small, at the same 640x360 input and the same 160x90 output: an encoder to 1/8 whose last stage
is dilated (as paper B's ResNet is, to keep 1/8), PSPNet's pyramid pooling into 1x1, 2x2 and 4x4 bins
(21 blocks), a 3x3 convolution, upsampled; an auxiliary output on the stride-4 stage adds its loss in
training (weight 0.4, PSPNet's). Trained from scratch (nothing is fetched) with paper B's Adam at lr
0.001, on the same frames as the head, and held out on the same frames.

It prints, for both: walkable IoU and pixel accuracy on the held-out frames, parameters, GFLOP a frame,
and milliseconds a frame in torch (eager, fp32, batch 1, the same threads) -- the head's figure is what
it adds to the network that the robot runs anyway.
"""

from __future__ import annotations

import math
import statistics
import time
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hallnav.shared.contract import INPUT_HEIGHT, INPUT_WIDTH
from hallnav.shared.progress import Progress
from hallnav.training.guide_heads import AUX_WEIGHT, WALKABLE_SIZE, PyramidPooling, _conv, walkable_target

PAPER_B_LR = 1e-3


def _down(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(cout),
                         nn.ReLU(inplace=True))


class SmallPSPNet(nn.Module):
    """RGB in [0, 1], (N, 3, 360, 640) -> walkable logits (N, 1, 90, 160) and, training, the aux logits."""

    def __init__(self, width: int = 16):
        super().__init__()
        w = width
        self.stem = nn.Sequential(_down(3, w // 2), _conv(w // 2, w // 2))                  # 1/2
        self.stage4 = nn.Sequential(_down(w // 2, w), _conv(w, w))                           # 1/4
        self.stage8 = nn.Sequential(_down(w, 2 * w), _conv(2 * w, 2 * w, dilation=2),         # 1/8, dilated
                                    _conv(2 * w, 2 * w, dilation=4))
        self.ppm = PyramidPooling(2 * w, w // 2)
        self.bottleneck = _conv(2 * w + 3 * (w // 2), 2 * w)
        self.walkable = nn.Conv2d(2 * w, 1, 1)
        self.aux = nn.Conv2d(w, 1, 1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f4 = self.stage4(self.stem(x))
        top = self.bottleneck(self.ppm(self.stage8(f4)))
        walk = F.interpolate(self.walkable(top), size=WALKABLE_SIZE, mode="bilinear", align_corners=False)
        return walk, self.aux(f4)


def _rgb(frames: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255.0


def load(data, rows, label: str) -> tuple[np.ndarray, np.ndarray]:
    """uint8 frames (N, 360, 640, 3) and walkable targets (N, 90, 160) of dataset ``rows``."""
    frames = np.empty((len(rows), INPUT_HEIGHT, INPUT_WIDTH, 3), np.uint8)
    walk = np.empty((len(rows), *WALKABLE_SIZE), np.float32)
    with Progress(len(rows), label, unit="frames") as bar:
        for k, i in enumerate(rows):
            mask = data.load_walkable(int(i), frame_size=True)
            if mask is None:
                raise ValueError(f"{data.root}: frame {int(i)} has no dense labels (generate with --dense-labels)")
            frames[k], walk[k] = data.load_image(int(i)), walkable_target(mask)
            bar.update()
    return frames, walk


def train(frames: np.ndarray, walk: np.ndarray, epochs: int = 6, batch: int = 8, width: int = 16,
          seed: int = 0) -> tuple[SmallPSPNet, list[float]]:
    """``SmallPSPNet`` trained on ``frames`` (Adam, lr 0.001); returns it and the per-epoch mean loss."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = SmallPSPNet(width)
    opt = torch.optim.Adam(net.parameters(), lr=PAPER_B_LR)
    n = len(frames)
    steps = math.ceil(n / batch)
    history = []
    with Progress(epochs * steps, "train small PSPNet", unit="steps") as bar:
        for epoch in range(epochs):
            net.train()
            total = 0.0
            for idx in np.array_split(rng.permutation(n), steps):
                target = torch.from_numpy(walk[idx])[:, None]
                out, aux = net(_rgb(frames[idx]))
                aux_target = F.interpolate(target, size=aux.shape[-2:], mode="area")
                loss = F.binary_cross_entropy_with_logits(out, target) + \
                    AUX_WEIGHT * F.binary_cross_entropy_with_logits(aux, aux_target)
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(idx) / n
                bar.update(note=f"epoch {epoch + 1} loss {float(loss.detach()):.3f}")
            history.append(round(total, 4))
    return net.eval(), history


def predict(net: SmallPSPNet, frames: np.ndarray, batch: int = 16) -> np.ndarray:
    """Walkable probabilities (N, 90, 160)."""
    out = []
    with torch.inference_mode():
        for s in range(0, len(frames), batch):
            out.append(torch.sigmoid(net(_rgb(frames[s:s + batch]))[0][:, 0]).numpy())
    return np.concatenate(out)


def ms_per_frame(fn, runs: int = 20) -> float:
    """Median milliseconds of ``fn()`` over ``runs`` calls, after 3 warm-up calls."""
    times = []
    with torch.inference_mode():
        for k in range(runs + 3):
            t0 = time.perf_counter()
            fn()
            if k >= 3:
                times.append((time.perf_counter() - t0) * 1000.0)
    return statistics.median(times)


def compare_command(model: str, data: str, test: str, epochs: int = 6, width: int = 16,
                    threads: int | None = None, seed: int = 0, limit: int | None = None,
                    out: str | None = None) -> dict[str, Any]:
    """``hallnav train-pspnet``: the small PSPNet trained and held out, beside ``model``'s walkable head."""
    from hallnav.shared import atomic
    from hallnav.shared.dataset_reader import read_dataset
    from hallnav.training.bench import count_flops
    from hallnav.training.checkpoint import read_checkpoint, torch_net
    from hallnav.training.guide_train import predict_heads, same_map, trunk_maps, trunk_session, walkable_figures

    if threads:
        torch.set_num_threads(threads)
    ckpt = read_checkpoint(model)
    net = torch_net(ckpt)
    if net.guide is None:
        raise ValueError(f"{model}: no guide heads to compare with (hallnav train-guide gives them)")
    train_data, test_data = read_dataset(data), read_dataset(test)
    same_map(ckpt, train_data, test_data)
    rows = np.arange(len(train_data.records) if limit is None else min(limit, len(train_data.records)))
    test_rows = np.arange(len(test_data.records))
    frames, walk = load(train_data, rows, "training frames")
    t0 = time.monotonic()
    small, history = train(frames, walk, epochs, 8, width, seed)
    train_s = time.monotonic() - t0
    del frames, walk
    test_frames, _ = load(test_data, test_rows, "test frames")
    mine = walkable_figures(predict(small, test_frames), test_data, test_rows)
    maps = trunk_maps(trunk_session(net, threads), test_data, test_rows, label="test maps")
    head = walkable_figures(predict_heads(net.guide.eval(), maps)[0], test_data, test_rows)
    one = _rgb(test_frames[:1])
    f = {k: torch.from_numpy(v[:1].astype(np.float32)) for k, v in maps.items()}
    backbone = _without_guide(net)
    result = {
        "frames": {"train": len(rows), "test": len(test_rows)}, "epochs": epochs, "loss": history,
        "train_s": round(train_s, 1), "threads": torch.get_num_threads(),
        "small_pspnet": {**mine, "params": sum(p.numel() for p in small.parameters()),
                         "gflop": count_flops(small) / 1e9, "ms": ms_per_frame(lambda: small(one))},
        "head": {**head, "params": sum(p.numel() for p in net.guide.parameters()),
                 "gflop": (count_flops(net) - backbone) / 1e9,
                 "ms": ms_per_frame(lambda: net.guide(f["f8"], f["f16"], f["f32"]))},
    }
    if out:
        atomic.write_bytes(out, _state_bytes(small, width, result))
    return result


def _without_guide(net) -> int:
    """FLOPs of ``net`` without its guide heads (what the robot runs for paper A alone)."""
    from hallnav.training.bench import count_flops

    guide, net.guide = net.guide, None
    try:
        return count_flops(net)
    finally:
        net.guide = guide


def _state_bytes(net: SmallPSPNet, width: int, result: dict) -> bytes:
    import io

    buf = io.BytesIO()
    torch.save({"state_dict": net.state_dict(), "width": width, "figures": result}, buf)
    return buf.getvalue()


def format_result(r: dict[str, Any]) -> list[str]:
    rows = [("separate small PSPNet", r["small_pspnet"]), ("walkable head on backbone B", r["head"])]
    lines = [f"walkable floor on {r['frames']['test']} held-out frames (trained on {r['frames']['train']}, "
             f"{r['epochs']} epochs, {r['train_s']:.0f} s); torch eager fp32, batch 1, {r['threads']} threads:",
             f"  {'':<30}{'IoU':>8}{'pixel acc':>11}{'params':>11}{'GFLOP':>8}{'ms':>8}"]
    for name, f in rows:
        lines.append(f"  {name:<30}{f['walkable_iou']:8.4f}{100 * f['pixel_accuracy']:10.2f}%{f['params']:11,}"
                     f"{f['gflop']:8.2f}{f['ms']:8.1f}")
    lines.append("  (the head's GFLOP and ms are what it adds: backbone B runs for paper A's driveable head anyway)")
    return lines
