"""Paper A's Table 1 test errors, computed from network outputs and dense labels.

- localisation: share of labelled frames whose argmax hallway is wrong;
- driveable: mean absolute boundary error, as a share of image height;
- intersection: share of labelled frames misclassified at p = 0.5;
- goal: mean distance to the labelled point, as a share of image width.
"""

from __future__ import annotations

import numpy as np

from hallnav.shared.contract import INPUT_SIZE

# Paper A, Table 1 (fractions, not percent) — the figures to beat.
PAPER_TABLE1 = {"hallway": 0.011, "driveable": 0.008, "intersection": 0.010, "goal": 0.021}
TASK_NAMES = {"hallway": "localisation", "driveable": "driveable", "intersection": "intersection",
              "goal": "goal"}


def task_errors(probs: np.ndarray, drive: np.ndarray, inter: np.ndarray, goal: np.ndarray,
                labels) -> dict[str, float | None]:
    """The four errors (fractions); None for a task without labelled frames."""
    w, h = INPUT_SIZE
    out: dict[str, float | None] = {}
    m = labels.mask["hallway"]
    out["hallway"] = float(np.mean(probs[m].argmax(1) != labels.hallway[m])) if m.any() else None
    m = labels.mask["driveable"]
    out["driveable"] = float(np.mean(np.abs(drive[m] - labels.driveable[m]))) if m.any() else None
    m = labels.mask["intersection"]
    out["intersection"] = (float(np.mean((inter[m] > 0.5) != (labels.intersection[m] > 0.5)))
                           if m.any() else None)
    m = labels.mask["goal"]
    if m.any():
        d = (goal[m] - labels.goal[m]) * np.array([w, h], np.float32)
        out["goal"] = float(np.mean(np.hypot(d[:, 0], d[:, 1])) / w)
    else:
        out["goal"] = None
    return out


def counts(labels) -> dict[str, int]:
    return {t: int(m.sum()) for t, m in labels.mask.items()}


def hallway_confusion(probs: np.ndarray, labels) -> list[dict]:
    """Per true hallway: frames, errors, and the IDs it is mistaken for (most common first)."""
    m = labels.mask["hallway"]
    pred = probs[m].argmax(1)
    true = labels.hallway[m]
    rows = []
    for hid in sorted(set(true.tolist())):
        sel = true == hid
        wrong = pred[sel][pred[sel] != hid]
        ids, n = np.unique(wrong, return_counts=True)
        order = np.argsort(-n)
        rows.append({"hallway": int(hid), "frames": int(sel.sum()), "errors": int(len(wrong)),
                     "confused_with": {int(ids[i]): int(n[i]) for i in order}})
    return rows


def format_errors(errors: dict[str, float | None], n: dict[str, int] | None = None) -> str:
    """A Table-1-style block: task, frames, error, paper A's figure."""
    lines = [f"{'task':<14}{'frames':>8}{'error':>10}{'paper A':>10}"]
    for task, err in errors.items():
        e = "-" if err is None else f"{100 * err:.2f}%"
        frames = "" if n is None else str(n.get(task, 0))
        mark = "" if err is None else ("  ok" if err <= PAPER_TABLE1[task] else "  ABOVE")
        lines.append(f"{TASK_NAMES[task]:<14}{frames:>8}{e:>10}{100 * PAPER_TABLE1[task]:>9.1f}%{mark}")
    return "\n".join(lines)
