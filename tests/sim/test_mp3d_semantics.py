"""MP3D's semantics (``_semantic.ply`` + ``.house``), written here from an exported apartment in
the layout of Habitat's MP3D release, read back against the apartment's own ids and categories."""

import shutil
import struct

import numpy as np
import pytest

from beyond.sim.apartment import generate_apartment
from beyond.sim.assets import load_assets
from beyond.sim.categories import NO_CATEGORY
from beyond.sim.gltf import read_glb
from beyond.sim.mesh_export import export_scene
from beyond.sim.mesh_scene import MeshScene, read_category_mapping, read_semantic_txt
from beyond.sim.mp3d_semantics import read_house, read_semantic_ply

SEED = 1000012


def write_semantic_ply(path, positions, triangles, object_id, colours=True):
    """A PLY as habitat-sim's datatool writes MP3D's: float x y z, uchar rgb; list uchar int, int object_id."""
    header = ["ply", "format binary_little_endian 1.0", "comment made by a test", f"element vertex {len(positions)}",
              "property float x", "property float y", "property float z"]
    if colours:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header += [f"element face {len(triangles)}", "property list uchar int vertex_indices", "property int object_id",
               "end_header"]
    body = bytearray()
    for p in positions:
        body += struct.pack("<3f", *p) + (bytes([200, 100, 50]) if colours else b"")
    for t, o in zip(triangles, object_id):
        body += struct.pack("<B3ii", 3, *t, o)
    path.write_bytes(("\n".join(header) + "\n").encode() + bytes(body))


def write_house(path, objects):
    """``objects``: {object index: (raw name, mpcat40 name, region)}: C lines per raw name, O lines per object."""
    names = sorted({(raw, mp) for raw, mp, _ in objects.values()})
    index = {n: i for i, n in enumerate(names)}
    lines = ["ASCII 1.1", "H test_house  0 0 0 0 0 0 0 0 0 0  0 0 0 0 0  0 0 0 1 1 1  0 0 0 0 0"]
    for (raw, mp), i in index.items():
        lines.append(f"C {i} {i + 100} {raw.replace(' ', '#')} {i + 1} {mp}  0 0 0 0 0")
    for k, (raw, mp, region) in sorted(objects.items()):
        lines.append(f"O {k} {region} {index[(raw, mp)]}  0 0 0  1 0 0  0 1 0  0.5 0.5 0.5  0 0 0 0 0 0 0 0")
    lines.append("E 0 0 7 1.5  0 0 0  0 0 0 1 1 1  0 0 0 0 0")
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def mp3d_layout(tmp_path_factory):
    """The apartment exported twice: in HM3D's layout, and as Habitat's MP3D release lays a scene out
    (the same stage .glb; a _semantic.ply with object ids = instance - 1; a .house naming them)."""
    root = tmp_path_factory.mktemp("scenes")
    scene = generate_apartment(SEED, "val")
    glb = export_scene(scene, root / "hm3d", "apt")
    mapping = read_category_mapping(root / "hm3d" / "category_mapping.tsv")
    colours = read_semantic_txt(glb.with_name("apt.semantic.txt"))
    semantic = read_glb(glb.with_name("apt.semantic.glb"))  # file axes (Z up), vertex colours = instances
    rgb = np.rint(semantic.colors[semantic.triangles[:, 0], :3] * 255).astype(np.int64)
    keys = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
    instance = np.array([colours[int(k)][0] if int(k) in colours else 0 for k in keys])
    folder = root / "mp3d" / "apt"
    folder.mkdir(parents=True)
    shutil.copy(glb, folder / "apt.glb")
    write_semantic_ply(folder / "apt_semantic.ply", semantic.positions, semantic.triangles, instance - 1)
    # mpcat40 names: the goal category where the apartment's mapping has one, else a non-goal class
    write_house(folder / "apt.house", {i - 1: (name, mapping.get(name) or "misc", region)
                                       for i, name, region in colours.values()})
    return scene, glb, folder / "apt.glb"


def test_the_semantic_ply_and_house_are_read_as_written(mp3d_layout, tmp_path):
    scene, hm3d_glb, mp3d_glb = mp3d_layout
    ply = read_semantic_ply(mp3d_glb.with_name("apt_semantic.ply"))
    semantic = read_glb(hm3d_glb.with_name("apt.semantic.glb"))
    assert np.array_equal(ply.positions, semantic.positions) and np.array_equal(ply.triangles, semantic.triangles)
    assert ply.colors is not None and np.allclose(ply.colors[0], [200 / 255, 100 / 255, 50 / 255])
    house = read_house(mp3d_glb.with_name("apt.house"))
    sofas = [o for o in house.values() if o.raw_name == "sofa"]
    assert sofas and all(o.category == "sofa" and o.mpcat40 == "sofa" for o in sofas)
    walls = [o for o in house.values() if o.raw_name == "wall"]
    assert walls and all(o.category == "" for o in walls)  # "misc" is no goal category
    # no colours, and a raw name with a space (written with '#', as the .house files do)
    write_semantic_ply(tmp_path / "bare_semantic.ply", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)], [-1],
                       colours=False)
    bare = read_semantic_ply(tmp_path / "bare_semantic.ply")
    assert bare.colors is None and bare.object_id.tolist() == [-1]
    write_house(tmp_path / "x.house", {0: ("kitchen cabinet", "cabinet", 2)})
    assert read_house(tmp_path / "x.house")[0].raw_name == "kitchen cabinet"


def test_an_mp3d_scene_renders_the_ids_and_categories_of_the_apartment(mp3d_layout):
    scene, hm3d_glb, mp3d_glb = mp3d_layout
    hm3d, mp3d = MeshScene.load(hm3d_glb), MeshScene.load(mp3d_glb)
    assert mp3d.semantic is None  # the same triangles as the stage: one pass carries the ids
    for instance, name in hm3d.instance_names.items():
        if instance:
            assert mp3d.instance_names[instance] == name
            assert mp3d.instance_task_id[instance] == hm3d.instance_task_id[instance]
    assert (mp3d.instance_task_id != NO_CATEGORY).sum() == (hm3d.instance_task_id != NO_CATEGORY).sum() > 5
    assert [(o.instance_id, o.category) for o in mp3d.objects] == [(o.instance_id, o.category) for o in hm3d.objects]
    a = load_assets("hm3d/apt/apt.glb", str(hm3d_glb.parents[2]))
    b = load_assets("mp3d/apt/apt.glb", str(hm3d_glb.parents[2]))
    x, z = a.navgrid.sample_navigable(np.random.default_rng(0))
    fa, fb = a.renderer(96, 72, 79.0).render((x, 0.88, z), 0.7), b.renderer(96, 72, 79.0).render((x, 0.88, z), 0.7)
    assert np.array_equal(fa.instance, fb.instance) and np.array_equal(fa.depth, fb.depth)


def test_bad_mp3d_semantics_get_errors_that_name_the_file(mp3d_layout, tmp_path):
    scene, hm3d_glb, mp3d_glb = mp3d_layout
    folder = tmp_path / "apt"
    shutil.copytree(mp3d_glb.parent, folder)
    (folder / "apt.house").unlink()
    with pytest.raises(FileNotFoundError, match="apt_semantic.ply has no apt.house beside it"):
        MeshScene.load(folder / "apt.glb")
    write_house(folder / "apt.house", {0: ("wall", "wall", 0)})
    with pytest.raises(ValueError, match=r"apt_semantic.ply: faces name objects \[1, 2"):
        MeshScene.load(folder / "apt.glb")
    (tmp_path / "ascii_semantic.ply").write_text("ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    with pytest.raises(ValueError, match="ascii_semantic.ply: PLY format 'ascii 1.0' is not read here"):
        read_semantic_ply(tmp_path / "ascii_semantic.ply")
    data = (folder / "apt_semantic.ply").read_bytes()
    (tmp_path / "short_semantic.ply").write_bytes(data[:-10])
    with pytest.raises(ValueError, match="short_semantic.ply: the file ends inside its 'face' element"):
        read_semantic_ply(tmp_path / "short_semantic.ply")
    (tmp_path / "quad_semantic.ply").write_bytes(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
        b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nproperty int object_id\n"
        b"end_header\n" + struct.pack("<12f", *range(12)) + struct.pack("<B4ii", 4, 0, 1, 2, 3, 0))
    with pytest.raises(ValueError, match="quad_semantic.ply"):
        read_semantic_ply(tmp_path / "quad_semantic.ply")
    (tmp_path / "bad.house").write_text("C 0 1\nO 0 0 0 0 0 0\n")
    with pytest.raises(ValueError, match="bad.house, line 1: malformed C line"):
        read_house(tmp_path / "bad.house")
    (tmp_path / "orphan.house").write_text("O 3 0 7  0 0 0  1 0 0  0 1 0  1 1 1  0 0 0 0 0 0 0 0\n")
    with pytest.raises(ValueError, match="orphan.house, line 1: object 3 has category 7, which no C line names"):
        read_house(tmp_path / "orphan.house")


def test_a_semantic_ply_other_than_the_stage_is_drawn_as_its_own_pass(mp3d_layout, tmp_path):
    from beyond.sim.assets import build_assets
    from beyond.sim.gltf import TriangleMesh, write_glb

    scene, hm3d_glb, mp3d_glb = mp3d_layout
    folder = tmp_path / "scans" / "apt"
    shutil.copytree(mp3d_glb.parent, folder)
    m = read_glb(folder / "apt.glb")  # the stage loses two triangles: the semantic mesh no longer matches it
    write_glb(folder / "apt.glb", TriangleMesh(m.positions, m.triangles[:-2], m.texcoords, m.colors,
                                               m.triangle_material[:-2], m.materials))
    assert MeshScene.load(folder / "apt.glb").semantic is not None
    assets = load_assets("apt/apt.glb", str(tmp_path / "scans"))
    truth = build_assets(scene)
    ok = total = 0
    for seed in range(3):
        x, z = truth.navgrid.sample_navigable(np.random.default_rng(seed))
        a = assets.renderer(64, 48, 79.0).render((x, 0.88, z), seed + 0.3)
        b = truth.renderer(64, 48, 79.0).render((x, 0.88, z), seed + 0.3)
        ok, total = ok + int(np.count_nonzero(a.instance == b.instance)), total + a.instance.size
    assert ok / total >= 0.99
