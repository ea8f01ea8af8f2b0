"""An independent NumPy forward pass of EfficientNet-Lite0, straight from the weight file.

It shares no code with hallnav.training.model: convolutions are written out as
sums of shifted slices, BatchNorm as its formula, padding as TensorFlow's SAME
rule. Agreement to 1e-4 with the torch module checks the module's wiring
(padding, skips, activations, normalisation) against a second reading of the
architecture; the ImageNet class of a real photograph checks the weights.
"""

from __future__ import annotations

import math

import numpy as np

STAGES = ((1, 3, 1, 1, 32, 16), (2, 3, 2, 6, 16, 24), (2, 5, 2, 6, 24, 40),
          (3, 3, 2, 6, 40, 80), (3, 5, 1, 6, 80, 112), (4, 5, 2, 6, 112, 192),
          (1, 3, 1, 6, 192, 320))


def _pad_same(x, k, s):
    _, h, w = x.shape
    ph = max((math.ceil(h / s) - 1) * s + k - h, 0)
    pw = max((math.ceil(w / s) - 1) * s + k - w, 0)
    return np.pad(x, ((0, 0), (ph // 2, ph - ph // 2), (pw // 2, pw - pw // 2)))


def _conv_kxk(x, w, s, depthwise):
    """x (C,H,W), w (O,C or 1,k,k): explicit shifted-slice convolution."""
    k = w.shape[-1]
    x = _pad_same(x, k, s)
    _, hp, wp = x.shape
    ho, wo = (hp - k) // s + 1, (wp - k) // s + 1
    out = np.zeros((w.shape[0], ho, wo), np.float64)
    for i in range(k):
        for j in range(k):
            patch = x[:, i:i + s * (ho - 1) + 1:s, j:j + s * (wo - 1) + 1:s]
            if depthwise:
                out += patch * w[:, 0, i, j][:, None, None]
            else:
                out += np.einsum("chw,oc->ohw", patch, w[:, :, i, j])
    return out


def _bn(x, sd, p):
    g, b, m, v = (sd[f"{p}.{n}"] for n in ("weight", "bias", "running_mean", "running_var"))
    return (x - m[:, None, None]) / np.sqrt(v[:, None, None] + 1e-3) * g[:, None, None] + b[:, None, None]


def _relu6(x):
    return np.clip(x, 0.0, 6.0)


def forward(sd: dict[str, np.ndarray], rgb01: np.ndarray) -> np.ndarray:
    """rgb01 (3,H,W) in [0,1] → 1000 ImageNet logits, all in float64."""
    x = (rgb01.astype(np.float64) * 255.0 - 127.0) / 128.0
    x = _relu6(_bn(_conv_kxk(x, sd["_conv_stem.weight"], 2, False), sd, "_bn0"))
    b = 0
    for repeats, _kernel, s, e, cin, cout in STAGES:
        for j in range(repeats):
            p = f"_blocks.{b}"
            inp = x
            if e != 1:
                expand = sd[f"{p}._expand_conv.weight"][:, :, 0, 0]
                x = _relu6(_bn(np.einsum("chw,oc->ohw", x, expand), sd, f"{p}._bn0"))
            x = _relu6(_bn(_conv_kxk(x, sd[f"{p}._depthwise_conv.weight"], s if j == 0 else 1, True), sd, f"{p}._bn1"))
            x = _bn(np.einsum("chw,oc->ohw", x, sd[f"{p}._project_conv.weight"][:, :, 0, 0]), sd, f"{p}._bn2")
            if (s if j == 0 else 1) == 1 and (cin if j == 0 else cout) == cout:
                x = x + inp
            b += 1
    x = _relu6(_bn(np.einsum("chw,oc->ohw", x, sd["_conv_head.weight"][:, :, 0, 0]), sd, "_bn1"))
    return sd["_fc.weight"] @ x.mean(axis=(1, 2)) + sd["_fc.bias"]
