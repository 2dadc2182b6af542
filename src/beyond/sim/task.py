"""The Habitat Challenge 2021 ObjectNav task on an embedded scene (SPEC.md sections 1-2).

``ObjectNavTask`` is the simulator core with Habitat's shape: ``reset(episode, goals)`` gives the
first observations, ``step(action)`` the next ones, ``episode_over`` and ``get_metrics()`` follow
habitat-lab's definitions. Observations are what an agent may use; the ground truth (the scene,
the agent's world pose, the goal distance field) is exposed only through the explicitly named
attributes ``assets``, ``agent_state`` and ``goal_field``, for oracles and tests.

``EmbodiedTask`` holds what every task of the simulator shares (scene assets, the start check,
kinematics and action ids, the cameras, the episode counters, the rgb/depth/gps/compass sensors);
``ObjectNavTask`` here and ``beyond.sim.pointnav.PointNavTask`` add their goal, its sensor and
their metrics.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from beyond.sim.actions import LOOK_UP, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, parse_action
from beyond.sim.assets import load_assets
from beyond.sim.categories import require_category
from beyond.sim.config import EnvConfig
from beyond.sim.dataset import ObjectGoal, ObjectNavEpisode
from beyond.sim.geometry import episodic_compass, episodic_gps, quaternion_to_yaw, wrap_angle
from beyond.sim.goals import view_point_array
from beyond.sim.metrics import soft_spl, spl, success
from beyond.sim.navigation import move_forward
from beyond.sim.renderer import Renderer

@dataclass
class AgentState:
    """The agent's ground-truth world pose: floor position (x, y, z), yaw and camera pitch (rad)."""

    position: np.ndarray
    yaw: float
    pitch: float = 0.0


class EmbodiedTask:
    """The machinery shared by the simulator's tasks. A subclass's ``reset`` calls ``_load_scene``,
    ``_check_start`` and ``_begin`` (in that order, with its own goal checks between them) and
    defines ``_goal_observations`` (its goal sensor), ``distance_to_goal`` and ``get_metrics``."""

    FIELD_CACHE = 4  # goal distance fields kept, least recently used dropped first

    def __init__(self, config: EnvConfig = EnvConfig(), scene_dir: str | None = None):
        self.config = config
        self.scene_dir = scene_dir if scene_dir is not None else (config.scenes_dir or None)
        self.episode = None
        self.renderer: Renderer | None = None
        self.episode_over = True
        self._field_cache: OrderedDict = OrderedDict()

    def _cached_field(self, key, make, fresh=lambda value: True):
        """The goal field (or whatever ``make()`` gives) cached under ``key``, made again when
        absent or not ``fresh``; the cache keeps the ``FIELD_CACHE`` most recently used."""
        value = self._field_cache.pop(key, None)
        if value is None or not fresh(value):
            value = make()
        self._field_cache[key] = value
        while len(self._field_cache) > self.FIELD_CACHE:
            self._field_cache.popitem(last=False)
        return value

    # ---- episode lifecycle -----------------------------------------------------------------
    def _load_scene(self, episode) -> None:
        task = self.config.task
        self.assets = load_assets(episode.scene_id, self.scene_dir, task.agent_radius, task.agent_height)

    def _check_start(self, episode) -> np.ndarray:
        """The episode's start position, checked to be on the navigable area of the loaded scene."""
        start = np.array(episode.start_position, dtype=np.float64)
        if not np.all(np.isfinite(start)) or not self.assets.navgrid.is_navigable(start[0], start[2]):
            raise ValueError(f"episode {episode.episode_id}: start position {episode.start_position} is not on the "
                             f"navigable area of {episode.scene_id}")
        return start

    def _begin(self, episode, start: np.ndarray) -> None:
        """Places the agent at the start and zeroes the episode's counters (the goal is set up)."""
        yaw = quaternion_to_yaw(episode.start_rotation)
        self.episode = episode
        self.agent_state = AgentState(start.copy(), yaw, 0.0)
        self.start_xz, self.start_yaw = (start[0], start[2]), yaw
        if self.renderer is None or self.renderer.scene is not self.assets.compiled:
            # One renderer per task (cheap: the acceleration grid is cached per scene), so that
            # tasks on different threads never wait for each other.
            sensor = self.config.sensor
            self.renderer = self.assets.renderer(sensor.width, sensor.height, sensor.hfov)
        self.num_steps = 0
        self.num_collisions = 0
        self.collided = False
        self.called_stop = False
        self.path_length = 0.0
        self.episode_over = False

    def step(self, action) -> dict:
        if self.episode is None:
            raise RuntimeError("call reset() before step(): no episode has started")
        if self.episode_over:
            raise RuntimeError("episode is over; call reset() before step()")
        a = parse_action(action)
        task, s = self.config.task, self.agent_state
        self.collided = False
        if a == STOP:
            self.called_stop = True
        elif a == MOVE_FORWARD:
            x, z, collided = move_forward(self.assets.obstacles, s.position[0], s.position[2], s.yaw,
                                          task.forward_step, task.agent_radius)
            self.path_length += math.hypot(x - s.position[0], z - s.position[2])
            s.position[0], s.position[2] = x, z
            self.collided = bool(collided)
            self.num_collisions += int(collided)
        elif a in (TURN_LEFT, TURN_RIGHT):
            sign = 1.0 if a == TURN_LEFT else -1.0
            s.yaw = wrap_angle(s.yaw + sign * math.radians(task.turn_angle))
        else:
            sign = 1.0 if a == LOOK_UP else -1.0
            limit = math.radians(task.max_tilt)
            s.pitch = float(np.clip(s.pitch + sign * math.radians(task.tilt_angle), -limit, limit))
        self.num_steps += 1
        if self.called_stop or self.num_steps >= task.max_steps:
            self.episode_over = True
        return self.observations()

    # ---- observations ------------------------------------------------------------------------
    # Fields of an episode in progress, beyond the episode itself and its start (``get_state``).
    STATE_FIELDS = ("num_steps", "num_collisions", "collided", "called_stop", "path_length", "episode_over")

    def get_state(self) -> dict:
        """The episode's progress: the agent's pose and the counters (for exact training resumes)."""
        s = self.agent_state
        return {"position": [float(v) for v in s.position], "yaw": float(s.yaw), "pitch": float(s.pitch),
                **{k: getattr(self, k) for k in self.STATE_FIELDS}}

    def set_state(self, state: dict) -> dict:
        """After ``reset`` of the same episode: puts the agent and the counters where ``state``
        says; returns the observations from there."""
        self.agent_state.position[:] = state["position"]
        self.agent_state.yaw, self.agent_state.pitch = float(state["yaw"]), float(state["pitch"])
        for k in self.STATE_FIELDS:
            setattr(self, k, type(getattr(self, k))(state[k]))
        return self.observations()

    def _goal_observations(self) -> dict:
        """The task's goal sensor(s), placed after rgb and depth."""
        raise NotImplementedError

    def observations(self) -> dict:
        sensor, s = self.config.sensor, self.agent_state
        cam = np.array([s.position[0], s.position[1] + sensor.sensor_height, s.position[2]])
        frame = self.renderer.render(cam, s.yaw, s.pitch)
        depth = frame.depth  # a fresh float32 array that belongs to us: normalise in place
        np.clip(depth, sensor.min_depth, sensor.max_depth, out=depth)
        if sensor.normalize_depth:
            depth -= np.float32(sensor.min_depth)
            depth *= np.float32(1.0 / (sensor.max_depth - sensor.min_depth))
        obs = {"rgb": frame.rgb, "depth": depth[..., None]}
        obs.update(self._goal_observations())
        obs["gps"] = episodic_gps(self.start_xz, self.start_yaw, (s.position[0], s.position[2]))
        obs["compass"] = episodic_compass(self.start_yaw, s.yaw)
        if sensor.semantic:
            obs["semantic"] = frame.instance[..., None]
        if sensor.semantic_category:
            obs["semantic_category"] = self.assets.compiled.instance_task_id[frame.instance].astype(np.int16)[..., None]
        return obs


class ObjectNavTask(EmbodiedTask):
    # Goal distance fields kept (least recently used dropped first): a training env walks its
    # scenes' (scene, category) pairs again and again; ~1 MB each.
    FIELD_CACHE = 128

    def __init__(self, config: EnvConfig = EnvConfig(), scene_dir: str | None = None):
        super().__init__(config, scene_dir)
        self.episode: ObjectNavEpisode | None = None

    # ---- episode lifecycle -----------------------------------------------------------------
    def reset(self, episode: ObjectNavEpisode, goals: tuple[ObjectGoal, ...]) -> dict:
        self._load_scene(episode)
        self.target = require_category(episode.object_category)
        if not goals:
            raise ValueError(f"episode {episode.episode_id} has no goals")
        start = self._check_start(episode)
        key = (episode.scene_id, episode.object_category, id(goals))
        self.goals, self.goal_field = self._cached_field(
            key, lambda: (goals, self.assets.navgrid.distance_field(view_point_array(goals))))
        self._begin(episode, start)
        self.start_distance = self.distance_to_goal()
        if not math.isfinite(self.start_distance):
            raise ValueError(f"episode {episode.episode_id}: no goal view point is reachable from the start")
        return self.observations()

    # ---- observations and metrics ------------------------------------------------------------
    def _goal_observations(self) -> dict:
        return {"objectgoal": np.array([self.target], dtype=np.int64)}

    def distance_to_goal(self) -> float:
        """Geodesic distance from the agent to the nearest view point of any goal instance."""
        p = self.agent_state.position
        return float(self.goal_field.distance(p[0], p[2]))

    def get_metrics(self) -> dict:
        d = self.distance_to_goal()
        s = success(self.called_stop, d, self.config.task.success_distance)
        return {
            "distance_to_goal": d,
            "success": s,
            "spl": spl(s, self.start_distance, self.path_length),
            "softspl": soft_spl(d, self.start_distance, self.path_length),
        }
