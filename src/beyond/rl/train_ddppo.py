"""``beyond train-ddppo``: the challenge's end-to-end baseline, RGB-D DD-PPO on ObjectNav.

The "Habitat Team (RGBD+DD-PPO)" row of the paper's table: no map, no planner; RGB-D, the target
category, GPS and compass into ``ObjectNavNet``, trained with the same DD-PPO loop as the local
planner (``beyond.rl.trainer``) on ObjectNav episodes of train scenes, with the environment's
reward (slack, the decrease of the geodesic distance to the nearest view point, +2.5 on success).
Its STOP ends the episode, as in the challenge. Frames are rendered at the network's input size;
``beyond eval --agent ddppo`` runs it on the agent's 640 x 480 frames, area-averaged.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from beyond.policies.objectnav_net import ObjectNavNet
from beyond.policies.planner_net import PlannerNetConfig
from beyond.policies.planner_weights import save_planner
from beyond.rl.ppo import PPOConfig
from beyond.rl.trainer import (TrainTask, check_run_config, env_config_for, mean_episode_metrics,
                               objectnav_datasets_for, rank_share, run_config_dict, train)


@dataclass(frozen=True)
class DDPPOTrainConfig:
    SECTION = "train"

    total_frames: int = 5_000_000
    num_envs: int = 8  # per rank
    rollout_steps: int = 64
    sync_frac: float = 0.6
    width: int = 80
    height: int = 60
    train_scenes: int = 200
    episodes_per_scene: int = 20
    val_first_scene: int = 0
    val_scenes: int = 10
    val_episodes: int = 30
    # Episodes from files instead of generated ones (e.g. mesh scenes: beyond generate --scenes DIR),
    # their scene files under scenes_dir (env.scenes_dir); empty: the generated apartments above.
    train_dataset: str = ""
    val_dataset: str = ""
    scenes_dir: str = ""
    eval_every: int = 100
    checkpoint_every: int = 10
    seed: int = 0
    bc_frames: int = 0  # must be 0: pure DD-PPO, the challenge's baseline (no ObjectNav DAgger teacher)
    bc_lr: float = 1e-3
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(lr=2.5e-4, epochs=2, minibatches=2, entropy_coef=0.01))
    net: PlannerNetConfig = PlannerNetConfig()

    def __post_init__(self):
        check_run_config(self)
        if self.bc_frames != 0:
            raise ValueError(f"train.bc_frames must be 0 for train-ddppo, got {self.bc_frames}: the end-to-end "
                             "ObjectNav baseline trains with DD-PPO alone, as the challenge's does (it has no DAgger "
                             "teacher; the local planner's train-planner has one)")


def obs_spec(config: DDPPOTrainConfig) -> dict:
    h, w = config.height, config.width
    return {"rgb": ((h, w, 3), torch.uint8), "depth": ((h, w, 1), torch.float32), "objectgoal": ((), torch.long),
            "gps": ((2,), torch.float32), "compass": ((), torch.float32), "prev_action": ((), torch.long)}


def policy_obs(env_obs: dict, prev_action: torch.Tensor) -> dict:
    """The network's input from a batched ObjectNav observation."""
    return {"rgb": torch.from_numpy(env_obs["rgb"]), "depth": torch.from_numpy(env_obs["depth"]),
            "objectgoal": torch.from_numpy(env_obs["objectgoal"]).reshape(-1),
            "gps": torch.from_numpy(env_obs["gps"]), "compass": torch.from_numpy(env_obs["compass"]).reshape(-1),
            "prev_action": prev_action}


@torch.no_grad()
def evaluate_objectnav_net(model: ObjectNavNet, dataset, env_config, episodes: int | None = None) -> dict:
    """Success, SPL, SoftSPL and distance to goal of the network acting alone (greedy actions)."""
    from beyond.agents.ddppo_agent import DDPPOAgent
    from beyond.sim.env import ObjectNavEnv

    result = mean_episode_metrics(DDPPOAgent(model=model), ObjectNavEnv(env_config, dataset=dataset), episodes)
    model.train()
    return result


def ddppo_task(config: DDPPOTrainConfig, datasets=None) -> TrainTask:
    from beyond.sim.vector import BatchedObjectNavEnv

    train_ds, val = datasets if datasets is not None else objectnav_datasets_for(config)
    env_cfg = env_config_for(config)
    return TrainTask(
        name="ddppo", config_dict=run_config_dict(config), make_model=lambda: ObjectNavNet(config.net),
        make_envs=lambda rank, world: BatchedObjectNavEnv(config.num_envs, env_cfg,
                                                          dataset=rank_share(train_ds, rank, world), shuffle=True,
                                                          autoreset="same_step"),
        policy_obs=policy_obs, obs_spec=obs_spec(config), hidden_size=config.net.hidden_size,
        evaluate=lambda model: evaluate_objectnav_net(model, val, env_cfg, config.val_episodes),
        save_weights=save_planner)


def train_ddppo(config: DDPPOTrainConfig, out, device: str = "cpu", progress: bool = True,
                stop_after: int | None = None, datasets=None) -> dict:
    """``beyond.rl.trainer.train`` of the ObjectNav baseline's task."""
    return train(ddppo_task(config, datasets), config, out, device, progress, stop_after)
