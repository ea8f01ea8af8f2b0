"""INT8 export: every convolution runs int8 kernels, the heads stay fp32, the file says int8."""

import collections
import json

import numpy as np


def test_int8_quantises_every_convolution_and_keeps_the_heads_fp32(model_file, tmp_path):
    import onnx

    from hallnav.edge.inference import PerceptionModel
    from hallnav.shared.modelfile import META_KEY
    from hallnav.training.checkpoint import read_checkpoint, torch_net
    from hallnav.training.export import HEADS, export_onnx, quantize_int8

    ckpt = read_checkpoint(model_file)
    fp32 = export_onnx(torch_net(ckpt), ckpt["meta"], tmp_path / "m.onnx")
    frames = [np.random.default_rng(i).integers(0, 256, (360, 640, 3), dtype=np.uint8) for i in range(2)]
    q = quantize_int8(fp32, tmp_path / "m.int8.onnx", frames)

    graph = onnx.load(str(q)).graph
    ops = collections.Counter(n.op_type for n in graph.node)
    n_conv = sum(n.op_type == "Conv" for n in onnx.load(str(fp32)).graph.node)
    assert ops["QLinearConv"] == n_conv and ops["Conv"] == 0          # depthwise ones included
    head_ops = {n.op_type for n in graph.node if any(f"/{h}/" in n.name for h in HEADS)}
    assert "Gemm" in head_ops and not {op for op in head_ops if op.startswith("Q")}
    entries = [p.value for p in onnx.load(str(q)).metadata_props if p.key == META_KEY]
    assert len(entries) == 1 and json.loads(entries[0])["precision"] == "int8"

    a = PerceptionModel.load(fp32).infer(frames[0])
    b = PerceptionModel.load(q).infer(frames[0])
    assert np.abs(a.driveable - b.driveable).max() < 0.1 and np.abs(a.goal - b.goal).max() < 0.1
