"""hallnav bench train-step: both tails timed in both precisions, and the choice printed."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_train_step_bench_times_both_tails_and_says_what_auto_chooses(tmp_path):
    config = tmp_path / "tiny.yaml"
    config.write_text(f"base: {ROOT / 'deploy/config/train-cpu-fast.yaml'}\nbatch_size: 2\nthreads: 1\n")
    out = subprocess.run([sys.executable, "-m", "hallnav.cli", "bench", "train-step", "--config", str(config),
                          "--runs", "1", "--json", str(tmp_path / "step.json")],
                         capture_output=True, text=True, timeout=600, check=True).stdout
    assert out.startswith("cpu: ") and "batch 2, 1 threads" in out
    assert "backbone A" in out and "backbone B" in out and "autocast: auto chooses " in out
    import json

    res = json.loads((tmp_path / "step.json").read_text())
    assert set(res["s"]) == {"a fp32", "a bf16", "b fp32", "b bf16"} and all(0 < v < 60 for v in res["s"].values())


def test_a_whole_network_config_is_refused_with_the_reason(tmp_path):
    config = tmp_path / "gpu.yaml"
    config.write_text("train_from_block: 0\ndriveable_from_block: 0\n")
    run = subprocess.run([sys.executable, "-m", "hallnav.cli", "bench", "train-step", "--config", str(config)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 2 and "trains the whole network (a GPU config)" in run.stderr
