"""Box scenes as triangle meshes, and as files in HM3D's layout that habitat-sim loads.

``scene_mesh`` turns a ``Scene`` into triangles in the world frame: every box face two
triangles (counter-clockwise seen from outside), each room's floor rectangle, one ceiling
rectangle over the scene's bounds (facing down), in that order: floors, ceiling, then the boxes in
the scene's order, which is the box renderer's priority between coplanar faces. A face's texture
is its material's pattern tile (``beyond.sim.renderer.material_texture``) with texture
coordinates from the world point as the box renderer takes them, and its vertex colour the box
renderer's per-face shading factor; the distance falloff of the box renderer has no place in a
mesh and is left out.

``export_scene`` writes, for a habitat-sim user::

    DIR/<name>/<name>.glb                the textured mesh (Z up, Y front, as HM3D's stages)
    DIR/<name>/<name>.semantic.glb       the same triangles, coloured by instance
    DIR/<name>/<name>.semantic.txt       HM3D's list: id,HEX,"name",region
    DIR/<name>/<name>.stage_config.json  the stage: assets, up and front axes
    DIR/beyond.scene_dataset_config.json (finds every stage in DIR)
    DIR/category_mapping.tsv             raw object names -> ObjectNav categories
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from beyond.sim.categories import NO_CATEGORY, task_id
from beyond.sim.gltf import MeshMaterial, TriangleMesh, write_glb
from beyond.sim.mesh_scene import DEFAULT_FRONT, DEFAULT_UP, file_to_world, rotated
from beyond.sim.renderer import TEX_PER_PERIOD, TEX_SIZE, material_texture
from beyond.sim.scene import Pattern, Scene

# Per-face shading of the box renderer (its _FACE_SHADE): faces of constant x, of constant z, tops,
# bottoms, the ceiling.
FACE_SHADE = {"x": 0.8, "z": 0.9, "top": 1.0, "bottom": 0.7, "ceiling": 0.88}
SEMANTIC_HEADER = "HM3D Semantic Annotations"
MAPPING_HEADER = "raw_name\tcategory"
DATASET_CONFIG = "beyond.scene_dataset_config.json"


def instance_color(instance_id: int) -> tuple[int, int, int]:
    """A distinct RGB colour per instance id (a bijection on 24 bits; id 0 is black)."""
    code = (int(instance_id) * 0x9E3779) & 0xFFFFFF  # odd multiplier: invertible modulo 2^24
    return code >> 16, (code >> 8) & 0xFF, code & 0xFF


class _MeshBuilder:
    """Collects quads with their material, texture coordinates, shading and instance."""

    def __init__(self):
        self.positions, self.uv, self.shade, self.material, self.instance = [], [], [], [], []
        self.materials: list[MeshMaterial] = []
        self._material_index: dict = {}

    def material_of(self, m) -> int:
        key = (tuple(m.color), tuple(m.color2), int(m.pattern))
        if key not in self._material_index:
            if int(m.pattern) == Pattern.PLAIN:
                mat = MeshMaterial(f"plain_{len(self.materials)}", tuple(c / 255.0 for c in m.color) + (1.0,))
            else:
                mat = MeshMaterial(f"pattern{int(m.pattern)}_{len(self.materials)}",
                                   texture=material_texture(m.color, m.color2, int(m.pattern)))
            self._material_index[key] = len(self.materials)
            self.materials.append(mat)
        return self._material_index[key]

    def quad(self, corners: np.ndarray, a_axis: int, b_axis: int, scale: float, shade: float, material: int,
             instance: int) -> None:
        """Two triangles (0, 1, 2), (0, 2, 3) of the four world ``corners`` (counter-clockwise seen
        from the front); texture coordinates (s, t) = (b, a) texels / TEX_SIZE, where a and b are the
        world coordinates the box renderer reads on this face."""
        k = TEX_PER_PERIOD / scale / TEX_SIZE
        self.positions.append(corners)
        self.uv.append(np.stack([corners[:, b_axis] * k, corners[:, a_axis] * k], axis=1))
        self.shade.append(shade)
        self.material.append(material)
        self.instance.append(instance)

    def mesh(self) -> tuple[TriangleMesh, np.ndarray]:
        n = len(self.positions)
        quads = np.arange(4 * n).reshape(n, 4)
        tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1).reshape(-1, 3)
        colors = np.repeat(np.array(self.shade, dtype=np.float32), 4)[:, None] * np.ones((1, 4), np.float32)
        colors[:, 3] = 1.0
        mesh = TriangleMesh(
            positions=np.concatenate(self.positions).astype(np.float32),
            triangles=tris.astype(np.int32), texcoords=np.concatenate(self.uv).astype(np.float32),
            colors=colors, triangle_material=np.repeat(np.array(self.material, dtype=np.int32), 2),
            materials=tuple(self.materials))
        return mesh, np.repeat(np.array(self.instance, dtype=np.int32), 2)


def _box_faces(builder: _MeshBuilder, lo, hi, material, scale: float, instance: int) -> None:
    for axis in range(3):
        b, c = (axis + 1) % 3, (axis + 2) % 3  # e_b x e_c = e_axis
        for side in (1, -1):
            corner = []
            for ub, uc in ((0, 0), (1, 0), (1, 1), (0, 1)):
                p = [0.0, 0.0, 0.0]
                p[axis] = hi[axis] if side > 0 else lo[axis]
                p[b] = hi[b] if ub else lo[b]
                p[c] = hi[c] if uc else lo[c]
                corner.append(p)
            corners = np.array(corner if side > 0 else corner[::-1])
            if axis == 1:
                shade, a_axis, b_axis = FACE_SHADE["top" if side > 0 else "bottom"], 0, 2
            elif axis == 0:
                shade, a_axis, b_axis = FACE_SHADE["x"], 2, 1
            else:
                shade, a_axis, b_axis = FACE_SHADE["z"], 0, 1
            builder.quad(corners, a_axis, b_axis, scale, shade, material, instance)


def scene_mesh(scene: Scene) -> tuple[TriangleMesh, np.ndarray]:
    """The scene's triangles in the world frame and the instance id of each (module docstring)."""
    builder = _MeshBuilder()
    for room in scene.rooms:
        x0, z0, x1, z1 = room.rect
        corners = np.array([[x0, 0.0, z0], [x0, 0.0, z1], [x1, 0.0, z1], [x1, 0.0, z0]])  # facing +y
        builder.quad(corners, 0, 2, room.floor_material.scale, FACE_SHADE["top"],
                     builder.material_of(room.floor_material), room.floor_instance_id)
    x0, z0, x1, z1 = scene.bounds
    h = scene.wall_height
    corners = np.array([[x0, h, z0], [x1, h, z0], [x1, h, z1], [x0, h, z1]])  # facing -y
    builder.quad(corners, 0, 2, scene.ceiling_material.scale, FACE_SHADE["ceiling"],
                 builder.material_of(scene.ceiling_material), scene.ceiling_instance_id)
    for obj in scene.objects:
        for box in obj.boxes:
            _box_faces(builder, box.min, box.max, builder.material_of(box.material), box.material.scale,
                       obj.instance_id)
    return builder.mesh()


def _to_file_frame(mesh: TriangleMesh) -> TriangleMesh:
    """World coordinates into the frame of a bare HM3D stage (Z up, Y front), which the loader reads back."""
    return rotated(mesh, file_to_world(DEFAULT_UP, DEFAULT_FRONT).T)


def semantic_mesh(mesh: TriangleMesh, triangle_instance: np.ndarray, textured: bool = False) -> TriangleMesh:
    """``mesh``'s triangles (each with its own three vertices) coloured by instance
    (``instance_color``): by vertex colour, or with ``textured`` by a palette texture (one texel
    per instance, every corner of a triangle at its instance's texel centre), as HM3D v0.2 paints
    its ``.semantic.glb``."""
    tris = mesh.triangles
    positions = mesh.positions[tris].reshape(-1, 3)
    top = int(triangle_instance.max()) + 1
    rgb = np.array([instance_color(i) for i in range(top)], dtype=np.uint8)
    flat = np.arange(3 * len(tris), dtype=np.int32).reshape(-1, 3)
    material = np.zeros(len(tris), dtype=np.int32)
    if textured:
        uv = np.stack([(np.repeat(triangle_instance, 3) + 0.5) / top, np.full(3 * len(tris), 0.5)], 1)
        return TriangleMesh(positions, flat, uv.astype(np.float32), None, material,
                            (MeshMaterial("semantic", texture=rgb[None, :, :]),))
    colors = np.concatenate([np.repeat(rgb[triangle_instance] / 255.0, 3, axis=0), np.ones((3 * len(tris), 1))], 1)
    return TriangleMesh(positions, flat, None, colors.astype(np.float32), material, (MeshMaterial("semantic"),))


def semantic_lines(scene: Scene) -> list[str]:
    """HM3D's ``.semantic.txt``: a header, then ``id,HEX,"name",region`` per instance."""
    rows = [(scene.ceiling_instance_id, "ceiling", -1)]
    rows += [(r.floor_instance_id, "floor", r.room_id) for r in scene.rooms]
    rows += [(o.instance_id, o.name, o.room_id) for o in scene.objects]
    lines = [SEMANTIC_HEADER]
    for instance, name, region in sorted(rows):
        r, g, b = instance_color(instance)
        lines.append(f'{instance},{r:02X}{g:02X}{b:02X},"{name}",{region}')
    return lines


def category_mapping(scenes) -> dict[str, str]:
    """Raw object name -> ObjectNav category ('' for names of no goal category), over ``scenes``."""
    out: dict[str, str] = {"floor": "", "ceiling": ""}
    for scene in scenes:
        for o in scene.objects:
            category = o.category if task_id(o.category) != NO_CATEGORY else ""
            if out.setdefault(o.name, category) != category:
                raise ValueError(f"object name {o.name!r} has two categories: {out[o.name]!r} and {category!r}")
    return out


def write_category_mapping(path: str | Path, mapping: dict[str, str]) -> None:
    lines = [MAPPING_HEADER] + [f"{name}\t{category}" for name, category in sorted(mapping.items())]
    Path(path).write_text("\n".join(lines) + "\n")


def mesh_twin(dataset, out_dir: str | Path):
    """Every procedural apartment of ``dataset`` (an ``ObjectNavDataset``) exported under
    ``out_dir``, and the same episodes and goals with their scene ids pointing at the exported
    files (``<name>/<name>.glb``, for ``env.scenes_dir=out_dir``): an agent evaluated on both
    compares the mesh path with the box path (``beyond compare --twins``)."""
    from dataclasses import replace

    from beyond.sim.apartment import generate_apartment
    from beyond.sim.dataset import ObjectNavDataset, goals_key, scene_basename, scene_preset, scene_seed
    from beyond.sim.splits import split_of_seed

    ids = {}
    for scene_id in dataset.scene_ids():
        seed = scene_seed(scene_id)
        name = scene_basename(scene_id)
        export_scene(generate_apartment(seed, split_of_seed(seed) or "", preset=scene_preset(scene_id)), out_dir, name)
        ids[scene_id] = f"{name}/{name}.glb"
    episodes = [replace(e, scene_id=ids[e.scene_id]) for e in dataset.episodes]
    goals = {goals_key(t.scene_id, t.object_category): dataset.goals_by_category[e.goals_key]
             for e, t in zip(dataset.episodes, episodes)}
    return ObjectNavDataset(episodes, goals)


def export_scene(scene: Scene, out_dir: str | Path, name: str | None = None, semantic_textures: bool = False) -> Path:
    """Writes ``scene`` in HM3D's layout under ``out_dir`` (module docstring); returns the ``.glb``.
    ``semantic_textures``: the semantic mesh painted by a texture rather than by vertex colours."""
    out_dir = Path(out_dir)
    name = name or scene.scene_id.replace("/", "_")
    folder = out_dir / name
    folder.mkdir(parents=True, exist_ok=True)
    mesh, instance = scene_mesh(scene)
    glb = folder / f"{name}.glb"
    write_glb(glb, _to_file_frame(mesh))
    write_glb(folder / f"{name}.semantic.glb", _to_file_frame(semantic_mesh(mesh, instance, semantic_textures)))
    (folder / f"{name}.semantic.txt").write_text("\n".join(semantic_lines(scene)) + "\n")
    frame = {"up": list(DEFAULT_UP), "front": list(DEFAULT_FRONT), "origin": [0, 0, 0]}
    stage = {"render_asset": glb.name, "collision_asset": glb.name, "semantic_asset": f"{name}.semantic.glb",
             "semantic_descriptor_filename": f"{name}.semantic.txt", "has_semantic_textures": semantic_textures,
             "requires_lighting": False, **frame, "semantic_up": frame["up"], "semantic_front": frame["front"]}
    (folder / f"{name}.stage_config.json").write_text(json.dumps(stage, indent=2) + "\n")
    dataset = {"stages": {"default_attributes": frame, "paths": {".json": ["*/*.stage_config.json"]}}}
    (out_dir / DATASET_CONFIG).write_text(json.dumps(dataset, indent=2) + "\n")
    mapping_path = out_dir / "category_mapping.tsv"
    mapping = category_mapping([scene])
    if mapping_path.is_file():  # several scenes exported to one folder share one mapping
        for line in mapping_path.read_text().splitlines()[1:]:
            raw, _, category = line.partition("\t")
            if mapping.setdefault(raw, category) != category:
                raise ValueError(f"{mapping_path}: {raw!r} maps to {category!r}, this scene says {mapping[raw]!r}")
    write_category_mapping(mapping_path, mapping)
    return glb
