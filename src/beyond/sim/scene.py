"""A scene as plain data: rooms and objects made of axis-aligned boxes, each with an instance id.

World frame (Habitat's): y up, +x right, -z forward; the floor is the plane y = 0 and the ceiling
the plane y = ``wall_height``. Every solid thing is an object made of one or more boxes; every
object has an instance id, and goal objects a category name from ``categories``. Floors are per
room (one instance per room, the room's rectangle), the ceiling is one instance. Instance id 0 is
reserved for "nothing" and never appears in a rendered frame of a closed apartment.

The JSON schema (``Scene.to_json`` / ``Scene.from_json``) is documented in docs/scene_format.md.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from enum import IntEnum
from pathlib import Path

import numpy as np

from beyond.sim.categories import NO_CATEGORY, task_id

SCENE_FORMAT = "beyond-scene-v1"
FLOOR_RESOLUTION = 0.05  # metres; room rectangles are aligned to this grid, so the raster is exact


class Pattern(IntEnum):
    """Procedural surface patterns the renderer knows."""

    PLAIN = 0
    STRIPES = 1
    CHECKER = 2
    NOISE = 3
    PLANKS = 4


@dataclass(frozen=True)
class Material:
    color: tuple[int, int, int]
    color2: tuple[int, int, int]
    pattern: int = Pattern.PLAIN
    scale: float = 0.5  # metres per pattern period


@dataclass(frozen=True)
class Box:
    min: tuple[float, float, float]
    max: tuple[float, float, float]
    material: Material


@dataclass(frozen=True)
class SceneObject:
    instance_id: int
    category: str  # a goal category name, or a non-goal kind ("wall", "door_lintel", "clutter")
    name: str  # what it is ("bed", "lamp", "bookshelf", ...)
    room_id: int  # -1 for walls shared by rooms
    boxes: tuple[Box, ...]

    @property
    def task_id(self) -> int:
        return task_id(self.category)

    def footprint(self) -> tuple[float, float, float, float]:
        """Bounding rectangle (x0, z0, x1, z1) of the object seen from above."""
        return (
            min(b.min[0] for b in self.boxes),
            min(b.min[2] for b in self.boxes),
            max(b.max[0] for b in self.boxes),
            max(b.max[2] for b in self.boxes),
        )


@dataclass(frozen=True)
class Room:
    room_id: int
    room_type: str
    rect: tuple[float, float, float, float]  # (x0, z0, x1, z1) of the floor, wall centre lines
    floor_instance_id: int
    floor_material: Material


@dataclass(frozen=True)
class Scene:
    scene_id: str
    seed: int
    wall_height: float
    bounds: tuple[float, float, float, float]  # (x0, z0, x1, z1), multiples of FLOOR_RESOLUTION
    rooms: tuple[Room, ...]
    objects: tuple[SceneObject, ...]
    ceiling_instance_id: int
    ceiling_material: Material
    split: str = ""
    metadata: dict = field(default_factory=dict, compare=False, hash=False)

    # ---- lookups -------------------------------------------------------------------------
    @property
    def num_instances(self) -> int:
        ids = [self.ceiling_instance_id] + [r.floor_instance_id for r in self.rooms]
        ids += [o.instance_id for o in self.objects]
        return max(ids) + 1

    def instance_task_ids(self) -> np.ndarray:
        """int32 array indexed by instance id: the goal task id, or -1 (no goal category)."""
        out = np.full(self.num_instances, NO_CATEGORY, dtype=np.int32)
        for o in self.objects:
            out[o.instance_id] = o.task_id
        return out

    def instance_names(self) -> dict[int, str]:
        """Instance id -> category or kind name, for every instance (floors, ceiling included)."""
        names = {0: "void", self.ceiling_instance_id: "ceiling"}
        names.update({r.floor_instance_id: "floor" for r in self.rooms})
        names.update({o.instance_id: o.category for o in self.objects})
        return names

    def objects_of(self, category: str) -> list[SceneObject]:
        return [o for o in self.objects if o.category == category]

    def goal_categories_present(self) -> list[str]:
        return sorted({o.category for o in self.objects if o.task_id != NO_CATEGORY})

    # ---- serialisation -------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = asdict(self)
        d["format"] = SCENE_FORMAT
        return d

    def to_json(self, path: str | Path | None = None) -> str:
        text = json.dumps(self.to_dict(), separators=(",", ":"))
        if path is not None:
            Path(path).write_text(text)
        return text

    @staticmethod
    def from_dict(d: dict) -> "Scene":
        if d.get("format") != SCENE_FORMAT:
            raise ValueError(f"not a scene file: format is {d.get('format')!r}, expected {SCENE_FORMAT!r}")
        try:
            rooms = tuple(
                Room(r["room_id"], r["room_type"], tuple(r["rect"]), r["floor_instance_id"], _material(r["floor_material"]))
                for r in d["rooms"]
            )
            objects = tuple(
                SceneObject(
                    o["instance_id"], o["category"], o["name"], o["room_id"],
                    tuple(Box(tuple(b["min"]), tuple(b["max"]), _material(b["material"])) for b in o["boxes"]),
                )
                for o in d["objects"]
            )
            return Scene(
                scene_id=d["scene_id"], seed=d["seed"], wall_height=float(d["wall_height"]),
                bounds=tuple(d["bounds"]), rooms=rooms, objects=objects,
                ceiling_instance_id=d["ceiling_instance_id"], ceiling_material=_material(d["ceiling_material"]),
                split=d.get("split", ""), metadata=d.get("metadata", {}),
            )
        except (KeyError, TypeError) as e:
            raise ValueError(f"malformed scene data: {e!r}") from e

    @staticmethod
    def from_json(path_or_text: str | Path) -> "Scene":
        p = Path(path_or_text) if not str(path_or_text).lstrip().startswith("{") else None
        text = p.read_text() if p is not None else str(path_or_text)
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"scene file {p or '<text>'} is not valid JSON: {e}") from e
        return Scene.from_dict(d)

    def compile(self) -> "CompiledScene":
        return CompiledScene.build(self)


def _material(d: dict) -> Material:
    return Material(tuple(d["color"]), tuple(d["color2"]), int(d["pattern"]), float(d["scale"]))


@dataclass(frozen=True, eq=False)
class CompiledScene:
    """The scene flattened into numpy arrays for the numba kernels (renderer, navigation).

    Boxes: ``box_min``/``box_max`` (N, 3) float64 world coordinates, ``box_instance`` (N,) int32,
    ``box_color``/``box_color2`` (N, 3) uint8, ``box_pattern`` (N,) int32, ``box_scale`` (N,) float64.
    Floors: ``floor_room`` (nx, nz) int32 room index of each FLOOR_RESOLUTION cell (x index first),
    -1 outside every room; cell (i, j) covers x in [x0 + i*res, x0 + (i+1)*res), same for z.
    Per room index r: ``room_floor_instance``, ``room_color``, ``room_color2``, ``room_pattern``,
    ``room_scale``. ``instance_task_id`` maps instance id -> task id or -1.
    """

    scene: Scene
    box_min: np.ndarray
    box_max: np.ndarray
    box_instance: np.ndarray
    box_color: np.ndarray
    box_color2: np.ndarray
    box_pattern: np.ndarray
    box_scale: np.ndarray
    floor_origin: np.ndarray  # (x0, z0)
    floor_resolution: float
    floor_room: np.ndarray
    room_floor_instance: np.ndarray
    room_color: np.ndarray
    room_color2: np.ndarray
    room_pattern: np.ndarray
    room_scale: np.ndarray
    ceiling_height: float
    ceiling_instance: int
    ceiling_color: np.ndarray
    ceiling_color2: np.ndarray
    ceiling_pattern: int
    ceiling_scale: float
    instance_task_id: np.ndarray

    @staticmethod
    def build(scene: Scene) -> "CompiledScene":
        boxes = [(o.instance_id, b) for o in scene.objects for b in o.boxes]
        n = len(boxes)
        box_min = np.array([b.min for _, b in boxes], dtype=np.float64).reshape(n, 3)
        box_max = np.array([b.max for _, b in boxes], dtype=np.float64).reshape(n, 3)
        if n and np.any(box_max <= box_min):
            bad = int(np.nonzero(np.any(box_max <= box_min, axis=1))[0][0])
            raise ValueError(f"box {bad} of instance {boxes[bad][0]} has max <= min: {box_min[bad]} / {box_max[bad]}")
        res = FLOOR_RESOLUTION
        x0, z0, x1, z1 = scene.bounds
        nx, nz = int(round((x1 - x0) / res)), int(round((z1 - z0) / res))
        floor_room = np.full((nx, nz), -1, dtype=np.int32)
        for r_index, room in enumerate(scene.rooms):
            rx0, rz0, rx1, rz1 = room.rect
            i0, i1 = int(round((rx0 - x0) / res)), int(round((rx1 - x0) / res))
            j0, j1 = int(round((rz0 - z0) / res)), int(round((rz1 - z0) / res))
            floor_room[max(i0, 0):min(i1, nx), max(j0, 0):min(j1, nz)] = r_index
        mats = [r.floor_material for r in scene.rooms]
        cm = scene.ceiling_material
        return CompiledScene(
            scene=scene,
            box_min=box_min,
            box_max=box_max,
            box_instance=np.array([i for i, _ in boxes], dtype=np.int32),
            box_color=np.array([b.material.color for _, b in boxes], dtype=np.uint8).reshape(n, 3),
            box_color2=np.array([b.material.color2 for _, b in boxes], dtype=np.uint8).reshape(n, 3),
            box_pattern=np.array([b.material.pattern for _, b in boxes], dtype=np.int32),
            box_scale=np.array([b.material.scale for _, b in boxes], dtype=np.float64),
            floor_origin=np.array([x0, z0], dtype=np.float64),
            floor_resolution=res,
            floor_room=floor_room,
            room_floor_instance=np.array([r.floor_instance_id for r in scene.rooms], dtype=np.int32),
            room_color=np.array([m.color for m in mats], dtype=np.uint8).reshape(-1, 3),
            room_color2=np.array([m.color2 for m in mats], dtype=np.uint8).reshape(-1, 3),
            room_pattern=np.array([m.pattern for m in mats], dtype=np.int32),
            room_scale=np.array([m.scale for m in mats], dtype=np.float64),
            ceiling_height=float(scene.wall_height),
            ceiling_instance=int(scene.ceiling_instance_id),
            ceiling_color=np.array(cm.color, dtype=np.uint8),
            ceiling_color2=np.array(cm.color2, dtype=np.uint8),
            ceiling_pattern=int(cm.pattern),
            ceiling_scale=float(cm.scale),
            instance_task_id=scene.instance_task_ids(),
        )
