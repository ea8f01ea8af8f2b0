"""Training checkpoints (``.pt``): hashing, reading, and running one on a workstation.

Usage:
    from hallnav.training.checkpoint import load_model, read_checkpoint
    ckpt = read_checkpoint("models/default.pt")            # validated dict (needs torch)
    model = load_model("models/default.pt")                 # ONNX Runtime, exported once and cached
    model = load_model("models/default.pt", backend="torch")  # eager torch, the reference

The file format is hallnav.shared.modelfile's. ``load_model`` accepts a
``.pt`` or an exported ``.onnx``; for a ``.pt`` on ONNX Runtime the export is
cached as ``$HALLNAV_CACHE_DIR/<model_hash>.onnx`` (written atomically, rebuilt
when damaged), so evaluation runs the same graph the robot runs.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from hallnav.edge.inference import PerceptionModel, cache_dir
from hallnav.shared.modelfile import FORMAT, ModelError, check_meta

BACKENDS = ("auto", "onnxruntime", "torch")


def weights_hash(state_dict) -> str:
    """Short content hash of a state dict (names, dtypes, shapes and bytes), 12 hex digits."""
    import torch

    h = hashlib.sha256()
    for name in sorted(state_dict):
        t = state_dict[name].detach().cpu().contiguous()
        h.update(name.encode())
        h.update(str(t.dtype).encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()[:12]


def read_checkpoint(path: str | Path) -> dict:
    """Load and validate a hallnav ``.pt`` checkpoint; raises ModelError."""
    import torch

    path = Path(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise ModelError(f"{path}: model file not found") from None
    except Exception as exc:  # torch raises many types for a damaged zip/pickle
        raise ModelError(f"{path}: not a readable model file (corrupt or truncated?): "
                         f"{type(exc).__name__}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ModelError(f"{path}: not a hallnav model (expected format {FORMAT!r})")
    for key in ("state_dict", "meta", "arch"):
        if key not in ckpt:
            raise ModelError(f"{path}: hallnav model without {key!r}")
    digest = weights_hash(ckpt["state_dict"])
    if digest != ckpt["meta"].get("model_hash"):
        raise ModelError(f"{path}: weights do not match their recorded hash "
                         f"{ckpt['meta'].get('model_hash')!r} (got {digest}); the file is damaged")
    return ckpt


def torch_net(ckpt: dict):
    """The checkpoint's network as an fp32 torch module in eval mode."""
    from hallnav.training.model import build_model

    net = build_model(ckpt["arch"], pretrained=False)
    guide = ckpt["meta"].get("guide_heads")
    if guide:   # paper B's guide heads on backbone B (hallnav train-guide)
        net.attach_guide(int(guide.get("width", 64)))
    try:
        net.load_state_dict({k: v.float() for k, v in ckpt["state_dict"].items()}, strict=True)
    except RuntimeError as exc:
        raise ModelError(f"checkpoint weights do not fit architecture {ckpt['arch']!r}: "
                         f"{str(exc).splitlines()[0]}") from None
    return net.float().eval()


def exported(path: str | Path) -> Path:
    """The ``.onnx`` export of checkpoint ``path``, made once and cached; a damaged entry is rebuilt."""
    from hallnav.training.export import GRAPH, export_onnx

    ckpt = read_checkpoint(path)
    meta = ckpt["meta"]
    target = cache_dir() / f"{meta['model_hash']}.g{GRAPH}.onnx"
    if target.is_file():
        try:
            cached = PerceptionModel.load(target, threads=1).meta
        except ModelError:
            cached = None
        if cached == json.loads(json.dumps(meta)):
            return target
        target.unlink(missing_ok=True)   # damaged, or the same weights with other metadata: export again
    return export_onnx(torch_net(ckpt), meta, target)


def load_model(path: str | Path, backend: str = "auto", expect_map_hash: str | None = None,
               threads: int | None = None) -> PerceptionModel:
    """A ``.pt`` or ``.onnx`` model on ONNX Runtime (``auto``) or eager torch (the reference)."""
    path = Path(path)
    if backend not in BACKENDS:
        raise ModelError(f"unknown inference backend {backend!r}; expected one of {', '.join(BACKENDS)}")
    if not path.is_file():
        raise ModelError(f"{path}: model file not found")
    if path.suffix == ".onnx":
        if backend == "torch":
            raise ModelError(f"{path}: an .onnx model runs on onnxruntime, not torch; load the .pt instead")
        return PerceptionModel.load(path, expect_map_hash, threads)
    if backend in ("auto", "onnxruntime"):
        model = PerceptionModel.load(exported(path), expect_map_hash, threads)
        model.path = path
        return model
    ckpt = read_checkpoint(path)
    check_meta(path, ckpt["meta"], expect_map_hash)
    return PerceptionModel(path, ckpt["meta"], "torch", _torch_runner(ckpt, threads))


def _torch_runner(ckpt: dict, threads: int | None):
    import torch

    from hallnav.training.model import RuntimeWrapper

    if threads:
        torch.set_num_threads(threads)
    wrapper = RuntimeWrapper(torch_net(ckpt)).eval()

    def run(batch: np.ndarray):
        with torch.inference_mode():
            return [t.numpy() for t in wrapper(torch.from_numpy(batch))]

    return run
