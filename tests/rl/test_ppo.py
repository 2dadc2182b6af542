import math

import pytest
import torch
from torch import nn

from beyond.rl.ppo import PPOConfig, ppo_loss, ppo_update, scheduled_lr, set_lr
from beyond.rl.rollout import RolloutStorage

# Five samples, clip 0.2 (the default). ratio = exp(new - old):
#   s0 ratio 1.5, A +1: min(1.5, 1.2) = 1.2   clipped (no gradient)
#   s1 ratio 0.5, A +1: min(0.5, 0.8) = 0.5   unclipped: the pessimistic side
#   s2 ratio 1.5, A -1: min(-1.5, -1.2) = -1.5 unclipped
#   s3 ratio 0.5, A -1: min(-0.5, -0.8) = -0.8 clipped (no gradient)
#   s4 ratio 1.0, A +2: 2
# policy_loss = -(1.2 + 0.5 - 1.5 - 0.8 + 2) / 5 = -0.28; clip_fraction = 4 / 5.
RATIO = torch.tensor([1.5, 0.5, 1.5, 0.5, 1.0])
OLD_LOGPROB = torch.tensor([-1.0, -2.0, -0.5, -1.5, -3.0])
ADV = torch.tensor([1.0, 1.0, -1.0, -1.0, 2.0])
# Values, value_clip 0.2: (V - R)^2 vs (V_old + clamp(V - V_old, +-0.2) - R)^2
#   s0 old 0, V 1,   R 1: 0    vs (0.2 - 1)^2 = 0.64 -> 0.64
#   s1 old 0, V 1,   R 0: 1    vs 0.2^2 = 0.04       -> 1
#   s2 old 0, V 0.1, R 1: 0.81 vs 0.81 (inside)      -> 0.81
#   s3 old 1, V 0,   R 0: 0    vs 0.8^2 = 0.64       -> 0.64
#   s4 old 0, V 0,   R 0: 0                          -> 0
# value_loss = 0.5 * 3.09 / 5 = 0.309 (0.5 * 1.81 / 5 = 0.181 without clipping)
OLD_V = torch.tensor([0.0, 0.0, 0.0, 1.0, 0.0])
NEW_V = torch.tensor([1.0, 1.0, 0.1, 0.0, 0.0])
RET = torch.tensor([1.0, 0.0, 1.0, 0.0, 0.0])
ENTROPY = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0])  # mean 3


def _loss(config, new_logprob=None):
    new_logprob = OLD_LOGPROB + RATIO.log() if new_logprob is None else new_logprob
    return ppo_loss(new_logprob, OLD_LOGPROB, ADV, NEW_V, OLD_V, RET, ENTROPY, config)


def test_ppo_loss_hand_computed():
    loss, stats = _loss(PPOConfig())
    assert stats["policy_loss"] == pytest.approx(-0.28)
    assert stats["value_loss"] == pytest.approx(0.309)
    assert stats["entropy"] == pytest.approx(3.0)
    assert stats["clip_fraction"] == pytest.approx(0.8)
    # approx_kl = mean((r - 1) - log r): 2 (0.5 - log 1.5) + 2 (-0.5 + log 2), over 5
    assert stats["approx_kl"] == pytest.approx((2 * (0.5 - math.log(1.5)) + 2 * (-0.5 + math.log(2))) / 5)
    # loss = -0.28 + 0.5 * 0.309 - 0.01 * 3
    assert float(loss) == pytest.approx(-0.1555) and stats["loss"] == pytest.approx(-0.1555)

    loss, stats = _loss(PPOConfig(value_clip=None))
    assert stats["value_loss"] == pytest.approx(0.181)
    assert float(loss) == pytest.approx(-0.28 + 0.5 * 0.181 - 0.03)

    _, stats = _loss(PPOConfig(value_coef=2.0, entropy_coef=0.1))
    assert stats["loss"] == pytest.approx(-0.28 + 2.0 * 0.309 - 0.1 * 3)


def test_a_vanishing_old_probability_gives_a_finite_loss():
    # old log-probability -100 (an action drawn at probability ~e^-100), new -5: ratio e^95 = inf
    # unbounded, and inf * 0 (a zero advantage) is NaN
    new = torch.tensor([-5.0, -5.0, -1.0], requires_grad=True)
    old = torch.tensor([-100.0, -100.0, -1.0])
    adv = torch.tensor([0.0, -1.0, 1.0])
    v = torch.zeros(3)
    loss, stats = ppo_loss(new, old, adv, v, v, v, torch.ones(3), PPOConfig())
    assert math.isfinite(stats["loss"]) and math.isfinite(stats["approx_kl"])
    loss.backward()
    assert torch.isfinite(new.grad).all()
    # the negative-advantage sample is still penalised by its (bounded) ratio: e^20 / 3
    assert stats["policy_loss"] == pytest.approx(-(0.0 - math.exp(20.0) + 1.0) / 3, rel=1e-5)


def test_clipped_samples_get_no_policy_gradient():
    new_logprob = (OLD_LOGPROB + RATIO.log()).requires_grad_()
    loss, _ = _loss(PPOConfig(value_coef=0.0, entropy_coef=0.0), new_logprob)
    loss.backward()
    # d/dlogp of -ratio * A / 5 = -ratio * A / 5 where unclipped, 0 where clipped
    torch.testing.assert_close(new_logprob.grad, torch.tensor([0.0, -0.1, 0.3, 0.0, -0.4]))


def test_ppo_loss_refuses_mismatched_shapes():
    with pytest.raises(ValueError, match="new_values"):
        ppo_loss(OLD_LOGPROB, OLD_LOGPROB, ADV, NEW_V.unsqueeze(1), OLD_V, RET, ENTROPY, PPOConfig())


@pytest.mark.parametrize("field, value", [("clip", 0.0), ("value_clip", -1.0), ("lr", float("nan")),
                                          ("epochs", 0), ("minibatches", 1.5), ("gamma", 1.1),
                                          ("gae_lambda", -0.1), ("lr_decay", "cosine"), ("max_grad_norm", 0),
                                          ("entropy_coef", -0.01), ("normalize_advantages", 1), ("epochs", True)])
def test_config_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"PPOConfig.{field} "):
        PPOConfig(**{field: value})


def test_config_defaults_are_habitat_ddppo():
    c = PPOConfig()
    assert (c.clip, c.value_clip, c.value_coef, c.entropy_coef, c.lr, c.epochs, c.minibatches, c.max_grad_norm,
            c.gamma, c.gae_lambda, c.normalize_advantages, c.lr_decay) == (
        0.2, 0.2, 0.5, 0.01, 2.5e-4, 2, 2, 0.5, 0.99, 0.95, True, "linear")


def test_scheduled_lr():
    c = PPOConfig(lr=2.5e-4)
    assert [scheduled_lr(c, p) for p in (0.0, 0.5, 1.0)] == pytest.approx([2.5e-4, 1.25e-4, 0.0])
    assert scheduled_lr(PPOConfig(lr=1e-3, lr_decay="none"), 0.7) == 1e-3
    with pytest.raises(ValueError, match="progress"):
        scheduled_lr(c, 1.5)


# -- ppo_update on a tiny non-recurrent linear policy ----------------------------------------
T, N = 4, 4


class Linear(nn.Module):
    def __init__(self):
        super().__init__()
        torch.manual_seed(0)
        self.pi, self.v = nn.Linear(3, 2), nn.Linear(3, 1)

    def evaluate(self, batch):
        x = batch["obs"]["x"]
        dist = torch.distributions.Categorical(logits=self.pi(x))
        return dist.log_prob(batch["actions"]), dist.entropy(), self.v(x).squeeze(1)


def _filled_storage(policy, config):
    g = torch.Generator().manual_seed(1)
    s = RolloutStorage(T, N, {"x": ((3,), torch.float32)}, hidden_shape=(0,))
    s.reset({"x": torch.randn(N, 3, generator=g)})
    with torch.no_grad():
        for _ in range(T):
            x = s.last_inputs()[0]["x"]
            dist = torch.distributions.Categorical(logits=policy.pi(x))
            a = torch.randint(0, 2, (N,), generator=g)
            s.insert(a, dist.log_prob(a), policy.v(x).squeeze(1), torch.randn(N, generator=g),
                     torch.rand(N, generator=g) < 0.3, {"x": torch.randn(N, 3, generator=g)})
        s.compute_returns(policy.v(s.last_inputs()[0]["x"]).squeeze(1), config)
    return s


def test_update_uses_the_given_lr():
    # one epoch of one minibatch: a single Adam step, which moves a parameter by about lr (its
    # first step is lr * g / |g|), so the step size shows which lr the optimiser used
    config = PPOConfig(lr=0.05, lr_decay="linear", epochs=1, minibatches=1)
    policy = Linear()
    optimizer = torch.optim.Adam(policy.parameters(), lr=0.0)  # a stale lr that must be replaced
    storage = _filled_storage(policy, config)
    before = [p.detach().clone() for p in policy.parameters()]
    lr = scheduled_lr(config, 0.5)
    stats = ppo_update(policy.evaluate, policy.parameters(), optimizer, storage, config, lr,
                       torch.Generator().manual_seed(0), update_index=3)
    assert all(g["lr"] == pytest.approx(0.025) for g in optimizer.param_groups)
    assert stats["lr"] == pytest.approx(0.025)
    moved = max(float((p.detach() - b).abs().max()) for p, b in zip(policy.parameters(), before))
    assert moved == pytest.approx(0.025, rel=1e-3)
    for key in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "grad_norm", "loss"):
        assert math.isfinite(stats[key])


def test_set_lr_all_groups():
    a, b = nn.Parameter(torch.zeros(1)), nn.Parameter(torch.zeros(1))
    opt = torch.optim.SGD([{"params": [a], "lr": 1.0}, {"params": [b], "lr": 2.0}])
    set_lr(opt, 0.125)
    assert [g["lr"] for g in opt.param_groups] == [0.125, 0.125]
    with pytest.raises(ValueError):
        set_lr(opt, float("nan"))


def test_nan_loss_raises_before_step_and_leaves_parameters():
    config = PPOConfig()
    policy = Linear()
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)
    storage = _filled_storage(policy, config)
    before = {k: v.clone() for k, v in policy.state_dict().items()}

    def evaluate(batch):
        logprob, entropy, values = policy.evaluate(batch)
        return logprob, entropy, values * float("nan")  # a critic gone NaN

    with pytest.raises(FloatingPointError, match=r"non-finite PPO loss at update 7, epoch 0, minibatch 0"):
        ppo_update(evaluate, policy.parameters(), optimizer, storage, config, 1e-3, update_index=7)
    for k, v in policy.state_dict().items():
        assert torch.equal(v, before[k]), k
    assert not optimizer.state  # Adam never stepped
    assert all(p.grad is None for p in policy.parameters())


def test_nan_in_an_unwritten_slot_would_be_refused():
    """The SPEC 6.6 bug, staged: a bootstrap read from an unwritten slot is NaN here, not 0."""
    config = PPOConfig()
    policy = Linear()
    storage = _filled_storage(policy, config)
    assert storage.masks[T].sum() > 0  # some env was not done at the last step: it bootstraps
    storage.compute_returns(torch.full((N,), float("nan")), config)  # as if read from nowhere
    # an env not done at the last step now has NaN advantages: the update refuses it
    with pytest.raises(FloatingPointError, match="update 0"):
        ppo_update(policy.evaluate, policy.parameters(), torch.optim.SGD(policy.parameters(), lr=0.1),
                   storage, config, 0.1)
