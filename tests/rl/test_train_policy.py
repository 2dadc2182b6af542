"""The global policy's PPO trainer at a tiny size: exact resume (the envs replay their episodes'
decisions), the simulator steps counted beside the decisions, and the weights loaded strictly."""

import json

import pytest

from beyond.policies.global_policy import GlobalPolicyConfig
from beyond.policies.global_policy_weights import load_global_policy
from beyond.rl.train_policy import PolicyTrainConfig, train_policy
from beyond.rl.trainer import objectnav_datasets_for as datasets_for

from tests.rl.resume_check import check_exact_resume

NET = GlobalPolicyConfig(conv_widths=(8, 8, 8), features=16, target_embedding=4, hidden_size=16)
TINY = PolicyTrainConfig(total_frames=2 * 3 * 4, bc_frames=2 * 3, num_envs=2, rollout_steps=3, width=64, height=48,
                         train_scenes=2, episodes_per_scene=2, val_scenes=1, val_episodes=1, eval_every=4,
                         checkpoint_every=100, decision_interval=4, local_planner="greedy", net=NET)


@pytest.fixture(scope="module")
def datasets():
    return datasets_for(TINY)


def test_train_kill_resume_gives_the_uninterrupted_parameters(tmp_path, datasets, one_torch_thread):
    straight, rest = check_exact_resume(train_policy, TINY, tmp_path, datasets, stop_after=2, updates=4)
    assert straight["sim_steps"] > straight["frames"]  # a decision spans several simulator steps
    assert rest["sim_steps"] == straight["sim_steps"]
    lines = [json.loads(s) for s in (tmp_path / "straight" / "metrics.jsonl").read_text().splitlines()]
    # the starting network is validated first and competes for best.pt (update 0)
    assert lines[0]["update"] == 0 and "val/success" in lines[0] and "loss/policy_loss" not in lines[0]
    assert "loss/bc_loss" in lines[1] and "loss/policy_loss" in lines[3]  # the frontier teacher, then PPO
    assert "val/success" in lines[4]
    model, card = load_global_policy(tmp_path / "straight" / "best.pt", decoding="cartesian", crop=256)
    assert model.config == NET and card["selection"].startswith("val success")
    with pytest.raises(ValueError, match="polar"):
        load_global_policy(tmp_path / "straight" / "best.pt", decoding="polar")


def test_the_training_agent_reads_the_networks_input_geometry(tmp_path, datasets, one_torch_thread):
    from dataclasses import replace

    config = replace(TINY, total_frames=2 * 3, bc_frames=0, net=replace(NET, pool=8))
    result = train_policy(config, tmp_path / "run", progress=False, datasets=datasets)  # pool 8: 32 x 32 inputs
    assert result["finished"]
    model, _ = load_global_policy(tmp_path / "run" / "model.pt", decoding="cartesian")
    assert model.config.pool == 8 and model.config.input_side == 32


def test_a_resume_inside_behaviour_cloning_gives_the_uninterrupted_parameters(tmp_path, datasets, one_torch_thread):
    from dataclasses import replace

    config = replace(TINY, bc_frames=3 * 6)  # updates 0-2 clone the frontier teacher; the kill after update 1
    check_exact_resume(train_policy, config, tmp_path, datasets, stop_after=1, updates=4)


def test_the_teacher_is_checked():
    with pytest.raises(ValueError, match="teacher must be one of frontier, oracle"):
        PolicyTrainConfig(teacher="oracles")


def test_a_run_can_take_its_episodes_and_mesh_scenes_from_files(tmp_path):
    from beyond.rl.train_policy import PolicyTrainConfig
    from beyond.rl.trainer import env_config_for, objectnav_datasets_for
    from beyond.sim.config import EpisodeConfig
    from beyond.sim.episodes import generate_dataset

    ds = generate_dataset(EpisodeConfig(split="val", num_scenes=1, episodes_per_scene=5), progress=False)
    path = str(ds.save(tmp_path / "val.json.gz"))
    cfg = PolicyTrainConfig(train_dataset=path, val_dataset=path, val_episodes=3, scenes_dir=str(tmp_path))
    train, val = objectnav_datasets_for(cfg)
    assert len(train.episodes) == 5 and [e.episode_id for e in val.episodes] == ["0", "1", "2"]
    assert env_config_for(cfg).scenes_dir == str(tmp_path)
    with pytest.raises(ValueError, match="go together"):
        objectnav_datasets_for(PolicyTrainConfig(train_dataset=path))
    with pytest.raises(ValueError, match="has 5 episodes; train.val_episodes is 20"):
        objectnav_datasets_for(PolicyTrainConfig(train_dataset=path, val_dataset=path))
