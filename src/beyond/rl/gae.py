"""Generalised advantage estimation (Schulman et al. 2016), as in habitat-lab and CleanRL.

Conventions, for a rollout of T steps in N environments (all tensors [T, N] unless noted):

- ``values[t]`` = V(o_t), the critic's value of the observation the action at step t was
  taken from;
- ``rewards[t]`` = the reward received for the action at step t;
- ``dones[t]`` = 1 (or True) when the episode ended *at step t*, i.e. with action t (success,
  STOP or time limit alike, as in habitat-lab). The observation after it belongs to a new
  episode, so step t does not bootstrap from it;
- ``last_value`` [N] = V(o_T), the critic's value of the observation actually observed after
  the last step T-1 (for an env that was done at T-1, the first observation of its next
  episode: it is multiplied by 0). It must be computed from that observation, never read from
  an unwritten buffer slot (SPEC.md 6.6: the original code bootstrapped from zeros).

Because ``dones[T-1]`` already says whether the last step ended an episode, no separate
``last_done`` is needed (CleanRL needs one because its ``dones[t]`` marks the *start* of an
episode at observation t, which is ``1 - masks[t]`` in ``RolloutStorage``).

    delta_t = rewards[t] + gamma * (1 - dones[t]) * V_{t+1} - values[t]
    A_t     = delta_t + gamma * lambda * (1 - dones[t]) * A_{t+1}       (A_T = 0)
    returns = A + values                       (the critic's regression target)

with V_{t+1} = values[t+1] for t < T-1 and last_value for t = T-1. ``gamma`` may be a [T, N]
tensor of per-step discounts: a step that lasts k time units (a global decision spanning k
simulator steps) is discounted by gamma^k, as in a semi-Markov decision process; lambda stays
per step.
"""

from __future__ import annotations

import torch

__all__ = ["compute_gae", "bootstrap_truncations"]


def bootstrap_truncations(rewards: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor,
                          final_values: torch.Tensor, gamma: float | torch.Tensor) -> torch.Tensor:
    """``rewards`` [N] of one step with ``gamma * V(final observation)`` added where the episode
    was cut by the time limit (``truncated`` and not ``terminated``): the task would have gone on,
    so the return does not end there. GAE then treats the step as the episode's last (``dones``
    = terminated | truncated) and its next value as 0, which with this reward is the same as
    bootstrapping from V(s_T), while the next observation stays the new episode's first. A
    terminated step (STOP, success) keeps its reward: its true future is 0. ``final_values`` [N]
    are read only where truncated (others may be anything, e.g. NaN); ``gamma`` may be per env
    ([N]: gamma ** the step's duration)."""
    cut = truncated.bool() & ~terminated.bool()
    return torch.where(cut, rewards + gamma * torch.nan_to_num(final_values), rewards)


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    last_value: torch.Tensor,
    gamma: float | torch.Tensor,
    gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(advantages [T, N], returns [T, N]) for the conventions of the module docstring.

    Pure: no input is modified. Computed in ``values``' dtype, on its device."""
    if values.dim() != 2:
        raise ValueError(f"values must be [T, N], got shape {tuple(values.shape)}")
    if rewards.shape != values.shape or dones.shape != values.shape:
        raise ValueError(f"rewards {tuple(rewards.shape)}, values {tuple(values.shape)} and "
                         f"dones {tuple(dones.shape)} must all be [T, N]")
    if last_value.shape != values.shape[1:]:
        raise ValueError(f"last_value must be [N] = {tuple(values.shape[1:])}, got {tuple(last_value.shape)}")
    gamma = torch.as_tensor(gamma, dtype=values.dtype, device=values.device)
    if gamma.dim() and gamma.shape != values.shape:
        raise ValueError(f"per-step gamma must be [T, N] = {tuple(values.shape)}, got {tuple(gamma.shape)}")
    if not bool(((gamma >= 0.0) & (gamma <= 1.0)).all()) or not 0.0 <= gae_lambda <= 1.0:
        raise ValueError(f"gamma and gae_lambda must lie in [0, 1], got {gamma.tolist()}, {gae_lambda}")
    gamma = gamma.expand_as(values)

    not_done = 1.0 - dones.to(values.dtype)
    rewards = rewards.to(values.dtype)
    next_values = torch.cat([values[1:], last_value.to(values.dtype).unsqueeze(0)])
    deltas = rewards + gamma * not_done * next_values - values

    advantages = torch.empty_like(values)
    running = torch.zeros_like(last_value, dtype=values.dtype)
    for t in range(values.shape[0] - 1, -1, -1):  # backwards: A_t needs A_{t+1}
        running = deltas[t] + gamma[t] * gae_lambda * not_done[t] * running
        advantages[t] = running
    return advantages, advantages + values
