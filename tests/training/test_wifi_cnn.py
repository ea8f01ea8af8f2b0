"""Paper B's WiFi 1D-CNN (hallnav/training/wifi_cnn.py): its shapes, that it learns, and the edge's numpy copy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from hallnav.cli import main
from hallnav.edge.wifi import WifiPositioner, write_windows
from hallnav.shared.mapfile import load_map, parse_map
from hallnav.shared.modelfile import ModelError
from hallnav.sim.wifi import RssiField, RssiModel, Walls, make_windows
from hallnav.training import wifi_cnn as W

REPO = Path(__file__).resolve().parents[2]
SMALL = {
    "map": "wifi-small",
    "intersections": [{"id": 1, "xy": [0.0, 0.0]}, {"id": 2, "xy": [20.0, 0.0]}, {"id": 3, "xy": [20.0, 14.0]},
                      {"id": 4, "xy": [0.0, 14.0]}],
    "hallways": [{"ids": [1, 2], "from": 1, "to": 2, "width": 3.0}, {"ids": [3, 4], "from": 2, "to": 3, "width": 3.0},
                 {"ids": [5, 6], "from": 3, "to": 4, "width": 2.5}, {"ids": [7, 8], "from": 4, "to": 1, "width": 3.0}],
    "access_points": [{"id": "a", "xy": [-2.0, -2.0], "tx_power_dbm": 20.0},
                      {"id": "b", "xy": [22.0, 0.0], "tx_power_dbm": 20.0},
                      {"id": "c", "xy": [10.0, 16.0], "tx_power_dbm": 20.0}],
}


@pytest.fixture(scope="module")
def small_windows():
    m = parse_map(SMALL)
    walls = Walls(np.ones((201, 201), bool), (-10.0, -10.0), 0.2)
    field = RssiField(RssiModel(), m.access_points, walls, seed=0)
    return make_windows(m, field, 600, seed=1), make_windows(m, field, 200, seed=2)


def test_the_network_is_paper_bs():
    torch.manual_seed(0)
    net = W.WifiCNN(3, 256)  # three access points, 256 samples: "3*32*64*60*10*2"
    shapes = {k: tuple(v.shape) for k, v in net.state_dict().items() if k.endswith("weight")}
    assert shapes == {"conv1.weight": (32, 3, 3), "conv2.weight": (64, 32, 3), "fc1.weight": (60, 64 * 252),
                      "fc2.weight": (10, 60), "head.weight": (2, 10)}
    x = torch.full((4, 3, 256), -70.0)
    x[0, 1, :100] = float("nan")  # an access point not seen for a while
    out = net(x)
    assert out.shape == (4, 2) and torch.isfinite(out).all()
    assert isinstance(torch.optim.Adam(net.parameters(), lr=1e-3), torch.optim.Adam)
    with pytest.raises(ValueError, match="window must be >= 5"):
        W.WifiCNN(3, 4)


def test_a_short_training_run_learns_positions(small_windows):
    train, test = small_windows
    net, info = W.train_wifi(train, epochs=8, progress=lambda _: None)
    mse = [row["train_mse"] for row in info["history"]]
    assert mse[-1] < 0.5 * mse[0]
    result = W.evaluate(net, test, info["ap_ids"])
    baseline = W.metrics(np.tile(train.xy.mean(axis=0), (len(test), 1)), test.xy)  # always the map's middle
    assert result["rms_m"] < 0.7 * baseline["rms_m"]
    assert result["mean_abs_x_px"] == pytest.approx(result["mean_abs_x_m"] / 0.00705, rel=0.01)
    assert result["paper_b"]["mean_abs_x_m"] == pytest.approx(0.137, abs=0.001)


def test_numpy_runtime_agrees_with_torch(tmp_path, small_windows):
    train, _ = small_windows
    for window in (8, 256):
        torch.manual_seed(window)
        net = W.WifiCNN(3, window, (10.0, 7.0), (12.0, 9.0)).eval()
        rng = np.random.default_rng(0)
        rssi = rng.integers(-95, -35, (64, 3, window)).astype(np.float32)
        rssi[rng.random(rssi.shape) < 0.2] = np.nan
        meta = {**W.model_meta(net, train, {"ap_ids": ["a", "b", "c"]}), "model_hash": "x"}
        path = W.export_numpy(net, meta, tmp_path / f"w{window}.npz")
        runtime = WifiPositioner.load(path, expect_map_hash=train.manifest["map_hash"])
        assert np.abs(runtime.locate_batch(rssi) - W.predict(net, rssi)).max() < 1e-4
        assert W.check_export(net, path, rssi) < 1e-4
    assert runtime.locate(np.full((3, 256), np.nan)) is None  # nothing seen: no position
    with pytest.raises(ModelError, match=r"expected \(N, 3, 256\)"):
        runtime.locate_batch(np.zeros((1, 3, 8)))
    with pytest.raises(ModelError, match="trained for map"):
        WifiPositioner.load(path, expect_map_hash="ffffffff")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="not a readable WiFi model"):
        WifiPositioner.load(tmp_path / "bad.npz")


def test_command_trains_saves_and_records_its_test_figures(tmp_path, small_windows):
    train, test = small_windows
    write_windows(tmp_path / "train", train)
    write_windows(tmp_path / "test", test)
    out = tmp_path / "wifi.pt"
    assert main(["train-wifi", "--data", str(tmp_path / "train"), "--test", str(tmp_path / "test"),
                 "--out", str(out), "--epochs", "2", "--aps", "a,c"]) == 0
    net, meta = W.load_wifi_model(out)
    assert meta["ap_ids"] == ["a", "c"] and meta["test"]["n"] == 200 and "rms_m" in meta["test"]
    assert net.channels == 2 and out.with_suffix(".npz").is_file()
    assert main(["train-wifi", "--data", str(tmp_path / "train"), "--out", str(out), "--aps", "zz"]) == 2
    out.write_bytes(out.read_bytes()[:100])
    with pytest.raises(ModelError):
        W.load_wifi_model(out)


def test_the_shipped_wifi_model():
    pt, npz = REPO / "models" / "wifi.pt", REPO / "models" / "wifi.npz"
    if not pt.exists():
        pytest.skip("models/wifi.pt not trained yet")
    assert pt.stat().st_size <= 1_000_000 and npz.stat().st_size <= 1_000_000
    net, meta = W.load_wifi_model(pt)
    default = load_map(REPO / "deploy" / "maps" / "default.yaml")
    assert meta["map_hash"] == default.hash and meta["ap_ids"] == [a.id for a in default.access_points]
    assert meta["test"]["n"] >= 1000 and meta["test"]["seed"] != meta["train"]["seed"]
    runtime = WifiPositioner.load(npz, expect_map_hash=default.hash)
    assert runtime.meta["model_hash"] == meta["model_hash"]
    rng = np.random.default_rng(0)
    rssi = rng.integers(-95, -40, (32, len(meta["ap_ids"]), meta["window"])).astype(np.float32)
    assert np.abs(runtime.locate_batch(rssi) - W.predict(net, rssi)).max() < 1e-3
