"""Each backbone as a frozen trunk and a trained tail: running them, and which layers train.

Phase 2 unfreezes each backbone from one block on (``train_from_block``,
``driveable_from_block`` for backbone B): the blocks before it are the frozen
trunk, run once per image into the feature cache (``_TrunkWrapper``, see
features.py), and the blocks from it plus the head convolution are the tail
that trains (``_tail``, ``_unfrozen_modules``). ``_set_modes`` keeps frozen
layers in eval mode; ``_freeze_depthwise`` leaves the depthwise kernels at their
ImageNet values (``train_depthwise: false``).
"""

from __future__ import annotations

import torch

from hallnav.training.model import HallNet


def _tail(backbone, x: torch.Tensor, start: int) -> torch.Tensor:
    """Blocks ``start``.. plus head conv → pooled features (the trainable part)."""
    return backbone.head_features(backbone.run_blocks(x, start))


def _trunk(backbone, images: torch.Tensor, stop: int) -> torch.Tensor:
    return backbone.run_blocks(backbone.stem(images), 0, stop)


class _TrunkWrapper(torch.nn.Module):
    """The frozen early stages, uint8 NHWC in (what the feature cache stores).

    While both backbones are still the ImageNet network (phase 1), their pooled
    features are identical too, so one pass yields phase 1's inputs for both, and
    the inputs of both tails (blocks ``stop_a`` and ``stop_b``)."""

    def __init__(self, backbone, stop_a: int, stop_b: int):
        super().__init__()
        self.backbone, self.stop_a, self.stop_b = backbone, stop_a, stop_b

    def forward(self, rgb: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """→ (block stop_a input, block stop_b input, pooled features of the whole backbone)."""
        lo, hi = sorted((self.stop_a, self.stop_b))
        x_lo = _trunk(self.backbone, rgb.permute(0, 3, 1, 2).float() / 255.0, lo)
        x_hi = self.backbone.run_blocks(x_lo, lo, hi)
        pooled = _tail(self.backbone, x_hi, hi)
        return (x_hi, x_lo, pooled) if self.stop_a >= self.stop_b else (x_lo, x_hi, pooled)


def _unfrozen_modules(backbone, start: int) -> list[torch.nn.Module]:
    """The layers phase 2 trains: blocks ``start``.., the head convolution, and the stem when 0."""
    mods = list(backbone._blocks[start:]) + [backbone._conv_head, backbone._bn1]
    if start == 0:
        mods += [backbone._conv_stem, backbone._bn0]
    return mods


def _trainable_params(backbone, start: int) -> list[torch.nn.Parameter]:
    return [p for m in _unfrozen_modules(backbone, start) for p in m.parameters() if p.requires_grad]


def _freeze_depthwise(net: HallNet) -> None:
    """Keep every depthwise kernel at its ImageNet value (``train_depthwise: false``).

    On the CPU the weight gradient of a depthwise convolution is the slowest
    operation of a phase-2 step: measured on this 2-core machine, 142 ms for one
    5x5 layer of backbone B's tail at batch 32, three times its forward pass,
    for kernels that hold 4 % of the tail's weights. Frozen, autograd skips it;
    the pointwise convolutions, BatchNorm scales and heads still learn.
    """
    for m in net.modules():
        if isinstance(m, torch.nn.Conv2d) and m.groups > 1 and m.groups == m.in_channels:
            m.weight.requires_grad_(False)

def _set_modes(net: HallNet, starts: tuple[int, int], train: bool, freeze_bn: bool = True) -> None:
    """Frozen layers always run in eval mode. With ``freeze_bn`` the unfrozen layers'
    BatchNorms also keep their running statistics (their scale and shift still
    learn): switching them to batch statistics at the start of phase 2 would
    shift every feature the phase-1 heads were fitted to."""
    net.eval()
    if not train:
        return
    for bb, start in zip((net.backbone_a, net.backbone_b), starts):
        for m in _unfrozen_modules(bb, start):
            m.train()
            if freeze_bn:
                for sub in m.modules():
                    if isinstance(sub, torch.nn.BatchNorm2d):
                        sub.eval()
    for head in net.heads().values():
        head.train()
