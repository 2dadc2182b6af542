"""Behaviour cloning from the greedy oracle (DAgger), the warm start of a PPO run.

The rollout is collected as for PPO, but the storage's ``actions`` hold the oracle's action at
each step (the label) while the envs execute the oracle's with probability ``beta`` and the
policy's otherwise (DAgger: the policy learns to recover from the states its own mistakes lead
to). The update maximises the log-likelihood of the labels over whole sequences and regresses the
critic on the rollout's returns, so that PPO starts with a value function that fits.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import torch

from beyond.rl.ppo import minibatch_epochs
from beyond.rl.rollout import RolloutStorage

__all__ = ["bc_update"]


def bc_update(evaluate: Callable, parameters: Iterable[torch.nn.Parameter], optimizer: torch.optim.Optimizer,
              storage: RolloutStorage, epochs: int, minibatches: int, lr: float, max_grad_norm: float,
              value_coef: float, generator: torch.Generator | None = None, update_index: int = 0) -> dict:
    """``epochs`` passes of cross-entropy on the labels (``storage.actions``) plus ``value_coef``
    times the squared error of the critic to ``storage.returns`` (computed first); ``evaluate`` as
    for ``ppo_update``, whose loop it shares (``minibatch_epochs``: a non-finite loss raises
    before the optimiser steps)."""

    def loss_fn(batch, outputs):
        logprob, _, values = outputs
        nll = -logprob.mean()
        value_loss = 0.5 * (values - batch["returns"]).pow(2).mean()
        stats = {"bc_loss": nll.item(), "value_loss": value_loss.item()}
        if not batch["actions"].is_floating_point():  # discrete labels the policy gives > 0.5 (a density has none)
            stats["label_accuracy"] = float((logprob > math.log(0.5)).float().mean())
        return nll + value_coef * value_loss, stats

    return minibatch_epochs(evaluate, parameters, optimizer, storage, loss_fn, epochs=epochs, minibatches=minibatches,
                            lr=lr, max_grad_norm=max_grad_norm, what="behaviour-cloning", generator=generator,
                            update_index=update_index)
