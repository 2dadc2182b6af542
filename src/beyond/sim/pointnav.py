"""The PointNav task of the simulator (SPEC.md section 8) and its gymnasium env ``beyond/PointNav-v0``.

Same scenes, sensors, kinematics and action ids as ObjectNav (``beyond.sim.task.EmbodiedTask``);
the goal is a point. Observations: ``rgb``, ``depth``, ``gps``, ``compass`` (as ObjectNav) and
``pointgoal_with_gps_compass``: float32 (2,) [rho, phi] of the goal relative to the agent's current
pose (rho metres, phi radians, positive = goal to the left; ``beyond.sim.geometry.polar_goal``).

Metrics (habitat-lab PointNav): ``distance_to_goal`` the geodesic distance to the goal point,
``success`` STOP called with distance_to_goal < ``PointNavConfig.success_distance`` (0.2; the
ObjectNav ``TaskConfig.success_distance`` is not used), ``spl`` with d0 the geodesic start
distance, ``softspl``. Reward (habitat-lab's PointNav): ``slack_reward`` (-0.01) per step, plus the
decrease of the geodesic distance, plus ``success_reward`` (2.5) on success. Episodes end on STOP
(``terminated``) or after ``TaskConfig.max_steps`` (500) steps (``truncated``).

The episode datasets, their checks and their generation are in ``beyond.sim.pointnav_dataset``
(re-exported here).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from gymnasium import spaces

from beyond.config import from_dict
from beyond.sim.config import EnvConfig, EpisodeConfig
from beyond.sim.env import DatasetEnv, make_config, sensor_spaces
from beyond.sim.geometry import polar_goal
from beyond.sim.metrics import soft_spl, spl, success
from beyond.sim.pointnav_dataset import (  # noqa: F401  (re-exported)
    GEODESIC_TO_EUCLID_RATIO, GOAL_RADIUS, LOCAL, STANDARD, PointGoal, PointNavDataset, PointNavEpisode,
    check_episode, generate_pointnav_dataset, goal_distance_field, scene_pointnav_episodes,
)
from beyond.sim.task import EmbodiedTask

POINTGOAL = "pointgoal_with_gps_compass"

__all__ = ["POINTGOAL", "PointNavConfig", "PointNavTask", "PointNavEnv", "make_pointnav_config",
           "generated_pointnav_dataset", "resolve_pointnav_dataset", "pointnav_observation_space",
           "LOCAL", "STANDARD", "GOAL_RADIUS", "GEODESIC_TO_EUCLID_RATIO", "PointGoal", "PointNavEpisode",
           "PointNavDataset", "check_episode", "goal_distance_field", "generate_pointnav_dataset",
           "scene_pointnav_episodes"]


@dataclass(frozen=True)
class PointNavConfig:
    """PointNav's own settings (the sensors, kinematics and step limit are EnvConfig's)."""

    SECTION = "pointnav"
    success_distance: float = 0.2  # metres, habitat-lab's PointNav SUCCESS_DISTANCE
    slack_reward: float = -0.01  # per step
    success_reward: float = 2.5
    # Moving goals, as the modular agent hands its planner (a point some metres along the re-planned
    # path): with waypoint_lookahead > 0, the pointgoal sensor of a waypoint_fraction of the episodes
    # (chosen by episode id) reads the point waypoint_lookahead metres along the shortest path to the
    # goal that is in clear line of sight (``DistanceField.waypoint``), the goal itself within that
    # distance. Success, SPL and the reward stay those of the goal.
    waypoint_lookahead: float = 0.0  # metres; 0: the goal itself (habitat's PointNav)
    waypoint_fraction: float = 1.0

    def __post_init__(self):
        if not (self.success_distance > 0 and math.isfinite(self.success_distance)):
            raise ValueError(f"success_distance must be a positive number, got {self.success_distance}")
        if not (self.waypoint_lookahead >= 0 and math.isfinite(self.waypoint_lookahead)):
            raise ValueError(f"waypoint_lookahead must be >= 0 metres, got {self.waypoint_lookahead}")
        if not 0.0 <= self.waypoint_fraction <= 1.0:
            raise ValueError(f"waypoint_fraction must be in [0, 1], got {self.waypoint_fraction}")
        for name in ("slack_reward", "success_reward"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")

    def uses_waypoints(self, episode_id: str) -> bool:
        """Whether the episode's pointgoal reads waypoints (a fixed hash of its id: the same every
        run and every resume)."""
        if self.waypoint_lookahead <= 0 or self.waypoint_fraction <= 0:
            return False
        return zlib.crc32(episode_id.encode()) % 10_000 < self.waypoint_fraction * 10_000


def make_pointnav_config(pointnav: PointNavConfig | dict | None) -> PointNavConfig:
    if pointnav is None:
        return PointNavConfig()
    if isinstance(pointnav, dict):
        return from_dict(PointNavConfig, pointnav, "pointnav")
    if not isinstance(pointnav, PointNavConfig):
        raise TypeError(f"pointnav must be a PointNavConfig or a dict, got {type(pointnav).__name__}")
    return pointnav


class PointNavTask(EmbodiedTask):
    """PointNav on an embedded scene. Ground truth, as for ObjectNav: ``assets``, ``agent_state``
    and ``goal_field`` (the geodesic DistanceField to the goal point).

    The goal field is searched only up to the episode's recorded geodesic start distance plus
    ``FIELD_MARGIN`` (that search is most of a reset's cost) and searched again with twice the
    bound whenever the agent gets beyond it; distances are the same either way (exact below the
    bound). The last ``FIELD_CACHE`` goals' fields are kept (consecutive episodes of one goal,
    repeated evaluation episodes)."""

    FIELD_MARGIN = 1.0  # metres
    FIELD_CACHE = 4

    def __init__(self, config: EnvConfig = EnvConfig(), pointnav: PointNavConfig = PointNavConfig(),
                 scene_dir: str | None = None):
        super().__init__(config, scene_dir)
        self.pointnav = pointnav
        self.episode: PointNavEpisode | None = None
        self.waypoints = False

    # ---- episode lifecycle -----------------------------------------------------------------
    def reset(self, episode: PointNavEpisode) -> dict:
        if not isinstance(episode, PointNavEpisode):
            raise TypeError(f"expected a PointNavEpisode, got {type(episode).__name__}")
        self._load_scene(episode)
        start = self._check_start(episode)
        key = (episode.scene_id, episode.goals)
        geo = episode.info.get("geodesic_distance")
        limit = float(geo) + self.FIELD_MARGIN if isinstance(geo, (int, float)) and math.isfinite(geo) else math.inf
        fld = self._cached_field(key, lambda: goal_distance_field(episode, self.assets, limit),
                                 fresh=lambda f: f.navgrid is self.assets.navgrid)
        self._field_key = key
        self.goal_field = fld
        gx, _, gz = episode.goal_position
        self.goal_xz = (gx, gz)
        self.waypoints = self.pointnav.uses_waypoints(episode.episode_id)
        self._begin(episode, start)
        self.start_distance = self.distance_to_goal()
        if not math.isfinite(self.start_distance):
            raise ValueError(f"episode {episode.episode_id}: the goal is not reachable from the start in "
                             f"{episode.scene_id}")
        return self.observations()

    # ---- observations and metrics ------------------------------------------------------------
    def _goal_observations(self) -> dict:
        s = self.agent_state
        return {POINTGOAL: polar_goal((s.position[0], s.position[2]), s.yaw, self.observed_goal())}

    def observed_goal(self) -> tuple[float, float]:
        """(x, z) the pointgoal sensor reads: the goal, or this step's waypoint toward it."""
        if not self.waypoints:
            return self.goal_xz
        p = self.agent_state.position
        self.distance_to_goal()  # extends a bounded field past the agent first
        w = self.goal_field.waypoint(p[0], p[2], self.pointnav.waypoint_lookahead)
        return self.goal_xz if w is None else w

    def distance_to_goal(self) -> float:
        """Geodesic distance from the agent to the goal point (the nearest goal if several)."""
        p = self.agent_state.position
        d = float(self.goal_field.distance(p[0], p[2]))
        while not d < self.goal_field.max_distance and math.isfinite(self.goal_field.max_distance):
            # beyond the searched bound: search again, twice as far (the whole scene past 64 m)
            limit = 2.0 * self.goal_field.max_distance
            self.goal_field = goal_distance_field(self.episode, self.assets, limit if limit < 64.0 else math.inf)
            self._field_cache[self._field_key] = self.goal_field
            d = float(self.goal_field.distance(p[0], p[2]))
        return d

    def get_metrics(self) -> dict:
        d = self.distance_to_goal()
        s = success(self.called_stop, d, self.pointnav.success_distance)
        return {
            "distance_to_goal": d,
            "success": s,
            "spl": spl(s, self.start_distance, self.path_length),
            "softspl": soft_spl(d, self.start_distance, self.path_length),
        }


# ------------------------------------------------------------------------------------------
# Gymnasium environment
# ------------------------------------------------------------------------------------------
@lru_cache(maxsize=4)
def generated_pointnav_dataset(config: EpisodeConfig) -> PointNavDataset:
    """The episodes of an EpisodeConfig as PointNav (its split, scenes, count, geodesic range, seed)."""
    return generate_pointnav_dataset(config.split, config.num_scenes, config.first_scene, config.episodes_per_scene,
                                     config.min_geodesic, config.max_geodesic, config.seed, progress=False)


def resolve_pointnav_dataset(dataset, config: EnvConfig) -> PointNavDataset:
    if dataset is None:
        return generated_pointnav_dataset(config.episodes)
    if isinstance(dataset, PointNavDataset):
        return dataset
    if isinstance(dataset, (str, Path)):
        return PointNavDataset.load(dataset)
    raise TypeError(f"dataset must be a PointNavDataset, a path or None, got {type(dataset).__name__}")


def pointnav_observation_space(config: EnvConfig) -> spaces.Dict:
    d = sensor_spaces(config)
    d[POINTGOAL] = spaces.Box(np.array([0.0, -np.pi], dtype=np.float32), np.array([np.inf, np.pi], dtype=np.float32),
                              (2,), np.float32)
    return spaces.Dict(d)


class PointNavEnv(DatasetEnv):
    """``beyond/PointNav-v0``. ``dataset``: a PointNavDataset, a path to a json.gz file, or None
    (generated from ``config.episodes``). ``reset(seed=..., options={"episode_index": k} or
    {"episode_id": "..."})`` as ObjectNavEnv. With ``shuffle``, the order is drawn from the env's
    ``np_random`` (at the first reset too, seeded or not) and drawn again after every pass;
    ``group_by_scene`` (default) keeps each scene's episodes together (scenes in a random order,
    episodes shuffled within each), as Habitat's episode iterator does, so that scene assets are
    built once per pass, and within a scene the episodes of one goal together (so its distance
    field is computed once; see ``generate_pointnav_dataset(episodes_per_goal=...)``).
    ``info``: the metrics, ``collided``, ``num_steps``, ``num_collisions``, ``episode_id``,
    ``scene_id``."""

    reshuffle_each_pass = True

    def __init__(self, config: EnvConfig | dict | None = None, dataset=None, shuffle: bool = False,
                 render_mode: str | None = None, scene_dir: str | None = None,
                 pointnav: PointNavConfig | dict | None = None, group_by_scene: bool = True):
        self.config = make_config(config)
        self.pointnav = make_pointnav_config(pointnav)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unsupported render_mode {render_mode!r}; only 'rgb_array'")
        self.render_mode = render_mode
        self.dataset = resolve_pointnav_dataset(dataset, self.config)
        if not self.dataset.episodes:
            raise ValueError("the episode dataset is empty")
        self.task = PointNavTask(self.config, self.pointnav, scene_dir)
        self.slack_reward = self.pointnav.slack_reward
        self.success_reward = self.pointnav.success_reward
        self.observation_space = pointnav_observation_space(self.config)
        self._init_episodes(shuffle, None, group_by_scene)

    def _goal_key(self, episode):
        return episode.goals

    def _reset_task(self, episode) -> dict:
        return self.task.reset(episode)
