"""The shipped model (models/default.pt) on frames rendered now, against paper A's Table 1.

A fresh test set is rendered with the simulator: the training set's building
(world seed 0) at poses, crowds and lighting from a seed never used for
training, then evaluated through the edge runtime (ONNX Runtime).

Two checks per task:
- not regressed: the error stays within tolerance of the figure recorded in the
  model at ship time (``hallnav eval --record`` on 600 frames of pose seed 9001);
- paper A: the error is at or below Table 1, within tolerance.
Tolerance: rate errors (localisation, intersection) may exceed the bound by two
binomial standard errors of this test set (sqrt(p(1-p)/n), with p taken as at
least 0.5 %: below that a rate is a handful of frames, one frame more is no
regression); regression errors (driveable, goal) by 10 %. A task where a shipped
model does not reach Table 1 is marked xfail(strict) in BELOW_PAPER with the
measured figure, so CI shows the gap and turns red (XPASS) the day a better
model makes the marker wrong.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hallnav.training.metrics import PAPER_TABLE1

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "models" / "default.pt"
MAP = ROOT / "deploy" / "maps" / "default.yaml"
N_FRAMES = 300
TEST_SEED = 73313            # pose seed; training used pose seed 0, the recorded test 9001
TASKS = ("hallway", "driveable", "intersection", "goal")

# Tasks where the shipped model does not reach Table 1, with the measured figure (xfail strict).
# None now: held out (600 frames, pose seed 9001) `9cd9689daaba` scores localisation 0.55 %,
# driveable 0.77 %, intersection 0.00 % and goal 2.02 %, all at or below Table 1.
BELOW_PAPER: dict[str, str] = {}
RATE_FLOOR = 0.005


def bound(task: str, p: float, n: int) -> float:
    if task in ("hallway", "intersection"):
        q = max(p, RATE_FLOOR)
        return p + 2 * math.sqrt(q * (1 - q) / max(n, 1))
    return p * 1.10


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    assert SHIPPED.is_file(), "models/default.pt is missing (see README: hallnav train ... --out models/default.pt)"
    tmp = tmp_path_factory.mktemp("shipped")
    data = tmp / "test"
    gen = subprocess.run([sys.executable, "-m", "hallnav.cli", "dataset", "generate-test", "--map", str(MAP),
                          "--n", str(N_FRAMES), "--seed", str(TEST_SEED), "--world-seed", "0", "--out", str(data)],
                         capture_output=True, text=True, timeout=240)
    assert gen.returncode == 0, gen.stderr[-2000:]
    out = tmp / "eval.json"
    ev = subprocess.run([sys.executable, "-m", "hallnav.cli", "eval", "--model", str(SHIPPED), "--data", str(data),
                         "--json", str(out)], capture_output=True, text=True, timeout=240,
                        env={**os.environ, "HALLNAV_CACHE_DIR": str(tmp / "cache")})
    assert ev.returncode == 0, ev.stderr[-2000:]
    print(ev.stdout)
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def recorded():
    from hallnav.training.checkpoint import read_checkpoint

    meta = read_checkpoint(SHIPPED)["meta"]
    assert "test" in meta.get("metrics", {}), "shipped model has no recorded test errors (hallnav eval --record)"
    return meta["metrics"]["test"]["errors"]


@pytest.mark.parametrize("task", TASKS)
def test_shipped_model_has_not_regressed(result, recorded, task):
    err, n = result["errors"][task], result["counts"][task]
    assert n > 0.25 * N_FRAMES
    limit = bound(task, recorded[task], n)
    assert err <= limit, (f"{task}: {100 * err:.2f}% now, {100 * recorded[task]:.2f}% recorded "
                          f"(limit {100 * limit:.2f}%)")


@pytest.mark.parametrize("task", [pytest.param(t, marks=pytest.mark.xfail(strict=True, reason=BELOW_PAPER[t]))
                                  if t in BELOW_PAPER else t for t in TASKS])
def test_shipped_model_meets_paper_table1(result, task):
    err, n = result["errors"][task], result["counts"][task]
    limit = bound(task, PAPER_TABLE1[task], n)
    assert err <= limit, (f"{task}: {100 * err:.2f}% on {n} fresh frames; paper A {100 * PAPER_TABLE1[task]:.1f}%, "
                          f"bound with tolerance {100 * limit:.2f}%")


def test_the_shipped_guide_heads_see_the_floor(tmp_path):
    """The guide's segmentation targets on fresh dense frames: walkable IoU >= 0.95, pixel accuracy >= 98 %."""
    from hallnav.training.evaluate import evaluate

    data = tmp_path / "dense"
    gen = subprocess.run([sys.executable, "-m", "hallnav.cli", "dataset", "generate-test", "--map", str(MAP),
                          "--n", "40", "--seed", str(TEST_SEED), "--world-seed", "0", "--dense-labels",
                          "--out", str(data)], capture_output=True, text=True, timeout=600)
    assert gen.returncode == 0, gen.stderr
    guide = evaluate(SHIPPED, data)["guide"]
    assert guide is not None, "the shipped model has no guide heads (hallnav train-guide)"
    assert guide["walkable_iou"] >= 0.95 and guide["pixel_accuracy"] >= 0.98, guide
