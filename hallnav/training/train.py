"""Train paper A's network on a hallnav dataset (paper A §4.3).

Usage:
    hallnav train --data data/train --config deploy/config/train-cpu.yaml --run runs/cpu --out models/default.pt
    hallnav train --data data/train --config deploy/config/train-cpu.yaml --run runs/cpu --resume

Schedule, as in the paper: (1) the heads are trained with both backbones frozen;
(2) the backbones are unfrozen and the heads are trained round-robin — each
step picks the next task, updates that head and its backbone only, the others
stay frozen. AdamW, lr 3e-3, cosine decay with warm restarts; ``task_optimizers:
per_task`` gives each task its own AdamW state in phase 2 (see ``Trainer._make_opt``). Augmentation:
brightness/noise for every task; geometric distortion for localisation and goal
(the goal label moves with the image). Beyond the paper, ``copies_flip`` adds
left-right mirrored copies for the tasks whose labels mirror with the image
(``MIRRORED``: driveable, intersection, goal). A frame unlabelled for a task
(null) is simply never drawn for that task's steps.

``train_from_block`` selects how much of each backbone is unfrozen in phase 2;
``driveable_from_block`` overrides it for backbone B (the driveable task's own).
0 is the paper (everything; use it on a GPU). The CPU configuration unfreezes
only the tail of each backbone (backbone A from block 15 of 16, backbone B from
block 11, i.e. the last two stages): the frozen early stages are identical
ImageNet layers in both backbones, so their output is computed once per image
and per augmented copy and cached (``run/cache``; at both depths when they
differ), and training only runs the unfrozen tails. Two optional settings
(``deploy/config/train-cpu-fast.yaml``) make a CPU step about twice as fast:
the tails run in bfloat16 (``autocast: bf16``, on the CPU's AMX units) and
their depthwise kernels keep their ImageNet values (``train_depthwise:
false``); the network runs its strided depthwise layers in fp32 and hands
its pooled gradient back channels_last (``model.SameConv2d``,
``model.spatial_mean``), and caching runs one single-threaded ONNX Runtime
session per core. That is an honest approximation of the paper's full
fine-tuning, made to fit 2 CPU cores in under an hour (58 min here).

The run folder holds ``last.pt`` (everything needed to resume: weights,
optimiser, scheduler, step, random state; written atomically every
``checkpoint_every`` steps), the feature cache, ``history.jsonl``,
``curve.png`` and the final ``model.pt``.

Two optional phase-2 settings spend a CPU budget where it counts: ``task_weights``
gives some tasks more turns of the round-robin (``task_cycle``), and ``ema_decay``
ships an exponential moving average of the weights instead of the last step's
(both validations are logged).

The configuration is config.py's, the trunk/tail split tails.py's, the feature
cache and the batches features.py's; this module is the schedule and the run.
"""

from __future__ import annotations

import json
import math
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from hallnav.shared import atomic, cpu
from hallnav.shared.contract import INPUT_SIZE, TASKS
from hallnav.shared.modelfile import FORMAT as MODEL_FORMAT
from hallnav.shared.progress import Progress
from hallnav.training.checkpoint import weights_hash
from hallnav.training.config import TrainConfig, TrainError, resolve_autocast
from hallnav.training.data import Dataset, open_dataset
from hallnav.training.features import FeatureSource
from hallnav.training.metrics import counts, format_errors, task_errors
from hallnav.training.model import HallNet, build_model, count_parameters
from hallnav.training.tails import _freeze_depthwise, _set_modes, _trainable_params

# ---------------------------------------------------------------- files

def atomic_torch_save(obj, path: Path) -> None:
    with atomic.target(path) as tmp:
        torch.save(obj, tmp)


def save_model(net: HallNet, meta: dict, path: str | Path, half: bool = False) -> dict:
    """Write a hallnav model file (weights + metadata) atomically; returns the metadata."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: (v.half() if half and v.is_floating_point() else v).detach().cpu()
             .clone(memory_format=torch.contiguous_format)
             for k, v in net.state_dict().items()}   # (standard layout: training runs channels_last)
    meta = dict(meta, model_hash=weights_hash(state), precision="fp16" if half else "fp32")
    atomic_torch_save({"format": MODEL_FORMAT, "version": 1, "arch": meta["arch"],
                       "state_dict": state, "meta": meta}, path)
    return meta


# ---------------------------------------------------------------- the schedule and the losses

def task_cycle(order: list[str], weights: dict | None) -> list[str]:
    """One cycle of phase 2's round-robin: every task in ``order`` once, then those with
    weight 2 or more again, and so on. Equal weights give ``order`` itself (the paper's
    round-robin); ``{"driveable": 2}`` gives hallway, driveable, intersection, goal, driveable."""
    weights = weights or {}
    turns = max([weights.get(t, 1) for t in order], default=1)
    return [t for r in range(turns) for t in order if weights.get(t, 1) > r]


def task_loss(task: str, net: HallNet, fa: torch.Tensor | None, fb: torch.Tensor | None,
              y: dict[str, torch.Tensor]) -> torch.Tensor:
    if task == "hallway":
        return F.cross_entropy(net.hallway_head(fa), y["hallway"])
    if task == "driveable":
        return F.l1_loss(torch.sigmoid(net.driveable_head(fb)), y["driveable"])
    if task == "intersection":
        return F.binary_cross_entropy_with_logits(net.intersection_head(fa).squeeze(1), y["intersection"])
    return F.l1_loss(net.goal_head(fa), y["goal"])


def _outputs(net: HallNet, fa: torch.Tensor, fb: torch.Tensor) -> tuple[np.ndarray, ...]:
    o = net.forward_head(fa, fb)
    return (torch.softmax(o.hallway_logits, 1).cpu().numpy(), torch.sigmoid(o.driveable_logits).cpu().numpy(),
            torch.sigmoid(o.intersection_logit).cpu().numpy(), o.goal.cpu().numpy())


def _budget_warning(cfg: TrainConfig, step: int, s_per_step: float, left_s: float) -> str | None:
    """A warning where phase 2 will not finish within ``time_budget_min`` at the measured pace."""
    need = (cfg.finetune_steps - step) * s_per_step
    if need <= left_s:
        return None
    reach = min(cfg.finetune_steps, step + int(max(left_s, 0) / s_per_step))
    return (f"warning: at {s_per_step:.2f} s a step, the remaining {cfg.finetune_steps - step:,} phase-2 steps need "
            f"{need / 3600:.1f} h; time_budget_min {cfg.time_budget_min:g} stops near step {reach:,} of "
            f"{cfg.finetune_steps:,} ({100 * reach / cfg.finetune_steps:.0f} %). Fewer finetune_steps, a longer "
            "budget or faster precision (autocast: auto) would finish the schedule.")


# ---------------------------------------------------------------- the trainer

def _keep_freed_memory() -> None:
    """Let glibc keep freed large blocks for reuse instead of handing them back to the kernel.

    A CPU training step allocates and frees activations of 10-80 MB (batch 32
    at 640x360); glibc serves those with mmap and munmap, so every step faults
    all of them in again page by page. Measured in a phase-2 run on this
    2-core machine: ~340,000 page faults/s and half the CPU time in the kernel.
    With mmap off and the heap kept, freed blocks are reused. No effect (and
    no error) where the C library is not glibc.
    """
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-4, 0)            # M_MMAP_MAX: never mmap a block, take it from the heap
        libc.mallopt(-1, 1 << 30)      # M_TRIM_THRESHOLD: keep up to 1 GB of free heap
    except (OSError, AttributeError):
        pass


class Trainer(FeatureSource):
    """One training run: paper A's two phases on one dataset, checkpointed in ``run``."""

    def __init__(self, data: Dataset, cfg: TrainConfig, run: Path, map_info: dict):
        self.data, self.cfg, self.run, self.map_info = data, cfg, run, map_info
        self.device = torch.device("cuda" if cfg.device in ("auto", "cuda") and torch.cuda.is_available() else "cpu")
        if cfg.device == "cuda" and self.device.type != "cuda":
            raise TrainError("device: cuda requested but no CUDA device is available")
        torch.set_num_threads(cfg.threads)
        if self.device.type == "cpu":
            _keep_freed_memory()
        rng = np.random.default_rng(cfg.seed)
        order = rng.permutation(len(data))
        n_val = int(round(cfg.val_fraction * len(data)))
        self.val_idx, self.train_idx = np.sort(order[:n_val]), np.sort(order[n_val:])
        torch.manual_seed(cfg.seed)
        # channels_last: oneDNN's convolutions (and bfloat16 on AMX) want NHWC; with NCHW every
        # layer of a training step reorders its tensors. Measured side by side on this 2-core
        # machine, a driveable step (backbone B's tail, batch 16, bf16) took 0.50-0.58 s instead
        # of 0.67-0.79 s. The arithmetic is the same (features and gradients agree to rounding).
        self.net = build_model(cfg.arch, pretrained=True).to(self.device, memory_format=torch.channels_last)
        if not cfg.train_depthwise:
            _freeze_depthwise(self.net)
        self.rng = np.random.default_rng(cfg.seed + 1)
        self.history_path = run / "history.jsonl"
        self.state = {"phase": 1, "step": 0, "epoch": 0, "elapsed_s": 0.0}
        self.opts: dict[str, torch.optim.Optimizer] = {}
        self.scheds: dict = {}
        self.starts = (cfg.train_from_block, cfg.start_b)     # first unfrozen block of A, B
        self.ema: list[torch.Tensor] | None = None           # phase 2's weight average (cfg.ema_decay)
        cuda_bf16 = self.device.type == "cuda" and torch.cuda.is_bf16_supported()
        self.bf16, why, warn = resolve_autocast(cfg.autocast, self.device.type, cuda_bf16)
        print(f"{'warning: ' if warn else ''}phase 2 precision: {why}", file=sys.stderr)

    def _autocast(self):
        """Phase 2's backbone passes in bfloat16 where ``autocast`` resolved to it
        (``resolve_autocast``): weights, heads, losses and optimizer stay fp32. On a CPU with
        AMX or AVX-512 BF16 a step of backbone A's tail takes 0.17 s instead of 0.37 s at batch
        32, backbone B's 0.9 s instead of 1.3 s (depthwise kernels frozen in both); without
        bf16 units it is slower than fp32. Validation and the edge run fp32."""
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16)

    # -- validation ---------------------------------------------------------------

    def validate(self) -> dict:
        if len(self.val_idx) == 0:
            return {}
        fa, fb = self.pooled_all("val")
        with torch.inference_mode():
            outs = _outputs(self.net, fa, fb)
        return task_errors(*outs, self.data.labels.subset(self.val_idx))

    # -- phases -------------------------------------------------------------------

    def phase1(self) -> None:
        """Heads only, backbones frozen: train on the frozen pooled features of every copy."""
        cfg = self.cfg
        if self.cfg.cached:
            fa = fb = self.cache["train_pooled"].to(self.device)
        else:
            fa, fb = self.pooled_all("train")
        rows_all = np.arange(len(fa))
        params = [p for h in self.net.heads().values() for p in h.parameters()]
        opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
        sched = torch.optim.lr_scheduler.CosineAnnealingWarmRestarts(opt, T_0=cfg.head_restart_epochs)
        lab_rows = {t: self._task_rows(t) if cfg.cached else np.flatnonzero(self.data.labels.mask[t][self.train_idx])
                    for t in TASKS}
        for h in self.net.heads().values():
            h.train()
        steps_per_epoch = max(1, math.ceil(len(rows_all) / cfg.batch_size))
        with Progress(cfg.head_epochs * steps_per_epoch, "phase 1: heads, frozen backbones") as bar:
            for epoch in range(cfg.head_epochs):
                for it in range(steps_per_epoch):
                    opt.zero_grad(set_to_none=True)
                    total = 0.0
                    losses = {}
                    for task in TASKS:
                        rows = lab_rows[task]
                        if len(rows) == 0:
                            continue
                        pick = rows[self.rng.integers(0, len(rows), min(cfg.batch_size, len(rows)))]
                        y = self._labels_for(pick if cfg.cached else self.train_idx[pick], "train")
                        loss = task_loss(task, self.net, fa[pick], fb[pick], y)
                        losses[task] = float(loss.detach())
                        total = total + loss
                    total.backward()
                    opt.step()
                    sched.step(epoch + (it + 1) / steps_per_epoch)
                    bar.update(1, " ".join(f"{t[:4]}={v:.3f}" for t, v in losses.items()))
                self._log({"phase": 1, "epoch": epoch + 1, "loss": losses})
        self.state.update(phase=2, step=0)
        self._log({"phase": 1, "val": self.validate()})
        self.checkpoint()

    def _make_opt(self) -> None:
        """Phase 2's AdamW (and cosine schedule): one for all tasks, or with ``task_optimizers:
        per_task`` one per task over that task's head and backbone tail.

        Backbone A is shared by three tasks whose gradients differ by more than an
        order of magnitude (measured at phase-2 step 600: localisation ~5, goal
        ~0.2 on A's tail). With one optimizer, Adam's second moments are those of
        the largest, so a goal step moved backbone A ~25x less than a localisation
        step, and validation goal stayed at 9.3 % for the first 2,100 steps. With
        each task's own moments every turn of the round-robin is a full step
        (validation goal 7.3 % instead of 8.6 % after 600 steps)."""
        cfg = self.cfg
        a, b = self.net.backbone_a, self.net.backbone_b
        groups = {t: (t,) for t in TASKS} if cfg.task_optimizers == "per_task" else {"all": TASKS}
        self.opts, self.scheds = {}, {}
        for name, tasks in groups.items():
            bb = ((_trainable_params(a, self.starts[0]) if set(tasks) - {"driveable"} else [])
                  + (_trainable_params(b, self.starts[1]) if "driveable" in tasks else []))
            heads = [p for t in tasks for p in self.net.heads()[t].parameters()]
            opt = torch.optim.AdamW([{"params": bb, "lr": cfg.lr * cfg.backbone_lr_scale},
                                     {"params": heads, "lr": cfg.lr}], weight_decay=cfg.weight_decay)
            self.opts[name] = opt
            self.scheds[name] = torch.optim.lr_scheduler.CosineAnnealingWarmRestarts(opt, T_0=cfg.restart_steps,
                                                                                     T_mult=2)

    def _trained(self) -> list[torch.nn.Parameter]:
        """Every parameter some phase-2 optimizer updates, in a fixed order."""
        return [p for opt in self.opts.values() for g in opt.param_groups for p in g["params"]]

    def _update_ema(self) -> None:
        """ema <- decay * ema + (1 - decay) * weights, over the phase-2 parameters only
        (the frozen ones never change, so their average is themselves)."""
        with torch.no_grad():
            params = [p.detach() for p in self._trained()]
            if self.ema is None:
                self.ema = [p.clone() for p in params]
            else:
                torch._foreach_lerp_(self.ema, params, 1 - self.cfg.ema_decay)

    def use_ema(self) -> None:
        """Put the averaged weights into the network (after the last checkpoint)."""
        with torch.no_grad():
            for p, e in zip(self._trained(), self.ema):
                p.copy_(e)

    def phase2(self, t_start: float) -> None:
        """Backbones unfrozen; one task per step in turn (its head + its backbone)."""
        cfg = self.cfg
        if not self.opts:
            self._make_opt()
        rows = {t: self._task_rows(t) for t in TASKS}
        order = task_cycle([t for t in TASKS if len(rows[t])], cfg.task_weights)
        if not order:
            raise TrainError(f"{self.data.root}: no labelled frames for any task")
        budget = None if cfg.time_budget_min is None else cfg.time_budget_min * 60
        recent: dict[str, list[float]] = {t: [] for t in order}
        bar = Progress(cfg.finetune_steps, "phase 2: round-robin fine-tuning", done=self.state["step"])
        first_step, first_t, projected = self.state["step"], time.monotonic(), False
        self.state.pop("stopped_early", None)       # a resumed run goes on from where a budget stopped it
        while self.state["step"] < cfg.finetune_steps:
            step = self.state["step"]
            task = order[step % len(order)]
            _set_modes(self.net, self.starts, train=True, freeze_bn=cfg.freeze_bn)
            pool = rows[task]
            pick = pool[self.rng.integers(0, len(pool), min(cfg.batch_size, len(pool)))]
            opt = self.opts.get(task) or self.opts["all"]
            opt.zero_grad(set_to_none=True)
            which = "b" if task == "driveable" else "a"
            if cfg.cached:
                with self._autocast():
                    f = self._features(pick, "train", which, grad=True)
                y = self._labels_for(pick, "train")
            else:
                x, goals, flips = self._image_batch(pick, task)
                bb = self.net.backbone_b if which == "b" else self.net.backbone_a
                with self._autocast():
                    f = bb.forward_features(x)
                y = self._labels_for(pick, "full", goals, flips)
            f = f.float()
            loss = task_loss(task, self.net, f if which == "a" else None, f if which == "b" else None, y)
            loss.backward()
            opt.step()
            if cfg.ema_decay is not None:
                self._update_ema()
            for sched in self.scheds.values():
                sched.step(step + 1)
            self.state["step"] = step + 1
            recent[task] = (recent[task] + [float(loss.detach())])[-20:]
            bar.update(1, " ".join(f"{t[:4]}={np.mean(v):.3f}" for t, v in recent.items() if v))
            if (step + 1) % 20 == 0:
                self._log({"phase": 2, "step": step + 1, "lr": next(iter(self.scheds.values())).get_last_lr()[-1],
                           "loss": {t: float(np.mean(v)) for t, v in recent.items() if v}})
            if (step + 1) % cfg.eval_every == 0 or step + 1 == cfg.finetune_steps:
                self._log({"phase": 2, "step": step + 1, "val": self.validate()})
            if (step + 1) % cfg.checkpoint_every == 0:
                self.checkpoint(t_start)
            if budget is not None and not projected and step + 1 - first_step == 50:
                projected = True
                warning = _budget_warning(cfg, step + 1, (time.monotonic() - first_t) / 50,
                                          budget - self.state["elapsed_s"] - (time.monotonic() - t_start))
                if warning:
                    bar.stream.write(f"\n{warning}\n")
            if budget is not None and self.state["elapsed_s"] + time.monotonic() - t_start > budget:
                self.state["stopped_early"] = {"reason": "time budget", "step": step + 1, "of": cfg.finetune_steps}
                share = 100 * (step + 1) / cfg.finetune_steps
                bar.stream.write(f"\nwarning: time budget of {cfg.time_budget_min:g} min reached at phase-2 step "
                                 f"{step + 1:,} of {cfg.finetune_steps:,} ({share:.0f} %); the model ships from "
                                 "there (its metadata says stopped_early)\n")
                self._log({"phase": 2, "step": step + 1, "stopped": "time budget",
                           "val": self.validate()})
                break
        bar.close()

    # -- bookkeeping --------------------------------------------------------------

    def _log(self, entry: dict) -> None:
        entry = dict(entry, t=round(time.time(), 1))
        with self.history_path.open("a") as f:
            f.write(json.dumps(entry) + "\n")

    def checkpoint(self, t_start: float | None = None) -> None:
        state = dict(self.state)
        if t_start is not None:
            state["elapsed_s"] = self.state["elapsed_s"] + time.monotonic() - t_start
        atomic_torch_save({"config": self.cfg.to_dict(), "state": state, "model": self.net.state_dict(),
                           "opt": {t: o.state_dict() for t, o in self.opts.items()} or None,
                           "sched": {t: o.state_dict() for t, o in self.scheds.items()} or None,
                           "ema": self.ema, "rng": self.rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                           "split": {"val": self.val_idx.tolist()}}, self.run / "last.pt")

    def resume(self) -> None:
        path = self.run / "last.pt"
        try:
            ck = torch.load(path, map_location=self.device, weights_only=False)
        except FileNotFoundError:
            raise TrainError(f"{path}: nothing to resume (no checkpoint in this run folder)") from None
        except Exception as exc:
            raise TrainError(f"{path}: unreadable checkpoint ({type(exc).__name__}); start a new run") from None
        # The time budget only says when to stop, so a resumed run may change it.
        same = {k: v for k, v in ck["config"].items() if k != "time_budget_min"}
        if same != {k: v for k, v in self.cfg.to_dict().items() if k != "time_budget_min"}:
            raise TrainError(f"{path}: run was started with another configuration; use a new --run folder")
        if ck["split"]["val"] != self.val_idx.tolist():
            raise TrainError(f"{path}: run was started on another dataset; use a new --run folder")
        self.net.load_state_dict(ck["model"])
        self.state = ck["state"]
        if ck["opt"] is not None:
            self._make_opt()
            if not isinstance(ck["opt"], dict):  # same config (checked above), so the same optimizer names
                raise TrainError(f"{path}: optimizer state from an older hallnav; start a new --run")
            for name, opt in self.opts.items():
                opt.load_state_dict(ck["opt"][name])
                self.scheds[name].load_state_dict(ck["sched"][name])
        self.ema = ck.get("ema")
        self.rng.bit_generator.state = ck["rng"]
        torch.set_rng_state(ck["torch_rng"])

    def fit(self, resume: bool) -> dict:
        t0 = time.monotonic()
        if resume:
            self.resume()
        if self.cfg.cached:
            self.build_cache()
        if self.state["phase"] == 1:
            self.phase1()
        if self.cfg.finetune_steps:
            self.phase2(t0)
        self.state["elapsed_s"] += time.monotonic() - t0
        self.checkpoint()
        if self.ema is None:
            return self.validate()
        self._log({"phase": 2, "step": self.state["step"], "val_raw": self.validate()})
        self.use_ema()
        metrics = self.validate()
        self._log({"phase": 2, "step": self.state["step"], "val_ema": metrics})
        return metrics

    def metadata(self, metrics: dict) -> dict:
        w, h = INPUT_SIZE
        m = self.data.manifest
        return {"arch": self.cfg.arch, "map": self.map_info["map"], "map_hash": self.map_info["map_hash"],
                "hallway_ids": self.map_info["hallway_ids"], "input_size": [w, h],
                "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                "train_config": self.cfg.to_dict(),
                "dataset": {"path": str(self.data.root), "seed": m.get("seed"), "count": len(self.data),
                            "train": len(self.train_idx), "val": len(self.val_idx)},
                "metrics": {"val": metrics, "val_counts": counts(self.data.labels.subset(self.val_idx))},
                "train_seconds": round(self.state["elapsed_s"], 1), "device": self.device.type,
                "phase2_precision": "bf16" if self.bf16 else "fp32", "cpu": cpu.describe(),
                "stopped_early": self.state.get("stopped_early"),
                "torch": str(torch.__version__)}


def map_info_for(data: Dataset, map_path: str | Path | None) -> dict:
    """Map name, hash and directed-ID table for the checkpoint; the map must match the dataset."""
    manifest = data.manifest
    if map_path is not None:
        from hallnav.shared.mapfile import load_map

        m = load_map(map_path)
        if data.map_hash and data.map_hash != m.hash:
            raise TrainError(f"{data.root}: dataset was made for map hash {data.map_hash}, "
                             f"but {map_path} has hash {m.hash}")
        return {"map": m.name, "map_hash": m.hash, "hallway_ids": sorted(m.directed)}
    if not manifest.get("map_hash"):
        raise TrainError(f"{data.root}: manifest has no map_hash; pass --map FILE")
    ids = sorted(set(data.labels.hallway[data.labels.mask["hallway"]].tolist()))
    return {"map": manifest.get("map"), "map_hash": manifest["map_hash"], "hallway_ids": ids}


def train(data_dir: str | Path, cfg: TrainConfig, run: str | Path, out: str | Path | None = None,
          resume: bool = False, map_path: str | Path | None = None, half: bool = False) -> dict:
    """Run (or resume) a training run; writes run/model.pt and, if given, ``out``. Returns the metadata."""
    data = open_dataset(data_dir)
    map_info = map_info_for(data, map_path)
    run = Path(run)
    if not resume and (run / "last.pt").exists():
        raise TrainError(f"{run}: run folder already has a checkpoint; pass --resume or choose a new --run")
    run.mkdir(parents=True, exist_ok=True)
    trainer = Trainer(data, cfg, run, map_info)
    print(f"{cfg.arch}: {count_parameters(trainer.net):,} parameters (paper A: 7.42 M) on {trainer.device.type}",
          file=sys.stderr)
    metrics = trainer.fit(resume)
    meta = trainer.metadata(metrics)
    meta = save_model(trainer.net, meta, run / "model.pt")
    if out is not None:
        meta = save_model(trainer.net, meta, out, half=half)
    from hallnav.training.curve import plot_history

    plot_history(trainer.history_path, run / "curve.png")
    print(format_errors(metrics, meta["metrics"]["val_counts"]))
    return meta
