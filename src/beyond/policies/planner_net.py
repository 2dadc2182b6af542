"""The learned local planner's network: RGB-D + point goal + previous action -> GRU -> actor-critic.

The paper's local planner (SPEC.md section 5) is a PointNav actor-critic over STOP, MOVE_FORWARD,
TURN_LEFT and TURN_RIGHT. Design for a CPU (SPEC.md section 8 measured the input size to decide
the trainer's frames/s):

- the network sees the frame area-averaged to ``input_size`` (80 x 60 for the agent's 640 x 480:
  an 8 x 8 average); a frame already at that size (training renders there) passes unchanged;
- RGB in [0, 1] and normalised depth as four channels, three strided convs (8/4, 4/2, 3/1) and a
  fully connected layer: the habitat-style small CNN;
- the goal as [rho, cos phi, sin phi] (no wrap-around at phi = +-pi), the previous action as an
  embedding (index 0 = none, at the start of an episode or of a new local goal);
- a one-layer GRU whose state is zeroed where ``masks`` is 0, a categorical actor over the four
  navigation actions and a linear critic.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from beyond.sim.actions import NAVIGATION_ACTIONS

NUM_PLANNER_ACTIONS = len(NAVIGATION_ACTIONS)  # STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT (ids 0-3)


@dataclass(frozen=True)
class PlannerNetConfig:
    input_size: tuple[int, int] = (60, 80)  # (height, width) the frame is area-averaged to
    conv_widths: tuple[int, int, int] = (32, 64, 32)
    visual_features: int = 256
    goal_features: int = 32
    action_embedding: int = 16
    hidden_size: int = 256
    max_goal_distance: float = 10.0  # rho is divided by this (then clipped to 2) before the network

    def __post_init__(self):
        if len(self.input_size) != 2 or min(self.input_size) < 36:
            raise ValueError(f"input_size must be (height, width), each >= 36, got {self.input_size}")
        if len(self.conv_widths) != 3 or min(self.conv_widths) < 1:
            raise ValueError(f"conv_widths needs 3 positive entries, got {self.conv_widths}")
        for name in ("visual_features", "goal_features", "action_embedding", "hidden_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"PlannerNetConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not self.max_goal_distance > 0:
            raise ValueError(f"max_goal_distance must be > 0, got {self.max_goal_distance}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["input_size"], d["conv_widths"] = list(self.input_size), list(self.conv_widths)
        return d

    @staticmethod
    def from_dict(d: dict) -> "PlannerNetConfig":
        d = dict(d)
        d["input_size"], d["conv_widths"] = tuple(d["input_size"]), tuple(d["conv_widths"])
        return PlannerNetConfig(**d)


def goal_features(pointgoal: torch.Tensor, max_distance: float) -> torch.Tensor:
    """[rho / max_distance (clipped to 2), cos phi, sin phi] of Habitat pointgoals [..., 2]."""
    rho, phi = pointgoal[..., 0], pointgoal[..., 1]
    return torch.stack([(rho / max_distance).clamp(max=2.0), torch.cos(phi), torch.sin(phi)], dim=-1)


def frames_to_input(rgb: torch.Tensor, depth: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(B, 4, h, w) float: RGB uint8 (B, H, W, 3) scaled to [0, 1] and depth (B, H, W, 1),
    area-averaged to ``size`` = (h, w) (H and W must be multiples of it)."""
    b, big_h, big_w = rgb.shape[:3]
    h, w = size
    if (big_h, big_w) != (h, w):
        if big_h % h or big_w % w:
            raise ValueError(f"frame {big_w}x{big_h} is not a multiple of the planner's input {w}x{h}")
        kh, kw = big_h // h, big_w // w
        # Channels-last sums, rows then columns: 4x faster on a CPU than avg_pool2d on NCHW.
        rgb = rgb.reshape(b, h, kh, big_w * 3).sum(2, dtype=torch.float32).view(b, h, w, kw, 3).sum(3)
        depth = depth.reshape(b, h, kh, big_w).sum(2).view(b, h, w, kw).sum(3).unsqueeze(3)
        scale = 1.0 / (kh * kw)
        x = torch.cat([rgb * (scale / 255.0), depth * scale], dim=3)
    else:
        x = torch.cat([rgb.float() * (1.0 / 255.0), depth.float()], dim=3)
    return x.permute(0, 3, 1, 2)


def gru_sequence(gru: nn.GRU, features: torch.Tensor, hidden: torch.Tensor, masks: torch.Tensor):
    """A one-layer ``gru`` over a (T, n) sequence of features [T*n, F] from hidden [n, H]; the state
    is zeroed before step t wherever masks[t] is 0. Returns outputs [T*n, H], final hidden [n, H]."""
    t_len, n = masks.shape
    x = features.view(t_len, n, -1)
    outs = []
    h = hidden
    for t in range(t_len):  # short rollouts: a step loop keeps the resets exact and simple
        h = h * masks[t].unsqueeze(1)
        out, h1 = gru(x[t:t + 1], h.unsqueeze(0))
        h = h1[0]
        outs.append(out[0])
    return torch.stack(outs).reshape(t_len * n, -1), h


class PlannerNet(nn.Module):
    """``act`` for rollouts and the agent, ``evaluate_actions`` for the PPO update.

    Observations are a dict of tensors: ``rgb`` uint8 (B, H, W, 3), ``depth`` float (B, H, W, 1)
    normalised, ``pointgoal`` float (B, 2) [rho, phi], ``prev_action`` long (B,) (0 = none, else
    the previous action id + 1). ``hidden`` (B, hidden_size); ``masks`` (B,) float, 0 where an
    episode (or a new local goal) starts: the GRU state is zeroed there."""

    def __init__(self, config: PlannerNetConfig = PlannerNetConfig()):
        super().__init__()
        self.config = c = config
        w1, w2, w3 = c.conv_widths
        self.cnn = nn.Sequential(
            nn.Conv2d(4, w1, 8, stride=4), nn.ReLU(inplace=True),
            nn.Conv2d(w1, w2, 4, stride=2), nn.ReLU(inplace=True),
            nn.Conv2d(w2, w3, 3, stride=1), nn.ReLU(inplace=True),
            nn.Flatten(),
        )
        with torch.no_grad():
            flat = self.cnn(torch.zeros(1, 4, *c.input_size)).shape[1]
        self.visual = nn.Sequential(nn.Linear(flat, c.visual_features), nn.ReLU(inplace=True))
        self.goal = nn.Sequential(nn.Linear(3, c.goal_features), nn.ReLU(inplace=True))
        self.prev_action = nn.Embedding(NUM_PLANNER_ACTIONS + 1, c.action_embedding)
        self.gru = nn.GRU(c.visual_features + c.goal_features + c.action_embedding, c.hidden_size)
        self.actor = nn.Linear(c.hidden_size, NUM_PLANNER_ACTIONS)
        self.critic = nn.Linear(c.hidden_size, 1)
        nn.init.orthogonal_(self.actor.weight, gain=0.01)
        nn.init.zeros_(self.actor.bias)
        nn.init.orthogonal_(self.critic.weight)
        nn.init.zeros_(self.critic.bias)

    def initial_hidden(self, batch: int, device=None) -> torch.Tensor:
        return torch.zeros(batch, self.config.hidden_size, device=device)

    def _goal(self, obs: dict) -> torch.Tensor:
        """The goal's features [B, goal_features]: here the point goal's."""
        return self.goal(goal_features(obs["pointgoal"], self.config.max_goal_distance))

    def _features(self, obs: dict) -> torch.Tensor:
        x = frames_to_input(obs["rgb"], obs["depth"], self.config.input_size)
        return torch.cat([self.visual(self.cnn(x)), self._goal(obs), self.prev_action(obs["prev_action"].long())], dim=1)

    def _recur(self, features: torch.Tensor, hidden: torch.Tensor, masks: torch.Tensor):
        return gru_sequence(self.gru, features, hidden, masks)

    def forward(self, obs: dict, hidden: torch.Tensor, masks: torch.Tensor):
        """One step: (logits [B, 4], value [B], new hidden [B, H])."""
        feats = self._features(obs)
        h = hidden * masks.unsqueeze(1)
        out, h1 = self.gru(feats.unsqueeze(0), h.unsqueeze(0))
        out = out[0]
        return self.actor(out), self.critic(out).squeeze(1), h1[0]

    @torch.no_grad()
    def sample(self, obs: dict, hidden: torch.Tensor, masks: torch.Tensor, generator: torch.Generator | None = None):
        """For rollouts: an action drawn from ``generator`` (reproducible), its log-probability,
        the value and the new hidden state."""
        logits, value, h = self(obs, hidden, masks)
        action = torch.multinomial(torch.softmax(logits, dim=1), 1, generator=generator)[:, 0]
        logprob = torch.log_softmax(logits, dim=1).gather(1, action[:, None])[:, 0]
        return action, logprob, value, h

    def evaluate_actions(self, obs: dict, hidden: torch.Tensor, masks: torch.Tensor, actions: torch.Tensor):
        """For PPO: observations of a (T, n) sequence flattened to [T*n, ...], the hidden state
        [n, H] before its first step, masks [T, n], actions [T*n]. Returns (log-probabilities
        [T*n], entropies [T*n], values [T*n])."""
        out, _ = self._recur(self._features(obs), hidden, masks)
        dist = torch.distributions.Categorical(logits=self.actor(out))
        return dist.log_prob(actions.reshape(-1).long()), dist.entropy(), self.critic(out).squeeze(1)
