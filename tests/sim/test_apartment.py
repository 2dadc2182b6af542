import collections
from functools import lru_cache

import numpy as np
import pytest

from beyond.sim.apartment import ROOM_TYPES, generate_apartment
from beyond.sim.categories import CATEGORY_NAMES, NO_CATEGORY
from beyond.sim.navigation import NavGrid
from beyond.sim.scene import Scene
from beyond.sim.splits import SPLITS, parse_seed_range, split_of_seed, split_seeds

SEEDS = list(range(40))


@lru_cache(maxsize=None)
def scene(seed):
    return generate_apartment(seed)


def test_same_seed_same_scene_and_json_round_trip(tmp_path):
    a, b = generate_apartment(7), generate_apartment(7)
    assert a == b and a.to_json() == b.to_json()
    assert generate_apartment(8) != a
    path = tmp_path / "scene.json"
    a.to_json(path)
    assert Scene.from_json(path) == a


def test_bad_scene_files(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        Scene.from_json(p)
    p.write_text('{"format": "something-else"}')
    with pytest.raises(ValueError, match="not a scene file"):
        Scene.from_json(p)
    with pytest.raises(ValueError, match="non-negative"):
        generate_apartment(-3)


@pytest.mark.parametrize("seed", SEEDS[:20])
def test_floor_plan_ranges(seed):
    s = scene(seed)
    assert 3 <= len(s.rooms) <= 10
    area = sum((r.rect[2] - r.rect[0]) * (r.rect[3] - r.rect[1]) for r in s.rooms)
    assert 30 <= area <= 250 + 30  # a hallway strip may add up to ~28 m2 to the sampled area
    assert 2.5 <= s.wall_height <= 3.0
    assert {r.room_type for r in s.rooms} <= set(ROOM_TYPES)
    walls = [b for o in s.objects if o.category == "wall" and o.name == "wall" for b in o.boxes]
    assert all(abs(b.max[1] - s.wall_height) < 1e-9 and b.min[1] == 0.0 for b in walls)
    lintels = [b for o in s.objects if o.name == "door_lintel" for b in o.boxes]
    assert len(lintels) >= len(s.rooms) - 1  # a spanning tree of doors at least
    for b in lintels:
        width = max(b.max[0] - b.min[0], b.max[2] - b.min[2])
        assert width >= 0.9 - 1e-9 and b.min[1] >= 2.0


@pytest.mark.parametrize("seed", SEEDS[:12])
def test_every_room_is_reachable(seed):
    s = scene(seed)
    grid = NavGrid.build(s.compile())
    main = grid.largest_component()
    res = grid.resolution
    for r in s.rooms:
        x0, z0, x1, z1 = r.rect
        i0, i1 = int((x0 - grid.origin[0]) / res), int((x1 - grid.origin[0]) / res)
        j0, j1 = int((z0 - grid.origin[1]) / res), int((z1 - grid.origin[1]) / res)
        comps = grid.components[i0:i1, j0:j1]
        nav = comps >= 0
        assert nav.sum() > 0, f"room {r.room_id} ({r.room_type}) has no navigable floor"
        assert (comps == main).sum() >= 0.5 * nav.sum(), f"room {r.room_id} ({r.room_type}) is cut off"


def test_categories_priors_and_variety():
    present = collections.Counter()
    multi, absent = 0, 0
    colours = collections.defaultdict(set)
    clutter = 0
    for seed in SEEDS:
        s = scene(seed)
        rooms = {r.room_id: r.room_type for r in s.rooms}
        cats = collections.Counter(o.category for o in s.objects if o.task_id != NO_CATEGORY)
        present.update(cats.keys())
        multi += any(v > 1 for v in cats.values())
        absent += len(cats) < len(CATEGORY_NAMES)
        clutter += sum(o.category == "clutter" for o in s.objects)
        for o in s.objects:
            colours[o.category].add(o.boxes[0].material.color)
            if o.category in ("toilet", "shower", "bathtub"):
                assert rooms[o.room_id] == "bathroom"
            if o.category == "bed":
                assert rooms[o.room_id] == "bedroom"
            if o.category == "gym_equipment":
                assert rooms[o.room_id] == "gym"
            if o.category == "picture":
                assert min(b.min[1] for b in o.boxes) >= 1.0
            if o.category == "tv_monitor" and o.name == "tv" and min(b.min[1] for b in o.boxes) < 1.0:
                # A TV below 1 m stands on furniture.
                assert min(b.min[1] for b in o.boxes) >= 0.4
    assert set(present) == set(CATEGORY_NAMES), f"never generated: {set(CATEGORY_NAMES) - set(present)}"
    assert multi == len(SEEDS) and absent == len(SEEDS)
    assert clutter > 5 * len(SEEDS)
    # Colours vary across scenes, so segmentation cannot be a colour lookup.
    for c in ("chair", "bed", "sofa", "table", "cabinet"):
        assert len(colours[c]) >= 10


def test_cushions_sit_on_sofas_or_beds():
    found = 0
    for seed in SEEDS[:15]:
        s = scene(seed)
        supports = [o for o in s.objects if o.category in ("sofa", "bed")]
        for o in s.objects_of("cushion"):
            b = o.boxes[0]
            on = [p for p in supports if any(abs(pb.max[1] - b.min[1]) < 1e-6 or pb.min[1] < b.min[1] < pb.max[1]
                                             for pb in p.boxes)
                  and p.footprint()[0] - 1e-6 <= b.min[0] and b.max[0] <= p.footprint()[2] + 1e-6]
            assert on, f"cushion {o.instance_id} in scene {seed} floats"
            found += 1
    assert found > 5


def test_splits_are_disjoint_and_explicit_ranges():
    ranges = list(SPLITS.values())
    for i in range(len(ranges)):
        for j in range(i + 1, len(ranges)):
            assert not set(ranges[i][:1000]) & set(ranges[j][:1000])
            assert ranges[i].stop <= ranges[j].start or ranges[j].stop <= ranges[i].start
    assert split_seeds("val", 3) == [1_000_000, 1_000_001, 1_000_002]
    assert split_of_seed(5) == "train" and split_of_seed(2_000_001) == "test" and split_of_seed(5_000_000) is None
    assert parse_seed_range("10:13") == [10, 11, 12] and parse_seed_range("4,9") == [4, 9]
    with pytest.raises(ValueError):
        split_seeds("holdout", 1)
    with pytest.raises(ValueError):
        parse_seed_range("a:b")


def test_compiled_scene_floor_raster_is_exact():
    s = scene(3)
    c = s.compile()
    for k, r in enumerate(s.rooms):
        x0, z0, x1, z1 = r.rect
        i = int(round(((x0 + x1) / 2 - c.floor_origin[0]) / c.floor_resolution - 0.5))
        j = int(round(((z0 + z1) / 2 - c.floor_origin[1]) / c.floor_resolution - 0.5))
        assert c.floor_room[i, j] == k
        cells = (c.floor_room == k).sum()
        assert cells == int(round((x1 - x0) / 0.05)) * int(round((z1 - z0) / 0.05))
    ids = c.instance_task_id
    for o in s.objects:
        assert ids[o.instance_id] == o.task_id
    assert np.count_nonzero(ids >= 0) == sum(o.task_id >= 0 for o in s.objects)


def test_a_shared_wall_just_long_enough_for_a_door():
    """Seed 165: the snapped door width used to leave a negative range for the door's start."""
    scene = generate_apartment(165, "train")
    assert len(scene.rooms) >= 3
    grid = NavGrid.build(scene)
    assert grid.component_sizes.max() > 0.9 * grid.navigable.sum()


# ---- the large preset ---------------------------------------------------------------------------
@lru_cache(maxsize=None)
def large_scene(seed: int) -> Scene:
    return generate_apartment(seed, preset="large")


@pytest.mark.parametrize("seed", SEEDS[:6])
def test_the_large_preset_has_more_rooms_off_a_corridor(seed):
    big, small = large_scene(seed), scene(seed)
    assert 8 <= len(big.rooms) <= 20
    area = sum((r.rect[2] - r.rect[0]) * (r.rect[3] - r.rect[1]) for r in big.rooms)
    assert 150 <= area <= 400 + 50  # rooms of 150-400 m2 plus the corridor along the long side
    assert "hallway" in {r.room_type for r in big.rooms}
    assert big.scene_id == f"apt_large_{seed:07d}" and small.scene_id == f"apt_{seed:07d}"


def test_large_homes_have_more_clutter_per_room():
    def per_room(s):
        return sum(o.category == "clutter" for o in s.objects) / len(s.rooms)

    assert np.mean([per_room(large_scene(k)) for k in SEEDS[:6]]) > 1.2 * np.mean([per_room(scene(k)) for k in SEEDS[:6]])


def test_every_room_of_a_large_home_is_reachable():
    s = large_scene(3)
    grid = NavGrid.build(s.compile())
    main = grid.largest_component()
    for r in s.rooms:
        x0, z0, x1, z1 = r.rect
        i0, i1 = int((x0 - grid.origin[0]) / grid.resolution), int((x1 - grid.origin[0]) / grid.resolution)
        j0, j1 = int((z0 - grid.origin[1]) / grid.resolution), int((z1 - grid.origin[1]) / grid.resolution)
        comps = grid.components[i0:i1, j0:j1]
        assert (comps == main).sum() >= 0.5 * (comps >= 0).sum() > 0, f"room {r.room_id} is cut off"


def test_the_preset_is_read_back_from_the_scene_id():
    from beyond.sim.assets import load_assets, scene_id_for
    from beyond.sim.dataset import scene_preset, scene_seed

    sid = scene_id_for(1_000_020, "large")
    assert sid == "val/apt_large_1000020" and scene_preset(sid) == "large" and scene_seed(sid) == 1_000_020
    assert scene_preset("val/apt_1000020") == "standard"
    assert load_assets(sid).scene.scene_id == "apt_large_1000020"
    with pytest.raises(ValueError, match="unknown apartment preset 'huge'"):
        generate_apartment(1, preset="huge")
    with pytest.raises(ValueError, match="not a procedural apartment id"):
        scene_preset("val/apt_Large_12")
