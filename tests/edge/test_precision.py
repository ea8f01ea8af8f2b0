"""precision: auto runs int8 only where the CPU has int8 units and the int8 model exists."""

import pytest

from hallnav.edge.inference import ModelError, choose_model, int8_path
from hallnav.shared import cpu

AVX512_ONLY = ("Xeon without VNNI", frozenset({"avx2", "avx512f"}))
VNNI = ("Xeon with VNNI", frozenset({"avx2", "avx512f", "avx512_vnni"}))


@pytest.fixture
def models(tmp_path):
    fp32 = tmp_path / "default.onnx"
    fp32.write_bytes(b"fp32")
    return fp32


def test_int8_path_sits_beside_the_fp32_model(models):
    assert int8_path(models) == models.with_name("default.int8.onnx")
    assert int8_path(int8_path(models)) == int8_path(models)


def test_auto_takes_int8_with_units_and_file_else_fp32(models, monkeypatch):
    monkeypatch.setattr(cpu, "_cpuinfo", lambda: VNNI)
    path, why, slow = choose_model(models, "auto")
    assert path == models and "no int8 model beside it" in why and not slow
    int8_path(models).write_bytes(b"int8")
    path, why, slow = choose_model(models, "auto")
    assert path == int8_path(models) and "AVX512-VNNI" in why and not slow
    assert choose_model(models, "fp32")[0] == models
    monkeypatch.setattr(cpu, "_cpuinfo", lambda: AVX512_ONLY)
    path, why, slow = choose_model(models, "auto")
    assert path == models and "no int8 units" in why and not slow


def test_int8_insisted_on_warns_without_units_and_names_the_missing_file(models, monkeypatch):
    monkeypatch.setattr(cpu, "_cpuinfo", lambda: AVX512_ONLY)
    with pytest.raises(ModelError, match=r"default.int8.onnx: precision int8 needs the int8 model; make it with: "
                                         r"hallnav export .* --int8 --calib DATASET"):
        choose_model(models, "int8")
    int8_path(models).write_bytes(b"int8")
    path, why, slow = choose_model(models, "int8")
    assert path == int8_path(models) and slow and "slower than fp32" in why
    with pytest.raises(ModelError, match="precision is 'fp16', expected one of auto, fp32, int8"):
        choose_model(models, "fp16")


def test_the_edge_config_refuses_an_unknown_precision():
    from hallnav.edge.config import NetworkPerceptionConfig

    assert NetworkPerceptionConfig().precision == "auto"
    with pytest.raises(ValueError, match="precision is 'half', expected auto, fp32 or int8"):
        NetworkPerceptionConfig(precision="half")
