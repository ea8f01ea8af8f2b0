"""Guide heads on backbone B (paper B's PSPNet-style walkable segmentation and a centre-point detector).

Both heads read backbone B's feature maps, so guidance costs heads, not a second network:

    f8   after block 4, 40 x 45 x 80 (stride 8; blocks 0-10 are shared with backbone A)
    f16  after block 10, 112 x 23 x 40 (stride 16)
    f32  backbone B's last block, 320 x 12 x 20 (stride 32)

Walkable segmentation, as paper B's PSPNet: pyramid pooling of f32 into 1x1, 2x2 and 4x4 bins (21 blocks),
a 1x1 convolution per bin, upsampled and concatenated with f32, a 3x3 convolution; upsampled to stride 8 and
joined with f8 through a dilated 3x3 convolution; the walkable logit at 90 x 160 (a quarter of the frame).
An auxiliary walkable logit on f16 adds its loss during training (weight 0.4, as PSPNet's).

Detection, CenterNet-style on the same stride-8 map: per class a heatmap whose peaks are objects' box
centres, and per cell the box size and the centre's sub-cell offset. ``hallnav.edge.guide.detect`` turns
the outputs into boxes on the robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hallnav.shared.contract import INPUT_HEIGHT, INPUT_WIDTH, OBJECT_CLASSES

STRIDE = 8
GRID = (INPUT_HEIGHT // STRIDE, INPUT_WIDTH // STRIDE)   # (45, 80): backbone B after block 4
WALKABLE_SIZE = (INPUT_HEIGHT // 4, INPUT_WIDTH // 4)    # (90, 160)
AUX_WEIGHT = 0.4
BINS = (1, 2, 4)
CHANNELS = {"f8": 40, "f16": 112, "f32": 320}


def _conv(cin: int, cout: int, k: int = 3, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, k, padding=dilation * (k // 2), dilation=dilation, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class PyramidPooling(nn.Module):
    """PSPNet's pyramid pooling module: the map, and per bin size its pooled, reduced, upsampled copy."""

    def __init__(self, cin: int, reduce: int, bins: tuple[int, ...] = BINS):
        super().__init__()
        self.bins = bins
        self.stages = nn.ModuleList(_conv(cin, reduce, 1) for _ in bins)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        size = (int(x.shape[-2]), int(x.shape[-1]))   # constants at trace time: the export has fixed pools
        pooled = [F.interpolate(stage(_bin_pool(x, b, size)), size=size, mode="bilinear", align_corners=False)
                  for b, stage in zip(self.bins, self.stages)]
        return torch.cat([x, *pooled], dim=1)


def _bin_pool(x: torch.Tensor, bins: int, size: tuple[int, int]) -> torch.Tensor:
    """``bins`` x ``bins`` average pooling: adaptive pooling's bins, as a fixed pool where the map divides
    evenly (12 x 20 does for 1, 2, 4), which ONNX exports; adaptive pooling otherwise."""
    h, w = size
    if h % bins or w % bins:
        return F.adaptive_avg_pool2d(x, bins)
    return F.avg_pool2d(x, (h // bins, w // bins))


@dataclass
class GuideOutputs:
    walkable: torch.Tensor      # (N, 1, 90, 160) logits
    aux: torch.Tensor           # (N, 1, 23, 40) logits (training only)
    heat: torch.Tensor          # (N, K, 45, 80) logits, one map per OBJECT_CLASSES
    box: torch.Tensor           # (N, 4, 45, 80): width, height (cells), centre offset x, y (cells)


class GuideHeads(nn.Module):
    """The walkable and detection heads; see the module docstring."""

    def __init__(self, width: int = 64, classes: int = len(OBJECT_CLASSES)):
        super().__init__()
        c8, c16, c32 = CHANNELS["f8"], CHANNELS["f16"], CHANNELS["f32"]
        self.ppm = PyramidPooling(c32, 32)
        self.bottleneck = _conv(c32 + 32 * len(BINS), width)
        self.lateral = _conv(c8, 32, 1)
        self.fuse = nn.Sequential(_conv(width + 32, width, 3, dilation=2), _conv(width, width, 3))
        self.walkable = nn.Conv2d(width, 1, 1)
        self.aux = nn.Conv2d(c16, 1, 1)
        self.det = nn.Sequential(_conv(width, width, 3), nn.Conv2d(width, classes + 4, 1))
        nn.init.constant_(self.det[-1].bias[:classes], -2.19)   # heatmaps start at p = 0.1 (CenterNet)

    def forward(self, f8: torch.Tensor, f16: torch.Tensor, f32: torch.Tensor) -> GuideOutputs:
        top = self.bottleneck(self.ppm(f32))
        top = F.interpolate(top, size=(int(f8.shape[-2]), int(f8.shape[-1])), mode="bilinear", align_corners=False)
        x = self.fuse(torch.cat([top, self.lateral(f8)], dim=1))
        walk = F.interpolate(self.walkable(x), size=WALKABLE_SIZE, mode="bilinear", align_corners=False)
        det = self.det(x)
        k = det.shape[1] - 4
        return GuideOutputs(walk, self.aux(f16), det[:, :k], det[:, k:])


# --- targets and losses ---------------------------------------------------------------------------

def walkable_target(mask: np.ndarray, size: tuple[int, int] = WALKABLE_SIZE) -> np.ndarray:
    """A full-size walkable mask (bool) as the share of each output cell that is walkable (float32)."""
    import cv2

    return cv2.resize(mask.astype(np.float32), (size[1], size[0]), interpolation=cv2.INTER_AREA)


def detection_target(objects: list[dict], classes: tuple[str, ...] = OBJECT_CLASSES,
                     grid: tuple[int, int] = GRID) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(heat (K, H, W) with a Gaussian per box centre, box (4, H, W), mask (H, W) of cells with a centre)."""
    h, w = grid
    heat = np.zeros((len(classes), h, w), np.float32)
    box = np.zeros((4, h, w), np.float32)
    mask = np.zeros((h, w), np.float32)
    ys, xs = np.mgrid[0:h, 0:w]
    for ob in objects:
        if ob.get("class") not in classes:
            continue
        x0, y0, x1, y1 = ob["box"]
        bw, bh = (x1 - x0) / STRIDE, (y1 - y0) / STRIDE
        if bw <= 0 or bh <= 0:
            continue
        cx, cy = (x0 + x1) / 2 / STRIDE, (y0 + y1) / 2 / STRIDE
        ix, iy = min(int(cx), w - 1), min(int(cy), h - 1)
        sx, sy = max(0.5, bw / 6), max(0.5, bh / 6)
        g = np.exp(-((xs - ix) ** 2 / (2 * sx ** 2) + (ys - iy) ** 2 / (2 * sy ** 2)))
        c = classes.index(ob["class"])
        heat[c] = np.maximum(heat[c], g)
        heat[c, iy, ix] = 1.0
        box[:, iy, ix] = (bw, bh, cx - ix, cy - iy)
        mask[iy, ix] = 1.0
    return heat, box, mask


def focal_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """CenterNet's penalty-reduced focal loss, per object."""
    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    pos = target.eq(1).float()
    pos_loss = -(torch.log(p) * (1 - p) ** 2 * pos).sum()
    neg_loss = -(torch.log(1 - p) * p ** 2 * (1 - target) ** 4 * (1 - pos)).sum()
    return (pos_loss + neg_loss) / pos.sum().clamp(min=1.0)


def losses(out: GuideOutputs, walk: torch.Tensor, aux: torch.Tensor, heat: torch.Tensor, box: torch.Tensor,
           mask: torch.Tensor) -> dict[str, torch.Tensor]:
    """The heads' losses: walkable BCE (+ auxiliary), heatmap focal loss, box L1 at the centres."""
    seg = F.binary_cross_entropy_with_logits(out.walkable[:, 0], walk)
    seg_aux = F.binary_cross_entropy_with_logits(out.aux[:, 0], aux)
    m = mask[:, None]
    n = mask.sum().clamp(min=1.0)
    size = (torch.abs(out.box[:, :2] - box[:, :2]) * m).sum() / n
    offset = (torch.abs(out.box[:, 2:] - box[:, 2:]) * m).sum() / n
    return {"walkable": seg, "aux": AUX_WEIGHT * seg_aux, "heat": focal_loss(out.heat, heat),
            "size": 0.1 * size, "offset": offset}
