"""Training on a toy dataset: schedule, masks, checkpoints, resume, augmentation, eval."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest
import torch

from hallnav.training.checkpoint import load_model
from hallnav.training.config import TrainConfig, TrainError, load_config
from hallnav.training.data import AugmentConfig, DatasetError, geometric, mirror, open_dataset, photometric
from hallnav.training.features import CACHE_BATCH
from hallnav.training.train import train

TINY = TrainConfig(seed=0, threads=2, val_fraction=0.25, batch_size=8, head_epochs=2, head_restart_epochs=2,
                   finetune_steps=8, restart_steps=4, train_from_block=15, copies_photo=1, copies_geo=1,
                   checkpoint_every=2, eval_every=4)


def test_masks_follow_null_labels(toy_data):
    d = open_dataset(toy_data)
    rows = [json.loads(line) for line in (toy_data / "labels.jsonl").read_text().splitlines()]
    for task in ("hallway", "driveable", "intersection", "goal"):
        assert d.labels.mask[task].tolist() == [r[task] is not None for r in rows]
        assert 0 < d.labels.mask[task].sum() < len(rows)


def test_incomplete_or_bad_dataset_is_refused(tmp_path, toy_data):
    with pytest.raises(DatasetError, match="no manifest.json"):
        open_dataset(tmp_path)
    bad = tmp_path / "bad"
    bad.mkdir()
    manifest = {"format": "hallnav-dataset", "version": 1, "source": "sim", "count": 1, "map_hash": "0badc0de"}
    (bad / "manifest.json").write_text(json.dumps(manifest))
    rec = {"index": 0, "image": "a.jpg", "hallway": 99, "driveable": None, "intersection": None, "goal": None}
    (bad / "labels.jsonl").write_text(json.dumps(rec) + "\n")
    with pytest.raises(DatasetError, match=r"labels.jsonl:1: field 'hallway' is 99, expected a directed hallway ID"):
        open_dataset(bad)
    rec.update(hallway=None)
    (bad / "labels.jsonl").write_text(json.dumps(rec) + "\n")
    with pytest.raises(DatasetError, match="a.jpg: image missing or unreadable"):
        open_dataset(bad).load_image(0)
    cv2.imwrite(str(bad / "a.jpg"), np.zeros((100, 200, 3), np.uint8))
    with pytest.raises(DatasetError, match="image is 200x100, expected 640x360"):
        open_dataset(bad).load_image(0)


def test_geometric_distortion_moves_the_goal_with_the_image():
    rng = np.random.default_rng(0)
    cfg = AugmentConfig(rotate_deg=8, scale=0.15, shift=0.1, perspective=0.05)
    for _ in range(5):
        img = np.zeros((360, 640, 3), np.uint8)
        goal = np.array([rng.uniform(0.3, 0.7), rng.uniform(0.3, 0.7)], np.float32)
        cv2.circle(img, (int(round(goal[0] * 640)), int(round(goal[1] * 360))), 4, (255, 255, 255), -1)
        out, moved = geometric(img, goal, cfg, rng)
        ys, xs = np.nonzero(out[..., 0] > 128)
        assert abs(xs.mean() - moved[0] * 640) < 1.5 and abs(ys.mean() - moved[1] * 360) < 1.5
        assert np.hypot(*((moved - goal) * [640, 360])) > 1     # it did move


def test_photometric_changes_pixels_not_geometry():
    rng = np.random.default_rng(0)
    img = np.full((360, 640, 3), 100, np.uint8)
    img[:, 320:] = 200
    out = photometric(img, AugmentConfig(), rng)
    assert out.dtype == np.uint8 and out.shape == img.shape
    assert out[:, :300].mean() < out[:, 340:].mean()              # the edge stays where it was
    assert np.abs(out.astype(int) - img).mean() > 1


def test_config_rejects_unknown_keys(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("lr: 0.003\nlearning_rate: 1\n")
    with pytest.raises(TrainError, match="unknown setting 'learning_rate'"):
        load_config(p)
    p.write_text("train_from_block: 40\n")
    with pytest.raises(TrainError, match="train_from_block is 40"):
        load_config(p)


def test_cpu_config_file_loads():
    from pathlib import Path

    cfg = load_config(Path(__file__).resolve().parents[2] / "deploy" / "config" / "train-cpu.yaml")
    assert cfg.lr == 3e-3 and cfg.train_from_block == 15
    fast = load_config(Path(__file__).resolve().parents[2] / "deploy" / "config" / "train-cpu-fast.yaml")
    assert fast.autocast == "auto" and not fast.train_depthwise
    assert (fast.batch_size, fast.finetune_steps) == (16, 13950)
    assert fast.arch == cfg.arch and fast.driveable_from_block == 11 and fast.augment == cfg.augment


def test_the_shipped_model_was_trained_with_the_documented_config():
    from hallnav.training.checkpoint import read_checkpoint
    from tests.conftest import REPO

    documented = load_config(REPO / "deploy" / "config" / "train-cpu-fast.yaml").to_dict()
    shipped = read_checkpoint(REPO / "models" / "default.pt")["meta"]["train_config"]
    # Trained before autocast had "auto", on a CPU with bf16 units, where auto is bf16.
    assert documented["autocast"] == "auto" and shipped["autocast"] == "bf16"
    assert shipped == dict(documented, autocast="bf16")


def test_config_base_is_loaded_first_and_overridden(tmp_path):
    (tmp_path / "base.yaml").write_text("lr: 0.001\nbatch_size: 16\naugment: {brightness: 0.2, offset: 5}\n")
    (tmp_path / "child.yaml").write_text("base: base.yaml\nbatch_size: 8\naugment: {offset: 9}\n")
    cfg = load_config(tmp_path / "child.yaml")
    assert (cfg.lr, cfg.batch_size) == (0.001, 8)
    assert (cfg.augment.brightness, cfg.augment.offset) == (0.2, 9)
    (tmp_path / "loop.yaml").write_text("base: loop.yaml\n")
    with pytest.raises(TrainError, match="includes itself"):
        load_config(tmp_path / "loop.yaml")
    (tmp_path / "bad.yaml").write_text("base: base.yaml\nlearning_rate: 1\n")
    with pytest.raises(TrainError, match="unknown setting 'learning_rate'"):
        load_config(tmp_path / "bad.yaml")


def _history(run):
    return [json.loads(line) for line in (run / "history.jsonl").read_text().splitlines()]


def test_train_round_robin_checkpoint_and_resume(toy_data, tmp_path):
    run = tmp_path / "run"
    # First run stops on its time budget right after the first phase-2 step, like an interruption.
    first = dataclasses.replace(TINY, time_budget_min=0.0)
    train(toy_data, first, run)
    ck = torch.load(run / "last.pt", weights_only=False)
    assert ck["state"]["phase"] == 2 and ck["state"]["step"] == 1
    head_before = ck["model"]["hallway_head.0.weight"].clone()
    frozen_before = ck["model"]["backbone_a._blocks.3._expand_conv.weight"].clone()
    with pytest.raises(TrainError, match="already has a checkpoint"):
        train(toy_data, TINY, run)
    meta = train(toy_data, TINY, run, out=tmp_path / "shipped.pt", resume=True, half=True)
    ck = torch.load(run / "last.pt", weights_only=False)
    assert ck["state"]["step"] == TINY.finetune_steps
    # phase 2 went on from step 1, not from 0
    steps = [e["step"] for e in _history(run) if e.get("phase") == 2 and "val" in e]
    assert steps[-1] == TINY.finetune_steps
    assert not torch.equal(head_before, ck["model"]["hallway_head.0.weight"])
    # frozen stages stay ImageNet
    assert torch.equal(frozen_before, ck["model"]["backbone_a._blocks.3._expand_conv.weight"])
    assert (run / "curve.png").is_file() and cv2.imread(str(run / "curve.png")) is not None
    for key in ("map_hash", "hallway_ids", "input_size", "train_config", "metrics", "model_hash", "created"):
        assert key in meta
    assert meta["map_hash"] == "0badc0de" and meta["input_size"] == [640, 360]
    m = load_model(tmp_path / "shipped.pt", backend="torch", expect_map_hash="0badc0de")
    assert m.meta["precision"] == "fp16"
    with pytest.raises(TrainError, match="another configuration"):
        train(toy_data, dataclasses.replace(TINY, lr=1e-4), run, resume=True)


def test_round_robin_updates_one_head_per_step(toy_data, tmp_path):
    """Phase 2, step k trains task k mod 4 only: the other heads and backbone B stay put."""
    from hallnav.training.data import open_dataset
    from hallnav.training.train import Trainer

    cfg = dataclasses.replace(TINY, finetune_steps=1, head_epochs=1)
    t = Trainer(open_dataset(toy_data), cfg, tmp_path, {"map": "toy", "map_hash": "0badc0de", "hallway_ids": [1]})
    t.build_cache()
    t.state.update(phase=2, step=0)
    before = {k: v.clone() for k, v in t.net.state_dict().items()}
    t.phase2(0.0)                                                # one step: the hallway task
    after = t.net.state_dict()
    changed = {k.split(".")[0] for k in before if not torch.equal(before[k], after[k])}
    assert changed == {"hallway_head", "backbone_a"}



def _goal_step_size(toy_data, tmp_path, optimizers):
    """Median |update| / lr of backbone A's weights in the first goal step of phase 2 (step 3)."""
    from hallnav.training.data import open_dataset
    from hallnav.training.tails import _trainable_params
    from hallnav.training.train import Trainer

    cfg = dataclasses.replace(TINY, finetune_steps=3, head_epochs=1, restart_steps=100, task_optimizers=optimizers)
    t = Trainer(open_dataset(toy_data), cfg, tmp_path, {"map": "toy", "map_hash": "0badc0de", "hallway_ids": [1]})
    t.build_cache()
    t.state.update(phase=2, step=0)
    t.phase2(0.0)                                   # hallway, driveable, intersection
    params = _trainable_params(t.net.backbone_a, t.starts[0])
    before = [p.detach().clone() for p in params]
    opt = t.opts.get("goal") or t.opts["all"]
    lr, wd = opt.param_groups[0]["lr"], cfg.weight_decay
    t.cfg.finetune_steps = 4
    t.phase2(0.0)                                   # the goal step
    moved = torch.cat([((p.detach() - b) + lr * wd * b).abs().flatten() / lr
                       for p, b in zip(params, before) if p.grad is not None])
    moved = moved[moved > 1e-3]
    assert len(moved) > 1000
    return float(moved.median()), t


def test_per_task_optimizers_give_each_task_a_full_adam_step(toy_data, tmp_path):
    """With per_task optimizers the goal task's first phase-2 step moves every backbone-A weight by
    the learning rate, however small its gradients are next to localisation's; with one shared
    optimizer the moments of the earlier hallway and intersection steps shrink it."""
    from hallnav.training.tails import _trainable_params

    per_task, t = _goal_step_size(toy_data, tmp_path / "per_task", "per_task")
    shared, _ = _goal_step_size(toy_data, tmp_path / "shared", "shared")
    assert abs(per_task - 1.0) < 0.05 and shared < 0.8 * per_task, (per_task, shared)
    assert set(t.opts) == {"hallway", "driveable", "intersection", "goal"}
    b_params = {id(p) for p in _trainable_params(t.net.backbone_b, t.starts[1])}
    for task, opt in t.opts.items():
        has_b = any(id(p) in b_params for g in opt.param_groups for p in g["params"])
        assert has_b == (task == "driveable")
    with pytest.raises(TrainError, match="task_optimizers is 'each'"):
        dataclasses.replace(TINY, task_optimizers="each")

_FAULTS = """
import resource, sys, torch
if sys.argv[1] == "kept":
    from hallnav.training.train import _keep_freed_memory
    _keep_freed_memory()
torch.empty(16 << 20).fill_(1.0)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    torch.empty(16 << 20).fill_(1.0)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def test_weighted_round_robin_gives_tasks_extra_turns_and_equal_weights_are_the_paper(toy_data, tmp_path):
    from hallnav.shared.contract import TASKS
    from hallnav.training.data import open_dataset
    from hallnav.training.train import Trainer, task_cycle

    assert task_cycle(list(TASKS), None) == list(TASKS) == task_cycle(list(TASKS), {t: 1 for t in TASKS})
    assert task_cycle(list(TASKS), {"hallway": 2, "driveable": 3, "goal": 3}) == [
        "hallway", "driveable", "intersection", "goal", "hallway", "driveable", "goal", "driveable", "goal"]
    with pytest.raises(TrainError, match=r"task_weights names \['drive'\]"):
        dataclasses.replace(TINY, task_weights={"drive": 2})
    with pytest.raises(TrainError, match="whole number >= 1"):
        dataclasses.replace(TINY, task_weights={"goal": 0})
    with pytest.raises(TrainError, match="whole number >= 1"):      # YAML's yes/true is not a weight
        dataclasses.replace(TINY, task_weights={"goal": True})
    # the steps follow the cycle: steps 0-4 of {driveable: 2} train h, d, i, g, d
    cfg = dataclasses.replace(TINY, finetune_steps=0, head_epochs=1, task_weights={"driveable": 2})
    t = Trainer(open_dataset(toy_data), cfg, tmp_path, {"map": "toy", "map_hash": "0badc0de", "hallway_ids": [1]})
    t.build_cache()
    t.state.update(phase=2, step=0)
    trained = []
    for n in range(1, 6):
        before = {k: v.clone() for k, v in t.net.state_dict().items() if k.split(".")[0].endswith("_head")}
        t.cfg.finetune_steps = n
        t.phase2(0.0)
        after = t.net.state_dict()
        trained.append({k.split("_head")[0] for k in before if not torch.equal(before[k], after[k])})
    assert trained == [{"hallway"}, {"driveable"}, {"intersection"}, {"goal"}, {"driveable"}]


def test_ema_of_the_weights_is_what_a_run_ships(toy_data, tmp_path):
    """With ema_decay the model written is the moving average of the phase-2 weights, step by step;
    last.pt keeps the raw weights (a resume goes on from them) and the history logs both validations."""
    from hallnav.training.data import open_dataset
    from hallnav.training.train import Trainer

    with pytest.raises(TrainError, match="ema_decay is 1.0"):
        dataclasses.replace(TINY, ema_decay=1.0)
    cfg = dataclasses.replace(TINY, finetune_steps=0, head_epochs=1, ema_decay=0.6)
    t = Trainer(open_dataset(toy_data), cfg, tmp_path, {"map": "toy", "map_hash": "0badc0de", "hallway_ids": [1]})
    t.build_cache()
    t.state.update(phase=2, step=0)
    expected = None
    for n in range(1, 6):
        t.cfg.finetune_steps = n
        t.phase2(0.0)
        now = [p.detach().clone() for p in t._trained()]
        expected = now if expected is None else [0.6 * e + 0.4 * w for e, w in zip(expected, now)]
    assert all(torch.allclose(e, a, atol=1e-6) for e, a in zip(expected, t.ema))
    assert any(not torch.equal(e, w) for e, w in zip(t.ema, now))
    t.fit(resume=False)                                      # phase 2 is done: checkpoint, then the average
    assert all(torch.equal(p, e) for p, e in zip(t._trained(), t.ema))
    ck = torch.load(tmp_path / "last.pt", weights_only=False)
    raw = ck["model"]
    assert any(not torch.equal(raw[k], v) for k, v in t.net.state_dict().items())
    logged = [json.loads(line) for line in (tmp_path / "history.jsonl").read_text().splitlines()]
    assert "val_raw" in logged[-2] and "val_ema" in logged[-1]


def test_cpu_training_reuses_freed_memory_instead_of_faulting_it_in_again():
    """Ten 64 MB activations allocated and freed in turn: with _keep_freed_memory the block is
    reused, by default glibc maps and unmaps each and faults all its pages in again (a fresh
    process for each, so the heap starts the same). Kept, 0 or 5 of the 10 blocks fault in (both
    seen on this machine: Python's own small allocations between two blocks can put every other
    block at a fresh address), so the bar is under 6 of 10, on the fewest of three runs."""
    import subprocess
    import sys

    def faults_of(how: str) -> int:
        return int(subprocess.run([sys.executable, "-c", _FAULTS, how], capture_output=True, text=True,
                                  check=True).stdout)

    faults = {how: min(faults_of(how) for _ in range(3)) for how in ("default", "kept")}
    assert faults["kept"] < 0.6 * faults["default"], faults


def test_the_cache_does_not_depend_on_how_many_workers_built_it(toy_data, tmp_path):
    """Caching runs one trunk session per core side by side; each batch draws its augmentation
    from its own generator, so one worker and two give the same cache, row for row."""
    from hallnav.training.data import open_dataset
    from hallnav.training.train import Trainer

    built = []
    for threads in (1, 2):
        cfg = dataclasses.replace(TINY, threads=threads, copies_flip=1)
        t = Trainer(open_dataset(toy_data), cfg, tmp_path / f"w{threads}", {"map": "toy", "map_hash": "0badc0de",
                                                                             "hallway_ids": [1]})
        (tmp_path / f"w{threads}" / "cache").mkdir(parents=True)
        assert t._trunk_runners().qsize() == threads
        t.build_cache()
        built.append(t)
    one, two = built
    assert len(one.cache["train"]) == 3 * len(one.train_idx) > 2 * CACHE_BATCH   # more than one batch per worker
    for key in one.cache:
        assert torch.equal(one.cache[key], two.cache[key]), key
    assert np.array_equal(one.copy_goal, two.copy_goal) and np.array_equal(one.copy_image, two.copy_image)
    geo = one.copy_geo & one.data.labels.mask["goal"][one.copy_image]
    assert geo.any() and not np.allclose(one.copy_goal[geo], one.data.labels.goal[one.copy_image[geo]])
    photo = ~one.copy_geo & ~one.copy_flip                          # augmented, not the frame as it is
    r = int(np.flatnonzero(photo)[0])
    plain = one._trunk_runners().get()(one.data.load_image(int(one.copy_image[r]))[None])[0]
    assert (one.cache["train"][r].float() - plain[0]).abs().max() > 0.05


def test_driveable_backbone_can_be_unfrozen_deeper(toy_data, tmp_path):
    """driveable_from_block trains more of backbone B than of A, from a cache at both depths."""
    from hallnav.training.data import open_dataset
    from hallnav.training.train import Trainer

    cfg = dataclasses.replace(TINY, finetune_steps=2, head_epochs=1, driveable_from_block=13)
    t = Trainer(open_dataset(toy_data), cfg, tmp_path, {"map": "toy", "map_hash": "0badc0de", "hallway_ids": [1]})
    t.build_cache()
    assert t.cache["train"].shape[1:] == (192, 12, 20) and t.cache["train_b"].shape[1:] == (192, 12, 20)
    assert not torch.equal(t.cache["train"], t.cache["train_b"])      # block 15's input vs block 13's
    t.state.update(phase=2, step=0)
    before = {k: v.clone() for k, v in t.net.state_dict().items()}
    t.phase2(0.0)                                                # steps 0 and 1: hallway, driveable
    after = t.net.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert any(k.startswith("backbone_b._blocks.13.") for k in changed)
    assert not any(k.startswith(("backbone_b._blocks.12.", "backbone_a._blocks.13.", "backbone_a._blocks.14."))
                   for k in changed)
    # the features the tails see from the cache are what the whole network computes
    img = t.data.load_image(int(t.val_idx[0]))
    x = torch.from_numpy(img[None]).permute(0, 3, 1, 2).float() / 255
    with torch.inference_mode():
        fa, fb = t.net.forward_features(x)
        ca, cb = t._features(np.array([0]), "val", "a", False), t._features(np.array([0]), "val", "b", False)
    assert torch.allclose(fa, ca, atol=2e-2) and torch.allclose(fb, cb, atol=2e-2)
    with pytest.raises(TrainError, match="both be 0"):
        dataclasses.replace(TINY, train_from_block=0, driveable_from_block=11)


def test_bf16_steps_with_frozen_depthwise_kernels_train_the_rest(toy_data, tmp_path):
    """autocast: bf16 and train_depthwise: false (the CPU config): a phase-2 step moves the tail's
    pointwise convolutions and its head, in fp32, and leaves every depthwise kernel as it was."""
    from hallnav.training.data import open_dataset
    from hallnav.training.train import Trainer

    cfg = dataclasses.replace(TINY, finetune_steps=2, head_epochs=1, driveable_from_block=11,
                              autocast="bf16", train_depthwise=False)
    t = Trainer(open_dataset(toy_data), cfg, tmp_path, {"map": "toy", "map_hash": "0badc0de", "hallway_ids": [1]})
    t.build_cache()
    t.state.update(phase=2, step=0)
    before = {k: v.clone() for k, v in t.net.state_dict().items()}
    t.phase2(0.0)                                                # hallway, driveable
    after = t.net.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert {"backbone_a._blocks.15._project_conv.weight", "backbone_b._blocks.11._expand_conv.weight",
            "backbone_b._blocks.14._project_conv.weight", "hallway_head.0.weight"} <= changed
    depthwise = [k for k in before if "_depthwise_conv" in k]
    assert depthwise and not changed & set(depthwise)
    assert t.net.backbone_b._conv_stem.weight.is_contiguous(memory_format=torch.channels_last)   # NHWC
    with t._autocast():                                          # the tails really run in bf16
        assert t._features(np.array([0]), "train", "b", grad=False).dtype == torch.bfloat16
    weights = [v for v in after.values() if v.is_floating_point()]
    assert all(v.dtype == torch.float32 and torch.isfinite(v).all() for v in weights)
    with pytest.raises(TrainError, match="autocast is 'fp16', expected auto, off or bf16"):
        dataclasses.replace(TINY, autocast="fp16")


def test_autocast_auto_takes_bf16_only_where_the_cpu_has_bf16_units(monkeypatch):
    """auto: bf16 on AMX / AVX512-BF16, fp32 under a cap that removes them (as on an AVX-512F-only
    Xeon); an explicit bf16 there runs but warns with the reason; off is always fp32."""
    from hallnav.shared import cpu
    from hallnav.training.config import resolve_autocast

    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX512_CORE")
    assert resolve_autocast("auto", "cpu") == (False, "fp32 (autocast: auto; this CPU's units: "
                                               f"{cpu.units_text(True)})", False)
    on, why, warn = resolve_autocast("bf16", "cpu")
    assert on and warn and "without bf16 units" in why and "set autocast: auto" in why
    assert resolve_autocast("off", "cpu")[0] is False
    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA")
    assert resolve_autocast("auto", "cpu")[0] == cpu.bf16_units()
    assert resolve_autocast("auto", "cuda", cuda_bf16=True)[:1] == (True,)


def test_a_budget_that_will_cut_phase_2_is_said_before_and_when_it_does():
    """At the measured pace, a schedule that does not fit the budget is a warning with the step it
    will stop at; one that fits says nothing."""
    from hallnav.training.train import _budget_warning

    cfg = dataclasses.replace(TINY, finetune_steps=13950, time_budget_min=60)
    text = _budget_warning(cfg, 50, 1.56, 45 * 60)
    assert text is not None and "13,900 phase-2 steps need 6.0 h" in text and "near step 1,780 of 13,950 (13 %)" in text
    assert _budget_warning(cfg, 50, 0.18, 45 * 60) is None


def test_training_runs_channels_last_and_the_layout_changes_neither_outputs_nor_gradients(tmp_path):
    """The Trainer keeps the network and its tail inputs channels_last (faster convolutions on
    the CPU); a tail step gives the same features and weight gradients as in NCHW, and a saved
    model holds standard-layout tensors."""
    from hallnav.training.model import build_model
    from hallnav.training.tails import _tail
    from hallnav.training.train import save_model

    def tail_step(net, x):
        net.zero_grad(set_to_none=True)
        f = _tail(net.backbone_b, x, 11)
        torch.sigmoid(net.driveable_head(f)).square().mean().backward()
        return f.detach(), {k: p.grad.clone() for k, p in net.named_parameters() if p.grad is not None}

    torch.manual_seed(3)
    net = build_model("hallnet-lite0", pretrained=False).eval()
    x = torch.randn(2, 112, 23, 40)
    f_std, g_std = tail_step(net, x)
    net.to(memory_format=torch.channels_last)                     # as the Trainer does (checked above)
    f_cl, g_cl = tail_step(net, x.contiguous(memory_format=torch.channels_last))
    assert torch.allclose(f_std, f_cl, atol=1e-5)
    assert g_std.keys() == g_cl.keys() and len(g_std) > 20
    assert all(torch.allclose(g_std[k], g_cl[k], rtol=1e-4, atol=1e-6) for k in g_std)
    save_model(net, {"arch": "hallnet-lite0"}, tmp_path / "m.pt")
    state = torch.load(tmp_path / "m.pt", weights_only=False)["state_dict"]
    assert all(v.is_contiguous() for v in state.values())


@pytest.mark.slow
def test_full_finetuning_mode_runs(toy_data, tmp_path):
    """train_from_block 0 is the paper's schedule (no cache, whole backbone unfrozen)."""
    cfg = dataclasses.replace(TINY, train_from_block=0, finetune_steps=4, batch_size=2, head_epochs=1, eval_every=4)
    train(toy_data, cfg, tmp_path / "full")
    ck = torch.load(tmp_path / "full" / "last.pt", weights_only=False)
    assert ck["state"]["step"] == 4
    from hallnav.training.model import build_model

    ref = build_model(pretrained=True).state_dict()
    assert not torch.equal(ref["backbone_a._conv_stem.weight"], ck["model"]["backbone_a._conv_stem.weight"])


def test_eval_reports_the_four_errors(toy_data, tmp_path, capsys):
    from conftest import make_model_file

    from hallnav.cli import main

    model = make_model_file(tmp_path / "m.pt")
    out = tmp_path / "eval.json"
    assert main(["eval", "--model", str(model), "--data", str(toy_data), "--json", str(out), "--record"]) == 0
    text = capsys.readouterr().out
    for name in ("localisation", "driveable", "intersection", "goal", "hallway  1"):
        assert name in text
    res = json.loads(out.read_text())
    assert set(res["errors"]) == {"hallway", "driveable", "intersection", "goal"}
    assert 0 <= res["errors"]["hallway"] <= 1
    from hallnav.training.checkpoint import read_checkpoint

    assert read_checkpoint(model)["meta"]["metrics"]["test"]["errors"] == res["errors"]   # weights hash still valid
    other = make_model_file(tmp_path / "other.pt", map_hash="12345678")
    assert main(["eval", "--model", str(other), "--data", str(toy_data)]) == 2
    assert "trained for map" in capsys.readouterr().err


def test_metrics_match_hand_computed_values():
    from hallnav.training.data import Labels
    from hallnav.training.metrics import task_errors

    n = 4
    probs = np.zeros((n, 64), np.float32)
    probs[[0, 1, 2, 3], [1, 2, 2, 5]] = 1                   # frame 3 wrong, frame 2 unlabelled below
    lab = Labels(hallway=np.array([1, 2, -1, 3]), driveable=np.full((n, 64), 0.5, np.float32),
                 intersection=np.array([1, 0, 1, -1], np.float32), goal=np.full((n, 2), 0.5, np.float32),
                 mask={"hallway": np.array([1, 1, 0, 1], bool), "driveable": np.array([1, 1, 1, 1], bool),
                       "intersection": np.array([1, 1, 1, 0], bool), "goal": np.array([1, 0, 0, 0], bool)})
    drive = np.full((n, 64), 0.52, np.float32)
    inter = np.array([0.9, 0.6, 0.8, 0.0], np.float32)
    goal = np.array([[0.5 + 30 / 640, 0.5 + 40 / 360]] * n, np.float32)
    e = task_errors(probs, drive, inter, goal, lab)
    assert e["hallway"] == pytest.approx(1 / 3)
    assert e["driveable"] == pytest.approx(0.02, abs=1e-6)
    assert e["intersection"] == pytest.approx(1 / 3)
    assert e["goal"] == pytest.approx(50 / 640, rel=1e-4)


def test_mirrored_copies_carry_mirrored_labels_and_never_reach_localisation(toy_data, tmp_path):
    """copies_flip: a cached copy of each frame mirrored left-right, whose driveable columns run the
    other way and whose goal x is 1 - x; drawn by driveable, intersection and goal, never by
    localisation. Full (uncached) mode mirrors half of those tasks' frames the same way."""
    from hallnav.training.data import open_dataset
    from hallnav.training.train import Trainer

    for bad in (-1, True, 0.5):
        with pytest.raises(TrainError, match="copies_flip is"):
            dataclasses.replace(TINY, copies_flip=bad)
    still = AugmentConfig(brightness=0, offset=0, noise_sigma=0)       # photometric = identity
    cfg = dataclasses.replace(TINY, copies_flip=1, augment=still)
    d = open_dataset(toy_data)
    t = Trainer(d, cfg, tmp_path, {"map": "toy", "map_hash": "0badc0de", "hallway_ids": [1]})
    t.build_cache()
    flip, geo = t.copy_flip, t.copy_geo
    assert flip.sum() == geo.sum() == len(t.train_idx) and not (flip & geo).any()
    rows = np.flatnonzero(flip)
    lab = t._labels_for(rows, "train")
    img = t.copy_image[rows]
    assert np.array_equal(lab["driveable"].cpu().numpy(), d.labels.driveable[img][:, ::-1])
    has_goal = d.labels.mask["goal"][img]
    assert np.allclose(lab["goal"].cpu().numpy()[has_goal, 0], 1 - d.labels.goal[img][has_goal, 0])
    assert np.array_equal(lab["goal"].cpu().numpy()[has_goal, 1], d.labels.goal[img][has_goal, 1])
    assert not flip[t._task_rows("hallway")].any()
    for task in ("driveable", "intersection", "goal"):
        assert flip[t._task_rows(task)].any()
    assert not geo[t._task_rows("driveable")].any() and geo[t._task_rows("goal")].any()
    # what is cached for a mirrored copy is the trunk of the mirrored frame (and not of the frame)
    r = rows[0]
    frame = d.load_image(int(t.copy_image[r]))
    trunk = t._trunk_runners().get()
    mirrored = trunk(mirror(frame)[None])[0]
    plain = trunk(frame[None])[0]
    cached = t.cache["train"][r].float()
    assert torch.allclose(cached, mirrored[0], atol=2e-2)
    assert (cached - plain[0]).abs().max() > 0.5
    # full mode: half of a mirrorable task's frames, none of localisation's
    idx = t.train_idx[:16]
    x, goals, flips = t._image_batch(idx, "driveable")
    assert 0 < flips.sum() < len(idx)
    for k, i in enumerate(idx):
        want = d.load_image(int(i))[:, ::-1] if flips[k] else d.load_image(int(i))
        assert np.array_equal((x[k].permute(1, 2, 0) * 255).round().byte().cpu().numpy(), want)
    y = t._labels_for(idx, "full", goals, flips)["driveable"].cpu().numpy()
    assert np.array_equal(y[flips], d.labels.driveable[idx][flips][:, ::-1])
    assert np.array_equal(y[~flips], d.labels.driveable[idx][~flips])
    assert not t._image_batch(idx, "hallway")[2].any()
