"""Z-buffer rasteriser for triangle meshes (numba, one core): the mesh scenes' camera.

The camera model is the box renderer's, exactly (``beyond.sim.renderer``'s docstring): pinhole,
square pixels, ``f = (W / 2) / tan(HFOV / 2)``, pixel (v, u) sampled through its centre,
``depth`` the z-depth along the optical axis (inf where nothing is hit), yaw about +y and pitch
up, no roll. Outputs are a ``RenderOutput``: RGB uint8, z-depth float32, instance ids int32.

How a frame is made
-------------------
1. Triangles are grouped at build time into clusters of 64 spatially close triangles (plane by
   plane for planes of many triangles, then along a Morton curve of the centroids), and runs of 16
   consecutive clusters into groups; a group whose bounding box lies outside the view frustum is
   skipped whole, and so is a cluster whose box lies outside it or whose one plane faces away. The others are drawn front to back (by the nearest corner of their box), and a
   cluster whose box is farther than every pixel already drawn in the 8 x 8 tiles it covers is
   skipped too (hierarchical z; the tiles' farthest depths are refreshed after each cluster).
2. Each cluster's vertices are put in camera coordinates once; each triangle is clipped
   against the near plane (``NEAR`` metres), culled if it faces away and its material is not
   double-sided (so that,
   as in the box renderer, a camera inside a closed object sees through it), projected, and
   scan-converted: a pixel is covered when its centre is inside all three edges. Each edge's
   line coefficients are computed from its endpoints in a canonical order, so two triangles
   sharing an edge evaluate the same numbers with opposite signs and every pixel centre on the
   edge goes to exactly one of them (no cracks, no double cover). Depth is ``1 / z``
   interpolated linearly in the image, the exact z-depth of the triangle's plane.
3. The z-buffer (of ``1 / z``) keeps the nearest triangle per pixel; at equal depth (coplanar faces, relative
   difference below ``TIE``) the triangle that comes first in the mesh wins, whatever the
   drawing order, which is the box renderer's rule for flush faces when the mesh lists
   triangles in the scene's order.
4. Only the pixels that end up visible are shaded: the world point ``camera + depth * ray``
   gives the texture coordinates and vertex colour (linear functions of the point on the
   triangle's plane, set up once per mesh);
   the colour is the texel (nearest, wrapped as the material says) x base colour x vertex colour.
   No lighting: scanned scenes carry theirs in their textures.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
from numba import njit

from beyond.sim.gltf import CLAMP_TO_EDGE, MIRRORED_REPEAT, TriangleMesh
from beyond.sim.renderer import FramePool, RenderOutput, camera_axes, check_camera

NEAR = 0.01  # metres: triangles are clipped to z >= NEAR (the box renderer's hits need t > 0)
TIE = 1e-7  # relative depth difference under which two surfaces count as one (coplanar faces)
CLUSTER_SIZE = 64  # triangles per culling cluster
GROUP_SIZE = 16  # consecutive clusters per culling group (a frustum test for all of them at once)
SHADING_WIDTH = 32  # floats per triangle row of RenderMesh.shading (25 used)
TILE_SHIFT = 3  # occlusion tiles of 8 x 8 pixels
TILE = 1 << TILE_SHIFT
# Shading may reorder and contract arithmetic (colours need no bit-exactness); not the coverage and
# depth kernels, whose exact, order-fixed arithmetic is what makes shared edges watertight.
_SHADING_MATH = {"nsz", "arcp", "contract", "afn", "reassoc"}
_WRAP_CODE = {CLAMP_TO_EDGE: 1, MIRRORED_REPEAT: 2}  # anything else: 0, repeat


@dataclass(frozen=True, eq=False)
class RenderMesh:
    """A triangle mesh laid out for the kernels, in Habitat's world frame (y up).

    Triangles are reordered into culling clusters; ``priority`` keeps each one's index in the
    source mesh (ties at equal depth go to the lower one). ``corners`` (T, 9) float64 world
    coordinates of the three vertices; ``instance`` (T,) int32 instance id of each triangle;
    ``material`` (T,) int32; ``shading`` (T, SHADING_WIDTH) float32, all a visible pixel reads of
    its triangle in one row (one or two cache lines): corner 0, the shading attributes (texture s,
    t and vertex colour r, g, b) as linear functions of the world point ``P`` on the triangle's
    plane (their values at corner 0, then their gradients, dotted with ``P - corner 0``), the
    instance id and the material (exact in float32 below 2^24);
    ``cluster_start`` (C + 1,) and ``cluster_box`` (C, 6) (min xyz, max xyz), ``group_box`` (G, 6)
    the box of clusters ``GROUP_SIZE * g`` to ``GROUP_SIZE * (g + 1) - 1``; each cluster's own
    copy of its vertices, ``vertices`` (V', 3) float64 from ``cluster_vert_start[c]``, and each
    triangle's corners as indices into its cluster's block, ``local`` (T, 3) int32; for a cluster
    whose triangles all lie in one plane, face the same way and are one-sided, ``cluster_plane``
    (C, 4) its unit normal and offset (NaN otherwise). Per material:
    ``double_sided`` uint8, ``base_color`` (M, 4) float32, ``tex_offset`` / ``tex_width`` /
    ``tex_height`` / ``tex_wrap`` (M, 3) int64 (wrap s, wrap t as codes), all textures
    concatenated in ``texels`` (N, 3) uint8 (offset -1: no texture). A semantic mesh painted by
    texture has ``texel_ids`` (N,) int32, the instance id of every texel: a pixel on a textured
    triangle takes its texel's id (``instance`` then holds each triangle's id at its centroid,
    for ray casts)."""

    corners: np.ndarray
    instance: np.ndarray
    priority: np.ndarray
    material: np.ndarray
    shading: np.ndarray
    cluster_start: np.ndarray
    cluster_box: np.ndarray
    group_box: np.ndarray
    vertices: np.ndarray
    local: np.ndarray
    cluster_vert_start: np.ndarray
    cluster_plane: np.ndarray
    double_sided: np.ndarray
    base_color: np.ndarray
    tex_info: np.ndarray  # (M, 5) int64: offset, width, height, wrap s code, wrap t code
    texels: np.ndarray
    texel_ids: np.ndarray  # (N,) int32 beside ``texels`` (a semantic mesh painted by texture), or empty

    @property
    def num_triangles(self) -> int:
        return int(self.corners.shape[0])

    @staticmethod
    def build(mesh: TriangleMesh, triangle_instance: np.ndarray, cluster_size: int = CLUSTER_SIZE,
              texture_ids: dict | None = None) -> "RenderMesh":
        """``mesh`` in world coordinates and the instance id of each of its triangles;
        ``texture_ids`` (material index -> (H, W) int32 ids of its texture's texels) for a
        semantic mesh painted by texture."""
        inst = np.asarray(triangle_instance)
        if inst.shape != (mesh.num_triangles,):
            raise ValueError(f"triangle_instance must be ({mesh.num_triangles},), got {inst.shape}")
        corners = mesh.positions.astype(np.float64)[mesh.triangles].reshape(-1, 9)
        order = _cluster_order(corners)
        t = mesh.triangles[order]
        uv = mesh.texcoords[t] if mesh.texcoords is not None else np.zeros((len(t), 3, 2))
        col = mesh.colors[t][..., :3] if mesh.colors is not None else np.ones((len(t), 3, 3))
        corners = np.ascontiguousarray(corners[order])
        base, grad = _shading_planes(corners, np.concatenate([uv, col], axis=2).astype(np.float64))
        n = len(order)
        if n and max(int(np.max(inst, initial=0)), len(mesh.materials)) >= 1 << 24:
            raise ValueError("instance ids and material counts must stay below 2^24")
        shading = np.zeros((n, SHADING_WIDTH), dtype=np.float32)
        shading[:, 0:3] = corners[:, 0:3]
        shading[:, 3:8] = base
        shading[:, 8:23] = grad.reshape(n, 15)
        shading[:, 23] = inst[order]
        shading[:, 24] = mesh.triangle_material[order]
        starts = np.arange(0, n + cluster_size, cluster_size)
        starts[-1] = n
        starts = np.unique(starts)
        boxes = np.zeros((len(starts) - 1, 6))
        pts = corners.reshape(-1, 3, 3)
        positions = mesh.positions.astype(np.float64)
        blocks, local, vert_start = [], np.empty((n, 3), dtype=np.int32), [0]
        normals, offsets = _planes(corners)
        one_sided = ~np.array([m.double_sided for m in mesh.materials], dtype=bool)[mesh.triangle_material[order]]
        cluster_plane = np.full((len(starts) - 1, 4), np.nan)
        for c in range(len(starts) - 1):
            p = pts[starts[c]:starts[c + 1]].reshape(-1, 3)
            boxes[c, :3], boxes[c, 3:] = p.min(axis=0), p.max(axis=0)
            sl = slice(starts[c], starts[c + 1])
            nn = normals[sl]
            if one_sided[sl].all() and np.abs(nn - nn[0]).max() < 1e-9 and np.linalg.norm(nn[0]) > 0:
                cluster_plane[c, :3], cluster_plane[c, 3] = nn[0], offsets[sl].mean()
                if np.abs(p @ nn[0] - cluster_plane[c, 3]).max() > 1e-7:  # not one plane after all
                    cluster_plane[c] = np.nan
            used, inverse = np.unique(t[starts[c]:starts[c + 1]], return_inverse=True)
            blocks.append(positions[used])
            local[starts[c]:starts[c + 1]] = inverse.reshape(-1, 3)
            vert_start.append(vert_start[-1] + len(used))
        groups = np.zeros(((len(boxes) + GROUP_SIZE - 1) // GROUP_SIZE, 6))
        for g in range(len(groups)):
            part = boxes[g * GROUP_SIZE:(g + 1) * GROUP_SIZE]
            groups[g, :3], groups[g, 3:] = part[:, :3].min(axis=0), part[:, 3:].max(axis=0)
        mats = mesh.materials
        info = np.zeros((len(mats), 5), dtype=np.int64)
        texels, offset = [np.zeros((0, 3), dtype=np.uint8)], 0
        ids = [np.zeros(0, dtype=np.int32)]
        for i, m in enumerate(mats):
            info[i, 3], info[i, 4] = _WRAP_CODE.get(m.wrap_s, 0), _WRAP_CODE.get(m.wrap_t, 0)
            if m.texture is None:
                info[i, 0] = -1
                continue
            h, w = m.texture.shape[:2]
            info[i, :3] = offset, w, h
            texels.append(np.ascontiguousarray(m.texture[..., :3], dtype=np.uint8).reshape(-1, 3))
            if texture_ids is not None:
                painted = np.asarray(texture_ids.get(i, np.zeros((h, w))), dtype=np.int32)
                if painted.shape != (h, w):
                    raise ValueError(f"material {i}: texture ids {painted.shape} for a {h}x{w} texture")
                ids.append(painted.reshape(-1))
            offset += w * h
        return RenderMesh(
            corners=corners, instance=np.ascontiguousarray(inst[order], dtype=np.int32),
            priority=order.astype(np.int32), material=np.ascontiguousarray(mesh.triangle_material[order], dtype=np.int32),
            shading=shading,
            cluster_start=starts.astype(np.int64), cluster_box=boxes, group_box=groups,
            vertices=np.ascontiguousarray(np.concatenate(blocks) if blocks else np.zeros((0, 3))), local=local,
            cluster_plane=cluster_plane,
            cluster_vert_start=np.array(vert_start, dtype=np.int64),
            double_sided=np.array([m.double_sided for m in mats], dtype=np.uint8),
            base_color=np.array([m.base_color for m in mats], dtype=np.float32).reshape(-1, 4),
            tex_info=info, texels=np.ascontiguousarray(np.concatenate(texels)),
            texel_ids=np.ascontiguousarray(np.concatenate(ids)),
        )


def _shading_planes(corners: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per triangle, attributes given at its corners (``values`` (T, 3, K)) as a linear function of
    the point on its plane: (base (T, K), gradient (T, K, 3)); the gradient lies in the plane, through
    the dual basis of the edges (zero for a degenerate triangle)."""
    p = corners.reshape(-1, 3, 3)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    den = d11 * d22 - d12 * d12
    ok = den > 1e-24 * np.maximum(d11 * d22, 1e-300)
    inv = np.where(ok, 1.0 / np.where(ok, den, 1.0), 0.0)[:, None]
    g1 = (d22[:, None] * e1 - d12[:, None] * e2) * inv
    g2 = (d11[:, None] * e2 - d12[:, None] * e1) * inv
    grad = (values[:, 1] - values[:, 0])[:, :, None] * g1[:, None, :] + (values[:, 2] - values[:, 0])[:, :, None] * g2[:, None, :]
    return np.ascontiguousarray(values[:, 0], dtype=np.float32), np.ascontiguousarray(grad, dtype=np.float32)


def _planes(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each triangle's plane: unit normal (T, 3) (zero when degenerate) and offset (T,)."""
    p = corners.reshape(-1, 3, 3)
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(length > 0, n / np.where(length > 0, length, 1.0), 0.0)
    return n, (n * p[:, 0]).sum(axis=1)


def _cluster_order(corners: np.ndarray, min_plane: int = 16) -> np.ndarray:
    """Triangle order: those of planes holding at least ``min_plane`` triangles first, plane by
    plane (so that their clusters lie in one plane, and can be culled whole when it faces away),
    then the rest; within each, along a Morton (Z-order) curve of the centroids, so that
    consecutive triangles lie close together."""
    if not len(corners):
        return np.zeros(0, dtype=np.int64)
    n, d = _planes(corners)
    key = np.concatenate([np.rint(n * 1e5), np.rint(d * 1e5)[:, None]], axis=1).astype(np.int64)
    _, group, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    group = group.reshape(-1)
    group = np.where(counts[group] >= min_plane, group, len(counts))
    c = corners.reshape(-1, 3, 3).mean(axis=1)
    lo, hi = c.min(axis=0), c.max(axis=0)
    q = ((c - lo) / np.maximum(hi - lo, 1e-9) * 1023).astype(np.uint64)
    code = np.zeros(len(c), dtype=np.uint64)
    for bit in range(10):
        for axis in range(3):
            code |= ((q[:, axis] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + axis)
    return np.lexsort((code, group))


# ---- kernels ---------------------------------------------------------------------------------------
@njit(inline="always", cache=True, error_model="numpy")
def _edge(ax, ay, bx, by):
    """Coefficients (A, B, C, sign) of the line through a and b, computed from the endpoints in
    canonical (lexicographic) order, and the sign that orients it from a to b."""
    if ax < bx or (ax == bx and ay < by):
        return -(by - ay), bx - ax, -(-(by - ay) * ax + (bx - ax) * ay), 1.0
    return -(ay - by), ax - bx, -(-(ay - by) * bx + (ax - bx) * by), -1.0


@njit(inline="always", cache=True, error_model="numpy")
def _inside(e, sign):
    # A pixel centre exactly on an edge goes to the triangle that runs the edge canonically.
    return sign * e > 0.0 or (e == 0.0 and sign > 0.0)


@njit(inline="always", cache=True, error_model="numpy")
def _fill(zbuf, tbuf, pbuf, W, H, sx0, sy0, w0, sx1, sy1, w1, sx2, sy2, w2, tri, prio, dirty, dirty_list, nd, ntx):
    """Scan-converts one triangle, given by its corners' image coordinates and inverse z-depths
    ``w = 1 / z`` (all z >= NEAR), into the buffers."""
    # the pixel centres in its bounding box (none, for most triangles of a fine mesh seen from afar)
    umin = max(int(math.ceil(min(sx0, min(sx1, sx2)) - 0.5)), 0)
    umax = min(int(math.floor(max(sx0, max(sx1, sx2)) - 0.5)), W - 1)
    vmin = max(int(math.ceil(min(sy0, min(sy1, sy2)) - 0.5)), 0)
    vmax = min(int(math.floor(max(sy0, max(sy1, sy2)) - 0.5)), H - 1)
    if umin > umax or vmin > vmax:
        return
    area = (sx1 - sx0) * (sy2 - sy0) - (sy1 - sy0) * (sx2 - sx0)
    if area == 0.0 or not math.isfinite(area):
        return
    # Orient so that the inside is where every edge function is positive.
    if area < 0.0:
        sx1, sy1, sx2, sy2 = sx2, sy2, sx1, sy1
        w1, w2 = w2, w1
        area = -area
    # edge k is opposite vertex k
    a0, b0, c0, s0 = _edge(sx1, sy1, sx2, sy2)
    a1, b1, c1, s1 = _edge(sx2, sy2, sx0, sy0)
    a2, b2, c2, s2 = _edge(sx0, sy0, sx1, sy1)
    inv_area = 1.0 / area
    iz0, iz1, iz2 = inv_area * w0, inv_area * w1, inv_area * w2
    # Wide boxes: each row's span from the three edges (their inverse slopes once per triangle), a
    # pixel wider on each side, the exact test below deciding the pixels at its ends. Narrow ones:
    # every pixel of the box.
    spans = umax - umin > 8
    q0 = 1.0 / (s0 * a0) if spans and a0 != 0.0 else 0.0
    q1 = 1.0 / (s1 * a1) if spans and a1 != 0.0 else 0.0
    q2 = 1.0 / (s2 * a2) if spans and a2 != 0.0 else 0.0
    for v in range(vmin, vmax + 1):
        py = v + 0.5
        r0, r1, r2 = b0 * py + c0, b1 * py + c1, b2 * py + c2
        ulo, uhi = umin, umax
        if spans:
            lo, hi = umin - 0.5, umax + 0.5
            lo, hi = _span(lo, hi, s0 * a0, s0 * r0, q0)
            lo, hi = _span(lo, hi, s1 * a1, s1 * r1, q1)
            lo, hi = _span(lo, hi, s2 * a2, s2 * r2, q2)
            if lo > hi:
                continue
            ulo = max(int(math.floor(lo - 0.5)) - 1, umin)
            uhi = min(int(math.ceil(hi - 0.5)) + 1, umax)
        for u in range(ulo, uhi + 1):
            px = u + 0.5
            e0 = a0 * px + r0
            e1 = a1 * px + r1
            e2 = a2 * px + r2
            if not (_inside(e0, s0) and _inside(e1, s1) and _inside(e2, s2)):
                continue
            # 1 / z, interpolated linearly in the image (larger is nearer)
            iz = s0 * e0 * iz0 + s1 * e1 * iz1 + s2 * e2 * iz2
            old = zbuf[v, u]
            if iz > old * (1.0 + TIE) or (iz >= old * (1.0 - TIE) and prio < pbuf[v, u]):
                zbuf[v, u] = iz
                tbuf[v, u] = tri
                pbuf[v, u] = prio
                tile = (v >> TILE_SHIFT) * ntx + (u >> TILE_SHIFT)
                if not dirty[tile]:
                    dirty[tile] = 1
                    dirty_list[nd[0]] = tile
                    nd[0] += 1


@njit(inline="always", cache=True, error_model="numpy")
def _span(lo, hi, a, r, inv_a):
    """[lo, hi] narrowed to the x where a x + r >= 0 (a line's inside along a row; ``inv_a`` = 1 / a)."""
    if a > 0.0:
        lo = max(lo, -r * inv_a)
    elif a < 0.0:
        hi = min(hi, -r * inv_a)
    elif r < 0.0:
        hi = lo - 1.0
    return lo, hi


@njit(inline="always", cache=True, error_model="numpy")
def _clip_point(xa, ya, za, xb, yb, zb):
    """The point where segment a-b crosses z = NEAR, from its endpoints in canonical order (so
    that the triangles sharing the edge get the same point)."""
    if za > zb or (za == zb and (ya > yb or (ya == yb and xa > xb))):
        xa, ya, za, xb, yb, zb = xb, yb, zb, xa, ya, za
    t = (NEAR - za) / (zb - za)
    return xa + t * (xb - xa), ya + t * (yb - ya), NEAR


@njit(inline="always", cache=True, error_model="numpy")
def _box_in_view(box, cx, cy, cz, axes, tanx, tany, f, hw, hh):
    """A box (min xyz, max xyz) against the view: (whether it lies wholly behind the near plane or
    outside one side of the frustum, its corners behind the near plane, its nearest z-depth, and
    the image bounds x0, x1, y0, y1 of its corners in front of the near plane)."""
    fwx, fwy, fwz, rx, ry, rz, ux, uy, uz = axes
    out_near = out_l = out_r = out_t = out_b = 0
    zmin = np.inf
    sx0, sx1, sy0, sy1 = np.inf, -np.inf, np.inf, -np.inf
    for k in range(8):
        dx = (box[3] if k & 1 else box[0]) - cx
        dy = (box[4] if k & 2 else box[1]) - cy
        dz = (box[5] if k & 4 else box[2]) - cz
        xc = dx * rx + dy * ry + dz * rz
        yc = dx * ux + dy * uy + dz * uz
        zc = dx * fwx + dy * fwy + dz * fwz
        out_near += zc < NEAR
        out_r += xc > zc * tanx
        out_l += -xc > zc * tanx
        out_t += yc > zc * tany
        out_b += -yc > zc * tany
        zmin = min(zmin, zc)
        if zc >= NEAR:
            sx, sy = hw + f * xc / zc, hh - f * yc / zc
            sx0, sx1, sy0, sy1 = min(sx0, sx), max(sx1, sx), min(sy0, sy), max(sy1, sy)
    outside = out_near == 8 or out_l == 8 or out_r == 8 or out_t == 8 or out_b == 8
    return outside, out_near, zmin, sx0, sx1, sy0, sy1


@njit(cache=True, error_model="numpy")
def _rasterize(zbuf, tbuf, pbuf, W, H, f, cam, axes, vertices, local, cluster_vert_start, cluster_plane, priority,
               material, double_sided, cluster_start, cluster_box, group_box, tanx, tany, stats):
    fwx, fwy, fwz, rx, ry, rz, ux, uy, uz = axes
    cx, cy, cz = cam[0], cam[1], cam[2]
    for v in range(H):
        for u in range(W):
            zbuf[v, u] = 0.0
            tbuf[v, u] = -1
            pbuf[v, u] = 2147483647
    px_, py_, pz_, psx, psy = np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    most = 0
    for c in range(cluster_box.shape[0]):
        most = max(most, cluster_vert_start[c + 1] - cluster_vert_start[c])
    vx, vy, vz, vw = np.empty(most), np.empty(most), np.empty(most), np.empty(most)
    vsx, vsy = np.empty(most), np.empty(most)
    # Per cluster: frustum test, nearest z-depth and the tiles its box covers on screen.
    nc = cluster_box.shape[0]
    near_z = np.full(nc, np.inf)
    tiles = np.empty((nc, 4), dtype=np.int64)  # tx0, ty0, tx1, ty1 (inclusive); tx0 = -1: no occlusion test
    ntx, nty = (W + TILE - 1) >> TILE_SHIFT, (H + TILE - 1) >> TILE_SHIFT
    hw, hh = 0.5 * W, 0.5 * H
    in_view = np.empty(nc, dtype=np.int64)  # the clusters that pass, in cluster order
    nv = 0
    for g in range(group_box.shape[0]):
        if _box_in_view(group_box[g], cx, cy, cz, axes, tanx, tany, f, hw, hh)[0]:
            continue
        for c in range(g * GROUP_SIZE, min((g + 1) * GROUP_SIZE, nc)):
            outside, out_near, zmin, sx0, sx1, sy0, sy1 = _box_in_view(cluster_box[c], cx, cy, cz, axes, tanx, tany,
                                                                       f, hw, hh)
            if outside:
                continue
            # One plane facing away: every triangle would be culled (a margin keeps the cameras on
            # the plane to the per-triangle test).
            side = cluster_plane[c, 0] * cx + cluster_plane[c, 1] * cy + cluster_plane[c, 2] * cz - cluster_plane[c, 3]
            if side < -1e-6:
                continue
            near_z[c] = max(zmin, NEAR)
            in_view[nv] = c
            nv += 1
            if out_near > 0:  # the box reaches behind the camera: always drawn
                tiles[c, 0] = -1
                continue
            tiles[c, 0] = min(max(int(math.floor(sx0)) >> TILE_SHIFT, 0), ntx - 1)
            tiles[c, 1] = min(max(int(math.floor(sy0)) >> TILE_SHIFT, 0), nty - 1)
            tiles[c, 2] = min(max(int(math.floor(sx1)) >> TILE_SHIFT, 0), ntx - 1)
            tiles[c, 3] = min(max(int(math.floor(sy1)) >> TILE_SHIFT, 0), nty - 1)
    # Front to back; a cluster whose nearest point lies behind every pixel of its tiles is skipped
    # (``tile_far``: the smallest 1 / z of each tile's pixels, 0 while any is empty).
    tile_far = np.zeros(ntx * nty)
    dirty = np.zeros(ntx * nty, dtype=np.uint8)
    dirty_list = np.empty(ntx * nty, dtype=np.int64)
    nd = np.zeros(1, dtype=np.int64)
    visible = in_view[:nv]
    for c in visible[np.argsort(near_z[visible])]:
        stats[0] += 1
        if tiles[c, 0] >= 0:
            limit = (1.0 / near_z[c]) * (1.0 + TIE)
            hidden = True
            for ty in range(tiles[c, 1], tiles[c, 3] + 1):
                for tx in range(tiles[c, 0], tiles[c, 2] + 1):
                    if tile_far[ty * ntx + tx] <= limit:
                        hidden = False
                        break
                if not hidden:
                    break
            if hidden:
                continue
        stats[1] += 1
        # The cluster's vertices, once each: camera coordinates and, in front of the near plane,
        # image coordinates (a vertex of several clusters gets the same numbers in each).
        first = cluster_vert_start[c]
        for k in range(first, cluster_vert_start[c + 1]):
            dx, dy, dz = vertices[k, 0] - cx, vertices[k, 1] - cy, vertices[k, 2] - cz
            q = k - first
            vx[q], vy[q], vz[q] = dx * rx + dy * ry + dz * rz, dx * ux + dy * uy + dz * uz, dx * fwx + dy * fwy + dz * fwz
            if vz[q] >= NEAR:
                vw[q] = 1.0 / vz[q]
                vsx[q], vsy[q] = hw + f * vx[q] * vw[q], hh - f * vy[q] * vw[q]
        for t in range(cluster_start[c], cluster_start[c + 1]):
            i, j, k = local[t, 0], local[t, 1], local[t, 2]
            x0, y0, z0 = vx[i], vy[i], vz[i]
            x1, y1, z1 = vx[j], vy[j], vz[j]
            x2, y2, z2 = vx[k], vy[k], vz[k]
            behind = (z0 < NEAR) + (z1 < NEAR) + (z2 < NEAR)
            stats[2] += 1
            if behind == 3:
                continue
            if not double_sided[material[t]]:
                # Facing the camera: the camera lies on the side the (counter-clockwise) normal points
                # to. Camera coordinates (right, up, forward) are left-handed, so the cross product of
                # the edges is minus the normal, and facing means a positive dot with the vertex.
                e1x, e1y, e1z = x1 - x0, y1 - y0, z1 - z0
                e2x, e2y, e2z = x2 - x0, y2 - y0, z2 - z0
                nx, ny, nz = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
                if nx * x0 + ny * y0 + nz * z0 <= 0.0:
                    continue
            stats[3] += 1
            if behind == 0:
                _fill(zbuf, tbuf, pbuf, W, H, vsx[i], vsy[i], vw[i], vsx[j], vsy[j], vw[j], vsx[k], vsy[k], vw[k],
                      t, priority[t], dirty, dirty_list, nd, ntx)
                continue
            # Clip against z = NEAR (Sutherland-Hodgman on one plane: 3 or 4 vertices remain).
            n = 0
            for e in range(3):
                if e == 0:
                    xa, ya, za, xb, yb, zb = x0, y0, z0, x1, y1, z1
                elif e == 1:
                    xa, ya, za, xb, yb, zb = x1, y1, z1, x2, y2, z2
                else:
                    xa, ya, za, xb, yb, zb = x2, y2, z2, x0, y0, z0
                if za >= NEAR:
                    px_[n], py_[n], pz_[n] = xa, ya, za
                    n += 1
                if (za >= NEAR) != (zb >= NEAR):
                    px_[n], py_[n], pz_[n] = _clip_point(xa, ya, za, xb, yb, zb)
                    n += 1
            for e in range(n):
                pz_[e] = 1.0 / pz_[e]
                psx[e], psy[e] = hw + f * px_[e] * pz_[e], hh - f * py_[e] * pz_[e]
            for e in range(1, n - 1):
                _fill(zbuf, tbuf, pbuf, W, H, psx[0], psy[0], pz_[0], psx[e], psy[e], pz_[e],
                      psx[e + 1], psy[e + 1], pz_[e + 1], t, priority[t], dirty, dirty_list, nd, ntx)
        for q in range(nd[0]):
            tile = dirty_list[q]
            dirty[tile] = 0
            ty, tx = tile // ntx, tile % ntx
            far = np.inf
            for v in range(ty << TILE_SHIFT, min((ty + 1) << TILE_SHIFT, H)):
                for u in range(tx << TILE_SHIFT, min((tx + 1) << TILE_SHIFT, W)):
                    far = min(far, zbuf[v, u])
            tile_far[tile] = far
        nd[0] = 0


@njit(inline="always", cache=True, error_model="numpy", fastmath=_SHADING_MATH)
def _wrap(t, mode):
    """A texture coordinate folded into [0, 1) by the wrap mode's code (0 repeat, 1 clamp, 2 mirror)."""
    if mode == 1:
        return min(max(t, 0.0), 0.9999999)
    k = math.floor(t)
    fr = t - k
    if mode == 2 and (np.int64(k) & 1):
        return 0.9999999 - fr
    return fr


@njit(inline="always", cache=True, error_model="numpy", fastmath=_SHADING_MATH)
def _channel(x):
    return np.uint8(min(max(np.int64(x + 0.5), 0), 255))


@njit(cache=True, error_model="numpy", fastmath=_SHADING_MATH)
def _resolve(rgb, depth, inst, do_rgb, zbuf, tbuf, W, H, f, cam, axes, shading, base_color, tex_info, texels,
             texel_ids):
    fwx, fwy, fwz, rx, ry, rz, ux, uy, uz = axes
    for v in range(H):
        yc = (0.5 * H - v - 0.5) / f
        ax, ay, az = fwx + yc * ux, fwy + yc * uy, fwz + yc * uz  # the ray of the row's centre column
        for u in range(W):
            t = tbuf[v, u]
            if t < 0:
                depth[v, u] = np.inf
                inst[v, u] = 0
                if do_rgb:
                    rgb[v, u, 0] = 0
                    rgb[v, u, 1] = 0
                    rgb[v, u, 2] = 0
                continue
            d = 1.0 / zbuf[v, u]
            depth[v, u] = d
            row = shading[t]
            m = np.int64(row[24])
            painted = texel_ids.shape[0] > 0 and tex_info[m, 0] >= 0  # ids painted in the texture
            if not painted:
                inst[v, u] = np.int32(row[23])
                if not do_rgb:
                    continue
            xc = (u + 0.5 - 0.5 * W) / f
            # the world point seen, relative to the triangle's first corner
            qx = cam[0] - row[0] + d * (ax + xc * rx)
            qy = cam[1] - row[1] + d * (ay + xc * ry)
            qz = cam[2] - row[2] + d * (az + xc * rz)
            off = tex_info[m, 0]
            if off >= 0:
                tw, th = tex_info[m, 1], tex_info[m, 2]
                s = _wrap(row[3] + qx * row[8] + qy * row[9] + qz * row[10], tex_info[m, 3])
                q = _wrap(row[4] + qx * row[11] + qy * row[12] + qz * row[13], tex_info[m, 4])
                i = off + min(np.int64(q * th), th - 1) * tw + min(np.int64(s * tw), tw - 1)
                if painted:
                    inst[v, u] = texel_ids[i]
                    if not do_rgb:
                        continue
            r = base_color[m, 0] * (row[5] + qx * row[14] + qy * row[15] + qz * row[16])
            g = base_color[m, 1] * (row[6] + qx * row[17] + qy * row[18] + qz * row[19])
            b = base_color[m, 2] * (row[7] + qx * row[20] + qy * row[21] + qz * row[22])
            if off >= 0:
                r *= texels[i, 0]
                g *= texels[i, 1]
                b *= texels[i, 2]
            else:
                r *= 255.0
                g *= 255.0
                b *= 255.0
            rgb[v, u, 0] = _channel(r)
            rgb[v, u, 1] = _channel(g)
            rgb[v, u, 2] = _channel(b)


class MeshRenderer:
    """Renders RGB, z-depth and instance images of a ``RenderMesh`` with the box ``Renderer``'s
    camera model and API (``render(position, yaw, pitch, rgb)``)."""

    def __init__(self, mesh: RenderMesh, width: int, height: int, hfov_deg: float):
        if not isinstance(mesh, RenderMesh):
            raise TypeError(f"mesh must be a RenderMesh, got {type(mesh).__name__}")
        self.width, self.height, self.hfov_deg, self.focal = check_camera(width, height, hfov_deg)
        self.scene = mesh
        # Frustum half-widths with a pixel of margin, for culling only.
        self._tanx = (self.width / 2.0 + 1.0) / self.focal
        self._tany = (self.height / 2.0 + 1.0) / self.focal
        self._zbuf = np.empty((self.height, self.width))
        self._tbuf = np.empty((self.height, self.width), dtype=np.int32)
        self._pbuf = np.empty((self.height, self.width), dtype=np.int32)
        self._frames = FramePool(self.height, self.width)
        self._no_rgb = np.zeros((1, 1, 3), dtype=np.uint8)
        self._lock = threading.Lock()
        # running totals: clusters in view (frustum, plane), clusters drawn, their triangles, those facing the
        # camera (beyond bench sim --scene builtin reports them per frame)
        self.stats = np.zeros(4, dtype=np.int64)

    def render(self, position, yaw: float, pitch: float = 0.0, rgb: bool = True) -> RenderOutput:
        """Renders from camera ``position`` (x, y, z) with ``yaw`` / ``pitch`` in radians; the
        arrays returned belong to the caller (see ``Renderer.render``)."""
        try:
            cam = np.array([float(c) for c in position], dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"position must be 3 numbers (x, y, z), got {position!r}") from None
        if cam.shape != (3,) or not np.isfinite(cam).all():
            raise ValueError(f"position must be 3 finite numbers, got {position!r}")
        yaw, pitch = float(yaw), float(pitch)
        if not math.isfinite(yaw):
            raise ValueError(f"yaw must be finite, got {yaw!r}")
        if not (abs(pitch) <= math.pi / 2):
            raise ValueError(f"pitch must be in [-pi/2, pi/2] radians, got {pitch!r}")
        fwd, right, up = camera_axes(yaw, pitch)
        axes = (*fwd, *right, *up)
        m = self.scene
        W, H = self.width, self.height
        with self._lock:
            depth, inst = self._frames.get(0), self._frames.get(1)
            img = self._frames.get(2) if rgb else self._no_rgb
            _rasterize(self._zbuf, self._tbuf, self._pbuf, W, H, self.focal, cam, axes, m.vertices, m.local,
                       m.cluster_vert_start, m.cluster_plane, m.priority, m.material, m.double_sided, m.cluster_start,
                       m.cluster_box, m.group_box, self._tanx, self._tany, self.stats)
            _resolve(img, depth, inst, rgb, self._zbuf, self._tbuf, W, H, self.focal, cam, axes, m.shading,
                     m.base_color, m.tex_info, m.texels, m.texel_ids)
        return RenderOutput(img if rgb else None, depth, inst)


# ---- ray casting (view points, visibility) ----------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _cast(origins, dirs, max_t, corners, instance, material, double_sided, cluster_start, cluster_box, t_out, i_out):
    for r in range(origins.shape[0]):
        ox, oy, oz = origins[r, 0], origins[r, 1], origins[r, 2]
        dx, dy, dz = dirs[r, 0], dirs[r, 1], dirs[r, 2]
        best, hit = max_t[r], -1
        for c in range(cluster_box.shape[0]):
            # slab test of the cluster's box against the ray segment (0, best]
            t0, t1 = 0.0, best
            for a in range(3):
                o = ox if a == 0 else (oy if a == 1 else oz)
                d = dx if a == 0 else (dy if a == 1 else dz)
                lo, hi = cluster_box[c, a], cluster_box[c, a + 3]
                if d == 0.0:
                    if o < lo or o > hi:
                        t0 = 1.0
                        t1 = 0.0
                else:
                    ta, tb = (lo - o) / d, (hi - o) / d
                    if ta > tb:
                        ta, tb = tb, ta
                    t0, t1 = max(t0, ta), min(t1, tb)
            if t0 > t1:
                continue
            for t in range(cluster_start[c], cluster_start[c + 1]):
                # Moller-Trumbore; front faces only unless the material is double-sided (the renderer's rule)
                e1x, e1y, e1z = corners[t, 3] - corners[t, 0], corners[t, 4] - corners[t, 1], corners[t, 5] - corners[t, 2]
                e2x, e2y, e2z = corners[t, 6] - corners[t, 0], corners[t, 7] - corners[t, 1], corners[t, 8] - corners[t, 2]
                px, py, pz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
                det = e1x * px + e1y * py + e1z * pz
                if det == 0.0 or (det < 0.0 and not double_sided[material[t]]):
                    continue
                inv = 1.0 / det
                sx, sy, sz = ox - corners[t, 0], oy - corners[t, 1], oz - corners[t, 2]
                u = (sx * px + sy * py + sz * pz) * inv
                if u < 0.0 or u > 1.0:
                    continue
                qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
                v = (dx * qx + dy * qy + dz * qz) * inv
                if v < 0.0 or u + v > 1.0:
                    continue
                tt = (e2x * qx + e2y * qy + e2z * qz) * inv
                if tt > 0.0 and tt <= best:
                    best, hit = tt, t
        t_out[r] = best if hit >= 0 else np.inf
        i_out[r] = instance[hit] if hit >= 0 else 0


def cast_mesh_rays(mesh: RenderMesh, origins, directions, max_t=np.inf) -> tuple[np.ndarray, np.ndarray]:
    """First hit of each ray ``origins[i] + t * directions[i]``, t in (0, max_t], against the faces
    the renderer would draw (``beyond.sim.renderer.cast_rays``'s contract): (t (N,), instance (N,))."""
    o = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 3)
    d = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 3)
    if d.shape != o.shape:
        raise ValueError(f"origins and directions must both be (N, 3); got {np.shape(origins)} and {np.shape(directions)}")
    mt = np.empty(len(o))
    mt[:] = max_t
    t = np.empty(len(o))
    inst = np.empty(len(o), dtype=np.int32)
    if len(o):
        _cast(o, d, mt, mesh.corners, mesh.instance, mesh.material, mesh.double_sided, mesh.cluster_start,
              mesh.cluster_box, t, inst)
    return t, inst


class SceneRasterizer:
    """The camera of a mesh scene (``beyond.sim.mesh_scene.MeshScene``): RGB and depth from its
    render mesh; instance ids from the same pass, or from a second pass over its semantic mesh
    when that one has other triangles. Same API as ``MeshRenderer``; ``scene`` is the MeshScene."""

    def __init__(self, scene, width: int, height: int, hfov_deg: float):
        self.scene = scene
        self._render = MeshRenderer(scene.render, width, height, hfov_deg)
        self._semantic = None if scene.semantic is None else MeshRenderer(scene.semantic, width, height, hfov_deg)
        self.width, self.height, self.hfov_deg, self.focal = width, height, float(hfov_deg), self._render.focal

    def render(self, position, yaw: float, pitch: float = 0.0, rgb: bool = True) -> RenderOutput:
        frame = self._render.render(position, yaw, pitch, rgb)
        if self._semantic is None:
            return frame
        return RenderOutput(frame.rgb, frame.depth, self._semantic.render(position, yaw, pitch, False).instance)
