"""Fast CPU renderer and ray caster for box scenes (numba).

Conventions
-----------
World frame (Habitat's): y up, +x right, -z forward. The floor is the plane y = 0, the ceiling the
plane y = ``ceiling_height``; both are treated as infinite two-sided planes. A floor hit takes the
instance and material of the room whose ``floor_room`` raster cell contains the hit point, or
instance 0 (grey) outside every room. Solid geometry is the scene's axis-aligned boxes, closed
sets (a ray running exactly in a face plane hits it). A box that contains the ray origin (or whose
surface the origin lies on, with the ray going inside) is ignored: hits need t > 0. A ray that
hits nothing gets depth ``inf`` and instance 0. At exactly equal depth the floor / ceiling win
over boxes and a lower box index wins over a higher one (coplanar overlapping faces, e.g. a lintel
flush with a wall, get one stable label).

Camera: position ``(x, y, z)`` in world coordinates, ``yaw`` in radians about +y (yaw 0 looks along
-z, positive yaw turns left / counter-clockwise seen from above), ``pitch`` in radians (positive
looks up), no roll. With ``h = (-sin yaw, 0, -cos yaw)`` (level forward), ``right = (cos yaw, 0,
-sin yaw)`` and ``Y = (0, 1, 0)``, the camera axes are::

    forward = cos(pitch) h + sin(pitch) Y,   up = -sin(pitch) h + cos(pitch) Y,   right.

Pinhole with square pixels: ``f = fx = fy = (W / 2) / tan(HFOV / 2)``. Pixel (row ``v``, column
``u``) is sampled through its centre::

    x_c = (u + 0.5 - W / 2) / f,   y_c = (H / 2 - v - 0.5) / f,
    ray(u, v) = forward + x_c right + y_c up          (forward component exactly 1)

so the ray parameter of a hit *is* its z-depth along the optical axis, which is what ``depth``
holds (not the ray length). In integer pixel-index coordinates the principal point is
``((W - 1) / 2, (H - 1) / 2)``; ``Renderer.K`` is the matching 3x3 intrinsics matrix (image y
down), and ``Renderer.ray_directions`` gives the world ray of every pixel, so ``position +
depth[..., None] * ray_directions(yaw, pitch)`` is the world point seen by each pixel.

Algorithms
----------
A uniform 2D grid over the floor plan (``acceleration_grid``, built once per ``CompiledScene`` and
cached) holds, in CSR form, the boxes whose footprint touches each 0.5 m cell.

* Level camera (``pitch == 0``): each image column is a vertical plane. Its 2D ray
  ``h + x_c right``, parameterised by z-depth, walks the grid (DDA); each box met is slab-tested
  on its footprint once per column and fills the contiguous range of rows it can cover in a
  per-column z-buffer pre-filled with the floor/ceiling depths (exact per-row tests, vectorised);
  the walk stops once every row is resolved nearer than the current cell's exit. Columns are
  shaded run by run and written out in blocks of 16, row-major.
* Tilted camera: each column is still a plane through the camera, just not vertical. Boxes in
  front of the camera are sorted once per frame by a lower bound of their z-depth; per column, the
  boxes the plane cuts fill the rows their projection can cover (exact per-row 3D slab tests),
  until every row is nearer than the next box's bound.
* ``cast_rays`` (and ``Renderer.render_general``, a slow reference path): one ray at a time, 2D DDA
  over the same grid with 3D slab tests, bounded by the floor/ceiling hit.

All three give the same hits (up to ties at silhouette edges); the tests check them against a
brute-force numpy ray caster.

Shading (RGB): the scene's procedural ``Pattern`` per surface (``scale`` metres per period; texture
coordinates from the world hit point: (z, y) on faces of constant x, (x, y) on faces of constant
z, (x, z) on horizontal faces, floor and ceiling), baked once into periodic tiles of 16 texels
per period selecting one of 16 blends of ``color`` -> ``color2`` (PLANKS also a dark seam), times a
per-face factor (+y 1.0, z faces 0.9, x faces 0.8, box bottoms 0.7, ceiling 0.88) and a mild
distance falloff ``max(0.6, 1 - 0.025 depth)``. Deterministic; no lighting beyond that.

Speed (one core, 640x480, ~150-box apartments, level camera, RGB + depth + instance): ~500 frames/s;
128x128 ~8000 frames/s; tilted 640x480 ~200 frames/s (see ``beyond.sim.bench_render``). Output
arrays are recycled from earlier frames only once nothing references them any more, which avoids
page-faulting fresh memory every frame. The kernels release the GIL: renderers in different threads
run in parallel; calls on one ``Renderer`` from several threads are serialised.
"""

from __future__ import annotations

import math
import numbers
import sys
import threading
import weakref
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from beyond.sim.scene import CompiledScene, Scene

__all__ = ["AccelerationGrid", "FramePool", "RenderOutput", "Renderer", "acceleration_grid", "camera_axes", "cast_rays",
           "material_palette", "material_texture"]

# No 'nnan'/'ninf': +-inf is used as a sentinel and must survive.
_FM = {"nsz", "arcp", "contract", "afn"}
_BIG = 1e300  # stands in for 1/0 so that 0 * it stays 0 instead of NaN
_INF = np.inf

# material index sentinels in the z-buffers
_M_NONE = -3
_M_CEIL = -2
_M_FLOOR = -1
# face codes
_F_X, _F_Z, _F_TOP, _F_BOTTOM, _F_CEIL = 0, 1, 2, 3, 4

DEFAULT_CELL = 0.5  # metres, acceleration grid cell size


# ------------------------------------------------------------------------------------------
# Procedural textures: one periodic tile of palette levels per Pattern
# ------------------------------------------------------------------------------------------
TEX_PER_PERIOD = 16  # texels per pattern period
TEX_SIZE = 128  # tile side in texels (8 periods); must be a power of two
NUM_LEVELS = 17  # palette levels: 0..15 blend color -> color2, 16 = dark seam
_FACE_SHADE = np.array([0.8, 0.9, 1.0, 0.7, 0.88])  # x faces, z faces, +y, -y, ceiling


def _hash_u32(i: np.ndarray, j: np.ndarray, salt: int) -> np.ndarray:
    h = (i.astype(np.uint64) * np.uint64(374761393) + j.astype(np.uint64) * np.uint64(668265263)
         + np.uint64(salt) * np.uint64(2246822519)) & np.uint64(0xFFFFFFFF)
    h = ((h ^ (h >> np.uint64(13))) * np.uint64(1274126177)) & np.uint64(0xFFFFFFFF)
    return (h ^ (h >> np.uint64(16))) & np.uint64(0xFFFF)


def _build_textures() -> np.ndarray:
    """(5, TEX_SIZE, TEX_SIZE) uint8 palette levels, indexed [pattern, a texel, b texel]; a pure function."""
    n, per = TEX_SIZE, TEX_PER_PERIOD
    periods = n // per
    c = (np.arange(n) + 0.5) / per  # texel centres in periods
    a, b = np.meshgrid(c, c, indexing="ij")
    tex = np.zeros((5, n, n), dtype=np.uint8)
    tex[1] = np.where(a - np.floor(a) >= 0.5, 15, 0)  # STRIPES across a
    tex[2] = ((np.floor(2 * a) + np.floor(2 * b)).astype(np.int64) & 1) * 15  # CHECKER, squares of half a period
    # NOISE: smooth value noise on the integer lattice, periodic over the tile
    ia, ib = np.floor(a).astype(np.int64), np.floor(b).astype(np.int64)
    fa, fb = a - ia, b - ib
    ua, ub = fa * fa * (3 - 2 * fa), fb * fb * (3 - 2 * fb)

    def lat(i, j):
        return _hash_u32(i % periods, j % periods, 1) / 65535.0

    lo = lat(ia, ib) + (lat(ia + 1, ib) - lat(ia, ib)) * ua
    hi = lat(ia, ib + 1) + (lat(ia + 1, ib + 1) - lat(ia, ib + 1)) * ua
    tex[3] = np.clip(np.rint((lo + (hi - lo) * ub) * 15), 0, 15)
    # PLANKS: boards one period wide (across b), four periods long (along a), staggered, with seams
    board_len = 4
    row = ib
    shift = _hash_u32(row % periods, np.zeros_like(row), 2) % board_len
    along = a + shift
    k = np.floor(along / board_len).astype(np.int64) % (periods // board_len)
    tone = _hash_u32(row % periods, k, 3) % 16
    seam = (fb < 0.05) | ((along / board_len) - np.floor(along / board_len) < 0.012)
    tex[4] = np.where(seam, 16, tone)
    return tex


_TEXTURES = _build_textures()


def material_palette(color, color2) -> np.ndarray:
    """(M, NUM_LEVELS, 3) uint8 colours of the palette levels of M materials (level k < 16 blends
    ``color`` -> ``color2`` by k / 15; level 16, the seam, is their mean darkened by 0.7)."""
    c1, c2 = np.asarray(color, dtype=np.float64).reshape(-1, 3), np.asarray(color2, dtype=np.float64).reshape(-1, 3)
    w = np.arange(NUM_LEVELS, dtype=np.float64) / 15.0
    w[16] = 0.5
    pal = c1[:, None, :] + (c2 - c1)[:, None, :] * w[None, :, None]
    pal[:, 16] *= 0.7
    return np.clip(np.rint(pal), 0, 255).astype(np.uint8)


def material_texture(color, color2, pattern: int) -> np.ndarray:
    """(TEX_SIZE, TEX_SIZE, 3) uint8 image of one material's tile, indexed [a texel, b texel]
    (one period is TEX_PER_PERIOD texels; the surface coordinates a, b are the shader's)."""
    return material_palette(color, color2)[0][_TEXTURES[int(pattern)]]
_TEX_FLAT = np.ascontiguousarray(_TEXTURES.ravel())
_TEX_VARY_B = 2 * TEX_SIZE * TEX_SIZE  # patterns from CHECKER on vary along b (PLAIN, STRIPES do not)


# ------------------------------------------------------------------------------------------
# Acceleration structure
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class AccelerationGrid:
    """Packed scene arrays for the kernels plus a uniform 2D grid of box ids over the floor plan.

    ``boxes`` (N, 6) float64 rows ``xmin, ymin, zmin, xmax, ymax, zmax``. Grid: cell (i, j) covers
    x in [gx0 + i c, gx0 + (i+1) c), z likewise; its boxes are ``cell_items[cell_start[k]:
    cell_start[k+1]]`` with ``k = i * gnz + j``, in ascending box order. Materials are one table:
    box b is material b, room r is ``N + r``, the ceiling ``N + R``, and "floor outside every
    room" ``N + R + 1`` (instance 0, grey).
    """

    boxes: np.ndarray
    cell_start: np.ndarray
    cell_items: np.ndarray
    gridf: np.ndarray  # gx0, gz0, cell, 1/cell
    gridi: np.ndarray  # gnx, gnz
    floor_room: np.ndarray  # (fnx, fnz) int16 room index or -1
    floorf: np.ndarray  # fx0, fz0, 1/res, ceiling_height
    mat_pal: np.ndarray  # (M * NUM_LEVELS,) uint64 palette colours, r | g << 21 | b << 42
    mat_kn: np.ndarray  # (M,) float64 texels per metre
    mat_tex: np.ndarray  # (M,) int64 offset of the material's pattern tile in the flat texture array
    mat_inst: np.ndarray  # (M,) int32 instance id
    mati: np.ndarray  # nbox, nroom, ceiling material, void material

    @property
    def num_boxes(self) -> int:
        return int(self.mati[0])

    @property
    def cell_size(self) -> float:
        return float(self.gridf[2])

    @staticmethod
    def build(scene: CompiledScene, cell: float = DEFAULT_CELL) -> AccelerationGrid:
        n = int(scene.box_min.shape[0])
        boxes = np.ascontiguousarray(np.concatenate([scene.box_min.reshape(n, 3), scene.box_max.reshape(n, 3)], axis=1),
                                     dtype=np.float64)
        fx0, fz0 = float(scene.floor_origin[0]), float(scene.floor_origin[1])
        res = float(scene.floor_resolution)
        fnx, fnz = scene.floor_room.shape
        # grid extent: the floor raster and every box
        x0, z0, x1, z1 = fx0, fz0, fx0 + fnx * res, fz0 + fnz * res
        if n:
            x0, z0 = min(x0, float(boxes[:, 0].min())), min(z0, float(boxes[:, 2].min()))
            x1, z1 = max(x1, float(boxes[:, 3].max())), max(z1, float(boxes[:, 5].max()))
        x0, z0, x1, z1 = x0 - 1e-3, z0 - 1e-3, x1 + 1e-3, z1 + 1e-3
        gnx, gnz = max(1, math.ceil((x1 - x0) / cell)), max(1, math.ceil((z1 - z0) / cell))
        eps = 1e-6
        i0 = np.clip(np.floor((boxes[:, 0] - eps - x0) / cell).astype(np.int64), 0, gnx - 1)
        i1 = np.clip(np.floor((boxes[:, 3] + eps - x0) / cell).astype(np.int64), 0, gnx - 1)
        j0 = np.clip(np.floor((boxes[:, 2] - eps - z0) / cell).astype(np.int64), 0, gnz - 1)
        j1 = np.clip(np.floor((boxes[:, 5] + eps - z0) / cell).astype(np.int64), 0, gnz - 1)
        pairs = [np.zeros(0, dtype=np.int64)]
        owners = [np.zeros(0, dtype=np.int64)]
        for bi in range(n):
            ii, jj = np.meshgrid(np.arange(i0[bi], i1[bi] + 1), np.arange(j0[bi], j1[bi] + 1), indexing="ij")
            ks = (ii * gnz + jj).ravel()
            pairs.append(ks)
            owners.append(np.full(ks.size, bi, dtype=np.int64))
        cells, owner = np.concatenate(pairs), np.concatenate(owners)
        order = np.lexsort((owner, cells))  # by cell, then box id
        cell_start = np.zeros(gnx * gnz + 1, dtype=np.int64)
        cell_start[1:] = np.cumsum(np.bincount(cells, minlength=gnx * gnz))
        cell_items = np.ascontiguousarray(owner[order], dtype=np.int64)

        nroom = int(scene.room_floor_instance.shape[0])
        if nroom > np.iinfo(np.int16).max:
            raise ValueError(f"too many rooms for the renderer: {nroom}")
        m = n + nroom + 2
        c1 = np.full((m, 3), 128.0)
        c2 = np.full((m, 3), 128.0)
        pat = np.zeros(m, dtype=np.int64)
        scale = np.ones(m, dtype=np.float64)
        inst = np.zeros(m, dtype=np.int32)
        if n:
            c1[:n], c2[:n], pat[:n], scale[:n], inst[:n] = (scene.box_color, scene.box_color2, scene.box_pattern,
                                                            scene.box_scale, scene.box_instance)
        if nroom:
            sl = slice(n, n + nroom)
            c1[sl], c2[sl], pat[sl], scale[sl], inst[sl] = (scene.room_color, scene.room_color2, scene.room_pattern,
                                                            scene.room_scale, scene.room_floor_instance)
        c = n + nroom
        c1[c], c2[c], pat[c], scale[c], inst[c] = (scene.ceiling_color, scene.ceiling_color2, scene.ceiling_pattern,
                                                   scene.ceiling_scale, scene.ceiling_instance)
        pat = np.where((pat >= 0) & (pat < _TEXTURES.shape[0]), pat, 0)
        ok = np.isfinite(scale) & (scale > 1e-6)
        kn = TEX_PER_PERIOD / np.where(ok, scale, 1.0)
        pal = material_palette(c1, c2).astype(np.uint64)
        pal64 = pal[..., 0] | (pal[..., 1] << np.uint64(21)) | (pal[..., 2] << np.uint64(42))
        return AccelerationGrid(
            boxes=boxes, cell_start=cell_start, cell_items=cell_items,
            gridf=np.array([x0, z0, cell, 1.0 / cell]), gridi=np.array([gnx, gnz], dtype=np.int64),
            floor_room=np.ascontiguousarray(scene.floor_room, dtype=np.int16),
            floorf=np.array([fx0, fz0, 1.0 / res, float(scene.ceiling_height)]),
            mat_pal=np.ascontiguousarray(pal64.ravel()), mat_kn=kn, mat_tex=pat * TEX_SIZE * TEX_SIZE, mat_inst=inst,
            mati=np.array([n, nroom, c, c + 1], dtype=np.int64),
        )


_GRIDS: weakref.WeakKeyDictionary[CompiledScene, AccelerationGrid] = weakref.WeakKeyDictionary()


def acceleration_grid(scene: CompiledScene) -> AccelerationGrid:
    """The acceleration structure of a compiled scene, built once per ``CompiledScene`` object."""
    if not isinstance(scene, CompiledScene):
        raise TypeError(f"expected a CompiledScene, got {type(scene).__name__}")
    grid = _GRIDS.get(scene)
    if grid is None:
        grid = AccelerationGrid.build(scene)
        _GRIDS[scene] = grid
    return grid


# ------------------------------------------------------------------------------------------
# Kernels. Hot loops call only inline="always" helpers (spliced in at numba IR level, no call and
# no refcounting left; an ordinary call taking arrays would incref/decref them every time).
# ------------------------------------------------------------------------------------------
@njit(inline="always", cache=True, fastmath=_FM)
def _texel(a, k):
    return np.uint64(np.int64(math.floor(a * k)) & (TEX_SIZE - 1))


@njit(inline="always", cache=True, fastmath=_FM)
def _shade8(face, t):
    """Shading factor of a face seen at depth t, as an integer in [0, 256]."""
    if face == _F_TOP:
        sh = 256.0
    elif face == _F_Z:
        sh = 0.9 * 256.0
    elif face == _F_X:
        sh = 0.8 * 256.0
    elif face == _F_CEIL:
        sh = 0.88 * 256.0
    else:
        sh = 0.7 * 256.0
    return np.uint64(np.int64(sh * max(0.6, 1.0 - 0.025 * t) + 0.5))


_RND = np.uint64(128 | (128 << 21) | (128 << 42))


@njit(inline="always", cache=True, fastmath=_FM)
def _apply_shade(c64, sh8):
    """Packed r | g << 8 | b << 16 of the palette colour c64 (r | g << 21 | b << 42) times sh8 / 256."""
    q = c64 * sh8 + _RND
    return np.uint32(((q >> np.uint64(8)) & np.uint64(0xFF)) | ((q >> np.uint64(21)) & np.uint64(0xFF00))
                     | ((q >> np.uint64(34)) & np.uint64(0xFF0000)))


@njit(inline="always", cache=True, fastmath=_FM)
def _tex_index(tb, a, b, k):
    """Index in the flat texture array of the texel at coordinates (a, b) metres of the tile at
    offset tb, k texels per metre."""
    return np.uint64(tb) + _texel(a, k) * np.uint64(TEX_SIZE) + _texel(b, k)


@njit(inline="always", cache=True, fastmath=_FM)
def _surface_color(tex, mat_pal, mat_kn, mat_tex, m, face, t, x, z, py, dy):
    """Packed colour (r | g << 8 | b << 16) of material m's face ``face`` at depth t along a ray
    from height py with vertical component dy, hitting at (x, z)."""
    a = z if face == _F_X else x
    b = z if face >= _F_TOP else py + t * dy
    lv = np.uint64(tex[_tex_index(mat_tex[m], a, b, mat_kn[m])])
    return _apply_shade(mat_pal[np.uint64(m * NUM_LEVELS) + lv], _shade8(face, t))


# ---- per-frame setup
@njit(inline="always", cache=True, fastmath=_FM)
def _scene_scalars(mati, floorf):
    """(nbox, ceiling material, void floor material, fx0, fz0, 1 / floor resolution, ceiling height)."""
    return mati[0], mati[2], mati[3], floorf[0], floorf[1], floorf[2], floorf[3]


@njit(inline="always", cache=True, fastmath=_FM)
def _grid_scalars(gridf, gridi):
    """(gx0, gz0, cell size, 1 / cell size, gnx, gnz) of the acceleration grid."""
    return gridf[0], gridf[1], gridf[2], gridf[3], gridi[0], gridi[1]


@njit(inline="always", cache=True, fastmath=_FM)
def _camera_frame(yaw, pitch):
    """World camera axes: forward (fwx, fwy, fwz), right (rx, 0, rz), up (upx, upy, upz)."""
    sy, cy = math.sin(yaw), math.cos(yaw)
    sp, cp = math.sin(pitch), math.cos(pitch)
    hx, hz = -sy, -cy  # level forward
    return cp * hx, sp, cp * hz, cy, -sy, -sp * hx, cp, -sp * hz


@njit(inline="always", cache=True, fastmath=_FM)
def _code(m, face):
    """z-buffer code of material (or sentinel) m seen on face ``face``: (m + 3) * 8 + face."""
    return (m + 3) * 8 + face


@njit(inline="always", cache=True, fastmath=_FM)
def _row_setup(H, f, py, hc, fwy, upy):
    """Per image row, the same for every column: (yc, the row's y_c; ivy, 1 / the rays' vertical
    component fwy + yc upy, or _BIG when 0; rowface, the face code of a box's horizontal face seen
    by the row; base_t, base_c: the z-buffer prefill, nearest floor / ceiling hit and its code)."""
    yc = np.empty(H)
    ivy = np.empty(H)
    rowface = np.empty(H, np.int64)
    base_t = np.empty(H)
    base_c = np.empty(H, np.int64)
    for v in range(H):
        y = (H * 0.5 - v - 0.5) / f
        yc[v] = y
        dy = fwy + y * upy
        rowface[v] = _F_TOP if dy < 0.0 else _F_BOTTOM
        best = _INF
        bc = _code(_M_NONE, 0)
        inv = _BIG
        if dy != 0.0:
            inv = 1.0 / dy
            tfl = -py * inv
            tce = (hc - py) * inv
            if tfl > 0.0:
                best = tfl
                bc = _code(_M_FLOOR, _F_TOP)
            if tce > 0.0 and tce < best:
                best = tce
                bc = _code(_M_CEIL, _F_CEIL)
        ivy[v] = inv
        base_t[v] = best
        base_c[v] = bc
    return yc, ivy, rowface, base_t, base_c


# ---- materials of floor and ceiling hits
@njit(inline="always", cache=True, fastmath=_FM)
def _floor_room(floor_room, x, z, fx0, fz0, fires):
    """Room index of the floor raster cell under (x, z), -1 outside every room (or the raster)."""
    fi = math.floor((x - fx0) * fires)
    fj = math.floor((z - fz0) * fires)
    if fi >= 0.0 and fj >= 0.0 and fi < floor_room.shape[0] and fj < floor_room.shape[1]:
        return np.int64(floor_room[np.uint64(fi), np.uint64(fj)])
    return np.int64(-1)


@njit(inline="always", cache=True, fastmath=_FM)
def _floor_material(floor_room, x, z, fx0, fz0, fires, nbox, void_mat):
    """Material of the floor at (x, z): its room's, or the void material outside every room."""
    r = _floor_room(floor_room, x, z, fx0, fz0, fires)
    return nbox + r if r >= 0 else void_mat


@njit(inline="always", cache=True, fastmath=_FM)
def _hit_material(m, x, z, floor_room, fx0, fz0, fires, nbox, ceil_mat, void_mat):
    """Material of a hit at (x, z) on z-buffer material m: a box index, _M_FLOOR or _M_CEIL."""
    if m == _M_FLOOR:
        return _floor_material(floor_room, x, z, fx0, fz0, fires, nbox, void_mat)
    if m == _M_CEIL:
        return ceil_mat
    return m


# ---- 2D DDA over the acceleration grid and slab tests
@njit(inline="always", cache=True, fastmath=_FM)
def _inverse(d):
    """(is the direction component d zero, 1 / d or _BIG if so)."""
    zero = abs(d) <= 1e-300
    return zero, 1.0 / d if not zero else _BIG


@njit(inline="always", cache=True, fastmath=_FM)
def _slab(lo, hi, p, inv):
    """Entry and exit t of the line p + t d (inv = 1 / d) through the slab [lo, hi]."""
    t1 = (lo - p) * inv
    t2 = (hi - p) * inv
    return min(t1, t2), max(t1, t2)


@njit(inline="always", cache=True, fastmath=_FM)
def _slab_hit(lo, hi, p, inv, zero):
    """Entry and exit t of the line p + t d through the slab [lo, hi]. A line with no component
    along the axis (``zero``) is inside it for all t, (-inf, inf), if lo <= p <= hi, and else
    never: the empty (inf, -inf), which every caller's entry <= exit test rejects."""
    if zero:
        if lo <= p <= hi:
            return -_INF, _INF
        return _INF, -_INF
    return _slab(lo, hi, p, inv)


@njit(inline="always", cache=True, fastmath=_FM)
def _dda_axis(p, d, inv, t, g0, cs, icell, n):
    """DDA start along one grid axis at ray parameter t: (cell index, step, t of the next cell
    boundary, t per cell); step 0 and infinite t when the ray has no component along the axis."""
    i = int(min(max(math.floor((p + t * d - g0) * icell), 0.0), n - 1.0))
    if abs(d) > 1e-300:
        return i, 1 if d > 0 else -1, (g0 + (i + (1 if d > 0 else 0)) * cs - p) * inv, cs * abs(inv)
    return i, 0, _INF, _INF


@njit(inline="always", cache=True, fastmath=_FM)
def _dda_start(px, pz, dx, dz, gx0, gz0, cs, icell, gnx, gnz):
    """2D DDA of the ray (px, pz) + t (dx, dz) over the grid: (zx, idx, zz, idz: see ``_inverse``;
    tcur, the t where the walk starts, max(entry t, 0); tg1, the t where the ray leaves the grid
    (it misses the grid if tcur > tg1); the start cell i, j; the steps si, sj; the t of the next
    x / z cell boundaries tmx, tmz; the t per cell tdx, tdz)."""
    zx, idx = _inverse(dx)
    zz, idz = _inverse(dz)
    axn, axf = _slab(gx0, gx0 + gnx * cs, px, idx)
    azn, azf = _slab(gz0, gz0 + gnz * cs, pz, idz)
    tcur = max(max(axn, azn), 0.0)
    i, si, tmx, tdx = _dda_axis(px, dx, idx, tcur, gx0, cs, icell, gnx)
    j, sj, tmz, tdz = _dda_axis(pz, dz, idz, tcur, gz0, cs, icell, gnz)
    return zx, idx, zz, idz, tcur, min(axf, azf), i, j, si, sj, tmx, tmz, tdx, tdz


@njit(inline="always", cache=True, fastmath=_FM)
def _dda_step(i, j, si, sj, tmx, tmz, tdx, tdz, gnx, gnz):
    """Into the next cell along the ray: (i, j, tmx, tmz, still on the grid)."""
    if tmx < tmz:
        i += si
        tmx += tdx
        return i, j, tmx, tmz, not (i < 0 or i >= gnx)
    j += sj
    tmz += tdz
    return i, j, tmx, tmz, not (j < 0 or j >= gnz)


@njit(inline="always", cache=True, fastmath=_FM)
def _footprint_hit(stamp, tag, boxes, b, px, pz, idx, idz, zx, zz):
    """Slab test of box b's footprint against the 2D ray (px, pz) + t (dx, dz), once per ray
    ``tag`` (a box spans several cells; ``stamp`` marks it tested): (False if already tested,
    else True and txn, txf, tzn, tzf, the ``_slab_hit`` entry and exit t of the x and z slabs)."""
    if stamp[b] == tag:
        return False, 0.0, 0.0, 0.0, 0.0
    stamp[b] = tag
    txn, txf = _slab_hit(boxes[b, 0], boxes[b, 3], px, idx, zx)
    tzn, tzf = _slab_hit(boxes[b, 2], boxes[b, 5], pz, idz, zz)
    return True, txn, txf, tzn, tzf


# ---- per-column z-buffer rows
@njit(inline="always", cache=True, fastmath=_FM)
def _row_span(ymin, ymax, hv, f, lo, hi):
    """Rows within [lo, hi] whose y_c can be in [ymin, ymax] (with a margin of a row): (any, va, vb)."""
    fa = hv - ymax * f
    fb = hv - ymin * f
    if fb < lo or fa > hi:
        return False, lo, hi
    return True, lo if fa < lo else max(int(fa), lo), hi if fb > hi - 1 else min(int(fb) + 1, hi)


@njit(inline="always", cache=True, fastmath=_FM)
def _unresolved_rows(dep, lo, hi, t):
    """Shrink the row range [lo, hi] (empty: lo > hi) past its rows already nearer than t."""
    while lo <= hi and dep[np.uint64(lo)] < t:
        lo += 1
    while hi >= lo and dep[np.uint64(hi)] < t:
        hi -= 1
    return lo, hi


_BLOCK = 16  # columns walked together, then copied out row by row (row-major friendly)


@njit(inline="always", cache=True, fastmath=_FM)
def _store_block(rgb, depth_out, inst_out, do_rgb, u0, nb, ot, oi, oc):
    """Copy a block of columns (B, H) into the row-major outputs."""
    H = depth_out.shape[0]
    if nb == _BLOCK:  # constant trip counts: unrolled, one output at a time
        for v in range(H):
            uv = np.uint64(v)
            for bi in range(_BLOCK):
                depth_out[uv, np.uint64(u0 + bi)] = ot[np.uint64(bi), uv]
        for v in range(H):
            uv = np.uint64(v)
            for bi in range(_BLOCK):
                inst_out[uv, np.uint64(u0 + bi)] = oi[np.uint64(bi), uv]
        if do_rgb:
            for v in range(H):
                uv = np.uint64(v)
                for bi in range(_BLOCK):
                    u = np.uint64(u0 + bi)
                    c = oc[np.uint64(bi), uv]
                    rgb[uv, u, 0] = c
                    rgb[uv, u, 1] = c >> 8
                    rgb[uv, u, 2] = c >> 16
    else:
        for v in range(H):
            uv = np.uint64(v)
            for bi in range(nb):
                ub = np.uint64(bi)
                u = np.uint64(u0 + bi)
                depth_out[uv, u] = ot[ub, uv]
                inst_out[uv, u] = oi[ub, uv]
                if do_rgb:
                    c = oc[ub, uv]
                    rgb[uv, u, 0] = c
                    rgb[uv, u, 1] = c >> 8
                    rgb[uv, u, 2] = c >> 16


@njit(cache=True, fastmath=_FM, nogil=True)
def _render_level(rgb, depth_out, inst_out, do_rgb, px, py, pz, yaw, f,
                  boxes, cell_start, cell_items, gridf, gridi, floor_room, floorf,
                  mat_pal, mat_kn, mat_tex, mat_inst, mati, tex):
    H, W = depth_out.shape
    nbox, ceil_mat, void_mat, fx0, fz0, fires, hc = _scene_scalars(mati, floorf)
    sy = math.sin(yaw)
    cy = math.cos(yaw)
    # per-row slopes s (rays (dx, s, dz)) and the floor / ceiling z-buffer prefill
    s, inv_s, rowface, base_t, base_c = _row_setup(H, f, py, hc, 0.0, 1.0)

    B = _BLOCK
    dep = np.empty(H)
    code = np.empty(H + 1, np.int64)
    code[H] = -1  # sentinel ending every run
    ot = np.empty((B, H), np.float32)
    oi = np.empty((B, H), np.int32)
    oc = np.empty((B, H), np.uint32)
    stamp = np.zeros(max(nbox, 1), np.int64)
    gx0, gz0, cs, icell, gnx, gnz = _grid_scalars(gridf, gridi)
    hv = H * 0.5 - 0.5
    vh = H // 2 if H % 2 == 1 else -1  # the exactly horizontal row, if any

    for u0 in range(0, W, B):
        nb = min(B, W - u0)
        for bi in range(nb):
            u = u0 + bi
            xc = (u + 0.5 - W * 0.5) / f
            dx = -sy + xc * cy
            dz = -cy - xc * sy
            tag = u + 1
            # ---- walk the column's 2D ray through the grid, filling the z-buffer (dep, code)
            for v in range(H):
                uv = np.uint64(v)
                dep[uv] = base_t[uv]
                code[uv] = base_c[uv]
            lo = 0
            hi = H - 1
            zx, idx, zz, idz, tcur, tg1, i, j, si, sj, tmx, tmz, tdx, tdz = _dda_start(px, pz, dx, dz, gx0, gz0, cs,
                                                                                     icell, gnx, gnz)
            walking = nbox > 0 and not tcur > tg1
            while walking:
                cell = i * gnz + j
                for k in range(cell_start[cell], cell_start[cell + 1]):
                    b = cell_items[k]
                    new, txn, txf, tzn, tzf = _footprint_hit(stamp, tag, boxes, b, px, pz, idx, idz, zx, zz)
                    if not new:
                        continue
                    tout = min(txf, tzf)
                    if txn > tzn:
                        tin = txn
                        side = _F_X
                    else:
                        tin = tzn
                        side = _F_Z
                    if tout < tin or tout <= 0.0:  # misses the footprint (or runs beside it), or behind
                        continue
                    ylo = boxes[b, 1] - py
                    yhi = boxes[b, 4] - py
                    # slope range [slo, shi] of the rows that can hit the box
                    if tin > 0.0:
                        iin = 1.0 / tin
                        iout = 1.0 / tout
                        slo = min(ylo * iin, ylo * iout)
                        shi = max(yhi * iin, yhi * iout)
                    elif yhi < 0.0:
                        slo = -_BIG
                        shi = yhi / tout
                    elif ylo > 0.0:
                        slo = ylo / tout
                        shi = _BIG
                    else:
                        continue  # the camera is inside the box
                    rows, va, vb = _row_span(slo, shi, hv, f, lo, hi)
                    if not rows:
                        continue
                    cb = _code(b, 0)
                    cside = cb + side
                    for kk in range(vb - va + 1):
                        vv = np.uint64(va + kk)
                        iv = inv_s[vv]
                        q1 = ylo * iv
                        q2 = yhi * iv
                        ty0 = min(q1, q2)
                        t0 = max(tin, ty0)
                        t1 = min(tout, max(q1, q2))
                        d = dep[vv]
                        oc0 = code[vv]
                        # nearer wins; at equal depth the lower box index (floor and ceiling first)
                        ok = (t0 <= t1) & (t0 > 0.0) & ((t0 < d) | ((t0 == d) & (cb < (oc0 & -8))))
                        cc = cside if tin >= ty0 else cb + rowface[vv]
                        dep[vv] = t0 if ok else d
                        code[vv] = cc if ok else oc0
                    if yhi == 0.0 and tin > 0.0 and va <= vh <= vb:
                        # the exactly horizontal row grazes the top face: inside the y slab, it hits the side
                        d = dep[np.uint64(vh)]
                        if tin < d or (tin == d and cb < (code[np.uint64(vh)] & -8)):
                            dep[np.uint64(vh)] = tin
                            code[np.uint64(vh)] = cside
                texit = min(tmx, tmz)
                lo, hi = _unresolved_rows(dep, lo, hi, texit)
                if lo > hi or texit >= tg1:
                    break
                i, j, tmx, tmz, walking = _dda_step(i, j, si, sj, tmx, tmz, tdx, tdz, gnx, gnz)

            # resolve materials and shade, in column order, run by run of equal codes (coherent)
            ub = np.uint64(bi)
            v = 0
            while v < H:
                c = code[np.uint64(v)]
                e = v + 1
                while code[np.uint64(e)] == c:
                    e += 1
                m = (c >> 3) - 3
                face = c & 7
                if m == _M_NONE:
                    for w in range(v, e):
                        uw = np.uint64(w)
                        ot[ub, uw] = _INF
                        oi[ub, uw] = 0
                        oc[ub, uw] = 0
                elif face <= _F_Z:  # box side: t and the horizontal texture coordinate are constant
                    t = dep[np.uint64(v)]
                    inst = mat_inst[m]
                    for w in range(v, e):
                        uw = np.uint64(w)
                        ot[ub, uw] = t
                        oi[ub, uw] = inst
                    if do_rgb:
                        kn = mat_kn[m]
                        pb = np.uint64(m * NUM_LEVELS)
                        sh8 = _shade8(face, t)
                        base = np.uint64(mat_tex[m]) + _texel(pz + t * dz if face == _F_X else px + t * dx, kn) * np.uint64(TEX_SIZE)
                        if mat_tex[m] < _TEX_VARY_B:  # PLAIN / STRIPES: constant along the column
                            col = _apply_shade(mat_pal[pb + np.uint64(tex[base])], sh8)
                            for w in range(v, e):
                                oc[ub, np.uint64(w)] = col
                        else:
                            ky = py * kn
                            tk = t * kn
                            for w in range(v, e):
                                uw = np.uint64(w)
                                ib = np.uint64(np.int64(math.floor(ky + tk * s[uw])) & (TEX_SIZE - 1))
                                oc[ub, uw] = _apply_shade(mat_pal[pb + np.uint64(tex[base + ib])], sh8)
                else:  # horizontal surfaces (floor, ceiling, box tops and bottoms): t varies per row
                    room = -2
                    inst = 0
                    kn = 1.0
                    tb = np.uint64(0)
                    pb = np.uint64(0)
                    if m >= 0 or m == _M_CEIL:
                        if m == _M_CEIL:
                            m = ceil_mat
                        inst = mat_inst[m]
                        kn = mat_kn[m]
                        tb = np.uint64(mat_tex[m])
                        pb = np.uint64(m * NUM_LEVELS)
                    for w in range(v, e):
                        uw = np.uint64(w)
                        t = dep[uw]
                        x = px + t * dx
                        z = pz + t * dz
                        if m == _M_FLOOR:  # the room under the hit point
                            r = _floor_room(floor_room, x, z, fx0, fz0, fires)
                            if r != room:
                                room = r
                                mf = nbox + r if r >= 0 else void_mat
                                inst = mat_inst[mf]
                                kn = mat_kn[mf]
                                tb = np.uint64(mat_tex[mf])
                                pb = np.uint64(mf * NUM_LEVELS)
                        ot[ub, uw] = t
                        oi[ub, uw] = inst
                        if do_rgb:
                            lv = np.uint64(tex[_tex_index(tb, x, z, kn)])
                            oc[ub, uw] = _apply_shade(mat_pal[pb + lv], _shade8(face, t))
                v = e
        _store_block(rgb, depth_out, inst_out, do_rgb, u0, nb, ot, oi, oc)


# ------------------------------------------------------------------------------------------
# Tilted camera: column planes
# ------------------------------------------------------------------------------------------
@njit(cache=True, fastmath=_FM, nogil=True)
def _render_tilted(rgb, depth_out, inst_out, do_rgb, px, py, pz, yaw, pitch, f,
                   boxes, cell_start, cell_items, gridf, gridi, floor_room, floorf,
                   mat_pal, mat_kn, mat_tex, mat_inst, mati, tex):
    """Any pitch. Each image column is a plane through the camera (not vertical unless level).
    Boxes are culled and sorted by a lower bound of their z-depth once per frame; per column, those
    the column plane cuts fill the rows their projection can cover (exact per-row slab tests into
    a z-buffer), until every row is nearer than the next box's bound."""
    H, W = depth_out.shape
    nbox, ceil_mat, void_mat, fx0, fz0, fires, hc = _scene_scalars(mati, floorf)
    fwx, fwy, fwz, rx, rz, upx, upy, upz = _camera_frame(yaw, pitch)
    # column plane normals: (forward + xc right) x up = nf + xc nr
    nfx, nfy, nfz = fwy * upz - fwz * upy, fwz * upx - fwx * upz, fwx * upy - fwy * upx
    nrx, nry, nrz = -rz * upy, rz * upx - rx * upz, rx * upy

    # rows: the vertical ray component does not depend on the column
    yc, ivy, rowface, base_t, base_c = _row_setup(H, f, py, hc, fwy, upy)

    # boxes in front of the camera, sorted by a lower bound of their z-depth
    lbs = np.empty(nbox)
    ids = np.empty(nbox, np.int64)
    nc = 0
    for b in range(nbox):
        lox, loy, loz = boxes[b, 0] - px, boxes[b, 1] - py, boxes[b, 2] - pz
        hix, hiy, hiz = boxes[b, 3] - px, boxes[b, 4] - py, boxes[b, 5] - pz
        ub = max(lox * fwx, hix * fwx) + max(loy * fwy, hiy * fwy) + max(loz * fwz, hiz * fwz)
        if ub > 0.0:
            lbs[nc] = min(lox * fwx, hix * fwx) + min(loy * fwy, hiy * fwy) + min(loz * fwz, hiz * fwz)
            ids[nc] = b
            nc += 1
    order = np.argsort(lbs[:nc], kind="mergesort")
    rel = np.empty((nc, 6))  # box bounds relative to the camera, sorted
    slb = np.empty(nc + 1)
    sid = np.empty(nc, np.int64)
    cf = np.empty((nc, 8))  # per corner: forward, right and up coordinates
    cr = np.empty((nc, 8))
    cu = np.empty((nc, 8))
    for k in range(nc):
        b = ids[order[k]]
        sid[k] = b
        slb[k] = lbs[order[k]]
        for a in range(3):
            rel[k, a] = boxes[b, a] - (px, py, pz)[a]
            rel[k, 3 + a] = boxes[b, 3 + a] - (px, py, pz)[a]
        for c in range(8):
            x = rel[k, 3 if c & 1 else 0]
            y = rel[k, 4 if c & 2 else 1]
            z = rel[k, 5 if c & 4 else 2]
            cf[k, c] = x * fwx + y * fwy + z * fwz
            cr[k, c] = x * rx + z * rz
            cu[k, c] = x * upx + y * upy + z * upz
    slb[nc] = _INF

    B = _BLOCK
    hv = H * 0.5 - 0.5
    dep = np.empty(H)
    code = np.empty(H, np.int64)
    ivx = np.empty(H)
    ivz = np.empty(H)
    ot = np.empty((B, H), np.float32)
    oi = np.empty((B, H), np.int32)
    oc = np.empty((B, H), np.uint32)
    for u0 in range(0, W, B):
        nb = min(B, W - u0)
        for bi in range(nb):
            xc = (u0 + bi + 0.5 - W * 0.5) / f
            ax = fwx + xc * rx
            az = fwz + xc * rz
            q = 1.0 + xc * xc
            nx, ny, nz = nfx + xc * nrx, nfy + xc * nry, nfz + xc * nrz
            zx = ax == 0.0 and upx == 0.0  # the whole column has no x (z) component
            zz = az == 0.0 and upz == 0.0
            for v in range(H):
                uv = np.uint64(v)
                dx = ax + yc[uv] * upx
                dz = az + yc[uv] * upz
                ivx[uv] = 1.0 / dx if dx != 0.0 else _BIG
                ivz[uv] = 1.0 / dz if dz != 0.0 else _BIG
                dep[uv] = base_t[uv]
                code[uv] = base_c[uv]
            lo = 0
            hi = H - 1
            for k in range(nc):
                lo, hi = _unresolved_rows(dep, lo, hi, slb[k])
                if lo > hi:
                    break
                lox, loy, loz, hix, hiy, hiz = rel[k, 0], rel[k, 1], rel[k, 2], rel[k, 3], rel[k, 4], rel[k, 5]
                # does the column plane cut the box?
                smin = min(lox * nx, hix * nx) + min(loy * ny, hiy * ny) + min(loz * nz, hiz * nz)
                smax = max(lox * nx, hix * nx) + max(loy * ny, hiy * ny) + max(loz * nz, hiz * nz)
                if smin > 0.0 or smax < 0.0:
                    continue
                if zx:
                    if lox > 0.0 or hix < 0.0:
                        continue
                    if hix == 0.0:
                        hix = 1e-280  # inclusive slab when the ray runs in the box's max-x face
                if zz:
                    if loz > 0.0 or hiz < 0.0:
                        continue
                    if hiz == 0.0:
                        hiz = 1e-280
                # rows the box's projection onto the plane can cover
                va = lo
                vb = hi
                ymn = _INF
                ymx = -_INF
                front = True
                for c in range(8):
                    al = cf[k, c] + xc * cr[k, c]
                    if al <= 0.0:
                        front = False
                        break
                    yy = cu[k, c] * q / al
                    ymn = min(ymn, yy)
                    ymx = max(ymx, yy)
                if front:
                    rows, va, vb = _row_span(ymn, ymx, hv, f, lo, hi)
                    if not rows:
                        continue
                b = sid[k]
                cb = _code(b, 0)
                for kk in range(vb - va + 1):
                    vv = np.uint64(va + kk)
                    x1 = lox * ivx[vv]
                    x2 = hix * ivx[vv]
                    y1 = loy * ivy[vv]
                    y2 = hiy * ivy[vv]
                    z1 = loz * ivz[vv]
                    z2 = hiz * ivz[vv]
                    txn = min(x1, x2)
                    tzn = min(z1, z2)
                    tn = max(txn, max(min(y1, y2), tzn))
                    tf = min(max(x1, x2), min(max(y1, y2), max(z1, z2)))
                    d = dep[vv]
                    oc0 = code[vv]
                    ok = (tn <= tf) & (tn > 0.0) & ((tn < d) | ((tn == d) & (cb < (oc0 & -8))))
                    fc = _F_X if tn == txn else (_F_Z if tn == tzn else rowface[vv])
                    dep[vv] = tn if ok else d
                    code[vv] = cb + fc if ok else oc0
            # resolve materials and shade this column
            ub = np.uint64(bi)
            for v in range(H):
                uv = np.uint64(v)
                t = dep[uv]
                c = code[uv]
                m = (c >> 3) - 3
                if m == _M_NONE:
                    ot[ub, uv] = _INF
                    oi[ub, uv] = 0
                    oc[ub, uv] = 0
                    continue
                x = px + t * (ax + yc[uv] * upx)
                z = pz + t * (az + yc[uv] * upz)
                m = _hit_material(m, x, z, floor_room, fx0, fz0, fires, nbox, ceil_mat, void_mat)
                ot[ub, uv] = t
                oi[ub, uv] = mat_inst[m]
                if do_rgb:
                    oc[ub, uv] = _surface_color(tex, mat_pal, mat_kn, mat_tex, m, c & 7, t, x, z,
                                                py, fwy + yc[uv] * upy)
        _store_block(rgb, depth_out, inst_out, do_rgb, u0, nb, ot, oi, oc)


# ------------------------------------------------------------------------------------------
# General rays: per-ray 2D DDA with 3D slab tests (cast_rays, render_general)
# ------------------------------------------------------------------------------------------
@njit(cache=True, fastmath=_FM, nogil=True)
def _trace_rays(ox, oy, oz, dirs, tmax, out_t, out_m, out_f, stamp, tag0,
                boxes, cell_start, cell_items, gridf, gridi, hc):
    """Nearest hit with t in (0, tmax[r]] of each ray (ox, oy, oz)[r] + t dirs[r]: writes t (inf if
    none), the material index or a sentinel (_M_NONE / _M_FLOOR / _M_CEIL) and the face code."""
    n = dirs.shape[0]
    nbox = boxes.shape[0]
    gx0, gz0, cs, icell, gnx, gnz = _grid_scalars(gridf, gridi)
    for r in range(n):
        tag = tag0 + r
        dx, dy, dz = dirs[r, 0], dirs[r, 1], dirs[r, 2]
        tm = tmax[r]
        best = _INF
        bm = _M_NONE
        bf = _F_TOP
        if dy != 0.0:
            tfl = -oy[r] / dy
            tce = (hc - oy[r]) / dy
            if tfl > 0.0:
                best = tfl
                bm = _M_FLOOR
            if tce > 0.0 and tce < best:
                best = tce
                bm = _M_CEIL
                bf = _F_CEIL
        if nbox > 0 and (dx != 0.0 or dy != 0.0 or dz != 0.0):
            rx, ry, rz = ox[r], oy[r], oz[r]
            zy, idy = _inverse(dy)
            zx, idx, zz, idz, tcur, tg1, i, j, si, sj, tmx, tmz, tdx, tdz = _dda_start(rx, rz, dx, dz, gx0, gz0, cs,
                                                                                     icell, gnx, gnz)
            walking = tcur <= tg1 and tcur < min(best, tm)
            while walking:
                cell = i * gnz + j
                for k in range(cell_start[cell], cell_start[cell + 1]):
                    b = cell_items[k]
                    new, txn, txf, tzn, tzf = _footprint_hit(stamp, tag, boxes, b, rx, rz, idx, idz, zx, zz)
                    if not new:
                        continue
                    tyn, tyf = _slab_hit(boxes[b, 1], boxes[b, 4], ry, idy, zy)
                    tn = max(txn, max(tyn, tzn))
                    tf = min(txf, min(tyf, tzf))
                    if tn <= tf and tn > 0.0 and (tn < best or (tn == best and 0 <= bm and b < bm)):
                        best = tn
                        bm = b
                        if tn == txn:
                            bf = _F_X
                        elif tn == tzn:
                            bf = _F_Z
                        elif dy < 0.0:
                            bf = _F_TOP
                        else:
                            bf = _F_BOTTOM
                texit = min(tmx, tmz)
                if best < texit or texit >= tg1 or texit >= tm:
                    break
                i, j, tmx, tmz, walking = _dda_step(i, j, si, sj, tmx, tmz, tdx, tdz, gnx, gnz)
        if best > tm:
            best = _INF
            bm = _M_NONE
        out_t[r] = best
        out_m[r] = bm
        out_f[r] = bf


@njit(cache=True, fastmath=_FM, nogil=True)
def _render_general(rgb, depth_out, inst_out, do_rgb, px, py, pz, yaw, pitch, f,
                    boxes, cell_start, cell_items, gridf, gridi, floor_room, floorf,
                    mat_pal, mat_kn, mat_tex, mat_inst, mati, tex):
    H, W = depth_out.shape
    nbox, ceil_mat, void_mat, fx0, fz0, fires, hc = _scene_scalars(mati, floorf)
    fwx, fwy, fwz, rx, rz, upx, upy, upz = _camera_frame(yaw, pitch)
    stamp = np.zeros(max(nbox, 1), np.int64)
    ox = np.full(W, px)
    oy = np.full(W, py)
    oz = np.full(W, pz)
    tmax = np.full(W, _INF)
    dirs = np.empty((W, 3))
    rt = np.empty(W)
    rm = np.empty(W, np.int64)
    rf = np.empty(W, np.int64)
    for v in range(H):
        yc = (H * 0.5 - v - 0.5) / f
        for u in range(W):
            xc = (u + 0.5 - W * 0.5) / f
            dirs[u, 0] = fwx + xc * rx + yc * upx
            dirs[u, 1] = fwy + yc * upy
            dirs[u, 2] = fwz + xc * rz + yc * upz
        _trace_rays(ox, oy, oz, dirs, tmax, rt, rm, rf, stamp, v * W + 1,
                    boxes, cell_start, cell_items, gridf, gridi, hc)
        for u in range(W):
            t = rt[u]
            m = rm[u]
            if m == _M_NONE:
                depth_out[v, u] = _INF
                inst_out[v, u] = 0
                if do_rgb:
                    rgb[v, u, 0] = 0
                    rgb[v, u, 1] = 0
                    rgb[v, u, 2] = 0
                continue
            x = px + t * dirs[u, 0]
            z = pz + t * dirs[u, 2]
            m = _hit_material(m, x, z, floor_room, fx0, fz0, fires, nbox, ceil_mat, void_mat)
            depth_out[v, u] = t
            inst_out[v, u] = mat_inst[m]
            if do_rgb:
                col = _surface_color(tex, mat_pal, mat_kn, mat_tex, m, rf[u], t, x, z, py, dirs[u, 1])
                rgb[v, u, 0] = col
                rgb[v, u, 1] = col >> 8
                rgb[v, u, 2] = col >> 16


@njit(cache=True, fastmath=_FM, nogil=True)
def _cast_rays(origins, directions, max_t, t_out, inst_out,
               boxes, cell_start, cell_items, gridf, gridi, floor_room, floorf, mat_inst, mati):
    n = origins.shape[0]
    nbox, ceil_mat, void_mat, fx0, fz0, fires, hc = _scene_scalars(mati, floorf)
    stamp = np.zeros(max(nbox, 1), np.int64)
    rm = np.empty(n, np.int64)
    rf = np.empty(n, np.int64)
    ox = np.ascontiguousarray(origins[:, 0])
    oy = np.ascontiguousarray(origins[:, 1])
    oz = np.ascontiguousarray(origins[:, 2])
    _trace_rays(ox, oy, oz, directions, max_t, t_out, rm, rf, stamp, 1,
                boxes, cell_start, cell_items, gridf, gridi, hc)
    for r in range(n):
        m = rm[r]
        if m == _M_NONE:
            inst_out[r] = 0
        elif m == _M_FLOOR:
            t = t_out[r]
            x, z = ox[r] + t * directions[r, 0], oz[r] + t * directions[r, 2]
            inst_out[r] = mat_inst[_floor_material(floor_room, x, z, fx0, fz0, fires, nbox, void_mat)]
        elif m == _M_CEIL:
            inst_out[r] = mat_inst[ceil_mat]
        else:
            inst_out[r] = mat_inst[m]


# ------------------------------------------------------------------------------------------
# Public API
# ------------------------------------------------------------------------------------------
class RenderOutput(NamedTuple):
    """One frame. ``rgb`` (H, W, 3) uint8 (None when rendered without RGB), ``depth`` (H, W)
    float32 z-depth in metres along the optical axis (inf: nothing hit), ``instance`` (H, W)
    int32 instance ids (0: nothing)."""

    rgb: np.ndarray | None
    depth: np.ndarray
    instance: np.ndarray


def cast_rays(scene: CompiledScene, origins, directions, max_t=np.inf) -> tuple[np.ndarray, np.ndarray]:
    """First hit of each ray ``origins[i] + t * directions[i]``, t in (0, max_t], against the boxes,
    the floor and the ceiling of ``scene``.

    ``origins``/``directions`` (N, 3) (or (3,) for one ray); directions need not be unit and t is in
    units of the direction vector. ``max_t`` a scalar or (N,) array. Returns ``t`` (N,) float64
    (inf where nothing is hit within max_t) and ``instance`` (N,) int32 (0 there).
    """
    grid = acceleration_grid(scene)
    o = np.require(origins, dtype=np.float64, requirements=("C", "W"))
    d = np.require(directions, dtype=np.float64, requirements=("C", "W"))
    if o.ndim == 1:
        o = o.reshape(1, -1)
    if d.ndim == 1:
        d = d.reshape(1, -1)
    if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
        raise ValueError(f"origins and directions must both be (N, 3); got {np.shape(origins)} and {np.shape(directions)}")
    n = o.shape[0]
    mt = np.empty(n, dtype=np.float64)
    mt[:] = max_t
    t = np.empty(n, dtype=np.float64)
    inst = np.empty(n, dtype=np.int32)
    if n:
        _cast_rays(o, d, mt, t, inst, grid.boxes, grid.cell_start, grid.cell_items, grid.gridf, grid.gridi,
                   grid.floor_room, grid.floorf, grid.mat_inst, grid.mati)
    return t, inst


def _free_refcount() -> int:
    """What ``FramePool.get`` sees for a pooled array nobody else holds (the list, the loop
    variable, the call's argument: 3 on CPython 3.11), measured the same way so that an
    interpreter counting differently can only make recycling less eager, never unsafe."""
    pool = [np.empty(1)]
    for a in pool:
        return sys.getrefcount(a)
    return -1


_FREE_REFCOUNT = _free_refcount()


def camera_axes(yaw: float, pitch: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World (forward, right, up) unit vectors of a camera at ``yaw`` / ``pitch`` (module docstring)."""
    sy, cy, sp, cp = math.sin(yaw), math.cos(yaw), math.sin(pitch), math.cos(pitch)
    h = np.array([-sy, 0.0, -cy])
    fwd = cp * h + np.array([0.0, sp, 0.0])
    up = -sp * h + np.array([0.0, cp, 0.0])
    return fwd, np.array([cy, 0.0, -sy]), up


class FramePool:
    """Output arrays of one renderer, recycled once nothing else references them (which avoids
    page-faulting fresh memory every frame): kind 0 depth float32, 1 instance int32, 2 RGB uint8."""

    SIZE = 4

    def __init__(self, height: int, width: int):
        self.height, self.width = height, width
        self._pools: tuple[list, list, list] = ([], [], [])

    def get(self, kind: int) -> np.ndarray:
        pool = self._pools[kind]
        for a in pool:
            if sys.getrefcount(a) == _FREE_REFCOUNT:
                return a
        shape = (self.height, self.width, 3) if kind == 2 else (self.height, self.width)
        a = np.empty(shape, dtype=(np.float32, np.int32, np.uint8)[kind])
        if len(pool) < self.SIZE:
            pool.append(a)
        return a


def _check_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def check_camera(width, height, hfov_deg) -> tuple[int, int, float, float]:
    """(width, height, hfov_deg, focal length in pixels) of a camera, validated."""
    w, h = _check_int("width", width), _check_int("height", height)
    if isinstance(hfov_deg, bool) or not isinstance(hfov_deg, numbers.Real) or not (0.0 < float(hfov_deg) < 180.0):
        raise ValueError(f"hfov_deg must be a number in (0, 180) degrees, got {hfov_deg!r}")
    return w, h, float(hfov_deg), (w / 2.0) / math.tan(math.radians(float(hfov_deg)) / 2.0)


class Renderer:
    """Renders RGB, z-depth and instance images of a compiled scene (see the module docstring for
    the camera conventions). ``scene`` may be a ``Scene`` (compiled here) or a ``CompiledScene``."""

    def __init__(self, scene: CompiledScene | Scene, width: int, height: int, hfov_deg: float):
        if isinstance(scene, Scene):
            scene = scene.compile()
        if not isinstance(scene, CompiledScene):
            raise TypeError(f"scene must be a Scene or CompiledScene, got {type(scene).__name__}")
        self.width, self.height, self.hfov_deg, self.focal = check_camera(width, height, hfov_deg)
        self.scene = scene
        self.grid = acceleration_grid(scene)
        g = self.grid
        self._args = (g.boxes, g.cell_start, g.cell_items, g.gridf, g.gridi, g.floor_room, g.floorf,
                      g.mat_pal, g.mat_kn, g.mat_tex, g.mat_inst, g.mati, _TEX_FLAT)
        self._no_rgb = np.zeros((1, 1, 3), dtype=np.uint8)
        self._frames = FramePool(self.height, self.width)
        self._lock = threading.Lock()

    @property
    def fx(self) -> float:
        return self.focal

    @property
    def fy(self) -> float:
        return self.focal

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan((self.height / 2.0) / self.focal))

    @property
    def K(self) -> np.ndarray:
        """Intrinsics in pixel-index coordinates (u right, v down): principal point ((W-1)/2, (H-1)/2)."""
        return np.array([[self.focal, 0.0, (self.width - 1) / 2.0],
                         [0.0, self.focal, (self.height - 1) / 2.0],
                         [0.0, 0.0, 1.0]])

    def camera_axes(self, yaw: float, pitch: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World (forward, right, up) unit vectors of the camera."""
        return camera_axes(yaw, pitch)

    def ray_directions(self, yaw: float, pitch: float = 0.0) -> np.ndarray:
        """(H, W, 3) world ray of every pixel, with unit component along the optical axis."""
        fwd, right, up = self.camera_axes(yaw, pitch)
        xc = (np.arange(self.width) + 0.5 - self.width / 2.0) / self.focal
        yc = (self.height / 2.0 - np.arange(self.height) - 0.5) / self.focal
        return fwd + xc[None, :, None] * right + yc[:, None, None] * up

    def render(self, position, yaw: float, pitch: float = 0.0, rgb: bool = True) -> RenderOutput:
        """Render from camera ``position`` (x, y, z) with ``yaw``/``pitch`` in radians.
        ``rgb=False`` skips shading (``RenderOutput.rgb`` is None), which is faster.

        The returned arrays belong to the caller. (They may be recycled buffers of earlier frames,
        but only ones nothing references any more, so no frame still held is ever overwritten.)"""
        try:
            px, py, pz = (float(c) for c in position)
        except (TypeError, ValueError):
            raise ValueError(f"position must be 3 numbers (x, y, z), got {position!r}") from None
        yaw, pitch = float(yaw), float(pitch)
        if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
            raise ValueError(f"position must be finite, got {position!r}")
        if not math.isfinite(yaw):
            raise ValueError(f"yaw must be finite, got {yaw!r}")
        if not (abs(pitch) <= math.pi / 2):
            raise ValueError(f"pitch must be in [-pi/2, pi/2] radians, got {pitch!r}")
        return self._render(px, py, pz, yaw, pitch, rgb, 0 if pitch == 0.0 else 1)

    def render_general(self, position, yaw: float, pitch: float = 0.0, rgb: bool = True) -> RenderOutput:
        """Same as ``render`` but through the slow per-pixel ray caster (for tests and comparisons)."""
        px, py, pz = (float(c) for c in position)
        return self._render(px, py, pz, float(yaw), float(pitch), rgb, 2)

    def _render(self, px, py, pz, yaw, pitch, rgb, mode) -> RenderOutput:
        with self._lock:
            depth = self._frames.get(0)
            inst = self._frames.get(1)
            img = self._frames.get(2) if rgb else self._no_rgb
            if mode == 0:
                _render_level(img, depth, inst, rgb, px, py, pz, yaw, self.focal, *self._args)
            elif mode == 1:
                _render_tilted(img, depth, inst, rgb, px, py, pz, yaw, pitch, self.focal, *self._args)
            else:
                _render_general(img, depth, inst, rgb, px, py, pz, yaw, pitch, self.focal, *self._args)
        return RenderOutput(img if rgb else None, depth, inst)

    def cast_rays(self, origins, directions, max_t=np.inf) -> tuple[np.ndarray, np.ndarray]:
        """``cast_rays`` against this renderer's scene."""
        return cast_rays(self.scene, origins, directions, max_t)
