"""The floor plan of a triangle mesh, for the navigation of ``beyond.sim.navigation``.

One floor at a time (``floor_y``, the height the agent stands at; ``floor_levels`` lists a
mesh's candidates). For Habitat's agent (a cylinder of radius 0.18 m and height 0.88 m that
climbs steps of up to 0.2 m):

* **Floor**: a cell of the floor raster is floor when its centre lies under (or on the edge of) an upward-facing
  triangle (slope at most ``MAX_SLOPE_DEG``) whose corners are all within ``max_climb`` of
  ``floor_y``.
* **Obstacles**: every part of a triangle between ``floor_y + max_climb`` and ``floor_y +
  agent_height``, seen from above. Its axis-aligned edges become exact footprints of zero width
  (so an axis-aligned scene, such as an exported apartment, keeps its exact obstacle outlines);
  the slanted edges of a part thinner than two cells seen from above (a face seen edge-on at an
  angle) are rasterised conservatively (every cell of ``obstacle_resolution`` they touch, cut to
  the part's bounding box for parts of 16 cells (0.32 m) or more across, so that it blocks the
  agent wherever it stands; a fine mesh's small parts may overreach by a cell); a wider part is
  covered by the rectangles through the cell centres of its inside (falling up to a cell short of
  its slanted edges); cells are merged into rectangles. Insides of closed
  objects that no surface crosses within the band stay open: they are islands of the navigable
  area that no path reaches (as in Habitat's navmeshes).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from beyond.sim.navigation import FloorPlan

MAX_SLOPE_DEG = 30.0
FLOOR_RESOLUTION = 0.05  # metres, the floor raster (as the box scenes')
OBSTACLE_RESOLUTION = 0.02  # metres, the raster of obstacle parts that are not axis-aligned
SMALL_PART = 16  # cells: a part narrower than this has its slanted edges' cells kept whole


def _normals(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = corners.reshape(-1, 3, 3)
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    length = np.linalg.norm(n, axis=1)
    return n, length


def floor_levels(corners: np.ndarray, bin_size: float = 0.1) -> list[tuple[float, float]]:
    """(height, area m^2) of the horizontal-ish upward surfaces of a mesh, by height bin, largest
    area first: the candidate floors. A bin's height is that of its largest area at one height
    (to the millimetre), so that a rug on the floor does not lift it."""
    n, length = _normals(corners)
    up = n[:, 1] >= math.cos(math.radians(MAX_SLOPE_DEG)) * np.maximum(length, 1e-30)
    if not up.any():
        return []
    p = corners.reshape(-1, 3, 3)[up]
    heights = p[:, :, 1].mean(axis=1)
    area = 0.5 * length[up]
    bins = np.floor(heights / bin_size).astype(np.int64)
    out = []
    mm = np.rint(heights * 1000).astype(np.int64)
    for b in np.unique(bins):
        sel = bins == b
        levels, inverse = np.unique(mm[sel], return_inverse=True)
        per_level = np.bincount(inverse, weights=area[sel])
        out.append((float(levels[np.argmax(per_level)]) / 1000.0, float(area[sel].sum())))
    return sorted(out, key=lambda hv: -hv[1])


@njit(cache=True)
def _clip_band(p, lo, hi, out):
    """The triangle ``p`` (3, 3) clipped to lo <= y <= hi, into ``out`` (xz); returns the vertex count."""
    a = np.empty((8, 3))
    b = np.empty((8, 3))
    for k in range(3):
        a[k, 0], a[k, 1], a[k, 2] = p[k, 0], p[k, 1], p[k, 2]
    n = 3
    for side in range(2):
        m = 0
        for k in range(n):
            j = (k + 1) % n
            yk, yj = a[k, 1], a[j, 1]
            if side == 0:
                ink, inj = yk >= lo, yj >= lo
                level = lo
            else:
                ink, inj = yk <= hi, yj <= hi
                level = hi
            if ink:
                b[m, 0], b[m, 1], b[m, 2] = a[k, 0], a[k, 1], a[k, 2]
                m += 1
            if ink != inj:
                t = (level - yk) / (yj - yk)
                b[m, 0] = a[k, 0] + t * (a[j, 0] - a[k, 0])
                b[m, 1] = level
                b[m, 2] = a[k, 2] + t * (a[j, 2] - a[k, 2])
                m += 1
        for k in range(m):
            a[k, 0], a[k, 1], a[k, 2] = b[k, 0], b[k, 1], b[k, 2]
        n = m
        if n == 0:
            return 0
    for k in range(n):
        out[k, 0], out[k, 1] = a[k, 0], a[k, 2]
    return n


@njit(cache=True)
def _mark_segment(grid, ox, oz, res, ax, az, bx, bz, box, extra, ne):
    """Every cell the segment a-b touches (sampled at a quarter cell, with the cells each sample
    point lies on the border of): into ``grid`` when the cell lies inside ``box`` (x0, z0, x1, z1,
    the bounding box of the part) or the part is small (under SMALL_PART cells across), else as its
    intersection with ``box`` into ``extra`` (so that the cover of a large part never reaches past
    its extent, and a fine mesh does not turn into a rectangle per cell). Returns (extra, its
    count)."""
    nx, nz = grid.shape
    small = box[2] - box[0] < SMALL_PART * res or box[3] - box[1] < SMALL_PART * res
    length = math.hypot(bx - ax, bz - az)
    steps = max(1, int(math.ceil(length / (0.25 * res))))
    for s in range(steps + 1):
        t = s / steps
        x, z = ax + t * (bx - ax), az + t * (bz - az)
        fi, fj = (x - ox) / res, (z - oz) / res
        i, j = int(math.floor(fi)), int(math.floor(fj))
        for di in range(-1, 2):
            for dj in range(-1, 2):
                ii, jj = i + di, j + dj
                if ii < 0 or jj < 0 or ii >= nx or jj >= nz or grid[ii, jj]:
                    continue
                if not (fi >= ii - 1e-9 and fi <= ii + 1 + 1e-9 and fj >= jj - 1e-9 and fj <= jj + 1 + 1e-9):
                    continue
                cx0, cz0 = ox + ii * res, oz + jj * res
                cx1, cz1 = cx0 + res, cz0 + res
                inside = cx0 >= box[0] and cz0 >= box[1] and cx1 <= box[2] and cz1 <= box[3]
                if inside or small:  # a small part (a fine mesh's triangle) may overreach by a cell
                    grid[ii, jj] = True
                    continue
                if ne == extra.shape[0]:
                    grown = np.empty((2 * extra.shape[0], 4))
                    grown[:ne] = extra[:ne]
                    extra = grown
                extra[ne, 0], extra[ne, 1] = max(cx0, box[0]), max(cz0, box[1])
                extra[ne, 2], extra[ne, 3] = min(cx1, box[2]), min(cz1, box[3])
                ne += 1
    return extra, ne


@njit(cache=True)
def _mark_inside(grid, ox, oz, res, poly, n, inclusive):
    """Cells whose centre lies inside the convex polygon ``poly[:n]`` (xz): strictly inside, or
    on its boundary too when ``inclusive``."""
    nx, nz = grid.shape
    x0, x1, z0, z1 = poly[0, 0], poly[0, 0], poly[0, 1], poly[0, 1]
    area = 0.0
    for k in range(n):
        j = (k + 1) % n
        x0, x1 = min(x0, poly[k, 0]), max(x1, poly[k, 0])
        z0, z1 = min(z0, poly[k, 1]), max(z1, poly[k, 1])
        area += poly[k, 0] * poly[j, 1] - poly[j, 0] * poly[k, 1]
    if area == 0.0:
        return
    sign = 1.0 if area > 0.0 else -1.0
    i0, i1 = max(int(math.floor((x0 - ox) / res - 0.5)), 0), min(int(math.ceil((x1 - ox) / res - 0.5)), nx - 1)
    j0, j1 = max(int(math.floor((z0 - oz) / res - 0.5)), 0), min(int(math.ceil((z1 - oz) / res - 0.5)), nz - 1)
    for i in range(i0, i1 + 1):
        cx = ox + (i + 0.5) * res
        for j in range(j0, j1 + 1):
            cz = oz + (j + 0.5) * res
            inside = True
            for k in range(n):
                q = (k + 1) % n
                e = (poly[q, 0] - poly[k, 0]) * (cz - poly[k, 1]) - (poly[q, 1] - poly[k, 1]) * (cx - poly[k, 0])
                if sign * e < 0.0 or (sign * e == 0.0 and not inclusive):
                    inside = False
                    break
            if inside:
                grid[i, j] = True


@njit(cache=True)
def _obstacles(corners, lo, hi, inside, edges, ox, oz, res, segs, extra):
    """Rasterises the band lo < y < hi of every triangle: the cell centres its inside covers into
    ``inside``, the cells its slanted edges touch into ``edges`` (or, clipped to the part's extent,
    into ``extra``); its axis-aligned edges go exactly into ``segs`` (x0, z0, x1, z1). Returns
    (segs, extra)."""
    poly = np.empty((8, 2))
    p = np.empty((3, 3))
    box = np.empty(4)
    ns = ne = 0
    for t in range(corners.shape[0]):
        ymin = min(corners[t, 1], min(corners[t, 4], corners[t, 7]))
        ymax = max(corners[t, 1], max(corners[t, 4], corners[t, 7]))
        if ymax <= lo or ymin >= hi:
            continue
        for k in range(3):
            p[k, 0], p[k, 1], p[k, 2] = corners[t, 3 * k], corners[t, 3 * k + 1], corners[t, 3 * k + 2]
        n = _clip_band(p, lo, hi, poly)
        if n == 0:
            continue
        _mark_inside(inside, ox, oz, res, poly, n, False)
        box[0], box[1], box[2], box[3] = poly[0, 0], poly[0, 1], poly[0, 0], poly[0, 1]
        area2, longest = 0.0, 0.0
        for k in range(n):
            q = (k + 1) % n
            box[0], box[1] = min(box[0], poly[k, 0]), min(box[1], poly[k, 1])
            box[2], box[3] = max(box[2], poly[k, 0]), max(box[3], poly[k, 1])
            area2 += poly[k, 0] * poly[q, 1] - poly[q, 0] * poly[k, 1]
            longest = max(longest, math.hypot(poly[q, 0] - poly[k, 0], poly[q, 1] - poly[k, 1]))
        # Seen from above, a part thinner than two cells (a face seen edge-on) needs its slanted
        # edges rasterised; a wider one is covered by the cell centres of its inside.
        thin = abs(area2) < 4.0 * res * longest
        for k in range(n):
            q = (k + 1) % n
            ax, az, bx, bz = poly[k, 0], poly[k, 1], poly[q, 0], poly[q, 1]
            if ax == bx and az == bz:  # a vertical edge, seen end-on: its face's other edges cover it
                continue
            if ax == bx or az == bz:
                if ns == segs.shape[0]:
                    grown = np.empty((2 * segs.shape[0], 4))
                    grown[:ns] = segs[:ns]
                    segs = grown
                segs[ns, 0], segs[ns, 1] = min(ax, bx), min(az, bz)
                segs[ns, 2], segs[ns, 3] = max(ax, bx), max(az, bz)
                ns += 1
            elif thin:
                extra, ne = _mark_segment(edges, ox, oz, res, ax, az, bx, bz, box, extra, ne)
    return segs[:ns].copy(), extra[:ne].copy()


@njit(cache=True)
def _floor_cells(corners, up, lo, hi, floor, ox, oz, res):
    poly = np.empty((3, 2))
    for t in range(corners.shape[0]):
        if not up[t]:
            continue
        ok = True
        for k in range(3):
            y = corners[t, 3 * k + 1]
            if y < lo or y > hi:
                ok = False
            poly[k, 0], poly[k, 1] = corners[t, 3 * k], corners[t, 3 * k + 2]
        if ok:
            _mark_inside(floor, ox, oz, res, poly, 3, True)


def _merge_segments(segs: np.ndarray) -> np.ndarray:
    """Zero-width footprints merged where they lie on one line and overlap or touch."""
    out = []
    for axis in (0, 1):  # 0: constant x (along z), 1: constant z (along x)
        sel = segs[:, axis] == segs[:, axis + 2]
        if axis == 1:
            sel &= segs[:, 0] != segs[:, 2]
        s = segs[sel]
        if not len(s):
            continue
        line = s[:, axis]
        a, b = (s[:, 1], s[:, 3]) if axis == 0 else (s[:, 0], s[:, 2])
        order = np.lexsort((a, line))
        cur = None
        for k in order:
            if cur is not None and line[k] == cur[0] and a[k] <= cur[2]:
                cur[2] = max(cur[2], b[k])
                continue
            if cur is not None:
                out.append(cur)
            cur = [line[k], a[k], b[k], axis]
        out.append(cur)
    rects = [(c, lo, c, hi) if axis == 0 else (lo, c, hi, c) for c, lo, hi, axis in out]
    return np.array(rects, dtype=np.float64).reshape(-1, 4)


def _grid_rects(grid: np.ndarray, ox: float, oz: float, res: float, inset: float = 0.0) -> np.ndarray:
    """Occupied cells merged into rectangles (runs along z, joined across x where they match),
    each shrunk by ``inset`` cells on every side (0.5: the rectangle of the cell centres)."""
    rects, open_runs = [], {}
    for i in range(grid.shape[0] + 1):
        runs = set()
        if i < grid.shape[0]:
            row = np.concatenate([[False], grid[i], [False]])
            d = np.diff(row.astype(np.int8))
            runs = set(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))
        for run in list(open_runs):
            if run not in runs:
                rects.append((open_runs.pop(run), i, *run))
        for run in runs:
            open_runs.setdefault(run, i)
    out = [(ox + (i0 + inset) * res, oz + (j0 + inset) * res, ox + (i1 - inset) * res, oz + (j1 - inset) * res)
           for i0, i1, j0, j1 in rects]
    return np.array(out, dtype=np.float64).reshape(-1, 4)


def mesh_floor_plan(corners: np.ndarray, floor_y: float, agent_height: float = 0.88, max_climb: float = 0.2,
                    obstacle_resolution: float = OBSTACLE_RESOLUTION, name: str = "mesh") -> FloorPlan:
    """The floor plan of the floor at height ``floor_y`` of a mesh (``corners`` (T, 9) world
    coordinates of each triangle's corners, y up); see the module docstring."""
    corners = np.ascontiguousarray(corners, dtype=np.float64).reshape(-1, 9)
    if not (agent_height > max_climb >= 0):
        raise ValueError(f"need agent_height > max_climb >= 0, got {agent_height} and {max_climb}")
    n, length = _normals(corners)
    up = n[:, 1] >= math.cos(math.radians(MAX_SLOPE_DEG)) * np.maximum(length, 1e-30)
    p = corners.reshape(-1, 3, 3)
    on_floor = up & (np.abs(p[:, :, 1] - floor_y) <= max_climb).all(axis=1)
    if not on_floor.any():
        levels = ", ".join(f"{h:.2f} m" for h, _ in floor_levels(corners)[:5]) or "none"
        raise ValueError(f"{name}: no floor at height {floor_y:.2f} m (upward surfaces within {max_climb} m); "
                         f"the mesh's candidate floors: {levels}")
    xz = p[on_floor][:, :, [0, 2]].reshape(-1, 2)
    res = FLOOR_RESOLUTION
    x0, z0 = np.floor(xz.min(axis=0) / res) * res
    x1, z1 = np.ceil(xz.max(axis=0) / res) * res
    nx, nz = int(round((x1 - x0) / res)), int(round((z1 - z0) / res))
    floor = np.zeros((nx, nz), dtype=np.bool_)
    _floor_cells(corners, up, floor_y - max_climb, floor_y + max_climb, floor, float(x0), float(z0), res)
    ores = float(obstacle_resolution)
    shape = (int(math.ceil((x1 - x0) / ores)) + 1, int(math.ceil((z1 - z0) / ores)) + 1)
    inside, edges = np.zeros(shape, dtype=np.bool_), np.zeros(shape, dtype=np.bool_)
    segs, extra = _obstacles(corners, floor_y + max_climb, floor_y + agent_height, inside, edges, float(x0),
                             float(z0), ores, np.empty((1024, 4)), np.empty((1024, 4)))
    # Insides as the rectangles of their cell centres (never past the true outline of a convex part);
    # edge-on parts as whole cells (never short of the face).
    rects = np.concatenate([_merge_segments(segs), _grid_rects(inside, float(x0), float(z0), ores, 0.5),
                            _grid_rects(edges, float(x0), float(z0), ores), extra])
    floor_room = np.where(floor, 0, -1).astype(np.int32)
    return FloorPlan((float(x0), float(z0), float(x1), float(z1)), floor_room, np.array([x0, z0], dtype=np.float64),
                     res, np.ascontiguousarray(rects), float(floor_y))
