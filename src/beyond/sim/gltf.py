"""glTF 2.0 binary (``.glb``) files read into, and written from, one flat triangle mesh.

What is read: the default scene's node tree (``matrix`` or TRS transforms, composed), every
triangle primitive (modes TRIANGLES, TRIANGLE_STRIP, TRIANGLE_FAN; indexed or not), POSITION,
TEXCOORD_n, COLOR_0, and per material the base-colour factor, the base-colour texture (PNG or
JPEG, embedded or beside the file), its sampler's wrap modes and ``doubleSided``. Points and lines
are not surfaces: they are left out with a warning that names them. Buffers may be the GLB's
binary chunk, ``data:`` URIs or files beside the ``.glb``. Anything else a file requires
(``extensionsRequired``: Draco or meshopt compression, Basis Universal textures, ...) is an error
that names the file and the extension. Coordinates are returned as the file has them; the scene
loader turns them into Habitat's frame (``beyond.sim.mesh_scene``).

``write_glb`` writes the same structure back: one node, one primitive per run of triangles with
one material (so that the triangles keep their order), textures as embedded PNGs.
"""

from __future__ import annotations

import base64
import io
import json
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

GLB_MAGIC = 0x46546C67  # b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
REPEAT, CLAMP_TO_EDGE, MIRRORED_REPEAT = 10497, 33071, 33648
_WRAPS = (REPEAT, CLAMP_TO_EDGE, MIRRORED_REPEAT)
_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
# Extensions whose absence changes nothing this reader returns (lighting, unlit shading, names).
_HARMLESS_EXTENSIONS = {"KHR_materials_unlit", "KHR_materials_emissive_strength", "KHR_lights_punctual",
                        "KHR_materials_specular", "KHR_materials_ior", "KHR_texture_transform_ignored"}


class GltfError(ValueError):
    """A glTF file this reader cannot use; the message names the file and the problem."""


@dataclass(frozen=True, eq=False)
class MeshMaterial:
    """A material as the renderer uses it: colour = texture (if any) x base colour x vertex colour."""

    name: str = ""
    base_color: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    texture: np.ndarray | None = None  # (H, W, 3) uint8, decoded
    double_sided: bool = False
    wrap_s: int = REPEAT
    wrap_t: int = REPEAT


@dataclass(frozen=True, eq=False)
class TriangleMesh:
    """Triangles in one coordinate frame. ``positions`` (V, 3) float32, ``triangles`` (T, 3) int32
    vertex indices (counter-clockwise seen from the front), ``texcoords`` (V, 2) float32 or None,
    ``colors`` (V, 4) float32 in [0, 1] or None, ``triangle_material`` (T,) int32 indices into
    ``materials``."""

    positions: np.ndarray
    triangles: np.ndarray
    texcoords: np.ndarray | None
    colors: np.ndarray | None
    triangle_material: np.ndarray
    materials: tuple[MeshMaterial, ...]

    def __post_init__(self):
        v, t = self.positions, self.triangles
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"positions must be (V, 3), got {v.shape}")
        if t.ndim != 2 or t.shape[1] != 3:
            raise ValueError(f"triangles must be (T, 3), got {t.shape}")
        if t.size and (t.min() < 0 or t.max() >= len(v)):
            raise ValueError(f"triangle indices must lie in [0, {len(v)}), got [{t.min()}, {t.max()}]")
        if not np.isfinite(v).all():
            raise ValueError("positions contain NaN or inf")
        for name, arr, width in (("texcoords", self.texcoords, 2), ("colors", self.colors, 4)):
            if arr is not None and arr.shape != (len(v), width):
                raise ValueError(f"{name} must be ({len(v)}, {width}), got {arr.shape}")
        m = self.triangle_material
        if m.shape != (len(t),):
            raise ValueError(f"triangle_material must be ({len(t)},), got {m.shape}")
        if m.size and (m.min() < 0 or m.max() >= len(self.materials)):
            raise ValueError(f"triangle_material must lie in [0, {len(self.materials)}), got [{m.min()}, {m.max()}]")

    @property
    def num_triangles(self) -> int:
        return int(self.triangles.shape[0])


# ---- reading --------------------------------------------------------------------------------------
def read_glb(path: str | Path) -> TriangleMesh:
    """The triangles of ``path`` (a ``.glb``) in the file's coordinates; see the module docstring."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise GltfError(f"{path}: cannot read the file ({e.strerror or e})") from None
    doc, binary = _split_glb(path, data)
    return _Reader(path, doc, binary).mesh()


def _split_glb(path: Path, data: bytes) -> tuple[dict, bytes | None]:
    if len(data) < 20:
        raise GltfError(f"{path}: not a glTF binary file (only {len(data)} bytes)")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != GLB_MAGIC:
        raise GltfError(f"{path}: not a glTF binary file (magic {data[:4]!r}, expected b'glTF')")
    if version != 2:
        raise GltfError(f"{path}: glTF version {version}; only version 2 is supported")
    if length > len(data):
        raise GltfError(f"{path}: truncated: the header says {length} bytes, the file has {len(data)}")
    offset, doc, binary = 12, None, None
    while offset + 8 <= length:
        size, kind = struct.unpack_from("<II", data, offset)
        start, end = offset + 8, offset + 8 + size
        if end > length:
            raise GltfError(f"{path}: truncated chunk at byte {offset} ({size} bytes announced)")
        if kind == CHUNK_JSON and doc is None:
            try:
                doc = json.loads(data[start:end].decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as e:
                raise GltfError(f"{path}: the JSON chunk is not valid JSON ({e})") from None
        elif kind == CHUNK_BIN and binary is None:
            binary = data[start:end]
        offset = end + (-size % 4)
    if not isinstance(doc, dict):
        raise GltfError(f"{path}: no JSON chunk")
    return doc, binary


def _node_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.array(node["matrix"], dtype=np.float64).reshape(4, 4).T  # stored column-major
    t = np.array(node.get("translation", (0.0, 0.0, 0.0)), dtype=np.float64)
    x, y, z, w = (float(c) for c in node.get("rotation", (0.0, 0.0, 0.0, 1.0)))
    s = np.array(node.get("scale", (1.0, 1.0, 1.0)), dtype=np.float64)
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    m = np.eye(4)
    m[:3, :3] = r * s[None, :]
    m[:3, 3] = t
    return m


class _Reader:
    def __init__(self, path: Path, doc: dict, binary: bytes | None):
        self.path, self.doc, self.binary = path, doc, binary
        self._buffers: dict[int, bytes] = {}
        version = str(doc.get("asset", {}).get("version", ""))
        if not version.startswith("2"):
            raise GltfError(f"{path}: asset.version is {version!r}; only glTF 2.0 is supported")
        required = set(doc.get("extensionsRequired", [])) - _HARMLESS_EXTENSIONS
        if required:
            raise GltfError(f"{path}: requires the glTF extension(s) {sorted(required)}, which this reader does not "
                            "support (for HM3D, use the plain <scene>.glb, not <scene>.basis.glb)")

    def error(self, message: str) -> GltfError:
        return GltfError(f"{self.path}: {message}")

    def item(self, kind: str, index) -> dict:
        items = self.doc.get(kind, [])
        if not isinstance(index, int) or not 0 <= index < len(items):
            raise self.error(f"{kind}[{index!r}] does not exist (the file has {len(items)})")
        return items[index]

    def buffer(self, index: int) -> bytes:
        if index not in self._buffers:
            b = self.item("buffers", index)
            uri = b.get("uri")
            if uri is None:
                if self.binary is None:
                    raise self.error(f"buffers[{index}] refers to the binary chunk, which the file lacks")
                data = self.binary
            elif uri.startswith("data:"):
                data = base64.b64decode(uri.split(",", 1)[1])
            else:
                try:
                    data = (self.path.parent / uri).read_bytes()
                except OSError:
                    raise self.error(f"buffers[{index}]: cannot read {uri!r} beside the file") from None
            if len(data) < int(b.get("byteLength", 0)):
                raise self.error(f"buffers[{index}] has {len(data)} bytes, byteLength says {b['byteLength']}")
            self._buffers[index] = data
        return self._buffers[index]

    def view(self, index: int) -> tuple[bytes, int, int, int]:
        """(buffer bytes, start, length, stride or 0) of a buffer view."""
        v = self.item("bufferViews", index)
        data = self.buffer(v.get("buffer", 0))
        start, length = int(v.get("byteOffset", 0)), int(v["byteLength"])
        if start + length > len(data):
            raise self.error(f"bufferViews[{index}] runs past the end of its buffer")
        return data, start, length, int(v.get("byteStride", 0))

    def accessor(self, index: int) -> np.ndarray:
        """(count, width) float64 (normalised integers scaled to [0, 1] / [-1, 1]) or raw integers."""
        a = self.item("accessors", index)
        if "sparse" in a:
            raise self.error(f"accessors[{index}] is sparse, which this reader does not support")
        dtype = np.dtype(_COMPONENTS.get(a.get("componentType"), "V")).newbyteorder("<")
        if dtype.kind == "V":
            raise self.error(f"accessors[{index}] has an unknown componentType {a.get('componentType')!r}")
        width, count = _WIDTH.get(a.get("type"), 0), int(a.get("count", 0))
        if width == 0:
            raise self.error(f"accessors[{index}] has an unknown type {a.get('type')!r}")
        if "bufferView" not in a:
            return np.zeros((count, width), dtype=dtype)
        data, start, length, stride = self.view(a["bufferView"])
        start += int(a.get("byteOffset", 0))
        item = dtype.itemsize * width
        stride = stride or item
        if count and start + stride * (count - 1) + item > len(data):
            raise self.error(f"accessors[{index}] reads past the end of its buffer")
        out = np.ndarray((count, width), dtype=dtype, buffer=data, offset=start, strides=(stride, dtype.itemsize))
        if a.get("normalized") and dtype.kind in "iu":
            return np.maximum(out.astype(np.float64) / np.iinfo(dtype).max, -1.0)
        return np.array(out)

    def image(self, index: int) -> np.ndarray:
        from PIL import Image  # only files with textures need it

        im = self.item("images", index)
        if "bufferView" in im:
            data, start, length, _ = self.view(im["bufferView"])
            raw = data[start:start + length]
        elif str(im.get("uri", "")).startswith("data:"):
            raw = base64.b64decode(im["uri"].split(",", 1)[1])
        elif "uri" in im:
            try:
                raw = (self.path.parent / im["uri"]).read_bytes()
            except OSError:
                raise self.error(f"images[{index}]: cannot read {im['uri']!r} beside the file") from None
        else:
            raise self.error(f"images[{index}] has neither a bufferView nor a uri")
        try:
            with Image.open(io.BytesIO(raw)) as pic:
                return np.asarray(pic.convert("RGB"), dtype=np.uint8).copy()
        except Exception as e:  # Pillow raises several types for undecodable data
            raise self.error(f"images[{index}] ({im.get('mimeType', 'unknown type')}) cannot be decoded: {e}") from None

    def material(self, index: int, textures: dict) -> tuple[MeshMaterial, int]:
        """The material and the TEXCOORD set its base-colour texture reads."""
        m = self.item("materials", index)
        pbr = m.get("pbrMetallicRoughness", {})
        base = tuple(float(c) for c in pbr.get("baseColorFactor", (1.0, 1.0, 1.0, 1.0)))
        texture, wrap_s, wrap_t, coord = None, REPEAT, REPEAT, 0
        if "baseColorTexture" in pbr:
            ref = pbr["baseColorTexture"]
            tex = self.item("textures", ref.get("index"))
            if "source" not in tex:
                raise self.error(f"textures[{ref.get('index')}] has no PNG/JPEG source (extensions: "
                                 f"{sorted(tex.get('extensions', {}))})")
            source = tex["source"]
            if source not in textures:
                textures[source] = self.image(source)
            texture = textures[source]
            if "sampler" in tex:
                s = self.item("samplers", tex["sampler"])
                wrap_s, wrap_t = int(s.get("wrapS", REPEAT)), int(s.get("wrapT", REPEAT))
            coord = int(ref.get("texCoord", 0))
        return MeshMaterial(str(m.get("name", "")), base, texture, bool(m.get("doubleSided", False)),
                            wrap_s, wrap_t), coord

    def mesh(self) -> TriangleMesh:
        doc = self.doc
        scenes = doc.get("scenes", [])
        if scenes:
            roots = self.item("scenes", doc.get("scene", 0)).get("nodes", [])
        else:  # no scene: every node that is nobody's child
            children = {c for n in doc.get("nodes", []) for c in n.get("children", [])}
            roots = [i for i in range(len(doc.get("nodes", []))) if i not in children]
        parts, materials, material_index, textures, skipped = [], [MeshMaterial("default")], {}, {}, []
        stack = [(int(r), np.eye(4), 0) for r in reversed(roots)]
        while stack:
            index, parent, depth = stack.pop()
            if depth > 64:
                raise self.error("the node tree is deeper than 64 levels (a cycle?)")
            node = self.item("nodes", index)
            world = parent @ _node_matrix(node)
            if "mesh" in node:
                mesh = self.item("meshes", node["mesh"])
                for p, prim in enumerate(mesh.get("primitives", [])):
                    mode = int(prim.get("mode", 4))
                    if mode not in (4, 5, 6):
                        skipped.append(f"meshes[{node['mesh']}].primitives[{p}] (mode {mode})")
                        continue
                    m = prim.get("material")
                    if m is not None and m not in material_index:
                        material, coord = self.material(m, textures)
                        material_index[m] = (len(materials), coord)
                        materials.append(material)
                    mi, coord = material_index.get(m, (0, 0))
                    parts.append(self.primitive(node["mesh"], p, prim, mode, world, mi, coord))
            stack.extend((int(c), world, depth + 1) for c in reversed(node.get("children", [])))
        if skipped:
            warnings.warn(f"{self.path}: left out {len(skipped)} primitive(s) that are not triangles: "
                          + ", ".join(skipped[:5]), stacklevel=3)
        if not parts:
            raise self.error("no triangles in the default scene")
        return _concatenate(parts, tuple(materials))

    def primitive(self, mesh: int, p: int, prim: dict, mode: int, world: np.ndarray, material: int, coord: int):
        attrs = prim.get("attributes", {})
        if "POSITION" not in attrs:
            raise self.error(f"meshes[{mesh}].primitives[{p}] has no POSITION")
        pos = self.accessor(attrs["POSITION"]).astype(np.float64)
        if pos.shape[1] != 3:
            raise self.error(f"meshes[{mesh}].primitives[{p}]: POSITION must be VEC3")
        n = len(pos)
        idx = (self.accessor(prim["indices"]).reshape(-1).astype(np.int64) if "indices" in prim
               else np.arange(n, dtype=np.int64))
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise self.error(f"meshes[{mesh}].primitives[{p}]: an index is outside its {n} vertices")
        tris = _triangles(idx, mode)
        pos = pos @ world[:3, :3].T + world[:3, 3]
        if np.linalg.det(world[:3, :3]) < 0:  # a mirroring transform turns front faces to the back
            tris = tris[:, ::-1]
        uv = self.accessor(attrs[f"TEXCOORD_{coord}"])[:, :2] if f"TEXCOORD_{coord}" in attrs else None
        col = None
        if "COLOR_0" in attrs:
            c = self.accessor(attrs["COLOR_0"]).astype(np.float64)
            col = np.concatenate([c[:, :3], c[:, 3:4] if c.shape[1] == 4 else np.ones((n, 1))], axis=1)
        return pos, tris, uv, col, material


def _triangles(idx: np.ndarray, mode: int) -> np.ndarray:
    if mode == 4:
        return idx[: len(idx) // 3 * 3].reshape(-1, 3)
    k = np.arange(max(len(idx) - 2, 0))
    if mode == 5:  # strip: every other triangle reversed to keep the winding
        a, b = np.where(k % 2 == 0, k, k + 1), np.where(k % 2 == 0, k + 1, k)
        return np.stack([idx[a], idx[b], idx[k + 2]], axis=1)
    return np.stack([np.full_like(k, idx[0]) if len(idx) else k, idx[k + 1], idx[k + 2]], axis=1)


def _concatenate(parts, materials) -> TriangleMesh:
    sizes = [len(p[0]) for p in parts]
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    any_uv = any(p[2] is not None for p in parts)
    any_col = any(p[3] is not None for p in parts)
    return TriangleMesh(
        positions=np.concatenate([p[0] for p in parts]).astype(np.float32),
        triangles=np.concatenate([p[1] + o for p, o in zip(parts, offsets)]).astype(np.int32).reshape(-1, 3),
        texcoords=(np.concatenate([p[2] if p[2] is not None else np.zeros((s, 2)) for p, s in zip(parts, sizes)])
                   .astype(np.float32) if any_uv else None),
        colors=(np.concatenate([p[3] if p[3] is not None else np.ones((s, 4)) for p, s in zip(parts, sizes)])
                .astype(np.float32) if any_col else None),
        triangle_material=np.concatenate([np.full(len(p[1]), p[4], dtype=np.int32) for p in parts]),
        materials=materials,
    )


# ---- writing --------------------------------------------------------------------------------------
def write_glb(path: str | Path, mesh: TriangleMesh, generator: str = "beyond") -> None:
    """Writes ``mesh`` as a ``.glb``: one node, one primitive per run of triangles of one material
    (the triangles keep their order), PNG textures."""
    from PIL import Image

    blobs: list[bytes] = []
    views: list[dict] = []
    accessors: list[dict] = []

    def add_view(raw: bytes) -> int:
        offset = sum(len(b) for b in blobs)
        blobs.append(raw + b"\0" * (-len(raw) % 4))
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(raw)})
        return len(views) - 1

    def add_accessor(arr: np.ndarray, kind: str, component: int, bounds: bool = False) -> int:
        a = {"bufferView": add_view(np.ascontiguousarray(arr).tobytes()), "componentType": component,
             "count": int(arr.shape[0]), "type": kind}
        if bounds:
            a["min"], a["max"] = arr.min(axis=0).tolist(), arr.max(axis=0).tolist()
        accessors.append(a)
        return len(accessors) - 1

    images, textures, materials, primitives = [], [], [], []
    material_index: dict[int, int] = {}
    m = mesh.triangle_material
    starts = np.flatnonzero(np.concatenate([[True], m[1:] != m[:-1]])) if len(m) else np.zeros(0, np.int64)
    for start, end in zip(starts, np.append(starts[1:], len(m))):
        mi = int(m[start])
        tri = mesh.triangles[start:end]
        used, local = np.unique(tri, return_inverse=True)
        attrs = {"POSITION": add_accessor(mesh.positions[used].astype("<f4"), "VEC3", 5126, bounds=True)}
        if mesh.texcoords is not None:
            attrs["TEXCOORD_0"] = add_accessor(mesh.texcoords[used].astype("<f4"), "VEC2", 5126)
        if mesh.colors is not None:
            attrs["COLOR_0"] = add_accessor(mesh.colors[used].astype("<f4"), "VEC4", 5126)
        if mi not in material_index:
            mat = mesh.materials[mi]
            pbr = {"baseColorFactor": [float(c) for c in mat.base_color], "metallicFactor": 0.0, "roughnessFactor": 1.0}
            if mat.texture is not None:
                png = io.BytesIO()
                Image.fromarray(np.ascontiguousarray(mat.texture[..., :3], dtype=np.uint8)).save(png, format="PNG")
                images.append({"bufferView": add_view(png.getvalue()), "mimeType": "image/png"})
                textures.append({"source": len(images) - 1, "sampler": 0})
                pbr["baseColorTexture"] = {"index": len(textures) - 1}
            materials.append({"name": mat.name, "pbrMetallicRoughness": pbr, "doubleSided": bool(mat.double_sided)})
            material_index[mi] = len(materials) - 1
        primitives.append({"attributes": attrs, "mode": 4, "material": material_index[mi],
                           "indices": add_accessor(local.reshape(-1).astype("<u4"), "SCALAR", 5125)})
    if not primitives:
        raise ValueError("the mesh has no triangles to write")
    binary = b"".join(blobs)
    doc = {"asset": {"version": "2.0", "generator": generator}, "scene": 0, "scenes": [{"nodes": [0]}],
           "nodes": [{"mesh": 0}], "meshes": [{"primitives": primitives}], "materials": materials,
           "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": len(binary)}]}
    if images:
        wraps = {(mat.wrap_s, mat.wrap_t) for mat in mesh.materials if mat.texture is not None}
        if len(wraps) > 1:
            raise ValueError(f"textured materials with different wrap modes {sorted(wraps)}: not supported by the writer")
        s, t = wraps.pop()
        doc.update(images=images, textures=textures, samplers=[{"magFilter": 9728, "minFilter": 9728,
                                                                "wrapS": s, "wrapT": t}])
    text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    out = struct.pack("<III", GLB_MAGIC, 2, total) + struct.pack("<II", len(text), CHUNK_JSON) + text
    out += struct.pack("<II", len(binary), CHUNK_BIN) + binary
    Path(path).write_bytes(out)

