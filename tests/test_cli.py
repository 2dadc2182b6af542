import json

import imageio.v3 as iio
import pytest

from beyond.cli import main
from beyond.eval.video import frame_size
from beyond.sim.dataset import ObjectNavDataset
from beyond.sim.scene import Scene


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_scene_export(tmp_path, capsys):
    code, out, _ = run(capsys, "scene", "--seed", "12", "--out", str(tmp_path / "s.json"), "--png", str(tmp_path / "s.png"))
    assert code == 0
    summary = json.loads(out)
    scene = Scene.from_json(tmp_path / "s.json")
    assert scene.scene_id == summary["scene_id"] == "apt_0000012" and summary["split"] == "train"
    assert iio.imread(tmp_path / "s.png").ndim == 3
    code, out, _ = run(capsys, "scene", "--split", "test", "--index", "2", "--out", str(tmp_path / "t.json"))
    assert code == 0 and json.loads(out)["seed"] == 2_000_002


def test_generate_oracle_and_demo(tmp_path, capsys):
    code, out, _ = run(capsys, "generate", "--split", "val", "--scenes", "1", "--episodes-per-scene", "3",
                       "--out", str(tmp_path), "--quiet")
    assert code == 0
    path = json.loads(out)["out"]
    ds = ObjectNavDataset.load(path)
    assert len(ds.episodes) == 3
    code, out, _ = run(capsys, "oracle", "--dataset", path, "--json")
    assert code == 0
    summary = json.loads(out)
    assert summary["episodes"] == 3 and summary["success"] == 1.0
    video = tmp_path / "demo.mp4"
    code, out, _ = run(capsys, "demo", "--dataset", path, "--out", str(video), "--set", "sensor.width=96",
                       "--set", "sensor.height=72")
    assert code == 0
    frames = list(iio.imiter(video))
    # a title card and an end card, each held 1 s at 8 frames/s
    assert len(frames) == json.loads(out)["episodes"][0]["num_steps"] + 1 + 2 * 8
    assert frames[0].shape[:2] == frame_size()
    code, out, err = run(capsys, "demo", "--dataset", path, "--out", str(tmp_path / "none.mp4"), "--episodes", "0")
    assert code == 2 and "--episodes must be >= 1, got 0" in err and not (tmp_path / "none.mp4").exists()
    code, out, err = run(capsys, "demo", "--dataset", path, "--out", str(tmp_path / "none.mp4"), "--episode", "2",
                         "--episodes", "2")
    assert code == 2 and "the dataset has 3 episodes" in err


def test_explicit_seed_range(tmp_path, capsys):
    code, out, _ = run(capsys, "generate", "--split", "train", "--seeds", "500:502", "--episodes-per-scene", "1",
                       "--out", str(tmp_path), "--quiet")
    assert code == 0
    ds = ObjectNavDataset.load(json.loads(out)["out"])
    assert sorted(ds.scene_ids()) == ["train/apt_0000500", "train/apt_0000501"]


def test_generate_for_mesh_scenes_says_what_the_raw_names_became(tmp_path, capsys):
    from beyond.sim.apartment import generate_apartment
    from beyond.sim.mesh_export import export_scene

    export_scene(generate_apartment(1000003, "val"), tmp_path / "scenes", "apt")
    code, out, _ = run(capsys, "generate", "--split", "val", "--scenes", str(tmp_path / "scenes"),
                       "--episodes-per-scene", "4", "--out", str(tmp_path / "eps"), "--quiet")
    summary = json.loads(out)
    assert code == 0 and summary["episodes"] == 4
    ds = ObjectNavDataset.load(summary["out"])
    assert ds.scene_ids() == ["apt/apt.glb"]
    assert {e.object_category for e in ds.episodes} <= set(summary["instances_by_category"])
    unmapped = dict(summary["most_common_unmapped_names"])
    assert unmapped["wall"] > 4 and "sofa" not in unmapped  # walls are no goal; every sofa was mapped


def test_generate_hm3ds_six_categories(tmp_path, capsys):
    code, out, _ = run(capsys, "generate", "--split", "val", "--scenes", "2", "--episodes-per-scene", "4",
                       "--category-set", "hm3d", "--out", str(tmp_path), "--quiet")
    assert code == 0 and json.loads(out)["category_set"] == "hm3d"
    ds = ObjectNavDataset.load(json.loads(out)["out"])
    assert ds.category_set == "hm3d" and {e.object_category for e in ds.episodes} <= {
        "chair", "bed", "plant", "toilet", "tv_monitor", "sofa"}


@pytest.mark.parametrize("argv,message", [
    (["oracle", "--dataset", "/nonexistent/val.json.gz"], "does not exist"),
    (["generate", "--split", "val", "--out", "/tmp/x", "--category-set", "hm3d", "--set",
      "episodes.categories=[towel]"], "not in category set 'hm3d'"),
    (["generate", "--split", "val", "--out", "/tmp/x", "--set", "sensor.hfov=500"], "hfov"),
    (["generate", "--split", "val", "--out", "/tmp/x", "--set", "episodes.categories=[spoon]"], "spoon"),
    (["train-policy-head", "--out", "/tmp/x", "--set", "train.tau=0"], "HeadTrainConfig.tau"),
    (["train-policy-head", "--out", "/tmp/x", "--set", "train.roundz=2"], "roundz"),
])
def test_errors_exit_2_with_a_message(capsys, argv, message):
    code, _, err = run(capsys, *argv)
    assert code == 2 and message in err


def test_generate_pointnav_episodes(tmp_path, capsys):
    from beyond.sim.pointnav import PointNavDataset

    code, out, _ = run(capsys, "generate", "--task", "pointnav", "--geodesic", "0.5:5", "--split", "val", "--scenes",
                       "2", "--episodes-per-scene", "4", "--out", str(tmp_path), "--quiet")
    assert code == 0 and json.loads(out)["task"] == "pointnav"
    ds = PointNavDataset.load(tmp_path / "val.json.gz")
    assert len(ds.episodes) == 8 and all(0.5 <= e.info["geodesic_distance"] <= 5.0 for e in ds.episodes)
    assert all(len(e.goals) == 1 and e.goals[0].radius == 0.2 for e in ds.episodes)
    code, _, err = run(capsys, "generate", "--task", "pointnav", "--geodesic", "5", "--split", "val",
                       "--out", str(tmp_path / "x"), "--quiet")
    assert code == 2 and "--geodesic must be A:B" in err


def test_generate_episodes_in_large_homes(tmp_path, capsys):
    code, out, _ = run(capsys, "generate", "--split", "val", "--scenes", "2", "--first-scene", "20",
                       "--episodes-per-scene", "3", "--preset", "large", "--out", str(tmp_path), "--quiet")
    assert code == 0
    ds = ObjectNavDataset.load(tmp_path / "val.json.gz")
    assert len(ds.episodes) == 6 and all(e.scene_id.startswith("val/apt_large_10000") for e in ds.episodes)
    code, out, _ = run(capsys, "scene", "--seed", "12", "--preset", "large", "--out", str(tmp_path / "s.json"))
    assert code == 0 and json.loads(out)["scene_id"] == "apt_large_0000012" and json.loads(out)["rooms"] >= 8
