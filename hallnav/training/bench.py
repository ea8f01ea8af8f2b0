"""Inference benchmark: ms per 640x360 frame, torch eager vs the fast runtime, one run.

Usage:
    hallnav bench inference                       # models/default.pt, all cores
    hallnav bench inference --threads 2 --runs 30 --int8

Prints the medians side by side, the network's FLOPs (counted from the traced
graph: 2·MACs of every convolution and linear layer), and this machine's
measured matrix-multiply rate (fp32 GFLOP/s, numpy and torch, 1024² SGEMM), so
that "achieved GFLOP/s" can be read against the hardware's practical limit.
Depthwise convolutions do few FLOPs per byte, so a CNN like this never gets
near the SGEMM rate; the gap says how much is memory-bound.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from hallnav.shared import cpu


def count_flops(net, size=(640, 360)) -> int:
    """FLOPs (2 per multiply-add) of convs and linears for one frame, via forward hooks."""
    import torch

    total = 0
    maps = None
    if getattr(net, "guide", None) is not None:
        with torch.inference_mode():
            maps = net.eval().backbone_b_maps(torch.zeros(1, 3, size[1], size[0]))

    def conv_hook(m, inp, out):
        nonlocal total
        k = m.kernel_size[0] * m.kernel_size[1] * (m.in_channels // m.groups)
        total += 2 * out.numel() * k

    def lin_hook(m, inp, out):
        nonlocal total
        total += 2 * out.numel() * m.in_features

    hooks = []
    for m in net.modules():
        if isinstance(m, torch.nn.Conv2d):
            hooks.append(m.register_forward_hook(conv_hook))
        elif isinstance(m, torch.nn.Linear):
            hooks.append(m.register_forward_hook(lin_hook))
    with torch.inference_mode():
        net.eval()(torch.zeros(1, 3, size[1], size[0]))
        if maps is not None:   # the guide heads, on backbone B's maps (counted once, above)
            net.guide(*maps)
    for h in hooks:
        h.remove()
    return total


def matmul_gflops(threads: int) -> dict[str, float]:
    """The 1024² fp32 matmul ceiling of numpy and of torch on ``threads`` threads (hallnav.shared.cpu)."""
    import torch

    prev = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return {"numpy": cpu.matmul_gflops(), "torch": cpu.matmul_gflops(wrap=torch.from_numpy)}
    finally:
        torch.set_num_threads(prev)


def _time_side_by_side(fns: dict, frame, runs: int, warmup: int = 3) -> dict[str, list[float]]:
    """ms per call of each runtime, run in turn (one call each per round), so that a machine
    busy with other work slows all of them alike and the ratios hold."""
    for fn in fns.values():
        for _ in range(warmup):
            fn(frame)
    ms: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(runs):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn(frame)
            ms[name].append((time.perf_counter() - t0) * 1000)
    return ms


def run_bench(model_path: str | Path, threads: int | None, runs: int, int8: bool,
              calib_dir: str | None = None) -> dict:
    import torch

    from hallnav.edge.inference import PerceptionModel
    from hallnav.training.checkpoint import load_model, read_checkpoint, torch_net
    from hallnav.training.export import export_onnx, quantize_int8

    threads = threads or os.cpu_count() or 1
    torch.set_num_threads(threads)
    frame = np.random.default_rng(0).integers(0, 256, (360, 640, 3), dtype=np.uint8)
    eager = load_model(model_path, backend="torch", threads=threads)
    fast = load_model(model_path, backend="onnxruntime", threads=threads)
    res = {"model": str(model_path), "model_hash": eager.meta.get("model_hash"), "threads": threads,
           "machine": cpu.describe(), "torch": torch.__version__}
    fns = {"torch eager": eager.infer, "onnxruntime": fast.infer}
    with tempfile.TemporaryDirectory() as tmp:
        if int8 and not cpu.int8_units():
            res["int8_skipped"] = ("int8 not timed: this CPU has no int8 units (VNNI or AMX-INT8); ONNX Runtime "
                                   "runs int8 slower than fp32 here, so the edge keeps fp32 (precision: auto)")
        elif int8:
            ckpt = read_checkpoint(model_path)
            fp32 = export_onnx(torch_net(ckpt), ckpt["meta"], Path(tmp) / "fp32.onnx")
            q = quantize_int8(fp32, Path(tmp) / "int8.onnx", _calibration_frames(calib_dir, frame))
            fns["onnxruntime int8"] = PerceptionModel.load(q, threads=threads).infer
        timings = _time_side_by_side(fns, frame, runs)
    res["ms"] = {k: statistics.median(v) for k, v in timings.items()}
    res["gflop_per_frame"] = count_flops(torch_net(read_checkpoint(model_path))) / 1e9
    res["matmul_gflops"] = matmul_gflops(threads)
    return res


def _calibration_frames(calib_dir: str | None, fallback: np.ndarray, n: int = 32) -> list[np.ndarray]:
    if calib_dir is None:
        return [fallback]
    from hallnav.training.data import open_dataset

    data = open_dataset(calib_dir)
    idx = np.linspace(0, len(data) - 1, min(n, len(data))).astype(int)
    return [data.load_image(int(i)) for i in idx]


def format_bench(res: dict) -> str:
    lines = [res["machine"], f"inference, 640x360 RGB, batch 1, {res['threads']} threads, runtimes in turn",
             f"model {res['model']} ({res['model_hash']}), {res['gflop_per_frame']:.2f} GFLOP per frame"]
    base = res["ms"]["torch eager"]
    for name, ms in res["ms"].items():
        rate = res["gflop_per_frame"] / (ms / 1000)
        lines.append(f"  {name:<18} {ms:8.1f} ms median  {1000 / ms:6.1f} Hz  {base / ms:5.2f}x  "
                     f"{rate:6.1f} GFLOP/s achieved")
    mm = res["matmul_gflops"]
    lines.append(f"  matmul 1024² fp32: numpy {mm['numpy']:.0f} GFLOP/s, torch {mm['torch']:.0f} GFLOP/s "
                 f"(the practical dense-math ceiling here)")
    if "onnxruntime int8" in res["ms"]:
        lines.append(f"  int8 / fp32 ONNX Runtime: {res['ms']['onnxruntime'] / res['ms']['onnxruntime int8']:.2f}x")
    if res.get("int8_skipped"):
        lines.append("  " + res["int8_skipped"])
    return "\n".join(lines)


def step_bench(config: str | Path, runs: int) -> dict:
    """Seconds per phase-2 step of each backbone's tail, fp32 and bf16 autocast in turn.

    The tails, batch and frozen depthwise kernels are the config's
    (``train-cpu-fast.yaml``); the inputs are random frames through the frozen
    trunk, so no dataset is needed. What ``autocast: auto`` chooses is printed
    beside the times, so the choice can be checked on the machine at hand
    (``ONEDNN_MAX_CPU_ISA=AVX512_CORE`` makes torch behave like a CPU without
    VNNI, BF16 and AMX).
    """
    import torch

    from hallnav.training.config import load_config, resolve_autocast
    from hallnav.training.model import build_model
    from hallnav.training.tails import _freeze_depthwise, _set_modes, _tail, _trunk

    cfg = load_config(config)
    if not cfg.cached:
        raise ValueError(f"{config}: train_from_block 0 trains the whole network (a GPU config); "
                         "this benchmark times the CPU configs' tails")
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(0)
    net = build_model(cfg.arch, pretrained=True).to(memory_format=torch.channels_last)
    if not cfg.train_depthwise:
        _freeze_depthwise(net)
    starts = (cfg.train_from_block, cfg.start_b)
    images = torch.rand(cfg.batch_size, 3, 360, 640).contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        inputs = {name: _trunk(bb, images, start).contiguous(memory_format=torch.channels_last)
                  for name, bb, start in (("a", net.backbone_a, starts[0]), ("b", net.backbone_b, starts[1]))}
    _set_modes(net, starts, train=True, freeze_bn=cfg.freeze_bn)

    def step(name: str, bf16: bool) -> None:
        bb = net.backbone_a if name == "a" else net.backbone_b
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            features = _tail(bb, inputs[name], starts[0 if name == "a" else 1])
        features.float().sum().backward()

    cases = {f"{name} {p}": (name, p == "bf16") for name in "ab" for p in ("fp32", "bf16")}
    fns = {case: (lambda _frame, c=c: step(*c)) for case, c in cases.items()}
    timings = _time_side_by_side(fns, None, runs, warmup=1)
    chosen, why, _ = resolve_autocast(cfg.autocast, "cpu")
    return {"machine": cpu.describe(), "config": str(config), "batch": cfg.batch_size, "threads": cfg.threads,
            "s": {k: statistics.median(v) / 1000 for k, v in timings.items()}, "autocast": cfg.autocast, "chosen": why}


def format_step_bench(res: dict) -> str:
    s = res["s"]
    lines = [res["machine"], f"phase-2 tail steps of {res['config']}: batch {res['batch']}, {res['threads']} threads, "
             "fp32 and bf16 in turn"]
    for name, what in (("a", "backbone A (localisation, intersection, goal)"), ("b", "backbone B (driveable)")):
        lines.append(f"  {what:<46} fp32 {s[f'{name} fp32']:.3f} s  bf16 {s[f'{name} bf16']:.3f} s  "
                     f"bf16/fp32 {s[f'{name} bf16'] / s[f'{name} fp32']:.2f}")
    lines.append(f"  autocast: {res['autocast']} chooses {res['chosen']}")
    return "\n".join(lines)
