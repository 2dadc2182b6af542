"""glTF 2.0 binary files: round trips, node transforms, primitive modes and bad files."""

import json
import struct

import numpy as np
import pytest

from beyond.sim.gltf import CHUNK_BIN, CHUNK_JSON, GLB_MAGIC, MIRRORED_REPEAT, GltfError, MeshMaterial, TriangleMesh, \
    read_glb, write_glb


def _glb(doc: dict, binary: bytes = b"") -> bytes:
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    out = struct.pack("<II", len(text), CHUNK_JSON) + text
    if binary:
        out += struct.pack("<II", len(binary), CHUNK_BIN) + binary
    return struct.pack("<III", GLB_MAGIC, 2, 12 + len(out)) + out


def _triangle_doc(nodes, mode=4, count=3, extra=None):
    """A document with one mesh of ``count`` float32 positions (the binary chunk) used by ``nodes``."""
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": nodes,
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "mode": mode}]}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": count, "type": "VEC3"}],
           "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 12 * count}],
           "buffers": [{"byteLength": 12 * count}]}
    doc.update(extra or {})
    return doc


def test_round_trip_keeps_geometry_attributes_and_materials(tmp_path):
    rng = np.random.default_rng(0)
    texture = rng.integers(0, 256, (8, 4, 3), dtype=np.uint8)
    mesh = TriangleMesh(
        positions=rng.normal(size=(6, 3)).astype(np.float32),
        triangles=np.array([[0, 1, 2], [3, 4, 5], [0, 2, 4]], dtype=np.int32),
        texcoords=rng.uniform(-2, 2, (6, 2)).astype(np.float32),
        colors=rng.uniform(0, 1, (6, 4)).astype(np.float32),
        triangle_material=np.array([0, 1, 0], dtype=np.int32),
        materials=(MeshMaterial("plain", (0.2, 0.4, 0.6, 1.0), double_sided=True),
                   MeshMaterial("textured", texture=texture, wrap_s=MIRRORED_REPEAT, wrap_t=MIRRORED_REPEAT)))
    write_glb(tmp_path / "m.glb", mesh)
    back = read_glb(tmp_path / "m.glb")
    assert back.num_triangles == 3
    # one primitive per material: compare triangle by triangle through their corner positions
    got = {tuple(np.round(back.positions[t], 5).ravel()): m for t, m in zip(back.triangles, back.triangle_material)}
    want = {tuple(np.round(mesh.positions[t], 5).ravel()): m for t, m in zip(mesh.triangles, mesh.triangle_material)}
    assert got.keys() == want.keys()
    by_name = {m.name: m for m in back.materials}
    assert by_name["plain"].double_sided and by_name["plain"].base_color == pytest.approx((0.2, 0.4, 0.6, 1.0))
    assert np.array_equal(by_name["textured"].texture, texture) and by_name["textured"].wrap_s == MIRRORED_REPEAT
    for key, m in got.items():
        assert back.materials[m].name == mesh.materials[want[key]].name
    # texture coordinates and colours travel with their vertices
    for v in range(6):
        w = int(np.argmin(np.abs(back.positions - mesh.positions[v]).sum(axis=1)))
        assert np.allclose(back.texcoords[w], mesh.texcoords[v]) and np.allclose(back.colors[w], mesh.colors[v])


def test_node_transforms_compose_and_mirroring_keeps_front_faces(tmp_path):
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype="<f4")
    # parent: translation (10, 0, 0) and a quarter turn about +z; child: a matrix scaling x by -1
    s = np.sqrt(0.5)
    nodes = [{"children": [1], "translation": [10, 0, 0], "rotation": [0, 0, s, s]},
             {"mesh": 0, "matrix": [-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}]
    (tmp_path / "t.glb").write_bytes(_glb(_triangle_doc(nodes), tri.tobytes()))
    mesh = read_glb(tmp_path / "t.glb")
    p = mesh.positions[mesh.triangles[0]]
    # the child's mirror sends (1, 0, 0) to (-1, 0, 0); the quarter turn to (0, -1, 0); then + (10, 0, 0)
    assert {tuple(np.round(q, 5)) for q in p} == {(10.0, 0.0, 0.0), (10.0, -1.0, 0.0), (9.0, 0.0, 0.0)}
    n = np.cross(p[1] - p[0], p[2] - p[0])
    assert n[2] > 0  # the triangle faced +z before; rotation and mirror with its winding flipped keep it so


def test_strips_and_fans_become_triangles(tmp_path):
    quad = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype="<f4")
    (tmp_path / "s.glb").write_bytes(_glb(_triangle_doc([{"mesh": 0}], mode=5, count=4), quad.tobytes()))
    strip = read_glb(tmp_path / "s.glb")
    assert strip.num_triangles == 2
    for t in strip.triangles:  # every strip triangle keeps the first one's (counter-clockwise) winding
        p = strip.positions[t]
        assert np.cross(p[1] - p[0], p[2] - p[0])[2] > 0
    fan = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype="<f4")
    (tmp_path / "f.glb").write_bytes(_glb(_triangle_doc([{"mesh": 0}], mode=6, count=4), fan.tobytes()))
    assert read_glb(tmp_path / "f.glb").triangles.tolist() == [[0, 1, 2], [0, 2, 3]]


def test_lines_are_left_out_with_a_warning(tmp_path):
    tri = np.zeros((3, 3), dtype="<f4")
    doc = _triangle_doc([{"mesh": 0}])
    doc["meshes"][0]["primitives"].append({"attributes": {"POSITION": 0}, "mode": 1})
    (tmp_path / "l.glb").write_bytes(_glb(doc, tri.tobytes()))
    with pytest.warns(UserWarning, match="not triangles"):
        assert read_glb(tmp_path / "l.glb").num_triangles == 1


def test_bad_files_get_errors_that_name_them(tmp_path):
    with pytest.raises(GltfError, match="missing.glb"):
        read_glb(tmp_path / "missing.glb")
    (tmp_path / "text.glb").write_bytes(b"not a glb file at all, just text")
    with pytest.raises(GltfError, match="text.glb.*magic"):
        read_glb(tmp_path / "text.glb")
    tri = np.zeros((3, 3), dtype="<f4").tobytes()
    good = _glb(_triangle_doc([{"mesh": 0}]), tri)
    (tmp_path / "cut.glb").write_bytes(good[: len(good) - 8])
    with pytest.raises(GltfError, match="cut.glb.*truncated"):
        read_glb(tmp_path / "cut.glb")
    draco = _triangle_doc([{"mesh": 0}], extra={"extensionsRequired": ["KHR_draco_mesh_compression"]})
    (tmp_path / "draco.glb").write_bytes(_glb(draco, tri))
    with pytest.raises(GltfError, match="draco.glb.*KHR_draco_mesh_compression"):
        read_glb(tmp_path / "draco.glb")
    empty = _triangle_doc([{"children": []}])
    (tmp_path / "empty.glb").write_bytes(_glb(empty, tri))
    with pytest.raises(GltfError, match="empty.glb: no triangles"):
        read_glb(tmp_path / "empty.glb")
    past = _triangle_doc([{"mesh": 0}], count=30)
    (tmp_path / "short.glb").write_bytes(_glb(past, tri))
    with pytest.raises(GltfError, match="short.glb"):
        read_glb(tmp_path / "short.glb")
