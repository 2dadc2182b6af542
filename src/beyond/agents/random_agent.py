"""The challenge's example agent: uniformly random actions."""

from __future__ import annotations

import numpy as np

from beyond.agents.base import Agent
from beyond.sim.actions import NAVIGATION_ACTIONS, NUM_ACTIONS


class RandomAgent(Agent):
    """Uniform over STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT (the paper's action set), seeded:
    the same ``seed`` gives the same actions episode after episode."""

    name = "random"

    def __init__(self, seed: int = 0, num_actions: int = len(NAVIGATION_ACTIONS)):
        if num_actions not in (len(NAVIGATION_ACTIONS), NUM_ACTIONS):
            raise ValueError(f"num_actions must be {len(NAVIGATION_ACTIONS)} (navigation) or {NUM_ACTIONS} (all), "
                             f"got {num_actions}")
        self.actions = NAVIGATION_ACTIONS if num_actions == len(NAVIGATION_ACTIONS) else tuple(range(NUM_ACTIONS))
        self.seed, self.num_actions = seed, num_actions
        self._episode = 0
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        self.rng = np.random.default_rng([self.seed, self._episode])
        self._episode += 1

    def act(self, observations: dict) -> dict:
        return {"action": int(self.actions[int(self.rng.integers(len(self.actions)))])}
