"""Rollout storage for a recurrent actor-critic over N vectorised environments (habitat-lab style).

Slots, for a rollout of at most T steps (``num_steps``) in N envs (``num_envs``):

- ``obs[k]`` [T+1, N, *shape], each key in its own dtype (uint8 images stay uint8);
- ``hidden`` [T+1, N, *hidden_shape]: the recurrent state the policy is handed at step t,
  *before* it is zeroed by the mask (the policy multiplies it by ``masks[t]``);
- ``masks`` [T+1, N] float: 0 where observation t is the first of an episode, else 1
  (``masks[t+1] = 1 - dones[t]``);
- ``actions`` [T, N, *action_shape], ``logprobs``, ``values``, ``rewards`` [T, N]: what the
  policy did at step t from (obs[t], hidden[t], masks[t]), and the reward it got;
- ``durations`` [T, N]: how many time units step t lasted (1, or the simulator steps a global
  decision spanned): ``compute_returns`` discounts it by gamma ** duration;
- ``advantages``, ``returns`` [T, N]: filled by ``compute_returns``.

Slot t+1 of obs / hidden / masks is written by the ``insert`` of step t; slot 0 by ``reset``
(once, at the start of training) or by ``after_update`` (the last slot of the previous rollout).

A rollout's life::

    storage.reset(first_obs)                          # once
    for update in ...:
        while storage.step < T (and not pre-empted):
            action, logprob, value, next_hidden = policy.sample(*storage.last_inputs(), generator)
            next_obs, reward, done = envs.step(action)    # auto-reset: next_obs of a done env
            storage.insert(action, logprob, value, reward, done, next_obs, next_hidden)
        with torch.no_grad():
            _, last_value, _ = policy(*storage.last_inputs())   # V(o_n), the observed o_n
        storage.compute_returns(last_value, config)
        ppo_update(...)                               # iterates storage.minibatches(...)
        storage.after_update()

Variable rollout length (DD-PPO pre-emption): a rank may stop inserting after
``steps_collected`` = n < T steps (the trainer enforces n >= T / 4). ``compute_returns``,
``minibatches`` and ``after_update`` then use steps 0..n-1 and slot n only; the slots beyond are
never read. The number of minibatches does not depend on n (they split envs, not time), so every
rank makes the same number of backward passes, as DistributedDataParallel requires.

Unwritten float slots hold NaN, refilled by ``after_update``: reading one by mistake (the
original code bootstrapped from an unwritten slot, SPEC.md 6.6) poisons the loss, which
``ppo_update`` refuses, instead of silently training on zeros.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING

import torch

from beyond.rl.gae import compute_gae

if TYPE_CHECKING:
    from beyond.rl.ppo import PPOConfig

__all__ = ["RolloutStorage", "ObsSpec"]

ObsSpec = Mapping[str, tuple[tuple[int, ...], torch.dtype]]  # key -> (per-env shape, dtype)


def _write(dst: torch.Tensor, src, name: str) -> None:
    """dst.copy_(src) after checking the shape, and refusing float -> integer truncation."""
    src = torch.as_tensor(src)
    if src.shape != dst.shape:
        raise ValueError(f"{name} must have shape {tuple(dst.shape)}, got {tuple(src.shape)}")
    if src.is_floating_point() and not dst.is_floating_point():
        raise TypeError(f"{name}: {src.dtype} values into {dst.dtype} storage would be truncated")
    dst.copy_(src)


class RolloutStorage:
    """Preallocated rollout buffers (see the module docstring for the slot conventions).

    ``obs_spec``: {key: (per-env shape, dtype)}; ``hidden_shape``: per-env recurrent state, e.g.
    (hidden,) or (layers, hidden); (0,) for a policy without one. ``action_shape`` () with
    ``action_dtype`` torch.long for a discrete action, (2,) with torch.float32 for a 2-D
    Gaussian one."""

    def __init__(
        self,
        num_steps: int,
        num_envs: int,
        obs_spec: ObsSpec,
        hidden_shape: tuple[int, ...],
        action_shape: tuple[int, ...] = (),
        action_dtype: torch.dtype = torch.long,
        device: torch.device | str = "cpu",
        hidden_dtype: torch.dtype = torch.float32,
    ):
        if num_steps < 1 or num_envs < 1:
            raise ValueError(f"num_steps and num_envs must be >= 1, got {num_steps}, {num_envs}")
        if not obs_spec:
            raise ValueError("obs_spec must name at least one observation")
        T, N = self.num_steps, self.num_envs = int(num_steps), int(num_envs)
        self.device = torch.device(device)
        self.hidden_shape, self.action_shape = tuple(hidden_shape), tuple(action_shape)

        def zeros(*shape, dtype=torch.float32):
            return torch.zeros(shape, dtype=dtype, device=self.device)

        self.obs = {k: zeros(T + 1, N, *shape, dtype=dtype) for k, (shape, dtype) in obs_spec.items()}
        self.hidden = zeros(T + 1, N, *self.hidden_shape, dtype=hidden_dtype)
        self.masks = zeros(T + 1, N)  # 0 at slot 0: every env starts an episode
        self.actions = zeros(T, N, *self.action_shape, dtype=action_dtype)
        self.logprobs, self.values, self.rewards = zeros(T, N), zeros(T, N), zeros(T, N)
        self.durations = torch.ones(T, N, device=self.device)
        self.advantages, self.returns = zeros(T, N), zeros(T, N)
        self.step = 0  # steps inserted in this rollout; slot `step` holds the next policy input
        self._returns_ready = False
        self._poison()

    @property
    def steps_collected(self) -> int:
        return self.step

    def _poison(self) -> None:
        for buf in (self.logprobs, self.values, self.rewards, self.advantages, self.returns):
            buf.fill_(float("nan"))

    def reset(self, obs: Mapping[str, torch.Tensor], hidden: torch.Tensor | None = None,
              masks: torch.Tensor | None = None) -> None:
        """Start from scratch: slot 0 <- the envs' first observations; hidden defaults to zeros,
        masks to zeros (every env at the start of an episode)."""
        self._write_slot(0, obs, hidden, masks)
        if masks is None:
            self.masks[0].zero_()
        self.step, self._returns_ready = 0, False
        self._poison()

    def _write_slot(self, slot: int, obs, hidden, masks) -> None:
        if set(obs) != set(self.obs):
            raise KeyError(f"observation keys {sorted(obs)} differ from the storage's {sorted(self.obs)}")
        if hidden is None and slot > 0 and self.hidden[slot].numel():
            raise ValueError("next_hidden is required: the storage has a recurrent state")
        for k, buf in self.obs.items():
            _write(buf[slot], obs[k], f"obs[{k!r}]")
        if hidden is None:
            self.hidden[slot].zero_()
        else:
            _write(self.hidden[slot], hidden, "hidden")
        if masks is not None:
            _write(self.masks[slot], masks, "masks")

    def insert(self, actions, logprobs, values, rewards, dones, next_obs: Mapping[str, torch.Tensor],
               next_hidden: torch.Tensor | None = None, durations=None) -> None:
        """Record step t = ``self.step``: the policy's ``actions`` [N, *action_shape],
        ``logprobs`` [N] and ``values`` [N] computed from slot t; the env's ``rewards`` [N] and
        ``dones`` [N] (the episode ended with this action); ``next_obs`` the observation after it
        (a done env's first observation of its next episode) and ``next_hidden`` the policy's new
        recurrent state, both into slot t+1; ``durations`` [N] the step's length in time units
        (default 1)."""
        t = self.step
        if t >= self.num_steps:
            raise RuntimeError(f"rollout full: {self.num_steps} steps already inserted; call after_update()")
        _write(self.actions[t], actions, "actions")
        _write(self.logprobs[t], logprobs, "logprobs")
        _write(self.values[t], values, "values")
        _write(self.rewards[t], rewards, "rewards")
        if durations is None:
            self.durations[t].fill_(1.0)
        else:
            d = torch.as_tensor(durations, dtype=torch.float32)
            if not bool((d >= 1).all()):
                raise ValueError(f"durations must be >= 1, got {d.tolist()}")
            _write(self.durations[t], d, "durations")
        dones = torch.as_tensor(dones)
        if dones.shape != (self.num_envs,):
            raise ValueError(f"dones must have shape ({self.num_envs},), got {tuple(dones.shape)}")
        self._write_slot(t + 1, next_obs, next_hidden, 1.0 - dones.to(torch.float32))
        self.step = t + 1
        self._returns_ready = False

    def last_inputs(self) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
        """(obs, hidden, masks) of slot ``step``: the policy's next input, and the observation to
        compute the bootstrap value from. Views, [N, ...]."""
        t = self.step
        return {k: v[t] for k, v in self.obs.items()}, self.hidden[t], self.masks[t]

    def compute_returns(self, last_value: torch.Tensor, config: PPOConfig) -> None:
        """GAE over the collected steps; ``last_value`` [N] = V(obs[steps_collected]), see
        ``beyond.rl.gae``. Uses ``config.gae_lambda`` and ``config.gamma`` ** the steps' durations."""
        n = self.step
        if n == 0:
            raise RuntimeError("compute_returns() on an empty rollout: insert at least one step")
        gamma = config.gamma ** self.durations[:n]
        adv, ret = compute_gae(self.rewards[:n], self.values[:n], 1.0 - self.masks[1:n + 1],
                               torch.as_tensor(last_value, device=self.device), gamma, config.gae_lambda)
        self.advantages[:n], self.returns[:n] = adv, ret
        self._returns_ready = True

    def minibatches(self, num_minibatches: int, generator: torch.Generator | None = None
                    ) -> Iterator[dict]:
        """Split the N envs at random (``generator``, a CPU one) into ``num_minibatches`` groups
        of whole sequences (sizes differ by at most one) and yield, per group of n envs over the
        collected steps T' = ``steps_collected``:

        - ``obs``: {key: [T'*n, *shape]} in the storage dtype, time-major (row t*n + i = step t
          of the group's env i), as an encoder wants it;
        - ``hidden`` [n, *hidden_shape]: the state before step 0; ``masks`` [T', n];
        - ``actions`` [T'*n, *action_shape]; ``old_logprob``, ``old_values``, ``returns``,
          ``advantages`` (not normalised) [T'*n];
        - ``env_ids`` [n] (long, CPU): which envs of the storage the group holds.

        ``.view(T', n, ...)`` recovers the sequence layout of any flattened entry."""
        if not self._returns_ready:
            raise RuntimeError("minibatches() before compute_returns(): the advantages are not computed")
        if not 1 <= num_minibatches <= self.num_envs:
            raise ValueError(f"num_minibatches must be in [1, num_envs={self.num_envs}], got {num_minibatches}")
        n = self.step
        for env_ids in torch.randperm(self.num_envs, generator=generator).tensor_split(num_minibatches):
            idx = env_ids.to(self.device)

            def seq(x: torch.Tensor) -> torch.Tensor:
                return x[:n].index_select(1, idx).flatten(0, 1)

            yield {
                "obs": {k: seq(v) for k, v in self.obs.items()},
                "hidden": self.hidden[0].index_select(0, idx),
                "masks": self.masks[:n].index_select(1, idx),
                "actions": seq(self.actions),
                "old_logprob": seq(self.logprobs),
                "old_values": seq(self.values),
                "returns": seq(self.returns),
                "advantages": seq(self.advantages),
                "env_ids": env_ids,
            }

    def after_update(self) -> None:
        """Carry slot ``steps_collected`` (last observation, hidden state, mask) to slot 0 and
        start an empty rollout."""
        n = self.step
        for v in self.obs.values():
            v[0].copy_(v[n])
        self.hidden[0].copy_(self.hidden[n])
        self.masks[0].copy_(self.masks[n])
        self.step, self._returns_ready = 0, False
        self._poison()
