"""Active learning: rank frames by how much differently seeded models disagree."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import make_model_file

from hallnav.shared.modelfile import ModelError
from hallnav.training.select import disagreement, score

from toydata import write_toy_dataset


def test_the_frame_the_models_disagree_on_ranks_first():
    n = 5
    base = (np.full((n, 64), 1 / 64), np.full((n, 64), 0.5), np.full(n, 0.5), np.full((n, 2), 0.5))
    outputs = []
    for m in range(4):
        o = [a.copy() for a in base]
        o[0][3] = 0
        o[0][3, m + 1] = 1                   # frame 3: each model names another hallway
        o[3][1] += 0.001 * m                 # frame 1: a tiny goal disagreement
        outputs.append(tuple(o))
    per_task = disagreement(outputs)
    assert per_task["hallway"].argmax() == 3 and per_task["goal"].argmax() == 1
    s = score(per_task)
    assert s.argmax() == 3 and s[1] > s[0]


def test_select_command_picks_k_unlabelled_frames(tmp_path, capsys):
    from hallnav.cli import main

    pool = write_toy_dataset(tmp_path / "pool", n=12, seed=5)
    rows = [json.loads(line) for line in (pool / "labels.jsonl").read_text().splitlines()]
    for r in rows[:8]:                                           # 8 of 12 frames are unlabelled
        r.update(hallway=None, driveable=None, intersection=None, goal=None)
    (pool / "labels.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    models = [str(make_model_file(tmp_path / f"m{s}.pt", seed=s)) for s in range(4)]
    out = tmp_path / "sel.json"
    assert main(["dataset", "select", "--models", *models, "--data", str(pool), "--k", "3", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["candidates"] == 8 and len(res["selected"]) == 3
    assert all(s["index"] < 8 for s in res["selected"])
    scores = [s["score"] for s in res["selected"]]
    assert scores == sorted(scores, reverse=True) and scores[0] > 0
    with pytest.raises(ModelError, match="must differ"):
        from hallnav.training.select import select

        select([models[0], models[0]], pool, 3)
