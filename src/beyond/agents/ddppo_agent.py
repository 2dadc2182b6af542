"""The end-to-end RGB-D DD-PPO ObjectNav agent (the challenge's baseline): the shipped
``ObjectNavNet`` on the agent's frames, area-averaged to its input; its STOP ends the episode."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from beyond.agents.base import Agent
from beyond.sim.actions import NAVIGATION_ACTIONS


@lru_cache(maxsize=2)
def _cached(path: str):
    """The network of a weights file, loaded once per process (agents are built per episode)."""
    from beyond.policies.planner_weights import load_objectnav_net

    return load_objectnav_net(path)[0]


class DDPPOAgent(Agent):
    name = "ddppo"

    def __init__(self, weights: str | Path | None = None, model=None, deterministic: bool = True):
        if model is None:
            from beyond.policies.planner_weights import SHIPPED_OBJECTNAV

            model = _cached(str(Path(weights if weights is not None else SHIPPED_OBJECTNAV).resolve()))
        self.model = model.eval()
        self.deterministic = deterministic
        self.reset()

    def reset(self) -> None:
        self.hidden = self.model.initial_hidden(1)
        self.mask = torch.zeros(1)
        self.prev_action = torch.zeros(1, dtype=torch.long)

    def act(self, observations: dict) -> dict:
        depth = np.asarray(observations["depth"], dtype=np.float32)
        if not np.isfinite(depth).all():
            raise ValueError("depth contains NaN or inf")
        obs = {"rgb": torch.from_numpy(np.ascontiguousarray(observations["rgb"]))[None],
               "depth": torch.from_numpy(np.ascontiguousarray(depth.reshape(depth.shape[0], depth.shape[1], 1)))[None],
               "objectgoal": torch.as_tensor(np.asarray(observations["objectgoal"]).reshape(1), dtype=torch.long),
               "gps": torch.as_tensor(np.asarray(observations["gps"], dtype=np.float32).reshape(1, 2)),
               "compass": torch.as_tensor(np.asarray(observations["compass"], dtype=np.float32).reshape(1)),
               "prev_action": self.prev_action}
        with torch.inference_mode():
            logits, _, self.hidden = self.model(obs, self.hidden, self.mask)
            action = int(logits.argmax(1)) if self.deterministic else int(torch.distributions.Categorical(
                logits=logits).sample())
        self.mask = torch.ones(1)
        self.prev_action = torch.tensor([action + 1])
        return {"action": NAVIGATION_ACTIONS[action]}
