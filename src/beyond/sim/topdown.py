"""Ground-truth top-down rasters of a scene (for pictures, tests and ground-truth tools)."""

from __future__ import annotations

import numpy as np

from beyond.sim.categories import NUM_CATEGORIES
from beyond.sim.scene import Scene


def category_colours() -> np.ndarray:
    """A fixed, distinct RGB colour per goal task id (NUM_CATEGORIES x 3, uint8)."""
    golden = 0.618033988749895
    out = np.zeros((NUM_CATEGORIES, 3), dtype=np.uint8)
    for k in range(NUM_CATEGORIES):
        h = (k * golden) % 1.0
        i = int(h * 6)
        f = h * 6 - i
        v, s = 0.95, 0.75
        p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
        rgb = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i % 6]
        out[k] = [int(c * 255) for c in rgb]
    return out


def footprint_raster(scene: Scene, resolution: float = 0.05, min_height: float = 0.05,
                     max_height: float | None = None):
    """Per-cell labels seen from above: -2 outside rooms, -1 free floor, 21 obstacle without a goal
    category, else the task id of the topmost goal object covering the cell. A mesh scene's floor
    and obstacles come from its floor plan, its goal objects' boxes are their bounding boxes.

    Cell (i, j) covers x in [x0 + i*res, ...), z in [z0 + j*res, ...) from ``scene.bounds``; a box
    counts if it overlaps the height band [min_height, max_height] and its footprint covers the
    cell centre. Returns (labels (nx, nz) int16, origin (x0, z0)).
    """
    x0, z0, x1, z1 = scene.bounds
    nx, nz = int(round((x1 - x0) / resolution)), int(round((z1 - z0) / resolution))
    xs = x0 + (np.arange(nx) + 0.5) * resolution
    zs = z0 + (np.arange(nz) + 0.5) * resolution
    labels = np.full((nx, nz), -2, dtype=np.int16)
    for r in scene.rooms:
        rx0, rz0, rx1, rz1 = r.rect
        labels[np.ix_((xs >= rx0) & (xs < rx1), (zs >= rz0) & (zs < rz1))] = -1
    plan = getattr(scene, "plan", None)  # a mesh scene: its floor and obstacles from its floor plan
    if plan is not None:
        fi = np.floor((xs - plan.floor_origin[0]) / plan.floor_resolution).astype(np.int64)
        fj = np.floor((zs - plan.floor_origin[1]) / plan.floor_resolution).astype(np.int64)
        ok_i, ok_j = (fi >= 0) & (fi < plan.floor_room.shape[0]), (fj >= 0) & (fj < plan.floor_room.shape[1])
        floor = np.zeros((nx, nz), dtype=bool)
        floor[np.ix_(ok_i, ok_j)] = plan.floor_room[np.ix_(fi[ok_i], fj[ok_j])] >= 0
        labels[floor] = -1
        half = 0.5 * resolution  # zero-width footprints (wall faces) mark the cells they cross
        for rx0, rz0, rx1, rz1 in plan.rects:
            labels[np.ix_((xs + half >= rx0) & (xs - half < rx1), (zs + half >= rz0) & (zs - half < rz1))] = NUM_CATEGORIES
    top = np.full((nx, nz), -np.inf)
    max_h = getattr(scene, "wall_height", np.inf) if max_height is None else max_height
    for o in scene.objects:
        value = o.task_id if o.task_id >= 0 else NUM_CATEGORIES
        for b in o.boxes:
            if b.max[1] <= min_height or b.min[1] >= max_h:
                continue
            mi = (xs >= b.min[0]) & (xs < b.max[0])
            mj = (zs >= b.min[2]) & (zs < b.max[2])
            region = np.ix_(mi, mj)
            higher = top[region] < b.max[1]
            # Goal objects win over the non-goal things they sit on or hang in front of.
            sub = labels[region]
            if value < NUM_CATEGORIES:
                sub[higher | (sub == NUM_CATEGORIES) | (sub < 0)] = value
            else:
                sub[(sub < 0) | (higher & (sub == NUM_CATEGORIES))] = value
            labels[region] = sub
            top[region] = np.maximum(top[region], b.max[1])
    return labels, np.array([x0, z0])


def topdown_image(scene: Scene, resolution: float = 0.05) -> np.ndarray:
    """An RGB picture of the floor plan (rows = z, columns = x), goal objects in category colours."""
    labels, _ = footprint_raster(scene, resolution)
    colours = category_colours()
    img = np.zeros(labels.shape + (3,), dtype=np.uint8)
    img[labels == -1] = (235, 235, 235)
    img[labels == NUM_CATEGORIES] = (90, 90, 90)
    for k in range(NUM_CATEGORIES):
        img[labels == k] = colours[k]
    return np.ascontiguousarray(img.transpose(1, 0, 2))
