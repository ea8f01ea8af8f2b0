"""The perception runtime the edge loads: one frame in, paper A's four outputs out.

Usage:
    from hallnav.edge.inference import PerceptionModel
    model = PerceptionModel.load("models/default.pt", expect_map_hash=map_.hash)
    pred = model.infer(rgb)          # rgb: (360,640,3) uint8 RGB
    pred.hallway_probs.argmax(), pred.goal

Backends: ``onnxruntime`` (the fast one, used when installed) and ``torch``
(eager PyTorch, the fallback). ONNX Runtime uses the best execution provider it
has: TensorRT (fp16, engines cached next to the ONNX cache) or CUDA with
NVIDIA's onnxruntime-gpu wheel on a Jetson, the CPU otherwise;
``HALLNAV_ORT_PROVIDERS=CPUExecutionProvider`` forces one. A ``.pt`` checkpoint is exported to ONNX once and
cached as ``$HALLNAV_CACHE_DIR/<model_hash>.onnx`` (default ``~/.cache/hallnav``),
written atomically; later loads, and any ``.onnx`` path, need no torch at all —
this module imports torch only inside the torch and export paths.

Every failure to load or to accept a frame is a ``ModelError`` with a one-line
message naming the file or the frame and what was expected.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

INPUT_WIDTH, INPUT_HEIGHT = 640, 360
FORMAT = "hallnav-model"
META_KEY = "hallnav"
BACKENDS = ("auto", "onnxruntime", "torch")


class ModelError(ValueError):
    """A model file or an input frame the runtime cannot use; the message is one line."""


@dataclass
class RawPrediction:
    """The network's outputs for one frame, before any filtering."""

    hallway_probs: np.ndarray   # (64,) float32 softmax; index i = directed hallway ID i (0 unused)
    driveable: np.ndarray       # (64,) float32 in [0,1], fraction of image height from the bottom
    intersection: float         # sigmoid probability
    goal: np.ndarray            # (2,) float32, x,y normalised to [0,1] of width,height


def cache_dir() -> Path:
    return Path(os.environ.get("HALLNAV_CACHE_DIR") or Path.home() / ".cache" / "hallnav")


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
    """Load and validate a hallnav ``.pt`` checkpoint (needs torch); raises ModelError."""
    path = Path(path)
    try:
        import torch
    except ImportError:
        raise ModelError(f"{path}: a .pt model needs torch; install it or load an exported .onnx") from None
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


def _check_meta(path: Path, meta: dict, expect_map_hash: str | None) -> None:
    size = meta.get("input_size")
    if list(size or []) != [INPUT_WIDTH, INPUT_HEIGHT]:
        raise ModelError(f"{path}: model input size {size}, this runtime expects "
                         f"[{INPUT_WIDTH}, {INPUT_HEIGHT}]")
    if expect_map_hash is not None and meta.get("map_hash") != expect_map_hash:
        raise ModelError(f"{path}: model was trained for map {meta.get('map')!r} "
                         f"(hash {meta.get('map_hash')}), but the map in use has hash "
                         f"{expect_map_hash}; use a model trained for this map")


class PerceptionModel:
    """A loaded network behind one ``infer`` call, whichever backend runs it."""

    def __init__(self, path: Path, meta: dict, backend: str, runner):
        self.path = path
        self.meta = meta
        self.backend = backend
        self._run = runner

    @classmethod
    def load(cls, path, backend: str = "auto", expect_map_hash: str | None = None,
             threads: int | None = None) -> "PerceptionModel":
        """Open ``path`` (.pt checkpoint or exported .onnx) on ``backend``.

        ``expect_map_hash`` refuses a model trained for another map;
        ``threads`` caps the runtime's intra-op threads (default: the runtime's own).
        """
        path = Path(path)
        if backend not in BACKENDS:
            raise ModelError(f"unknown inference backend {backend!r}; expected one of {', '.join(BACKENDS)}")
        if not path.is_file():
            raise ModelError(f"{path}: model file not found")
        if backend == "auto":
            backend = "onnxruntime" if _has_onnxruntime() else "torch"
        if path.suffix == ".onnx":
            if backend == "torch":
                raise ModelError(f"{path}: an .onnx model runs on onnxruntime, not torch; load the .pt instead")
            if not _has_onnxruntime():
                raise ModelError(f"{path}: an .onnx model needs onnxruntime (pip install onnxruntime)")
            meta, runner = _open_onnx(path, threads)
        elif backend == "onnxruntime":
            onnx_path, meta = _cached_onnx(path)
            _, runner = _open_onnx(onnx_path, threads)
        else:
            meta, runner = _open_torch(read_checkpoint(path), threads)
        _check_meta(path, meta, expect_map_hash)
        return cls(path, meta, backend, runner)

    def infer(self, rgb: np.ndarray) -> RawPrediction:
        """Run one (360,640,3) uint8 RGB frame; raises ModelError on any other input."""
        if not isinstance(rgb, np.ndarray):
            raise ModelError(f"frame must be a numpy array, got {type(rgb).__name__}")
        if rgb.shape != (INPUT_HEIGHT, INPUT_WIDTH, 3):
            raise ModelError(f"frame has shape {rgb.shape}, expected ({INPUT_HEIGHT}, {INPUT_WIDTH}, 3) RGB; "
                             "resize the camera image to 640x360 first")
        if rgb.dtype != np.uint8:
            raise ModelError(f"frame has dtype {rgb.dtype}, expected uint8 RGB")
        probs, drive, inter, goal = self._run(np.ascontiguousarray(rgb)[None])
        return RawPrediction(hallway_probs=np.asarray(probs[0], np.float32),
                             driveable=np.asarray(drive[0], np.float32),
                             intersection=float(np.asarray(inter).reshape(-1)[0]),
                             goal=np.asarray(goal[0], np.float32))

    def infer_batch(self, rgb: np.ndarray) -> tuple[np.ndarray, ...]:
        """(N,360,640,3) uint8 → the four output arrays, batched (for evaluation)."""
        if rgb.ndim != 4 or rgb.shape[1:] != (INPUT_HEIGHT, INPUT_WIDTH, 3) or rgb.dtype != np.uint8:
            raise ModelError(f"batch has shape {rgb.shape} {rgb.dtype}, expected (N, 360, 640, 3) uint8")
        return tuple(np.asarray(o) for o in self._run(np.ascontiguousarray(rgb)))


def _has_onnxruntime() -> bool:
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


# Fastest first; on a Jetson with NVIDIA's onnxruntime-gpu wheel this picks TensorRT (fp16).
_PREFERRED = ("TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider")


def _providers(ort) -> list:
    """Execution providers to try, best first; HALLNAV_ORT_PROVIDERS (comma list) overrides."""
    wanted = os.environ.get("HALLNAV_ORT_PROVIDERS")
    available = ort.get_available_providers()
    names = wanted.split(",") if wanted else [p for p in _PREFERRED if p in available]
    out: list = []
    for name in names:
        if name == "TensorrtExecutionProvider":
            engine_dir = cache_dir() / "trt"
            engine_dir.mkdir(parents=True, exist_ok=True)
            out.append((name, {"trt_fp16_enable": True, "trt_engine_cache_enable": True,
                               "trt_engine_cache_path": str(engine_dir)}))
        else:
            out.append(name)
    return out or ["CPUExecutionProvider"]


def _open_onnx(path: Path, threads: int | None):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads:
        opts.intra_op_num_threads = threads
    try:
        session = ort.InferenceSession(str(path), opts, providers=_providers(ort))
    except Exception as exc:
        raise ModelError(f"{path}: not a loadable ONNX model (corrupt or truncated?): "
                         f"{str(exc).splitlines()[0][:160]}") from None
    raw = session.get_modelmeta().custom_metadata_map.get(META_KEY)
    if raw is None:
        raise ModelError(f"{path}: ONNX file without hallnav metadata; export it with 'hallnav export'")
    meta = json.loads(raw)
    inputs = session.get_inputs()
    if len(inputs) != 1 or list(inputs[0].shape[1:]) != [INPUT_HEIGHT, INPUT_WIDTH, 3]:
        raise ModelError(f"{path}: ONNX input {[i.shape for i in inputs]}, expected one (N,360,640,3) uint8")
    name = inputs[0].name

    def run(batch: np.ndarray):
        return session.run(None, {name: batch})

    return meta, run


def _cached_onnx(path: Path) -> tuple[Path, dict]:
    """Export ``path`` once to the cache; a damaged cache entry is rebuilt."""
    ckpt = read_checkpoint(path)
    meta = ckpt["meta"]
    target = cache_dir() / f"{meta['model_hash']}.onnx"
    if target.is_file():
        try:
            cached_meta, _ = _open_onnx(target, 1)
        except ModelError:
            cached_meta = None
        if cached_meta == json.loads(json.dumps(meta)):
            return target, meta
        target.unlink(missing_ok=True)   # damaged, or same weights with other metadata: re-export
    from hallnav.training.export import export_onnx

    export_onnx(torch_net(ckpt), meta, target)
    return target, meta


def torch_net(ckpt: dict):
    """The checkpoint's network as fp32 torch module in eval mode (needs hallnav.training)."""
    from hallnav.training.model import build_model

    net = build_model(ckpt["arch"], pretrained=False)
    try:
        net.load_state_dict({k: v.float() for k, v in ckpt["state_dict"].items()}, strict=True)
    except RuntimeError as exc:
        raise ModelError(f"checkpoint weights do not fit architecture {ckpt['arch']!r}: "
                         f"{str(exc).splitlines()[0]}") from None
    return net.float().eval()


def _open_torch(ckpt: dict, threads: int | None):
    import torch

    from hallnav.training.model import RuntimeWrapper

    if threads:
        torch.set_num_threads(threads)
    wrapper = RuntimeWrapper(torch_net(ckpt)).eval()

    def run(batch: np.ndarray):
        with torch.inference_mode():
            return [t.numpy() for t in wrapper(torch.from_numpy(batch))]

    return ckpt["meta"], run


def timed_infer(model: PerceptionModel, rgb: np.ndarray) -> tuple[RawPrediction, float]:
    """``infer`` plus its wall time in milliseconds (what Prediction.infer_ms reports)."""
    t0 = time.perf_counter()
    pred = model.infer(rgb)
    return pred, (time.perf_counter() - t0) * 1000.0
