"""The challenge's example agent: uniformly random actions."""

from __future__ import annotations

import numpy as np

from beyond.agents.base import Agent


class RandomAgent(Agent):
    """Uniform over STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT (the paper's action set), seeded:
    the same ``seed`` gives the same actions episode after episode."""

    name = "random"

    def __init__(self, seed: int = 0, num_actions: int = 4):
        if num_actions not in (4, 6):
            raise ValueError(f"num_actions must be 4 or 6, got {num_actions}")
        self.seed, self.num_actions = seed, num_actions
        self._episode = 0
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        self.rng = np.random.default_rng([self.seed, self._episode])
        self._episode += 1

    def act(self, observations: dict) -> dict:
        return {"action": int(self.rng.integers(self.num_actions))}
