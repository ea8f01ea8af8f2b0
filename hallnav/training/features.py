"""Where the Trainer's features and labels come from: the frozen-trunk cache, or augmented frames.

In cached mode (``train_from_block`` > 0, the CPU configuration) ``build_cache``
runs the frozen trunk once over every training copy (``copies_photo`` brightness
and noise, ``copies_geo`` plus geometric distortion, ``copies_flip`` mirrored)
and every validation frame, and keeps the tail inputs on disk in ``run/cache``
(at both depths when the backbones start at different blocks); a step then runs
only the tails on cache rows. In full mode (``train_from_block: 0``) a step
loads and augments its frames. ``FeatureSource`` is that half of ``Trainer``:
it uses the trainer's ``data``, ``cfg``, ``run``, ``net``, ``device``, ``rng``,
``starts`` and its train/val split.
"""

from __future__ import annotations

import dataclasses
import json
import queue
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import torch

from hallnav.shared import atomic
from hallnav.shared.contract import INPUT_SIZE
from hallnav.shared.progress import Progress
from hallnav.training.data import geometric, mirror, photometric
from hallnav.training.tails import _set_modes, _tail, _TrunkWrapper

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


def _atomic_npy(path: Path, arr: np.ndarray) -> None:
    with atomic.target(path, ".npy") as tmp:   # np.save keeps a name that ends in .npy as it is
        np.save(tmp, arr)


class FeatureSource:
    """Features and labels of training rows, from the cache (cached mode) or from frames (full mode)."""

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
        atomic.write_text(meta_path, json.dumps({"key": self._cache_key()}))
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
            import onnx

            from hallnav.training.export import fold_pads

            trunk = onnx.load(str(path))
            fold_pads(trunk)                      # plain convolutions: no Pad and layout reorders to run
            onnx.save(trunk, str(path))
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
