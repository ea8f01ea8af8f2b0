"""Training config files: every key and value checked at load, a bad one is one line naming it."""

from __future__ import annotations

import pytest

from hallnav.shared.config import ConfigError
from hallnav.training.config import TrainError, load_config


def _error(path) -> str:
    with pytest.raises(TrainError) as err:
        load_config(path)
    message = str(err.value)
    assert "\n" not in message and message.startswith(f"{path}: ")
    assert isinstance(err.value, ConfigError)             # what every hallnav config loader raises
    return message


def test_a_bad_key_is_one_line_naming_it(tmp_path):
    p = tmp_path / "train-cpu.yaml"
    p.write_text("lr: 0.003\nlearning_rat: 0.1\n")
    assert "'learning_rat'" in _error(p)
    p.write_text("augment: {brightness: 0.2, brightnes: 0.3}\n")
    assert "augment.brightnes" in _error(p)


@pytest.mark.parametrize("text,expected", [
    ("lr: fast\n", "train.lr: expected a number, got 'fast'"),
    ("batch_size: 16.5\n", "train.batch_size: expected an integer, got 16.5"),
    ("freeze_bn: maybe\n", "train.freeze_bn: expected true or false, got 'maybe'"),
    ("driveable_from_block: all\n", "train.driveable_from_block: expected an integer, got 'all'"),
    ("augment: {noise_sigma: loud}\n", "train.augment.noise_sigma: expected a number, got 'loud'"),
    ("augment: 3\n", "train.augment: expected a mapping, got 3"),
    ("train_from_block: 40\n", "train_from_block is 40, expected 0..16"),
])
def test_a_bad_value_is_one_line_naming_its_key(tmp_path, text, expected):
    p = tmp_path / "train-cpu.yaml"
    p.write_text(text)
    assert _error(p) == f"{p}: {expected}"


def test_a_bad_value_in_a_base_file_is_named_too(tmp_path):
    (tmp_path / "base.yaml").write_text("lr: fast\n")
    (tmp_path / "child.yaml").write_text("base: base.yaml\nbatch_size: 8\n")
    assert _error(tmp_path / "child.yaml").endswith("train.lr: expected a number, got 'fast'")


def test_the_train_command_reports_a_bad_config_as_one_line(tmp_path, capsys):
    from hallnav.cli import main

    p = tmp_path / "bad.yaml"
    p.write_text("lr: fast\n")
    assert main(["train", "--data", str(tmp_path / "none"), "--config", str(p), "--run", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"hallnav train: {p}: train.lr: expected a number, got 'fast'"
    assert not (tmp_path / "run").exists()
