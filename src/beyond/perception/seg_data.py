"""Segmentation data: RGB-D frames of the simulator with their ground-truth category masks.

Frames are rendered with the challenge's camera (640x480, 79 deg HFOV, 0.88 m) from three kinds
of pose, so that goal objects are well represented:

- ``random``: a uniformly drawn navigable cell, any heading;
- ``view_point``: one of a goal object's view points (within 1 m of it), facing it;
- ``near_object``: a navigable cell 1-4 m from a goal object, facing it;
- ``near_clutter``: a navigable cell 0.3-1.5 m from an object of no goal category (a nightstand,
  a fridge, the frame of a clothes rack, a bookshelf), facing it: what the network must learn
  *not* to call a goal, seen as closely as the agent sees it before a STOP (its wrong STOPs were
  mostly such objects standing next to a goal object, taken for it).

The category of the object is drawn uniformly among those present in the scene (rare categories
are not drowned out by chairs). Headings get +-25 deg of jitter, the camera pitch is drawn from
{0, +-30, +-60} deg (the agent's LOOK_UP / LOOK_DOWN settings).

A data set is a directory: ``meta.json`` (format ``beyond-segdata-v1``, the config, one entry
per shard) and ``shard_XXXXX.npz`` files holding ``rgb`` uint8 (N, H, W, 3), ``depth`` float16
(N, H, W) normalised to [0, 1] exactly like the depth sensor, ``labels`` int8 (N, H, W) task ids
(-1 = no goal category) and ``poses`` float32 (N, 5): scene seed (a mesh scene's index), x, z, yaw, pitch. ``scale``
> 1 stores frames area-averaged by that factor (labels: the pixel at each block's centre), the
input resolution of the network, so that a training set fits in memory; ``scale`` 1 keeps the
challenge's resolution. Shards are written atomically and a rerun skips the complete ones.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import zipfile
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from beyond.sim.assets import load_assets, scene_id_for
from beyond.sim.config import SensorConfig
from beyond.sim.episodes import mesh_scene_ids
from beyond.sim.goals import object_view_points
from beyond.sim.splits import split_seeds

FORMAT = "beyond-segdata-v1"
POSE_KINDS = ("random", "view_point", "near_object", "near_clutter")
ARRAYS = ("rgb", "depth", "labels", "poses")
PITCHES_DEG = (0.0, 30.0, -30.0, 60.0, -60.0)
PITCH_PROBS = (0.6, 0.15, 0.15, 0.05, 0.05)


@dataclass(frozen=True)
class SegDataConfig:
    split: str = "train"
    num_scenes: int = 200
    first_scene: int = 0
    frames_per_scene: int = 100
    scenes_per_shard: int = 10
    scale: int = 1  # store frames downsampled by this factor (1 = the challenge's resolution)
    pose_mix: tuple[float, ...] = (0.4, 0.3, 0.3, 0.0)  # shares of POSE_KINDS
    # near_object poses: a navigable cell this many metres (min, max) from the object, facing it
    object_distance: tuple[float, float] = (1.0, 4.0)
    seed: int = 0
    sensor: SensorConfig = field(default_factory=SensorConfig)
    # A folder of mesh scenes (docs/scenes.md) to render instead of the split's apartments: scenes
    # first_scene .. first_scene + num_scenes - 1 of its sorted scene ids, numbered by that index.
    scenes_dir: str = ""

    def __post_init__(self):
        if not self.scenes_dir:
            split_seeds(self.split, self.num_scenes, self.first_scene)  # validates the range
        elif self.num_scenes < 1 or self.first_scene < 0:
            raise ValueError(f"need num_scenes >= 1 and first_scene >= 0, got {self.num_scenes}, {self.first_scene}")
        if self.frames_per_scene < 1 or self.scenes_per_shard < 1:
            raise ValueError("frames_per_scene and scenes_per_shard must be >= 1")
        if self.scale < 1 or self.sensor.width % self.scale or self.sensor.height % self.scale:
            raise ValueError(f"scale {self.scale} must be >= 1 and divide the resolution "
                             f"{self.sensor.width}x{self.sensor.height}")
        d = tuple(self.object_distance)
        if len(d) != 2 or not 0.0 <= d[0] < d[1] <= 10.0:
            raise ValueError(f"object_distance must be (min, max) metres with 0 <= min < max <= 10, "
                             f"got {self.object_distance}")
        mix = np.asarray(self.pose_mix, dtype=float)
        if mix.shape != (len(POSE_KINDS),) or (mix < 0).any() or not math.isclose(mix.sum(), 1.0, abs_tol=1e-6):
            raise ValueError(f"pose_mix must be {len(POSE_KINDS)} non-negative fractions ({', '.join(POSE_KINDS)}) "
                             f"summing to 1, got {self.pose_mix}")

    @property
    def seeds(self) -> list[int]:
        """The scenes' seeds, or for mesh scenes their indices among ``mesh_scene_ids(scenes_dir)``."""
        if self.scenes_dir:
            count = len(mesh_scene_ids(self.scenes_dir))
            if self.first_scene + self.num_scenes > count:
                raise ValueError(f"{self.scenes_dir} has {count} mesh scenes; cannot take {self.num_scenes} "
                                 f"from index {self.first_scene}")
            return list(range(self.first_scene, self.first_scene + self.num_scenes))
        return split_seeds(self.split, self.num_scenes, self.first_scene)

    def scene(self, seed: int) -> tuple[str, str | None, np.random.Generator]:
        """(scene id, scene folder, the scene's random generator) of a seed (a mesh scene's index)."""
        if self.scenes_dir:
            scene_id = mesh_scene_ids(self.scenes_dir)[seed]
            return scene_id, self.scenes_dir, np.random.default_rng([self.seed, zlib.crc32(scene_id.encode())])
        return scene_id_for(seed), None, np.random.default_rng([self.seed, seed])

    @property
    def frame_shape(self) -> tuple[int, int]:
        return self.sensor.height // self.scale, self.sensor.width // self.scale


def downsample_frame(rgb: np.ndarray, depth: np.ndarray, labels: np.ndarray, scale: int):
    """Area-average RGB (..., H, W, 3) and depth (..., H, W) by ``scale``; labels (..., H, W)
    take the pixel at each block's centre. Leading dimensions (a batch of frames) are kept."""
    if scale == 1:
        return rgb, depth, labels
    *lead, hh, ww = depth.shape
    h, w = hh // scale, ww // scale
    rgb_s = rgb.reshape(*lead, h, scale, w, scale, 3).mean(axis=(-4, -2), dtype=np.float32)
    depth_s = depth.reshape(*lead, h, scale, w, scale).mean(axis=(-3, -1), dtype=np.float32)
    lab_s = labels[..., scale // 2::scale, scale // 2::scale]
    return np.rint(rgb_s).astype(np.uint8), depth_s, np.ascontiguousarray(lab_s)


def normalised_depth(depth_m: np.ndarray, sensor: SensorConfig) -> np.ndarray:
    """What the depth sensor returns (clipped to [min, max], normalised if configured)."""
    d = np.clip(depth_m, sensor.min_depth, sensor.max_depth).astype(np.float32)
    if sensor.normalize_depth:
        d = (d - sensor.min_depth) / (sensor.max_depth - sensor.min_depth)
    return d


def _facing(x, z, tx, tz) -> float:
    # The simulator's heading convention (see beyond.sim.goals): yaw 0 looks along -z.
    return math.atan2(-(tx - x), -(tz - z))


def _cell_facing(obj, cx_all, cz_all, lo: float, hi: float, rng, jitter: float, pitch: float, kind: str):
    """A pose on a navigable cell ``lo``-``hi`` m from ``obj``'s footprint, facing its centre, or None."""
    x0, z0, x1, z1 = obj.footprint()
    dx = np.maximum(np.maximum(x0 - cx_all, cx_all - x1), 0.0)
    dz = np.maximum(np.maximum(z0 - cz_all, cz_all - z1), 0.0)
    d = np.hypot(dx, dz)
    ok = np.flatnonzero((d >= lo) & (d <= hi))
    if not len(ok):
        return None
    k = int(ok[rng.integers(len(ok))])
    x, z = float(cx_all[k]), float(cz_all[k])
    return (kind, x, z, _facing(x, z, (x0 + x1) / 2, (z0 + z1) / 2) + jitter, pitch)


def scene_poses(assets, n: int, rng: np.random.Generator, pose_mix,
                object_distance=(1.0, 4.0)) -> list[tuple[str, float, float, float, float]]:
    """``n`` camera poses (kind, x, z, yaw, pitch) in one scene; near_object poses lie
    ``object_distance`` (min, max) metres from their object."""
    nav = np.argwhere(assets.navgrid.navigable)
    if len(nav) == 0:
        raise ValueError(f"scene {assets.scene.scene_id} has no navigable cell")
    goal_objects: dict[str, list] = {}
    clutter = [obj for obj in assets.scene.objects if obj.category == "clutter"]
    for obj in assets.scene.objects:
        if obj.task_id >= 0:
            goal_objects.setdefault(obj.category, []).append(obj)
    categories = sorted(goal_objects)
    vp_cache: dict[int, list] = {}
    res = assets.navgrid.resolution
    ox, oz = assets.navgrid.origin
    cx_all = ox + (nav[:, 0] + 0.5) * res
    cz_all = oz + (nav[:, 1] + 0.5) * res
    poses = []
    kinds = rng.choice(len(POSE_KINDS), size=n, p=np.asarray(pose_mix, dtype=float))
    for kind in kinds:
        pitch = math.radians(float(rng.choice(PITCHES_DEG, p=PITCH_PROBS)))
        jitter = math.radians(float(rng.uniform(-25.0, 25.0)))
        pose = None
        if kind == 3:
            if clutter:
                obj = clutter[int(rng.integers(len(clutter)))]
                pose = _cell_facing(obj, cx_all, cz_all, 0.3, 1.5, rng, jitter, pitch, "near_clutter")
        elif kind > 0 and categories:
            obj = rng.choice(goal_objects[categories[int(rng.integers(len(categories)))]])
            if kind == 1:
                x0, z0, x1, z1 = obj.footprint()
                tx, tz = (x0 + x1) / 2, (z0 + z1) / 2
                if obj.instance_id not in vp_cache:
                    vp_cache[obj.instance_id] = object_view_points(assets, obj)
                vps = vp_cache[obj.instance_id]
                if vps:
                    vp = vps[int(rng.integers(len(vps)))]
                    x, z = vp.position[0], vp.position[2]
                    pose = ("view_point", x, z, _facing(x, z, tx, tz) + jitter, pitch)
            else:
                pose = _cell_facing(obj, cx_all, cz_all, float(object_distance[0]), float(object_distance[1]), rng,
                                    jitter, pitch, "near_object")
        if pose is None:
            k = int(rng.integers(len(nav)))
            pose = ("random", float(cx_all[k]), float(cz_all[k]), float(rng.uniform(-math.pi, math.pi)), pitch)
        poses.append(pose)
    return poses


def render_scene_frames(seed: int, config: SegDataConfig) -> dict[str, np.ndarray]:
    """All frames of one scene (deterministic in (config.seed, scene seed))."""
    sensor = config.sensor
    scene_id, scene_dir, rng = config.scene(seed)
    assets = load_assets(scene_id, scene_dir)
    camera_y = assets.navgrid.plan.floor_y + sensor.sensor_height
    poses = scene_poses(assets, config.frames_per_scene, rng, config.pose_mix, config.object_distance)
    renderer = assets.renderer(sensor.width, sensor.height, sensor.hfov)
    h, w = config.frame_shape
    n = len(poses)
    out = {"rgb": np.empty((n, h, w, 3), np.uint8), "depth": np.empty((n, h, w), np.float16),
           "labels": np.empty((n, h, w), np.int8), "poses": np.empty((n, 5), np.float32)}
    for i, (_, x, z, yaw, pitch) in enumerate(poses):
        frame = renderer.render(np.array([x, camera_y, z]), yaw, pitch)
        labels = assets.compiled.instance_task_id[frame.instance]
        rgb, depth, lab = downsample_frame(frame.rgb, normalised_depth(frame.depth, sensor), labels, config.scale)
        out["rgb"][i], out["depth"][i], out["labels"][i] = rgb, depth, lab
        out["poses"][i] = (seed, x, z, yaw, pitch)
    return out


def _config_dict(config: SegDataConfig) -> dict:
    d = asdict(config)
    d["pose_mix"] = list(config.pose_mix)
    d["object_distance"] = list(config.object_distance)
    return d


def shard_name(index: int) -> str:
    return f"shard_{index:05d}.npz"


def _render_shard(args) -> int:
    """Renders and writes (atomically) one shard; returns its frame count. Runs in the workers,
    so that frames never travel between processes."""
    out, gi, group, config = args
    return write_shard(out, gi, [render_scene_frames(seed, config) for seed in group])


def write_shard(out: Path, index: int, parts: list[dict], compressed: bool = True) -> int:
    """Concatenates the arrays of ``parts`` (dicts of equal keys) into ``out/shard_name(index)``,
    atomically; returns the number of ``labels`` rows."""
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    tmp = out / (shard_name(index) + ".tmp")
    with open(tmp, "wb") as f:
        (np.savez_compressed if compressed else np.savez)(f, **arrays)
    os.replace(tmp, out / shard_name(index))
    return len(arrays["labels"])


def generate_seg_data(config: SegDataConfig, out: str | Path, progress: bool = True, workers: int = 1) -> Path:
    """Writes (or completes) the data set ``out``, one shard per ``scenes_per_shard`` scenes,
    rendered by ``workers`` processes; returns its directory. The frames do not depend on
    ``workers``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta_path = out / "meta.json"
    cfg = _config_dict(config)
    seeds = config.seeds
    groups = [seeds[i:i + config.scenes_per_shard] for i in range(0, len(seeds), config.scenes_per_shard)]
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        if meta.get("config") != cfg:
            raise ValueError(f"{out} holds a segmentation data set made with another config; "
                             "choose another directory")
    else:
        meta = {"format": FORMAT, "config": cfg, "shards": {}}
    bar = tqdm(total=len(seeds) * config.frames_per_scene, desc=f"seg-data {config.split}", unit="frame",
               disable=not progress)
    todo = []
    for gi, group in enumerate(groups):
        name = shard_name(gi)
        if name in meta["shards"] and (out / name).exists():
            bar.update(meta["shards"][name]["frames"])
        else:
            todo.append(gi)
    jobs = [(out, gi, groups[gi], config) for gi in todo]
    for gi, frames in zip(todo, run_shards(_render_shard, jobs, workers)):
        meta["shards"][shard_name(gi)] = {"frames": int(frames), "scenes": [int(s) for s in groups[gi]]}
        write_meta(meta, out)
        bar.update(frames)
    bar.close()
    return out


def run_shards(work, jobs: list, workers: int):
    """``work(job)`` for each job, in order: in ``workers`` spawned processes when there are
    several jobs (each writes its own shard, so that frames never travel between processes)."""
    if workers > 1 and len(jobs) > 1:
        pool = multiprocessing.get_context("spawn").Pool(min(workers, len(jobs)))
        try:
            yield from pool.imap(work, jobs)
        finally:
            pool.terminate()
    else:
        yield from map(work, jobs)


def write_meta(meta: dict, directory: Path) -> None:
    """Writes ``directory/meta.json`` atomically (after each shard: a rerun trusts what it lists)."""
    tmp = directory / "meta.json.tmp"
    tmp.write_text(json.dumps(meta, indent=1))
    os.replace(tmp, directory / "meta.json")


def read_meta(directory: str | Path) -> dict:
    directory = Path(directory)
    path = directory / "meta.json"
    if not path.is_file():
        raise FileNotFoundError(f"{directory} is not a segmentation data set (no meta.json); "
                                "make one with 'beyond seg-data'")
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path} is not valid JSON: {e}") from None
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    return meta


def _load_shard(directory: Path, name: str, frames: int, scale: int) -> dict[str, np.ndarray]:
    path = directory / name
    try:
        with np.load(path) as z:
            part = {k: z[k] for k in ARRAYS}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise ValueError(f"shard {path} is missing or corrupt ({e}); delete it and rerun 'beyond seg-data'") from None
    n = len(part["labels"])
    if n != frames or any(len(v) != n for v in part.values()):
        raise ValueError(f"shard {path} has inconsistent frame counts")
    if scale > 1:
        chunks = [downsample_frame(part["rgb"][i:i + 64], part["depth"][i:i + 64].astype(np.float32),
                                   part["labels"][i:i + 64], scale) for i in range(0, n, 64)]
        part["rgb"] = np.concatenate([c[0] for c in chunks])
        part["depth"] = np.concatenate([c[1] for c in chunks]).astype(np.float16)
        part["labels"] = np.concatenate([c[2] for c in chunks])
    return part


def load_seg_data(directory: str | Path, scale: int = 1, max_frames: int | None = None,
                  cache: bool = True) -> dict[str, np.ndarray]:
    """The frames of a data set (the first ``max_frames``, or all), further downsampled by
    ``scale`` if asked. Returns ``rgb`` uint8, ``depth`` float16, ``labels`` int8 and ``poses``
    float32. Shards are decompressed by two threads; with ``cache`` the downsampled whole data set
    is kept (uncompressed) in ``cache_scale<scale>.npz`` beside the shards, so that the next
    training run loads in seconds instead of minutes."""
    directory = Path(directory)
    meta = read_meta(directory)
    names = sorted(meta["shards"])
    if max_frames is not None:
        keep, total = [], 0
        for name in names:
            if total >= max_frames:
                break
            keep.append(name)
            total += meta["shards"][name]["frames"]
        names = keep
    if not names:
        raise ValueError(f"{directory} has no complete shard")
    cache_path = directory / f"cache_scale{scale}.npz"
    key = json.dumps({n: meta["shards"][n] for n in names}, sort_keys=True)
    data = None
    if cache and scale > 1 and cache_path.is_file():
        try:
            with np.load(cache_path) as z:
                if str(z["key"]) == key:
                    data = {k: z[k] for k in ARRAYS}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            data = None  # a damaged cache is rebuilt from the shards, which are the data
    if data is None:
        with ThreadPoolExecutor(2) as pool:
            parts = list(pool.map(lambda n: _load_shard(directory, n, meta["shards"][n]["frames"], scale), names))
        data = {k: np.concatenate([p[k] for p in parts]) for k in ARRAYS}
        if cache and scale > 1:
            tmp = cache_path.with_name(cache_path.name + ".tmp")
            with open(tmp, "wb") as f:
                np.savez(f, key=np.array(key), **data)
            os.replace(tmp, cache_path)
    if max_frames is not None:
        data = {k: v[:max_frames] for k, v in data.items()}
    return data
