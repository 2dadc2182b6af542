"""The challenge's end-to-end baseline network ("Habitat Team (RGBD+DD-PPO)" of the paper's table):
RGB-D, the target category, GPS and compass -> GRU -> actor-critic over STOP, MOVE_FORWARD,
TURN_LEFT and TURN_RIGHT. No map: the recurrent state is all the memory it has.

The same encoder, GRU and heads as the local planner (``PlannerNet``); only the goal differs: an
embedding of the target category plus the position and heading in the episode frame
([forward, right] / 10 m, cos, sin of the compass)."""

from __future__ import annotations

import torch
from torch import nn

from beyond.policies.planner_net import PlannerNet, PlannerNetConfig
from beyond.sim.categories import NUM_CATEGORIES


class ObjectNavNet(PlannerNet):
    """Observations: ``rgb``, ``depth``, ``prev_action`` as for ``PlannerNet``; ``objectgoal``
    long (B,), ``gps`` float (B, 2), ``compass`` float (B,)."""

    def __init__(self, config: PlannerNetConfig = PlannerNetConfig()):
        super().__init__(config)
        self.goal = nn.Sequential(nn.Linear(4, config.goal_features), nn.ReLU(inplace=True))
        self.category = nn.Embedding(NUM_CATEGORIES, config.goal_features)

    def _goal(self, obs: dict) -> torch.Tensor:
        gps, compass = obs["gps"].float(), obs["compass"].float().reshape(-1)
        pose = torch.stack([gps[:, 0] / 10.0, gps[:, 1] / 10.0, torch.cos(compass), torch.sin(compass)], dim=1)
        return self.goal(pose) + self.category(obs["objectgoal"].long().reshape(-1))
