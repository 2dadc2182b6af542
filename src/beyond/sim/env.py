"""Gymnasium environment ``beyond/ObjectNav-v0`` over ObjectNavTask.

Episodes come from a dataset (an ``ObjectNavDataset`` or a path to a json.gz file) or, if none is
given, are generated from ``config.episodes``. ``reset(seed=...)`` restarts the episode order
(shuffled with that seed when ``shuffle=True``); ``options={"episode_index": k}`` or
``{"episode_id": "..."}`` picks one. ``terminated`` is True when STOP was called, ``truncated``
when the step limit (500) was reached. ``info`` always holds the metrics of habitat-lab
(``distance_to_goal``, ``success``, ``spl``, ``softspl``) plus ``collided``, ``num_steps`` and the
episode's ids; ``success``/``spl`` are final once the episode has ended.

The reward is a plain shaping signal, not part of the challenge: -1e-4 per step, the decrease in
geodesic distance to the goal, +2.5 on success (the paper's reward without its imitation term,
which needs the agent's planner; the RL code adds that).

``DatasetEnv`` is what ObjectNavEnv shares with ``beyond.sim.pointnav.PointNavEnv``: the episode
order, the reset options, the reward of habitat-lab's shape and the info dict.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from beyond.config import from_dict
from beyond.sim.categories import NUM_CATEGORIES
from beyond.sim.config import EnvConfig, EpisodeConfig
from beyond.sim.dataset import ObjectNavDataset
from beyond.sim.actions import NUM_ACTIONS, parse_action
from beyond.sim.task import ObjectNavTask

STEP_PENALTY = 1e-4
SUCCESS_REWARD = 2.5


@lru_cache(maxsize=4)
def generated_dataset(config: EpisodeConfig) -> ObjectNavDataset:
    from beyond.sim.episodes import generate_dataset

    return generate_dataset(config, progress=False)


def resolve_dataset(dataset, config: EnvConfig) -> ObjectNavDataset:
    if dataset is None:
        return generated_dataset(config.episodes)
    if isinstance(dataset, ObjectNavDataset):
        return dataset
    if isinstance(dataset, (str, Path)):
        return ObjectNavDataset.load(dataset)
    raise TypeError(f"dataset must be an ObjectNavDataset, a path or None, got {type(dataset).__name__}")


def sensor_spaces(config: EnvConfig) -> dict:
    """The spaces of the sensors every task has: rgb, depth, gps, compass and, when configured, the
    ground-truth semantic sensors (the goal sensor is the task's own)."""
    s = config.sensor
    depth_hi = 1.0 if s.normalize_depth else s.max_depth
    depth_lo = 0.0 if s.normalize_depth else s.min_depth
    d = {
        "rgb": spaces.Box(0, 255, (s.height, s.width, 3), np.uint8),
        "depth": spaces.Box(depth_lo, depth_hi, (s.height, s.width, 1), np.float32),
        "gps": spaces.Box(-np.inf, np.inf, (2,), np.float32),
        "compass": spaces.Box(-np.pi, np.pi, (1,), np.float32),
    }
    if s.semantic:
        d["semantic"] = spaces.Box(0, np.iinfo(np.int32).max, (s.height, s.width, 1), np.int32)
    if s.semantic_category:
        d["semantic_category"] = spaces.Box(-1, NUM_CATEGORIES - 1, (s.height, s.width, 1), np.int16)
    return d


def observation_space(config: EnvConfig) -> spaces.Dict:
    d = sensor_spaces(config)
    d = {"rgb": d.pop("rgb"), "depth": d.pop("depth"),
         "objectgoal": spaces.Box(0, NUM_CATEGORIES - 1, (1,), np.int64), **d}
    return spaces.Dict(d)


def make_config(config: EnvConfig | dict | None) -> EnvConfig:
    if config is None:
        return EnvConfig()
    if isinstance(config, dict):
        return from_dict(EnvConfig, config, "env")
    if not isinstance(config, EnvConfig):
        raise TypeError(f"config must be an EnvConfig or a dict, got {type(config).__name__}")
    return config


class DatasetEnv(gym.Env):
    """A gymnasium env over a task and an episode dataset (``dataset.episodes``). Subclasses set
    ``dataset``, ``task``, ``observation_space``, ``slack_reward``, ``success_reward`` and call
    ``_init_episodes``; they define ``_reset_task(episode)`` and may add ``_episode_info()``.

    Episode order: the dataset's, or with ``shuffle`` a permutation drawn from ``np_random`` at
    every seeded reset (``_episode_order``). With ``group_by_scene`` too, the permutation keeps
    each scene's episodes together (scenes in a random order) and within a scene the episodes of
    one goal (``_goal_key``) together, as Habitat's episode iterator does: scene assets are then
    built once per scene visit and each goal's distance field once. The reward: ``slack_reward`` per step, plus the
    decrease of ``info["distance_to_goal"]``, plus ``success_reward`` on success."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    RESET_OPTIONS = ("episode_index", "episode_id")
    reshuffle_each_pass = False  # with shuffle, a new permutation after every pass over the episodes

    def _init_episodes(self, shuffle: bool, order: np.ndarray | None, group_by_scene: bool = False) -> None:
        self.shuffle = shuffle
        self.group_by_scene = bool(group_by_scene)
        groups: dict[str, dict] = {}
        for k, e in enumerate(self.dataset.episodes):
            groups.setdefault(e.scene_id, {}).setdefault(self._goal_key(e), []).append(k)
        self._scene_groups = [[np.array(v, dtype=np.int64) for v in g.values()] for g in groups.values()]
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self._order = order  # None: drawn at the first reset
        self._cursor = 0
        self._last_obs = None

    @property
    def current_episode(self):
        return self.task.episode

    def _goal_key(self, episode):
        """Episodes with equal keys share a goal distance field."""
        raise NotImplementedError

    def _episode_order(self) -> np.ndarray:
        n = len(self.dataset.episodes)
        if not self.shuffle:
            return np.arange(n)
        if not self.group_by_scene:
            return self.np_random.permutation(n)
        rng = self.np_random
        parts = []
        for s in rng.permutation(len(self._scene_groups)):
            scene = self._scene_groups[s]
            parts.extend(rng.permutation(scene[g]) for g in rng.permutation(len(scene)))
        return np.concatenate(parts)

    def _next_index(self, options) -> int:
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"reset options must be a dict, got {type(options).__name__}")
        unknown = sorted(set(options or {}) - set(self.RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid options: {', '.join(self.RESET_OPTIONS)}")
        if options and len(options) > 1:
            raise ValueError("give one of the reset options episode_index and episode_id, not both")
        if options and "episode_index" in options:
            k = int(options["episode_index"])
            if not 0 <= k < len(self.dataset.episodes):
                raise ValueError(f"episode_index {k} outside 0..{len(self.dataset.episodes) - 1}")
            return k
        if options and "episode_id" in options:
            for k, e in enumerate(self.dataset.episodes):
                if e.episode_id == str(options["episode_id"]):
                    return k
            raise ValueError(f"no episode with id {options['episode_id']!r}")
        if self._cursor >= len(self._order):
            self._cursor = 0
            if self.shuffle and self.reshuffle_each_pass:
                self._order = self._episode_order()
        k = int(self._order[self._cursor])
        self._cursor += 1
        return k

    def _reset_task(self, episode) -> dict:
        raise NotImplementedError

    def _episode_info(self) -> dict:
        return {}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None or self._order is None:
            self._order = self._episode_order()
            self._cursor = 0
        self._episode_index = self._next_index(options)
        episode = self.dataset.episodes[self._episode_index]
        obs = self._reset_task(episode)
        self._prev_distance = self.task.start_distance
        self._last_obs = obs
        return obs, self._info()

    def step(self, action):
        if self.task.episode is None:
            raise RuntimeError("call reset() before step(): no episode has started")
        obs = self.task.step(parse_action(action))
        info = self._info()
        d = info["distance_to_goal"]
        reward = self.slack_reward + (self._prev_distance - d) + self.success_reward * info["success"]
        self._prev_distance = d
        terminated = self.task.called_stop
        truncated = self.task.episode_over and not terminated
        self._last_obs = obs
        return obs, float(reward), terminated, truncated, info

    def get_state(self) -> dict:
        """Everything the next steps depend on: the episode order and cursor, the random generator,
        the current episode and its progress (restored exactly by ``set_state``)."""
        if self.task.episode is None:
            raise RuntimeError("get_state() before the first reset()")
        return {"order": None if self._order is None else [int(k) for k in self._order], "cursor": self._cursor,
                "np_random": self.np_random.bit_generator.state, "episode_index": self._episode_index,
                "prev_distance": self._prev_distance, "task": self.task.get_state()}

    def set_state(self, state: dict) -> dict:
        """Restores ``get_state``'s state (same dataset and config); returns the observations."""
        self.np_random.bit_generator.state = state["np_random"]
        self._order = None if state["order"] is None else np.array(state["order"], dtype=np.int64)
        self._cursor = int(state["cursor"])
        self._episode_index = int(state["episode_index"])
        self._reset_task(self.dataset.episodes[self._episode_index])
        obs = self.task.set_state(state["task"])
        self._prev_distance = float(state["prev_distance"])
        self._last_obs = obs
        return obs

    def _info(self) -> dict:
        t = self.task
        info = t.get_metrics()
        info.update(collided=t.collided, num_steps=t.num_steps, num_collisions=t.num_collisions,
                    episode_id=t.episode.episode_id, scene_id=t.episode.scene_id)
        info.update(self._episode_info())
        return info

    def render(self):
        if self._last_obs is None:
            return None
        return self._last_obs["rgb"].copy()


class ObjectNavEnv(DatasetEnv):
    slack_reward = -STEP_PENALTY
    success_reward = SUCCESS_REWARD

    def __init__(self, config: EnvConfig | dict | None = None, dataset=None, shuffle: bool = False,
                 render_mode: str | None = None, scene_dir: str | None = None, group_by_scene: bool = True):
        self.config = make_config(config)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unsupported render_mode {render_mode!r}; only 'rgb_array'")
        self.render_mode = render_mode
        self.dataset = resolve_dataset(dataset, self.config)
        if not self.dataset.episodes:
            raise ValueError("the episode dataset is empty")
        self.task = ObjectNavTask(self.config, scene_dir)
        self.observation_space = observation_space(self.config)
        self._init_episodes(shuffle, np.arange(len(self.dataset.episodes)), group_by_scene)

    def _goal_key(self, episode):
        return episode.goals_key

    def _reset_task(self, episode) -> dict:
        return self.task.reset(episode, self.dataset.goals_for(episode))

    def _episode_info(self) -> dict:
        return {"object_category": self.task.episode.object_category}
