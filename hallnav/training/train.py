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
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import queue
import sys
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
import yaml

from hallnav.shared.modelfile import FORMAT as MODEL_FORMAT
from hallnav.training.checkpoint import weights_hash
from hallnav.training.data import AugmentConfig, Dataset, geometric, mirror, open_dataset, photometric
from hallnav.training.metrics import counts, format_errors, task_errors
from hallnav.shared.contract import INPUT_SIZE, TASKS
from hallnav.training.model import HallNet, build_model, count_parameters
from hallnav.shared.progress import Progress

NUM_BLOCKS = 16
# Tasks whose labels survive a left-right mirror (copies_flip): driveable's 64 columns run the other
# way, the goal's x becomes 1 - x, an intersection stays one. Not localisation: a mirrored hallway
# (doors and signs on the other side) is not the hallway it was taken in.
MIRRORED = ("driveable", "intersection", "goal")
CACHE_BATCH = 8                     # frames per trunk call while caching


def mirror_goal(goal: np.ndarray, flips: np.ndarray) -> np.ndarray:
    """Goal labels (N, 2; x, y as shares of width and height) with the ``flips`` rows mirrored."""
    out = goal.copy()
    out[flips, 0] = 1 - out[flips, 0]
    return out


class TrainError(ValueError):
    """A training configuration or run folder that cannot be used; one line."""


@dataclass
class TrainConfig:
    """Everything that decides a training run; stored in the checkpoint."""

    arch: str = "hallnet-lite0"
    seed: int = 0
    device: str = "auto"                 # auto | cpu | cuda
    threads: int = 2
    val_fraction: float = 0.1
    batch_size: int = 32
    lr: float = 3e-3                     # paper A
    weight_decay: float = 0.01
    backbone_lr_scale: float = 1.0       # 1.0 = one lr for all, as in the paper
    freeze_bn: bool = True               # unfrozen BatchNorms keep running stats (see _set_modes)
    head_epochs: int = 30                # phase 1, on frozen features
    head_restart_epochs: int = 10        # cosine restart period of phase 1
    finetune_steps: int = 1200           # phase 2, round-robin steps (one task each)
    restart_steps: int = 400             # phase 2 first cosine period; doubles (T_mult=2)
    train_from_block: int = 0            # 0 = whole backbone unfrozen (paper); 15 = CPU config
    driveable_from_block: int | None = None  # backbone B's own depth; None = train_from_block
    copies_photo: int = 1                # cached brightness/noise copies per image
    copies_geo: int = 1                  # cached copies with geometric distortion too
    copies_flip: int = 0                 # cached mirrored copies (driveable, intersection, goal; see MIRRORED)
    workers: int = 0                     # DataLoader workers in full (uncached) mode
    checkpoint_every: int = 100
    eval_every: int = 200
    time_budget_min: float | None = None  # stop phase 2 early past this wall time
    task_optimizers: str = "shared"      # phase 2: one AdamW for all tasks, or per_task (see _make_opt)
    autocast: str = "off"                # phase 2's backbone passes in fp32 (off) or bf16 (see _autocast)
    train_depthwise: bool = True         # False: depthwise kernels keep their ImageNet values (see _freeze_depthwise)
    task_weights: dict | None = None     # phase 2: turns per round-robin cycle per task (see task_cycle); None = 1 each
    ema_decay: float | None = None       # phase 2: keep an exponential moving average of the weights and ship it
    augment: AugmentConfig = field(default_factory=AugmentConfig)

    def __post_init__(self):
        if isinstance(self.augment, dict):
            self.augment = AugmentConfig(**self.augment)
        for name in ("train_from_block", "driveable_from_block"):
            value = getattr(self, name)
            if value is not None and not 0 <= value <= NUM_BLOCKS:
                raise TrainError(f"{name} is {value}, expected 0..{NUM_BLOCKS}")
        if (self.train_from_block == 0) != (self.start_b == 0):
            raise TrainError("train_from_block and driveable_from_block must both be 0 (full fine-tuning) "
                             "or both be > 0 (cached tails)")
        if self.task_optimizers not in ("shared", "per_task"):
            raise TrainError(f"task_optimizers is {self.task_optimizers!r}, expected shared or per_task")
        if self.autocast not in ("off", "bf16"):
            raise TrainError(f"autocast is {self.autocast!r}, expected off or bf16")
        if self.device not in ("auto", "cpu", "cuda"):
            raise TrainError(f"device is {self.device!r}, expected auto, cpu or cuda")
        for name in ("batch_size", "finetune_steps", "restart_steps", "threads", "head_restart_epochs"):
            if getattr(self, name) < 1 and not (name == "finetune_steps" and getattr(self, name) == 0):
                raise TrainError(f"{name} is {getattr(self, name)}, expected a positive number")
        if not 0 <= self.val_fraction < 1:
            raise TrainError(f"val_fraction is {self.val_fraction}, expected 0 <= f < 1")
        for name in ("copies_photo", "copies_geo", "copies_flip"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise TrainError(f"{name} is {value!r}, expected a whole number >= 0")
        if self.copies_photo + self.copies_geo + self.copies_flip < 1:
            raise TrainError("copies_photo + copies_geo + copies_flip must be at least 1")
        if self.task_weights is not None:
            unknown = set(self.task_weights) - set(TASKS)
            if unknown:
                raise TrainError(f"task_weights names {sorted(unknown)}, expected some of {list(TASKS)}")
            bad = {t: w for t, w in self.task_weights.items() if isinstance(w, bool) or not (isinstance(w, int) and w >= 1)}
            if bad:
                raise TrainError(f"task_weights {bad}: each weight must be a whole number >= 1")
        if self.ema_decay is not None and not 0 < self.ema_decay < 1:
            raise TrainError(f"ema_decay is {self.ema_decay}, expected 0 < decay < 1 (e.g. 0.999)")

    @property
    def start_b(self) -> int:
        """First unfrozen block of backbone B (driveable)."""
        return self.train_from_block if self.driveable_from_block is None else self.driveable_from_block

    @property
    def cached(self) -> bool:
        return self.train_from_block > 0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _read_settings(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    """A config file's settings; ``base: FILE`` (relative to it) first loads that file's,
    which this one's then override (``augment`` key by key)."""
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except OSError as exc:
        raise TrainError(f"{path}: cannot read config ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise TrainError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise TrainError(f"{path}: expected a mapping of training settings")
    base = data.pop("base", None)
    if base is None:
        return data
    base_path = (path.parent / str(base)).resolve()
    if base_path in seen + (path.resolve(),):
        raise TrainError(f"{path}: base {base!r} includes itself")
    merged = _read_settings(base_path, seen + (path.resolve(),))
    augment = {**(merged.get("augment") or {}), **(data.get("augment") or {})}
    merged.update(data)
    if augment:
        merged["augment"] = augment
    return merged


def load_config(path: str | Path | None) -> TrainConfig:
    """YAML → TrainConfig; an unknown key is an error naming it."""
    if path is None:
        return TrainConfig()
    path = Path(path)
    data = _read_settings(path)
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    for key in data:
        if key not in known:
            raise TrainError(f"{path}: unknown setting {key!r} (known: {', '.join(sorted(known))})")
    aug = data.get("augment")
    if aug is not None:
        aknown = {f.name for f in dataclasses.fields(AugmentConfig)}
        for key in aug:
            if key not in aknown:
                raise TrainError(f"{path}: unknown setting augment.{key} (known: {', '.join(sorted(aknown))})")
    try:
        return TrainConfig(**data)
    except TypeError as exc:
        raise TrainError(f"{path}: {exc}") from None


# ---------------------------------------------------------------- files

def atomic_torch_save(obj, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.partial")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def save_model(net: HallNet, meta: dict, path: str | Path, half: bool = False) -> dict:
    """Write a hallnav model file (weights + metadata) atomically; returns the metadata."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: (v.half() if half and v.is_floating_point() else v).detach().cpu().clone(memory_format=torch.contiguous_format)
             for k, v in net.state_dict().items()}   # (standard layout: training runs channels_last)
    meta = dict(meta, model_hash=weights_hash(state), precision="fp16" if half else "fp32")
    atomic_torch_save({"format": MODEL_FORMAT, "version": 1, "arch": meta["arch"],
                       "state_dict": state, "meta": meta}, path)
    return meta


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(text)
    os.replace(tmp, path)


# ---------------------------------------------------------------- network pieces

def _tail(backbone, x: torch.Tensor, start: int) -> torch.Tensor:
    """Blocks ``start``.. plus head conv → pooled features (the trainable part)."""
    return backbone.head_features(backbone.run_blocks(x, start))


def _trunk(backbone, images: torch.Tensor, stop: int) -> torch.Tensor:
    return backbone.run_blocks(backbone.stem(images), 0, stop)


class _TrunkWrapper(torch.nn.Module):
    """The frozen early stages, uint8 NHWC in (what the feature cache stores).

    While both backbones are still the ImageNet network (phase 1), their pooled
    features are identical too, so one pass yields phase 1's inputs for both, and
    the inputs of both tails (blocks ``stop_a`` and ``stop_b``)."""

    def __init__(self, backbone, stop_a: int, stop_b: int):
        super().__init__()
        self.backbone, self.stop_a, self.stop_b = backbone, stop_a, stop_b

    def forward(self, rgb: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """→ (block stop_a input, block stop_b input, pooled features of the whole backbone)."""
        lo, hi = sorted((self.stop_a, self.stop_b))
        x_lo = _trunk(self.backbone, rgb.permute(0, 3, 1, 2).float() / 255.0, lo)
        x_hi = self.backbone.run_blocks(x_lo, lo, hi)
        pooled = _tail(self.backbone, x_hi, hi)
        return (x_hi, x_lo, pooled) if self.stop_a >= self.stop_b else (x_lo, x_hi, pooled)


def _unfrozen_modules(backbone, start: int) -> list[torch.nn.Module]:
    """The layers phase 2 trains: blocks ``start``.., the head convolution, and the stem when 0."""
    mods = list(backbone._blocks[start:]) + [backbone._conv_head, backbone._bn1]
    if start == 0:
        mods += [backbone._conv_stem, backbone._bn0]
    return mods


def _trainable_params(backbone, start: int) -> list[torch.nn.Parameter]:
    return [p for m in _unfrozen_modules(backbone, start) for p in m.parameters() if p.requires_grad]


def _freeze_depthwise(net: HallNet) -> None:
    """Keep every depthwise kernel at its ImageNet value (``train_depthwise: false``).

    On the CPU the weight gradient of a depthwise convolution is the slowest
    operation of a phase-2 step: measured on this 2-core machine, 142 ms for one
    5x5 layer of backbone B's tail at batch 32, three times its forward pass,
    for kernels that hold 4 % of the tail's weights. Frozen, autograd skips it;
    the pointwise convolutions, BatchNorm scales and heads still learn.
    """
    for m in net.modules():
        if isinstance(m, torch.nn.Conv2d) and m.groups > 1 and m.groups == m.in_channels:
            m.weight.requires_grad_(False)


def task_cycle(order: list[str], weights: dict | None) -> list[str]:
    """One cycle of phase 2's round-robin: every task in ``order`` once, then those with
    weight 2 or more again, and so on. Equal weights give ``order`` itself (the paper's
    round-robin); ``{"driveable": 2}`` gives hallway, driveable, intersection, goal, driveable."""
    weights = weights or {}
    turns = max([weights.get(t, 1) for t in order], default=1)
    return [t for r in range(turns) for t in order if weights.get(t, 1) > r]


def _set_modes(net: HallNet, starts: tuple[int, int], train: bool, freeze_bn: bool = True) -> None:
    """Frozen layers always run in eval mode. With ``freeze_bn`` the unfrozen layers'
    BatchNorms also keep their running statistics (their scale and shift still
    learn): switching them to batch statistics at the start of phase 2 would
    shift every feature the phase-1 heads were fitted to."""
    net.eval()
    if not train:
        return
    for bb, start in zip((net.backbone_a, net.backbone_b), starts):
        for m in _unfrozen_modules(bb, start):
            m.train()
            if freeze_bn:
                for sub in m.modules():
                    if isinstance(sub, torch.nn.BatchNorm2d):
                        sub.eval()
    for head in net.heads().values():
        head.train()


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


class Trainer:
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

    # -- features for the cached (CPU) mode and for phase 1 --------------------------

    def _cache_key(self) -> dict:
        c = self.cfg
        return {"dataset": str(self.data.root.resolve()), "count": len(self.data),
                "seed": self.data.manifest.get("seed"), "map_hash": self.data.map_hash,
                "train_from_block": c.train_from_block, "start_b": c.start_b, "copies_photo": c.copies_photo,
                "copies_geo": c.copies_geo, "copies_flip": c.copies_flip, "augment": dataclasses.asdict(c.augment),
                "split_seed": c.seed, "val_fraction": c.val_fraction}

    def build_cache(self) -> None:
        """Frozen-trunk outputs of every training copy and every val frame (once, on disk)."""
        cache = self.run / "cache"
        meta_path = cache / "cache.json"
        names = ["train", "val", "train_pooled", "val_pooled"] + (["train_b", "val_b"] if self._split_depth else [])
        if meta_path.is_file() and json.loads(meta_path.read_text()).get("key") == self._cache_key():
            self.cache = {k: torch.from_numpy(np.load(cache / f"{k}.npy")) for k in names}
            self._alias_b()
            self.copy_image = np.load(cache / "copy_image.npy")
            self.copy_geo = np.load(cache / "copy_geo.npy")
            self.copy_flip = np.load(cache / "copy_flip.npy")
            self.copy_goal = np.load(cache / "copy_goal.npy")
            return
        cache.mkdir(parents=True, exist_ok=True)
        c = self.cfg
        kinds = ["photo"] * c.copies_photo + ["geo"] * c.copies_geo + ["flip"] * c.copies_flip
        jobs = [(int(i), kind) for i in self.train_idx for kind in kinds]
        self.copy_image = np.array([i for i, _ in jobs], np.int64)
        self.copy_geo = np.array([k == "geo" for _, k in jobs], bool)
        self.copy_flip = np.array([k == "flip" for _, k in jobs], bool)
        self.copy_goal = mirror_goal(self.data.labels.goal[self.copy_image], self.copy_flip)
        out: dict[str, list] = {k: [] for k in names}
        batches = [(name, s, items[s:s + CACHE_BATCH])
                   for name, items in (("train", jobs), ("val", [(int(i), None) for i in self.val_idx]))
                   for s in range(0, len(items), CACHE_BATCH)]
        runners = self._trunk_runners()

        def run(b: int) -> tuple:
            """Batch ``b``: load, augment (its own generator, so the result does not depend on
            which worker ran it or when), then the trunk on a free runner."""
            name, start, items = batches[b]
            rng = np.random.default_rng([c.seed, b])
            imgs, goals = [], {}
            for k, (i, kind) in enumerate(items):
                img = self.data.load_image(i)
                if kind == "flip":
                    img = mirror(img)
                elif kind == "geo":
                    has_goal = self.data.labels.mask["goal"][i]
                    img, g = geometric(img, self.data.labels.goal[i] if has_goal else None, c.augment, rng)
                    if g is not None:
                        goals[start + k] = g
                if kind is not None:
                    img = photometric(img, c.augment, rng)
                imgs.append(img)
            trunk = runners.get()
            try:
                return name, goals, trunk(np.stack(imgs))
            finally:
                runners.put(trunk)

        total = len(jobs) + len(self.val_idx)
        with Progress(total, "caching frozen features") as bar, torch.inference_mode(), \
                ThreadPoolExecutor(runners.qsize()) as pool:
            for name, goals, (t_a, t_b, pooled) in pool.map(run, range(len(batches))):
                for row, g in goals.items():
                    self.copy_goal[row] = g
                out[name].append(t_a.half())
                if self._split_depth:
                    out[f"{name}_b"].append(t_b.half())
                out[f"{name}_pooled"].append(pooled.float())
                bar.update(len(t_a))
        self.cache = {k: torch.cat(v) if v else torch.zeros(0) for k, v in out.items()}
        for k, v in self.cache.items():
            _atomic_npy(cache / f"{k}.npy", v.numpy())
        _atomic_npy(cache / "copy_image.npy", self.copy_image)
        _atomic_npy(cache / "copy_geo.npy", self.copy_geo)
        _atomic_npy(cache / "copy_flip.npy", self.copy_flip)
        _atomic_npy(cache / "copy_goal.npy", self.copy_goal)
        _atomic_write_text(meta_path, json.dumps({"key": self._cache_key()}))
        self._alias_b()

    @property
    def _split_depth(self) -> bool:
        """Do the two backbones start training at different blocks (two cached depths)?"""
        return self.starts[0] != self.starts[1]

    def _alias_b(self) -> None:
        if not self._split_depth:
            self.cache["train_b"], self.cache["val_b"] = self.cache["train"], self.cache["val"]

    def _trunk_runners(self) -> queue.Queue:
        """uint8 NHWC batch → (tail input of A, tail input of B, pooled features), as a pool of
        runners, one per worker. On CPU the frozen trunk runs in ONNX Runtime (about 10x faster
        than eager torch here), one single-threaded session per core: two such sessions side by
        side cached 11 % more frames per second than one with two threads (47 against 53 ms a
        frame on this 2-core machine), and each overlaps its own image loading and augmentation.
        On CUDA (or without ONNX Runtime) one runner in torch."""
        runners: queue.Queue = queue.Queue()
        bb = self.net.backbone_a.eval()
        wrapper = _TrunkWrapper(bb, *self.starts)
        ort = None
        if self.device.type == "cpu":
            try:
                import onnxruntime as ort
            except ImportError:
                pass
        if ort is not None:
            path = self.run / "cache" / "trunk.onnx"
            w, h = INPUT_SIZE
            with torch.no_grad(), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                torch.onnx.export(wrapper, (torch.zeros(1, h, w, 3, dtype=torch.uint8),),
                                  str(path), input_names=["rgb"], output_names=["trunk_a", "trunk_b", "pooled"],
                                  dynamic_axes={k: {0: "n"} for k in ("rgb", "trunk_a", "trunk_b", "pooled")},
                                  opset_version=17,
                                  dynamo=False)
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = 1
            for _ in range(max(1, self.cfg.threads)):
                session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
                runners.put(lambda batch, s=session: tuple(torch.from_numpy(o) for o in s.run(None, {"rgb": batch})))
            return runners

        def run(batch: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
            with torch.inference_mode():
                return tuple(o.float().cpu() for o in wrapper(torch.from_numpy(batch).to(self.device)))

        runners.put(run)
        return runners

    def _autocast(self):
        """Phase 2's backbone passes in bfloat16 (``autocast: bf16``): weights, heads, losses and
        optimizer stay fp32. On a CPU with AMX or AVX-512 BF16 (this machine) a step of
        backbone A's tail takes 0.17 s instead of 0.37 s at batch 32, backbone B's 0.9 s
        instead of 1.3 s (depthwise kernels frozen in both). A CPU without bf16 units gains
        nothing from it, so time a few steps before turning it on there. Validation and the
        edge run fp32."""
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.cfg.autocast == "bf16")

    def _image_batch(self, idx: np.ndarray, task: str | None) -> tuple[torch.Tensor, np.ndarray, np.ndarray]:
        """Full (uncached) mode: load and augment frames; returns images, their goal labels and
        which were mirrored (with ``copies_flip``, half of a mirrorable task's frames)."""
        flips = np.zeros(len(idx), bool)
        if task in MIRRORED and self.cfg.copies_flip:
            flips = self.rng.random(len(idx)) < 0.5
        imgs, goals = [], mirror_goal(self.data.labels.goal[idx], flips)
        for k, i in enumerate(idx):
            img = self.data.load_image(int(i))
            if flips[k]:
                img = mirror(img)
            if task is not None:
                if task in ("hallway", "goal"):
                    img, g = geometric(img, goals[k] if self.data.labels.mask["goal"][i] else None,
                                       self.cfg.augment, self.rng)
                    if g is not None:
                        goals[k] = g
                img = photometric(img, self.cfg.augment, self.rng)
            imgs.append(img)
        x = torch.from_numpy(np.stack(imgs)).to(self.device).permute(0, 3, 1, 2).float() / 255
        return x, goals, flips

    def _features(self, rows: np.ndarray, split: str, which: str, grad: bool) -> torch.Tensor:
        """Pooled features of backbone ``which`` ('a'/'b') for cache rows (cached mode)."""
        bb = self.net.backbone_a if which == "a" else self.net.backbone_b
        key = split if which == "a" else f"{split}_b"
        x = self.cache[key][torch.from_numpy(rows)].to(self.device, torch.float32, memory_format=torch.channels_last)
        with torch.set_grad_enabled(grad):
            return _tail(bb, x, self.starts[0 if which == "a" else 1])

    def pooled_all(self, split: str) -> tuple[torch.Tensor, torch.Tensor]:
        """Frozen pooled features of a whole split, batched, no grad (phase 1 and validation)."""
        _set_modes(self.net, self.starts, train=False)
        fa, fb = [], []
        n = len(self.cache[split]) if self.cfg.cached else len(self.train_idx if split == "train" else self.val_idx)
        with torch.inference_mode():
            for s in range(0, n, 32):
                rows = np.arange(s, min(s + 32, n))
                if self.cfg.cached:
                    fa.append(self._features(rows, split, "a", False))
                    fb.append(self._features(rows, split, "b", False))
                else:
                    idx = (self.train_idx if split == "train" else self.val_idx)[rows]
                    x, _, _ = self._image_batch(idx, None)
                    a, b = self.net.forward_features(x)
                    fa.append(a)
                    fb.append(b)
        if not fa:
            return torch.zeros(0, 1280), torch.zeros(0, 1280)
        return torch.cat(fa), torch.cat(fb)

    def _labels_for(self, rows: np.ndarray, split: str, goals: np.ndarray | None = None,
                    flips: np.ndarray | None = None) -> dict:
        lab = self.data.labels
        if split == "train" and self.cfg.cached:
            img, goal, flips = self.copy_image[rows], self.copy_goal[rows], self.copy_flip[rows]
        else:
            img = rows
            goal = lab.goal[rows] if goals is None else goals
        drive = lab.driveable[img]
        if flips is not None and flips.any():
            drive = np.where(flips[:, None], drive[:, ::-1], drive)   # a mirrored frame's columns run the other way
        return {"hallway": torch.from_numpy(lab.hallway[img]).to(self.device),
                "driveable": torch.from_numpy(np.ascontiguousarray(drive)).to(self.device),
                "intersection": torch.from_numpy(lab.intersection[img]).to(self.device),
                "goal": torch.from_numpy(goal).to(self.device)}

    def _task_rows(self, task: str) -> np.ndarray:
        """Rows a task may draw: labelled for it; distorted copies only for hallway/goal, mirrored
        ones only for MIRRORED."""
        lab = self.data.labels
        if self.cfg.cached:
            ok = lab.mask[task][self.copy_image]
            if task in ("driveable", "intersection") and (~self.copy_geo).any():
                ok &= ~self.copy_geo
            if task not in MIRRORED:
                ok &= ~self.copy_flip
            return np.flatnonzero(ok)
        return self.train_idx[lab.mask[task][self.train_idx]]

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
            if budget is not None and self.state["elapsed_s"] + time.monotonic() - t_start > budget:
                bar.stream.write(f"\ntime budget of {cfg.time_budget_min} min reached at step {step + 1}\n")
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
                "torch": str(torch.__version__)}


def _atomic_npy(path: Path, arr: np.ndarray) -> None:
    tmp = path.with_name(f".{path.name}.partial.npy")
    np.save(tmp, arr)
    os.replace(tmp, path)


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
