import json

import numpy as np
import pytest

from beyond.perception.seg_data import (SegDataConfig, downsample_frame, generate_seg_data, load_seg_data,
                                        normalised_depth)
from beyond.sim.assets import load_assets, scene_id_for
from beyond.sim.config import SensorConfig
from beyond.sim.renderer import Renderer

SMALL = SensorConfig(width=128, height=96)


def _config(**kw):
    base = dict(split="train", num_scenes=2, frames_per_scene=6, scenes_per_shard=1, sensor=SMALL)
    base.update(kw)
    return SegDataConfig(**base)


def test_labels_and_depth_match_the_simulator(tmp_path):
    generate_seg_data(_config(), tmp_path / "d", progress=False)
    data = load_seg_data(tmp_path / "d")
    assert data["rgb"].shape == (12, 96, 128, 3) and data["labels"].dtype == np.int8
    renderers = {}
    for i, (seed, x, z, yaw, pitch) in enumerate(data["poses"].astype(np.float64)):
        assets = load_assets(scene_id_for(int(seed)))
        r = renderers.setdefault(int(seed), Renderer(assets.compiled, 128, 96, SMALL.hfov))
        frame = r.render(np.array([x, SMALL.sensor_height, z]), yaw, pitch)
        expected = assets.compiled.instance_task_id[frame.instance]
        # float32 poses round-trip to the same rays up to a handful of edge pixels
        assert np.mean(data["labels"][i] == expected) > 0.995
        assert np.mean(data["rgb"][i] == frame.rgb) > 0.99
        depth = normalised_depth(frame.depth, SMALL)
        assert np.median(np.abs(data["depth"][i].astype(np.float32) - depth)) < 1e-3
    # Goal objects are well represented: most frames show at least one goal category.
    assert np.mean([(lab >= 0).any() for lab in data["labels"]]) >= 0.5


def test_generation_is_deterministic_and_resumes(tmp_path):
    generate_seg_data(_config(), tmp_path / "a", progress=False)
    generate_seg_data(_config(), tmp_path / "b", progress=False, workers=2)
    (tmp_path / "a" / "shard_00001.npz").unlink()
    generate_seg_data(_config(), tmp_path / "a", progress=False)  # rewrites only the missing shard
    a, b = load_seg_data(tmp_path / "a"), load_seg_data(tmp_path / "b")
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    with pytest.raises(ValueError, match="another config"):
        generate_seg_data(_config(seed=1), tmp_path / "a", progress=False)


def test_downsampling_averages_blocks_and_samples_label_centres():
    rgb = np.arange(4 * 8 * 3, dtype=np.uint8).reshape(4, 8, 3)
    depth = np.arange(32, dtype=np.float32).reshape(4, 8)
    labels = np.arange(32, dtype=np.int8).reshape(4, 8)
    r, d, lab = downsample_frame(rgb, depth, labels, 2)
    assert r.shape == (2, 4, 3) and d.shape == (2, 4) and lab.shape == (2, 4)
    assert d[0, 0] == pytest.approx(np.mean([0, 1, 8, 9]))
    assert lab[0, 0] == labels[1, 1] and lab[1, 3] == labels[3, 7]
    # batched frames give the same as one at a time
    rb, db, lb = downsample_frame(np.stack([rgb, rgb]), np.stack([depth, depth]), np.stack([labels, labels]), 2)
    np.testing.assert_array_equal(rb[1], r)
    np.testing.assert_array_equal(lb[0], lab)


def test_corrupt_or_missing_data_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="meta.json"):
        load_seg_data(tmp_path)
    generate_seg_data(_config(num_scenes=1), tmp_path / "d", progress=False)
    (tmp_path / "d" / "shard_00000.npz").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="corrupt"):
        load_seg_data(tmp_path / "d")
    meta = json.loads((tmp_path / "d" / "meta.json").read_text())
    meta["format"] = "something-else"
    (tmp_path / "d" / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="format"):
        load_seg_data(tmp_path / "d")


def test_config_validation():
    with pytest.raises(ValueError, match="scale"):
        _config(scale=3)
    with pytest.raises(ValueError, match="pose_mix"):
        _config(pose_mix=(0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match="pose_mix"):
        _config(pose_mix=(0.4, 0.3, 0.3))  # one share per kind, near_clutter included


def test_near_clutter_poses_face_an_object_of_no_goal_category_from_close_by():
    import math

    from beyond.perception.seg_data import scene_poses

    assets = load_assets(scene_id_for(3))
    clutter = [o for o in assets.scene.objects if o.category == "clutter"]
    assert clutter
    poses = scene_poses(assets, 40, np.random.default_rng(0), (0.0, 0.0, 0.0, 1.0))
    assert {p[0] for p in poses} == {"near_clutter"}
    for _, x, z, yaw, _ in poses:
        best = None
        for o in clutter:  # the nearest clutter object the pose faces (within the jitter)
            x0, z0, x1, z1 = o.footprint()
            d = math.hypot(max(x0 - x, x - x1, 0.0), max(z0 - z, z - z1, 0.0))
            facing = math.atan2(-((x0 + x1) / 2 - x), -((z0 + z1) / 2 - z))
            off = abs((yaw - facing + math.pi) % (2 * math.pi) - math.pi)
            if 0.3 - 1e-6 <= d <= 1.5 + 1e-6 and off <= math.radians(25) + 1e-6:
                best = d
        assert best is not None


def test_mesh_scenes_give_the_labels_of_their_box_twins(tmp_path):
    from beyond.sim.apartment import generate_apartment
    from beyond.sim.assets import build_assets
    from beyond.sim.mesh_export import export_scene

    scene = generate_apartment(1000011, "val")
    export_scene(scene, tmp_path / "scenes", "apt")
    cfg = _config(split="val", num_scenes=1, scenes_dir=str(tmp_path / "scenes"))
    generate_seg_data(cfg, tmp_path / "d", progress=False)
    data = load_seg_data(tmp_path / "d")
    box = build_assets(scene)
    r = box.renderer(128, 96, SMALL.hfov)
    assert set(data["poses"][:, 0]) == {0.0}  # the scene's index in the folder
    for i, (_, x, z, yaw, pitch) in enumerate(data["poses"].astype(np.float64)):
        expected = box.compiled.instance_task_id[r.render(np.array([x, SMALL.sensor_height, z]), yaw, pitch).instance]
        assert np.mean(data["labels"][i] == expected) > 0.995
    with pytest.raises(ValueError, match="has 1 mesh scenes; cannot take 2"):
        _ = _config(num_scenes=2, scenes_dir=str(tmp_path / "scenes")).seeds


def test_near_object_poses_keep_to_their_distance_band():
    from beyond.perception.seg_data import scene_poses

    assets = load_assets("val/apt_1000000")
    poses = scene_poses(assets, 60, np.random.default_rng(1), (0.0, 0.0, 1.0, 0.0), (3.0, 5.0))
    near = [p for p in poses if p[0] == "near_object"]
    assert len(near) > 40
    # every pose is 3-5 m from some goal object's footprint (the one it faces)
    boxes = np.array([o.footprint() for o in assets.scene.objects if o.task_id >= 0])
    for _, x, z, _, _ in near:
        dx = np.maximum(np.maximum(boxes[:, 0] - x, x - boxes[:, 2]), 0.0)
        dz = np.maximum(np.maximum(boxes[:, 1] - z, z - boxes[:, 3]), 0.0)
        assert np.any((np.hypot(dx, dz) >= 3.0 - 1e-9) & (np.hypot(dx, dz) <= 5.0 + 1e-9))
    with pytest.raises(ValueError, match="object_distance"):
        SegDataConfig(object_distance=(4.0, 2.0))
