"""`hallnav eval` on a dataset with dense labels: the step-distance block beside paper A's Table 1.

The shipped model (exported to ONNX once) runs on a few held-out frames of the default building; the
step errors it reports are recomputed here from its own boundaries, and the frames' driveable labels
scored the same way give the block's "label" rows. A dataset without dense labels keeps the old report.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from hallnav.cli import main
from hallnav.shared.dataset_reader import read_dataset
from hallnav.shared.mapfile import default_map_path
from hallnav.sim.heldout import generate_heldout
from hallnav.training.data import open_dataset
from hallnav.training.evaluate import step_errors

SHIPPED = Path(__file__).resolve().parents[2] / "models" / "default.pt"


@pytest.fixture(scope="module")
def onnx_model():
    from hallnav.training.checkpoint import exported

    return exported(SHIPPED)


@pytest.fixture(scope="module")
def dense_data(tmp_path_factory):
    out, _ = generate_heldout(default_map_path(), tmp_path_factory.mktemp("eval") / "dense", 8, seed=9002,
                              dense=True)
    return out


def test_eval_reports_step_distances_next_to_the_target(onnx_model, dense_data, tmp_path, capsys):
    js = tmp_path / "eval.json"
    assert main(["eval", "--model", str(onnx_model), "--data", str(dense_data), "--json", str(js)]) == 0
    text = capsys.readouterr().out
    assert re.search(r"^driveable\s+8\s+[\d.]+%", text, re.M)  # Table 1 is still there
    assert "step distances (0.4 m steps, paper B) on 8 frames with dense labels" in text
    row = re.search(r"^model within 1 step\s+([\d.]+)%\s+([\d.]+)%\s+([\d.]+)%\s+([\d.]+)%\s+>= 95%\s+(ok|BELOW)$",
                    text, re.M)
    assert row, text
    assert re.search(r"^label within 1 step(\s+[\d.]+%){4}$", text, re.M)
    steps = json.loads(js.read_text())["steps"]
    assert steps["frames"] == 8 and steps["target_within_one"] == 0.95
    shares = [100 * steps["model"][s]["within_one"] for s in ("ahead", "left", "right", "all")]
    assert [float(v) for v in row.groups()[:4]] == pytest.approx(shares, abs=0.05)
    assert all(0 <= steps["model"][s]["mean_abs_steps"] for s in ("ahead", "left", "right"))


def test_step_errors_of_the_labels_are_the_label_rows(dense_data):
    data = open_dataset(dense_data)
    steps = step_errors(dense_data, data.labels.driveable)
    assert steps["model"] == steps["label"]
    # A boundary one fifth of the image lower everywhere (the floor ending much nearer) is scored worse.
    lower = step_errors(dense_data, np.clip(data.labels.driveable - 0.2, 0.0, 1.0))["model"]
    assert lower["all"]["mean_abs_steps"] > steps["label"]["all"]["mean_abs_steps"] + 1
    assert lower["ahead"]["bias_steps"] < -1


def test_eval_without_dense_labels_is_paper_a_alone(onnx_model, tmp_path, capsys):
    out, _ = generate_heldout(default_map_path(), tmp_path / "plain", 3, seed=9003)
    assert read_dataset(out).dense(0) is None
    assert step_errors(out, np.zeros((3, 64))) is None
    assert main(["eval", "--model", str(onnx_model), "--data", str(out)]) == 0
    text = capsys.readouterr().out
    assert "localisation" in text and "step distances" not in text
