"""The PointNav task: pointgoal sensor, metrics, reward, datasets, checks, gymnasium and batching."""

import gzip
import json
import math
import os
import stat

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import beyond  # noqa: F401  (registers the environments)
from beyond.sim.actions import MOVE_FORWARD as F, STOP, TURN_LEFT as L, TURN_RIGHT as R
from beyond.sim.assets import load_assets
from beyond.sim.builder import single_room_scene, two_closed_rooms_scene
from beyond.sim.config import EnvConfig, SensorConfig, TaskConfig
from beyond.sim.geometry import forward_vector, yaw_to_quaternion
from beyond.sim.pointnav import (
    LOCAL, POINTGOAL, STANDARD, PointGoal, PointNavConfig, PointNavDataset, PointNavEnv, PointNavEpisode,
    check_episode, generate_pointnav_dataset, goal_distance_field,
)
from beyond.sim.vector import BatchedEnv, BatchedObjectNavEnv, BatchedPointNavEnv

from tests.conftest import angle_close

CFG = EnvConfig(sensor=SensorConfig(width=32, height=24))
ROOM = "single_room"  # 12 m x 12 m, empty
TWO = "two_rooms"  # two closed 4 m x 4 m rooms, x in [0, 4] and [4, 8]


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("pointnav_scenes")
    single_room_scene(12.0, 12.0).to_json(d / f"{ROOM}.scene.json")
    two_closed_rooms_scene().to_json(d / f"{TWO}.scene.json")
    return str(d)


@pytest.fixture(scope="module")
def local_dataset() -> PointNavDataset:
    return generate_pointnav_dataset("val", 1, episodes_per_scene=6, min_geodesic=LOCAL[0], max_geodesic=LOCAL[1],
                                     progress=False)


def at(start_xz, yaw, ahead, right):
    """The world (x, z) ``ahead`` metres in front of and ``right`` metres right of a pose."""
    fx, fz = forward_vector(yaw)
    return start_xz[0] + ahead * fx + right * (-fz), start_xz[1] + ahead * fz + right * fx


def episode(goal_xz, start_xz=(6.0, 6.0), yaw=0.0, eid="0", scene=ROOM, geodesic=None):
    info = {} if geodesic is None else {"geodesic_distance": geodesic}
    return PointNavEpisode(eid, scene, (start_xz[0], 0.0, start_xz[1]), tuple(yaw_to_quaternion(yaw)),
                           (PointGoal((goal_xz[0], 0.0, goal_xz[1])),), info)


def make_env(scene_dir, *episodes, **kw):
    return PointNavEnv(kw.pop("config", CFG), dataset=PointNavDataset(episodes), scene_dir=scene_dir, **kw)


# ---- the pointgoal sensor ---------------------------------------------------------------------
@pytest.mark.parametrize("yaw", [0.0, 1.1, -2.6])
def test_pointgoal_convention(scene_dir, yaw):
    start = (6.0, 6.0)
    env = make_env(scene_dir, episode(at(start, yaw, 2.0, 0.0), start, yaw, "ahead"),
                   episode(at(start, yaw, 0.0, 1.0), start, yaw, "right"),
                   episode(at(start, yaw, 1.0, -1.0), start, yaw, "ahead-left"))
    obs, _ = env.reset(options={"episode_id": "ahead"})
    g = obs[POINTGOAL]
    assert g.dtype == np.float32 and g.shape == (2,)
    assert np.allclose(g, [2.0, 0.0], atol=1e-5)
    obs, *_ = env.step(L)  # the goal is now 30 degrees to the right
    assert math.isclose(obs[POINTGOAL][0], 2.0, abs_tol=1e-5)
    assert angle_close(float(obs[POINTGOAL][1]), -math.radians(30))
    obs, *_ = env.step(R)
    obs, _, _, _, info = env.step(F)
    assert not info["collided"]
    assert np.allclose(obs[POINTGOAL], [1.75, 0.0], atol=1e-5)  # rho decreases by the 0.25 m step
    obs, _ = env.reset(options={"episode_id": "right"})
    assert math.isclose(obs[POINTGOAL][0], 1.0, abs_tol=1e-5)
    assert angle_close(float(obs[POINTGOAL][1]), -math.pi / 2, tol=1e-5)
    obs, _ = env.reset(options={"episode_id": "ahead-left"})
    assert np.allclose(obs[POINTGOAL], [math.sqrt(2), math.pi / 4], atol=1e-5)  # left is positive
    assert "objectgoal" not in obs and {"rgb", "depth", "gps", "compass"} <= set(obs)


# ---- success, SPL, reward -----------------------------------------------------------------------
@pytest.mark.parametrize("ahead,expected", [(0.15, 1.0), (0.19, 1.0), (0.21, 0.0), (0.6, 0.0)])
def test_success_needs_stop_within_0_2_m(scene_dir, ahead, expected):
    env = make_env(scene_dir, episode(at((6.0, 6.0), 0.0, ahead, 0.0)))
    _, info = env.reset()
    assert info["success"] == 0.0  # not before STOP
    _, _, term, trunc, info = env.step(STOP)
    assert term and not trunc and info["success"] == expected
    assert (info["spl"] > 0) == (expected == 1.0)


def test_success_needs_stop_and_follows_the_configured_distance(scene_dir):
    env = make_env(scene_dir, episode((6.0, 5.7)))  # 0.3 m ahead
    env.reset()
    _, _, term, _, info = env.step(F)  # now 0.05 m away, but no STOP
    assert not term and info["success"] == 0.0 and info["distance_to_goal"] < 0.06
    _, _, term, _, info = env.step(STOP)
    assert term and info["success"] == 1.0
    wide = make_env(scene_dir, episode((6.0, 5.7)), pointnav=PointNavConfig(success_distance=0.5))
    wide.reset()
    assert wide.step(STOP)[4]["success"] == 1.0


def test_spl_on_a_scripted_detour(scene_dir):
    # The goal is 1 m ahead; the agent walks 0.5 m right, 1 m ahead and 0.5 m back left: L = 2 m.
    env = make_env(scene_dir, episode((6.0, 5.0)))
    _, info0 = env.reset()
    d0 = env.task.start_distance
    assert math.isclose(d0, 1.0, rel_tol=0.015) and info0["distance_to_goal"] == d0
    script = [R] * 3 + [F] * 2 + [L] * 3 + [F] * 4 + [L] * 3 + [F] * 2 + [STOP]
    for a in script:
        _, _, term, trunc, info = env.step(a)
        assert not info["collided"]
    assert term and info["num_steps"] == len(script)
    assert info["success"] == 1.0 and info["distance_to_goal"] < 1e-3
    assert math.isclose(env.task.path_length, 2.0, abs_tol=1e-9)
    assert math.isclose(info["spl"], d0 / 2.0, rel_tol=1e-12) and 0.49 < info["spl"] < 0.51
    dt = info["distance_to_goal"]
    assert math.isclose(info["softspl"], (1 - dt / d0) * d0 / 2.0, rel_tol=1e-12)


def test_failed_episode_scores_zero_spl(scene_dir):
    env = make_env(scene_dir, episode((6.0, 3.0)), config=EnvConfig(sensor=CFG.sensor, task=TaskConfig(max_steps=3)))
    env.reset()
    env.step(F)
    env.step(F)
    _, _, term, trunc, info = env.step(F)  # the step limit, 2.25 m short
    assert trunc and not term and info["success"] == 0.0 and info["spl"] == 0.0
    assert math.isclose(info["softspl"], 0.25, rel_tol=0.02)  # 0.75 of 3 m walked straight: 1 - 2.25 / 3


def test_reward_terms(scene_dir):
    env = make_env(scene_dir, episode((6.0, 5.0)))  # 1 m ahead
    _, info = env.reset()
    prev, total = info["distance_to_goal"], 0.0
    _, r, *_ = env.step(L)
    assert math.isclose(r, -0.01, abs_tol=1e-12)  # slack only: a turn makes no progress
    _, r2, *_ = env.step(R)
    assert math.isclose(r2, -0.01, abs_tol=1e-12)
    total += r + r2
    for _ in range(4):
        _, r, _, _, info = env.step(F)
        progress = prev - info["distance_to_goal"]
        assert math.isclose(r, -0.01 + progress, abs_tol=1e-12) and 0.24 < progress < 0.26
        prev, total = info["distance_to_goal"], total + r
    _, r, term, _, info = env.step(STOP)
    assert term and info["success"] == 1.0
    assert math.isclose(r, -0.01 + 2.5, abs_tol=1e-12)  # slack + success bonus, no progress
    total += r
    assert math.isclose(total, -0.07 + (env.task.start_distance - info["distance_to_goal"]) + 2.5, abs_tol=1e-9)
    custom = make_env(scene_dir, episode((6.0, 5.9)), pointnav=PointNavConfig(slack_reward=-0.1, success_reward=10.0))
    custom.reset()
    assert math.isclose(custom.step(STOP)[1], 9.9, abs_tol=1e-12)


# ---- datasets -------------------------------------------------------------------------------------
def test_dataset_round_trip_and_layout(local_dataset, tmp_path):
    old = os.umask(0o022)
    try:
        path = local_dataset.save(tmp_path / "pn.json.gz")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644 and not list(tmp_path.glob("*.tmp"))
    loaded = PointNavDataset.load(path)
    assert loaded == local_dataset and [e.info for e in loaded.episodes] == [e.info for e in local_dataset.episodes]
    with gzip.open(path) as f:
        d = json.load(f)
    assert set(d) == {"episodes"}
    ep = d["episodes"][0]
    assert {"episode_id", "scene_id", "start_position", "start_rotation", "goals", "info"} <= set(ep)
    assert isinstance(ep["episode_id"], str) and len(ep["start_position"]) == 3 and len(ep["start_rotation"]) == 4
    assert ep["goals"] == [{"position": ep["goals"][0]["position"], "radius": 0.2}]
    assert set(ep["info"]) == {"geodesic_distance", "euclidean_distance"}


def test_generation_is_deterministic_valid_and_in_range(local_dataset):
    again = generate_pointnav_dataset("val", 1, episodes_per_scene=6, min_geodesic=LOCAL[0], max_geodesic=LOCAL[1],
                                      progress=False)
    assert again == local_dataset and len(again.episodes) == 6
    other = generate_pointnav_dataset("val", 1, episodes_per_scene=6, min_geodesic=LOCAL[0], max_geodesic=LOCAL[1],
                                      seed=1, progress=False)
    assert other != local_dataset
    assert [e.episode_id for e in local_dataset.episodes] == [str(k) for k in range(6)]
    assets = load_assets(local_dataset.episodes[0].scene_id)
    for e in local_dataset.episodes:
        geo, eu = e.info["geodesic_distance"], e.info["euclidean_distance"]
        assert LOCAL[0] <= geo <= LOCAL[1] and eu <= geo + 1e-3
        assert math.isclose(check_episode(e, assets), geo, abs_tol=1e-4)
        (gx, _, gz), (sx, _, sz) = e.goal_position, e.start_position
        assert math.isclose(math.hypot(gx - sx, gz - sz), eu, abs_tol=1e-4)


def test_generation_shares_goals_when_asked_and_checks_arguments():
    ds = generate_pointnav_dataset("val", 1, episodes_per_scene=6, min_geodesic=STANDARD[0], max_geodesic=STANDARD[1],
                                   episodes_per_goal=3, progress=False, seeds=[1_000_001])
    goals = [e.goals for e in ds.episodes]
    assert len(ds.episodes) == 6 and goals[0] == goals[2] != goals[3] == goals[5]
    assert len({e.start_position for e in ds.episodes}) == 6
    assert {e.scene_id for e in ds.episodes} == {"val/apt_1000001"}
    with pytest.raises(ValueError, match="min_geodesic < max_geodesic"):
        generate_pointnav_dataset("val", 1, min_geodesic=5.0, max_geodesic=1.0, progress=False)
    with pytest.raises(ValueError, match="episodes_per_goal"):
        generate_pointnav_dataset("val", 1, episodes_per_goal=0, progress=False)


@pytest.mark.parametrize("mutate,message", [
    (lambda d: d.pop("episodes"), "missing top-level key 'episodes'"),
    (lambda d: d["episodes"][1].pop("goals"), r"malformed episode #1 \(id '1'\): missing field 'goals'"),
    (lambda d: d["episodes"][0].update(goals=[]), "goals must be a non-empty list"),
    (lambda d: d["episodes"][0]["goals"][0].update(position=[1.0, 0.0]), r"goals\[0\].position must be a list of 3"),
    (lambda d: d["episodes"][0]["goals"][0].update(position=[1.0, 0.0, float("nan")]), "non-finite"),
    (lambda d: d["episodes"][0]["goals"][0].update(radius="wide"), r"goals\[0\].radius must be a number"),
    (lambda d: d["episodes"][0].update(start_position=[0, "1", 0]), "start_position must be a list of 3 numbers"),
    (lambda d: d["episodes"][0].update(start_position=[0, float("inf"), 0]), "start_position has a non-finite"),
    (lambda d: d["episodes"][0].update(start_rotation=[1, 0, 0, 0]), "not a rotation about the vertical axis"),
    (lambda d: d["episodes"][0]["info"].update(geodesic_distance=float("inf")), "info.geodesic_distance"),
    (lambda d: d["episodes"][2].update(episode_id="0"), "duplicate episode_id '0'"),
    (lambda d: d["episodes"][0].update(scene_id=7), "scene_id must be a non-empty string"),
])
def test_malformed_files_name_the_problem(local_dataset, tmp_path, mutate, message):
    d = local_dataset.to_dict()
    mutate(d)
    p = tmp_path / "bad.json.gz"
    with gzip.open(p, "wt") as f:
        json.dump(d, f)
    with pytest.raises(ValueError, match=message):
        PointNavDataset.load(p)


def test_missing_and_corrupt_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        PointNavDataset.load(tmp_path / "none.json.gz")
    p = tmp_path / "plain.json.gz"
    p.write_text("not gzip")
    with pytest.raises(ValueError, match="not a readable json.gz"):
        PointNavDataset.load(p)


# ---- episodes checked against the scene -----------------------------------------------------------
@pytest.mark.parametrize("ep,message", [
    (episode((6.0, 2.0), start_xz=(2.0, 2.0), eid="unreachable-7", scene=TWO),
     "episode unreachable-7: the goal is not reachable"),
    (episode((4.0, 2.0), start_xz=(2.0, 2.0), eid="in-the-wall", scene=TWO),
     r"episode in-the-wall: goal 0 at \[4.0, 0.0, 2.0\] is not on the navigable area"),
    (episode((3.0, 2.0), start_xz=(0.1, 2.0), eid="start-in-wall", scene=TWO),
     "episode start-in-wall: start position .* is not on the navigable area"),
])
def test_bad_episodes_are_value_errors_naming_the_episode(scene_dir, ep, message):
    with pytest.raises(ValueError, match=message):
        make_env(scene_dir, ep).reset()
    with pytest.raises(ValueError, match=message):
        check_episode(ep, load_assets(TWO, scene_dir))
    good = episode((3.0, 3.0), start_xz=(1.0, 1.0), scene=TWO)
    assert math.isclose(check_episode(good, load_assets(TWO, scene_dir)), math.hypot(2, 2), rel_tol=0.015)


def test_bounded_goal_field_is_exact_and_extends(scene_dir):
    assets = load_assets(ROOM, scene_dir)
    ep = episode((6.0, 5.0), geodesic=1.0)  # the env searches to 1 m + FIELD_MARGIN only
    full = goal_distance_field(ep, assets)
    bounded = goal_distance_field(ep, assets, 2.0)
    near = full.field <= 2.0
    assert np.array_equal(bounded.field[near], full.field[near]) and np.isinf(bounded.field[~near]).all()
    assert near.sum() < 0.2 * np.isfinite(full.field).sum()
    env = make_env(scene_dir, ep)
    env.reset()
    assert env.task.goal_field.max_distance == 2.0
    for a in [L] * 6 + [F] * 10:  # walk 2.5 m away from the goal: 3.5 m, past the bound
        _, _, _, _, info = env.step(a)
    p = env.task.agent_state.position
    assert math.isclose(p[2], 8.5, abs_tol=1e-9)
    assert math.isclose(info["distance_to_goal"], full.distance(p[0], p[2]), rel_tol=1e-12)
    assert env.task.goal_field.max_distance >= 4.0


# ---- gymnasium --------------------------------------------------------------------------------------
@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value is")
@pytest.mark.filterwarnings("ignore:.*Not able to test alternative render modes")
def test_check_env_and_gym_make(local_dataset):
    check_env(PointNavEnv(CFG, dataset=local_dataset), skip_render_check=False)
    env = gym.make("beyond/PointNav-v0", config=CFG, dataset=local_dataset)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and env.action_space == gym.spaces.Discrete(6)
    assert set(obs) == {"rgb", "depth", "gps", "compass", POINTGOAL}
    assert obs["rgb"].shape == (24, 32, 3) and np.allclose(obs["gps"], 0)
    assert math.isclose(obs[POINTGOAL][0], env.unwrapped.current_episode.info["euclidean_distance"], abs_tol=1e-3)
    assert {"distance_to_goal", "success", "spl", "softspl", "collided", "num_steps", "num_collisions",
            "episode_id", "scene_id"} <= set(info)
    _, info = env.reset(options={"episode_index": 3})
    assert info["episode_id"] == "3"
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['seed'\]"):
        env.reset(options={"seed": 1})
    with pytest.raises(ValueError, match="not both"):
        env.reset(options={"episode_index": 0, "episode_id": "0"})


def test_shuffled_order_groups_scenes_and_reshuffles(scene_dir):
    eps = [episode((6.0, 5.0 - 0.1 * k), eid=f"a{k}") for k in range(4)]
    eps += [episode((3.0, 3.0 - 0.1 * k), start_xz=(1.0, 1.0), eid=f"b{k}", scene=TWO) for k in range(4)]
    env = make_env(scene_dir, *eps, shuffle=True)
    env.reset(seed=3)
    ids = [env.current_episode.episode_id] + [env.reset()[1]["episode_id"] for _ in range(15)]
    first, second = ids[:8], ids[8:]
    assert sorted(first) == sorted(e.episode_id for e in eps) == sorted(second)
    assert len({x[0] for x in first[:4]}) == 1 and len({x[0] for x in second[:4]}) == 1  # scene by scene
    env2 = make_env(scene_dir, *eps, shuffle=True)
    env2.reset(seed=3)
    assert [env2.current_episode.episode_id] + [env2.reset()[1]["episode_id"] for _ in range(15)] == ids
    assert first != second  # a new order for the second pass


# ---- batched ---------------------------------------------------------------------------------------------
def test_batched_pointnav_autoreset_and_episode_stats(local_dataset):
    v = BatchedPointNavEnv(2, CFG, dataset=local_dataset, shuffle=True)
    obs, infos = v.reset(seed=0)
    assert obs[POINTGOAL].shape == (2, 2) and v.observation_space.contains(obs)
    parts = [{e.episode_id for e in env.dataset.episodes} for env in v.envs]
    assert not parts[0] & parts[1] and len(parts[0] | parts[1]) == 6  # disjoint shards of the episodes
    first = [e.current_episode.episode_id for e in v.envs]
    obs, rew1, term, trunc, infos = v.step(np.array([F, L]))
    assert not infos["_episode"].any() and infos["distance_to_goal"].shape == (2,)
    obs, rew2, term, trunc, infos = v.step(np.array([STOP, L]))  # env 0 stops
    assert term[0] and not term[1] and infos["_episode"].tolist() == [True, False]
    ep = infos["episode"]
    assert ep["l"][0] == 2 and ep["success"][0] == infos["success"][0] and ep["spl"][0] == infos["spl"][0]
    assert ep["distance_to_goal"][0] == infos["distance_to_goal"][0] > 0.2
    assert math.isclose(ep["r"][0], rew1[0] + rew2[0], abs_tol=1e-12)
    assert math.isclose(ep["r"][0], -0.02 + v.envs[0].task.start_distance - infos["distance_to_goal"][0], abs_tol=1e-9)
    assert ep["l"][1] == 0 and ep["r"][1] == 0.0
    obs, rew, term, trunc, infos = v.step(np.array([F, L]))  # env 0 resets and ignores its action
    assert rew[0] == 0.0 and not term[0] and infos["num_steps"][0] == 0 and np.allclose(obs["gps"][0], 0)
    assert v.envs[0].current_episode.episode_id != first[0] and infos["num_steps"][1] == 3
    v.close()


def test_batched_streams_are_seeded_per_sub_env(local_dataset):
    def streams(seed):
        v = BatchedEnv([lambda: PointNavEnv(CFG, dataset=local_dataset, shuffle=True) for _ in range(2)])
        v.reset(seed=seed)
        out = [[e.current_episode.episode_id] for e in v.envs]
        for _ in range(5):
            _, _, term, _, _ = v.step(np.array([STOP, STOP]))
            v.step(np.array([STOP, STOP]))  # the autoreset step
            for i, e in enumerate(v.envs):
                out[i].append(e.current_episode.episode_id)
        return out

    a, b = streams(7), streams(7)
    assert a == b  # deterministic
    assert a[0] != a[1]  # the same episodes, each sub-environment in its own order
    assert streams(8) != a
    with pytest.raises(ValueError, match="other spaces"):
        BatchedEnv([PointNavEnv(CFG, dataset=local_dataset), PointNavEnv(EnvConfig(), dataset=local_dataset)])


def test_batched_objectnav_keeps_its_infos_and_gains_episode_stats(val_dataset, small_config):
    v = BatchedObjectNavEnv(2, small_config, dataset=val_dataset)
    v.reset(seed=0)
    _, _, term, _, infos = v.step(np.array([STOP, L]))
    assert term.tolist() == [True, False] and infos["_episode"].tolist() == [True, False]
    assert infos["object_category"].dtype == object and infos["num_steps"].dtype == np.int64
    assert infos["collided"].dtype == np.bool_ and infos["_collided"].all()
    assert infos["episode"]["spl"][0] == infos["spl"][0] and infos["episode"]["l"].tolist() == [1, 0]
    v.close()


def test_threaded_batched_pointnav_gives_identical_steps(local_dataset):
    a = BatchedPointNavEnv(2, CFG, dataset=local_dataset, shuffle=True)
    b = BatchedPointNavEnv(2, CFG, dataset=local_dataset, shuffle=True, threads=2)
    oa, _ = a.reset(seed=4)
    ob, _ = b.reset(seed=4)
    rng = np.random.default_rng(2)
    for _ in range(12):
        acts = rng.integers(0, 4, size=2)
        oa, ra, *_ = a.step(acts)
        ob, rb, *_ = b.step(acts)
        assert np.array_equal(oa["depth"], ob["depth"]) and np.array_equal(oa[POINTGOAL], ob[POINTGOAL])
        assert np.array_equal(ra, rb)
    a.close()
    b.close()


def test_waypoint_goals_move_along_the_path_and_keep_the_goals_metrics(scene_dir):
    goal = at((6.0, 6.0), 0.0, 4.0, 0.0)  # 4 m straight ahead
    ep = episode(goal, eid="far")
    moving = PointNavConfig(waypoint_lookahead=1.5)
    assert moving.uses_waypoints("far") and not PointNavConfig().uses_waypoints("far")
    env = make_env(scene_dir, ep, pointnav=moving)
    obs, _ = env.reset(options={"episode_index": 0})
    rho, phi = obs[POINTGOAL]
    assert rho == pytest.approx(1.5, abs=0.15) and abs(phi) < 0.1  # 1.5 m ahead toward the goal, not 4 m
    for _ in range(8):  # 2 m forward: the waypoint stays ahead, the goal's distance falls
        obs, _, _, _, info = env.step(F)
    assert obs[POINTGOAL][0] == pytest.approx(1.5, abs=0.15)
    assert info["distance_to_goal"] == pytest.approx(2.0, abs=0.05)
    for _ in range(4):
        obs, _, _, _, info = env.step(F)
    assert obs[POINTGOAL][0] == pytest.approx(1.0, abs=0.05)  # within 1.5 m: the goal itself
    # the fraction picks episodes by id, the same every time
    half = PointNavConfig(waypoint_lookahead=1.0, waypoint_fraction=0.5)
    picks = [half.uses_waypoints(str(k)) for k in range(400)]
    assert picks == [half.uses_waypoints(str(k)) for k in range(400)] and 150 < sum(picks) < 250
    for bad in ({"waypoint_lookahead": -1.0}, {"waypoint_fraction": 1.5}, {"waypoint_lookahead": float("inf")}):
        with pytest.raises(ValueError, match="waypoint"):
            PointNavConfig(**bad)
    for name in ("slack_reward", "success_reward"):  # (the waypoint keys once hid this check)
        with pytest.raises(ValueError, match=name):
            PointNavConfig(**{name: float("nan")})
