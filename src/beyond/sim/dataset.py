"""Episode datasets in Habitat's ObjectNav-v1 format (json.gz), read and written with validation.

Top level: ``episodes``, ``goals_by_category`` (keyed ``"{basename(scene_id)}_{category}"``),
``category_to_task_category_id``, ``category_to_mp3d_category_id``. See SPEC.md section 3.
"""

from __future__ import annotations

import gzip
import json
import os
import re
import tempfile
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

from beyond.sim.categories import (CATEGORY_TO_MP3D_ID, category_set_of, category_set_task_ids, require_category,
                                   require_category_set)


@dataclass(frozen=True)
class ViewPoint:
    position: tuple[float, float, float]
    rotation: tuple[float, float, float, float]
    iou: float

    def to_dict(self) -> dict:
        return {"agent_state": {"position": list(self.position), "rotation": list(self.rotation)}, "iou": self.iou}


@dataclass(frozen=True)
class ObjectGoal:
    object_id: int
    object_name: str
    object_category: str
    position: tuple[float, float, float]
    radius: float
    room_id: int
    room_name: str
    view_points: tuple[ViewPoint, ...]

    def to_dict(self) -> dict:
        return {
            "position": list(self.position), "radius": self.radius, "object_id": self.object_id,
            "object_name": self.object_name, "object_category": self.object_category,
            "room_id": self.room_id, "room_name": self.room_name,
            "view_points": [v.to_dict() for v in self.view_points],
        }


@dataclass(frozen=True)
class ObjectNavEpisode:
    episode_id: str
    scene_id: str
    start_position: tuple[float, float, float]
    start_rotation: tuple[float, float, float, float]
    object_category: str
    info: dict = field(default_factory=dict, compare=False, hash=False)

    def to_dict(self) -> dict:
        return {
            "episode_id": self.episode_id, "scene_id": self.scene_id,
            "start_position": list(self.start_position), "start_rotation": list(self.start_rotation),
            "object_category": self.object_category, "info": dict(self.info), "goals": [],
            "shortest_paths": None,
        }

    @property
    def goals_key(self) -> str:
        return goals_key(self.scene_id, self.object_category)


def goals_key(scene_id: str, category: str) -> str:
    return f"{os.path.basename(scene_id)}_{category}"


def scene_basename(scene_id: str) -> str:
    """'beyond/val/apt_1000003' -> 'apt_1000003'."""
    return os.path.basename(scene_id)


_SEED_RE = re.compile(r"^apt_(?:([a-z]+)_)?(\d+)$")  # apt_<seed>, or apt_<preset>_<seed>


def _procedural_id(scene_id: str) -> re.Match:
    m = _SEED_RE.match(scene_basename(scene_id))
    if not m:
        raise ValueError(f"scene id {scene_id!r} is not a procedural apartment id (expected .../apt_<seed> or "
                         f".../apt_<preset>_<seed>)")
    return m


def scene_seed(scene_id: str) -> int:
    """The generator seed encoded in a procedural scene id."""
    return int(_procedural_id(scene_id).group(2))


def scene_preset(scene_id: str) -> str:
    """The apartment preset encoded in a procedural scene id ("standard" for apt_<seed>)."""
    return _procedural_id(scene_id).group(1) or "standard"


@dataclass
class ObjectNavDataset:
    """Episodes and their goals. ``category_set`` (``beyond.sim.categories.CATEGORY_SETS``) is the
    categories its episodes are drawn from and the task ids its file carries (HM3D's 0-5 for
    ``hm3d``, for habitat-lab); this project's observations always use the 21-category ids."""

    episodes: list[ObjectNavEpisode]
    goals_by_category: dict[str, tuple[ObjectGoal, ...]]
    category_set: str = "mp3d"

    def __post_init__(self):
        allowed = require_category_set(self.category_set)
        for e in self.episodes:
            if e.object_category not in allowed:
                raise ValueError(f"episode {e.episode_id}: category {e.object_category!r} is not in the dataset's "
                                 f"category set {self.category_set!r} ({', '.join(allowed)})")

    def goals_for(self, episode: ObjectNavEpisode) -> tuple[ObjectGoal, ...]:
        try:
            return self.goals_by_category[episode.goals_key]
        except KeyError:
            raise ValueError(f"episode {episode.episode_id}: no goals for key {episode.goals_key!r} in the dataset") from None

    def scene_ids(self) -> list[str]:
        return sorted({e.scene_id for e in self.episodes})

    def shard(self, index: int, count: int) -> "ObjectNavDataset":
        """Part ``index`` of ``count`` disjoint parts of the episodes (``shard_episodes``), with
        all the goals."""
        return replace(self, episodes=list(shard_episodes(self.episodes, index, count)))

    def to_dict(self) -> dict:
        return {
            "episodes": [e.to_dict() for e in self.episodes],
            "goals_by_category": {k: [g.to_dict() for g in v] for k, v in self.goals_by_category.items()},
            "category_to_task_category_id": category_set_task_ids(self.category_set),
            "category_to_mp3d_category_id": {c: CATEGORY_TO_MP3D_ID[c] for c in require_category_set(self.category_set)},
        }

    def save(self, path: str | Path) -> Path:
        """Write the dataset as json.gz, atomically (a temporary file renamed into place)."""
        return save_json_gz(self.to_dict(), path)

    @staticmethod
    def from_dict(d: dict, source: str = "<data>") -> "ObjectNavDataset":
        if not isinstance(d, dict):
            raise ValueError(f"{source}: dataset must be a JSON object")
        for key in ("episodes", "goals_by_category"):
            if key not in d:
                raise ValueError(f"{source}: missing top-level key {key!r}")
        try:  # a file without the mapping (older, or hand-made) is of the 21 categories
            category_set = category_set_of(d.get("category_to_task_category_id") or category_set_task_ids("mp3d"))
        except (TypeError, ValueError) as e:
            raise ValueError(f"{source}: {e}") from None
        goals: dict[str, tuple[ObjectGoal, ...]] = {}
        for k, glist in d["goals_by_category"].items():
            try:
                goals[k] = tuple(_goal_from_dict(g) for g in glist)
            except (KeyError, TypeError, ValueError) as e:
                raise ValueError(f"{source}: malformed goal in goals_by_category[{k!r}]: {e!r}") from e
        episodes = []
        for i, e in enumerate(d["episodes"]):
            try:
                ep = ObjectNavEpisode(
                    episode_id=str(e["episode_id"]), scene_id=str(e["scene_id"]),
                    start_position=_floats(e["start_position"], 3, "start_position"),
                    start_rotation=_floats(e["start_rotation"], 4, "start_rotation"),
                    object_category=str(e["object_category"]), info=dict(e.get("info") or {}),
                )
                require_category(ep.object_category)
            except (KeyError, TypeError, ValueError) as err:
                raise ValueError(f"{source}: malformed episode #{i}: {err!r}") from err
            if ep.goals_key not in goals:
                raise ValueError(f"{source}: episode {ep.episode_id} has no goals under {ep.goals_key!r}")
            episodes.append(ep)
        try:
            return ObjectNavDataset(episodes, goals, category_set)
        except ValueError as e:
            raise ValueError(f"{source}: {e}") from None

    @staticmethod
    def load(path: str | Path) -> "ObjectNavDataset":
        return load_json_gz(path, ObjectNavDataset.from_dict)


# ---- json.gz files, for every episode dataset -----------------------------------------------------
def save_json_gz(obj: dict, path: str | Path) -> Path:
    """``obj`` as compact json.gz at ``path``, atomically (a temporary file renamed into place),
    with the usual permissions (the umask's, not mkstemp's 0600); NaN is refused."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as gz:
            gz.write(data)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_json_gz(path: str | Path, parse):
    """``parse(dict, source)`` of the json.gz file at ``path``, cached by path and file version
    (treat the result as read-only); errors name the file."""
    p = Path(path).resolve()
    if not p.is_file():
        raise FileNotFoundError(f"episode dataset {p} does not exist")
    st = p.stat()
    return _load_cached(str(p), st.st_mtime_ns, st.st_size, parse)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def shard_episodes(episodes, index: int, count: int) -> tuple:
    """Part ``index`` of ``count`` disjoint parts: whole scenes (scenes index, index + count, ... in
    the order they first appear) when there are at least ``count`` scenes, so that each part loads
    only its own scenes; else episodes index, index + count, ... (all of them when that is empty,
    i.e. more parts than episodes)."""
    if not (isinstance(count, int) and count >= 1 and isinstance(index, int) and 0 <= index < count):
        raise ValueError(f"need integers 0 <= index < count, got index={index!r}, count={count!r}")
    episodes = tuple(episodes)
    scenes = list(dict.fromkeys(e.scene_id for e in episodes))
    if len(scenes) >= count:
        mine = set(scenes[index::count])
        return tuple(e for e in episodes if e.scene_id in mine)
    return episodes[index::count] or episodes


@lru_cache(maxsize=8)
def _load_cached(path: str, _mtime_ns: int, _size: int, parse):
    p = Path(path)
    try:
        with gzip.open(p, "rb") as f:
            d = json.loads(f.read())
    except (OSError, EOFError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"episode dataset {p} is not a readable json.gz file: {e}") from e
    return parse(d, str(p))


def _floats(v, n: int, name: str) -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ValueError(f"{name} must be a list of {n} numbers, got {v!r}")
    out = tuple(float(x) for x in v)
    if any(x != x or x in (float("inf"), float("-inf")) for x in out):
        raise ValueError(f"{name} has a non-finite value: {v!r}")
    return out


def _goal_from_dict(g: dict) -> ObjectGoal:
    vps = tuple(
        ViewPoint(_floats(v["agent_state"]["position"], 3, "view point position"),
                  _floats(v["agent_state"]["rotation"], 4, "view point rotation"), float(v.get("iou", 0.0)))
        for v in g["view_points"]
    )
    require_category(g["object_category"])
    return ObjectGoal(
        object_id=int(g["object_id"]), object_name=str(g["object_name"]), object_category=str(g["object_category"]),
        position=_floats(g["position"], 3, "goal position"), radius=float(g.get("radius") or 0.0),
        room_id=int(g.get("room_id", -1)), room_name=str(g.get("room_name", "")), view_points=vps,
    )
