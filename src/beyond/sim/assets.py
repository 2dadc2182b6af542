"""Per-scene assets built once and cached: the scene, its compiled arrays, the navigable grid."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from beyond.sim.apartment import generate_apartment, scene_name
from beyond.sim.dataset import scene_basename, scene_preset, scene_seed
from beyond.sim.navigation import NavGrid, obstacle_rects
from beyond.sim.scene import CompiledScene, Scene
from beyond.sim.splits import split_of_seed


@dataclass(frozen=True, eq=False)
class SceneAssets:
    scene: Scene
    compiled: CompiledScene
    navgrid: NavGrid
    obstacles: np.ndarray  # (K, 4) obstacle footprints x0, z0, x1, z1


def scene_id_for(seed: int, preset: str = "standard") -> str:
    """The dataset scene id of a procedural apartment: '<split>/apt_<seed>' (standard preset) or
    '<split>/apt_<preset>_<seed>'."""
    return f"{split_of_seed(seed) or 'custom'}/{scene_name(seed, preset)}"


def build_assets(scene: Scene, agent_radius: float = 0.18, agent_height: float = 0.88) -> SceneAssets:
    compiled = scene.compile()
    return SceneAssets(scene, compiled, NavGrid.build(compiled, radius=agent_radius),
                       obstacle_rects(compiled, agent_height=agent_height))


@lru_cache(maxsize=64)  # ~4 MB a scene; a training process walks a few dozen scenes over and over
def load_assets(scene_id: str, scene_dir: str | None = None, agent_radius: float = 0.18,
                agent_height: float = 0.88) -> SceneAssets:
    """Assets of ``scene_id``: from ``scene_dir/<basename>.scene.json`` if that file exists,
    else regenerated from the seed in the id (scenes are pure functions of their seed)."""
    if scene_dir is not None:
        path = Path(scene_dir) / f"{scene_basename(scene_id)}.scene.json"
        if path.is_file():
            return build_assets(Scene.from_json(path), agent_radius, agent_height)
    seed = scene_seed(scene_id)
    return build_assets(generate_apartment(seed, split_of_seed(seed) or "", preset=scene_preset(scene_id)),
                        agent_radius, agent_height)
