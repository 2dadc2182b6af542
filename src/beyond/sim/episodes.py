"""Generating ObjectNav episodes for a split: per scene, goals with view points, then starts on the
same connected component at a geodesic distance in the configured range."""

from __future__ import annotations

import math
import zlib
from pathlib import Path

import numpy as np
from tqdm import tqdm

from beyond.sim.assets import load_assets, scene_id_for
from beyond.sim.categories import CATEGORY_NAMES, require_category_set
from beyond.sim.config import EpisodeConfig
from beyond.sim.dataset import ObjectNavDataset, ObjectNavEpisode, goals_key
from beyond.sim.geometry import yaw_to_quaternion
from beyond.sim.goals import category_goals, view_point_array
from beyond.sim.splits import split_seeds


def scene_episodes(scene_id: str, num_episodes: int, rng: np.random.Generator, min_geodesic: float = 1.0,
                   max_geodesic: float = 30.0, categories=(), sensor_height: float = 0.88, scene_dir: str | None = None):
    """Episodes and goals (dict goals_key -> goals) of one scene (a mesh scene's id is its path
    under ``scene_dir``)."""
    assets = load_assets(scene_id, scene_dir)
    grid = assets.navgrid
    wanted = [c for c in (categories or CATEGORY_NAMES) if c in assets.scene.goal_categories_present()]
    goals, fields = {}, {}
    for category in wanted:
        g = category_goals(assets, category, sensor_height)
        if g:
            goals[category] = g
            fields[category] = grid.distance_field(view_point_array(g))
    # Candidate start cells per category: navigable, in range of the nearest view point.
    candidates = {}
    for category, field in fields.items():
        d = field.field
        ok = grid.navigable & np.isfinite(d) & (d >= min_geodesic) & (d <= max_geodesic)
        cells = np.argwhere(ok)
        if len(cells):
            candidates[category] = cells
    episodes = []
    usable = sorted(candidates)
    if not usable:
        return episodes, {}
    instance_fields = {}
    for k in range(num_episodes):
        category = usable[int(rng.integers(len(usable)))]
        i, j = candidates[category][int(rng.integers(len(candidates[category])))]
        x, z = grid.cell_to_world(int(i), int(j))
        yaw = float(rng.uniform(-math.pi, math.pi))
        geo = float(fields[category].distance(x, z))
        # The closest goal instance: the one whose own view points are nearest geodesically.
        best, best_d = None, math.inf
        for goal in goals[category]:
            key = (category, goal.object_id)
            if key not in instance_fields:
                instance_fields[key] = grid.distance_field(view_point_array([goal]))
            dg = float(instance_fields[key].distance(x, z))
            if dg < best_d:
                best, best_d = goal, dg
        euclid = math.hypot(best.position[0] - x, best.position[2] - z)
        episodes.append(ObjectNavEpisode(
            episode_id=f"{len(episodes)}", scene_id=scene_id,
            start_position=(round(float(x), 4), round(float(grid.plan.floor_y), 4), round(float(z), 4)),
            start_rotation=tuple(round(v, 8) for v in yaw_to_quaternion(yaw)),
            object_category=category,
            info={"geodesic_distance": round(geo, 4), "euclidean_distance": round(euclid, 4),
                  "closest_goal_object_id": int(best.object_id)},
        ))
    return episodes, {goals_key(scene_id, c): g for c, g in goals.items() if c in usable}


def generate_dataset(config: EpisodeConfig, seeds=None, progress: bool = True) -> ObjectNavDataset:
    """The episodes of ``config`` (its split's first scenes, or the explicit scene ``seeds``)."""
    seeds = list(seeds) if seeds is not None else split_seeds(config.split, config.num_scenes, config.first_scene)
    scenes = [(scene_id_for(seed, config.preset), np.random.default_rng([config.seed, int(seed)])) for seed in seeds]
    return _dataset(scenes, config, None, f"episodes ({config.split}, {config.preset})", progress)


def _dataset(scenes, config: EpisodeConfig, scene_dir, desc: str, progress: bool,
             names: dict | None = None) -> ObjectNavDataset:
    """The episodes of ``scenes`` ((scene id, its random generator) pairs), numbered 0, 1, ...;
    ``names``, if given, is filled as ``mesh_name_counts`` says."""
    episodes, goals = [], {}
    for scene_id, rng in tqdm(scenes, desc=desc, disable=not progress, unit="scene"):
        eps, g = scene_episodes(scene_id, config.episodes_per_scene, rng, config.min_geodesic, config.max_geodesic,
                                config.categories or require_category_set(config.category_set), scene_dir=scene_dir)
        if names is not None:
            mesh_name_counts(load_assets(scene_id, scene_dir).scene, names)
        for e in eps:
            episodes.append(ObjectNavEpisode(f"{len(episodes)}", e.scene_id, e.start_position, e.start_rotation,
                                             e.object_category, e.info))
        goals.update(g)
    return ObjectNavDataset(episodes, goals, config.category_set)


def mesh_scene_ids(scene_dir: str | Path) -> list[str]:
    """The mesh scenes under ``scene_dir`` (every ``.glb`` but the semantic ones, and a
    ``.basis.glb`` only where no plain ``.glb`` stands beside it), as paths relative to it, sorted."""
    root = Path(scene_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"scene folder {root} does not exist")
    found = set()
    for p in root.rglob("*.glb"):
        if p.name.endswith(".semantic.glb"):
            continue
        if p.name.endswith(".basis.glb") and p.with_name(p.name[: -len(".basis.glb")] + ".glb").is_file():
            continue
        found.add(p.relative_to(root).as_posix())
    if not found:
        raise FileNotFoundError(f"no .glb scene under {root}")
    return sorted(found)


def generate_mesh_dataset(config: EpisodeConfig, scene_dir: str | Path, progress: bool = True,
                          names: dict | None = None) -> ObjectNavDataset:
    """``config.episodes_per_scene`` episodes in each mesh scene under ``scene_dir``
    (``mesh_scene_ids``); a scene's episodes depend only on ``config.seed`` and its id. ``names``:
    see ``mesh_name_counts`` (what the scenes' raw object names became)."""
    scenes = [(sid, np.random.default_rng([config.seed, zlib.crc32(sid.encode())])) for sid in mesh_scene_ids(scene_dir)]
    return _dataset(scenes, config, str(scene_dir), "episodes (mesh scenes)", progress, names)


def mesh_name_counts(scene, counts: dict) -> dict:
    """Adds a mesh scene's instances to ``counts``: {raw name: [instances, goal category or ""]}
    (what the category mapping made of each name: a user's check that their names are mapped)."""
    for instance, name in scene.instance_names.items():
        if instance == 0:
            continue
        task = int(scene.instance_task_id[instance]) if instance < len(scene.instance_task_id) else -1
        entry = counts.setdefault(name, [0, CATEGORY_NAMES[task] if task >= 0 else ""])
        entry[0] += 1
    return counts


def mesh_names_summary(counts: dict, top: int = 15) -> dict:
    """``mesh_name_counts``'s tally as the generate command reports it: instances per category,
    and the ``top`` most common raw names that mapped to none, with their counts."""
    by_category: dict[str, int] = {}
    for n, category in counts.values():
        if category:
            by_category[category] = by_category.get(category, 0) + n
    unmapped = sorted(((n, name) for name, (n, category) in counts.items() if not category), reverse=True)
    return {"instances_by_category": dict(sorted(by_category.items())),
            "most_common_unmapped_names": [[name, n] for n, name in unmapped[:top]]}


def train_and_val_datasets(train_scenes: int, episodes_per_scene: int, val_first_scene: int, val_scenes: int,
                           val_episodes: int, seed: int = 0,
                           train_first_scene: int = 0) -> tuple[ObjectNavDataset, ObjectNavDataset]:
    """A trainer's ObjectNav episodes: ``episodes_per_scene`` in each of ``train_scenes`` train
    scenes from ``train_first_scene``, and the selection episodes of ``selection_val_dataset``;
    deterministic in ``seed``."""
    train = generate_dataset(EpisodeConfig(split="train", num_scenes=train_scenes, first_scene=train_first_scene,
                                           episodes_per_scene=episodes_per_scene, seed=seed), progress=False)
    return train, selection_val_dataset(val_first_scene, val_scenes, val_episodes, seed)


def selection_val_dataset(val_first_scene: int, val_scenes: int, val_episodes: int, seed: int = 0) -> ObjectNavDataset:
    """A trainer's checkpoint-selection episodes: ``val_episodes`` (rounded up to whole scenes) over
    ``val_scenes`` val scenes from ``val_first_scene``."""
    per_scene = math.ceil(val_episodes / val_scenes)
    return generate_dataset(EpisodeConfig(split="val", num_scenes=val_scenes, first_scene=val_first_scene,
                                          episodes_per_scene=per_scene, seed=seed), progress=False)
