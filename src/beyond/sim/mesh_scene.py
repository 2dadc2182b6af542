"""Mesh scenes in HM3D's layout: a textured ``.glb``, its semantics, and a category mapping.

For a scene file ``DIR/<name>.glb`` the loader reads, when present beside it:

* ``<name>.stage_config.json``: the stage's ``up`` and ``front`` axes (habitat-sim's stage
  attributes). Without one the file is taken as habitat-sim takes a bare ``.glb`` stage of HM3D or
  MP3D: Z up, Y front. World coordinates are Habitat's: y up, -z front.
* ``<name>.semantic.glb`` with ``<name>.semantic.txt`` (``id,HEX,"name",region`` per line, after
  a header line): a mesh whose vertex colours, or else whose textures (HM3D v0.2's semantic
  textures), are instance colours. With vertex colours each triangle takes the instance of its
  first corner's colour; with textures each pixel takes its texel's. Colours that the list does
  not name are instance 0 (unannotated); a file of which no colour is named is an error.
* a ``category_mapping.tsv`` in the scene's folder or up to three folders above it: raw object
  names to ObjectNav categories, as ``raw_name<TAB>category`` lines after a header line, or
  Matterport's own ``category_mapping.tsv`` (its ``raw_category`` and ``mpcat40`` columns). Names
  that map to nothing (or are not listed) are not goals. Without one, the shipped
  ``beyond/sim/mappings/category_mapping.tsv`` (``DEFAULT_MAPPING``: common raw names of HM3D's and
  MP3D's annotations for the 21 categories, HM3D's six among them). A name is looked up as written,
  then lower-cased with its spaces collapsed.

* or, without a ``.semantic.glb``, MP3D's ``<name>_semantic.ply`` with ``<name>.house``
  (``beyond.sim.mp3d_semantics``): instance ids are the house's object indices + 1, categories its
  mpcat40 names.

Textured ``.basis.glb`` files (Basis Universal textures) cannot be decoded here: a scene id naming
one is read from the plain ``.glb`` beside it, which HM3D ships with the same geometry.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from beyond.sim.categories import CATEGORY_NAMES, NO_CATEGORY, task_id
from beyond.sim.gltf import GltfError, MeshMaterial, TriangleMesh, read_glb
from beyond.sim.mesh_navigation import floor_levels, mesh_floor_plan
from beyond.sim.mp3d_semantics import read_house, read_semantic_ply
from beyond.sim.navigation import FloorPlan
from beyond.sim.rasterizer import RenderMesh
from beyond.sim.scene import Box, Material, SceneObject

DEFAULT_UP, DEFAULT_FRONT = (0.0, 0.0, 1.0), (0.0, 1.0, 0.0)
MAPPING_FILE = "category_mapping.tsv"
DEFAULT_MAPPING = Path(__file__).parent / "mappings" / MAPPING_FILE  # used where a scene has none
_GREY = Material((128, 128, 128), (128, 128, 128))


def file_to_world(up, front) -> np.ndarray:
    """The rotation R with world = R @ file for a file whose ``up`` axis is Habitat's +y and whose
    ``front`` axis is Habitat's -z."""
    u, f = np.asarray(up, dtype=np.float64), np.asarray(front, dtype=np.float64)
    if u.shape != (3,) or f.shape != (3,) or not (np.linalg.norm(u) > 0 and np.linalg.norm(f) > 0):
        raise ValueError(f"up and front must be non-zero 3-vectors, got {up} and {front}")
    u, f = u / np.linalg.norm(u), f / np.linalg.norm(f)
    if abs(float(u @ f)) > 1e-6:
        raise ValueError(f"up {up} and front {front} are not perpendicular")
    right = np.cross(f, u)
    return np.stack([right, u, -f])


def stage_frame(glb: Path) -> tuple[tuple, tuple]:
    """(up, front) of the stage ``glb`` from its ``.stage_config.json``, or habitat-sim's default."""
    config = glb.with_name(_stem(glb) + ".stage_config.json")
    if not config.is_file():
        return DEFAULT_UP, DEFAULT_FRONT
    try:
        d = json.loads(config.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{config}: not valid JSON ({e})") from None
    return tuple(d.get("up", DEFAULT_UP)), tuple(d.get("front", DEFAULT_FRONT))


def _stem(glb: Path) -> str:
    name = glb.name
    for suffix in (".basis.glb", ".glb"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return glb.stem


def read_semantic_txt(path: Path) -> dict[int, tuple[int, str, int]]:
    """24-bit colour -> (instance id, raw name, region) from an HM3D ``.semantic.txt``."""
    out: dict[int, tuple[int, str, int]] = {}
    lines = path.read_text().splitlines()
    first = next(csv.reader(lines[:1]), [])
    start = 0 if len(first) == 4 and first[0].strip().isdigit() else 1  # HM3D's files open with a title line
    for number, row in enumerate(csv.reader(lines[start:]), start=start + 1):
        if not row:
            continue
        try:
            instance, colour, name, region = int(row[0]), int(row[1], 16), row[2], int(row[3])
        except (ValueError, IndexError):
            raise ValueError(f"{path}, line {number}: expected id,HEX,\"name\",region, got {lines[number - 1]!r}") from None
        if instance <= 0:
            raise ValueError(f"{path}, line {number}: instance ids must be positive (0 is 'nothing'), got {instance}")
        if colour in out:
            raise ValueError(f"{path}, line {number}: colour {row[1]} is already instance {out[colour][0]}")
        out[colour] = (instance, name, region)
    if not out:
        raise ValueError(f"{path}: no instances listed")
    return out


def read_category_mapping(path: Path) -> dict[str, str]:
    """Raw name -> task category ('' for none) from ``path`` (module docstring for the formats)."""
    lines = path.read_text().splitlines()
    if not lines:
        raise ValueError(f"{path}: empty category mapping")
    header = lines[0].split("\t")
    if "raw_category" in header and "mpcat40" in header:  # Matterport's file
        raw_col, cat_col = header.index("raw_category"), header.index("mpcat40")
    else:
        raw_col, cat_col = 0, 1
    out = {}
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cols = line.split("\t")
        if len(cols) <= max(raw_col, cat_col):
            if raw_col == 0 and len(cols) == 1:
                out[cols[0]] = ""
                continue
            raise ValueError(f"{path}, line {number}: expected {max(raw_col, cat_col) + 1} tab-separated columns")
        raw, category = cols[raw_col], cols[cat_col].strip()
        if category and task_id(category) == NO_CATEGORY:
            if raw_col == 0:  # our own file names only task categories: anything else is a mistake
                raise ValueError(f"{path}, line {number}: unknown category {category!r} for {raw!r} "
                                 f"(known: {', '.join(CATEGORY_NAMES)})")
            category = ""  # Matterport's file maps to all 40 mpcat40 classes; the rest are not goals
        out[raw] = category
    return out


def normalised_name(name: str) -> str:
    """A raw object name lower-cased, its runs of white space and underscores one space."""
    return " ".join(name.replace("_", " ").lower().split())


def find_category_mapping(glb: Path, levels: int = 3) -> Path | None:
    for folder in [glb.parent, *list(glb.parents)[1:levels + 1]]:
        if (folder / MAPPING_FILE).is_file():
            return folder / MAPPING_FILE
    return None


def _read(path: Path) -> TriangleMesh:
    if not path.is_file():
        raise FileNotFoundError(f"scene file {path} does not exist")
    return read_glb(path)


def rotated(mesh: TriangleMesh, rotation: np.ndarray) -> TriangleMesh:
    """``mesh`` with its positions turned by the proper rotation ``rotation`` (p -> R p)."""
    if np.linalg.det(rotation) < 0:
        raise ValueError("up and front give a mirrored frame")
    positions = (mesh.positions.astype(np.float64) @ rotation.T).astype(np.float32)
    return TriangleMesh(positions, mesh.triangles, mesh.texcoords, mesh.colors, mesh.triangle_material, mesh.materials)


def _ids_of(rgb: np.ndarray, colours: dict) -> tuple[np.ndarray, np.ndarray]:
    """Instance ids of (..., 3) uint8-valued colours (0 where unlisted) and which were listed."""
    rgb = np.asarray(rgb, dtype=np.int64)
    code = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
    keys = np.array(sorted(colours), dtype=np.int64)
    ids = np.array([colours[k][0] for k in keys], dtype=np.int32)
    pos = np.clip(np.searchsorted(keys, code), 0, len(keys) - 1)
    known = keys[pos] == code
    return np.where(known, ids[pos], 0).astype(np.int32), known


def _triangle_instances(path: Path, mesh: TriangleMesh, colours: dict) -> tuple[np.ndarray, dict | None]:
    """Each triangle's instance id, and for a mesh painted by texture the ids of its textures'
    texels (material index -> (H, W) ids; a triangle's own id is then its centroid's texel's)."""
    if mesh.colors is not None:
        rgb = np.rint(mesh.colors[mesh.triangles[:, 0], :3] * 255)
        ids, known = _ids_of(rgb, colours)
        if not known.any():
            raise ValueError(f"{path}: none of its {len(np.unique(rgb, axis=0))} vertex colours is an instance of "
                             "the semantic list")
        return ids, None
    painted = [i for i, m in enumerate(mesh.materials) if m.texture is not None]
    if mesh.texcoords is None or not painted:
        raise ValueError(f"{path}: the semantic mesh has neither vertex colours nor textures to read instances from")
    texture_ids, listed = {}, 0
    for i in painted:
        texture_ids[i], known = _ids_of(mesh.materials[i].texture, colours)
        listed += int(known.sum())
    if listed == 0:
        raise ValueError(f"{path}: none of its texture colours is an instance of the semantic list")
    ids = np.zeros(mesh.num_triangles, dtype=np.int32)
    centre = mesh.texcoords[mesh.triangles].mean(axis=1)
    for i in painted:
        sel = mesh.triangle_material == i
        h, w = texture_ids[i].shape
        s, t = centre[sel, 0] - np.floor(centre[sel, 0]), centre[sel, 1] - np.floor(centre[sel, 1])
        ids[sel] = texture_ids[i][np.minimum((t * h).astype(np.int64), h - 1), np.minimum((s * w).astype(np.int64), w - 1)]
    return ids, texture_ids


@dataclass(frozen=True, eq=False)
class MeshScene:
    """A mesh scene ready for the simulator: ``render`` (drawn for RGB and depth; instance ids
    per triangle when the semantic mesh has the same triangles), ``semantic`` (a separate mesh
    drawn for the instance ids, or None), the goal ``objects`` (an axis-aligned box each, for view
    points), ``instance_task_id`` (instance id -> task id or -1) and the floor ``plan`` at
    ``floor_y``."""

    scene_id: str
    path: Path
    render: RenderMesh
    semantic: RenderMesh | None
    objects: tuple[SceneObject, ...]
    instance_task_id: np.ndarray
    instance_names: dict
    floor_y: float
    plan: FloorPlan
    rooms: tuple = ()

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return self.plan.bounds

    def objects_of(self, category: str) -> list[SceneObject]:
        return [o for o in self.objects if o.category == category]

    def goal_categories_present(self) -> list[str]:
        return sorted({o.category for o in self.objects})

    @property
    def visible(self) -> RenderMesh:
        """The mesh that carries the instance ids (for ray casts)."""
        return self.semantic if self.semantic is not None else self.render

    @staticmethod
    def load(path: str | Path, scene_id: str | None = None, mapping: str | Path | None = None,
             floor_y: float | None = None, agent_height: float = 0.88, max_climb: float = 0.2) -> "MeshScene":
        path = Path(path)
        if path.name.endswith(".basis.glb"):
            plain = path.with_name(_stem(path) + ".glb")
            if not plain.is_file():
                raise FileNotFoundError(f"{path}: its Basis Universal textures cannot be decoded here, and the plain "
                                        f"{plain.name} (the same geometry with PNG/JPEG textures) is not beside it")
            path = plain
        up, front = stage_frame(path)
        rotation = file_to_world(up, front)
        render = rotated(_read(path), rotation)
        stem = _stem(path)
        sem_glb, sem_ply = path.with_name(stem + ".semantic.glb"), path.with_name(stem + "_semantic.ply")
        semantic, sem_ids, texture_ids, entries = None, None, None, []
        if sem_glb.is_file():  # HM3D's layout
            semantic, sem_ids, texture_ids, entries = _hm3d_semantics(
                path, sem_glb, path.with_name(stem + ".semantic.txt"), mapping, rotation)
        elif sem_ply.is_file():  # MP3D's, as habitat-sim reads it
            semantic, sem_ids, entries = _mp3d_semantics(sem_ply, path.with_name(stem + ".house"), rotation)
        names = {0: "void"}
        task_of = {}
        for instance, name, _region, category in entries:
            names[instance] = name
            if category:
                task_of[instance] = task_id(category)
        if semantic is not None:
            shared = _same_triangles(render, semantic) if texture_ids is None else None
            if shared is not None:  # one pass: the render mesh carries the ids
                render_mesh, semantic_mesh = RenderMesh.build(render, sem_ids[shared]), None
            else:
                render_mesh = RenderMesh.build(render, np.zeros(render.num_triangles, np.int32))
                semantic_mesh = RenderMesh.build(semantic, sem_ids, texture_ids=texture_ids)
            id_source = semantic
        else:
            render_mesh, semantic_mesh = RenderMesh.build(render, np.zeros(render.num_triangles, np.int32)), None
            sem_ids, id_source = np.zeros(render.num_triangles, np.int32), render
        top = max(names) + 1
        instance_task_id = np.full(top, NO_CATEGORY, dtype=np.int32)
        for instance, t in task_of.items():
            instance_task_id[instance] = t
        objects = _goal_objects(id_source, sem_ids, entries)
        corners = render.positions.astype(np.float64)[render.triangles].reshape(-1, 9)
        if floor_y is None:
            levels = floor_levels(corners)
            if not levels:
                raise ValueError(f"{path}: no navigable floor (no upward-facing surface)")
            floor_y = levels[0][0]
        plan = mesh_floor_plan(corners, float(floor_y), agent_height, max_climb, name=str(path))
        return MeshScene(scene_id or str(path), path, render_mesh, semantic_mesh, objects, instance_task_id, names,
                         float(floor_y), plan)


def _hm3d_semantics(path: Path, sem_glb: Path, sem_txt: Path, mapping, rotation):
    """(semantic mesh, its triangles' instance ids, texel ids or None, entries) of HM3D's layout:
    entries are (instance, raw name, region, goal category or "") as the category mapping names them."""
    colours = read_semantic_txt(sem_txt) if sem_txt.is_file() else {}
    if not colours:
        raise FileNotFoundError(f"{sem_glb} has no {sem_txt.name} beside it to name its instances")
    semantic = rotated(_read(sem_glb), rotation)
    categories = read_category_mapping(Path(mapping) if mapping is not None
                                       else find_category_mapping(path) or DEFAULT_MAPPING)
    by_normalised = {normalised_name(k): v for k, v in categories.items()}
    entries = [(instance, name, region, categories.get(name, by_normalised.get(normalised_name(name), "")))
               for instance, name, region in colours.values()]
    sem_ids, texture_ids = _triangle_instances(sem_glb, semantic, colours)
    return semantic, sem_ids, texture_ids, entries


def _mp3d_semantics(sem_ply: Path, house: Path, rotation):
    """(semantic mesh, its triangles' instance ids, entries) of MP3D's ``_semantic.ply`` and
    ``.house``: instance = the house's object index + 1, category its mpcat40 name."""
    if not house.is_file():
        raise FileNotFoundError(f"{sem_ply} has no {house.name} beside it to name its objects")
    ply, objects = read_semantic_ply(sem_ply), read_house(house)
    unknown = sorted(set(np.unique(ply.object_id[ply.object_id >= 0]).tolist()) - set(objects))
    if unknown:
        raise ValueError(f"{sem_ply}: faces name objects {unknown[:5]} that {house.name} does not list")
    # double-sided: a scan's semantic faces need not be wound as the stage's are
    semantic = rotated(TriangleMesh(ply.positions, ply.triangles, None, None, np.zeros(len(ply.triangles), np.int32),
                                    (MeshMaterial(double_sided=True),)), rotation)
    sem_ids = np.where(ply.object_id >= 0, ply.object_id + 1, 0).astype(np.int32)
    entries = [(o.object_index + 1, o.raw_name or "unknown", o.region, o.category) for o in objects.values()]
    return semantic, sem_ids, entries


def _same_triangles(a: TriangleMesh, b: TriangleMesh, tol: float = 1e-5) -> np.ndarray | None:
    """When ``b`` has ``a``'s triangles (corners within ``tol``, in any order): for each triangle of
    ``a`` the index of its twin in ``b``; else None."""
    if a.num_triangles != b.num_triangles:
        return None
    ca = np.rint(a.positions[a.triangles].reshape(-1, 9) / tol).astype(np.int64)
    cb = np.rint(b.positions[b.triangles].reshape(-1, 9) / tol).astype(np.int64)
    oa, ob = np.lexsort(ca.T[::-1]), np.lexsort(cb.T[::-1])
    if np.abs(ca[oa] - cb[ob]).max(initial=0) > 1:  # a rounding step apart at most
        return None
    twin = np.empty(len(oa), dtype=np.int64)
    twin[oa] = ob
    return twin


def _goal_objects(mesh: TriangleMesh, ids: np.ndarray, entries) -> tuple[SceneObject, ...]:
    """One object per instance with a goal category (``entries``: (instance, raw name, region,
    category or "")): its triangles' bounding box."""
    p = mesh.positions[mesh.triangles]
    out = []
    for instance, name, region, category in sorted(entries):
        if not category:
            continue
        sel = ids == instance
        if not sel.any():
            continue
        pts = p[sel].reshape(-1, 3)
        lo, hi = pts.min(axis=0).astype(np.float64), pts.max(axis=0).astype(np.float64)
        hi = np.maximum(hi, lo + 1e-3)  # a flat object (a picture) still has a box
        out.append(SceneObject(instance, category, name, region, (Box(tuple(lo), tuple(hi), _GREY),)))
    return tuple(out)


__all__ = ["MeshScene", "GltfError", "file_to_world", "read_category_mapping", "read_semantic_txt", "stage_frame"]
