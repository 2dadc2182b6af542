"""A tiny vectorised corridor and a tiny GRU actor-critic, for the PPO tests.

Corridor: cells 0..4, every episode starts in cell 2; the goal is one end (0 or 4), drawn per
episode. The goal side is shown only in the first observation of an episode (``cue``); after the
first move the position tells the way. Actions: 0 left, 1 right, 2 stop.
Reward -0.01 a step, +1 on reaching the goal end. An episode ends at either end, on stop, or
after MAX_STEPS steps. The best return is 1 - 2 * 0.01 = 0.98.
"""

from __future__ import annotations

import torch
from torch import nn

LENGTH, START, MAX_STEPS = 5, 2, 10
LEFT, RIGHT, STOP = 0, 1, 2
OBS_SPEC = {"pos": ((LENGTH,), torch.uint8), "cue": ((2,), torch.float32)}


class Corridor:
    def __init__(self, num_envs: int, seed: int):
        self.n = num_envs
        self.gen = torch.Generator().manual_seed(seed)
        self.pos = torch.full((num_envs,), START)
        self.side = torch.zeros(num_envs, dtype=torch.long)
        self.t = torch.zeros(num_envs, dtype=torch.long)
        self.first = torch.ones(num_envs, dtype=torch.bool)
        self.ret = torch.zeros(num_envs)

    def _new(self, which: torch.Tensor) -> None:
        self.pos[which] = START
        self.t[which] = 0
        self.side[which] = torch.randint(0, 2, (int(which.sum()),), generator=self.gen)
        self.first[which] = True
        self.ret[which] = 0.0

    def _obs(self) -> dict[str, torch.Tensor]:
        cue = torch.nn.functional.one_hot(self.side, 2).float() * self.first.unsqueeze(1)
        return {"pos": torch.nn.functional.one_hot(self.pos, LENGTH).to(torch.uint8), "cue": cue}

    def reset(self) -> dict[str, torch.Tensor]:
        self._new(torch.ones(self.n, dtype=torch.bool))
        return self._obs()

    def step(self, action: torch.Tensor):
        """(next obs (auto-reset where done), reward [N], done [N] bool, success [N] bool,
        episode return [N]: valid where done)."""
        self.pos = (self.pos + (action == RIGHT).long() - (action == LEFT).long()).clamp(0, LENGTH - 1)
        self.t += 1
        self.first[:] = False
        goal = torch.where(self.side == 1, LENGTH - 1, 0)
        success = self.pos == goal
        at_end = (self.pos == 0) | (self.pos == LENGTH - 1)
        done = at_end | (action == STOP) | (self.t >= MAX_STEPS)
        reward = success.float() - 0.01
        self.ret += reward
        episode_return = self.ret.clone()
        self._new(done)
        return self._obs(), reward, done, success, episode_return


def features(obs: dict[str, torch.Tensor]) -> torch.Tensor:
    return torch.cat([obs["pos"].float(), obs["cue"]], dim=-1)


class TinyActorCritic(nn.Module):
    def __init__(self, hidden: int = 32):
        super().__init__()
        self.hidden_size = hidden
        self.enc = nn.Sequential(nn.Linear(LENGTH + 2, hidden), nn.Tanh())
        self.gru = nn.GRUCell(hidden, hidden)
        self.pi = nn.Linear(hidden, 3)
        self.v = nn.Linear(hidden, 1)

    def _step(self, x, h, masks):
        h = self.gru(x, h * masks.unsqueeze(1))  # the state is zeroed at an episode's start
        return self.pi(h), self.v(h).squeeze(1), h

    @torch.no_grad()
    def act(self, obs, h, masks):
        logits, value, h = self._step(self.enc(features(obs)), h, masks)
        dist = torch.distributions.Categorical(logits=logits)
        action = dist.sample()
        return action, dist.log_prob(action), value, h

    @torch.no_grad()
    def value(self, obs, h, masks):
        return self._step(self.enc(features(obs)), h, masks)[1]

    def evaluate(self, batch):
        """The ``ppo_update`` callable: replay whole sequences from batch["hidden"]."""
        t_len, n = batch["masks"].shape
        x = self.enc(features(batch["obs"])).view(t_len, n, -1)
        h, logits, values = batch["hidden"], [], []
        for t in range(t_len):
            lg, v, h = self._step(x[t], h, batch["masks"][t])
            logits.append(lg)
            values.append(v)
        dist = torch.distributions.Categorical(logits=torch.cat(logits))
        return dist.log_prob(batch["actions"]), dist.entropy(), torch.cat(values)


def collect(policy: TinyActorCritic, env: Corridor, storage, num_steps: int | None = None):
    """Fill ``storage`` with ``num_steps`` (default all) steps; returns (returns, successes) of
    the episodes that ended during them."""
    returns, successes = [], []
    for _ in range(num_steps or storage.num_steps):
        obs, h, masks = storage.last_inputs()
        action, logprob, value, h_next = policy.act(obs, h, masks)
        next_obs, reward, done, success, episode_return = env.step(action)
        storage.insert(action, logprob, value, reward, done, next_obs, h_next)
        returns += episode_return[done].tolist()
        successes += success[done].tolist()
    return returns, successes


def rate(policy_act, num_envs: int = 64, steps: int = 100, seed: int = 123) -> tuple[float, float]:
    """(success rate, mean return) of the episodes completed in ``steps`` steps of ``num_envs``
    envs, acting with ``policy_act(obs, h, masks) -> (action, h)``."""
    env = Corridor(num_envs, seed)
    obs = env.reset()
    h = torch.zeros(num_envs, 32)
    masks = torch.zeros(num_envs)
    returns, successes = [], []
    for _ in range(steps):
        action, h = policy_act(obs, h, masks)
        obs, _, done, success, episode_return = env.step(action)
        masks = 1.0 - done.float()
        returns += episode_return[done].tolist()
        successes += success[done].tolist()
    return sum(successes) / len(successes), sum(returns) / len(returns)
