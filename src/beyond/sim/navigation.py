"""Agent navigation on a CompiledScene: obstacle footprints, swept-circle motion, a navigable grid
and multi-source geodesic distance fields.

Frame: Habitat's (y up, +x right, -z forward, floor y = 0). The agent is a vertical cylinder of
radius ``AGENT_RADIUS`` and height ``AGENT_HEIGHT`` standing at (x, 0, z) with yaw ``yaw`` (rad;
yaw 0 faces -z, positive yaw turns left / counter-clockwise seen from above); its forward vector is
(-sin yaw, 0, -cos yaw). An obstacle is any box with ``min.y < agent_height`` and
``max.y > floor_clearance``; its footprint is the box's (x, z) rectangle.

Grid convention (``NavGrid``): index i along x, j along z, cell (i, j) centred at
(x0 + (i + 0.5) * res, z0 + (j + 0.5) * res) where (x0, z0) is the scene bounds minimum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from beyond.heap import heap_pop, heap_push_grow

from beyond.sim.scene import CompiledScene, Scene

AGENT_RADIUS = 0.18
AGENT_HEIGHT = 0.88
FLOOR_CLEARANCE = 0.05
CONTACT_EPS = 1e-4  # metres: move_forward stops this far (along the heading) short of contact

__all__ = [
    "AGENT_RADIUS", "AGENT_HEIGHT", "FLOOR_CLEARANCE", "CONTACT_EPS",
    "FloorPlan", "floor_plan", "obstacle_rects", "is_navigable_point", "move_forward", "NavGrid", "DistanceField",
]


# ------------------------------------------------------------------------------------------
# Obstacles and kinematics
# ------------------------------------------------------------------------------------------
def obstacle_rects(scene: CompiledScene | Scene, agent_height: float = AGENT_HEIGHT,
                   floor_clearance: float = FLOOR_CLEARANCE) -> np.ndarray:
    """(K, 4) float64 array (x0, z0, x1, z1) of the footprints of the boxes the agent collides
    with: ``box_min.y < agent_height`` and ``box_max.y > floor_clearance``."""
    cs = _compiled(scene)
    if not (agent_height > floor_clearance):
        raise ValueError(f"agent_height ({agent_height}) must exceed floor_clearance ({floor_clearance})")
    bmin, bmax = cs.box_min, cs.box_max
    sel = (bmin[:, 1] < agent_height) & (bmax[:, 1] > floor_clearance)
    rects = np.stack([bmin[sel, 0], bmin[sel, 2], bmax[sel, 0], bmax[sel, 2]], axis=1)
    return np.ascontiguousarray(rects, dtype=np.float64).reshape(-1, 4)


@dataclass(frozen=True, eq=False)
class FloorPlan:
    """What navigation needs of a scene, whatever it is made of: the floor plan's ``bounds``
    (x0, z0, x1, z1), the floor raster ``floor_room`` (nx, nz) int (>= 0 where there is floor;
    cell (i, j) covers x in [fx0 + i res, fx0 + (i + 1) res), same for z) with ``floor_origin``
    (fx0, fz0) and ``floor_resolution`` res, and ``rects`` (K, 4) the obstacle footprints (x0, z0,
    x1, z1; a zero width is a wall face seen edge-on); ``floor_y`` the height of the floor."""

    bounds: tuple[float, float, float, float]
    floor_room: np.ndarray
    floor_origin: np.ndarray
    floor_resolution: float
    rects: np.ndarray
    floor_y: float = 0.0


def floor_plan(scene: CompiledScene | Scene, agent_height: float = AGENT_HEIGHT,
               floor_clearance: float = FLOOR_CLEARANCE) -> FloorPlan:
    """The floor plan of a box scene: its rooms' floors and its obstacle boxes' footprints."""
    cs = _compiled(scene)
    return FloorPlan(tuple(float(v) for v in cs.scene.bounds), cs.floor_room, cs.floor_origin,
                     float(cs.floor_resolution), obstacle_rects(cs, agent_height, floor_clearance))


def _compiled(scene) -> CompiledScene:
    if isinstance(scene, CompiledScene):
        return scene
    if isinstance(scene, Scene):
        return scene.compile()
    raise TypeError(f"expected a Scene or CompiledScene, got {type(scene).__name__}")


def _check_rects(rects) -> np.ndarray:
    if not (isinstance(rects, np.ndarray) and rects.dtype == np.float64 and rects.ndim == 2
            and rects.shape[1] == 4 and rects.flags.c_contiguous):
        rects = np.ascontiguousarray(rects, dtype=np.float64)
        if rects.ndim != 2 or rects.shape[1] != 4:
            raise ValueError(f"rects must be a (K, 4) array of x0, z0, x1, z1; got shape {rects.shape}")
    return rects


def _check_finite(name: str, *vals) -> None:
    for v in vals:
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {vals}")


@njit(cache=True)
def _rect_dist_sq(rects, k, x, z):
    dx = max(rects[k, 0] - x, 0.0, x - rects[k, 2])
    dz = max(rects[k, 1] - z, 0.0, z - rects[k, 3])
    return dx * dx + dz * dz


@njit(cache=True)
def _point_clear(rects, x, z, r):
    r2 = r * r
    for k in range(rects.shape[0]):
        if _rect_dist_sq(rects, k, x, z) < r2:
            return False
    return True


@njit(cache=True)
def _on_floor(floor_room, fox, foz, fres, x, z):
    i = int(np.floor((x - fox) / fres))
    j = int(np.floor((z - foz) / fres))
    if i < 0 or j < 0 or i >= floor_room.shape[0] or j >= floor_room.shape[1]:
        return False
    return floor_room[i, j] >= 0


def is_navigable_point(rects, x: float, z: float, radius: float = AGENT_RADIUS,
                       scene: CompiledScene | FloorPlan | None = None) -> bool:
    """True iff an agent of ``radius`` at (x, z) overlaps no obstacle (distance to every rect
    >= radius) and, when ``scene`` (a compiled scene or a floor plan) is given, (x, z) lies on its
    floor (``scene.floor_room``)."""
    _check_finite("position", x, z)
    rects = _check_rects(rects)
    if scene is not None and not _on_floor(scene.floor_room, scene.floor_origin[0], scene.floor_origin[1],
                                           scene.floor_resolution, float(x), float(z)):
        return False
    return bool(_point_clear(rects, float(x), float(z), float(radius)))


@njit(cache=True)
def _slab(p, d, lo, hi):
    """Open-interval parameter range of p + t d inside (lo, hi); returns (t0, t1), empty if t0 >= t1."""
    if d == 0.0:
        if lo < p < hi:
            return -np.inf, np.inf
        return np.inf, -np.inf
    a = (lo - p) / d
    b = (hi - p) / d
    if a > b:
        a, b = b, a
    return a, b


@njit(cache=True)
def _ray_box_entry(px, pz, dx, dz, x0, z0, x1, z1):
    ta, tb = _slab(px, dx, x0, x1)
    tc, td = _slab(pz, dz, z0, z1)
    t0 = max(ta, tc)
    t1 = min(tb, td)
    if t0 < t1 and t1 > 0.0:
        return max(t0, 0.0)
    return np.inf


@njit(cache=True)
def _ray_circle_entry(px, pz, dx, dz, cx, cz, r):
    ox = px - cx
    oz = pz - cz
    b = ox * dx + oz * dz
    c = ox * ox + oz * oz - r * r
    disc = b * b - c
    if disc <= 0.0:
        return np.inf
    s = np.sqrt(disc)
    t1 = -b + s
    if t1 <= 0.0:
        return np.inf
    return max(-b - s, 0.0)


@njit(cache=True)
def _ray_rect_entry(px, pz, dx, dz, x0, z0, x1, z1, r):
    """First t >= 0 at which the circle of radius r at p + t d (d unit) overlaps rect (x0, z0, x1, z1);
    inf if never. A rect the circle already touches only blocks motion that goes deeper (0)."""
    qx = min(max(px, x0), x1)
    qz = min(max(pz, z0), z1)
    nx = px - qx
    nz = pz - qz
    dist2 = nx * nx + nz * nz
    if dist2 <= r * r * (1.0 + 1e-12):
        # Touching or (numerically) overlapping: blocked iff the motion reduces the distance
        # (headings within 1e-9 rad of the tangent count as tangent).
        if dist2 == 0.0 or nx * dx + nz * dz < -1e-9 * np.sqrt(dist2):
            return 0.0
        return np.inf
    t = _ray_box_entry(px, pz, dx, dz, x0 - r, z0, x1 + r, z1)
    t = min(t, _ray_box_entry(px, pz, dx, dz, x0, z0 - r, x1, z1 + r))
    t = min(t, _ray_circle_entry(px, pz, dx, dz, x0, z0, r))
    t = min(t, _ray_circle_entry(px, pz, dx, dz, x1, z0, r))
    t = min(t, _ray_circle_entry(px, pz, dx, dz, x0, z1, r))
    return min(t, _ray_circle_entry(px, pz, dx, dz, x1, z1, r))


@njit(cache=True)
def _ray_hit(rects, px, pz, dx, dz, length, r):
    """First t in [0, length] at which the circle of radius r centred at p + t d would overlap a rect
    (d unit); inf if none (rects outside the swept bounding box are skipped)."""
    ex = px + dx * length
    ez = pz + dz * length
    bx0 = min(px, ex) - r
    bx1 = max(px, ex) + r
    bz0 = min(pz, ez) - r
    bz1 = max(pz, ez) + r
    best = np.inf
    for k in range(rects.shape[0]):
        x0 = rects[k, 0]
        z0 = rects[k, 1]
        x1 = rects[k, 2]
        z1 = rects[k, 3]
        if x0 > bx1 or x1 < bx0 or z0 > bz1 or z1 < bz0:
            continue
        t = _ray_rect_entry(px, pz, dx, dz, x0, z0, x1, z1, r)
        if t < best:
            if t == 0.0:
                return 0.0
            best = t
    return best


@njit(cache=True)
def _segment_free(rects, px, pz, qx, qz, r):
    """True iff the circle of radius r can slide straight from p to q without overlapping a rect."""
    L = np.sqrt((qx - px) ** 2 + (qz - pz) ** 2)
    if L == 0.0:
        return True
    return _ray_hit(rects, px, pz, (qx - px) / L, (qz - pz) / L, L, r) >= L


@njit(cache=True)
def _move_forward(rects, x, z, yaw, distance, r):
    dx = -np.sin(yaw)
    dz = -np.cos(yaw)
    t = _ray_hit(rects, x, z, dx, dz, distance, r)
    if t >= distance:
        return x + dx * distance, z + dz * distance, False
    s = max(t - CONTACT_EPS, 0.0)
    return x + dx * s, z + dz * s, True


def move_forward(rects, x: float, z: float, yaw: float, distance: float = 0.25,
                 radius: float = AGENT_RADIUS) -> tuple[float, float, bool]:
    """Exact swept-circle forward motion without sliding: the agent moves along its heading as far
    as it can (up to ``distance``), stopping CONTACT_EPS short of the first contact.
    Returns (new_x, new_z, collided) with collided True iff the full distance was not made."""
    if not (math.isfinite(x) and math.isfinite(z) and math.isfinite(yaw) and math.isfinite(distance)):
        raise ValueError(f"move_forward needs finite inputs, got x={x}, z={z}, yaw={yaw}, distance={distance}")
    if distance < 0:
        raise ValueError(f"distance must be >= 0, got {distance}")
    nx, nz, col = _move_forward(_check_rects(rects), float(x), float(z), float(yaw), float(distance), float(radius))
    return nx, nz, bool(col)


# ------------------------------------------------------------------------------------------
# Grid kernels
# ------------------------------------------------------------------------------------------
def _supercover_offsets():
    """The 32 moves (a, b) with gcd 1 and max(|a|, |b|) <= 3, and the cells (closed unit squares
    around integer centres, corner touches included) each centre-to-centre segment passes
    through, start excluded, end included."""
    moves = []
    for a in range(-3, 4):
        for b in range(-3, 4):
            if (a, b) != (0, 0) and math.gcd(abs(a), abs(b)) == 1:
                moves.append((a, b))
    off_i, off_j, cost, ptr, pi, pj = [], [], [], [0], [], []
    for a, b in moves:
        off_i.append(a)
        off_j.append(b)
        cost.append(math.hypot(a, b))
        for i in range(min(0, a), max(0, a) + 1):
            for j in range(min(0, b), max(0, b) + 1):
                if (i, j) != (0, 0) and _segment_touches_square(a, b, i, j):
                    pi.append(i)
                    pj.append(j)
        ptr.append(len(pi))
    as_i = lambda v: np.array(v, dtype=np.int64)  # noqa: E731
    return as_i(off_i), as_i(off_j), np.array(cost), as_i(ptr), as_i(pi), as_i(pj)


def _segment_touches_square(a, b, i, j, tol=1e-9):
    t0, t1 = 0.0, 1.0
    for p, d, lo, hi in ((0.0, a, i - 0.5 - tol, i + 0.5 + tol), (0.0, b, j - 0.5 - tol, j + 0.5 + tol)):
        if d == 0:
            if not lo <= p <= hi:
                return False
            continue
        u, v = (lo - p) / d, (hi - p) / d
        t0, t1 = max(t0, min(u, v)), min(t1, max(u, v))
    return t0 <= t1


_OFF_I, _OFF_J, _COST, _PATH_PTR, _PATH_I, _PATH_J = _supercover_offsets()
assert len(_OFF_I) == 32


@njit(cache=True)
def _nav_mask(rects, r, floor_room, fox, foz, fres, ox, oz, res, nx, nz):
    nav = np.zeros((nx, nz), dtype=np.bool_)
    for i in range(nx):
        x = ox + (i + 0.5) * res
        for j in range(nz):
            nav[i, j] = _on_floor(floor_room, fox, foz, fres, x, oz + (j + 0.5) * res)
    r2 = r * r
    for k in range(rects.shape[0]):
        i0 = max(int(np.floor((rects[k, 0] - r - ox) / res - 0.5)), 0)
        i1 = min(int(np.ceil((rects[k, 2] + r - ox) / res - 0.5)), nx - 1)
        j0 = max(int(np.floor((rects[k, 1] - r - oz) / res - 0.5)), 0)
        j1 = min(int(np.ceil((rects[k, 3] + r - oz) / res - 0.5)), nz - 1)
        for i in range(i0, i1 + 1):
            x = ox + (i + 0.5) * res
            for j in range(j0, j1 + 1):
                if nav[i, j] and _rect_dist_sq(rects, k, x, oz + (j + 0.5) * res) < r2:
                    nav[i, j] = False
    return nav


@njit(cache=True)
def _label_components(nav):
    nx, nz = nav.shape
    comp = np.full((nx, nz), -1, dtype=np.int32)
    stack = np.empty(nx * nz, dtype=np.int64)
    sizes = np.zeros(nx * nz + 1, dtype=np.int64)
    n_comp = 0
    for si in range(nx):
        for sj in range(nz):
            if not nav[si, sj] or comp[si, sj] >= 0:
                continue
            comp[si, sj] = n_comp
            top = 0
            stack[top] = si * nz + sj
            top += 1
            size = 0
            while top > 0:
                top -= 1
                u = stack[top]
                i = u // nz
                j = u - i * nz
                size += 1
                for di in range(-1, 2):
                    for dj in range(-1, 2):
                        if di == 0 and dj == 0:
                            continue
                        a = i + di
                        b = j + dj
                        if a < 0 or b < 0 or a >= nx or b >= nz or not nav[a, b] or comp[a, b] >= 0:
                            continue
                        if di != 0 and dj != 0 and not (nav[i + di, j] and nav[i, j + dj]):
                            continue
                        comp[a, b] = n_comp
                        stack[top] = a * nz + b
                        top += 1
            sizes[n_comp] = size
            n_comp += 1
    return comp, sizes[:n_comp].copy()


@njit(cache=True)
def _move_masks(nav, floor_ok, rects, r, ox, oz, res, off_i, off_j, cost, ptr, pi, pj):
    """Bit k of masks[i, j] is set iff move k from navigable cell (i, j) ends on a navigable cell,
    every cell its segment passes through is on a floor, and the agent's circle can slide along the
    segment without touching an obstacle (exact swept test against the rects near the cell)."""
    nx, nz = nav.shape
    masks = np.zeros((nx, nz), dtype=np.uint32)
    for i in range(nx):
        for j in range(nz):
            if not nav[i, j]:
                continue
            m = np.uint32(0)
            for k in range(off_i.shape[0]):
                ti = i + off_i[k]
                tj = j + off_j[k]
                if ti < 0 or tj < 0 or ti >= nx or tj >= nz or not nav[ti, tj]:
                    continue
                ok = True
                for p in range(ptr[k], ptr[k + 1]):
                    if not floor_ok[i + pi[p], j + pj[p]]:
                        ok = False
                        break
                if ok:
                    m |= np.uint32(1) << np.uint32(k)
            masks[i, j] = m
    reach = r + 3.7 * res  # farther cells cannot reach this rect with any move
    for q in range(rects.shape[0]):
        x0 = rects[q, 0]
        z0 = rects[q, 1]
        x1 = rects[q, 2]
        z1 = rects[q, 3]
        i0 = max(int(np.floor((x0 - reach - ox) / res - 0.5)), 0)
        i1 = min(int(np.ceil((x1 + reach - ox) / res - 0.5)), nx - 1)
        j0 = max(int(np.floor((z0 - reach - oz) / res - 0.5)), 0)
        j1 = min(int(np.ceil((z1 + reach - oz) / res - 0.5)), nz - 1)
        for i in range(i0, i1 + 1):
            x = ox + (i + 0.5) * res
            for j in range(j0, j1 + 1):
                m = masks[i, j]
                if m == 0:
                    continue
                z = oz + (j + 0.5) * res
                if _rect_dist_sq(rects, q, x, z) >= reach * reach:
                    continue
                for k in range(off_i.shape[0]):
                    if (m >> np.uint32(k)) & np.uint32(1):
                        L = cost[k] * res
                        if _ray_rect_entry(x, z, off_i[k] * res / L, off_j[k] * res / L, x0, z0, x1, z1, r) < L:
                            m &= ~(np.uint32(1) << np.uint32(k))
                masks[i, j] = m
    return masks


@njit(cache=True)
def _rects_near(rects, x, z, reach):
    """The rects within ``reach`` of (x, z) (a compact copy, in their order)."""
    keep = np.empty(rects.shape[0], dtype=np.int64)
    k = 0
    for q in range(rects.shape[0]):
        if (rects[q, 0] - reach <= x <= rects[q, 2] + reach) and (rects[q, 1] - reach <= z <= rects[q, 3] + reach):
            keep[k] = q
            k += 1
    out = np.empty((k, 4))
    for q in range(k):
        out[q] = rects[keep[q]]
    return out


@njit(cache=True)
def _corner_nodes(rects, r, floor_room, fox, foz, fres, ox, oz, res, nx, nz, n_per):
    """Navigable vertices of circumscribed n_per-gons around every rect corner (radius
    r / cos(pi / n_per)), so that polygon edges never cut the rounded corner of an inflated rect."""
    big = r / np.cos(np.pi / n_per) * (1.0 + 1e-9)
    out = np.empty((rects.shape[0] * 4 * n_per, 2))
    m = 0
    for q in range(rects.shape[0]):
        local = _rects_near(rects, 0.5 * (rects[q, 0] + rects[q, 2]), 0.5 * (rects[q, 1] + rects[q, 3]),
                            0.5 * max(rects[q, 2] - rects[q, 0], rects[q, 3] - rects[q, 1]) + big + r + 1e-6)
        for c in range(4):
            cx = rects[q, 0] if c % 2 == 0 else rects[q, 2]
            cz = rects[q, 1] if c < 2 else rects[q, 3]
            for a in range(n_per):
                ang = 2.0 * np.pi * (a + 0.5) / n_per
                px = cx + big * np.cos(ang)
                pz = cz + big * np.sin(ang)
                u = (px - ox) / res
                v = (pz - oz) / res
                if not (u >= 0.0 and v >= 0.0 and u < nx and v < nz):
                    continue
                if _on_floor(floor_room, fox, foz, fres, px, pz) and _point_clear(local, px, pz, r):
                    out[m, 0] = px
                    out[m, 1] = pz
                    m += 1
    return out[:m].copy()


@njit(cache=True)
def _push_edge(src, dst, w, n, a, b, c):
    if n == src.shape[0]:
        ns = np.empty(2 * n, dtype=np.int64)
        nd = np.empty(2 * n, dtype=np.int64)
        nw = np.empty(2 * n, dtype=np.float64)
        ns[:n] = src
        nd[:n] = dst
        nw[:n] = w
        src, dst, w = ns, nd, nw
    src[n] = a
    dst[n] = b
    w[n] = c
    return src, dst, w, n + 1


@njit(cache=True)
def _near_navigable(nav):
    """Cells with a navigable cell in their 3x3 neighbourhood (where DistanceField.distance sees one)."""
    nx, nz = nav.shape
    out = np.zeros((nx, nz), dtype=np.bool_)
    for i in range(nx):
        for j in range(nz):
            if nav[i, j]:
                for a in range(max(i - 1, 0), min(i + 2, nx)):
                    for b in range(max(j - 1, 0), min(j + 2, nz)):
                        out[a, b] = True
    return out


@njit(cache=True)
def _along_near(near, ox, oz, res, px, pz, qx, qz):
    """Every point of segment p-q (sampled at res / 4) lies in a cell of ``near``."""
    nx, nz = near.shape
    n = int(np.ceil(np.sqrt((qx - px) ** 2 + (qz - pz) ** 2) / (0.25 * res))) + 1
    for s in range(n + 1):
        t = s / n
        a = int(np.floor((px + t * (qx - px) - ox) / res))
        b = int(np.floor((pz + t * (qz - pz) - oz) / res))
        if a < 0 or b < 0 or a >= nx or b >= nz or not near[a, b]:
            return False
    return True


@njit(cache=True)
def _node_edges(nodes, nav, near, rects, r, ox, oz, res, cell_reach, node_reach):
    """Undirected edges (CSR over the nx * nz cells then the nodes) joining every corner node to the
    navigable cells within ``cell_reach`` cells and to the nodes within ``node_reach`` metres, when
    the agent can slide straight between them and the whole segment stays within one cell of a
    navigable cell (so paths never use passages narrower than the grid can represent)."""
    nx, nz = nav.shape
    n_cells = nx * nz
    m = nodes.shape[0]
    cap = 1024
    src = np.empty(cap, dtype=np.int64)
    dst = np.empty(cap, dtype=np.int64)
    w = np.empty(cap, dtype=np.float64)
    n = 0
    # Every segment from node a stays within ``reach`` of it: only the rects that close can block it
    # (the same answers as testing them all, at a fraction of the cost when there are thousands).
    reach = max((cell_reach + 1) * res * np.sqrt(2.0), node_reach) + r + 1e-6
    for a in range(m):
        px = nodes[a, 0]
        pz = nodes[a, 1]
        local = _rects_near(rects, px, pz, reach)
        ci = int(np.floor((px - ox) / res))
        cj = int(np.floor((pz - oz) / res))
        for i in range(max(ci - cell_reach, 0), min(ci + cell_reach + 1, nx)):
            cx = ox + (i + 0.5) * res
            for j in range(max(cj - cell_reach, 0), min(cj + cell_reach + 1, nz)):
                if not nav[i, j]:
                    continue
                cz = oz + (j + 0.5) * res
                if _along_near(near, ox, oz, res, px, pz, cx, cz) and _segment_free(local, px, pz, cx, cz, r):
                    d = np.sqrt((cx - px) ** 2 + (cz - pz) ** 2)
                    src, dst, w, n = _push_edge(src, dst, w, n, n_cells + a, i * nz + j, d)
                    src, dst, w, n = _push_edge(src, dst, w, n, i * nz + j, n_cells + a, d)
        for b in range(a + 1, m):
            d = np.sqrt((nodes[b, 0] - px) ** 2 + (nodes[b, 1] - pz) ** 2)
            if (d <= node_reach and _along_near(near, ox, oz, res, px, pz, nodes[b, 0], nodes[b, 1])
                    and _segment_free(local, px, pz, nodes[b, 0], nodes[b, 1], r)):
                src, dst, w, n = _push_edge(src, dst, w, n, n_cells + a, n_cells + b, d)
                src, dst, w, n = _push_edge(src, dst, w, n, n_cells + b, n_cells + a, d)
    ptr = np.zeros(n_cells + m + 1, dtype=np.int64)
    for e in range(n):
        ptr[src[e] + 1] += 1
    for u in range(n_cells + m):
        ptr[u + 1] += ptr[u]
    fill = ptr[:-1].copy()
    edst = np.empty(n, dtype=np.int64)
    ew = np.empty(n, dtype=np.float64)
    for e in range(n):
        k = fill[src[e]]
        edst[k] = dst[e]
        ew[k] = w[e]
        fill[src[e]] += 1
    return ptr, edst, ew


@njit(cache=True, nogil=True)
def _dijkstra(init, n_nodes, masks, off_i, off_j, cost, eptr, edst, ew, limit):
    """Multi-source Dijkstra over the cells (grid moves allowed by ``masks``, costs in metres) and
    ``n_nodes`` extra vertices joined by the CSR edges (eptr, edst, ew). Returns the cell distances.
    The search stops once the smallest open distance exceeds ``limit``: every distance <= limit is
    then final (and identical to the unbounded search's), every other one is set to inf."""
    nx, nz = init.shape
    n_cells = nx * nz
    dist = np.full(n_cells + n_nodes, np.inf)
    dist[:n_cells] = init.ravel()
    mflat = masks.ravel()
    n_moves = off_i.shape[0]
    delta = np.empty(n_moves, dtype=np.int64)
    for k in range(n_moves):
        delta[k] = off_i[k] * nz + off_j[k]
    cap = max(1024, n_cells // 4)
    keys = np.empty(cap, dtype=np.float64)
    vals = np.empty(cap, dtype=np.int64)
    n = 0
    for u in range(n_cells):
        if dist[u] < np.inf:
            keys, vals = heap_push_grow(keys, vals, n, dist[u], u)
            n += 1
    while n > 0:
        d, u = heap_pop(keys, vals, n)
        n -= 1
        if d > dist[u]:
            continue
        if d > limit:
            for c in range(n_cells):
                if dist[c] > limit:
                    dist[c] = np.inf
            break
        if u < n_cells:
            m = mflat[u]
            if m != 0:
                for k in range(n_moves):
                    if (m >> np.uint32(k)) & np.uint32(1):
                        v = u + delta[k]
                        nd = d + cost[k]
                        if nd < dist[v]:
                            dist[v] = nd
                            keys, vals = heap_push_grow(keys, vals, n, nd, v)
                            n += 1
        for e in range(eptr[u], eptr[u + 1]):
            v = edst[e]
            nd = d + ew[e]
            if nd < dist[v]:
                dist[v] = nd
                keys, vals = heap_push_grow(keys, vals, n, nd, v)
                n += 1
    return dist[:n_cells].reshape(nx, nz)


@njit(cache=True)
def _segment_clear(nav, ox, oz, res, x, z, ex, ez):
    """Samples the segment (x, z) -> (ex, ez) at 1/8 steps: every sample's cell must be navigable,
    except the two end points' own cells (a navigable point may lie in a non-navigable cell)."""
    nx, nz = nav.shape
    ci = int(np.floor((x - ox) / res))
    cj = int(np.floor((z - oz) / res))
    ei = int(np.floor((ex - ox) / res))
    ej = int(np.floor((ez - oz) / res))
    for s in range(1, 8):
        t = s / 8.0
        a = int(np.floor((x + t * (ex - x) - ox) / res))
        b = int(np.floor((z + t * (ez - z) - oz) / res))
        if (a == ci and b == cj) or (a == ei and b == ej):
            continue
        if a < 0 or b < 0 or a >= nx or b >= nz or not nav[a, b]:
            return False
    return True


# 0.6 m at 5 cm. The agent's swept disc fits through passages that are wider than its diameter by
# less than a cell, where no cell centre is navigable: a held-out episode's agent squeezed 0.5 m into
# a 0.371 m gap between a sofa and a wall (1.1 cm to spare) and read inf at 0.3 m.
_FALLBACK_CELLS = 12
# 2 m at 5 cm, for a point with no navigable cell at all in the 5x5 cells around it: a corridor
# between a wall and furniture a little wider than the agent can hold no navigable cell centre
# along its whole length (a val episode's agent stood 0.7 m from the nearest reached cell). A
# point beside navigable cells that the field does not reach (a closed room) stays inf.
_FALLBACK_CELLS_UNRESOLVED = 40


@njit(cache=True)
def _field_at(field, nav, ox, oz, res, sptr, sxy, x, z):
    """Distance at a continuous point: min of field[c] + |p - centre(c)| over the cells c of the 4x4
    block around p and of |p - s| over the sources s in the 5x5 cells around p's cell (cells and
    sources beyond the 2x2 nearest centres only with a clear segment); if none, the nearest
    reached cell within _FALLBACK_CELLS (_FALLBACK_CELLS_UNRESOLVED where no cell of the 5x5
    around the point is navigable); inf if none there either (off the grid, unreachable)."""
    nx, nz = field.shape
    u = (x - ox) / res - 0.5
    v = (z - oz) / res - 0.5
    if not (u > -3.0 and v > -3.0 and u < nx + 2.0 and v < nz + 2.0):
        return np.inf
    iu = int(np.floor(u))
    jv = int(np.floor(v))
    best = np.inf
    for i in range(max(iu - 1, 0), min(iu + 3, nx)):
        cx = ox + (i + 0.5) * res
        for j in range(max(jv - 1, 0), min(jv + 3, nz)):
            f = field[i, j]
            if not f < best:
                continue
            cz = oz + (j + 0.5) * res
            cand = f + np.sqrt((cx - x) ** 2 + (cz - z) ** 2)
            if cand >= best:
                continue
            if i < iu or i > iu + 1 or j < jv or j > jv + 1:
                if not _segment_clear(nav, ox, oz, res, x, z, cx, cz):
                    continue
            best = cand
    ci = int(np.floor((x - ox) / res))
    cj = int(np.floor((z - oz) / res))
    for i in range(max(ci - 2, 0), min(ci + 3, nx)):
        for j in range(max(cj - 2, 0), min(cj + 3, nz)):
            c = i * nz + j
            for k in range(sptr[c], sptr[c + 1]):
                cand = np.sqrt((sxy[k, 0] - x) ** 2 + (sxy[k, 1] - z) ** 2)
                if cand < best and _segment_clear(nav, ox, oz, res, x, z, sxy[k, 0], sxy[k, 1]):
                    best = cand
    if best == np.inf:
        # The agent's swept-disc physics can leave it where the grid's conservative cells are not
        # navigable (squeezed between chair legs): it did walk there, so measure from the nearest
        # reached cell within FALLBACK_CELLS (straight-line to it), not inf; farther where no cell
        # around the point is navigable (a passage the grid does not resolve at all).
        best = _nearest_reached(field, ox, oz, res, x, z, ci, cj, _FALLBACK_CELLS)
        if best == np.inf and not nav[max(ci - 2, 0):max(min(ci + 3, nx), 0), max(cj - 2, 0):max(min(cj + 3, nz), 0)].any():
            best = _nearest_reached(field, ox, oz, res, x, z, ci, cj, _FALLBACK_CELLS_UNRESOLVED)
    return best


@njit(cache=True)
def _nearest_reached(field, ox, oz, res, x, z, ci, cj, cells):
    """min of field[c] + |p - centre(c)| over the cells c within ``cells`` of p's cell (ci, cj)."""
    nx, nz = field.shape
    best = np.inf
    for i in range(max(ci - cells, 0), min(ci + cells + 1, nx)):
        cx = ox + (i + 0.5) * res
        for j in range(max(cj - cells, 0), min(cj + cells + 1, nz)):
            f = field[i, j]
            if f < best:
                cz = oz + (j + 0.5) * res
                cand = f + np.sqrt((cx - x) ** 2 + (cz - z) ** 2)
                if cand < best:
                    best = cand
    return best


@njit(cache=True)
def _waypoint(field, nav, ox, oz, res, x, z, distance, lookahead):
    """(found, wx, wz): the farthest cell in line of sight (``_segment_clear``) from (x, z) on the
    steepest-descent walk of ``field`` (8 neighbours) from the reached cell nearest (x, z), up to
    the cell where the field is ``lookahead`` below ``distance`` (that of (x, z)); found = False if
    no reached cell is within _FALLBACK_CELLS."""
    nx, nz = field.shape
    ci = int(np.floor((x - ox) / res))
    cj = int(np.floor((z - oz) / res))
    bi, bj, near = -1, -1, np.inf
    for i in range(max(ci - _FALLBACK_CELLS, 0), min(ci + _FALLBACK_CELLS + 1, nx)):
        for j in range(max(cj - _FALLBACK_CELLS, 0), min(cj + _FALLBACK_CELLS + 1, nz)):
            if field[i, j] < np.inf:
                off = (ox + (i + 0.5) * res - x) ** 2 + (oz + (j + 0.5) * res - z) ** 2
                if off < near:
                    bi, bj, near = i, j, off
    if bi < 0:
        return False, x, z
    stop = distance - lookahead
    max_len = int(4.0 * lookahead / res) + 8
    pi = np.empty(max_len, dtype=np.int64)
    pj = np.empty(max_len, dtype=np.int64)
    i, j = bi, bj
    pi[0], pj[0] = i, j
    n = 1
    while n < max_len and field[i, j] > stop:
        ni, nj, nf = -1, -1, field[i, j]
        for di in range(-1, 2):
            for dj in range(-1, 2):
                a, b = i + di, j + dj
                if (di == 0 and dj == 0) or a < 0 or b < 0 or a >= nx or b >= nz:
                    continue
                if field[a, b] < nf:
                    ni, nj, nf = a, b, field[a, b]
        if ni < 0:
            break  # a minimum: the goal's own block
        i, j = ni, nj
        pi[n], pj[n] = i, j
        n += 1
    for k in range(n - 1, -1, -1):
        cx = ox + (pi[k] + 0.5) * res
        cz = oz + (pj[k] + 0.5) * res
        if k == 0 or _segment_clear(nav, ox, oz, res, x, z, cx, cz):
            return True, cx, cz
    return True, x, z


@njit(cache=True)
def _field_at_many(field, nav, ox, oz, res, sptr, sxy, pts):
    out = np.empty(pts.shape[0], dtype=np.float64)
    for k in range(pts.shape[0]):
        out[k] = _field_at(field, nav, ox, oz, res, sptr, sxy, pts[k, 0], pts[k, 1])
    return out


@njit(cache=True)
def _seed_sources(nav, ox, oz, res, pts):
    """Initial values: for each source, every navigable cell of its 4x4 block reachable by a clear
    segment gets |source - centre|. Returns (init, index of the first source with no navigable cell
    within one cell of its own cell, or -1)."""
    nx, nz = nav.shape
    init = np.full((nx, nz), np.inf)
    for k in range(pts.shape[0]):
        x = pts[k, 0]
        z = pts[k, 1]
        ci = int(np.floor((x - ox) / res))
        cj = int(np.floor((z - oz) / res))
        near = False
        for i in range(max(ci - 1, 0), min(ci + 2, nx)):
            for j in range(max(cj - 1, 0), min(cj + 2, nz)):
                if nav[i, j]:
                    near = True
        if not near:
            return init, k
        iu = int(np.floor((x - ox) / res - 0.5))
        jv = int(np.floor((z - oz) / res - 0.5))
        for i in range(max(iu - 1, 0), min(iu + 3, nx)):
            cx = ox + (i + 0.5) * res
            for j in range(max(jv - 1, 0), min(jv + 3, nz)):
                if not nav[i, j]:
                    continue
                cz = oz + (j + 0.5) * res
                d = np.sqrt((cx - x) ** 2 + (cz - z) ** 2)
                if d >= init[i, j]:
                    continue
                if i < iu or i > iu + 1 or j < jv or j > jv + 1:
                    if not _segment_clear(nav, ox, oz, res, x, z, cx, cz):
                        continue
                init[i, j] = d
    return init, -1


# ------------------------------------------------------------------------------------------
# NavGrid and DistanceField
# ------------------------------------------------------------------------------------------
class NavGrid:
    """Navigable cells of a scene for an agent of ``radius`` (see module docstring for indexing).

    Attributes: ``plan`` (the FloorPlan), ``rects`` (its obstacles), ``scene`` (the CompiledScene
    it was built from; None for a floor plan of a mesh), ``radius``, ``origin``
    (x0, z0), ``resolution``, ``navigable`` bool (nx, nz), ``components`` int32 (nx, nz) (-1 off the
    navigable area; 8-connected, a diagonal step only when both orthogonal neighbours are
    navigable), ``component_sizes`` int64 (n_components,) in cells.

    Distance fields run Dijkstra on a graph built once (lazily) per grid: the 32 grid moves with
    max(|a|, |b|) <= 3, each kept only if the agent can slide straight along it (exact swept-circle
    test), plus "corner nodes" on circumscribed 16-gons around every obstacle corner, joined to the
    cells within 3 cells and to each other. The corner nodes let paths hug inflated corners instead
    of the cell centres up to a cell outside them; every edge is a feasible straight motion, so grid
    distances are upper bounds of the true geodesic distance (up to ~1.3 % from the 32 directions).
    Node edges must stay within one cell of a navigable cell: a passage with no navigable cell
    (narrower than the agent's diameter plus up to one cell) counts as closed.
    """

    CORNER_POINTS = 16
    NODE_CELL_REACH = 3  # cells
    NODE_NODE_REACH = 0.3  # metres

    def __init__(self, plan: FloorPlan, rects: np.ndarray, radius: float, origin, resolution: float,
                 navigable: np.ndarray, scene: CompiledScene | None = None):
        self.plan = plan
        self.scene = scene
        self.rects = rects
        self.radius = float(radius)
        self.origin = (float(origin[0]), float(origin[1]))
        self.resolution = float(resolution)
        self.navigable = navigable
        self.components, self.component_sizes = _label_components(navigable)
        self._graph = None
        self._flat_nav = np.flatnonzero(navigable.ravel())

    @staticmethod
    def build(scene: CompiledScene | Scene | FloorPlan, resolution: float = 0.05, radius: float = AGENT_RADIUS,
              agent_height: float = AGENT_HEIGHT, floor_clearance: float = FLOOR_CLEARANCE) -> "NavGrid":
        """Rasterises the navigable area: a cell is navigable iff its centre is on the floor and at
        distance >= radius from every obstacle footprint. ``scene``: a box scene (its floor plan is
        taken for ``agent_height`` and ``floor_clearance``) or a ``FloorPlan`` (a mesh scene's)."""
        compiled = None if isinstance(scene, FloorPlan) else _compiled(scene)
        plan = scene if compiled is None else floor_plan(compiled, agent_height, floor_clearance)
        if not (resolution > 0 and math.isfinite(resolution)):
            raise ValueError(f"resolution must be a positive number, got {resolution}")
        if not (radius >= 0 and math.isfinite(radius)):
            raise ValueError(f"radius must be >= 0, got {radius}")
        rects = _check_rects(plan.rects)
        x0, z0, x1, z1 = (float(v) for v in plan.bounds)
        nx = int(math.ceil((x1 - x0) / resolution - 1e-6))
        nz = int(math.ceil((z1 - z0) / resolution - 1e-6))
        if nx <= 0 or nz <= 0:
            raise ValueError(f"scene bounds {plan.bounds} are empty")
        nav = _nav_mask(rects, float(radius), plan.floor_room, float(plan.floor_origin[0]), float(plan.floor_origin[1]),
                        float(plan.floor_resolution), x0, z0, float(resolution), nx, nz)
        return NavGrid(plan, rects, radius, (x0, z0), resolution, nav, compiled)

    # ---- geometry ------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.navigable.shape

    def world_to_cell(self, x: float, z: float) -> tuple[int, int]:
        """Cell (i, j) containing (x, z) (not clamped: may lie outside the grid)."""
        _check_finite("position", x, z)
        return (int(math.floor((x - self.origin[0]) / self.resolution)),
                int(math.floor((z - self.origin[1]) / self.resolution)))

    def cell_to_world(self, i: int, j: int) -> tuple[float, float]:
        """Centre (x, z) of cell (i, j)."""
        return (self.origin[0] + (i + 0.5) * self.resolution, self.origin[1] + (j + 0.5) * self.resolution)

    def in_grid(self, i: int, j: int) -> bool:
        return 0 <= i < self.navigable.shape[0] and 0 <= j < self.navigable.shape[1]

    def is_navigable(self, x: float, z: float) -> bool:
        """Exact continuous test: the agent fits at (x, z) and stands on a room floor."""
        return is_navigable_point(self.rects, x, z, self.radius, self.plan)

    def component_at(self, x: float, z: float) -> int:
        """Component of the navigable cell nearest to (x, z) within one cell of its cell, or -1."""
        ci, cj = self.world_to_cell(x, z)
        best, best_d = -1, math.inf
        for i in range(ci - 1, ci + 2):
            for j in range(cj - 1, cj + 2):
                if self.in_grid(i, j) and self.navigable[i, j]:
                    cx, cz = self.cell_to_world(i, j)
                    d = (cx - x) ** 2 + (cz - z) ** 2
                    if d < best_d:
                        best, best_d = int(self.components[i, j]), d
        return best

    def largest_component(self) -> int:
        if len(self.component_sizes) == 0:
            raise ValueError("the scene has no navigable cell")
        return int(np.argmax(self.component_sizes))

    def sample_navigable(self, rng: np.random.Generator, component: int | None = None) -> tuple[float, float]:
        """Centre (x, z) of a uniformly random navigable cell (of ``component`` if given)."""
        if component is None:
            cells = self._flat_nav
        else:
            if not 0 <= component < len(self.component_sizes):
                raise ValueError(f"component {component} does not exist ({len(self.component_sizes)} components)")
            cells = np.flatnonzero(self.components.ravel() == component)
        if len(cells) == 0:
            raise ValueError("the scene has no navigable cell")
        u = int(cells[rng.integers(len(cells))])
        return self.cell_to_world(*divmod(u, self.navigable.shape[1]))

    # ---- distances -----------------------------------------------------------------------
    def graph(self):
        """(masks, corner_nodes, eptr, edst, ew): the distance-field graph (built on first use)."""
        if self._graph is None:
            cs, (ox, oz), res, r = self.plan, self.origin, self.resolution, self.radius
            fo = (cs.floor_room, float(cs.floor_origin[0]), float(cs.floor_origin[1]), float(cs.floor_resolution))
            nx, nz = self.shape
            floor_ok = _nav_mask(np.zeros((0, 4)), 0.0, *fo, ox, oz, res, nx, nz)
            masks = _move_masks(self.navigable, floor_ok, self.rects, r, ox, oz, res, _OFF_I, _OFF_J, _COST,
                                _PATH_PTR, _PATH_I, _PATH_J)
            nodes = _corner_nodes(self.rects, r, *fo, ox, oz, res, nx, nz, self.CORNER_POINTS)
            near = _near_navigable(self.navigable)
            eptr, edst, ew = _node_edges(nodes, self.navigable, near, self.rects, r, ox, oz, res,
                                         self.NODE_CELL_REACH, self.NODE_NODE_REACH)
            self._graph = (masks, nodes, eptr, edst, ew)
        return self._graph

    def distance_field(self, sources_xz, max_distance: float = math.inf) -> "DistanceField":
        """Multi-source geodesic distances (metres) on the navigable area (see the class docstring).
        Each source seeds the navigable cells of its 4x4 block with |source - centre|. Raises
        ValueError for a non-finite source or one with no navigable cell within one cell of its own.

        A finite ``max_distance`` stops the search there (cheaper): cells farther away read inf, and
        a point's ``distance`` is exact (the unbounded field's value) wherever it is below
        ``max_distance``; at or beyond it, it is inf or an upper bound (``DistanceField.max_distance``)."""
        if not (max_distance > 0):
            raise ValueError(f"max_distance must be positive, got {max_distance}")
        pts = np.asarray(sources_xz, dtype=np.float64)
        if pts.ndim == 1 and pts.shape[0] == 2:
            pts = pts[None, :]
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] == 0:
            raise ValueError(f"sources_xz must be a non-empty (K, 2) array of (x, z); got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            bad = pts[~np.all(np.isfinite(pts), axis=1)][0]
            raise ValueError(f"source point ({bad[0]}, {bad[1]}) is not finite")
        pts = np.ascontiguousarray(pts)
        init, bad = _seed_sources(self.navigable, self.origin[0], self.origin[1], self.resolution, pts)
        if bad >= 0:
            x, z = pts[bad]
            raise ValueError(f"source point ({x:.4f}, {z:.4f}) (index {bad}) is off the navigable area: "
                             f"no navigable cell within one cell ({self.resolution} m) of it")
        masks, nodes, eptr, edst, ew = self.graph()
        field = _dijkstra(init, len(nodes), masks, _OFF_I, _OFF_J, _COST * self.resolution, eptr, edst, ew,
                          float(max_distance))
        return DistanceField(self, field, pts, float(max_distance))

    def geodesic_distance(self, a_xz, b_xz) -> float:
        """Geodesic distance from point a to point b (inf if not connected)."""
        return self.distance_field(np.asarray(b_xz, dtype=np.float64).reshape(1, 2)).distance(*map(float, a_xz))


class DistanceField:
    """Geodesic distance to a set of sources. ``field`` (nx, nz) float64 holds cell-centre
    distances (inf where unreachable or not navigable); ``distance``/``distances`` evaluate it at
    continuous points as the min over the 4x4 surrounding cells c of field[c] + |p - centre(c)|
    and over the sources s within ~2 cells of |p - s| (so it is 0 at a source). A field searched only
    up to a finite ``max_distance`` (``NavGrid.distance_field``) is exact below it only."""

    def __init__(self, navgrid: NavGrid, field: np.ndarray, sources: np.ndarray, max_distance: float = math.inf):
        self.navgrid, self.field, self.sources = navgrid, field, sources
        self.max_distance = float(max_distance)
        nx, nz = field.shape
        g = navgrid
        ci = np.clip(np.floor((sources[:, 0] - g.origin[0]) / g.resolution), 0, nx - 1).astype(np.int64)
        cj = np.clip(np.floor((sources[:, 1] - g.origin[1]) / g.resolution), 0, nz - 1).astype(np.int64)
        cell = ci * nz + cj
        order = np.argsort(cell, kind="stable")
        self._sxy = np.ascontiguousarray(sources[order])
        self._sptr = np.zeros(nx * nz + 1, dtype=np.int64)
        np.cumsum(np.bincount(cell, minlength=nx * nz), out=self._sptr[1:])

    def distance(self, x: float, z: float) -> float:
        """Geodesic distance from (x, z) to the nearest source; inf if unreachable / off the grid."""
        if not (math.isfinite(x) and math.isfinite(z)):
            raise ValueError(f"position must be finite, got ({x}, {z})")
        g = self.navgrid
        return float(_field_at(self.field, g.navigable, g.origin[0], g.origin[1], g.resolution, self._sptr, self._sxy,
                               float(x), float(z)))

    def waypoint(self, x: float, z: float, lookahead: float) -> tuple[float, float] | None:
        """A point about ``lookahead`` metres along the shortest path from (x, z) to the nearest
        source: the farthest cell of the field's steepest-descent walk, up to where the distance
        has fallen by ``lookahead``, that is in straight, clear line from (x, z) (as the agent's
        A* local goal is). The nearest source itself when it is within ``lookahead``; None where no
        reached cell is near (x, z)."""
        if not (math.isfinite(x) and math.isfinite(z)):
            raise ValueError(f"position must be finite, got ({x}, {z})")
        if not lookahead > 0:
            raise ValueError(f"lookahead must be positive, got {lookahead}")
        d = self.distance(x, z)
        if d <= lookahead:
            k = int(np.argmin(np.hypot(self.sources[:, 0] - x, self.sources[:, 1] - z)))
            return float(self.sources[k, 0]), float(self.sources[k, 1])
        g = self.navgrid
        found, wx, wz = _waypoint(self.field, g.navigable, g.origin[0], g.origin[1], g.resolution, float(x), float(z),
                                  d, float(lookahead))
        return (float(wx), float(wz)) if found else None

    def distances(self, points) -> np.ndarray:
        """Vectorised ``distance`` for an (N, 2) array of (x, z)."""
        pts = np.ascontiguousarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"points must be an (N, 2) array of (x, z); got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("points must be finite")
        g = self.navgrid
        return _field_at_many(self.field, g.navigable, g.origin[0], g.origin[1], g.resolution, self._sptr, self._sxy,
                              pts)
