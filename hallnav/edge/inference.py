"""The perception runtime the edge loads: one frame in, paper A's four outputs out.

Usage:
    from hallnav.edge.inference import PerceptionModel
    model = PerceptionModel.load("models/default.onnx", expect_map_hash=map_.hash)
    pred = model.infer(rgb)          # rgb: (360,640,3) uint8 RGB
    pred.hallway_probs.argmax(), pred.goal

The robot runs an exported model (``hallnav export``: ONNX with the model's
metadata inside, hallnav.shared.modelfile) on ONNX Runtime; it needs neither
torch nor the training code. ONNX Runtime uses the best execution provider it
has: TensorRT (fp16, engines cached in ``$HALLNAV_CACHE_DIR/trt``, default
``~/.cache/hallnav``) or CUDA with NVIDIA's onnxruntime-gpu wheel on a Jetson,
the CPU otherwise; ``HALLNAV_ORT_PROVIDERS=CPUExecutionProvider`` forces one.

Every failure to load or to accept a frame is a ``ModelError`` with a one-line
message naming the file or the frame and what was expected.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hallnav.shared.contract import INPUT_HEIGHT, INPUT_WIDTH
from hallnav.shared.modelfile import META_KEY, ModelError, check_meta

__all__ = ["ModelError", "PerceptionModel", "RawPrediction", "cache_dir", "choose_model", "int8_path", "timed_infer"]


@dataclass
class RawPrediction:
    """The network's outputs for one frame, before any filtering."""

    hallway_probs: np.ndarray   # (64,) float32 softmax; index i = directed hallway ID i (0 unused)
    driveable: np.ndarray       # (64,) float32 in [0,1], fraction of image height from the bottom
    intersection: float         # sigmoid probability
    goal: np.ndarray            # (2,) float32, x,y normalised to [0,1] of width,height
    # paper B's guide heads, where the model has them (modelfile.GUIDE_OUTPUTS), else None
    walkable: np.ndarray | None = None        # (90, 160) probability that the floor there is walkable
    objects_heat: np.ndarray | None = None    # (K, 45, 80) centre heatmaps per OBJECT_CLASSES
    objects_box: np.ndarray | None = None     # (4, 45, 80) box size and centre offset, in stride-8 cells


def cache_dir() -> Path:
    return Path(os.environ.get("HALLNAV_CACHE_DIR") or Path.home() / ".cache" / "hallnav")


class PerceptionModel:
    """A loaded network behind one ``infer`` call, whichever backend runs it."""

    def __init__(self, path: Path, meta: dict, backend: str, runner: Callable[[np.ndarray], list]):
        """``runner`` maps a uint8 (N,360,640,3) batch to the four output arrays (OUTPUTS order)."""
        self.path = path
        self.meta = meta
        self.backend = backend
        self._run = runner

    @classmethod
    def load(cls, path, expect_map_hash: str | None = None, threads: int | None = None) -> PerceptionModel:
        """Open an exported ``.onnx`` model on ONNX Runtime.

        ``expect_map_hash`` refuses a model trained for another map;
        ``threads`` caps the runtime's intra-op threads (default: the runtime's own).
        """
        path = Path(path)
        if path.suffix == ".pt":
            raise ModelError(f"{path}: a training checkpoint; the robot runs the exported model: "
                             f"hallnav export --model {path} --out {path.with_suffix('.onnx')}")
        if not path.is_file():
            hint = (f"; make it with: hallnav export --model {path.with_suffix('.pt')} --out {path}"
                    if path.with_suffix(".pt").is_file() else "")
            raise ModelError(f"{path}: model file not found{hint}")
        if not _has_onnxruntime():
            raise ModelError(f"{path}: an .onnx model needs onnxruntime (pip install onnxruntime)")
        meta, runner = _open_onnx(path, threads)
        check_meta(path, meta, expect_map_hash)
        return cls(path, meta, "onnxruntime", runner)

    def infer(self, rgb: np.ndarray) -> RawPrediction:
        """Run one (360,640,3) uint8 RGB frame; raises ModelError on any other input."""
        if not isinstance(rgb, np.ndarray):
            raise ModelError(f"frame must be a numpy array, got {type(rgb).__name__}")
        if rgb.shape != (INPUT_HEIGHT, INPUT_WIDTH, 3):
            raise ModelError(f"frame has shape {rgb.shape}, expected ({INPUT_HEIGHT}, {INPUT_WIDTH}, 3) RGB; "
                             "resize the camera image to 640x360 first")
        if rgb.dtype != np.uint8:
            raise ModelError(f"frame has dtype {rgb.dtype}, expected uint8 RGB")
        probs, drive, inter, goal, *guide = self._run(np.ascontiguousarray(rgb)[None])
        walk, heat, box = (np.asarray(g[0], np.float32) for g in guide) if len(guide) == 3 else (None, None, None)
        return RawPrediction(hallway_probs=np.asarray(probs[0], np.float32),
                             driveable=np.asarray(drive[0], np.float32),
                             intersection=float(np.asarray(inter).reshape(-1)[0]),
                             goal=np.asarray(goal[0], np.float32), walkable=walk, objects_heat=heat, objects_box=box)

    def infer_batch(self, rgb: np.ndarray) -> tuple[np.ndarray, ...]:
        """(N,360,640,3) uint8 → the four output arrays, batched (for evaluation)."""
        if rgb.ndim != 4 or rgb.shape[1:] != (INPUT_HEIGHT, INPUT_WIDTH, 3) or rgb.dtype != np.uint8:
            raise ModelError(f"batch has shape {rgb.shape} {rgb.dtype}, expected (N, 360, 640, 3) uint8")
        return tuple(np.asarray(o) for o in self._run(np.ascontiguousarray(rgb)))


def _has_onnxruntime() -> bool:
    try:
        import onnxruntime  # noqa: F401 - imported only to learn whether it loads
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


def open_session(path: Path, threads: int | None, meta_key: str = META_KEY, how: str = "hallnav export"):
    """(ONNX Runtime session, the hallnav metadata stored under ``meta_key``); raises ModelError.

    ``how``: the command that writes such a file, named in the error when the metadata is missing."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads:
        opts.intra_op_num_threads = threads
    # No spin-waiting between operators: a spinning pool thread holds a core the
    # loop, Zenoh and the camera need, and on a shared 2-core VM it made 2 threads
    # slower than 1 (146 vs 127 ms a frame; not spinning: 112 ms, side by side).
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    try:
        session = ort.InferenceSession(str(path), opts, providers=_providers(ort))
    except Exception as exc:
        raise ModelError(f"{path}: not a loadable ONNX model (corrupt or truncated?): "
                         f"{str(exc).splitlines()[0][:160]}") from None
    raw = session.get_modelmeta().custom_metadata_map.get(meta_key)
    if raw is None:
        raise ModelError(f"{path}: ONNX file without hallnav metadata; export it with '{how}'")
    try:
        meta = json.loads(raw)
    except ValueError:
        raise ModelError(f"{path}: its hallnav metadata is not JSON; export it again with '{how}'") from None
    return session, meta


def _open_onnx(path: Path, threads: int | None):
    session, meta = open_session(path, threads)
    inputs = session.get_inputs()
    if len(inputs) != 1 or list(inputs[0].shape[1:]) != [INPUT_HEIGHT, INPUT_WIDTH, 3]:
        raise ModelError(f"{path}: ONNX input {[i.shape for i in inputs]}, expected one (N,360,640,3) uint8")
    name = inputs[0].name

    def run(batch: np.ndarray):
        return session.run(None, {name: batch})

    return meta, run


PRECISIONS = ("auto", "fp32", "int8")


def int8_path(path: str | Path) -> Path:
    """Where the int8 model of an fp32 one lives: ``models/default.onnx`` -> ``models/default.int8.onnx``."""
    path = Path(path)
    return path if path.name.endswith(".int8.onnx") else path.with_name(path.stem + ".int8.onnx")


def choose_model(path: str | Path, precision: str) -> tuple[Path, str, bool]:
    """(the model file to run, why, a warning) for ``precision`` on this CPU.

    ``auto`` runs the int8 model beside ``path`` where the CPU has int8 units
    (VNNI or AMX-INT8, ``hallnav.shared.cpu``) and the file exists, else
    fp32: without those units ONNX Runtime's int8 kernels are slower than fp32
    (74.0 vs 70.5 ms measured on an AVX-512F-only Xeon). ``int8`` insists
    (a warning where it will be slow); ``fp32`` never takes the int8 file.
    """
    from hallnav.shared import cpu

    if precision not in PRECISIONS:
        raise ModelError(f"precision is {precision!r}, expected one of {', '.join(PRECISIONS)}")
    path, units = Path(path), f"this CPU's units: {cpu.units_text(False)}"
    q, fast = int8_path(path), cpu.int8_units()
    slow = "" if fast else "; no int8 units here: slower than fp32"
    if path == q:                                      # an int8 file named outright
        return path, f"{path.name} (an int8 model{slow}; {units})", not fast
    if precision == "fp32":
        return path, f"{path.name} (precision: fp32; {units})", False
    if precision == "int8":
        if not q.is_file():
            raise ModelError(f"{q}: precision int8 needs the int8 model; make it with: hallnav export "
                             f"--model {path.with_suffix('.pt')} --out {q} --int8 --calib DATASET")
        return q, f"{q.name} (precision: int8{slow}; {units})", not fast
    if fast and q.is_file():
        return q, f"{q.name} (precision: auto, int8 units; {units})", False
    why = "no int8 model beside it" if fast else "no int8 units"
    return path, f"{path.name} (precision: auto, {why}; {units})", False


def timed_infer(model: PerceptionModel, rgb: np.ndarray) -> tuple[RawPrediction, float]:
    """``infer`` plus its wall time in milliseconds (what Prediction.infer_ms reports)."""
    t0 = time.perf_counter()
    pred = model.infer(rgb)
    return pred, (time.perf_counter() - t0) * 1000.0
