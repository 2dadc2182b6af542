"""End to end: rollout storage + GAE + ppo_update on the tiny recurrent corridor task."""

import pytest
import torch

from beyond.rl.ppo import PPOConfig, ppo_update, scheduled_lr
from beyond.rl.rollout import RolloutStorage
from tests.rl.corridor import OBS_SPEC, Corridor, TinyActorCritic, collect, rate

# tiny tensors: a second OpenMP thread only adds synchronisation, ~10x slower on a busy machine
pytestmark = pytest.mark.usefixtures("one_torch_thread")

NUM_ENVS, NUM_STEPS, HIDDEN = 16, 16, 32


def _setup(seed: int):
    torch.manual_seed(seed)
    policy = TinyActorCritic(HIDDEN)
    env = Corridor(NUM_ENVS, seed)
    storage = RolloutStorage(NUM_STEPS, NUM_ENVS, OBS_SPEC, (HIDDEN,))
    storage.reset(env.reset())
    return policy, env, storage


def _bootstrap(policy, storage, config):
    with torch.no_grad():
        last_value = policy.value(*storage.last_inputs())  # V of the observation after the last step
    storage.compute_returns(last_value, config)


def test_minibatch_replay_reproduces_the_rollout():
    """evaluate(batch) from batch["hidden"] with batch["masks"] gives back the rollout's own
    log-probabilities and values; wrong masks or a zero initial state would not."""
    policy, env, storage = _setup(0)
    config = PPOConfig()
    collect(policy, env, storage)
    _bootstrap(policy, storage, config)
    storage.after_update()  # second rollout: slot 0 now holds a non-zero recurrent state
    collect(policy, env, storage)
    _bootstrap(policy, storage, config)
    assert storage.hidden[0].abs().sum() > 0 and (storage.masks[1:] == 0).any()
    with torch.no_grad():
        for batch in storage.minibatches(2, torch.Generator().manual_seed(0)):
            logprob, _, values = policy.evaluate(batch)
            torch.testing.assert_close(logprob, batch["old_logprob"], atol=1e-5, rtol=0)
            torch.testing.assert_close(values, batch["old_values"], atol=1e-5, rtol=0)
            wrong_masks = policy.evaluate({**batch, "masks": torch.ones_like(batch["masks"])})[0]
            zero_hidden = policy.evaluate({**batch, "hidden": torch.zeros_like(batch["hidden"])})[0]
            assert (wrong_masks - batch["old_logprob"]).abs().max() > 1e-4
            assert (zero_hidden - batch["old_logprob"]).abs().max() > 1e-4


@pytest.mark.parametrize("preempt", [False, True], ids=["full", "preempted"])
def test_ppo_learns_the_corridor(preempt):
    updates = 40
    policy, env, storage = _setup(1)
    config = PPOConfig(lr=3e-3)  # habitat's settings otherwise: 2 epochs, 2 minibatches, linear decay
    optimizer = torch.optim.Adam(policy.parameters(), lr=config.lr, eps=1e-5)
    shuffle, lengths = torch.Generator().manual_seed(1), torch.Generator().manual_seed(2)
    for update in range(updates):
        # DD-PPO pre-emption: some rollouts stop early, never below a quarter of NUM_STEPS
        steps = int(torch.randint(NUM_STEPS // 4, NUM_STEPS + 1, (), generator=lengths)) if preempt else NUM_STEPS
        collect(policy, env, storage, steps)
        assert storage.steps_collected == steps
        _bootstrap(policy, storage, config)
        stats = ppo_update(policy.evaluate, policy.parameters(), optimizer, storage, config,
                           scheduled_lr(config, update / updates), shuffle, update)
        storage.after_update()
    assert stats["approx_kl"] < 0.1

    def trained(obs, h, masks):
        action, _, _, h = policy.act(obs, h, masks)
        return action, h

    gen = torch.Generator().manual_seed(5)

    def uniform(obs, h, masks):
        return torch.randint(0, 3, (obs["pos"].shape[0],), generator=gen), h

    random_success, random_return = rate(uniform)
    success, mean_return = rate(trained)  # sampled actions, not greedy
    assert random_success < 0.3 and random_return < 0.3  # about 0.14 and 0.12
    assert success > 0.9 and mean_return > 0.85  # the best return is 0.98
