import pytest
import torch

from beyond.rl.gae import compute_gae

# T = 3 steps, N = 2 envs, gamma = lambda = 0.5 (so the factors are easy by hand).
REWARDS = torch.tensor([[1.0, 0.0], [2.0, 0.0], [3.0, 1.0]])
VALUES = torch.tensor([[0.5, 1.0], [1.0, 1.0], [2.0, 1.0]])
DONES = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])  # env 0 ends at t=1, env 1 at t=2
LAST_VALUE = torch.tensor([4.0, 10.0])

# env 0 (done at t=1, so t=1 does not look at t=2; t=2 bootstraps from last_value 4):
#   t=2: delta = 3 + 0.5 * 4 - 2 = 3                  A = 3
#   t=1: delta = 2 + 0 - 1 = 1                        A = 1            (no carry over the done)
#   t=0: delta = 1 + 0.5 * 1 - 0.5 = 1                A = 1 + 0.25 * 1 = 1.25
# env 1 (done at t=2: last_value 10 is ignored):
#   t=2: delta = 1 + 0 - 1 = 0                        A = 0
#   t=1: delta = 0 + 0.5 * 1 - 1 = -0.5               A = -0.5
#   t=0: delta = 0 + 0.5 * 1 - 1 = -0.5               A = -0.5 + 0.25 * -0.5 = -0.625
EXPECTED_ADV = torch.tensor([[1.25, -0.625], [1.0, -0.5], [3.0, 0.0]])
EXPECTED_RET = EXPECTED_ADV + VALUES  # [[1.75, 0.375], [2, 0.5], [5, 1]]


def test_hand_computed_case():
    adv, ret = compute_gae(REWARDS, VALUES, DONES, LAST_VALUE, gamma=0.5, gae_lambda=0.5)
    torch.testing.assert_close(adv, EXPECTED_ADV)
    torch.testing.assert_close(ret, EXPECTED_RET)
    torch.testing.assert_close(ret, torch.tensor([[1.75, 0.375], [2.0, 0.5], [5.0, 1.0]]))


def test_bootstrap_uses_last_value_not_zeros():
    adv, _ = compute_gae(REWARDS, VALUES, DONES, LAST_VALUE, gamma=0.5, gae_lambda=0.5)
    adv_zero, _ = compute_gae(REWARDS, VALUES, DONES, torch.zeros(2), gamma=0.5, gae_lambda=0.5)
    # env 0 did not end at the last step: its final advantage is 3 with V(o_T) = 4, 1 with zeros
    assert adv[2, 0] == 3.0 and adv_zero[2, 0] == 1.0
    # env 1 did end there: its bootstrap is irrelevant
    torch.testing.assert_close(adv[:, 1], adv_zero[:, 1])


def test_bool_dones_and_no_dones_monte_carlo():
    # gamma = lambda = 1, no dones: A_t = sum of rewards from t + last_value - V_t
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[0.5], [0.25], [0.125]])
    adv, ret = compute_gae(r, v, torch.zeros(3, 1, dtype=torch.bool), torch.tensor([7.0]), 1.0, 1.0)
    torch.testing.assert_close(ret, torch.tensor([[13.0], [12.0], [10.0]]))
    torch.testing.assert_close(adv, ret - v)


def test_pure_and_shape_checks():
    inputs = [x.clone() for x in (REWARDS, VALUES, DONES, LAST_VALUE)]
    compute_gae(*inputs, gamma=0.9, gae_lambda=0.9)
    for a, b in zip(inputs, (REWARDS, VALUES, DONES, LAST_VALUE)):
        assert torch.equal(a, b)
    with pytest.raises(ValueError, match="last_value"):
        compute_gae(REWARDS, VALUES, DONES, torch.zeros(3), 0.9, 0.9)
    with pytest.raises(ValueError, match="T, N"):
        compute_gae(REWARDS[:2], VALUES, DONES, LAST_VALUE, 0.9, 0.9)
    with pytest.raises(ValueError, match="gamma"):
        compute_gae(REWARDS, VALUES, DONES, LAST_VALUE, 1.5, 0.9)


def test_a_truncated_episode_bootstraps_from_its_final_value_and_a_terminated_one_does_not():
    from beyond.rl.gae import bootstrap_truncations

    # A task that pays 1 a step forever, V = 1 / (1 - gamma) everywhere (the exact critic). A time
    # limit cuts the episode at step 1 (truncated); another env's episode really ends (terminated).
    gamma, lam, v = 0.9, 0.95, 10.0
    rewards = torch.ones(3, 2)
    values = torch.full((3, 2), v)
    terms = torch.tensor([[False, False], [False, True], [False, False]])
    truncs = torch.tensor([[False, False], [True, False], [False, False]])
    dones = terms | truncs
    fixed = torch.stack([bootstrap_truncations(rewards[t], terms[t], truncs[t], torch.full((2,), v), gamma)
                         for t in range(3)])
    assert fixed[1, 0] == 1 + gamma * v and fixed[1, 1] == 1  # terminated: no future
    adv, ret = compute_gae(fixed, values, dones, torch.full((2,), v), gamma, lam)
    # with the bootstrap the exact critic has zero advantage at every step of the cut episode
    assert torch.allclose(adv[:, 0], torch.zeros(3), atol=1e-6) and torch.allclose(ret[:, 0], values[:, 0])
    # without it, the truncation would read as a real end: a large negative advantage there
    naive, _ = compute_gae(rewards, values, dones, torch.full((2,), v), gamma, lam)
    assert naive[1, 0] == pytest.approx(1 - v)
    # a NaN final value where nothing was cut is ignored
    out = bootstrap_truncations(torch.ones(2), torch.tensor([True, False]), torch.tensor([True, False]),
                                torch.tensor([float("nan"), float("nan")]), gamma)
    assert torch.equal(out, torch.ones(2))


def test_steps_of_different_durations_are_discounted_by_gamma_to_their_length():
    # one env, two decisions: the first spans 3 simulator steps, the second 1
    gamma, lam = 0.9, 0.8
    rewards, values = torch.tensor([[1.0], [2.0]]), torch.tensor([[0.5], [0.25]])
    dones, last = torch.zeros(2, 1), torch.tensor([4.0])
    per_step = torch.tensor([[gamma ** 3], [gamma]])
    adv, ret = compute_gae(rewards, values, dones, last, per_step, lam)
    d1 = 2.0 + gamma * 4.0 - 0.25
    d0 = 1.0 + gamma ** 3 * 0.25 - 0.5
    assert adv[1, 0] == pytest.approx(d1) and adv[0, 0] == pytest.approx(d0 + gamma ** 3 * lam * d1)
    # a scalar gamma is the same as a tensor of it
    a1, _ = compute_gae(rewards, values, dones, last, gamma, lam)
    a2, _ = compute_gae(rewards, values, dones, last, torch.full((2, 1), gamma), lam)
    assert torch.allclose(a1, a2)
    with pytest.raises(ValueError, match="per-step gamma"):
        compute_gae(rewards, values, dones, last, torch.ones(3, 1), lam)


def test_the_storage_discounts_each_step_by_its_duration():
    from beyond.rl.ppo import PPOConfig
    from beyond.rl.rollout import RolloutStorage

    s = RolloutStorage(2, 1, {"x": ((), torch.long)}, (0,))
    s.reset({"x": torch.tensor([0])})
    s.insert(torch.tensor([0]), torch.zeros(1), torch.tensor([0.5]), torch.tensor([1.0]), torch.zeros(1),
             {"x": torch.tensor([1])}, durations=torch.tensor([3.0]))
    s.insert(torch.tensor([0]), torch.zeros(1), torch.tensor([0.25]), torch.tensor([2.0]), torch.zeros(1),
             {"x": torch.tensor([2])})
    config = PPOConfig(gamma=0.9, gae_lambda=0.8)
    s.compute_returns(torch.tensor([4.0]), config)
    expected, _ = compute_gae(s.rewards, s.values, torch.zeros(2, 1), torch.tensor([4.0]),
                              torch.tensor([[0.9 ** 3], [0.9]]), 0.8)
    assert torch.allclose(s.advantages, expected)
    s.after_update()
    with pytest.raises(ValueError, match="durations must be >= 1"):
        s.insert(torch.tensor([0]), torch.zeros(1), torch.zeros(1), torch.zeros(1), torch.zeros(1),
                 {"x": torch.tensor([0])}, durations=torch.tensor([0.0]))
