import pytest
import torch

from beyond.rl.gae import compute_gae
from beyond.rl.ppo import PPOConfig
from beyond.rl.rollout import RolloutStorage

T, N, H = 4, 6, 3
SPEC = {"img": ((2, 2), torch.uint8), "goal": ((2,), torch.float32)}
CONFIG = PPOConfig(gamma=0.9, gae_lambda=0.8)


def _obs(t: int) -> dict:
    """Observation of slot t: img holds (t, env), goal (10 t + env, -t)."""
    env = torch.arange(N)
    img = torch.stack([torch.full((N,), t), env], dim=1).to(torch.uint8).view(N, 2, 1).expand(N, 2, 2)
    return {"img": img.contiguous(), "goal": torch.stack([10.0 * t + env, torch.full((N,), -float(t))], 1)}


def _fill(storage: RolloutStorage, steps: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    storage.reset(_obs(0), hidden=torch.arange(N * H, dtype=torch.float32).view(N, H))
    for t in range(steps):
        env = torch.arange(N)
        storage.insert(actions=t * N + env, logprobs=-(t * N + env).float(), values=torch.rand(N, generator=g),
                       rewards=torch.rand(N, generator=g), dones=torch.rand(N, generator=g) < 0.3,
                       next_obs=_obs(t + 1), next_hidden=torch.full((N, H), float(t + 1)) + env.view(N, 1))


def test_compact_dtypes_and_shapes():
    s = RolloutStorage(T, N, SPEC, (H,))
    assert s.obs["img"].dtype == torch.uint8 and s.obs["img"].shape == (T + 1, N, 2, 2)
    assert s.obs["goal"].dtype == torch.float32
    assert s.hidden.shape == (T + 1, N, H) and s.masks.shape == (T + 1, N)
    assert s.actions.shape == (T, N) and s.actions.dtype == torch.long
    assert s.values.shape == (T, N)  # no slot T: a bootstrap cannot be read from the buffer
    gaussian = RolloutStorage(T, N, SPEC, (2, H), action_shape=(2,), action_dtype=torch.float32)
    assert gaussian.actions.shape == (T, N, 2) and gaussian.hidden.shape == (T + 1, N, 2, H)
    with pytest.raises(TypeError, match="img"):  # float into uint8 storage would truncate
        s.reset({"img": torch.zeros(N, 2, 2), "goal": torch.zeros(N, 2)})
    with pytest.raises(ValueError, match="goal"):
        s.reset({"img": torch.zeros(N, 2, 2, dtype=torch.uint8), "goal": torch.zeros(N, 3)})


def test_minibatches_keep_whole_sequences_and_cover_every_env_once():
    s = RolloutStorage(T, N, SPEC, (H,))
    _fill(s, T)
    s.compute_returns(torch.zeros(N), CONFIG)
    seen = []
    batches = list(s.minibatches(4, torch.Generator().manual_seed(3)))
    assert len(batches) == 4 and sorted(len(b["env_ids"]) for b in batches) == [1, 1, 2, 2]
    for b in batches:
        ids = b["env_ids"]
        n = len(ids)
        seen += ids.tolist()
        assert b["obs"]["img"].dtype == torch.uint8 and b["obs"]["img"].shape == (T * n, 2, 2)
        img = b["obs"]["img"].view(T, n, 2, 2)
        goal = b["obs"]["goal"].view(T, n, 2)
        for t in range(T):
            for j, e in enumerate(ids.tolist()):  # step t of env e, in time-major order
                assert img[t, j, :, 0].tolist() == [t, e]
                assert goal[t, j].tolist() == [10.0 * t + e, -t]
        assert b["actions"].view(T, n).tolist() == [[t * N + e for e in ids.tolist()] for t in range(T)]
        assert torch.equal(b["old_logprob"], -b["actions"].float())
        assert torch.equal(b["hidden"], s.hidden[0, ids]) and b["hidden"].shape == (n, H)
        assert torch.equal(b["masks"], s.masks[:T, ids]) and b["masks"].shape == (T, n)
        for key, buf in (("old_values", s.values), ("returns", s.returns), ("advantages", s.advantages)):
            assert torch.equal(b[key], buf[:, ids].flatten()), key
    assert sorted(seen) == list(range(N))
    # another epoch, another split (from the generator), still every env once
    other = [b["env_ids"].tolist() for b in s.minibatches(4, torch.Generator().manual_seed(4))]
    assert sorted(sum(other, [])) == list(range(N))
    assert other != [b["env_ids"].tolist() for b in batches]


def test_masks_follow_dones_and_returns_match_gae():
    s = RolloutStorage(T, N, SPEC, (H,))
    _fill(s, T)
    dones = 1.0 - s.masks[1:]
    assert torch.all(s.masks[0] == 0)  # after reset every env starts an episode
    last_value = torch.linspace(1.0, 2.0, N)
    s.compute_returns(last_value, CONFIG)
    adv, ret = compute_gae(s.rewards, s.values, dones, last_value, 0.9, 0.8)
    torch.testing.assert_close(s.advantages, adv)
    torch.testing.assert_close(s.returns, ret)


def test_after_update_carries_the_last_step_over():
    s = RolloutStorage(T, N, SPEC, (H,))
    _fill(s, T)
    last_masks = s.masks[T].clone()
    s.compute_returns(torch.zeros(N), CONFIG)
    s.after_update()
    assert s.step == 0
    assert torch.equal(s.obs["img"][0], _obs(T)["img"]) and torch.equal(s.obs["goal"][0], _obs(T)["goal"])
    assert torch.equal(s.hidden[0], torch.full((N, H), float(T)) + torch.arange(N).view(N, 1))
    assert torch.equal(s.masks[0], last_masks)
    for buf in (s.values, s.rewards, s.logprobs, s.returns, s.advantages):  # unwritten again
        assert torch.isnan(buf).all()
    with pytest.raises(RuntimeError, match="compute_returns"):
        next(s.minibatches(2))


def test_variable_rollout_length_uses_only_collected_steps():
    long_t, n = 8, 3  # pre-empted after 3 of 8 steps
    s = RolloutStorage(long_t, N, SPEC, (H,))
    _fill(s, n)
    assert s.steps_collected == n
    obs, hidden, masks = s.last_inputs()  # the bootstrap's input: slot 3, written by step 2
    assert torch.equal(obs["goal"], _obs(n)["goal"]) and torch.equal(masks, s.masks[n])
    last_value = torch.full((N,), 5.0)
    s.compute_returns(last_value, CONFIG)
    adv, _ = compute_gae(s.rewards[:n], s.values[:n], 1.0 - s.masks[1:n + 1], last_value, 0.9, 0.8)
    torch.testing.assert_close(s.advantages[:n], adv)
    assert torch.isnan(s.advantages[n:]).all()  # never computed from the unwritten steps
    for b in s.minibatches(2, torch.Generator().manual_seed(0)):
        k = len(b["env_ids"])
        assert b["masks"].shape == (n, k) and b["obs"]["img"].shape == (n * k, 2, 2)
        for key in ("actions", "old_logprob", "old_values", "returns", "advantages"):
            assert b[key].shape == (n * k,) and torch.isfinite(b[key].float()).all(), key
    s.after_update()
    assert torch.equal(s.obs["goal"][0], _obs(n)["goal"])  # slot 3, not slot 8
    assert torch.equal(s.hidden[0], torch.full((N, H), float(n)) + torch.arange(N).view(N, 1))


def test_misuse_is_refused():
    s = RolloutStorage(2, N, SPEC, (H,))
    with pytest.raises(RuntimeError, match="empty"):
        s.compute_returns(torch.zeros(N), CONFIG)
    _fill(s, 2)
    step = dict(actions=torch.zeros(N, dtype=torch.long), logprobs=torch.zeros(N), values=torch.zeros(N),
                rewards=torch.zeros(N), dones=torch.zeros(N), next_obs=_obs(0), next_hidden=torch.zeros(N, H))
    with pytest.raises(RuntimeError, match="full"):
        s.insert(**step)
    s.compute_returns(torch.zeros(N), CONFIG)
    with pytest.raises(ValueError, match="num_minibatches"):
        next(s.minibatches(N + 1))
    s.after_update()
    with pytest.raises(ValueError, match="next_hidden"):
        s.insert(**{**step, "next_hidden": None})
