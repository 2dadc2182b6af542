import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import beyond  # noqa: F401  (registers the environment)
from beyond.sim.actions import MOVE_FORWARD as F, TURN_LEFT as L, TURN_RIGHT as R
from beyond.sim.config import EnvConfig, SensorConfig, TaskConfig
from beyond.sim.env import ObjectNavEnv
from beyond.sim.metrics import path_length
from beyond.sim.oracle_rollout import run_oracle, run_oracle_episode, summarize

from tests.conftest import SMALL, angle_close


# gps is unbounded by definition, and the render check wants a registry spec: both warnings are expected.
@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value is")
@pytest.mark.filterwarnings("ignore:.*Not able to test alternative render modes")
def test_check_env_passes(val_dataset, small_config):
    env = ObjectNavEnv(small_config, dataset=val_dataset)
    check_env(env, skip_render_check=False)


def test_gym_make_and_spaces(val_dataset, small_config):
    env = gym.make("beyond/ObjectNav-v0", config=small_config, dataset=val_dataset)
    obs, info = env.reset(seed=3)
    assert env.action_space == gym.spaces.Discrete(6)
    assert env.observation_space.contains(obs)
    assert obs["rgb"].shape == (48, 64, 3) and obs["rgb"].dtype == np.uint8
    assert obs["depth"].shape == (48, 64, 1) and obs["depth"].dtype == np.float32
    assert 0.0 <= obs["depth"].min() and obs["depth"].max() <= 1.0
    assert obs["objectgoal"].dtype == np.int64 and obs["objectgoal"].shape == (1,)
    assert np.allclose(obs["gps"], 0) and np.allclose(obs["compass"], 0)
    assert "semantic" not in obs  # off by default, as in the challenge
    for key in ("distance_to_goal", "success", "spl", "softspl"):
        assert key in info


def test_semantic_sensor_labels_the_target(open_room):
    cfg = EnvConfig(sensor=SensorConfig(width=64, height=48, semantic=True))
    env = ObjectNavEnv(cfg, dataset=open_room(start_xz=(3.0, 3.0), yaw=math.pi / 4), scene_dir=open_room.scene_dir)
    obs, _ = env.reset()
    bed = open_room.scene.objects_of("bed")[0].instance_id
    assert obs["semantic"].shape == (48, 64, 1)
    assert (obs["semantic"] == bed).sum() > 50  # the bed is ahead-left of the agent, in view


def _dead_reckoning(start_yaw_relative_actions):
    gps, c = np.zeros(2), 0.0
    for a in start_yaw_relative_actions:
        if a == F:
            gps += [0.25 * math.cos(c), -0.25 * math.sin(c)]
        elif a == L:
            c += math.radians(30)
        elif a == R:
            c -= math.radians(30)
    return gps, c


@pytest.mark.parametrize("start_yaw", [0.0, 1.1, -2.6])
@pytest.mark.parametrize("actions,expected_gps,expected_compass", [
    ([F] * 4 + [R] * 3 + [F] * 4, (1.0, 1.0), -math.pi / 2),      # forward-right quadrant
    ([F] * 4 + [L] * 3 + [F] * 4, (1.0, -1.0), math.pi / 2),      # forward-left
    ([L] * 6 + [F] * 4 + [L] * 3 + [F] * 4, (-1.0, 1.0), -math.pi / 2),  # behind-right
    ([R] * 6 + [F] * 4 + [R] * 3 + [F] * 4, (-1.0, -1.0), math.pi / 2),  # behind-left
])
def test_gps_compass_after_scripted_actions(open_room, small_config, start_yaw, actions, expected_gps, expected_compass):
    env = ObjectNavEnv(small_config, dataset=open_room(yaw=start_yaw), scene_dir=open_room.scene_dir)
    obs, _ = env.reset()
    for a in actions:
        obs, _, term, trunc, info = env.step(a)
        assert not info["collided"]
    assert np.allclose(obs["gps"], expected_gps, atol=1e-4)
    assert angle_close(float(obs["compass"][0]), expected_compass)
    gps, c = _dead_reckoning(actions)
    assert np.allclose(obs["gps"], gps, atol=1e-4)
    # World pose (ground truth) agrees with the episodic frame.
    s = env.task.agent_state
    assert angle_close(s.yaw, start_yaw + expected_compass)
    assert math.isclose(math.dist((s.position[0], s.position[2]), (6.0, 6.0)), math.sqrt(2), rel_tol=1e-5)


def test_collision_stops_at_the_wall_without_sliding(open_room, small_config):
    # Facing +x (yaw -90 deg) 0.5 m from the inner face of the wall at x = 12 (face at 11.95).
    env = ObjectNavEnv(small_config, dataset=open_room(start_xz=(11.45, 6.0), yaw=-math.pi / 2), scene_dir=open_room.scene_dir)
    env.reset()
    _, _, _, _, info = env.step(F)
    assert not info["collided"]
    _, _, _, _, info = env.step(F)
    assert info["collided"] and info["num_collisions"] == 1
    x, _, z = env.task.agent_state.position
    assert 11.95 - 0.18 - 1e-3 < x <= 11.95 - 0.18 and z == 6.0
    obs, _, _, _, info = env.step(F)
    assert info["collided"] and env.task.agent_state.position[0] == x  # no motion, no sliding


def test_episode_end_stop_and_step_limit(open_room):
    cfg = EnvConfig(sensor=SMALL, task=TaskConfig(max_steps=5))
    env = ObjectNavEnv(cfg, dataset=open_room(), scene_dir=open_room.scene_dir)
    env.reset()
    for k in range(4):
        _, _, term, trunc, _ = env.step(L)
        assert not term and not trunc
    _, _, term, trunc, info = env.step(L)
    assert trunc and not term and info["num_steps"] == 5 and info["success"] == 0.0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(L)
    env.reset()
    _, _, term, trunc, info = env.step("STOP")
    assert term and not trunc
    assert info["success"] == 0.0  # stopped far from the bed
    assert info["spl"] == 0.0 and 0.0 <= info["softspl"] <= 1.0


def test_oracle_succeeds_and_metrics_follow_definitions(open_room, small_config):
    env = ObjectNavEnv(small_config, dataset=open_room(start_xz=(9.0, 9.5), yaw=0.3), scene_dir=open_room.scene_dir)
    # the path length from the poses, independently of the task's own running sum: the episode's
    # start (9, 9.5), then the agent's position after every step
    xz = [(9.0, 9.5)]
    r = run_oracle_episode(env, 0, on_step=lambda obs, info: xz.append(
        (float(env.task.agent_state.position[0]), float(env.task.agent_state.position[2]))))
    assert r["success"] == 1.0 and r["distance_to_goal"] < 0.1
    assert len(xz) == r["num_steps"] + 1
    L_ = path_length(xz)
    assert math.isclose(L_, sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(xz, xz[1:])))
    # forward steps are 0.25 m (or shorter, at contact); turns and STOP do not move
    assert 0.0 < L_ <= 0.25 * r["num_steps"] + 1e-9
    d0 = env.task.start_distance
    # in the empty room the geodesic start distance is about the straight line to the bed's view
    # region, the points within 1 m of the bed (0.2-2.0 x 0.2-2.3 m): 9.04 m (d0 9.09 m when written;
    # the distance field is an upper bound within 2 %, on a 5 cm grid)
    straight = math.hypot(9.0 - 2.0, 9.5 - 2.3) - 1.0
    assert straight - 0.1 <= d0 <= 1.02 * straight + 0.1
    assert math.isclose(r["spl"], d0 / max(d0, L_), rel_tol=1e-9)
    assert 0.9 < r["spl"] <= 1.0


def test_oracle_on_generated_val_episodes(val_dataset, small_config):
    env = ObjectNavEnv(small_config, dataset=val_dataset)
    s = summarize(run_oracle(env, progress=False))
    assert s["success"] >= 0.99 and s["spl"] >= 0.9


def test_look_up_and_down_tilt_and_clamp(open_room, small_config):
    env = ObjectNavEnv(small_config, dataset=open_room(), scene_dir=open_room.scene_dir)
    obs0, _ = env.reset()
    obs, *_ = env.step(4)
    assert math.isclose(env.task.agent_state.pitch, math.radians(30))
    assert not np.array_equal(obs["depth"], obs0["depth"])
    for _ in range(3):
        env.step(4)
    assert math.isclose(env.task.agent_state.pitch, math.radians(60))  # clamped at max_tilt
    for _ in range(4):
        env.step(5)
    assert math.isclose(env.task.agent_state.pitch, math.radians(-60))
    assert np.allclose(obs["gps"], 0)


def test_determinism(val_dataset, small_config):
    rng = np.random.default_rng(0)
    actions = rng.integers(1, 4, size=40)
    runs = []
    for _ in range(2):
        env = ObjectNavEnv(small_config, dataset=val_dataset, shuffle=True)
        obs, _ = env.reset(seed=11)
        frames = [obs["rgb"].copy()]
        for a in actions:
            obs, *_ = env.step(int(a))
            frames.append(obs["rgb"].copy())
        runs.append((env.current_episode.episode_id, np.stack(frames), obs["gps"].copy()))
    assert runs[0][0] == runs[1][0]
    assert np.array_equal(runs[0][1], runs[1][1]) and np.array_equal(runs[0][2], runs[1][2])


@pytest.mark.parametrize("action", [6, -1, 2.5, "JUMP", {"act": 1}, True])
def test_bad_actions(open_room, small_config, action):
    env = ObjectNavEnv(small_config, dataset=open_room(), scene_dir=open_room.scene_dir)
    env.reset()
    with pytest.raises(ValueError):
        env.step(action)


def test_habitat_style_actions_accepted(open_room, small_config):
    env = ObjectNavEnv(small_config, dataset=open_room(), scene_dir=open_room.scene_dir)
    env.reset()
    env.step({"action": 2})
    env.step({"action": "TURN_RIGHT"})
    env.step(np.int64(1))
    assert env.task.num_steps == 3


def test_start_off_the_navigable_area_is_an_error(open_room, small_config):
    ds = open_room(start_xz=(1.0, 1.0))  # on the bed
    env = ObjectNavEnv(small_config, dataset=ds, scene_dir=open_room.scene_dir)
    with pytest.raises(ValueError, match="not on the navigable area"):
        env.reset()
    ds = open_room(start_xz=(0.05, 6.0))  # inside the wall
    env = ObjectNavEnv(small_config, dataset=ds, scene_dir=open_room.scene_dir)
    with pytest.raises(ValueError, match="not on the navigable area"):
        env.reset()


def test_sync_vector_env(val_dataset, small_config):
    envs = gym.vector.SyncVectorEnv([lambda: ObjectNavEnv(small_config, dataset=val_dataset) for _ in range(3)])
    obs, infos = envs.reset(seed=0)
    assert obs["rgb"].shape == (3, 48, 64, 3)
    obs, rew, term, trunc, infos = envs.step(np.array([1, 2, 3]))
    assert rew.shape == (3,) and obs["gps"].shape == (3, 2)
    envs.close()


@pytest.mark.slow
def test_oracle_on_a_full_generated_val_split():
    from beyond.sim.config import EpisodeConfig
    from beyond.sim.episodes import generate_dataset

    ds = generate_dataset(EpisodeConfig(split="val", num_scenes=10, episodes_per_scene=10), progress=False)
    env = ObjectNavEnv(EnvConfig(sensor=SensorConfig(width=32, height=24)), dataset=ds)
    s = summarize(run_oracle(env, progress=False))
    assert s["episodes"] == 100 and s["success"] >= 0.99 and s["spl"] >= 0.9


def test_semantic_category_sensor_matches_instances(val_dataset):
    cfg = EnvConfig(sensor=SensorConfig(width=64, height=48, semantic=True, semantic_category=True))
    env = ObjectNavEnv(cfg, dataset=val_dataset)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    lookup = env.task.assets.compiled.instance_task_id
    assert obs["semantic_category"].dtype == np.int16
    assert np.array_equal(obs["semantic_category"][..., 0], lookup[obs["semantic"][..., 0]])
    assert obs["semantic_category"].min() >= -1 and obs["semantic_category"].max() <= 20
