"""Train and evaluate the guide heads (``hallnav train-guide``) on the frozen network.

The backbones stay as they are -- the four paper-A outputs do not change by a bit -- so backbone B's three
feature maps (hallnav.training.guide_heads) are computed once per frame through ONNX Runtime and kept in
memory (float16, 0.65 MB a frame), and an epoch runs only the heads. Labels come from a dataset made with
``--dense-labels``: the walkable mask and the object boxes.

Figures, on the held-out dataset, next to paper B's: walkable IoU and pixel accuracy (at 640x360, the
head's 160x90 output upsampled), and detection average precision at IoU 0.5 per class (all-points
interpolated precision-recall, as VOC since 2010).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from hallnav.edge.guide.detect import decode
from hallnav.shared.contract import OBJECT_CLASSES
from hallnav.shared.progress import Progress
from hallnav.training.guide_heads import GuideHeads, GuideOutputs, detection_target, losses, walkable_target

PAPER_B = {"walkable_iou": 0.4204, "pixel_accuracy": 0.80}   # PSPNet on ADE20K's 150 classes (paper B)
TARGETS = {"walkable_iou": 0.95, "pixel_accuracy": 0.98, "map50": 0.8}   # the guide's targets, default building
MAPS = ("f8", "f16", "f32")


class TrunkMaps(torch.nn.Module):
    """uint8 RGB (N,360,640,3) -> backbone B's f8, f16, f32 (what the guide heads read)."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, rgb: torch.Tensor):
        return self.net.backbone_b_maps(rgb.permute(0, 3, 1, 2).float() / 255.0)


def trunk_session(net, threads: int | None = None):
    """An ONNX Runtime session of ``TrunkMaps(net)``."""
    from hallnav.training.export import part_session

    return part_session(TrunkMaps(net), MAPS, threads)


def trunk_maps(session, data, rows, batch: int = 8, label: str = "backbone B maps") -> dict[str, np.ndarray]:
    """f8, f16, f32 of dataset ``rows`` (float16 arrays)."""
    out: dict[str, list[np.ndarray]] = {m: [] for m in MAPS}
    with Progress(len(rows), label, unit="frames") as bar:
        for s in range(0, len(rows), batch):
            idx = rows[s:s + batch]
            frames = np.stack([data.load_image(int(i)) for i in idx])
            for name, value in zip(MAPS, session.run(None, {"rgb": frames})):
                out[name].append(value.astype(np.float16))
            bar.update(len(idx))
    return {m: np.concatenate(v) for m, v in out.items()}


def targets(data, rows) -> dict[str, np.ndarray]:
    """The heads' training targets of dataset ``rows`` (frames without dense labels are an error)."""
    walk, aux, heat, box, mask = [], [], [], [], []
    for i in rows:
        m = data.load_walkable(int(i), frame_size=True)
        if m is None:
            raise ValueError(f"{data.root}: frame {int(i)} has no dense labels (generate with --dense-labels)")
        walk.append(walkable_target(m))
        aux.append(walkable_target(m, (23, 40)))
        h, b, k = detection_target(data.objects(int(i)))
        heat.append(h), box.append(b), mask.append(k)
    return {"walk": np.stack(walk), "aux": np.stack(aux), "heat": np.stack(heat), "box": np.stack(box),
            "mask": np.stack(mask)}


def _batch(arrays: dict[str, np.ndarray], idx: np.ndarray) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(np.ascontiguousarray(v[idx]).astype(np.float32)) for k, v in arrays.items()}


def train_heads(maps: dict[str, np.ndarray], tgt: dict[str, np.ndarray], epochs: int = 12, batch: int = 16,
                lr: float = 2e-3, seed: int = 0, width: int = 64) -> tuple[GuideHeads, list[dict]]:
    """Train ``GuideHeads`` (AdamW, cosine decay); returns them and the per-epoch mean losses."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    heads = GuideHeads(width)
    opt = torch.optim.AdamW(heads.parameters(), lr=lr, weight_decay=1e-4)
    n = len(tgt["walk"])
    steps = math.ceil(n / batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=epochs * steps, pct_start=0.1)
    history = []
    with Progress(epochs * steps, "train guide heads", unit="steps") as bar:
        for epoch in range(epochs):
            heads.train()
            sums: dict[str, float] = {}
            for idx in np.array_split(rng.permutation(n), steps):
                f = _batch(maps, idx)
                t = _batch(tgt, idx)
                parts = losses(heads(f["f8"], f["f16"], f["f32"]), t["walk"], t["aux"], t["heat"], t["box"],
                               t["mask"])
                loss = sum(parts.values())
                opt.zero_grad()
                loss.backward()
                opt.step()
                sched.step()
                for k, v in parts.items():
                    sums[k] = sums.get(k, 0.0) + float(v.detach()) * len(idx) / n
                bar.update(note=f"epoch {epoch + 1} loss {float(loss.detach()):.3f}")
            history.append({k: round(v, 4) for k, v in sums.items()})
    return heads.eval(), history


def predict_heads(heads: GuideHeads, maps: dict[str, np.ndarray], batch: int = 32):
    """(walkable probabilities (N, 90, 160), heat probabilities (N, K, 45, 80), boxes (N, 4, 45, 80))."""
    walk, heat, box = [], [], []
    with torch.no_grad():
        for s in range(0, len(maps["f8"]), batch):
            f = {k: torch.from_numpy(v[s:s + batch].astype(np.float32)) for k, v in maps.items()}
            out: GuideOutputs = heads(f["f8"], f["f16"], f["f32"])
            walk.append(torch.sigmoid(out.walkable[:, 0]).numpy())
            heat.append(torch.sigmoid(out.heat).numpy())
            box.append(out.box.numpy())
    return np.concatenate(walk), np.concatenate(heat), np.concatenate(box)


# --- figures --------------------------------------------------------------------------------------

def box_iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def average_precision(detections: list[tuple[int, float, tuple]], truths: dict[int, list[tuple]],
                      iou: float = 0.5) -> float | None:
    """AP of one class: ``detections`` (frame, score, box), ``truths`` frame -> boxes; None without truths."""
    total = sum(len(v) for v in truths.values())
    if total == 0:
        return None
    used = {f: [False] * len(v) for f, v in truths.items()}
    tp = []
    for frame, _, box in sorted(detections, key=lambda d: -d[1]):
        best, j = 0.0, -1
        for k, t in enumerate(truths.get(frame, [])):
            o = box_iou(box, t)
            if o > best and not used[frame][k]:
                best, j = o, k
        hit = best >= iou
        if hit:
            used[frame][j] = True
        tp.append(hit)
    if not tp:
        return 0.0
    tps = np.cumsum(tp)
    recall = tps / total
    precision = tps / np.arange(1, len(tp) + 1)
    # all-points interpolation: precision made monotone, integrated over recall
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    r = np.concatenate([[0.0], recall])
    return float(np.sum((r[1:] - r[:-1]) * precision))


def walkable_figures(walk: np.ndarray, data, rows) -> dict[str, float]:
    """Walkable IoU and pixel accuracy of probabilities ``walk`` (N, 90, 160) at the frames' own size."""
    inter = union = correct = pixels = 0
    for k, i in enumerate(rows):
        m = data.load_walkable(int(i), frame_size=True)
        p = F.interpolate(torch.from_numpy(walk[k][None, None]), size=m.shape, mode="bilinear",
                          align_corners=False)[0, 0].numpy() >= 0.5
        inter += int(np.sum(p & m))
        union += int(np.sum(p | m))
        correct += int(np.sum(p == m))
        pixels += m.size
    return {"walkable_iou": inter / max(union, 1), "pixel_accuracy": correct / max(pixels, 1)}


def figures(walk: np.ndarray, heat: np.ndarray, box: np.ndarray, data, rows, min_pixels: int = 50) -> dict[str, Any]:
    """Walkable IoU and pixel accuracy over the frames, AP@0.5 per class (objects of ``min_pixels`` or more
    visible pixels; smaller ones neither count nor are counted against)."""
    dets: dict[str, list] = {c: [] for c in OBJECT_CLASSES}
    truths: dict[str, dict[int, list]] = {c: {} for c in OBJECT_CLASSES}
    ignore: dict[str, dict[int, list]] = {c: {} for c in OBJECT_CLASSES}
    for k, i in enumerate(rows):
        for ob in data.objects(int(i)):
            if ob["class"] in truths:
                (truths if ob.get("pixels", min_pixels) >= min_pixels else ignore)[ob["class"]].setdefault(
                    k, []).append(tuple(ob["box"]))
        for d in decode(heat[k], box[k], threshold=0.05, top_k=50):
            if not any(box_iou(d.box, t) >= 0.5 for t in ignore[d.name].get(k, [])):
                dets[d.name].append((k, d.score, d.box))
    ap = {c: average_precision(dets[c], truths[c]) for c in OBJECT_CLASSES}
    return {"frames": len(rows), **walkable_figures(walk, data, rows),
            "ap50": {c: (round(v, 4) if v is not None else None) for c, v in ap.items()},
            "objects": {c: sum(len(v) for v in truths[c].values()) for c in OBJECT_CLASSES},
            "recall_by_size": {c: recall_by_size(dets[c], truths[c]) for c in OBJECT_CLASSES if truths[c]},
            "paper_b": PAPER_B, "targets": TARGETS}


SIZE_BINS = (0.0, 40.0, 80.0, 160.0, math.inf)   # a box's size: the square root of its area, pixels


def recall_by_size(detections: list[tuple[int, float, tuple]], truths: dict[int, list[tuple]],
                   iou: float = 0.5) -> list[dict[str, Any]]:
    """Per ``SIZE_BINS`` bin: how many true boxes, and the share that some detection of the class meets at
    ``iou`` (where the detector misses: small, far objects cover a few cells of its stride-8 map)."""
    found: list[tuple[float, bool]] = []
    for frame, boxes in truths.items():
        mine = [d[2] for d in detections if d[0] == frame]
        for t in boxes:
            found.append((math.sqrt(max(0.0, (t[2] - t[0]) * (t[3] - t[1]))),
                          any(box_iou(b, t) >= iou for b in mine)))
    out = []
    for lo, hi in zip(SIZE_BINS[:-1], SIZE_BINS[1:]):
        hits = [hit for size, hit in found if lo <= size < hi]
        out.append({"px": [lo, hi if math.isfinite(hi) else None], "n": len(hits),
                    "recall": round(sum(hits) / len(hits), 3) if hits else None})
    return out


def format_figures(f: dict[str, Any]) -> list[str]:
    ap = ", ".join(f"{c} {v:.3f} ({f['objects'][c]})" for c, v in f["ap50"].items() if v is not None)
    return [f"walkable IoU {f['walkable_iou']:.4f} (target >= {TARGETS['walkable_iou']}; paper B's PSPNet "
            f"{PAPER_B['walkable_iou']:.4f} mean IoU on ADE20K's 150 classes)",
            f"pixel accuracy {f['pixel_accuracy']:.4f} (target >= {TARGETS['pixel_accuracy']}; paper B "
            f"{PAPER_B['pixel_accuracy']:.2f})",
            f"detection AP@0.5 (objects): {ap} (target >= {TARGETS['map50']} for person, chair, table)",
            "recall@0.5 by box size (sqrt of its area) under 40 / 40-80 / 80-160 / 160+ px: " + "; ".join(
                f"{c} " + " / ".join("-" if b["recall"] is None else f"{b['recall']:.2f}" for b in bins)
                for c, bins in f.get("recall_by_size", {}).items())]


def timed(fn, *args) -> tuple[Any, float]:
    t0 = time.monotonic()
    out = fn(*args)
    return out, time.monotonic() - t0


def same_map(ckpt: dict, *datasets) -> None:
    """Raise unless every dataset was made on the model's map (its building's frames)."""
    for d in datasets:
        if d.manifest.get("map_hash") != ckpt["meta"].get("map_hash"):
            raise ValueError(f"{d.root}: made on map {d.manifest.get('map_hash')}, the model's is "
                             f"{ckpt['meta'].get('map_hash')}")


def train_command(model: str, data: str, test: str, out: str, epochs: int = 8, width: int = 48,
                  threads: int | None = None, seed: int = 0) -> dict[str, Any]:
    """``hallnav train-guide``: the guide heads trained on ``data``, held out on ``test``, written with the
    network to ``out`` (the four paper-A outputs bit for bit as in ``model``)."""
    from hallnav.shared.dataset_reader import read_dataset
    from hallnav.training.checkpoint import read_checkpoint, torch_net
    from hallnav.training.train import save_model

    if threads:
        torch.set_num_threads(threads)
    ckpt = read_checkpoint(model)
    net = torch_net(ckpt)
    train_data, test_data = read_dataset(data), read_dataset(test)
    same_map(ckpt, train_data, test_data)
    session = trunk_session(net, threads)
    rows, test_rows = np.arange(len(train_data.records)), np.arange(len(test_data.records))
    (maps, maps_s), test_maps = timed(trunk_maps, session, train_data, rows), trunk_maps(session, test_data,
                                                                                         test_rows, label="test maps")
    (heads, history), train_s = timed(train_heads, maps, targets(train_data, rows), epochs, 16, 2e-3, seed, width)
    half = ckpt["meta"].get("precision") == "fp16"
    if half:   # what the file will hold
        heads.half().float()
    result = figures(*predict_heads(heads, test_maps), test_data, test_rows)
    net.guide = heads
    meta = {k: v for k, v in ckpt["meta"].items() if k not in ("model_hash", "precision")}
    meta["guide_heads"] = {"width": width, "epochs": epochs, "data": str(data), "frames": len(rows),
                           "test": str(test), "maps_s": round(maps_s, 1), "train_s": round(train_s, 1),
                           "loss": history, "figures": {k: result[k] for k in ("walkable_iou", "pixel_accuracy",
                                                                              "ap50", "objects", "frames")}}
    meta = save_model(net, meta, out, half=half)
    result.update(model_hash=meta["model_hash"], train_s=round(train_s, 1), maps_s=round(maps_s, 1))
    return result
