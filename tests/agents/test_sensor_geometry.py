"""The agent takes its camera geometry from the environment's SensorConfig (one definition):
with another width and field of view its map still lands walls in the right cells."""

from dataclasses import replace

import numpy as np
import pytest

from beyond.agents.base import run_episode
from beyond.agents.factory import build_agent
from beyond.mapping.semantic_map import OCCUPIED
from beyond.sim.config import EnvConfig, EpisodeConfig, SensorConfig
from beyond.sim.env import ObjectNavEnv
from beyond.sim.episodes import generate_dataset
from beyond.sim.geometry import forward_vector
from beyond.sim.topdown import footprint_raster

WIDE = SensorConfig(width=320, height=240, hfov=90.0)


def _occupied_cells_on_truth(agent, task, tolerance_cells: int = 1) -> float:
    """Fraction of the agent's occupied map cells whose centre lies within ``tolerance_cells`` of a
    ground-truth footprint (walls, furniture, objects) of the scene."""
    m = agent.map
    truth, origin = footprint_raster(task.assets.scene, m.config.resolution, m.config.min_height, m.config.max_height)
    solid = truth >= 0
    grown = solid.copy()
    for di in range(-tolerance_cells, tolerance_cells + 1):
        for dj in range(-tolerance_cells, tolerance_cells + 1):
            grown |= np.roll(np.roll(solid, di, 0), dj, 1)
    rows, cols = np.nonzero(m.grid[OCCUPIED])
    fw, rt = m.cell_to_episodic(rows, cols)
    (fx, fz), (sx, sz) = forward_vector(task.start_yaw), task.start_xz
    x = sx + fw * fx + rt * -fz
    z = sz + fw * fz + rt * fx
    i = np.floor((x - origin[0]) / m.config.resolution).astype(int)
    j = np.floor((z - origin[1]) / m.config.resolution).astype(int)
    inside = (i >= 0) & (i < solid.shape[0]) & (j >= 0) & (j < solid.shape[1])
    hits = np.zeros(len(rows), bool)
    hits[inside] = grown[i[inside], j[inside]]
    return float(hits.mean())


@pytest.fixture(scope="module")
def wide_env():
    ds = generate_dataset(EpisodeConfig(split="val", num_scenes=1, first_scene=3, episodes_per_scene=3),
                          progress=False)
    cfg = EnvConfig(sensor=WIDE)
    return cfg, ObjectNavEnv(replace(cfg, sensor=replace(WIDE, semantic_category=True)), dataset=ds)


def test_frontier_agent_with_a_wide_camera_maps_walls_where_they_are_and_succeeds(wide_env):
    cfg, env = wide_env
    agent = build_agent("frontier", env=cfg)
    assert agent.map.sensor == WIDE and agent.stop_rule.sensor == WIDE
    results = []
    for k in range(3):
        info = run_episode(agent, env, k)
        results.append((info["success"], _occupied_cells_on_truth(agent, env.task)))
    assert all(s == 1.0 for s, _ in results), results
    assert min(f for _, f in results) > 0.97, results


def test_an_agent_told_the_wrong_field_of_view_misplaces_walls(wide_env):
    """The same camera with the agent assuming the challenge's 79 degrees: the check above fails."""
    cfg, env = wide_env
    wrong = build_agent("frontier", env=replace(cfg, sensor=replace(WIDE, hfov=79.0)))
    right = build_agent("frontier", env=cfg)
    fractions = []
    for agent in (right, wrong):
        agent.reset()
        obs, _ = env.reset(options={"episode_index": 0})
        for _ in range(12):  # the initial look around: a full turn of views
            obs, *_ = env.step(agent.act(obs)["action"])
        fractions.append(_occupied_cells_on_truth(agent, env.task))
    assert fractions[0] > 0.97 and fractions[1] < fractions[0] - 0.1, fractions


def test_depth_in_metres_is_normalised_for_the_map():
    """A sensor that reports metres (normalize_depth=False) gives the same map as the normalised one."""
    ds = generate_dataset(EpisodeConfig(split="val", num_scenes=1, episodes_per_scene=1), progress=False)
    maps = []
    for normalise in (True, False):
        sensor = SensorConfig(width=64, height=48, normalize_depth=normalise)
        env = ObjectNavEnv(EnvConfig(sensor=replace(sensor, semantic_category=True)), dataset=ds)
        agent = build_agent("frontier", env=EnvConfig(sensor=sensor))
        agent.reset()
        obs, _ = env.reset(options={"episode_index": 0})
        assert (obs["depth"].max() > 1.0) == (not normalise)
        for _ in range(6):
            obs, *_ = env.step(agent.act(obs)["action"])
        maps.append(agent.map.grid.copy())
    assert maps[0][OCCUPIED].sum() > 50
    assert np.array_equal(maps[0], maps[1])
