"""The learned local planner as the modular agent's local controller (``act(pointgoal, obs)``).

It runs the shipped PointNav network (``policies/weights/local_planner.pt``, trained by ``beyond
train-planner``) on the agent's own frames, area-averaged inside the network to its input size,
with the local goal as the point goal. Its recurrent state lives for the episode (``reset``): the
local goal moves a little every step as A* re-plans, as a PointNav goal does in the agent's frame,
so the memory of the last steps stays useful. Its STOP means "local goal reached", never the end of
the episode: the agent re-plans (SPEC.md 6.1); ``act`` returns it as ``STOP`` for the agent to
handle.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from beyond.policies.planner_net import PlannerNet
from beyond.sim.actions import NAVIGATION_ACTIONS
from beyond.policies.planner_weights import SHIPPED_PLANNER, load_planner


@lru_cache(maxsize=4)
def cached_planner(path: str) -> PlannerNet:
    """The network of a weights file, loaded once per process (agents are built per episode;
    inference only, so they can share it)."""
    model, _ = load_planner(path)
    return model


class LearnedPlanner:
    def __init__(self, weights: str | Path | None = None, model: PlannerNet | None = None, device: str = "cpu",
                 deterministic: bool = True):
        if model is None:
            model = cached_planner(str(Path(weights if weights is not None else SHIPPED_PLANNER).resolve()))
        self.device = torch.device(device)
        self.model = model.eval().to(self.device)
        self.deterministic = deterministic
        self.reset()

    def reset(self) -> None:
        self.hidden = self.model.initial_hidden(1, self.device)
        self.mask = torch.zeros(1, device=self.device)
        self.prev_action = torch.zeros(1, dtype=torch.long, device=self.device)

    def act(self, pointgoal, observations: dict) -> int:
        """The planner's action id (STOP, MOVE_FORWARD, TURN_LEFT or TURN_RIGHT) toward the local
        goal ``pointgoal`` = [rho, phi] from the agent's ``rgb`` and normalised ``depth``."""
        goal = np.asarray(pointgoal, dtype=np.float32).reshape(-1)
        if goal.shape != (2,) or not np.isfinite(goal).all():
            raise ValueError(f"local goal must be two finite numbers [rho, phi], got {pointgoal!r}")
        rgb, depth = np.asarray(observations["rgb"]), np.asarray(observations["depth"], dtype=np.float32)
        if depth.ndim == 2:
            depth = depth[..., None]
        if not np.isfinite(depth).all():
            raise ValueError("depth contains NaN or inf")
        dev = self.device
        obs = {"rgb": torch.from_numpy(np.ascontiguousarray(rgb))[None].to(dev),
               "depth": torch.from_numpy(np.ascontiguousarray(depth))[None].to(dev),
               "pointgoal": torch.from_numpy(goal)[None].to(dev), "prev_action": self.prev_action}
        with torch.inference_mode():
            logits, _, self.hidden = self.model(obs, self.hidden, self.mask)
            if self.deterministic:
                action = logits.argmax(1)
            else:
                action = torch.distributions.Categorical(logits=logits).sample()
        self.mask = torch.ones(1, device=dev)
        self.prev_action = action + 1
        return int(action)

    def executed(self, action: int) -> None:
        """The action the agent actually took this step (its own look-ups, recoveries and re-plans
        included): the network's previous-action input, as in training. Actions outside the
        planner's four count as none, and so does everything before the planner's first call of
        the episode: training episodes start with a fresh memory and no previous action, and a
        fresh memory after the agent's look-around turns otherwise reads as a state never seen
        in training (the fine-tuned planner then walks forward whatever the goal's bearing)."""
        if float(self.mask) == 0.0:
            return
        a = int(action)
        self.prev_action = torch.tensor([a + 1 if a in NAVIGATION_ACTIONS else 0], device=self.device)
