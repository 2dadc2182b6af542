"""The end-to-end ObjectNav DD-PPO baseline's trainer config: bad keys are named errors."""

import pytest

from beyond.config import ConfigError, load_config
from beyond.rl.train_ddppo import DDPPOTrainConfig


def test_behaviour_cloning_is_refused_with_a_reason(capsys, tmp_path):
    from beyond.cli import DEFAULT_DDPPO_CONFIG, main

    with pytest.raises(ConfigError, match="train.bc_frames must be 0 for train-ddppo, got 1000.*no DAgger teacher"):
        load_config(DDPPOTrainConfig, DEFAULT_DDPPO_CONFIG, ["train.bc_frames=1000"])
    assert load_config(DDPPOTrainConfig, DEFAULT_DDPPO_CONFIG).bc_frames == 0
    # the command line says so before any work (no run directory is made)
    code = main(["train-ddppo", "--out", str(tmp_path / "run"), "--set", "train.bc_frames=1000", "--quiet"])
    assert code == 2 and "bc_frames must be 0" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_the_trainer_refuses_behaviour_cloning_without_a_teacher(tmp_path):
    from types import SimpleNamespace

    from beyond.rl.trainer import train

    task = SimpleNamespace(name="objectnav", oracle_actions=None)
    config = SimpleNamespace(bc_frames=10)
    with pytest.raises(ValueError, match="no teacher for behaviour cloning"):
        train(task, config, tmp_path / "run")
    assert not (tmp_path / "run").exists()
