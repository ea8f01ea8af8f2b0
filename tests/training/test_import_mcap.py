"""``hallnav dataset import-mcap``: a 60-s sim recording becomes a dataset ``hallnav dataset check`` accepts."""

from __future__ import annotations

import subprocess
import sys

import pytest

from hallnav.shared.dataset_check import check_dataset
from tests.conftest import REPO
from tests.edge.test_mcap_record import record_sim_run


def hallnav(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hallnav.cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=120)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return record_sim_run(tmp_path_factory.mktemp("rec") / "run.mcap")


def test_import_gives_a_dataset_that_check_accepts(recording, tmp_path):
    out = tmp_path / "ds"
    done = hallnav("dataset", "import-mcap", str(recording["path"]), "-o", str(out))
    assert done.returncode == 0, done.stderr
    assert f"imported {recording['frames']} frames" in done.stdout
    check = hallnav("dataset", "check", str(out))
    assert check.returncode == 0, check.stderr
    s = check_dataset(out, map_=recording["map"])   # made for the map it was recorded on
    assert s.count == recording["frames"]
    assert s.manifest["source"] == "recorded" and s.manifest["robot"] == "r1"
    assert s.manifest["map_hash"] == recording["map"].hash


def test_labels_are_the_recorded_predictions(recording, tmp_path):
    from hallnav.shared.dataset_reader import read_dataset
    from hallnav.training.mcap_import import import_mcap

    out, n = import_mcap(recording["path"], tmp_path / "ds")
    ds = read_dataset(out)
    preds = recording["outbox"].predictions
    assert n == len(ds) == len(preds)
    for rec, p in zip(ds.records, preds):
        assert rec["prediction"]["seq"] == p.seq and rec["meta"]["t_capture_ns"] == p.t_capture_ns
        raw = None if p.hallway_filtered is not None else rec["hallway"]
        assert rec["hallway"] in (p.hallway_filtered, raw) and raw in (None, p.hallway)
        assert rec["driveable"] == pytest.approx(p.driveable_fractions(), abs=0.003)
        assert rec["goal"] == pytest.approx(list(p.goal), abs=1e-4)
        assert set(rec["command"]) == {"v", "w"} and set(rec["pose"]) == {"x", "y", "theta"}
    assert sum(r["hallway"] is not None for r in ds.records) > 0.8 * n
    assert ds.load_image(0).shape == (360, 640, 3)


def test_bad_files_get_one_line_naming_them(recording, tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_text("hello")
    done = hallnav("dataset", "import-mcap", str(junk), "-o", str(tmp_path / "a"))
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [f"hallnav dataset: {junk}: not an MCAP file "
                                                "(expected the MCAP magic bytes at its start)"]
    cut = tmp_path / "cut.mcap"
    data = recording["path"].read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    done = hallnav("dataset", "import-mcap", str(cut), "-o", str(tmp_path / "b"))
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and str(cut) in lines[0] and "truncated" in lines[0]
    assert not (tmp_path / "b").exists()
    done = hallnav("dataset", "import-mcap", str(cut), "-o", str(tmp_path / "b"), "--partial")
    assert done.returncode == 0, done.stderr
    assert hallnav("dataset", "check", str(tmp_path / "b")).returncode == 0
    missing = hallnav("dataset", "import-mcap", str(tmp_path / "none.mcap"), "-o", str(tmp_path / "c"))
    assert missing.returncode == 2 and "none.mcap: no such file" in missing.stderr
