"""The shared rollout loop: what it stores for a time-limit truncation."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from beyond.rl.rollout import RolloutStorage
from beyond.rl.trainer import collect_rollout
from tests.rl.elastic_worker import Net as FakeNet


class ValueIsTenX(torch.nn.Module):
    """V(obs) = 10 x obs["x"]; always action 0."""

    def forward(self, obs, hidden, masks):
        return None, obs["x"].float() * 10, hidden

    def sample(self, obs, hidden, masks, generator=None):
        n = obs["x"].shape[0]
        return torch.zeros(n, dtype=torch.long), torch.zeros(n), obs["x"].float() * 10, hidden


class TwoEnvs:
    """Env 0 hits the time limit on the first step (final observation x=3), env 1 terminates
    (final observation x=5); both return x=0, their next episode's first observation."""

    num_envs = 2

    def __init__(self, with_final: bool = True):
        self.with_final = with_final

    def step(self, actions):
        info = {"_episode": np.array([True, True]), "sim_steps": np.array([3, 1]),  # env 0's step spans 3
                "episode": {k: np.zeros(2) for k in ("success", "spl", "r")}}
        if self.with_final:
            info["final_obs"] = np.array([{"x": np.int64(3)}, {"x": np.int64(5)}], dtype=object)
            info["_final_obs"] = np.array([True, True])
        return ({"x": np.zeros(2, dtype=np.int64)}, np.array([1.0, 1.0]), np.array([False, True]),
                np.array([True, False]), info)


def rollout(envs):
    task = SimpleNamespace(policy_obs=lambda o, prev: {"x": torch.as_tensor(o["x"])}, oracle_actions=None)
    storage = RolloutStorage(1, 2, {"x": ((), torch.long)}, (1,))
    storage.reset({"x": torch.tensor([1, 1])})
    config = SimpleNamespace(rollout_steps=1, sync_frac=1.0, ppo=SimpleNamespace(gamma=0.9))
    rank = SimpleNamespace(distributed=False, world_size=1)
    counter = SimpleNamespace(done=lambda update: None)
    collect_rollout(task, envs, ValueIsTenX(), storage, counter, 0, config, rank, torch.Generator())
    return storage


def test_a_truncation_is_bootstrapped_from_the_final_observation_a_termination_is_not():
    storage = rollout(TwoEnvs())
    assert storage.rewards[0].tolist() == pytest.approx([1 + 0.9 ** 3 * 30.0, 1.0])  # discounted over its 3 steps
    assert storage.durations[0].tolist() == [3.0, 1.0]
    assert storage.masks[1].tolist() == [0.0, 0.0]  # both next observations start an episode
    with pytest.raises(ValueError, match="final observation is missing"):
        rollout(TwoEnvs(with_final=False))


def test_the_preemption_threshold_is_meaningful_in_small_worlds():
    from beyond.rl.distributed import preemption_threshold

    assert preemption_threshold(2, 0.6) == 1  # ceil(1.2) = 2 would wait for the rank that is still collecting
    assert preemption_threshold(8, 0.6) == 5 and preemption_threshold(1, 0.6) == 1
    assert preemption_threshold(4, 1.0) == 4 and preemption_threshold(2, 1.0) == 2  # 1: no pre-emption
    with pytest.raises(ValueError):
        preemption_threshold(2, 0.0)


class SlowCountingEnvs:
    """Rewards 0, never done; ``delay`` seconds a step (a straggler)."""

    num_envs = 2

    def __init__(self, delay: float):
        self.delay = delay

    def step(self, actions):
        import time

        time.sleep(self.delay)
        info = {"_episode": np.zeros(2, dtype=bool), "episode": {k: np.zeros(2) for k in ("success", "spl", "r")}}
        return {"x": np.ones(2, dtype=np.int64)}, np.zeros(2), np.zeros(2, dtype=bool), np.zeros(2, dtype=bool), info


def _straggler_worker(rank: int, port: int, results):
    import os

    from beyond.rl.distributed import Rank, StragglerCounter

    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    os.environ.pop("TORCHELASTIC_USE_AGENT_STORE", None)
    me = Rank(rank, 2, rank)
    counter = StragglerCounter(me, timeout_s=30)
    task = SimpleNamespace(policy_obs=lambda o, prev: {"x": torch.as_tensor(o["x"])}, oracle_actions=None)
    storage = RolloutStorage(16, 2, {"x": ((), torch.long)}, (1,))
    storage.reset({"x": torch.tensor([0, 0])})
    config = SimpleNamespace(rollout_steps=16, sync_frac=0.6, ppo=SimpleNamespace(gamma=0.9))
    stats = collect_rollout(task, SlowCountingEnvs(0.0 if rank == 0 else 0.2), ValueIsTenX(), storage, counter, 0,
                            config, me, torch.Generator())
    results[rank] = (storage.step, stats.steps)
    import time

    while rank == 0 and counter.count(0) < 2:  # rank 0 hosts the store: it stays until the straggler is done
        time.sleep(0.01)


def test_a_slowed_rank_of_two_is_preempted_after_a_quarter_of_its_rollout():
    import socket

    import torch.multiprocessing as mp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1] - 1  # StragglerCounter listens at MASTER_PORT + 1
    ctx = mp.get_context("spawn")
    results = ctx.Manager().dict()
    procs = [ctx.Process(target=_straggler_worker, args=(r, port, results)) for r in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=60)
    assert all(p.exitcode == 0 for p in procs), [p.exitcode for p in procs]
    assert results[0] == (16, 32)  # the fast rank collects its whole rollout
    steps, frames = results[1]
    assert 4 <= steps < 16 and frames == 2 * steps  # the straggler stops at its minimum, a quarter


def test_every_rank_trains_on_its_own_scenes():
    from beyond.rl.train_policy import PolicyTrainConfig, policy_task
    from beyond.rl.trainer import objectnav_datasets_for as datasets_for
    from beyond.policies.global_policy import GlobalPolicyConfig

    net = GlobalPolicyConfig(conv_widths=(8, 8, 8), features=16, target_embedding=4, hidden_size=16)
    config = PolicyTrainConfig(total_frames=12, num_envs=2, rollout_steps=3, width=64, height=48, train_scenes=4,
                               episodes_per_scene=1, val_scenes=1, val_episodes=1, local_planner="greedy", net=net)
    task = policy_task(config, datasets_for(config))

    def scenes(rank, world):
        envs = task.make_envs(rank, world)
        return [{e.scene_id for e in sub.env.dataset.episodes} for sub in envs.envs]

    alone = scenes(0, 1)
    assert len(set().union(*alone)) == 4  # one rank: every train scene
    r0, r1 = scenes(0, 2), scenes(1, 2)
    assert not set().union(*r0) & set().union(*r1)  # two ranks: disjoint homes
    assert set().union(*r0, *r1) == set().union(*alone)


# ---- a 2-rank run whose validation outlasts the collectives' timeout -------------------------------
class FakeEnvs:
    num_envs = 2

    def reset(self, seed=None):
        return {"x": np.zeros(2, dtype=np.int64)}, {}

    def step(self, actions):
        info = {"_episode": np.zeros(2, dtype=bool), "episode": {k: np.zeros(2) for k in ("success", "spl", "r")}}
        return {"x": np.ones(2, dtype=np.int64)}, np.zeros(2), np.zeros(2, dtype=bool), np.zeros(2, dtype=bool), info

    def get_state(self):
        return {}

    def set_state(self, state):
        return self.reset()[0]

    def close(self):
        pass


def _slow_validation_worker(rank: int, ports: tuple, out: str, results):
    import os
    import time

    from beyond.rl.ppo import PPOConfig
    from beyond.rl.trainer import TrainTask, train

    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE="2", MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(ports[0]), BEYOND_DIST_TIMEOUT_S="2")
    os.environ.pop("TORCHELASTIC_USE_AGENT_STORE", None)

    def slow_validation(model):
        time.sleep(3.5)  # longer than the 2 s timeout of every collective
        return {"success": 0.0, "spl": 0.0, "softspl": 0.0}

    task = TrainTask(name="fake", config_dict={}, make_model=FakeNet, make_envs=lambda r, w: FakeEnvs(),
                     policy_obs=lambda o, prev: {"x": torch.as_tensor(o["x"])}, obs_spec={"x": ((), torch.long)},
                     hidden_size=1, evaluate=slow_validation, save_weights=lambda m, p, c: None)
    config = SimpleNamespace(total_frames=16, num_envs=2, rollout_steps=2, sync_frac=1.0, bc_frames=0, bc_lr=1e-3,
                             ppo=PPOConfig(minibatches=1), eval_every=1, checkpoint_every=100, seed=0)
    try:
        results[rank] = train(task, config, out, progress=False)["frames"]
    except Exception as e:  # noqa: BLE001 - reported by the test
        results[rank] = f"{type(e).__name__}: {e}"


def test_a_validation_longer_than_the_collective_timeout_does_not_end_a_two_rank_run(tmp_path):
    import socket

    import torch.multiprocessing as mp

    with socket.socket() as a, socket.socket() as b:
        a.bind(("127.0.0.1", 0))
        base = a.getsockname()[1]
        try:
            b.bind(("127.0.0.1", base + 1))  # the straggler counter's store listens at MASTER_PORT + 1
        except OSError:
            pytest.skip("no two consecutive free ports")
    ctx = mp.get_context("spawn")
    results = ctx.Manager().dict()
    procs = [ctx.Process(target=_slow_validation_worker, args=(r, (base, base + 1), str(tmp_path), results))
             for r in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=120)
    assert dict(results) == {0: 16, 1: 16}  # both ranks finished the run, two 3.5 s validations later


def test_a_resume_keeps_the_metrics_up_to_its_checkpoint(tmp_path):
    import json

    from beyond.rl.trainer import drop_metrics_after

    path = tmp_path / "metrics.jsonl"
    path.write_text("".join(json.dumps({"update": u, "frames": 8 * u}) + "\n" for u in (0, 1, 2, 3, 4)))
    drop_metrics_after(path, 2)  # a restart from the update-2 checkpoint logs updates 3 and 4 again
    assert [json.loads(line)["update"] for line in path.read_text().splitlines()] == [0, 1, 2]
    drop_metrics_after(tmp_path / "missing.jsonl", 2)  # a fresh run: nothing to do


def test_the_rl_trainers_name_a_device_they_cannot_use(tmp_path, monkeypatch):
    from beyond.rl.trainer import train

    task = SimpleNamespace(name="fake", oracle_actions=None)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ValueError, match="--device cuda: no CUDA device is available"):
        train(task, SimpleNamespace(bc_frames=0), tmp_path / "r", device="cuda")
    with pytest.raises(ValueError, match="run on cpu or cuda"):
        train(task, SimpleNamespace(bc_frames=0), tmp_path / "r", device="meta")
    with pytest.raises(ValueError, match="not a device name"):
        train(task, SimpleNamespace(bc_frames=0), tmp_path / "r", device="gpu0")
    assert not (tmp_path / "r").exists()


# ---- the rollout loop on a device other than the CPU ----------------------------------------------
class OnDevice(torch.nn.Module):
    """A policy whose parameters live on ``device`` and that refuses any input elsewhere (a CPU
    tensor left in the loop fails here, as it would on a GPU)."""

    def __init__(self, device, discrete: bool):
        super().__init__()
        self.w = torch.nn.Parameter(torch.ones(1, device=device))
        self.discrete = discrete
        self.seen = []

    def _check(self, *tensors):
        for t in tensors:
            for x in t.values() if isinstance(t, dict) else [t]:
                assert x.device == self.w.device, f"a {x.device} input to a policy on {self.w.device}"
        self.seen.append(len(tensors))

    def forward(self, obs, hidden, masks):
        self._check(obs, hidden, masks)
        return None, obs["x"].float() * self.w, hidden * self.w

    def sample(self, obs, hidden, masks, generator=None):
        self._check(obs, hidden, masks)
        n = obs["x"].shape[0]
        shape = (n,) if self.discrete else (n, 2)
        action = torch.zeros(shape, dtype=torch.long if self.discrete else torch.float32, device=self.w.device)
        return action, obs["x"].float() * 0, obs["x"].float() * self.w, hidden * self.w


@pytest.mark.parametrize("discrete", [True, False])
@pytest.mark.parametrize("dagger", [False, True])
def test_the_rollout_loop_keeps_the_policy_and_its_storage_on_their_device(monkeypatch, discrete, dagger):
    """The meta device stands in for a GPU: tensors there have no data, and any op mixing them with
    CPU tensors raises. Only the copy of the actions to the envs (which the meta device cannot
    give) is replaced by zeros; the truncation's bootstrap and the DAgger labels run as usual."""
    import beyond.rl.trainer as trainer

    monkeypatch.setattr(trainer, "actions_to_host", lambda a: torch.zeros(a.shape, dtype=a.dtype))
    dev = torch.device("meta")
    shape, dtype = ((), torch.long) if discrete else ((2,), torch.float32)
    labels = (lambda envs: torch.ones((2, *shape), dtype=dtype)) if dagger else None
    task = SimpleNamespace(policy_obs=lambda o, prev: {"x": torch.as_tensor(o["x"])}, oracle_actions=labels)
    storage = RolloutStorage(3, 2, {"x": ((), torch.long)}, (1,), shape, dtype, device=dev)
    storage.reset({"x": torch.tensor([1, 1])})
    config = SimpleNamespace(rollout_steps=3, sync_frac=1.0, ppo=SimpleNamespace(gamma=0.9))
    rank = SimpleNamespace(distributed=False, world_size=1)
    policy = OnDevice(dev, discrete)
    ro = collect_rollout(task, TwoEnvs(), policy, storage, SimpleNamespace(done=lambda update: None), 0, config,
                         rank, torch.Generator(), expert_beta=0.5 if dagger else None)
    assert ro.steps == 6 and storage.step == 3
    assert policy.seen.count(3) == 6  # 3 samples and, for the truncated env of each step, 1 final value
    assert all(v.device == dev for v in (storage.rewards, storage.values, storage.hidden, storage.actions))
