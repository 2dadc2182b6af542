"""Per-scene assets built once and cached: the scene, its compiled arrays, the navigable grid.

Two kinds of scene share this interface: the procedural box apartments (``Scene``, compiled
for the box renderer) and mesh scenes (``beyond.sim.mesh_scene.MeshScene``, drawn by the
rasteriser), chosen by the scene id: one that ends in ``.glb`` names a mesh file under the scene
directory. Everything above ``sim/`` sees only ``renderer``, ``cast_rays``, the navigable grid and
the goal objects.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from beyond.sim.apartment import generate_apartment, scene_name
from beyond.sim.dataset import scene_basename, scene_preset, scene_seed
from beyond.sim.mesh_scene import MeshScene
from beyond.sim.navigation import NavGrid, obstacle_rects
from beyond.sim.rasterizer import SceneRasterizer, cast_mesh_rays
from beyond.sim.renderer import Renderer, cast_rays
from beyond.sim.scene import CompiledScene, Scene
from beyond.sim.splits import split_of_seed


@dataclass(frozen=True, eq=False)
class SceneAssets:
    """``scene``: the goal objects (``objects_of``, ``goal_categories_present``); ``compiled``:
    what is drawn (``instance_task_id`` maps its instance ids to task ids); ``navgrid`` and
    ``obstacles`` (K, 4) footprints x0, z0, x1, z1 for motion. For a box scene ``scene`` is the
    ``Scene`` and ``compiled`` its ``CompiledScene``; for a mesh scene both are the ``MeshScene``."""

    scene: object
    compiled: object
    navgrid: NavGrid
    obstacles: np.ndarray

    @property
    def is_mesh(self) -> bool:
        return not isinstance(self.compiled, CompiledScene)

    def renderer(self, width: int, height: int, hfov_deg: float):
        """A camera on this scene (the box ``Renderer`` or the mesh rasteriser; the same API)."""
        if self.is_mesh:
            return SceneRasterizer(self.compiled, width, height, hfov_deg)
        return Renderer(self.compiled, width, height, hfov_deg)

    def cast_rays(self, origins, directions, max_t=np.inf) -> tuple[np.ndarray, np.ndarray]:
        """First hits (t, instance) of rays against what the camera sees (``renderer.cast_rays``)."""
        if self.is_mesh:
            return cast_mesh_rays(self.compiled.visible, origins, directions, max_t)
        return cast_rays(self.compiled, origins, directions, max_t)


def scene_id_for(seed: int, preset: str = "standard") -> str:
    """The dataset scene id of a procedural apartment: '<split>/apt_<seed>' (standard preset) or
    '<split>/apt_<preset>_<seed>'."""
    return f"{split_of_seed(seed) or 'custom'}/{scene_name(seed, preset)}"


def build_assets(scene: Scene, agent_radius: float = 0.18, agent_height: float = 0.88) -> SceneAssets:
    compiled = scene.compile()
    return SceneAssets(scene, compiled, NavGrid.build(compiled, radius=agent_radius),
                       obstacle_rects(compiled, agent_height=agent_height))


def build_mesh_assets(scene: MeshScene, agent_radius: float = 0.18) -> SceneAssets:
    return SceneAssets(scene, scene, NavGrid.build(scene.plan, radius=agent_radius), scene.plan.rects)


@lru_cache(maxsize=64)  # ~4 MB a scene; a training process walks a few dozen scenes over and over
def load_assets(scene_id: str, scene_dir: str | None = None, agent_radius: float = 0.18,
                agent_height: float = 0.88) -> SceneAssets:
    """Assets of ``scene_id``: the mesh scene ``scene_dir/<scene_id>`` when the id ends in
    ``.glb``; else the box scene from ``scene_dir/<basename>.scene.json`` if that file exists, else
    regenerated from the seed in the id (scenes are pure functions of their seed)."""
    if scene_id.endswith(".glb"):
        return build_mesh_assets(MeshScene.load(Path(scene_dir or ".") / scene_id, scene_id, agent_height=agent_height),
                                 agent_radius)
    if scene_dir is not None:
        path = Path(scene_dir) / f"{scene_basename(scene_id)}.scene.json"
        if path.is_file():
            return build_assets(Scene.from_json(path), agent_radius, agent_height)
    seed = scene_seed(scene_id)
    return build_assets(generate_apartment(seed, split_of_seed(seed) or "", preset=scene_preset(scene_id)),
                        agent_radius, agent_height)
