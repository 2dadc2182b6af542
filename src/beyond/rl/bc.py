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

from beyond.rl.rollout import RolloutStorage

__all__ = ["bc_update"]


def bc_update(evaluate: Callable, parameters: Iterable[torch.nn.Parameter], optimizer: torch.optim.Optimizer,
              storage: RolloutStorage, epochs: int, minibatches: int, lr: float, max_grad_norm: float,
              value_coef: float, generator: torch.Generator | None = None, update_index: int = 0) -> dict:
    """``epochs`` passes of cross-entropy on the labels (``storage.actions``) plus ``value_coef``
    times the squared error of the critic to ``storage.returns`` (computed first); ``evaluate`` as
    for ``ppo_update``. A non-finite loss raises before the optimiser steps."""
    params = list(parameters)
    for group in optimizer.param_groups:
        group["lr"] = float(lr)
    totals, count = {"bc_loss": 0.0, "value_loss": 0.0}, 0
    for epoch in range(epochs):
        for mb, batch in enumerate(storage.minibatches(minibatches, generator)):
            logprob, _, values = evaluate(batch)
            nll = -logprob.mean()
            value_loss = 0.5 * (values - batch["returns"]).pow(2).mean()
            loss = nll + value_coef * value_loss
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = float(torch.nn.utils.clip_grad_norm_(params, max_grad_norm))
            if not (math.isfinite(loss.item()) and math.isfinite(grad_norm)):
                optimizer.zero_grad(set_to_none=True)
                raise FloatingPointError(f"non-finite behaviour-cloning loss at update {update_index}, epoch {epoch}, "
                                         f"minibatch {mb}: nll {nll.item():.4g}, value {value_loss.item():.4g}")
            optimizer.step()
            totals["bc_loss"] += nll.item()
            totals["value_loss"] += value_loss.item()
            if not batch["actions"].is_floating_point():  # discrete labels the policy gives > 0.5 (a density has none)
                share = float((logprob > math.log(0.5)).float().mean())
                totals["label_accuracy"] = totals.get("label_accuracy", 0.0) + share
            count += 1
    return {k: v / count for k, v in totals.items()} | {"lr": float(lr)}
