"""The DD-PPO planner trainer at a tiny size: exact resume, config checks, the DAgger labels."""

import json
from dataclasses import replace

import pytest
import torch

from beyond.policies.planner_net import PlannerNetConfig
from beyond.policies.planner_weights import load_planner
from beyond.rl.train_planner import PlannerTrainConfig, train_datasets, train_planner

from tests.rl.resume_check import check_exact_resume

NET = PlannerNetConfig(input_size=(36, 48), conv_widths=(8, 8, 8), visual_features=16, goal_features=8,
                       action_embedding=4, hidden_size=16)
TINY = PlannerTrainConfig(total_frames=4 * 8 * 6, bc_frames=4 * 8 * 2, num_envs=4, rollout_steps=8, width=48,
                          height=36, train_scenes=2, episodes_per_scene=16, val_scenes=1, val_episodes=2, eval_every=3,
                          checkpoint_every=100, net=NET)


@pytest.fixture(scope="module")
def datasets():
    return train_datasets(TINY)


def test_train_kill_resume_gives_the_uninterrupted_parameters(tmp_path, datasets, one_torch_thread):
    check_exact_resume(train_planner, TINY, tmp_path, datasets, stop_after=3, updates=6)
    # the logs: one line per update, the first two behaviour cloning, then PPO; validation kept the best
    lines = [json.loads(s) for s in (tmp_path / "straight" / "metrics.jsonl").read_text().splitlines()]
    assert [r["update"] for r in lines] == [1, 2, 3, 4, 5, 6]
    assert "loss/bc_loss" in lines[0] and "loss/policy_loss" in lines[2]
    assert "val/success" in lines[2] and "val/success" in lines[5]
    model, card = load_planner(tmp_path / "straight" / "best.pt")
    assert model.config == NET and card["update"] in (3, 6)


def test_a_resume_with_another_config_is_an_error(tmp_path, datasets, one_torch_thread):
    train_planner(TINY, tmp_path / "run", progress=False, datasets=datasets, stop_after=1)
    with pytest.raises(ValueError, match=r"another config \(differs in \['seed'\]\)"):
        train_planner(replace(TINY, seed=1), tmp_path / "run", progress=False, datasets=datasets)
    # a rank state that is not of the checkpoint's update (a crash between the writes) is named
    state = torch.load(tmp_path / "run" / "rank0.pt", weights_only=True)
    state["update"] = 7
    torch.save(state, tmp_path / "run" / "rank0.pt")
    with pytest.raises(ValueError, match="crash between the two writes"):
        train_planner(TINY, tmp_path / "run", progress=False, datasets=datasets)


def test_config_validation():
    with pytest.raises(ValueError, match="regime"):
        replace(TINY, regime="far")
    with pytest.raises(ValueError, match="input size"):
        replace(TINY, width=80)
    with pytest.raises(ValueError, match="bc_frames"):
        replace(TINY, bc_frames=TINY.total_frames + 1)
    with pytest.raises(ValueError, match="minibatches"):
        replace(TINY, num_envs=1)


@pytest.mark.slow
def test_two_ranks_through_torchrun(tmp_path):
    """``beyond train-planner --nproc 2`` launches torchrun; both ranks train and checkpoint."""
    import subprocess
    import sys

    sets = ["--set", "train.total_frames=512", "--set", "train.num_envs=4", "--set", "train.rollout_steps=16",
            "--set", "train.train_scenes=2", "--set", "train.episodes_per_scene=16", "--set", "train.val_scenes=1",
            "--set", "train.val_episodes=2", "--set", "train.eval_every=100"]
    r = subprocess.run([sys.executable, "-m", "beyond.cli", "train-planner", "--nproc", "2", "--out", str(tmp_path),
                        "--quiet", *sets], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert result["world_size"] == 2 and result["frames"] >= 512 and result["finished"]  # pre-empted updates: more
    assert (tmp_path / "rank0.pt").is_file() and (tmp_path / "rank1.pt").is_file()


def test_fine_tuning_starts_from_the_given_weights_strictly(tmp_path, one_torch_thread):
    from beyond.policies.planner_net import PlannerNet
    from beyond.policies.planner_weights import save_planner
    from beyond.rl.train_planner import initial_planner

    torch.manual_seed(5)
    start = PlannerNet(NET)
    save_planner(start, tmp_path / "start.pt")
    tuned = initial_planner(replace(TINY, init_weights=str(tmp_path / "start.pt")))
    for (name, a), b in zip(start.state_dict().items(), tuned.state_dict().values()):  # float16 on disk
        torch.testing.assert_close(b, a.half().float(), msg=name)
    wider = replace(NET, hidden_size=32)
    with pytest.raises(ValueError, match="init_weights .* is not the config's net"):
        initial_planner(replace(TINY, init_weights=str(tmp_path / "start.pt"), net=wider))
    with pytest.raises(ValueError, match="init_weights: no file"):
        replace(TINY, init_weights=str(tmp_path / "missing.pt"))
    with pytest.raises(ValueError, match="waypoint_fraction"):
        replace(TINY, waypoint_lookahead=2.0, waypoint_fraction=2.0)


def test_mixed_regime_trains_on_both_ranges_and_validates_on_both():
    cfg = replace(TINY, regime="mixed", episodes_per_scene=16, val_episodes=4)
    train, val = train_datasets(cfg)
    geo = [e.info["geodesic_distance"] for e in train.episodes]
    assert len(train.episodes) == 2 * 16 and [e.episode_id for e in train.episodes] == [str(i) for i in range(32)]
    # the first half of each scene's share is local (0.5-5 m), the other half reaches past 5 m
    assert max(geo[:16]) <= 5.0 and max(geo[16:]) > 5.0 and min(geo[16:]) >= 1.0
    vgeo = [e.info["geodesic_distance"] for e in val.episodes[:cfg.val_episodes]]
    assert len(val.episodes) == 4 and max(vgeo[0::2]) <= 5.0 and [e.episode_id for e in val.episodes] == list("0123")
    with pytest.raises(ValueError, match="mixed regime"):
        replace(TINY, regime="mixed", val_episodes=1)

