"""Renderer benchmark: frames/s per resolution on realistic apartments, one process, one core.

``bench_render()`` renders generated apartments (``beyond.sim.apartment.generate_apartment``, or,
if that is unavailable, a dense ~150-box apartment-like scene built here) from random poses
inside rooms, away from furniture, with a level camera at agent eye height, and reports per
resolution the median frames/s over ``repeats`` runs of ``frames`` frames (all three outputs:
RGB, depth, instance; warm-up and numba compilation excluded), the same without RGB, and the
tilted-camera (pitch +-30 degrees) frames/s at 640x480. The kernels are serial (no
``parallel=True``), so the figures are single-core whatever NUMBA_NUM_THREADS is.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from beyond.sim.builder import SceneBuilder
from beyond.sim.renderer import Renderer
from beyond.sim.scene import CompiledScene, Material, Pattern, Scene

CAMERA_HEIGHT = 0.88
HFOV = 79.0


def _apartment_scenes(seed: int, count: int) -> list[Scene]:
    try:
        from beyond.sim.apartment import generate_apartment
    except ImportError:
        generate_apartment = None
    if generate_apartment is None:
        return [dense_apartment_scene(seed + i) for i in range(count)]
    return [generate_apartment(seed + i) for i in range(count)]


def dense_apartment_scene(seed: int = 0) -> Scene:
    """A 3 x 2 grid of furnished rooms (~150 boxes): walls with doorways and lintels, beds, tables
    with things on them, chairs, shelves, cabinets, pictures on the walls, hanging lamps."""
    rng = np.random.default_rng(seed)
    room_w, room_d, cols, rows, height = 4.0, 3.5, 3, 2, 2.6
    w, d = cols * room_w, rows * room_d
    b = SceneBuilder(f"dense{seed}", seed, (-0.1, -0.1, w + 0.1, d + 0.1), height)

    def mat(pattern=None):
        c1 = tuple(int(v) for v in rng.integers(30, 230, 3))
        c2 = tuple(int(min(255, v * 0.8 + 20)) for v in c1)
        return Material(c1, c2, int(rng.integers(0, 5)) if pattern is None else pattern, float(rng.uniform(0.15, 0.8)))

    wall_mat = mat(Pattern.STRIPES)
    rooms = []
    for i in range(cols):
        for j in range(rows):
            rooms.append(b.add_room("room", (i * room_w, j * room_d, (i + 1) * room_w, (j + 1) * room_d), mat()))
    for x0, z0, x1, z1 in ((0, 0, w, 0), (0, d, w, d), (0, 0, 0, d), (w, 0, w, d)):
        b.add_wall(x0, z0, x1, z1, wall_mat)
    h = 0.05
    door = 1.0
    for i in range(1, cols):  # interior walls along z with a doorway per room, lintel above it
        x = i * room_w
        for j in range(rows):
            z0, z1 = j * room_d, (j + 1) * room_d
            zc = z0 + room_d / 2
            b.add_wall(x, z0, x, zc - door / 2 - h, wall_mat)
            b.add_wall(x, zc + door / 2 + h, x, z1, wall_mat)
            b.add_box_object("door_lintel", "lintel", -1, (x - h, 2.05, zc - door / 2 - h), (x + h, height, zc + door / 2 + h))
    for j in range(1, rows):  # interior walls along x
        z = j * room_d
        for i in range(cols):
            x0, x1 = i * room_w, (i + 1) * room_w
            xc = x0 + room_w / 2
            b.add_wall(x0, z, xc - door / 2 - h, z, wall_mat)
            b.add_wall(xc + door / 2 + h, z, x1, z, wall_mat)
            b.add_box_object("door_lintel", "lintel", -1, (xc - door / 2 - h, 2.05, z - h), (xc + door / 2 + h, height, z + h))
    for room in rooms:
        x0, z0, x1, z1 = room.rect
        rid = room.room_id

        def box(cat, lo, hi, m=None, rid=rid):
            b.add_box_object(cat, cat, rid, lo, hi, m or mat())

        # bed or sofa against the back wall, with a cushion / pillow on top
        bx = x0 + rng.uniform(0.3, 1.0)
        box("bed", (bx, 0.0, z0 + 0.1), (bx + 1.6, 0.55, z0 + 2.0))
        box("cushion", (bx + 0.2, 0.55, z0 + 0.2), (bx + 0.7, 0.7, z0 + 0.6))
        box("cushion", (bx + 0.9, 0.55, z0 + 0.2), (bx + 1.4, 0.7, z0 + 0.6))
        # table with things on it and chairs around it
        tx, tz = x0 + rng.uniform(2.2, 2.6), z0 + rng.uniform(2.2, 2.5)
        box("table", (tx, 0.72, tz), (tx + 1.0, 0.76, tz + 0.6))
        for lx, lz in ((tx, tz), (tx + 0.95, tz), (tx, tz + 0.55), (tx + 0.95, tz + 0.55)):
            box("table", (lx, 0.0, lz), (lx + 0.05, 0.72, lz + 0.05))
        for k in range(3):
            ox = tx + 0.1 + 0.3 * k
            box("clutter", (ox, 0.76, tz + 0.2), (ox + 0.12, 0.76 + rng.uniform(0.03, 0.3), tz + 0.35))
        for cz in (tz - 0.45, tz + 0.65):
            box("chair", (tx + 0.3, 0.0, cz), (tx + 0.7, 0.45, cz + 0.4))
            box("chair", (tx + 0.3, 0.45, cz + (0.35 if cz < tz else 0.0)), (tx + 0.7, 0.95, cz + (0.4 if cz < tz else 0.05)))
        # tall cabinet in a corner, shelf and pictures on the walls, a hanging lamp
        box("cabinet", (x1 - 0.65, 0.0, z1 - 0.55), (x1 - 0.1, 2.0, z1 - 0.1))
        box("cabinet", (x1 - 0.55, 0.0, z0 + 0.1), (x1 - 0.1, 0.9, z0 + 1.2))
        box("plant", (x1 - 0.45, 0.9, z0 + 0.3), (x1 - 0.2, 1.3, z0 + 0.55))
        box("clutter", (x0 + 0.05, 1.5, z1 - 1.8), (x0 + 0.3, 1.54, z1 - 0.6))  # shelf
        box("picture", (x0 + 0.05, rng.uniform(1.2, 1.4), z0 + 2.4), (x0 + 0.08, 1.8, z0 + 3.0))
        box("picture", (bx + 0.3, 1.2, z0 + 0.05), (bx + 1.2, 1.8, z0 + 0.08))
        lx, lz = (x0 + x1) / 2, (z0 + z1) / 2
        box("lamp", (lx - 0.15, 2.2, lz - 0.15), (lx + 0.15, 2.4, lz + 0.15))
        box("lamp", (lx - 0.02, 2.4, lz - 0.02), (lx + 0.02, height, lz + 0.02))
    return b.build()


def random_poses(scene: CompiledScene, n: int, rng: np.random.Generator, clearance: float = 0.25) -> list:
    """``n`` level camera poses ((x, y, z), yaw) inside rooms, camera at CAMERA_HEIGHT, at least
    ``clearance`` from every box below 1.5 m (a navigable-ish agent position). In scenes too
    cluttered for that the clearance shrinks, down to "not inside a box"."""
    rooms = list(scene.scene.rooms)
    if not rooms:
        raise ValueError("the scene has no rooms to put the camera in")
    low = scene.box_min[:, 1] < 1.5
    bmin, bmax = scene.box_min[low], scene.box_max[low]
    inside = (scene.box_min[:, 1] <= CAMERA_HEIGHT) & (CAMERA_HEIGHT <= scene.box_max[:, 1])
    imin, imax = scene.box_min[inside], scene.box_max[inside]
    out = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries % (2000 * n) == 0:
            if clearance <= 0.0:
                raise RuntimeError("could not find free camera poses in the scene")
            clearance = clearance / 2 if clearance > 0.02 else 0.0
        x0, z0, x1, z1 = rooms[int(rng.integers(len(rooms)))].rect
        x, z = rng.uniform(x0 + 0.05, x1 - 0.05), rng.uniform(z0 + 0.05, z1 - 0.05)
        if clearance > 0.0:
            near = ((bmin[:, 0] - clearance < x) & (x < bmax[:, 0] + clearance)
                    & (bmin[:, 2] - clearance < z) & (z < bmax[:, 2] + clearance))
        else:
            near = (imin[:, 0] <= x) & (x <= imax[:, 0]) & (imin[:, 2] <= z) & (z <= imax[:, 2])
        if near.any():
            continue
        out.append(((float(x), CAMERA_HEIGHT, float(z)), float(rng.uniform(-math.pi, math.pi))))
    return out


def _fps(renderers_poses, frames: int, repeats: int, pitch: float = 0.0, rgb: bool = True) -> list[float]:
    """Frames/s of each of ``repeats`` runs of ``frames`` frames cycling through the poses."""
    jobs = [(r, p) for r, poses in renderers_poses for p in poses]
    rates = []
    k = 0
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(frames):
            r, (pos, yaw) = jobs[k % len(jobs)]
            k += 1
            r.render(pos, yaw, pitch if k % 2 else -pitch, rgb=rgb)
        rates.append(frames / (time.perf_counter() - t))
    return rates


def bench_render(resolutions=((640, 480), (256, 256), (128, 128)), frames: int = 300, repeats: int = 5,
                 seed: int = 0, scene: Scene | CompiledScene | None = None, num_scenes: int = 3,
                 hfov: float = HFOV, tilted_frames: int | None = None) -> dict:
    """Median frames/s per resolution (RGB + depth + instance, level camera), plus without RGB and
    tilted at 640x480. ``scene``: render only this scene; default: ``num_scenes`` generated
    apartments from ``seed`` on."""
    import numba

    if scene is None:
        scenes = [s.compile() for s in _apartment_scenes(seed, num_scenes)]
        source = "generate_apartment" if _has_generator() else "dense_apartment_scene"
    else:
        scenes = [scene.compile() if isinstance(scene, Scene) else scene]
        source = "given"
    rng = np.random.default_rng(seed)
    poses = [random_poses(cs, 64, rng) for cs in scenes]
    result = {
        "scenes": [cs.scene.scene_id for cs in scenes],
        "scene_source": source,
        "num_boxes": [int(cs.box_min.shape[0]) for cs in scenes],
        "numba_threads": int(numba.get_num_threads()),
        "parallel": False,
        "hfov_deg": hfov,
        "frames": frames,
        "repeats": repeats,
        "camera": f"level, y = {CAMERA_HEIGHT:.2f} m, random yaw, inside rooms",
        "resolutions": {},
    }
    for w, h in list(resolutions) + ([] if (640, 480) in [tuple(r) for r in resolutions] else [(640, 480)]):
        rp = [(Renderer(cs, w, h, hfov), p) for cs, p in zip(scenes, poses)]
        for r, p in rp:  # warm-up: compilation, caches, buffer pool
            for pos, yaw in p[:4]:
                r.render(pos, yaw)
                r.render(pos, yaw, rgb=False)
                r.render(pos, yaw, math.radians(30.0))
        entry = {}
        if (w, h) in [tuple(r) for r in resolutions]:
            rates = _fps(rp, frames, repeats)
            entry.update(fps=statistics.median(rates), fps_min=min(rates), fps_max=max(rates),
                         ms_per_frame=1e3 / statistics.median(rates))
            entry["depth_instance_fps"] = statistics.median(_fps(rp, frames, repeats, rgb=False))
        if (w, h) == (640, 480):
            nt = tilted_frames if tilted_frames is not None else max(10, frames // 10)
            entry["tilted_fps"] = statistics.median(_fps(rp, nt, max(1, min(repeats, 3)), pitch=math.radians(30.0)))
            result["tilted_640x480_fps"] = entry["tilted_fps"]
        result["resolutions"][f"{w}x{h}"] = entry
    return result


def _has_generator() -> bool:
    try:
        from beyond.sim.apartment import generate_apartment  # noqa: F401
    except ImportError:
        return False
    return True


if __name__ == "__main__":
    import json

    print(json.dumps(bench_render(), indent=2))
