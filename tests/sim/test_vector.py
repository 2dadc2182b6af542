import gymnasium as gym
import numpy as np
import pytest

from beyond.sim.env import ObjectNavEnv
from beyond.sim.vector import BatchedObjectNavEnv


def test_batched_matches_single_envs(val_dataset, small_config):
    batched = BatchedObjectNavEnv(2, small_config, dataset=val_dataset)
    obs, infos = batched.reset(seed=0)
    assert batched.observation_space.contains(obs)
    singles = []
    assert len(val_dataset.scene_ids()) >= 2
    for i in range(2):
        sub = val_dataset.shard(i, 2)  # whole scenes: no scene is loaded by both sub-environments
        assert not set(sub.scene_ids()) & set(val_dataset.shard(1 - i, 2).scene_ids())
        e = ObjectNavEnv(small_config, dataset=sub)
        e.reset(seed=i)
        singles.append(e)
    rng = np.random.default_rng(1)
    for _ in range(25):
        actions = rng.integers(1, 4, size=2)
        obs, rew, term, trunc, infos = batched.step(actions)
        for i, e in enumerate(singles):
            o, r, *_ = e.step(int(actions[i]))
            assert np.array_equal(obs["rgb"][i], o["rgb"]) and np.array_equal(obs["gps"][i], o["gps"])
            assert rew[i] == pytest.approx(r)
    assert infos["distance_to_goal"].shape == (2,)
    batched.close()


def test_next_step_autoreset(val_dataset, small_config):
    v = BatchedObjectNavEnv(2, small_config, dataset=val_dataset)
    v.reset(seed=0)
    first_ids = [e.current_episode.episode_id for e in v.envs]
    obs, rew, term, trunc, infos = v.step(np.array([0, 2]))  # env 0 stops
    assert term[0] and not term[1]
    obs, rew, term, trunc, infos = v.step(np.array([1, 2]))  # env 0 resets, ignores its action
    assert rew[0] == 0.0 and not term[0]
    assert np.allclose(obs["gps"][0], 0) and infos["num_steps"][0] == 0
    assert v.envs[0].current_episode.episode_id != first_ids[0]
    with pytest.raises(ValueError, match="expected 2 actions"):
        v.step(np.array([1, 1, 1]))
    v.close()


def test_threaded_rendering_gives_identical_frames(val_dataset, small_config):
    a = BatchedObjectNavEnv(3, small_config, dataset=val_dataset)
    b = BatchedObjectNavEnv(3, small_config, dataset=val_dataset, threads=2)
    oa, _ = a.reset(seed=4)
    ob, _ = b.reset(seed=4)
    assert np.array_equal(oa["depth"], ob["depth"])
    for k in range(10):
        acts = np.array([1, 2, 3]) if k % 2 else np.array([3, 1, 1])
        oa, *_ = a.step(acts)
        ob, *_ = b.step(acts)
        assert np.array_equal(oa["rgb"], ob["rgb"])
    a.close()
    b.close()


def test_rejects_bad_num_envs(val_dataset, small_config):
    with pytest.raises(ValueError, match="num_envs"):
        BatchedObjectNavEnv(0, small_config, dataset=val_dataset)
    assert isinstance(BatchedObjectNavEnv(1, small_config, dataset=val_dataset), gym.vector.VectorEnv)


def test_grouped_shuffle_keeps_scenes_and_categories_together(val_dataset, small_config):
    env = ObjectNavEnv(small_config, dataset=val_dataset, shuffle=True)
    env.reset(seed=3)
    order = [val_dataset.episodes[k] for k in env._order]
    assert sorted(env._order.tolist()) == list(range(len(val_dataset.episodes)))
    scene_runs = [s for k, s in enumerate(e.scene_id for e in order) if k == 0 or order[k - 1].scene_id != s]
    assert len(scene_runs) == len(set(scene_runs))  # each scene visited once per pass
    keys = [e.goals_key for e in order]
    key_runs = [g for k, g in enumerate(keys) if k == 0 or keys[k - 1] != g]
    assert len(key_runs) == len(set(key_runs))  # each (scene, category) field computed once per pass
    other = ObjectNavEnv(small_config, dataset=val_dataset, shuffle=True)
    other.reset(seed=4)
    assert other._order.tolist() != env._order.tolist()
    ungrouped = ObjectNavEnv(small_config, dataset=val_dataset, shuffle=True, group_by_scene=False)
    ungrouped.reset(seed=3)
    runs = [s for k, s in enumerate(val_dataset.episodes[j].scene_id for j in ungrouped._order)]
    assert len([k for k in range(1, len(runs)) if runs[k] != runs[k - 1]]) > len(set(runs)) - 1


def test_same_step_autoreset_keeps_the_final_observation(val_dataset, small_config):
    from dataclasses import replace

    config = replace(small_config, task=replace(small_config.task, max_steps=3))
    v = BatchedObjectNavEnv(2, config, dataset=val_dataset, autoreset="same_step")
    single = ObjectNavEnv(config, dataset=val_dataset.shard(0, 2))
    v.reset(seed=0)
    single.reset(seed=0)
    for t in range(3):  # env 0 walks into the time limit; env 1 stops at once
        obs, rew, term, trunc, infos = v.step(np.array([1, 0 if t == 0 else 2]))
        o, *_ = single.step(1)
    assert trunc[0] and not term[0] and infos["_final_obs"][0] and not infos["_final_obs"][1]
    final = infos["final_obs"][0]
    assert np.array_equal(final["rgb"], o["rgb"]) and np.array_equal(final["gps"], o["gps"])  # its last view
    assert np.allclose(obs["gps"][0], 0)  # ... while the returned observation is the next episode's first
    assert infos["final_obs"][1] is None
    v.close()
