"""The reinforcement-learning core shared by the project's policies: GAE (``gae``), the PPO loss
and update (``ppo``) and the rollout storage (``rollout``), CleanRL style."""

from beyond.rl.gae import compute_gae
from beyond.rl.ppo import PPOConfig, ppo_loss, ppo_update, scheduled_lr, set_lr
from beyond.rl.rollout import RolloutStorage

__all__ = ["compute_gae", "PPOConfig", "ppo_loss", "ppo_update", "scheduled_lr", "set_lr", "RolloutStorage"]
