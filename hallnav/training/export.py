"""Export a checkpoint to ONNX (what the edge's fast runtime and TensorRT load).

Usage:
    hallnav export --model models/default.pt --out /tmp/default.onnx
    hallnav export --model models/default.pt --out /tmp/default-int8.onnx --int8

The graph takes uint8 (1,360,640,3) RGB and returns the four outputs already
activated (softmax, sigmoid), so every runtime sees identical numbers; the
checkpoint's metadata travels inside the file (ONNX metadata_props, key
``hallnav``) so an .onnx loads on a robot without torch. Weights are exported
in fp32 even from an fp16 checkpoint: CPU runtimes are fastest in fp32, and
TensorRT picks its own precision (``--fp16``) at engine build time.
"""

from __future__ import annotations

import json
import tempfile
import warnings
from pathlib import Path

import numpy as np

from hallnav.shared import atomic
from hallnav.shared.contract import INPUT_SIZE
from hallnav.shared.modelfile import META_KEY, OUTPUTS

OPSET = 17


def export_onnx(net, meta: dict, out: str | Path) -> Path:
    """Trace ``RuntimeWrapper(net)`` at 640x360 and write ``out`` atomically."""
    import onnx
    import torch

    from hallnav.training.model import RuntimeWrapper

    out = Path(out)
    wrapper = RuntimeWrapper(net.float().eval()).eval()
    w, h = INPUT_SIZE
    dummy = torch.zeros(1, h, w, 3, dtype=torch.uint8)
    with atomic.target(out) as tmp:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")   # tracer notes about the static SAME-padding arithmetic
            torch.onnx.export(wrapper, (dummy,), str(tmp), input_names=["rgb"],
                              output_names=list(OUTPUTS), opset_version=OPSET,
                              dynamic_axes={n: {0: "batch"} for n in ("rgb", *OUTPUTS)},
                              do_constant_folding=True, dynamo=False)
        model = onnx.load(str(tmp))
        entry = model.metadata_props.add()
        entry.key, entry.value = META_KEY, json.dumps(meta, sort_keys=True)
        onnx.checker.check_model(model)
        onnx.save(model, str(tmp))
    return out


HEADS = ("hallway_head", "driveable_head", "intersection_head", "goal_head")   # HallNet's head modules


def _head_nodes(model) -> list[str]:
    """The graph's nodes of the four heads and the output activations (kept fp32 by ``quantize_int8``)."""
    return [n.name for n in model.graph.node
            if any(f"/{head}/" in n.name for head in HEADS) or n.op_type in ("Sigmoid", "Softmax")]


def quantize_int8(fp32_path: str | Path, out: str | Path, calibration: list[np.ndarray]) -> Path:
    """Static INT8 quantisation of the backbones, the heads kept fp32, calibrated on real frames.

    Static rather than dynamic: dynamic quantisation leaves convolutions in fp32,
    and convolutions are all the time. Every convolution, depthwise ones
    included, becomes a QLinearConv on ONNX Runtime's u8s8 kernels (VNNI, AMX).
    The four heads and the output activations stay fp32 (``_head_nodes``): a
    few MFLOP, and quantised they cost the regression outputs most (held out:
    goal 2.02 -> 2.35 %, driveable 0.77 -> 0.99 %; kept fp32: 2.12 and 0.79 %).
    QOperator rather than QDQ: the same numbers, without the transposes and
    re-quantisations ORT keeps between fused QDQ pairs (one thread on the AMX
    host: 2.50x fp32 against 1.88x). Activations are calibrated with min/max
    on ``calibration`` (32 uint8 RGB frames of the training set: more frames
    widen the ranges and lose resolution).
    """
    import onnx
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class _Frames(CalibrationDataReader):
        def __init__(self):
            self._it = iter(calibration)

        def get_next(self):
            frame = next(self._it, None)
            return None if frame is None else {"rgb": frame[None]}

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as work, atomic.target(out) as tmp:
        pre = Path(work) / "pre.onnx"
        quant_pre_process(str(fp32_path), str(pre), skip_symbolic_shape=True)
        quantize_static(str(pre), str(tmp), _Frames(), quant_format=QuantFormat.QOperator,
                        per_channel=True, activation_type=QuantType.QUInt8,
                        weight_type=QuantType.QInt8, nodes_to_exclude=_head_nodes(onnx.load(str(pre))))
        src = onnx.load(str(fp32_path))
        model = onnx.load(str(tmp))
        kept = [(p.key, p.value) for p in model.metadata_props if p.key != META_KEY]
        del model.metadata_props[:]                      # quantize_static copied the fp32 entry: one, not two
        for key, value in kept:
            entry = model.metadata_props.add()
            entry.key, entry.value = key, value
        for prop in src.metadata_props:
            if prop.key == META_KEY:
                meta = json.loads(prop.value)
                meta["precision"] = "int8"
                entry = model.metadata_props.add()
                entry.key, entry.value = META_KEY, json.dumps(meta, sort_keys=True)
        onnx.save(model, str(tmp))
    return out
