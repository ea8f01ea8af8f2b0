"""The CPU's units as the precision choices see them, and ONEDNN_MAX_CPU_ISA's cap."""

from hallnav.shared import cpu


def test_a_cap_removes_the_units_above_it_and_only_for_torch(monkeypatch):
    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    real = cpu.features()
    assert real <= set(cpu.UNITS) and cpu.features(capped=False) == real
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "avx512_core")          # case as people type it
    assert cpu.isa_cap() == "AVX512_CORE"
    assert cpu.features() == real & {"avx2", "avx512f"}
    assert not cpu.bf16_units() and cpu.features(capped=False) == real
    assert cpu.int8_units() == bool(real & {"amx_int8", "avx512_vnni", "avx_vnni"})   # ONNX Runtime ignores it
    assert not cpu.int8_units(capped=True)
    assert "torch capped at AVX512_CORE" in cpu.describe()
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX2")
    assert cpu.features() <= {"avx2"}
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "nonsense")                # unknown: no cap, as oneDNN does
    assert cpu.isa_cap() is None and cpu.features() == real


def test_every_cap_names_only_known_units_and_grows_with_the_isa():
    order = ["SSE41", "AVX", "AVX2", "AVX512_CORE", "AVX512_CORE_VNNI", "AVX512_CORE_BF16", "AVX512_CORE_AMX"]
    for lower, higher in zip(order, order[1:]):
        assert cpu.ISA_CAPS[lower] <= cpu.ISA_CAPS[higher] <= set(cpu.UNITS)


def test_the_machine_line_names_cores_units_and_a_measured_ceiling():
    line = cpu.machine_line()
    assert line.startswith("cpu: ") and "cores; units: " in line and "GFLOP/s" in line
    assert cpu.matmul_gflops(n=128, reps=2) > 0
