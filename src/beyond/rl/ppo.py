"""PPO (Schulman et al. 2017) with the clipped value loss of habitat-lab / CleanRL.

Defaults are habitat-lab's PointNav DD-PPO settings (SPEC.md section 8). One update:

    set_lr(optimizer, lr)                       # lr = scheduled_lr(config, progress)
    normalise advantages over the whole rollout (mean / std of this rank's collected steps)
    for epoch in range(epochs):
        for batch in storage.minibatches(minibatches):      # whole env sequences
            new_logprob, entropy, new_values = evaluate(batch)
            loss = ppo_loss(...); backward; clip the global grad norm to max_grad_norm
            refuse a non-finite loss or gradient norm (FloatingPointError, before step)
            optimizer.step()

The loss, every term a mean over the minibatch's samples:

    ratio        = exp(new_logprob - old_logprob)
    policy_loss  = -mean(min(ratio * A, clamp(ratio, 1 - clip, 1 + clip) * A))
    value_loss   = 0.5 * mean(max((V - R)^2, (V_old + clamp(V - V_old, -value_clip, value_clip) - R)^2))
                   (0.5 * mean((V - R)^2) when value_clip is None)
    loss         = policy_loss + value_coef * value_loss - entropy_coef * mean(entropy)

with A the (normalised) advantages, R the GAE returns, V_old the values of the rollout.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import torch

from beyond.rl.rollout import RolloutStorage

__all__ = ["PPOConfig", "ppo_loss", "scheduled_lr", "set_lr", "ppo_update", "Evaluate"]

# evaluate(batch) -> (new_logprob, entropy, new_values), each shaped like batch["old_logprob"]
Evaluate = Callable[[dict], tuple[torch.Tensor, torch.Tensor, torch.Tensor]]

ADV_EPS = 1e-8  # keeps the normalisation finite when every advantage is equal
LOG_RATIO_LIMIT = 20.0  # |log(new / old)| is bounded by this before the exp (see ppo_loss)
LR_DECAYS = ("linear", "none")


@dataclass(frozen=True)
class PPOConfig:
    clip: float = 0.2
    value_clip: float | None = 0.2  # None: no value clipping
    value_coef: float = 0.5
    entropy_coef: float = 0.01
    lr: float = 2.5e-4
    epochs: int = 2
    minibatches: int = 2  # groups of whole env sequences; at most the number of envs
    max_grad_norm: float = 0.5
    gamma: float = 0.99
    gae_lambda: float = 0.95
    normalize_advantages: bool = True
    lr_decay: str = "linear"  # "linear": lr * (1 - progress), to 0 at the end; "none": constant

    def __post_init__(self):
        def bad(name: str, need: str):
            raise ValueError(f"PPOConfig.{name} must be {need}, got {getattr(self, name)!r}")

        def number(name: str) -> float:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                bad(name, "a finite number")
            return v

        for name in ("clip", "lr", "max_grad_norm"):
            if not number(name) > 0:
                bad(name, "> 0")
        if self.value_clip is not None and not number("value_clip") > 0:
            bad("value_clip", "> 0 or None")
        for name in ("value_coef", "entropy_coef"):
            if not number(name) >= 0:
                bad(name, ">= 0")
        for name in ("gamma", "gae_lambda"):
            if not 0 <= number(name) <= 1:
                bad(name, "in [0, 1]")
        for name in ("epochs", "minibatches"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                bad(name, "an integer >= 1")
        if not isinstance(self.normalize_advantages, bool):
            bad("normalize_advantages", "a bool")
        if self.lr_decay not in LR_DECAYS:
            bad("lr_decay", f"one of {LR_DECAYS}")


def ppo_loss(
    new_logprob: torch.Tensor,
    old_logprob: torch.Tensor,
    advantages: torch.Tensor,
    new_values: torch.Tensor,
    old_values: torch.Tensor,
    returns: torch.Tensor,
    entropy: torch.Tensor,
    config: PPOConfig,
) -> tuple[torch.Tensor, dict[str, float]]:
    """(loss, stats) for one minibatch, as in the module docstring; all inputs the same shape.

    stats (floats): loss, policy_loss, value_loss (with its 0.5, before value_coef), entropy,
    approx_kl (the (ratio - 1) - log ratio estimator) and clip_fraction (|ratio - 1| > clip)."""
    shape = old_logprob.shape
    for name, x in (("new_logprob", new_logprob), ("advantages", advantages), ("new_values", new_values),
                    ("old_values", old_values), ("returns", returns), ("entropy", entropy)):
        if x.shape != shape:  # a [B, 1] against a [B] would silently broadcast to [B, B]
            raise ValueError(f"{name} has shape {tuple(x.shape)}, old_logprob {tuple(shape)}: they must match")

    # An action the rollout drew at a vanishing probability (old log-probability near -100) that
    # the updated policy now likes has a ratio of e^90 = inf, and inf times an advantage of exactly
    # 0 is NaN: the ObjectNav baseline stopped on one at update 1735. Beyond e^20, far outside the
    # clip range, such a sample adds a bounded loss and no gradient.
    log_ratio = (new_logprob - old_logprob).clamp(-LOG_RATIO_LIMIT, LOG_RATIO_LIMIT)
    ratio = log_ratio.exp()
    surrogate = torch.min(ratio * advantages, ratio.clamp(1.0 - config.clip, 1.0 + config.clip) * advantages)
    policy_loss = -surrogate.mean()

    value_error = (new_values - returns).pow(2)
    if config.value_clip is not None:
        # the critic may not move further than value_clip from the rollout's values, unless
        # that is worse for it: the max keeps the more pessimistic of the two errors
        clipped = old_values + (new_values - old_values).clamp(-config.value_clip, config.value_clip)
        value_error = torch.max(value_error, (clipped - returns).pow(2))
    value_loss = 0.5 * value_error.mean()

    entropy_mean = entropy.mean()
    loss = policy_loss + config.value_coef * value_loss - config.entropy_coef * entropy_mean

    with torch.no_grad():
        approx_kl = ((ratio - 1.0) - log_ratio).mean()
        clip_fraction = ((ratio - 1.0).abs() > config.clip).float().mean()
    stats = {"loss": loss, "policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy_mean,
             "approx_kl": approx_kl, "clip_fraction": clip_fraction}
    return loss, {k: float(v.detach()) for k, v in stats.items()}


def scheduled_lr(config: PPOConfig, progress: float) -> float:
    """The learning rate at ``progress`` in [0, 1] = the fraction of training done (e.g.
    update / num_updates): config.lr * (1 - progress) for "linear", config.lr for "none"."""
    if not 0.0 <= progress <= 1.0:
        raise ValueError(f"progress must lie in [0, 1], got {progress}")
    return config.lr * (1.0 - progress) if config.lr_decay == "linear" else config.lr


def set_lr(optimizer: torch.optim.Optimizer, lr: float) -> None:
    """Set every parameter group's learning rate to ``lr``."""
    if not (math.isfinite(lr) and lr >= 0):
        raise ValueError(f"lr must be a finite number >= 0, got {lr}")
    for group in optimizer.param_groups:
        if isinstance(group["lr"], torch.Tensor):  # tensor lr (capturable / fused optimisers)
            group["lr"].fill_(lr)
        else:
            group["lr"] = float(lr)


def minibatch_epochs(evaluate: Evaluate, parameters: Iterable[torch.nn.Parameter], optimizer: torch.optim.Optimizer,
                     storage: RolloutStorage, loss_fn, *, epochs: int, minibatches: int, lr: float,
                     max_grad_norm: float, what: str, generator: torch.Generator | None = None,
                     update_index: int = 0) -> dict[str, float]:
    """The loop every update shares (PPO's, behaviour cloning's): ``epochs`` passes over
    ``storage.minibatches``, each ``loss, stats = loss_fn(batch, evaluate(batch))``, backward, the
    global grad norm clipped to ``max_grad_norm``, a finiteness check, an optimiser step at ``lr``.
    Returns the mean stats, with grad_norm (before clipping) and lr.

    A non-finite loss or gradient norm raises FloatingPointError naming ``what``, update_index,
    the epoch and the minibatch; optimizer.step is then not called, so parameters and optimiser
    state stay as they were. The check comes after backward so that under
    DistributedDataParallel every rank finishes the gradient all-reduce (which spreads a NaN to
    all of them) and they all raise together instead of some waiting forever."""
    params = list(parameters)
    set_lr(optimizer, lr)  # the configured (scheduled) lr, every update (SPEC.md 6.6)
    totals: dict[str, float] = {}
    count = 0
    for epoch in range(epochs):
        for mb, batch in enumerate(storage.minibatches(minibatches, generator)):
            loss, stats = loss_fn(batch, evaluate(batch))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = float(torch.nn.utils.clip_grad_norm_(params, max_grad_norm))
            loss_value = float(loss.detach())
            if not (math.isfinite(loss_value) and math.isfinite(grad_norm)):
                optimizer.zero_grad(set_to_none=True)  # leave no NaN gradient behind either
                kind = "loss" if not math.isfinite(loss_value) else "gradient norm"
                detail = ", ".join(f"{k} {v:.4g}" for k, v in stats.items())
                raise FloatingPointError(f"non-finite {what} {kind} at update {update_index}, epoch {epoch}, "
                                         f"minibatch {mb}: {detail}, grad_norm {grad_norm:.4g}")
            optimizer.step()
            stats["grad_norm"] = grad_norm
            for k, v in stats.items():
                totals[k] = totals.get(k, 0.0) + v
            count += 1
    return {k: v / count for k, v in totals.items()} | {"lr": float(lr)}


def ppo_update(
    evaluate: Evaluate,
    parameters: Iterable[torch.nn.Parameter],
    optimizer: torch.optim.Optimizer,
    storage: RolloutStorage,
    config: PPOConfig,
    lr: float,
    generator: torch.Generator | None = None,
    update_index: int = 0,
) -> dict[str, float]:
    """One PPO update on a storage whose returns are computed; returns the mean stats over the
    epochs x minibatches (``ppo_loss``'s, plus grad_norm before clipping, and lr).

    ``evaluate(batch)`` gets a ``RolloutStorage.minibatches`` batch and returns (new_logprob,
    entropy, new_values) under the current parameters, each shaped like batch["old_logprob"]
    ([T'*n], time-major). ``parameters``: those whose global grad norm is clipped (the model's).
    ``generator``: the CPU generator that shuffles envs into minibatches. A non-finite loss or
    gradient norm raises FloatingPointError before the optimiser steps (``minibatch_epochs``)."""
    adv = storage.advantages[:storage.steps_collected]
    # per batch (this rank's whole rollout), as habitat-lab: stable even for small minibatches
    adv_mean, adv_std = adv.mean(), adv.std(correction=0)

    def loss_fn(batch, outputs):
        new_logprob, entropy, new_values = outputs
        advantages = batch["advantages"]
        if config.normalize_advantages:
            advantages = (advantages - adv_mean) / (adv_std + ADV_EPS)
        return ppo_loss(new_logprob, batch["old_logprob"], advantages, new_values, batch["old_values"],
                        batch["returns"], entropy, config)

    return minibatch_epochs(evaluate, parameters, optimizer, storage, loss_fn, epochs=config.epochs,
                            minibatches=config.minibatches, lr=lr, max_grad_norm=config.max_grad_norm, what="PPO",
                            generator=generator, update_index=update_index)
