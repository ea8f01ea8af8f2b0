"""Training configuration: ``TrainConfig`` (everything that decides a run) and its YAML loader.

A training config file (deploy/config/train-cpu.yaml) is a flat mapping of
``TrainConfig``'s fields, with ``augment:`` a nested ``AugmentConfig`` and an
optional ``base: FILE`` whose settings it overrides. ``load_config`` builds it
with the project's typed builder (``hallnav.shared.config.build``), so every key
and value is checked once, at load: a bad one is one ``TrainError`` (a
``ConfigError``) line naming it, ``train-cpu.yaml: train.lr: expected a number,
got 'fast'``. The config is stored in every checkpoint and model file
(``TrainConfig.to_dict``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from hallnav.shared.config import ConfigError, build
from hallnav.shared.contract import TASKS
from hallnav.training.data import AugmentConfig

NUM_BLOCKS = 16


class TrainError(ConfigError):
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
    autocast: str = "auto"               # phase 2's backbone passes: bf16 where the CPU/GPU has bf16 units (auto)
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
        if self.autocast not in ("auto", "off", "bf16"):
            raise TrainError(f"autocast is {self.autocast!r}, expected auto, off or bf16")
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
            bad = {t: w for t, w in self.task_weights.items()
                   if isinstance(w, bool) or not (isinstance(w, int) and w >= 1)}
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


def resolve_autocast(setting: str, device_type: str, cuda_bf16: bool = False) -> tuple[bool, str, bool]:
    """(run phase 2 in bf16, why, a warning) for ``autocast`` on this machine.

    ``auto`` takes bf16 where it pays: a GPU with bf16, a CPU with AMX or
    AVX512-BF16 (``hallnav.shared.cpu``). Elsewhere bf16 is emulated through
    fp32 and slower than fp32 itself: measured on a 2-core AVX-512F Xeon, a
    ``train-cpu-fast.yaml`` step took 1.56 s in bf16 and 0.59 s in fp32. An
    explicit ``bf16`` there runs, with a warning naming the reason.
    """
    from hallnav.shared import cpu

    if device_type == "cuda":
        has, units = cuda_bf16, "this GPU " + ("has bf16" if cuda_bf16 else "has no bf16")
    else:
        has, units = cpu.bf16_units(), f"this CPU's units: {cpu.units_text(True)}"
    if setting == "off":
        return False, f"fp32 (autocast: off; {units})", False
    if setting == "auto":
        return has, f"{'bf16' if has else 'fp32'} (autocast: auto; {units})", False
    if has:
        return True, f"bf16 (autocast: bf16; {units})", False
    return True, (f"bf16 on hardware without bf16 units (autocast: bf16; {units}): emulated, slower than "
                  "fp32 (2.6x a step on an AVX-512F CPU); set autocast: auto"), True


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
    """YAML → TrainConfig. An unknown setting is refused by name; the values are then typed and
    checked by ``hallnav.shared.config.build``, so a bad one is one ``TrainError`` line naming its
    key (``train-cpu.yaml: train.lr: expected a number, got 'fast'``)."""
    if path is None:
        return TrainConfig()
    path = Path(path)
    data = _read_settings(path)
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    for key in data:
        if key not in known:
            raise TrainError(f"{path}: unknown setting {key!r} (known: {', '.join(sorted(known))})")
    aug = data.get("augment")
    if isinstance(aug, dict):
        aknown = {f.name for f in dataclasses.fields(AugmentConfig)}
        for key in aug:
            if key not in aknown:
                raise TrainError(f"{path}: unknown setting augment.{key} (known: {', '.join(sorted(aknown))})")
    try:
        return build(TrainConfig, data, "train")
    except ConfigError as exc:
        raise TrainError(f"{path}: {exc}") from None
