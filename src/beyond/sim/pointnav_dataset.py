"""PointNav episode datasets in Habitat's PointNav-v1 layout (json.gz), their checks and generation.

Top level ``{"episodes": [...]}``; an episode has ``episode_id`` (str), ``scene_id``,
``start_position`` [x, y, z], ``start_rotation`` [x, y, z, w] (a rotation about +y),
``goals`` [{"position": [x, y, z], "radius": 0.2}] and ``info`` {"geodesic_distance",
"euclidean_distance"} (``shortest_paths`` is written as null, as Habitat does).

Generation (``generate_pointnav_dataset``) follows habitat-lab's PointNav generator: per episode a
goal drawn uniformly on the navigable area of the scene's largest connected component (one goal
for ``episodes_per_goal`` consecutive episodes, 1 by default), a start on the navigable cells of
that component from which the goal's geodesic distance is in [min_geodesic, max_geodesic],
and near-straight-line episodes (geodesic / euclidean < 1.1) kept only with habitat-lab's
probability 20 (ratio - 0.98)^2. Habitat draws starts and rejects; here the start is drawn with
exactly the distribution that rejection gives (probability proportional to the acceptance), from
one distance field per goal. Positions are cell centres of the 5 cm navigable grid, floor y = 0.
"""

from __future__ import annotations

import math
import zlib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from beyond.sim.dataset import load_json_gz, save_json_gz, shard_episodes
from beyond.sim.geometry import quaternion_to_yaw, yaw_to_quaternion

LOCAL = (0.5, 5.0)  # geodesic range (m) of the local planner's episodes
STANDARD = (1.0, 30.0)  # habitat-lab's PointNav range
GOAL_RADIUS = 0.2  # the goals' "radius" field (PointNav's success distance)
GEODESIC_TO_EUCLID_RATIO = 1.1  # habitat-lab's near-straight-line threshold
GOAL_TRIES = 20  # goals drawn in a row without an episode before a scene is given up on

__all__ = ["LOCAL", "STANDARD", "GOAL_RADIUS", "GEODESIC_TO_EUCLID_RATIO", "PointGoal", "PointNavEpisode",
           "PointNavDataset", "check_episode", "goal_distance_field", "generate_pointnav_dataset",
           "scene_pointnav_episodes"]


# ------------------------------------------------------------------------------------------
# Episodes and datasets
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PointGoal:
    position: tuple[float, float, float]
    radius: float | None = GOAL_RADIUS

    def to_dict(self) -> dict:
        return {"position": list(self.position), "radius": self.radius}


@dataclass(frozen=True)
class PointNavEpisode:
    episode_id: str
    scene_id: str
    start_position: tuple[float, float, float]
    start_rotation: tuple[float, float, float, float]
    goals: tuple[PointGoal, ...]
    info: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def goal_position(self) -> tuple[float, float, float]:
        """The first goal's position: what ``pointgoal_with_gps_compass`` points at (as in Habitat)."""
        return self.goals[0].position

    def to_dict(self) -> dict:
        return {
            "episode_id": self.episode_id, "scene_id": self.scene_id,
            "start_position": list(self.start_position), "start_rotation": list(self.start_rotation),
            "info": dict(self.info), "goals": [g.to_dict() for g in self.goals], "shortest_paths": None,
        }


@dataclass(frozen=True)
class PointNavDataset:
    episodes: tuple[PointNavEpisode, ...]

    def __post_init__(self):
        object.__setattr__(self, "episodes", tuple(self.episodes))

    def scene_ids(self) -> list[str]:
        return sorted({e.scene_id for e in self.episodes})

    def shard(self, index: int, count: int) -> "PointNavDataset":
        """Part ``index`` of ``count`` disjoint parts of the episodes (``shard_episodes``)."""
        return PointNavDataset(shard_episodes(self.episodes, index, count))

    def to_dict(self) -> dict:
        return {"episodes": [e.to_dict() for e in self.episodes]}

    def save(self, path: str | Path) -> Path:
        """Write the dataset as json.gz, atomically (a temporary file renamed into place)."""
        return save_json_gz(self.to_dict(), path)

    @staticmethod
    def from_dict(d, source: str = "<data>") -> "PointNavDataset":
        if not isinstance(d, dict):
            raise ValueError(f"{source}: dataset must be a JSON object")
        if "episodes" not in d:
            raise ValueError(f"{source}: missing top-level key 'episodes'")
        if not isinstance(d["episodes"], list):
            raise ValueError(f"{source}: 'episodes' must be a list, got {type(d['episodes']).__name__}")
        episodes, seen = [], set()
        for i, e in enumerate(d["episodes"]):
            eid = e.get("episode_id") if isinstance(e, dict) else None
            try:
                ep = _episode_from_dict(e)
            except (KeyError, TypeError, ValueError) as err:
                what = f"episode #{i}" + (f" (id {eid!r})" if eid is not None else "")
                reason = f"missing field {err.args[0]!r}" if isinstance(err, KeyError) else str(err)
                raise ValueError(f"{source}: malformed {what}: {reason}") from err
            if ep.episode_id in seen:
                raise ValueError(f"{source}: episode #{i}: duplicate episode_id {ep.episode_id!r}")
            seen.add(ep.episode_id)
            episodes.append(ep)
        return PointNavDataset(tuple(episodes))

    @staticmethod
    def load(path: str | Path) -> "PointNavDataset":
        return load_json_gz(path, PointNavDataset.from_dict)


def _number(v, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{name} must be a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise ValueError(f"{name} has a non-finite value: {v!r}")
    return x


def _numbers(v, n: int, name: str) -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ValueError(f"{name} must be a list of {n} numbers, got {v!r}")
    if any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
        raise ValueError(f"{name} must be a list of {n} numbers, got {v!r}")
    out = tuple(float(x) for x in v)
    if not all(math.isfinite(x) for x in out):
        raise ValueError(f"{name} has a non-finite value: {v!r}")
    return out


def _episode_from_dict(e) -> PointNavEpisode:
    if not isinstance(e, dict):
        raise ValueError(f"an episode must be a JSON object, got {type(e).__name__}")
    eid = e["episode_id"]
    if isinstance(eid, bool) or not isinstance(eid, (str, int)):
        raise ValueError(f"episode_id must be a string, got {eid!r}")
    scene_id = e["scene_id"]
    if not isinstance(scene_id, str) or not scene_id:
        raise ValueError(f"scene_id must be a non-empty string, got {scene_id!r}")
    start = _numbers(e["start_position"], 3, "start_position")
    rotation = _numbers(e["start_rotation"], 4, "start_rotation")
    try:
        quaternion_to_yaw(rotation)
    except ValueError as err:
        raise ValueError(f"start_rotation: {err}") from None
    goals_raw = e["goals"]
    if not isinstance(goals_raw, list) or not goals_raw:
        raise ValueError(f"goals must be a non-empty list, got {goals_raw!r}")
    goals = []
    for k, g in enumerate(goals_raw):
        if not isinstance(g, dict):
            raise ValueError(f"goals[{k}] must be an object with 'position' and 'radius', got {g!r}")
        if "position" not in g:
            raise ValueError(f"goals[{k}] has no 'position'")
        radius = g.get("radius")
        if radius is not None:
            radius = _number(radius, f"goals[{k}].radius")
            if radius < 0:
                raise ValueError(f"goals[{k}].radius must be >= 0, got {radius}")
        goals.append(PointGoal(_numbers(g["position"], 3, f"goals[{k}].position"), radius))
    info = e.get("info")
    if info is None:
        info = {}
    if not isinstance(info, dict):
        raise ValueError(f"info must be an object, got {info!r}")
    for key in ("geodesic_distance", "euclidean_distance"):
        if key in info and info[key] is not None:
            if _number(info[key], f"info.{key}") < 0:
                raise ValueError(f"info.{key} must be >= 0, got {info[key]!r}")
    return PointNavEpisode(str(eid), scene_id, start, rotation, tuple(goals), dict(info))


# ------------------------------------------------------------------------------------------
# Checks against the scene
# ------------------------------------------------------------------------------------------
def goal_distance_field(episode: PointNavEpisode, assets, max_distance: float = math.inf):
    """The geodesic DistanceField to the episode's goals (searched up to ``max_distance``), after
    checking that every goal is on the navigable area; a ValueError names the episode otherwise."""
    grid = assets.navgrid
    pts = []
    for k, g in enumerate(episode.goals):
        x, _, z = g.position
        if not (math.isfinite(x) and math.isfinite(z)) or not grid.is_navigable(x, z):
            raise ValueError(f"episode {episode.episode_id}: goal {k} at {list(g.position)} is not on the navigable "
                             f"area of {episode.scene_id}")
        pts.append((x, z))
    return grid.distance_field(np.array(pts, dtype=np.float64), max_distance=max_distance)


def check_episode(episode: PointNavEpisode, assets) -> float:
    """Checks one episode against its scene's ``assets`` (``beyond.sim.assets.load_assets``): the
    start and every goal on the navigable area, a goal reachable from the start. Returns the
    geodesic start distance; raises a ValueError naming the episode otherwise."""
    sx, _, sz = episode.start_position
    if not (math.isfinite(sx) and math.isfinite(sz)) or not assets.navgrid.is_navigable(sx, sz):
        raise ValueError(f"episode {episode.episode_id}: start position {list(episode.start_position)} is not on the "
                         f"navigable area of {episode.scene_id}")
    d = goal_distance_field(episode, assets).distance(sx, sz)
    if not math.isfinite(d):
        raise ValueError(f"episode {episode.episode_id}: the goal is not reachable from the start in "
                         f"{episode.scene_id}")
    return d


# ------------------------------------------------------------------------------------------
# Generation
# ------------------------------------------------------------------------------------------
def _acceptance(geodesic: np.ndarray, euclid: np.ndarray, ratio: float | None) -> np.ndarray:
    """habitat-lab's probability of keeping an episode: 1 if geodesic / euclidean >= ratio, else
    20 (r - 0.98)^2 (clipped to [0, 1])."""
    if not ratio:
        return np.ones_like(geodesic)
    r = np.divide(geodesic, euclid, out=np.ones_like(geodesic), where=euclid > 0)
    return np.where(r >= ratio, 1.0, np.clip(20.0 * (r - 0.98) ** 2, 0.0, 1.0))


def scene_pointnav_episodes(scene_id: str, num_episodes: int, rng: np.random.Generator,
                            min_geodesic: float = STANDARD[0], max_geodesic: float = STANDARD[1],
                            geodesic_to_euclid_ratio: float | None = GEODESIC_TO_EUCLID_RATIO,
                            episodes_per_goal: int = 1, scene_dir: str | None = None) -> list[PointNavEpisode]:
    """Up to ``num_episodes`` episodes of one scene (ids 0, 1, ...), ``episodes_per_goal``
    consecutive ones sharing each goal (distinct starts); fewer only if no goal of ``GOAL_TRIES``
    draws in a row has a start in range."""
    from beyond.sim.assets import load_assets

    assets = load_assets(scene_id, scene_dir)
    grid = assets.navgrid
    if len(grid.component_sizes) == 0:
        return []
    comp = grid.largest_component()
    cells = np.argwhere(grid.components == comp)  # goal and start candidates, (n, 2) cell indices
    res, (ox, oz) = grid.resolution, grid.origin
    cx = np.round(ox + (cells[:, 0] + 0.5) * res, 4)
    cz = np.round(oz + (cells[:, 1] + 0.5) * res, 4)
    floor_y = round(float(grid.plan.floor_y), 4)
    episodes: list[PointNavEpisode] = []
    failures = 0
    while len(episodes) < num_episodes and failures < GOAL_TRIES:
        g = int(rng.integers(len(cells)))
        gx, gz = float(cx[g]), float(cz[g])
        if not grid.is_navigable(gx, gz):
            failures += 1
            continue
        fld = grid.distance_field([(gx, gz)], max_distance=max_geodesic)
        d = fld.field[cells[:, 0], cells[:, 1]]
        ok = np.isfinite(d) & (d >= min_geodesic) & (d <= max_geodesic)
        w = np.zeros(len(cells))
        if ok.any():
            euclid = np.hypot(cx[ok] - gx, cz[ok] - gz)
            w[ok] = _acceptance(d[ok], euclid, geodesic_to_euclid_ratio)
        total = w.sum()
        if not total > 0:
            failures += 1
            continue
        want = min(episodes_per_goal, num_episodes - len(episodes))
        picks = rng.choice(len(cells), size=want, replace=int(np.count_nonzero(w)) < want, p=w / total)
        made = 0
        for s in picks:
            sx, sz = float(cx[s]), float(cz[s])
            geo = fld.distance(sx, sz)
            if not (min_geodesic <= geo <= max_geodesic) or not grid.is_navigable(sx, sz):
                continue  # the cell value and the exact point differ at the range's edge
            yaw = float(rng.uniform(-math.pi, math.pi))
            episodes.append(PointNavEpisode(
                episode_id=str(len(episodes)), scene_id=scene_id,
                start_position=(sx, floor_y, sz), start_rotation=tuple(round(v, 8) for v in yaw_to_quaternion(yaw)),
                goals=(PointGoal((gx, floor_y, gz), GOAL_RADIUS),),
                info={"geodesic_distance": round(float(geo), 4),
                      "euclidean_distance": round(math.hypot(sx - gx, sz - gz), 4)},
            ))
            made += 1
        failures = 0 if made else failures + 1
    return episodes


def generate_pointnav_dataset(split: str, num_scenes: int, first_scene: int = 0, episodes_per_scene: int = 100,
                              min_geodesic: float = STANDARD[0], max_geodesic: float = STANDARD[1], seed: int = 0,
                              seeds=None, progress: bool = True,
                              geodesic_to_euclid_ratio: float | None = GEODESIC_TO_EUCLID_RATIO,
                              episodes_per_goal: int = 1, preset: str = "standard", scene_dir: str | None = None,
                              scene_ids=None) -> PointNavDataset:
    """PointNav episodes of ``split``'s scenes ``first_scene .. first_scene + num_scenes - 1`` (or of
    the explicit scene ``seeds``), ``episodes_per_scene`` each, geodesic start distance in
    [min_geodesic, max_geodesic] (``LOCAL`` or ``STANDARD``, e.g. ``min_geodesic, max_geodesic =
    LOCAL``). Deterministic given ``seed``: scene s draws from ``default_rng([seed, s])``.
    ``geodesic_to_euclid_ratio=None`` keeps near-straight-line episodes (see the module docstring).
    ``episodes_per_goal`` > 1 gives that many consecutive episodes (distinct starts) one goal: an
    env's reset then reuses the goal's distance field (most of a reset's cost) when they are run
    one after the other, as ``PointNavEnv``'s shuffled order keeps them (1, Habitat's way, by default).
    ``scene_ids`` (mesh scenes under ``scene_dir``) replace the split's scenes; scene i then draws
    from ``default_rng([seed, crc32(id)])``."""
    from beyond.sim.assets import scene_id_for
    from beyond.sim.splits import split_seeds

    if not (math.isfinite(min_geodesic) and math.isfinite(max_geodesic) and 0 <= min_geodesic < max_geodesic):
        raise ValueError(f"need 0 <= min_geodesic < max_geodesic, got {min_geodesic}, {max_geodesic}")
    if not (isinstance(episodes_per_scene, int) and episodes_per_scene >= 1):
        raise ValueError(f"episodes_per_scene must be a positive integer, got {episodes_per_scene!r}")
    if not (isinstance(episodes_per_goal, int) and episodes_per_goal >= 1):
        raise ValueError(f"episodes_per_goal must be a positive integer, got {episodes_per_goal!r}")
    if geodesic_to_euclid_ratio is not None and not geodesic_to_euclid_ratio > 0:
        raise ValueError(f"geodesic_to_euclid_ratio must be positive or None, got {geodesic_to_euclid_ratio}")
    if scene_ids is not None:
        scenes = [(sid, np.random.default_rng([int(seed), zlib.crc32(sid.encode())])) for sid in scene_ids]
    else:
        seeds = list(seeds) if seeds is not None else split_seeds(split, num_scenes, first_scene)
        scenes = [(scene_id_for(int(s), preset), np.random.default_rng([int(seed), int(s)])) for s in seeds]
    episodes: list[PointNavEpisode] = []
    short = []
    for scene_id, rng in tqdm(scenes, desc=f"pointnav episodes ({split})", disable=not progress, unit="scene"):
        eps = scene_pointnav_episodes(scene_id, episodes_per_scene, rng, min_geodesic, max_geodesic,
                                      geodesic_to_euclid_ratio, episodes_per_goal, scene_dir)
        if len(eps) < episodes_per_scene:
            short.append(f"{scene_id} ({len(eps)})")
        for e in eps:
            episodes.append(PointNavEpisode(str(len(episodes)), e.scene_id, e.start_position, e.start_rotation,
                                            e.goals, e.info))
    if short:
        warnings.warn(f"fewer than {episodes_per_scene} episodes in range [{min_geodesic}, {max_geodesic}] m for "
                      f"{len(short)} scene(s): {', '.join(short[:5])}", stacklevel=2)
    return PointNavDataset(tuple(episodes))


def concat_pointnav_datasets(datasets, interleave: bool = False) -> PointNavDataset:
    """One dataset of the episodes of ``datasets``, one after the other (or alternating, one of
    each in turn while they last, with ``interleave``), their ids renumbered 0, 1, ... (ids key
    the moving-goal choice and the results, so they must stay unique)."""
    lists = [list(d.episodes) for d in datasets]
    if interleave:
        order = [lst[i] for i in range(max(map(len, lists), default=0)) for lst in lists if i < len(lst)]
    else:
        order = [e for lst in lists for e in lst]
    return PointNavDataset(tuple(PointNavEpisode(str(i), e.scene_id, e.start_position, e.start_rotation, e.goals,
                                                 e.info) for i, e in enumerate(order)))
