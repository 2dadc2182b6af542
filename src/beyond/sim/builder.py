"""SceneBuilder: assembles a Scene, handing out instance ids. Used by the generator and tests."""

from __future__ import annotations

from beyond.sim.scene import Box, Material, Pattern, Room, Scene, SceneObject

GREY = Material((180, 180, 180), (160, 160, 160), Pattern.PLAIN, 1.0)
WALL_THICKNESS = 0.1


class SceneBuilder:
    def __init__(self, scene_id: str, seed: int, bounds, wall_height: float, split: str = ""):
        self.scene_id, self.seed, self.split = scene_id, seed, split
        self.bounds = tuple(float(v) for v in bounds)
        self.wall_height = float(wall_height)
        self.ceiling_instance_id = 1
        self._next_id = 2
        self.rooms: list[Room] = []
        self.objects: list[SceneObject] = []
        self.ceiling_material = Material((235, 235, 230), (225, 225, 220), Pattern.PLAIN, 1.0)

    def new_instance_id(self) -> int:
        self._next_id += 1
        return self._next_id - 1

    def add_room(self, room_type: str, rect, floor_material: Material = GREY) -> Room:
        room = Room(len(self.rooms), room_type, tuple(float(v) for v in rect), self.new_instance_id(), floor_material)
        self.rooms.append(room)
        return room

    def add_object(self, category: str, name: str, room_id: int, boxes) -> SceneObject:
        obj = SceneObject(self.new_instance_id(), category, name, room_id, tuple(boxes))
        self.objects.append(obj)
        return obj

    def add_box_object(self, category: str, name: str, room_id: int, bmin, bmax, material: Material = GREY) -> SceneObject:
        return self.add_object(category, name, room_id, [Box(tuple(map(float, bmin)), tuple(map(float, bmax)), material)])

    def add_wall(self, x0: float, z0: float, x1: float, z1: float, material: Material = GREY,
                 y0: float = 0.0, y1: float | None = None, category: str = "wall") -> SceneObject:
        """A wall of WALL_THICKNESS centred on the axis-aligned segment (x0, z0)-(x1, z1)."""
        h = WALL_THICKNESS / 2
        y1 = self.wall_height if y1 is None else y1
        if abs(z1 - z0) < 1e-9:  # along x
            bmin, bmax = (min(x0, x1) - h, y0, z0 - h), (max(x0, x1) + h, y1, z0 + h)
        elif abs(x1 - x0) < 1e-9:  # along z
            bmin, bmax = (x0 - h, y0, min(z0, z1) - h), (x0 + h, y1, max(z0, z1) + h)
        else:
            raise ValueError("walls must be axis-aligned")
        return self.add_box_object(category, category, -1, bmin, bmax, material)

    def build(self, metadata: dict | None = None) -> Scene:
        return Scene(
            scene_id=self.scene_id, seed=self.seed, wall_height=self.wall_height, bounds=self.bounds,
            rooms=tuple(self.rooms), objects=tuple(self.objects), ceiling_instance_id=self.ceiling_instance_id,
            ceiling_material=self.ceiling_material, split=self.split, metadata=dict(metadata or {}),
        )


def single_room_scene(width: float = 6.0, depth: float = 4.0, wall_height: float = 2.6, objects=()) -> Scene:
    """A closed rectangular room [0, width] x [0, depth] (wall centre lines), with optional
    ``objects``: iterable of (category, bmin, bmax). For tests and examples."""
    b = SceneBuilder("single_room", 0, (-0.1, -0.1, width + 0.1, depth + 0.1), wall_height)
    room = b.add_room("living_room", (0.0, 0.0, width, depth))
    for x0, z0, x1, z1 in ((0, 0, width, 0), (0, depth, width, depth), (0, 0, 0, depth), (width, 0, width, depth)):
        b.add_wall(x0, z0, x1, z1)
    for category, bmin, bmax in objects:
        b.add_box_object(category, category, room.room_id, bmin, bmax)
    return b.build()


def wall_with_gap_scene(width: float = 8.0, depth: float = 6.0, gap_z: tuple[float, float] = (4.0, 5.0),
                        wall_height: float = 2.6) -> Scene:
    """Two rooms side by side split by a wall at x = width/2 with a full-height gap over ``gap_z``."""
    b = SceneBuilder("wall_with_gap", 0, (-0.1, -0.1, width + 0.1, depth + 0.1), wall_height)
    mid = width / 2
    b.add_room("bedroom", (0.0, 0.0, mid, depth))
    b.add_room("office", (mid, 0.0, width, depth))
    for x0, z0, x1, z1 in ((0, 0, width, 0), (0, depth, width, depth), (0, 0, 0, depth), (width, 0, width, depth)):
        b.add_wall(x0, z0, x1, z1)
    h = WALL_THICKNESS / 2
    if gap_z[0] > 0:
        b.add_wall(mid, 0.0, mid, gap_z[0] - h)
    if gap_z[1] < depth:
        b.add_wall(mid, gap_z[1] + h, mid, depth)
    return b.build()


def two_closed_rooms_scene() -> Scene:
    """Two 4 m x 4 m rooms side by side with no door between them (unreachable goals in tests)."""
    b = SceneBuilder("two_rooms", 0, (-0.1, -0.1, 8.1, 4.1), 2.6)
    b.add_room("bedroom", (0, 0, 4, 4))
    b.add_room("office", (4, 0, 8, 4))
    for w in ((0, 0, 8, 0), (0, 4, 8, 4), (0, 0, 0, 4), (8, 0, 8, 4), (4, 0, 4, 4)):
        b.add_wall(*w)
    return b.build()
