"""``beyond train-policy``: the BEyond global policy trained with PPO on the paper's reward.

One RL step is one global decision (``beyond.rl.global_policy_env``): the policy sees the pooled
map crop, the target and the compass, outputs a 2-D Gaussian sample squashed into [0, 1]^2, and
the agent (ground-truth segmentation in training, the shipped local planner) walks toward the
decoded goal for up to ``decision_interval`` simulator steps. The loop is ``beyond.rl.trainer``'s
(the one PPO and GAE of the project); ``total_frames`` counts decisions, and the simulator steps
they span are logged beside them (``sim_steps``). The kept weights are the best by validation
success, then SPL, on val scenes 0-9 (SPEC.md 6.9).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import torch

from beyond.policies.global_policy import INPUT_CHANNELS, GlobalPolicyConfig, GlobalPolicyNet
from beyond.policies.global_policy_weights import save_global_policy
from beyond.rl.ppo import PPOConfig
from beyond.rl.trainer import (TrainTask, check_run_config, env_config_for, mean_episode_metrics,
                               objectnav_datasets_for, rank_share, run_config_dict, train)


@dataclass(frozen=True)
class PolicyTrainConfig:
    """Everything a run depends on (saved in its checkpoints; a resume must match it)."""

    SECTION = "train"

    decoding: str = "cartesian"
    total_frames: int = 40_000  # global decisions, summed over the ranks
    num_envs: int = 4  # per rank
    rollout_steps: int = 32
    sync_frac: float = 0.6
    width: int = 160  # training frames (the map and the planner's input; the agent's 640 x 480 in evaluation)
    height: int = 120
    train_scenes: int = 100
    episodes_per_scene: int = 10
    val_first_scene: int = 0  # selection on val scenes 0..val_scenes-1; headline figures on val 20+
    val_scenes: int = 10
    val_episodes: int = 20
    # Episodes from files instead of generated ones (e.g. mesh scenes: beyond generate --scenes DIR),
    # their scene files under scenes_dir (env.scenes_dir); empty: the generated apartments above.
    train_dataset: str = ""
    val_dataset: str = ""
    scenes_dir: str = ""
    eval_every: int = 25  # updates
    checkpoint_every: int = 5
    seed: int = 0
    bc_frames: int = 0  # 0: PPO from the start, as the paper; > 0: DAgger from the frontier teacher first
    bc_lr: float = 1e-3
    # The behaviour-cloning teacher: "frontier" (the nearest frontier, the policy's own prior) or
    # "oracle" (the frontier nearest the goal by ground truth: a signal the prior does not have).
    teacher: str = "frontier"
    decision_interval: int = 1  # simulator steps per decision in training (the paper's every step)
    target_handover: bool = True
    local_planner: str = "learned"
    polar_planning: str = "astar"  # polar goals: A* to them, or "direct" to the local planner (the paper)
    agreement_reward: float = 1e-3  # the paper's; 0 for the ablation without it
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(lr=2.5e-4, epochs=4, minibatches=2, entropy_coef=1e-3))
    net: GlobalPolicyConfig = GlobalPolicyConfig()

    def __post_init__(self):
        if self.net.decoding != self.decoding:
            object.__setattr__(self, "net", replace(self.net, decoding=self.decoding))
        if self.local_planner not in ("learned", "greedy"):
            raise ValueError(f"local_planner must be 'learned' or 'greedy', got {self.local_planner!r}")
        from beyond.rl.global_policy_env import TEACHERS

        if self.teacher not in TEACHERS:
            raise ValueError(f"teacher must be one of {', '.join(TEACHERS)}, got {self.teacher!r}")
        if self.decision_interval < 1:
            raise ValueError(f"decision_interval must be >= 1, got {self.decision_interval}")
        if not (self.agreement_reward >= 0 and math.isfinite(self.agreement_reward)):
            raise ValueError(f"agreement_reward must be a finite number >= 0, got {self.agreement_reward}")
        check_run_config(self)


def obs_spec(config: PolicyTrainConfig) -> dict:
    k = config.net.input_side
    return {"map": ((INPUT_CHANNELS, k, k), torch.uint8), "objectgoal": ((), torch.long),
            "compass": ((), torch.float32)}


def policy_obs(env_obs: dict, prev_action=None) -> dict:
    """The network's input from a batched observation of ``GlobalPolicyEnv``s."""
    return {"map": torch.from_numpy(env_obs["map"]), "objectgoal": torch.from_numpy(env_obs["objectgoal"]).reshape(-1),
            "compass": torch.from_numpy(env_obs["compass"]).reshape(-1)}


def beyond_config_for(config: PolicyTrainConfig, decision_interval: int | None = None):
    from beyond.agents.beyond_agent import BeyondAgentConfig

    return BeyondAgentConfig(decoding=config.decoding, target_handover=config.target_handover,
                             decision_interval=decision_interval or config.decision_interval,
                             polar_planning=config.polar_planning)


def make_env(config: PolicyTrainConfig, dataset, shuffle: bool = True, perception: str = "gt"):
    """One ``GlobalPolicyEnv`` of the run (ground-truth segmentation unless ``perception`` says
    "learned", the configured planner)."""
    from beyond.agents.factory import build_beyond_agent
    from beyond.rl.global_policy_env import GlobalPolicyEnv, PaperReward

    env_cfg = env_config_for(config)
    return GlobalPolicyEnv(env_cfg, dataset,
                           lambda: build_beyond_agent(env_cfg, beyond_config_for(config), perception,
                                                      config.local_planner,
                                                      policy_config=config.net),
                           shuffle=shuffle, reward=PaperReward(agreement=config.agreement_reward),
                           teacher=config.teacher)


@torch.no_grad()
def evaluate_policy(model: GlobalPolicyNet, dataset, config: PolicyTrainConfig, episodes: int | None = None,
                    decision_interval: int | None = None) -> dict:
    """Success, SPL, SoftSPL and distance to goal of the BEyond agent driven by ``model`` (its
    Gaussian's mean) on the first ``episodes`` of ``dataset``, at the training resolution."""
    from beyond.agents.factory import build_beyond_agent
    from beyond.sim.env import ObjectNavEnv

    env_cfg = env_config_for(config)
    agent = build_beyond_agent(env_cfg, beyond_config_for(config, decision_interval), "gt", config.local_planner,
                               policy=model.eval())
    sensor = replace(env_cfg.sensor, semantic_category=True)
    env = ObjectNavEnv(replace(env_cfg, sensor=sensor), dataset=dataset)
    result = mean_episode_metrics(agent, env, episodes)
    model.train()
    return result


def policy_task(config: PolicyTrainConfig, datasets=None) -> TrainTask:
    from beyond.sim.vector import BatchedEnv

    train_ds, val = datasets if datasets is not None else objectnav_datasets_for(config)

    def make_envs(rank: int, world: int):
        mine = rank_share(train_ds, rank, world)
        shards = [mine.shard(i, config.num_envs) for i in range(config.num_envs)]
        return BatchedEnv([lambda s=s: make_env(config, s) for s in shards], autoreset="same_step")

    return TrainTask(
        name=f"policy-{config.decoding}", config_dict=run_config_dict(config),
        make_model=lambda: GlobalPolicyNet(config.net),
        make_envs=make_envs, policy_obs=policy_obs, obs_spec=obs_spec(config), hidden_size=config.net.hidden_size,
        evaluate=lambda model: evaluate_policy(model, val, config, config.val_episodes),
        save_weights=save_global_policy, action_shape=(2,), action_dtype=torch.float32,
        oracle_actions=teacher_actions, evaluate_initial=True)


def teacher_actions(envs) -> torch.Tensor:
    """The frontier teacher's pre-sigmoid goal in every sub-environment (behaviour-cloning labels)."""
    import numpy as np

    return torch.from_numpy(np.stack([e.teacher_action() for e in envs.envs]).astype(np.float32))


def train_policy(config: PolicyTrainConfig, out, device: str = "cpu", progress: bool = True,
                 stop_after: int | None = None, datasets=None) -> dict:
    """``beyond.rl.trainer.train`` of the global policy's task."""
    return train(policy_task(config, datasets), config, out, device, progress, stop_after)
