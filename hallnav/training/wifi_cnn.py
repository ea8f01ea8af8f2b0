"""Paper B's WiFi 1D-CNN: RSSI windows in, the robot's (x, y) out; training, evaluation, export.

Usage:
    hallnav dataset wifi --n 20000 --seed 1 --out data/wifi
    hallnav dataset wifi --n 2000 --seed 9001 --out data/wifi-test
    hallnav train-wifi --data data/wifi --test data/wifi-test --out models/wifi.pt --epochs 40
    hallnav train-wifi --data data/wifi-paper --test data/wifi-paper-test --aps ap-sw,ap-ne,ap-east \\
        --out /tmp/wifi-paper.pt --epochs 20          # paper B's setting: 3 access points, 256 samples

The network is paper B's (its Fig. 6 and Table 4, "3*32*64*60*10*2"): the
input has one channel per access point and one sample per scan; a
convolution of 32 feature maps, one of 64 (kernel 3, ReLU, no padding, no
pooling: the paper names none), flatten, dense 60 and 10 (ReLU), and a dense
output (x, y). Loss MSE, Adam at lr 0.001. Around that core the module adds
only scaling: dBm -> (dBm + 100) / 50 with an unseen access point read as
-100 dBm, and the output scaled to the map's extent, so that the same network
takes what ``WifiSource`` delivers and answers in metres.

Evaluation (``evaluate``): mean absolute error in x and in y (metres, and
paper B's pixels of 0.705 cm), the RMS and median of the position error, on
held-out windows (another ``--seed``: new walks and noise, the same building).
Paper B reports (19.45, 8.65) px = (0.137, 0.061) m on 20 test points.

``--out models/wifi.pt`` writes the checkpoint (weights, metadata, the test
figures) and ``models/wifi.npz`` beside it: the same weights for the edge's
numpy runtime (hallnav.edge.wifi.WifiPositioner), checked against torch on the
test windows before it is written.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from hallnav.edge.wifi import (
    MISSING_DBM,
    RSSI_OFFSET_DBM,
    RSSI_SCALE_DB,
    WIFI_MODEL_FORMAT,
    RssiWindows,
    WifiPositioner,
)
from hallnav.shared import atomic
from hallnav.shared.modelfile import ModelError
from hallnav.training.checkpoint import weights_hash

log = logging.getLogger(__name__)

PAPER_CM_PER_PX = 0.705  # paper B: 240 cm on its floor plan is 340 px
PAPER_ERROR_PX = (19.45, 8.65)  # paper B Table 5: WiFi positioning, mean |error| in x and y
VERSION = 1


class WifiCNN(nn.Module):
    """Paper B's 1D-CNN: (N, access points, window) dBm, NaN = not seen → (N, 2) metres."""

    def __init__(self, channels: int, window: int, xy_centre=(0.0, 0.0), xy_scale=(1.0, 1.0)):
        super().__init__()
        if window < 5:
            raise ValueError(f"window must be >= 5 scans (two kernel-3 convolutions), got {window}")
        self.channels, self.window = channels, window
        self.conv1 = nn.Conv1d(channels, 32, 3)
        self.conv2 = nn.Conv1d(32, 64, 3)
        self.fc1 = nn.Linear(64 * (window - 4), 60)
        self.fc2 = nn.Linear(60, 10)
        self.head = nn.Linear(10, 2)
        self.register_buffer("xy_centre", torch.tensor(xy_centre, dtype=torch.float32))
        self.register_buffer("xy_scale", torch.tensor(xy_scale, dtype=torch.float32))

    def forward_normalised(self, rssi_dbm: torch.Tensor) -> torch.Tensor:
        """The paper's network on scaled input; its output in map-extent units (what the loss sees)."""
        x = torch.where(torch.isnan(rssi_dbm), torch.full_like(rssi_dbm, MISSING_DBM), rssi_dbm)
        x = (x - RSSI_OFFSET_DBM) / RSSI_SCALE_DB
        x = torch.relu(self.conv2(torch.relu(self.conv1(x)))).flatten(1)
        return self.head(torch.relu(self.fc2(torch.relu(self.fc1(x)))))

    def forward(self, rssi_dbm: torch.Tensor) -> torch.Tensor:
        return self.forward_normalised(rssi_dbm) * self.xy_scale + self.xy_centre


def select_aps(windows: RssiWindows, aps: list[str] | None) -> tuple[np.ndarray, list[str]]:
    """The RSSI rows of ``aps`` (default: all, in the dataset's order); a name not there is one clear error."""
    ids = windows.ap_ids
    if not aps:
        return windows.rssi_dbm, ids
    missing = [a for a in aps if a not in ids]
    if missing:
        raise ValueError(f"access point {missing[0]!r} is not in the dataset (it has {', '.join(ids)})")
    return windows.rssi_dbm[:, [ids.index(a) for a in aps]], list(aps)


def metrics(pred: np.ndarray, truth: np.ndarray) -> dict:
    """Position errors: mean |dx|, |dy| (m and paper B's px), RMS, median and 90th percentile distance."""
    d = np.asarray(pred, float) - np.asarray(truth, float)
    dist = np.hypot(d[:, 0], d[:, 1])
    mx, my = np.abs(d).mean(axis=0)
    px = PAPER_CM_PER_PX / 100.0
    return {"n": int(len(d)), "mean_abs_x_m": round(float(mx), 3), "mean_abs_y_m": round(float(my), 3),
            "mean_abs_x_px": round(float(mx / px), 1), "mean_abs_y_px": round(float(my / px), 1),
            "rms_m": round(float(np.sqrt(np.mean(dist**2))), 3), "median_m": round(float(np.median(dist)), 3),
            "p90_m": round(float(np.percentile(dist, 90)), 3)}


def predict(net: WifiCNN, rssi: np.ndarray, batch: int = 1024) -> np.ndarray:
    net.eval()
    out = []
    with torch.no_grad():
        for lo in range(0, len(rssi), batch):
            out.append(net(torch.from_numpy(np.ascontiguousarray(rssi[lo:lo + batch]))).numpy())
    return np.concatenate(out)


def train_wifi(data: RssiWindows, epochs: int, aps: list[str] | None = None, batch: int = 64, lr: float = 1e-3,
               val_share: float = 0.1, seed: int = 0, threads: int = 1, progress=print) -> tuple[WifiCNN, dict]:
    """Train on ``data`` (a share held back to keep the best epoch); returns the net and its history."""
    if epochs < 1:
        raise ValueError(f"epochs must be >= 1, got {epochs}")
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    rssi, ids = select_aps(data, aps)
    xy = data.xy.astype(np.float32)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    centre, scale = (lo + hi) / 2, np.maximum((hi - lo) / 2, 1.0)
    net = WifiCNN(len(ids), rssi.shape[2], centre.tolist(), scale.tolist())
    order = np.random.default_rng(seed).permutation(len(xy))
    n_val = max(1, int(len(xy) * val_share)) if len(xy) > 10 else 0
    val, fit = order[:n_val], order[n_val:]
    x_fit, y_fit = torch.from_numpy(rssi[fit]), torch.from_numpy((xy[fit] - centre) / scale)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    loss_fn = nn.MSELoss()
    history: list[dict] = []
    best = (math.inf, copy.deepcopy(net.state_dict()), 0)
    g = torch.Generator().manual_seed(seed)
    t0 = time.perf_counter()
    for epoch in range(1, epochs + 1):
        net.train()
        total = 0.0
        for idx in torch.randperm(len(fit), generator=g).split(batch):
            opt.zero_grad()
            loss = loss_fn(net.forward_normalised(x_fit[idx]), y_fit[idx])
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        row = {"epoch": epoch, "train_mse": round(total / len(fit), 5)}
        if n_val:
            row.update({f"val_{k}": v for k, v in metrics(predict(net, rssi[val]), xy[val]).items()
                        if k in ("rms_m", "median_m")})
            if row["val_rms_m"] < best[0]:
                best = (row["val_rms_m"], copy.deepcopy(net.state_dict()), epoch)
        history.append(row)
        progress(f"epoch {epoch}/{epochs}: train mse {row['train_mse']:.4f}"
                 + (f", val rms {row['val_rms_m']:.2f} m, median {row['val_median_m']:.2f} m" if n_val else "")
                 + f" ({time.perf_counter() - t0:.0f} s)")
    if n_val:
        net.load_state_dict(best[1])
    net.eval()
    return net, {"history": history, "best_epoch": best[2] if n_val else epochs, "ap_ids": ids,
                 "train_windows": int(len(fit)), "val_windows": int(n_val), "seconds": round(time.perf_counter() - t0)}


def evaluate(net: WifiCNN, data: RssiWindows, aps: list[str]) -> dict:
    """The position errors of ``net`` on ``data`` (its rows ``aps``), with paper B's figures beside them."""
    rssi, _ = select_aps(data, aps)
    if rssi.shape[2] != net.window:
        raise ValueError(f"test windows have {rssi.shape[2]} scans, the network takes {net.window}")
    out = metrics(predict(net, rssi), data.xy)
    px = PAPER_CM_PER_PX / 100.0
    out["paper_b"] = {"mean_abs_x_px": PAPER_ERROR_PX[0], "mean_abs_y_px": PAPER_ERROR_PX[1],
                      "mean_abs_x_m": round(PAPER_ERROR_PX[0] * px, 3),
                      "mean_abs_y_m": round(PAPER_ERROR_PX[1] * px, 3)}
    return out


def model_meta(net: WifiCNN, data: RssiWindows, info: dict) -> dict:
    m = data.manifest
    return {"format": WIFI_MODEL_FORMAT, "version": VERSION, "arch": "paper-b-1dcnn", "ap_ids": info["ap_ids"],
            "window": net.window, "period_s": m.get("period_s"), "motion": m.get("motion"), "map": m.get("map"),
            "map_hash": m.get("map_hash"), "xy_centre": net.xy_centre.tolist(), "xy_scale": net.xy_scale.tolist(),
            "missing_dbm": MISSING_DBM, "rssi_offset_dbm": RSSI_OFFSET_DBM, "rssi_scale_db": RSSI_SCALE_DB,
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def save_wifi_model(net: WifiCNN, meta: dict, path: str | Path) -> Path:
    """The checkpoint (``.pt``): format, arch, weights and metadata (with ``model_hash``), written atomically."""
    state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    meta = {**meta, "model_hash": weights_hash(state)}
    ckpt = {"format": WIFI_MODEL_FORMAT, "version": VERSION,
            "arch": {"channels": net.channels, "window": net.window}, "state_dict": state, "meta": meta}
    with atomic.target(path, suffix=".pt") as tmp:
        torch.save(ckpt, tmp)
    return Path(path)


def load_wifi_model(path: str | Path) -> tuple[WifiCNN, dict]:
    """Read a ``.pt`` written by ``save_wifi_model``; raises ModelError."""
    path = Path(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise ModelError(f"{path}: WiFi model not found") from None
    except Exception as exc:
        raise ModelError(f"{path}: not a readable model file: {type(exc).__name__}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != WIFI_MODEL_FORMAT:
        raise ModelError(f"{path}: not a hallnav WiFi model (format {WIFI_MODEL_FORMAT!r})")
    if weights_hash(ckpt["state_dict"]) != ckpt["meta"].get("model_hash"):
        raise ModelError(f"{path}: weights do not match their recorded hash; the file is damaged")
    net = WifiCNN(ckpt["arch"]["channels"], ckpt["arch"]["window"])
    net.load_state_dict(ckpt["state_dict"])
    return net.eval(), ckpt["meta"]


def export_numpy(net: WifiCNN, meta: dict, path: str | Path) -> Path:
    """The weights as the edge's ``.npz`` (float32 arrays + the metadata as JSON bytes), written atomically."""
    arrays = {k: v.detach().numpy().astype(np.float32) for k, v in net.state_dict().items()
              if k.split(".")[0] in WifiPositioner.LAYERS}
    arrays["meta"] = np.frombuffer(json.dumps(meta, sort_keys=True).encode(), np.uint8)
    with atomic.target(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    return Path(path)


def check_export(net: WifiCNN, path: str | Path, rssi: np.ndarray, tol_m: float = 1e-3) -> float:
    """Largest |numpy - torch| (m) over ``rssi``; ModelError above ``tol_m``."""
    runtime = WifiPositioner.load(path)
    diff = float(np.abs(runtime.locate_batch(rssi) - predict(net, rssi)).max())
    if diff > tol_m:
        raise ModelError(f"{path}: numpy runtime differs from torch by {diff:.2g} m (limit {tol_m:g})")
    return diff
