"""The shared rollout loop: what it stores for a time-limit truncation."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from beyond.rl.rollout import RolloutStorage
from beyond.rl.trainer import collect_rollout


class ValueIsTenX(torch.nn.Module):
    """V(obs) = 10 x obs["x"]; always action 0."""

    def forward(self, obs, hidden, masks):
        return None, obs["x"].float() * 10, hidden

    def sample(self, obs, hidden, masks, generator=None):
        n = obs["x"].shape[0]
        return torch.zeros(n, dtype=torch.long), torch.zeros(n), obs["x"].float() * 10, hidden


class TwoEnvs:
    """Env 0 hits the time limit on the first step (final observation x=3), env 1 terminates
    (final observation x=5); both return x=0, their next episode's first observation."""

    num_envs = 2

    def __init__(self, with_final: bool = True):
        self.with_final = with_final

    def step(self, actions):
        info = {"_episode": np.array([True, True]),
                "episode": {k: np.zeros(2) for k in ("success", "spl", "r")}}
        if self.with_final:
            info["final_obs"] = np.array([{"x": np.int64(3)}, {"x": np.int64(5)}], dtype=object)
            info["_final_obs"] = np.array([True, True])
        return ({"x": np.zeros(2, dtype=np.int64)}, np.array([1.0, 1.0]), np.array([False, True]),
                np.array([True, False]), info)


def rollout(envs):
    task = SimpleNamespace(policy_obs=lambda o, prev: {"x": torch.as_tensor(o["x"])}, oracle_actions=None)
    storage = RolloutStorage(1, 2, {"x": ((), torch.long)}, (1,))
    storage.reset({"x": torch.tensor([1, 1])})
    config = SimpleNamespace(rollout_steps=1, sync_frac=1.0, ppo=SimpleNamespace(gamma=0.9))
    rank = SimpleNamespace(distributed=False, world_size=1)
    counter = SimpleNamespace(done=lambda update: None)
    collect_rollout(task, envs, ValueIsTenX(), storage, counter, 0, config, rank, torch.Generator())
    return storage


def test_a_truncation_is_bootstrapped_from_the_final_observation_a_termination_is_not():
    storage = rollout(TwoEnvs())
    assert storage.rewards[0].tolist() == pytest.approx([1 + 0.9 * 30.0, 1.0])
    assert storage.masks[1].tolist() == [0.0, 0.0]  # both next observations start an episode
    with pytest.raises(ValueError, match="final observation is missing"):
        rollout(TwoEnvs(with_final=False))
