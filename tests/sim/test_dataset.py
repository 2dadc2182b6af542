import gzip
import os
import stat
import json

import pytest

from beyond.sim.config import EpisodeConfig
from beyond.sim.dataset import ObjectNavDataset, goals_key, scene_seed
from beyond.sim.episodes import generate_dataset


def test_round_trip_reproduces_episodes(val_dataset, tmp_path):
    path = val_dataset.save(tmp_path / "val.json.gz")
    loaded = ObjectNavDataset.load(path)
    assert loaded.episodes == val_dataset.episodes
    assert [e.info for e in loaded.episodes] == [e.info for e in val_dataset.episodes]
    assert loaded.goals_by_category == val_dataset.goals_by_category


def test_saved_files_follow_the_umask(val_dataset, tmp_path):
    old = os.umask(0o022)
    try:
        path = val_dataset.save(tmp_path / "val.json.gz")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


def test_habitat_layout(val_dataset, tmp_path):
    path = val_dataset.save(tmp_path / "val.json.gz")
    with gzip.open(path) as f:
        d = json.load(f)
    assert set(d) == {"episodes", "goals_by_category", "category_to_task_category_id", "category_to_mp3d_category_id"}
    assert d["category_to_task_category_id"]["toilet"] == 10 and d["category_to_mp3d_category_id"]["toilet"] == 18
    ep = d["episodes"][0]
    for key in ("episode_id", "scene_id", "start_position", "start_rotation", "object_category", "info", "goals"):
        assert key in ep
    assert isinstance(ep["episode_id"], str) and len(ep["start_rotation"]) == 4 and ep["goals"] == []
    assert set(ep["info"]) == {"geodesic_distance", "euclidean_distance", "closest_goal_object_id"}
    goals = d["goals_by_category"][goals_key(ep["scene_id"], ep["object_category"])]
    g = goals[0]
    for key in ("position", "radius", "object_id", "object_name", "object_category", "room_id", "room_name", "view_points"):
        assert key in g
    vp = g["view_points"][0]
    assert set(vp) == {"agent_state", "iou"} and set(vp["agent_state"]) == {"position", "rotation"}
    assert any(gg["object_id"] == ep["info"]["closest_goal_object_id"] for gg in goals)


def test_generation_is_deterministic_and_in_range(val_dataset):
    again = generate_dataset(EpisodeConfig(split="val", num_scenes=2, episodes_per_scene=4), progress=False)
    assert again.episodes == val_dataset.episodes
    assert all(1.0 <= e.info["geodesic_distance"] <= 30.0 for e in val_dataset.episodes)
    assert all(scene_seed(e.scene_id) in (1_000_000, 1_000_001) for e in val_dataset.episodes)
    other = generate_dataset(EpisodeConfig(split="val", num_scenes=1, episodes_per_scene=4, seed=5), progress=False)
    assert other.episodes != val_dataset.episodes[:4]


def test_view_points_are_near_and_navigable(val_dataset):
    from beyond.sim.assets import load_assets

    ep = val_dataset.episodes[0]
    assets = load_assets(ep.scene_id)
    for g in val_dataset.goals_for(ep):
        obj = next(o for o in assets.scene.objects if o.instance_id == g.object_id)
        x0, z0, x1, z1 = obj.footprint()
        for v in g.view_points:
            x, _, z = v.position
            assert assets.navgrid.is_navigable(x, z)
            dx, dz = max(x0 - x, 0, x - x1), max(z0 - z, 0, z - z1)
            assert (dx * dx + dz * dz) ** 0.5 <= 1.0 + 1e-6
            assert 0 < v.iou <= 1


def test_missing_and_corrupt_files(tmp_path, val_dataset):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        ObjectNavDataset.load(tmp_path / "none.json.gz")
    p = tmp_path / "plain.json.gz"
    p.write_text("this is not gzip")
    with pytest.raises(ValueError, match="not a readable json.gz"):
        ObjectNavDataset.load(p)
    good = val_dataset.save(tmp_path / "good.json.gz")
    truncated = tmp_path / "truncated.json.gz"
    truncated.write_bytes(good.read_bytes()[:200])
    with pytest.raises(ValueError, match="not a readable json.gz"):
        ObjectNavDataset.load(truncated)


@pytest.mark.parametrize("mutate,message", [
    (lambda d: d.pop("episodes"), "missing top-level key 'episodes'"),
    (lambda d: d["episodes"][0].pop("start_position"), "malformed episode #0"),
    (lambda d: d["episodes"][0].update(object_category="spoon"), "unknown goal category"),
    (lambda d: d["episodes"][0].update(start_rotation=[0, 1]), "start_rotation"),
    (lambda d: d["episodes"][0].update(start_position=[0, "nan", 0]), "non-finite"),
    (lambda d: d["episodes"][0].update(scene_id="val/apt_7777777"), "has no goals"),
])
def test_malformed_content_is_named(val_dataset, tmp_path, mutate, message):
    d = val_dataset.to_dict()
    mutate(d)
    p = tmp_path / "bad.json.gz"
    with gzip.open(p, "wt") as f:
        json.dump(d, f)
    with pytest.raises(ValueError, match=message):
        ObjectNavDataset.load(p)


def test_the_hm3d_category_set_writes_hm3ds_task_ids_and_loads_back(tmp_path):
    from beyond.sim.categories import CATEGORY_TO_TASK_ID, HM3D_CATEGORIES
    from beyond.sim.config import EnvConfig
    from beyond.sim.env import ObjectNavEnv

    ds = generate_dataset(EpisodeConfig(split="val", num_scenes=3, episodes_per_scene=6, category_set="hm3d"),
                          progress=False)
    assert ds.category_set == "hm3d" and len(ds.episodes) == 18
    assert {e.object_category for e in ds.episodes} <= set(HM3D_CATEGORIES)
    path = ds.save(tmp_path / "val.json.gz")
    with gzip.open(path) as f:
        d = json.load(f)
    # habitat-lab's HM3D ObjectNav ids, in its order
    assert d["category_to_task_category_id"] == {"chair": 0, "bed": 1, "plant": 2, "toilet": 3, "tv_monitor": 4,
                                                 "sofa": 5}
    assert d["category_to_mp3d_category_id"] == {"chair": 3, "bed": 11, "plant": 14, "toilet": 18, "tv_monitor": 22,
                                                 "sofa": 10}
    loaded = ObjectNavDataset.load(path)
    assert loaded.category_set == "hm3d" and loaded.episodes == ds.episodes
    assert loaded.shard(0, 2).category_set == "hm3d"
    # inside the project the observation's objectgoal is the 21-category id, whatever the file
    env = ObjectNavEnv(EnvConfig(), dataset=loaded)
    obs, info = env.reset(options={"episode_index": 0})
    assert int(obs["objectgoal"][0]) == CATEGORY_TO_TASK_ID[loaded.episodes[0].object_category]
    # the 21-category files are unchanged, and a file without the mapping is read as one
    mp3d = generate_dataset(EpisodeConfig(split="val", num_scenes=1, episodes_per_scene=2), progress=False)
    assert mp3d.category_set == "mp3d"
    raw = mp3d.to_dict()
    del raw["category_to_task_category_id"]
    assert ObjectNavDataset.from_dict(raw).category_set == "mp3d"


def test_category_sets_refuse_what_they_do_not_hold(tmp_path):
    with pytest.raises(ValueError, match="not in category set 'hm3d'"):
        EpisodeConfig(category_set="hm3d", categories=("towel",))
    with pytest.raises(ValueError, match="unknown category set 'gibson'"):
        EpisodeConfig(category_set="gibson")
    d = generate_dataset(EpisodeConfig(split="val", num_scenes=1, episodes_per_scene=4), progress=False).to_dict()
    d["category_to_task_category_id"] = {"chair": 1, "bed": 0}
    with pytest.raises(ValueError, match="mine.json.gz: category_to_task_category_id .* none of the known"):
        ObjectNavDataset.from_dict(d, "mine.json.gz")
    d["category_to_task_category_id"] = {"chair": 0, "bed": 1, "plant": 2, "toilet": 3, "tv_monitor": 4, "sofa": 5}
    d["episodes"][0]["object_category"] = "towel"
    with pytest.raises(ValueError, match="mine.json.gz: episode .* 'towel' is not in the dataset's category set 'hm3d'"):
        ObjectNavDataset.from_dict(d, "mine.json.gz")
