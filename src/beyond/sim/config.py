"""Configs of the simulator and of episode generation (frozen, validated on construction)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from beyond.sim.categories import CATEGORY_NAMES
from beyond.sim.splits import SPLITS


@dataclass(frozen=True)
class SensorConfig:
    width: int = 640
    height: int = 480
    hfov: float = 79.0  # degrees
    sensor_height: float = 0.88  # metres above the floor
    min_depth: float = 0.5
    max_depth: float = 5.0
    normalize_depth: bool = True
    semantic: bool = False  # ground-truth instance ids; off in the challenge
    semantic_category: bool = False  # ground-truth per-pixel goal category (task id, -1 none); off in the challenge

    def __post_init__(self):
        if not isinstance(self.width, int) or not isinstance(self.height, int) or self.width < 1 or self.height < 1:
            raise ValueError(f"sensor resolution must be positive integers, got {self.width}x{self.height}")
        if not (0.0 < self.hfov < 180.0) or not math.isfinite(self.hfov):
            raise ValueError(f"hfov must be in (0, 180) degrees, got {self.hfov}")
        if not (0.0 < self.sensor_height):
            raise ValueError(f"sensor_height must be positive, got {self.sensor_height}")
        if not (0.0 <= self.min_depth < self.max_depth):
            raise ValueError(f"need 0 <= min_depth < max_depth, got {self.min_depth}, {self.max_depth}")

    def depth_as_metres(self, normalised):
        """The z-depth in metres of a normalised depth reading (the inverse of ``depth_as_normalised``;
        a 0, "closer than min_depth", reads as min_depth)."""
        return self.min_depth + normalised * (self.max_depth - self.min_depth)

    def depth_as_normalised(self, depth):
        """A depth observation of this sensor as normalised depth in [0, 1] (what the agents' map and
        stop rule read): unchanged if ``normalize_depth``, else clipped metres rescaled."""
        if self.normalize_depth:
            return depth
        d = np.clip(np.asarray(depth, dtype=np.float32), self.min_depth, self.max_depth)
        return (d - np.float32(self.min_depth)) * np.float32(1.0 / (self.max_depth - self.min_depth))


@dataclass(frozen=True)
class TaskConfig:
    max_steps: int = 500
    success_distance: float = 0.1
    forward_step: float = 0.25
    turn_angle: float = 30.0  # degrees
    tilt_angle: float = 30.0  # degrees
    max_tilt: float = 60.0  # |pitch| limit of LOOK_UP / LOOK_DOWN, degrees
    agent_radius: float = 0.18
    agent_height: float = 0.88

    def __post_init__(self):
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        for name in ("success_distance", "forward_step", "turn_angle", "agent_radius", "agent_height"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not (0 <= self.max_tilt < 90):
            raise ValueError(f"max_tilt must be in [0, 90), got {self.max_tilt}")


@dataclass(frozen=True)
class EpisodeConfig:
    split: str = "val"
    num_scenes: int = 5
    first_scene: int = 0
    episodes_per_scene: int = 10
    min_geodesic: float = 1.0
    max_geodesic: float = 30.0
    categories: tuple[str, ...] = ()  # empty = all of the category set's
    seed: int = 0
    preset: str = "standard"  # the homes: beyond.sim.apartment.PRESETS (standard, large)
    # mp3d: the 21 MP3D ObjectNav categories; hm3d: HM3D's 6 (the dataset file then carries HM3D's
    # task ids, 0-5, for habitat-lab; beyond.sim.categories)
    category_set: str = "mp3d"

    def __post_init__(self):
        from beyond.sim.apartment import preset_named
        from beyond.sim.categories import require_category_set

        preset_named(self.preset)
        allowed = require_category_set(self.category_set)
        for c in self.categories:
            if c in CATEGORY_NAMES and c not in allowed:
                raise ValueError(f"goal category {c!r} is not in category set {self.category_set!r} "
                                 f"({', '.join(allowed)})")
        if self.split not in SPLITS:
            raise ValueError(f"unknown split {self.split!r}; expected one of {', '.join(SPLITS)}")
        if self.num_scenes < 1 or self.episodes_per_scene < 1:
            raise ValueError("num_scenes and episodes_per_scene must be >= 1")
        if not (0 <= self.min_geodesic < self.max_geodesic):
            raise ValueError(f"need 0 <= min_geodesic < max_geodesic, got {self.min_geodesic}, {self.max_geodesic}")
        for c in self.categories:
            if c not in CATEGORY_NAMES:
                raise ValueError(f"unknown goal category {c!r}; expected one of {', '.join(CATEGORY_NAMES)}")


@dataclass(frozen=True)
class EnvConfig:
    SECTION = "env"
    sensor: SensorConfig = SensorConfig()
    task: TaskConfig = TaskConfig()
    episodes: EpisodeConfig = EpisodeConfig()
    # Where mesh scenes live: a dataset's scene id that ends in .glb is a path under this folder
    # (Habitat's dataset.scenes_dir). Procedural scenes need none.
    scenes_dir: str = ""
