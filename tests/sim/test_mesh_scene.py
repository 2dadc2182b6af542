"""Mesh scenes from files: the exported apartment read back, its episodes, and bad input."""

import json
import math
import shutil

import numpy as np
import pytest

from beyond.sim.apartment import generate_apartment
from beyond.sim.assets import build_assets, load_assets
from beyond.sim.dataset import ObjectNavDataset
from beyond.sim.config import EnvConfig, EpisodeConfig
from beyond.sim.env import ObjectNavEnv
from beyond.sim.episodes import generate_mesh_dataset, mesh_scene_ids
from beyond.sim.gltf import GltfError, MeshMaterial, TriangleMesh, write_glb
from beyond.sim.mesh_export import export_scene
from beyond.sim.mesh_scene import MeshScene, file_to_world, read_category_mapping, read_semantic_txt
from beyond.sim.oracle_rollout import run_oracle

SEED = 1000011


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes")
    scene = generate_apartment(SEED, "val")
    glb = export_scene(scene, root, "apt")
    return scene, root, glb


def test_the_frame_turns_z_up_files_into_habitats_y_up():
    r = file_to_world((0, 0, 1), (0, 1, 0))
    assert np.allclose(r @ [0, 0, 1], [0, 1, 0]) and np.allclose(r @ [0, 1, 0], [0, 0, -1])
    assert np.allclose(file_to_world((0, 1, 0), (0, 0, -1)), np.eye(3))
    with pytest.raises(ValueError, match="not perpendicular"):
        file_to_world((0, 0, 1), (0, 1, 1))


def test_the_exported_apartment_reads_back_with_its_instances_and_categories(exported):
    scene, root, glb = exported
    mesh = MeshScene.load(glb)
    box = scene.compile()
    assert mesh.floor_y == pytest.approx(0.0)
    assert np.array_equal(mesh.instance_task_id[: len(box.instance_task_id)], box.instance_task_id)
    assert mesh.goal_categories_present() == scene.goal_categories_present()
    for obj in mesh.objects:  # each goal object's box is its box scene counterpart's bounding box
        twin = next(o for o in scene.objects if o.instance_id == obj.instance_id)
        x0, z0, x1, z1 = twin.footprint()
        b = obj.boxes[0]
        assert obj.category == twin.category
        assert (b.min[0], b.min[2], b.max[0], b.max[2]) == pytest.approx((x0, z0, x1, z1), abs=1e-5)
    assert mesh.semantic is None  # same triangles: one pass gives RGB, depth and ids
    # the same frames as the box scene, through load_assets and the task's camera
    assets = load_assets("apt/apt.glb", str(root))
    a, b = assets.renderer(96, 72, 79.0), build_assets(scene).renderer(96, 72, 79.0)
    x, z = build_assets(scene).navgrid.sample_navigable(np.random.default_rng(0))
    fa, fb = a.render((x, 0.88, z), 1.0, 0.2), b.render((x, 0.88, z), 1.0, 0.2)
    assert np.mean(np.abs(fa.depth - fb.depth) <= 1e-3) >= 0.999 and np.mean(fa.instance == fb.instance) >= 0.999


def test_a_separate_semantic_mesh_is_drawn_for_the_ids(exported, tmp_path):
    scene, root, glb = exported
    folder = tmp_path / "apt"
    shutil.copytree(glb.parent, folder)
    shutil.copy(root / "category_mapping.tsv", tmp_path)
    # the render mesh loses its last triangle: the semantic mesh no longer matches it
    from beyond.sim.gltf import read_glb

    m = read_glb(folder / "apt.glb")
    write_glb(folder / "apt.glb", TriangleMesh(m.positions, m.triangles[:-2], m.texcoords, m.colors,
                                               m.triangle_material[:-2], m.materials))
    mesh = MeshScene.load(folder / "apt.glb")
    assert mesh.semantic is not None
    assets = load_assets("apt/apt.glb", str(tmp_path))
    x, z = assets.navgrid.sample_navigable(np.random.default_rng(1))
    frame = assets.renderer(64, 48, 79.0).render((x, 0.88, z), 0.5)
    truth = build_assets(scene).renderer(64, 48, 79.0).render((x, 0.88, z), 0.5)
    assert np.mean(frame.instance == truth.instance) >= 0.99


def test_semantics_painted_by_texture_give_the_same_ids(tmp_path):
    scene = generate_apartment(SEED, "val")
    glb = export_scene(scene, tmp_path, "apt", semantic_textures=True)
    mesh = MeshScene.load(glb)
    assert mesh.semantic is not None and mesh.semantic.texel_ids.size > 0  # a second pass reads the texels
    box = build_assets(scene)
    assert [o.instance_id for o in mesh.objects] == sorted(o.instance_id for o in scene.objects
                                                          if o.category in scene.goal_categories_present())
    assets = load_assets("apt/apt.glb", str(tmp_path))
    ok = total = 0
    for seed in range(4):
        x, z = box.navgrid.sample_navigable(np.random.default_rng(seed))
        a = assets.renderer(80, 60, 79.0).render((x, 0.88, z), seed, 0.0)
        b = box.renderer(80, 60, 79.0).render((x, 0.88, z), seed, 0.0)
        ok, total = ok + int(np.count_nonzero(a.instance == b.instance)), total + a.instance.size
    assert ok / total >= 0.999
    t, inst = assets.cast_rays(np.array([[x, 0.88, z]]), np.array([[1.0, -0.2, 0.3]]))
    t_box, inst_box = box.cast_rays(np.array([[x, 0.88, z]]), np.array([[1.0, -0.2, 0.3]]))
    assert inst[0] == inst_box[0] and t[0] == pytest.approx(t_box[0], abs=1e-5)


def test_episodes_for_mesh_scenes_run_and_the_oracle_succeeds(exported):
    scene, root, glb = exported
    assert mesh_scene_ids(root) == ["apt/apt.glb"]
    ds = generate_mesh_dataset(EpisodeConfig(episodes_per_scene=8, seed=3), root, progress=False)
    assert len(ds.episodes) == 8 and all(e.scene_id == "apt/apt.glb" for e in ds.episodes)
    again = generate_mesh_dataset(EpisodeConfig(episodes_per_scene=8, seed=3), root, progress=False)
    assert [e.start_position for e in again.episodes] == [e.start_position for e in ds.episodes]
    env = ObjectNavEnv(EnvConfig(scenes_dir=str(root)), dataset=ds)
    results = run_oracle(env, progress=False)
    assert np.mean([r["success"] for r in results]) >= 0.95


def test_bad_scene_files_get_errors_that_name_them(exported, tmp_path):
    scene, root, glb = exported
    with pytest.raises(FileNotFoundError, match="nothere.glb"):
        MeshScene.load(tmp_path / "nothere.glb")
    (tmp_path / "broken.glb").write_bytes(b"glTF" + b"\0" * 40)
    with pytest.raises(GltfError, match="broken.glb"):
        MeshScene.load(tmp_path / "broken.glb")
    folder = tmp_path / "wrongcolours"
    shutil.copytree(glb.parent, folder)
    lines = (folder / "apt.semantic.txt").read_text().splitlines()
    (folder / "apt.semantic.txt").write_text("\n".join([lines[0]] + [f'{i},{i:06X},"wall",0' for i in range(1, 9)]))
    with pytest.raises(ValueError, match=r"apt.semantic.glb: none of its \d+ vertex colours"):
        MeshScene.load(folder / "apt.glb")
    with pytest.raises(FileNotFoundError, match="other.basis.glb: its Basis Universal textures"):
        MeshScene.load(tmp_path / "other.basis.glb")
    (tmp_path / "bad.semantic.txt").write_text('HM3D Semantic Annotations\n1,FF0000,"chair",0\n2,00FF00\n')
    with pytest.raises(ValueError, match="bad.semantic.txt, line 3: expected id,HEX"):
        read_semantic_txt(tmp_path / "bad.semantic.txt")
    (tmp_path / "bare.semantic.txt").write_text('1,FF0000,"chair",0\n2,00FF00,"bed",1\n')  # no title line
    assert read_semantic_txt(tmp_path / "bare.semantic.txt") == {0xFF0000: (1, "chair", 0), 0x00FF00: (2, "bed", 1)}
    (tmp_path / "mapping.tsv").write_text("raw_name\tcategory\nsofa\tsofa\nbed\tbunk_bed\n")
    with pytest.raises(ValueError, match="mapping.tsv, line 3: unknown category 'bunk_bed'"):
        read_category_mapping(tmp_path / "mapping.tsv")
    wall = TriangleMesh(np.array([[0, 0, 0], [2, 0, 0], [2, 0, 2], [0, 0, 2]], np.float32),  # Z up: a wall
                        np.array([[0, 1, 2], [0, 2, 3]], np.int32), None, None, np.zeros(2, np.int32),
                        (MeshMaterial(),))
    write_glb(tmp_path / "wall.glb", wall)
    with pytest.raises(ValueError, match="wall.glb: no navigable floor"):
        MeshScene.load(tmp_path / "wall.glb")
    (tmp_path / "wall.stage_config.json").write_text(json.dumps({"up": [0, 0, 1], "front": [0, 1, 1]}))
    with pytest.raises(ValueError, match="not perpendicular"):
        MeshScene.load(tmp_path / "wall.glb")


def test_an_episode_starting_off_the_mesh_grid_is_an_error(exported):
    scene, root, glb = exported
    ds = generate_mesh_dataset(EpisodeConfig(episodes_per_scene=1, seed=0), root, progress=False)
    e = ds.episodes[0]
    off = type(e)(e.episode_id, e.scene_id, (-50.0, 0.0, -50.0), e.start_rotation, e.object_category, e.info)
    env = ObjectNavEnv(EnvConfig(scenes_dir=str(root)), dataset=ObjectNavDataset([off], ds.goals_by_category))
    with pytest.raises(ValueError, match=r"start position .* is not on the navigable area of apt/apt.glb"):
        env.reset()
    assert math.isfinite(e.info["geodesic_distance"])


def test_the_floor_plan_picture_of_a_mesh_scene_shows_its_floor_walls_and_goals(exported):
    from beyond.sim.topdown import footprint_raster

    scene, root, glb = exported
    mesh = MeshScene.load(glb)
    labels, origin = footprint_raster(mesh)
    box_labels, _ = footprint_raster(scene)
    assert np.count_nonzero(labels == -1) > 0.5 * np.count_nonzero(box_labels == -1)  # floor
    assert np.count_nonzero(labels == 21) > 0  # walls and clutter: obstacles
    goals = {o.task_id for o in mesh.objects}
    shown = {int(v) for v in np.unique(labels) if 0 <= v < 21}
    assert shown <= goals and len(shown) >= len(goals) - 3  # small ones (a cushion) may lie under others


def test_mesh_scene_episodes_of_hm3ds_six_categories(exported):
    from beyond.sim.categories import HM3D_CATEGORIES

    scene, root, glb = exported
    every = generate_mesh_dataset(EpisodeConfig(episodes_per_scene=12, seed=1), root, progress=False)
    six = generate_mesh_dataset(EpisodeConfig(episodes_per_scene=12, seed=1, category_set="hm3d"), root, progress=False)
    present = {e.object_category for e in every.episodes} | set(scene.goal_categories_present())
    assert six.category_set == "hm3d" and len(six.episodes) == 12
    assert {e.object_category for e in six.episodes} <= set(HM3D_CATEGORIES) & present


def test_without_a_mapping_file_the_shipped_one_names_hm3d_style_objects(exported, tmp_path):
    from beyond.sim.categories import HM3D_CATEGORIES, NO_CATEGORY, task_id
    from beyond.sim.mesh_scene import DEFAULT_MAPPING

    shipped = read_category_mapping(DEFAULT_MAPPING)
    assert set(HM3D_CATEGORIES) <= set(shipped.values())  # every HM3D ObjectNav category has names
    assert shipped["couch"] == "sofa" and shipped["tv"] == "tv_monitor" and shipped["potted plant"] == "plant"
    scene, root, glb = exported
    folder = tmp_path / "scan" / "apt"
    shutil.copytree(glb.parent, folder)  # no category_mapping.tsv here or above
    # the instances renamed as a scan's annotators might write them
    renamed = {"sofa": "Couch", "bed": "Double_Bed", "tv": "TV", "kitchen_sink": "kitchen  sink"}
    lines = (folder / "apt.semantic.txt").read_text().splitlines()
    out = [lines[0]]
    for line in lines[1:]:
        i, colour, name, region = line.split(",", 3)
        raw = name.strip('"')
        out.append(f'{i},{colour},"{renamed.get(raw, raw)}",{region}')
    (folder / "apt.semantic.txt").write_text("\n".join(out) + "\n")
    own, bare = MeshScene.load(glb), MeshScene.load(folder / "apt.glb")
    seen = set()
    for instance, raw in own.instance_names.items():
        if raw in renamed:  # named through the shipped mapping, case, underscores and spaces aside
            assert bare.instance_task_id[instance] == own.instance_task_id[instance] != NO_CATEGORY
            seen.add(raw)
        elif raw == "sideboard":  # a name the shipped mapping does not hold: no goal (the export's says cabinet)
            assert own.instance_task_id[instance] == task_id("cabinet")
            assert bare.instance_task_id[instance] == NO_CATEGORY
    assert {"sofa", "bed"} <= seen
