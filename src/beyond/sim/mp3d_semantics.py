"""Matterport3D's semantics as habitat-sim reads them: ``<scene>_semantic.ply`` and ``<scene>.house``.

The Habitat release of MP3D puts beside each ``<scene>.glb`` stage:

* ``<scene>_semantic.ply``: a binary little-endian PLY mesh whose faces carry an ``object_id``
  (int; -1 for none): vertices ``x y z`` (float; the file's axes are the stage's, Z up) and
  optionally ``red green blue``, faces ``vertex_indices`` (a list of 3) and ``object_id``;
* ``<scene>.house`` (the ``house_segmentations`` ASCII file): its ``C`` lines name each category
  index (``C category_index category_mapping_index category_mapping_name mpcat40_index
  mpcat40_name 0 0 0 0 0``) and its ``O`` lines give each object's region and category
  (``O object_index region_index category_index px py pz ...``).

An object's ObjectNav category is its ``mpcat40_name`` where that is one of the 21 goal categories
(they are mpcat40 names); its raw name is the ``category_mapping_name`` (``#`` read as a space).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from beyond.sim.categories import CATEGORY_NAMES

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


@dataclass(frozen=True)
class SemanticPly:
    """The mesh of a ``_semantic.ply``: positions (V, 3) float32 in the file's axes, triangles
    (T, 3) int32, vertex colours (V, 3) float32 in [0, 1] or None, object ids (T,) int32."""

    positions: np.ndarray
    triangles: np.ndarray
    colors: np.ndarray | None
    object_id: np.ndarray


@dataclass(frozen=True)
class HouseObject:
    """One ``O`` line of a ``.house`` file, with its category's names."""

    object_index: int
    region: int
    raw_name: str  # the category_mapping_name ("" without a category)
    mpcat40: str  # the mpcat40_name ("" without a category)

    @property
    def category(self) -> str:
        """Its ObjectNav goal category, or "" (not a goal)."""
        return self.mpcat40 if self.mpcat40 in CATEGORY_NAMES else ""


def read_semantic_ply(path: str | Path) -> SemanticPly:
    """The triangles and per-face object ids of an MP3D ``_semantic.ply`` (module docstring); an
    error names the file and what is wrong with it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"semantic mesh {path} does not exist")
    data = path.read_bytes()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise ValueError(f"{path}: not a PLY file (no 'ply' ... 'end_header' header)")
    body_start = data.index(b"\n", end) + 1
    header = data[:end].decode("ascii", errors="replace").splitlines()
    elements: list[tuple[str, int, list]] = []
    for line in header[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            if words[1:2] != ["binary_little_endian"]:
                raise ValueError(f"{path}: PLY format {' '.join(words[1:])!r} is not read here "
                                 "(binary_little_endian only, as habitat-sim writes it)")
        elif words[0] == "element" and len(words) == 3:
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            elements[-1][2].append(words[1:])
        else:
            raise ValueError(f"{path}: unexpected PLY header line {line!r}")
    arrays, offset = {}, body_start
    for name, count, props in elements:
        fields = []
        for p in props:
            if p[0] == "list":
                if len(p) != 4 or p[1] not in _PLY_TYPES or p[2] not in _PLY_TYPES:
                    raise ValueError(f"{path}: bad list property {' '.join(p)!r} of element {name!r}")
                # faces of three corners only (checked below): the list is a count and 3 indices
                fields += [(f"{p[3]}_count", "<" + _PLY_TYPES[p[1]]), (p[3], "<" + _PLY_TYPES[p[2]], (3,))]
            elif len(p) == 2 and p[0] in _PLY_TYPES:
                fields.append((p[1], "<" + _PLY_TYPES[p[0]]))
            else:
                raise ValueError(f"{path}: bad property {' '.join(p)!r} of element {name!r}")
        dtype = np.dtype(fields)
        size = dtype.itemsize * count
        if offset + size > len(data):
            raise ValueError(f"{path}: the file ends inside its {name!r} element ({count} records of {dtype.itemsize} "
                             "bytes announced)")
        arrays[name] = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
        offset += size
    vertex, face = arrays.get("vertex"), arrays.get("face")
    if vertex is None or face is None:
        raise ValueError(f"{path}: needs a 'vertex' and a 'face' element")
    for need, table in ((("x", "y", "z"), vertex), (("vertex_indices", "object_id"), face)):
        missing = [k for k in need if k not in table.dtype.names]
        if missing:
            raise ValueError(f"{path}: no {', '.join(missing)} property")
    if len(face) and not (face["vertex_indices_count"] == 3).all():
        raise ValueError(f"{path}: faces must be triangles (a face with "
                         f"{int(face['vertex_indices_count'][face['vertex_indices_count'] != 3][0])} corners)")
    triangles = face["vertex_indices"].astype(np.int64)
    if len(triangles) and (triangles.min() < 0 or triangles.max() >= len(vertex)):
        raise ValueError(f"{path}: a face names a vertex outside 0..{len(vertex) - 1}")
    positions = np.stack([vertex["x"], vertex["y"], vertex["z"]], axis=1).astype(np.float32)
    if not np.isfinite(positions).all():
        raise ValueError(f"{path}: vertex positions contain NaN or inf")
    colors = None
    if all(k in vertex.dtype.names for k in ("red", "green", "blue")):
        colors = np.stack([vertex["red"], vertex["green"], vertex["blue"]], axis=1).astype(np.float32) / 255.0
    return SemanticPly(positions, triangles.astype(np.int32), colors, face["object_id"].astype(np.int32))


def read_house(path: str | Path) -> dict[int, HouseObject]:
    """Object index -> ``HouseObject`` from an MP3D ``.house`` file (its ``C`` and ``O`` lines)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"house file {path} does not exist")
    categories: dict[int, tuple[str, str]] = {}
    rows = []
    for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        t = line.split()
        if not t or t[0] not in ("C", "O"):
            continue
        try:
            if t[0] == "C":  # C index mapping_index mapping_name... mpcat40_index mpcat40_name 0 0 0 0 0
                if len(t) < 10:
                    raise ValueError("too few fields")
                int(t[-7])  # the mpcat40 index
                categories[int(t[1])] = (" ".join(t[3:-7]).replace("#", " "), t[-6])
            else:  # O index region category px py pz ...
                rows.append((int(t[1]), int(t[2]), int(t[3]), number))
        except (ValueError, IndexError):
            raise ValueError(f"{path}, line {number}: malformed {t[0]} line {line.strip()!r}") from None
    out = {}
    for index, region, category, number in rows:
        if category >= 0 and category not in categories:
            raise ValueError(f"{path}, line {number}: object {index} has category {category}, which no C line names")
        raw, mpcat40 = categories.get(category, ("", ""))
        out[index] = HouseObject(index, region, raw, mpcat40)
    if not out:
        raise ValueError(f"{path}: no objects (O lines)")
    return out
