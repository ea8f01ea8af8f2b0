"""What this CPU computes fast, found once: the units that decide bf16, int8 or fp32.

A 2-core robot computer, a laptop and a CI machine differ in what their
vector units do: AMX tiles and AVX512-BF16 run bfloat16 matrix products at
several times fp32; VNNI (AVX512-VNNI, AVX-VNNI) and AMX-INT8 run int8 dot
products; a CPU with only AVX-512F or AVX2 runs both by converting to fp32,
slower than fp32 itself. Training (``autocast: auto``) and inference
(``int8: auto``) choose with ``bf16_units`` and ``int8_units``, and every
benchmark prints ``describe()`` beside its figures.

``ONEDNN_MAX_CPU_ISA`` (e.g. ``AVX512_CORE``: AVX-512F, no VNNI, BF16 or AMX)
makes torch's oneDNN kernels behave like an older CPU; ``features()`` applies
the same cap, so a training run under it chooses as that CPU would. ONNX
Runtime's own kernels ignore it: ``int8_units`` reads the real flags.

    python -m hallnav.shared.cpu        # this machine's line, and its fp32 matmul rate
"""

from __future__ import annotations

import functools
import os
import platform
import time
from pathlib import Path

# The flags that matter here, fastest first, with the names people know them by.
UNITS = {"amx_bf16": "AMX-BF16", "amx_int8": "AMX-INT8", "avx512_bf16": "AVX512-BF16",
         "avx512_vnni": "AVX512-VNNI", "avx_vnni": "AVX-VNNI", "avx512f": "AVX-512F", "avx2": "AVX2"}

# What each ONEDNN_MAX_CPU_ISA value leaves of UNITS (oneDNN's ISA names).
_AVX512 = {"avx2", "avx512f"}
ISA_CAPS: dict[str, set[str]] = {
    "SSE41": set(), "AVX": set(), "AVX2": {"avx2"},
    "AVX2_VNNI": {"avx2", "avx_vnni"}, "AVX2_VNNI_2": {"avx2", "avx_vnni"},
    "AVX512_CORE": _AVX512, "AVX512_CORE_VNNI": _AVX512 | {"avx512_vnni"},
    "AVX512_CORE_BF16": _AVX512 | {"avx512_vnni", "avx512_bf16"},
    "AVX512_CORE_FP16": _AVX512 | {"avx512_vnni", "avx512_bf16"},
    "AVX512_CORE_AMX": set(UNITS), "AVX512_CORE_AMX_FP16": set(UNITS), "DEFAULT": set(UNITS), "ALL": set(UNITS),
}


@functools.cache
def _cpuinfo() -> tuple[str, frozenset[str]]:
    """(model name, flags) of the first CPU in /proc/cpuinfo; no flags where there is none."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or platform.machine(), frozenset()
    model, flags = "", frozenset[str]()
    for line in text.splitlines():
        name, _, value = line.partition(":")
        name = name.strip()
        if name == "model name" and not model:
            model = value.strip()
        elif name in ("flags", "Features") and not flags:
            flags = frozenset(value.split())
    return model or platform.machine(), flags


def isa_cap() -> str | None:
    """``ONEDNN_MAX_CPU_ISA`` upper-cased where set to a known value, else None."""
    value = os.environ.get("ONEDNN_MAX_CPU_ISA", "").strip().upper()
    return value if value in ISA_CAPS and value not in ("DEFAULT", "ALL") else None


def features(capped: bool = True) -> frozenset[str]:
    """The UNITS flags this CPU has; ``capped``: as torch sees them under ``ONEDNN_MAX_CPU_ISA``."""
    found = frozenset(f for f in UNITS if f in _cpuinfo()[1])
    cap = isa_cap() if capped else None
    return found & ISA_CAPS[cap] if cap else found


def bf16_units(capped: bool = True) -> bool:
    """bfloat16 runs faster than fp32 here (AMX or AVX512-BF16)."""
    return bool(features(capped) & {"amx_bf16", "avx512_bf16"})


def int8_units(capped: bool = False) -> bool:
    """int8 dot products run in hardware here (VNNI or AMX-INT8); ONNX Runtime reads the real flags."""
    return bool(features(capped) & {"amx_int8", "avx512_vnni", "avx_vnni"})


def units_text(capped: bool) -> str:
    return " ".join(UNITS[f] for f in UNITS if f in features(capped)) or "no AVX2"


def describe() -> str:
    """One line: model, cores, the units that matter, and a cap where one is set."""
    model, _ = _cpuinfo()
    line = f"cpu: {model}, {os.cpu_count()} cores; units: {units_text(False)}"
    cap = isa_cap()
    if cap:
        line += f"; torch capped at {cap} (ONEDNN_MAX_CPU_ISA): {units_text(True)}"
    return line


def matmul_gflops(n: int = 1024, reps: int = 10, wrap=None) -> float:
    """This machine's practical fp32 ceiling: the best of ``reps`` n x n matrix products, GFLOP/s.

    numpy's by default; ``wrap`` turns the two numpy operands into another library's
    (e.g. ``torch.from_numpy``) to time that library's product instead.
    """
    import numpy as np

    a = np.random.default_rng(0).standard_normal((n, n), dtype=np.float32)
    b = np.random.default_rng(1).standard_normal((n, n), dtype=np.float32)
    if wrap is not None:
        a, b = wrap(a), wrap(b)
    a @ b
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2 * n ** 3 / best / 1e9


def machine_line() -> str:
    """``describe()`` plus the load average and the matmul ceiling: what every benchmark prints first."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return f"{describe()}; load {load:.1f}; fp32 matmul {matmul_gflops():.0f} GFLOP/s (1024², numpy)"


if __name__ == "__main__":
    print(machine_line())
