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
from hallnav.shared.modelfile import GUIDE_OUTPUTS, META_KEY, OUTPUTS

OPSET = 17
# What the graph looks like, beyond the weights: the export cache (checkpoint.exported) keeps one file per
# model hash and GRAPH, so a change here is exported again. 2: SAME pads folded into the convolutions.
GRAPH = 2


def export_onnx(net, meta: dict, out: str | Path) -> Path:
    """Trace ``RuntimeWrapper(net)`` at 640x360 and write ``out`` atomically."""
    import onnx
    import torch

    from hallnav.training.model import RuntimeWrapper

    out = Path(out)
    wrapper = RuntimeWrapper(net.float().eval()).eval()
    w, h = INPUT_SIZE
    dummy = torch.zeros(1, h, w, 3, dtype=torch.uint8)
    outputs = OUTPUTS + (GUIDE_OUTPUTS if getattr(net, "guide", None) is not None else ())
    with atomic.target(out) as tmp:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")   # tracer notes about the static SAME-padding arithmetic
            torch.onnx.export(wrapper, (dummy,), str(tmp), input_names=["rgb"],
                              output_names=list(outputs), opset_version=OPSET,
                              dynamic_axes={n: {0: "batch"} for n in ("rgb", *outputs)},
                              do_constant_folding=True, dynamo=False)
        model = onnx.load(str(tmp))
        fold_pads(model)
        entry = model.metadata_props.add()
        entry.key, entry.value = META_KEY, json.dumps(meta, sort_keys=True)
        onnx.checker.check_model(model)
        onnx.save(model, str(tmp))
    return out


def part_session(module, outputs: tuple[str, ...], threads: int | None = None):
    """An ONNX Runtime session of part of the network -- ``module`` takes uint8 (N,360,640,3) RGB and returns
    ``outputs`` -- exported as the shipped model is (pads folded): how training reads frozen features fast."""
    import onnx
    import torch

    from hallnav.edge.inference import open_session

    w, h = INPUT_SIZE
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "part.onnx"
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(module.float().eval(), (torch.zeros(1, h, w, 3, dtype=torch.uint8),), str(path),
                              input_names=["rgb"], output_names=list(outputs), opset_version=OPSET,
                              dynamic_axes={n: {0: "batch"} for n in ("rgb", *outputs)}, dynamo=False)
        model = onnx.load(str(path))
        fold_pads(model)
        entry = model.metadata_props.add()
        entry.key, entry.value = META_KEY, json.dumps({"model_hash": "part"})
        onnx.save(model, str(path))
        session, _ = open_session(path, threads)
    return session


def fold_pads(model) -> None:
    """Fold each SAME Pad into the convolution after it, as that convolution's ``pads``.

    The tracer writes TF SAME padding as a Pad (its amounts from a chain of
    constant ops) before each strided convolution. ONNX Runtime folds such a
    Pad itself only sometimes (not one with an empty input, as the tracer
    writes them, nor one its subexpression elimination has shared between the
    two backbones' stems); every Pad it keeps costs a Pad and two layout
    reorders around it (one thread, 2-core AMD EPYC: 112 -> 87 ms CPU a
    frame). Folded here, every runtime gets plain convolutions; the outputs
    are bit for bit the same."""
    import onnx
    from onnx.reference import ReferenceEvaluator

    graph = model.graph
    made = {out: node for node in graph.node for out in node.output}
    consts = {init.name for init in graph.initializer}

    def constant(name: str):
        """The value of a tensor computed from constants only, else None."""
        chain, todo = [], [name]
        while todo:
            node = made.get(todo.pop())
            if node is None or node in chain:
                continue
            chain.append(node)
            for i in node.input:
                if i and i not in consts and i not in made:
                    return None                            # a graph input: not a constant
                todo += [i for i in node.input if i in made]
        order = [n for n in graph.node if n in chain]
        sub = onnx.helper.make_graph(order, "pads", [], [onnx.helper.make_tensor_value_info(name, 0, None)],
                                     [i for i in graph.initializer if any(i.name in n.input for n in order)])
        return ReferenceEvaluator(onnx.helper.make_model(sub, opset_imports=model.opset_import)).run(None, {})[0]

    for pad in [n for n in graph.node if n.op_type == "Pad"]:
        users = [n for n in graph.node if pad.output[0] in n.input]
        amounts = constant(pad.input[1]) if len(pad.input) > 1 else None
        value = constant(pad.input[2]) if len(pad.input) > 2 and pad.input[2] else 0
        mode = next((a.s for a in pad.attribute if a.name == "mode"), b"constant")
        if (amounts is None or value is None or float(value) != 0.0 or mode != b"constant"
                or not users or any(u.op_type != "Conv" or u.input[0] != pad.output[0] for u in users)):
            continue
        half = len(amounts) // 2                            # [x1_begin, x2_begin, ..., x1_end, ...]
        if amounts[:2].any() or amounts[half:half + 2].any() or (amounts < 0).any():
            continue
        spatial = [int(a) for a in (*amounts[2:half], *amounts[half + 2:])]
        for conv in users:
            old = next((a for a in conv.attribute if a.name == "pads"), None)
            total = [a + b for a, b in zip(spatial, old.ints)] if old is not None else spatial
            if old is not None:
                conv.attribute.remove(old)
            conv.attribute.append(onnx.helper.make_attribute("pads", total))
            conv.input[0] = pad.input[0]
        graph.node.remove(pad)
    used = {i for n in graph.node for i in n.input} | {o.name for o in graph.output}
    while dead := [n for n in graph.node if not any(o in used for o in n.output)]:
        for node in dead:
            graph.node.remove(node)
        used = {i for n in graph.node for i in n.input} | {o.name for o in graph.output}


HEADS = ("hallway_head", "driveable_head", "intersection_head", "goal_head", "guide")   # HallNet's head modules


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
