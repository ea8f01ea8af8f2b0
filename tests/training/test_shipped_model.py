"""The shipped model (models/default.pt) against paper A's Table 1, on frames rendered now.

A fresh test set is rendered with the simulator: the training set's building
(world seed 0) at poses, crowds and lighting from a seed never used for
training, then evaluated through the edge runtime. Tolerance: the rate errors
(localisation, intersection) may exceed the paper's figure by two binomial
standard errors of a test set this size (sqrt(p(1-p)/n)); the regression errors
(driveable, goal) by 10 %. With N = 300 frames that is e.g. localisation
≤ 1.1 % + 1.2 points.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from hallnav.training.metrics import PAPER_TABLE1

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "models" / "default.pt"
MAP = ROOT / "deploy" / "maps" / "default.yaml"
N_FRAMES = 300
TEST_SEED = 73313            # pose seed; training used pose seed 0


def bound(task: str, n: int) -> float:
    p = PAPER_TABLE1[task]
    if task in ("hallway", "intersection"):
        return p + 2 * math.sqrt(p * (1 - p) / max(n, 1))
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
                        env={**__import__("os").environ, "HALLNAV_CACHE_DIR": str(tmp / "cache")})
    assert ev.returncode == 0, ev.stderr[-2000:]
    print(ev.stdout)
    return json.loads(out.read_text())


@pytest.mark.parametrize("task", ["hallway", "driveable", "intersection", "goal"])
def test_shipped_model_meets_paper_table1(result, task):
    err, n = result["errors"][task], result["counts"][task]
    assert n > 0.5 * N_FRAMES * (0.3 if task == "intersection" else 1)
    assert err <= bound(task, n), (f"{task}: {100 * err:.2f}% on {n} fresh frames; paper A {100 * PAPER_TABLE1[task]:.1f}%, "
                                   f"bound with tolerance {100 * bound(task, n):.2f}%")
