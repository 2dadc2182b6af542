"""ObjectNav goals: every instance of a category, with its view points.

A view point is a navigable position within ``VIEW_RADIUS`` (horizontal distance to the object's
footprint) from which the object can be seen: a clear line of sight from the camera height to at
least one of the object's sample points. View points lie on a 0.1 m lattice (every other cell of
the navigable grid), so that anywhere in the view region is within 0.071 m of one of them.
"""

from __future__ import annotations

import math

import numpy as np

from beyond.sim.dataset import ObjectGoal, ViewPoint
from beyond.sim.geometry import yaw_to_quaternion

VIEW_RADIUS = 1.0
LATTICE_STEP = 2  # navigable-grid cells between view points (0.1 m at 0.05 m cells)


def object_sample_points(obj) -> np.ndarray:
    """Points inside each of the object's boxes (centre and 8 points towards the corners)."""
    pts = []
    for b in obj.boxes:
        lo, hi = np.array(b.min), np.array(b.max)
        c = (lo + hi) / 2
        pts.append(c)
        for sx in (-1, 1):
            for sy in (-1, 1):
                for sz in (-1, 1):
                    pts.append(c + 0.35 * (hi - lo) * np.array([sx, sy, sz]))
    return np.array(pts)


def _footprint_distance(obj, xs: np.ndarray, zs: np.ndarray) -> np.ndarray:
    d = np.full(xs.shape, np.inf)
    for b in obj.boxes:
        dx = np.maximum(np.maximum(b.min[0] - xs, xs - b.max[0]), 0.0)
        dz = np.maximum(np.maximum(b.min[2] - zs, zs - b.max[2]), 0.0)
        d = np.minimum(d, np.hypot(dx, dz))
    return d


def object_view_points(assets, obj, sensor_height: float = 0.88, radius: float = VIEW_RADIUS) -> list[ViewPoint]:
    """View points of one object (possibly none, e.g. for an object walled in by furniture)."""
    grid = assets.navgrid
    x0, z0, x1, z1 = obj.footprint()
    res = grid.resolution
    ox, oz = grid.origin
    i0 = max(0, int(math.floor((x0 - radius - ox) / res)))
    i1 = min(grid.navigable.shape[0], int(math.ceil((x1 + radius - ox) / res)) + 1)
    j0 = max(0, int(math.floor((z0 - radius - oz) / res)))
    j1 = min(grid.navigable.shape[1], int(math.ceil((z1 + radius - oz) / res)) + 1)
    ii, jj = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), indexing="ij")
    keep = (ii % LATTICE_STEP == 0) & (jj % LATTICE_STEP == 0)
    ii, jj = ii[keep], jj[keep]
    nav = grid.navigable[ii, jj]
    ii, jj = ii[nav], jj[nav]
    xs, zs = ox + (ii + 0.5) * res, oz + (jj + 0.5) * res
    near = _footprint_distance(obj, xs, zs) <= radius
    xs, zs = xs[near], zs[near]
    if len(xs) == 0:
        return []
    samples = object_sample_points(obj)
    floor_y = grid.plan.floor_y
    origins = np.repeat(np.stack([xs, np.full_like(xs, floor_y + sensor_height), zs], 1), len(samples), axis=0)
    targets = np.tile(samples, (len(xs), 1))
    t, inst = assets.cast_rays(origins, targets - origins, 1.0 + 1e-6)
    seen = (inst == obj.instance_id).reshape(len(xs), len(samples))
    frac = seen.mean(axis=1)
    cx, cz = (x0 + x1) / 2, (z0 + z1) / 2
    out = []
    for x, z, f in zip(xs, zs, frac):
        if f > 0:
            yaw = math.atan2(-(cx - x), -(cz - z))
            out.append(ViewPoint((round(float(x), 4), round(float(floor_y), 4), round(float(z), 4)),
                                 tuple(yaw_to_quaternion(yaw)), round(float(f), 4)))
    return out


def category_goals(assets, category: str, sensor_height: float = 0.88) -> tuple[ObjectGoal, ...]:
    """Goals of every instance of ``category`` that has at least one view point."""
    scene = assets.scene
    rooms = {r.room_id: r for r in scene.rooms}
    goals = []
    for obj in scene.objects_of(category):
        vps = object_view_points(assets, obj, sensor_height)
        if not vps:
            continue
        lo = np.min([b.min for b in obj.boxes], axis=0)
        hi = np.max([b.max for b in obj.boxes], axis=0)
        room = rooms.get(obj.room_id)
        goals.append(ObjectGoal(
            object_id=obj.instance_id, object_name=f"{obj.name}_{obj.instance_id}", object_category=category,
            position=tuple(round(float(v), 4) for v in (lo + hi) / 2),
            radius=round(float(np.hypot(hi[0] - lo[0], hi[2] - lo[2]) / 2), 4),
            room_id=obj.room_id, room_name=room.room_type if room else "", view_points=tuple(vps),
        ))
    return tuple(goals)


def view_point_array(goals) -> np.ndarray:
    """(K, 2) x, z of every view point of ``goals``."""
    pts = [(v.position[0], v.position[2]) for g in goals for v in g.view_points]
    return np.array(pts, dtype=np.float64).reshape(-1, 2)
