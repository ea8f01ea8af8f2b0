"""Fixtures for the training tests: a toy dataset and small saved models."""

from __future__ import annotations

import pytest
import torch

from toydata import write_toy_dataset


@pytest.fixture(scope="session")
def toy_data(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toy") / "data", n=48, seed=0)


def make_model_file(path, seed: int = 0, map_hash: str = "0badc0de", half: bool = False):
    """A real HallNet (ImageNet backbones are not needed for runtime tests) saved with metadata."""
    from hallnav.training.model import build_model
    from hallnav.training.train import save_model

    torch.manual_seed(seed)
    net = build_model(pretrained=False)
    meta = {"arch": "hallnet-lite0", "map": "toy", "map_hash": map_hash, "hallway_ids": [1, 2, 3],
            "input_size": [640, 360], "created": "2026-01-01T00:00:00+00:00", "metrics": {}}
    save_model(net, meta, path, half=half)
    return path


@pytest.fixture(scope="session")
def model_file(tmp_path_factory):
    torch.set_num_threads(2)
    return make_model_file(tmp_path_factory.mktemp("model") / "m.pt", half=True)


@pytest.fixture(scope="session", autouse=True)
def shared_cache(tmp_path_factory):
    """One ONNX export cache for the session (tests never touch ~/.cache)."""
    import os

    old = os.environ.get("HALLNAV_CACHE_DIR")
    path = tmp_path_factory.mktemp("onnx-cache")
    os.environ["HALLNAV_CACHE_DIR"] = str(path)
    yield path
    if old is None:
        os.environ.pop("HALLNAV_CACHE_DIR", None)
    else:
        os.environ["HALLNAV_CACHE_DIR"] = old


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    """A fresh, empty export cache for tests that watch it."""
    monkeypatch.setenv("HALLNAV_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"
