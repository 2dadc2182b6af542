"""The spatial head's supervised signal: targets from ground-truth goal distances, the loss, the
ground-truth distance plane of the training env, and a fit that moves the head off its prior."""

import math

import numpy as np
import pytest
import torch

from beyond.policies.global_policy import (FRONTIER_CHANNEL, INPUT_CHANNELS, PATH_CHANNEL, GlobalPolicyConfig,
                                           GlobalPolicyNet)
from beyond.rl.goal_head import (NO_PATH, HeadTrainConfig, fit_spatial_head, frontier_goal_targets, head_metrics,
                                 spatial_head_loss)


def test_targets_weight_reachable_frontiers_by_their_goal_distance():
    d = np.full((2, 3, 3), 9.0, np.float32)
    frontier = np.zeros((2, 3, 3), np.uint8)
    path = np.zeros((2, 3, 3), np.uint8)
    frontier[0, 0, 0] = frontier[0, 2, 2] = frontier[0, 1, 1] = 1
    d[0, 0, 0], d[0, 2, 2] = 2.0, 3.0
    path[0, 1, 1] = NO_PATH  # a frontier with no path gets nothing, however near the goal
    d[0, 1, 1] = 0.5
    d[1] = np.inf  # step 1: a frontier, but no finite distance
    frontier[1, 0, 0] = 1
    q, valid = frontier_goal_targets(d, frontier, path, tau=0.5)
    assert valid.tolist() == [True, False]
    z = 1.0 + math.exp(-2.0)
    assert q[0, 0, 0] == pytest.approx(1.0 / z) and q[0, 2, 2] == pytest.approx(math.exp(-2.0) / z)
    assert q[0].sum() == pytest.approx(1.0) and q[0, 1, 1] == 0.0
    assert not q[1].any()


def test_the_loss_is_the_cross_entropy_of_the_valid_steps():
    logits = torch.tensor([[[0.0, 1.0], [2.0, 3.0]], [[5.0, 0.0], [0.0, 0.0]]], requires_grad=True)
    q = torch.zeros(2, 2, 2)
    q[0, 1, 0] = 1.0
    q[1, 0, 1] = 1.0
    loss = spatial_head_loss(logits, q, torch.tensor([1.0, 0.0]))
    expected = -torch.log_softmax(torch.tensor([0.0, 1.0, 2.0, 3.0]), 0)[2]
    assert float(loss.detach()) == pytest.approx(float(expected))
    loss.backward()
    assert logits.grad[0, 1, 0] < 0 and not logits.grad[1].any()  # the target cell goes up; step 1 is ignored
    assert float(spatial_head_loss(logits.detach(), q, torch.zeros(2))) == 0.0


def test_config_is_checked():
    with pytest.raises(ValueError, match="tau"):
        HeadTrainConfig(tau=0.0)
    with pytest.raises(ValueError, match="rounds"):
        HeadTrainConfig(rounds=0)
    with pytest.raises(ValueError, match="spatial"):
        HeadTrainConfig(net=GlobalPolicyConfig(head="linear"))
    assert HeadTrainConfig(decoding="polar").net.decoding == "polar"
    with pytest.raises(ValueError, match="first_train_scene"):
        HeadTrainConfig(first_train_scene=-1)


def test_train_scenes_start_at_first_train_scene():
    from beyond.rl.goal_head import head_datasets
    from beyond.sim.episodes import EpisodeConfig, generate_dataset

    train, val = head_datasets(HeadTrainConfig(train_scenes=2, first_train_scene=3, episodes_per_scene=1,
                                               val_scenes=1, val_episodes=1))
    five = generate_dataset(EpisodeConfig(split="train", num_scenes=5, episodes_per_scene=1), progress=False)
    assert train.scene_ids() == five.scene_ids()[3:5]
    assert len(val.episodes) == 1 and val.scene_ids()[0].startswith("val")


def synthetic_episode(steps: int = 6) -> dict:
    """A map with two frontiers: one 6 cells right of the agent, one 20 cells left, and a sink next
    to the far one; the goal is nearest the far one (what the prior, nearest by path, misses)."""
    side = 64
    m = np.zeros((steps, INPUT_CHANNELS, side, side), np.uint8)
    cols = np.arange(side)
    m[:, PATH_CHANNEL] = np.abs(cols - 32)[None, None, :].astype(np.uint8)
    m[:, FRONTIER_CHANNEL, 30:34, 38] = 1
    m[:, FRONTIER_CHANNEL, 30:34, 12] = 1
    m[:, 12, 30:34, 13:15] = 1  # a category channel beside the far frontier
    d = np.full((steps, side, side), 8.0, np.float16)
    d[:, 30:34, 12] = 1.0
    d[:, 30:34, 38] = 6.0
    return {"map": m, "objectgoal": np.full(steps, 3, np.int64), "compass": np.zeros(steps, np.float32),
            "distance": d}


def test_fitting_moves_the_head_off_its_prior_to_the_frontier_nearest_the_goal():
    torch.manual_seed(0)
    config = HeadTrainConfig(epochs=40, lr=1e-3, episodes_per_batch=1, net=GlobalPolicyConfig(head="spatial"))
    model = GlobalPolicyNet(config.net).eval()
    episodes = [synthetic_episode()]
    before = head_metrics(model, episodes, config)
    assert before["best_rate"] == 0.0 and before["regret_m"] == pytest.approx(5.0, abs=0.01)  # the near frontier
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    fit_spatial_head(model, episodes, config, opt, torch.Generator().manual_seed(0))
    after = head_metrics(model, episodes, config)
    assert after["best_rate"] == 1.0 and after["regret_m"] < 0.01 and after["loss"] < before["loss"]
    # the deployed decision (the Gaussian's mean, through the local soft-argmax) goes there too
    t = episodes[0]
    obs = {"map": torch.from_numpy(t["map"][:1]), "objectgoal": torch.tensor([3]), "compass": torch.zeros(1)}
    with torch.no_grad():
        mean, _, _ = model(obs, model.initial_hidden(1), torch.zeros(1))
    col = float(torch.sigmoid(mean)[0, 1]) * 64
    assert abs(col - 12.5) < 2.5


def test_the_goal_distance_plane_is_the_ground_truth_geodesic(open_room):
    from beyond.agents.beyond_agent import BeyondAgentConfig
    from beyond.agents.factory import build_beyond_agent
    from beyond.rl.global_policy_env import GlobalPolicyEnv
    from beyond.sim.config import EnvConfig, SensorConfig

    cfg = EnvConfig(sensor=SensorConfig(width=64, height=48))
    env = GlobalPolicyEnv(cfg, open_room(start_xz=(10.0, 10.0)),
                          lambda: build_beyond_agent(cfg, BeyondAgentConfig(target_handover=False), "gt", "greedy"),
                          shuffle=False, scene_dir=open_room.scene_dir)
    with pytest.raises(RuntimeError, match="reset"):
        env.goal_distance_plane()
    env.reset()
    d = env.goal_distance_plane()
    assert d.shape == (64, 64) and d.dtype == np.float32
    here = env.task.distance_to_goal()
    # the agent's pooled cell (0.2 m) holds a map cell within 0.15 m of the agent: its distance is near
    assert d[32, 32] == pytest.approx(here, abs=0.3)
    assert np.isinf(d).any() and np.isfinite(d).mean() > 0.3  # walls and beyond them: no distance
    # the bed is forward-left of the start (-x, -z of (10, 10), facing -z): the top-left is nearer
    assert d[:32, :32][np.isfinite(d[:32, :32])].min() < d[32:, 32:][np.isfinite(d[32:, 32:])].min()
