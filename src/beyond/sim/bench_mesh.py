"""`beyond bench sim --scene ...`: frames/s of the mesh rasteriser, one core.

``--scene FILE`` measures a mesh scene file (a ``.glb``; poses from its navigable area).
``--scene builtin`` measures the two scenes the issue names, made here: an exported apartment
(``beyond.sim.mesh_export``, val seed 1000000) with the box renderer on the same poses beside it,
and the same apartment tessellated to ~200 k triangles (every triangle cut into equal smaller
ones, as a scan's mesh is fine everywhere), textures and ids kept. Per resolution (640x480 and
128x128): the median frames/s over ``repeats`` runs of ``frames`` frames, RGB + depth + instance
ids, level and tilted (+-30 degrees) poses in turn; warm-up and numba compilation excluded.
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from beyond.sim.gltf import TriangleMesh

RESOLUTIONS = ((640, 480), (128, 128))
HFOV = 79.0
CAMERA_HEIGHT = 0.88


def tessellate(mesh: TriangleMesh, triangle_instance: np.ndarray, target: int) -> tuple[TriangleMesh, np.ndarray]:
    """Every triangle cut into n^2 equal ones (n from its longest edge and one edge length chosen
    so that the total is about ``target``), vertex attributes interpolated, winding kept."""
    p = mesh.positions.astype(np.float64)[mesh.triangles]
    longest = np.max(np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2), axis=1)
    lo, hi = 1e-4, float(longest.max()) + 1e-9
    for _ in range(50):  # bisect the edge length for ~target triangles
        mid = math.sqrt(lo * hi)
        count = int((np.maximum(np.ceil(longest / mid), 1) ** 2).sum())
        lo, hi = (mid, hi) if count > target else (lo, mid)
    n_of = np.maximum(np.ceil(longest / hi), 1).astype(np.int64)
    pos, uv, col, tris, mat, inst = [], [], [], [], [], []
    offset = 0
    for n in np.unique(n_of):
        sel = np.flatnonzero(n_of == n)
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        a, b = (i[keep] / n), (j[keep] / n)  # barycentric weights of corners 1 and 2
        index = -np.ones((n + 1, n + 1), dtype=np.int64)
        index[i[keep], j[keep]] = np.arange(keep.sum())
        local = []
        for ii in range(n):
            for jj in range(n - ii):
                local.append((index[ii, jj], index[ii + 1, jj], index[ii, jj + 1]))
                if ii + jj + 1 < n:
                    local.append((index[ii + 1, jj], index[ii + 1, jj + 1], index[ii, jj + 1]))
        local = np.array(local, dtype=np.int64)
        k = len(a)
        w = np.stack([1 - a - b, a, b], axis=1)  # (k, 3)

        def blend(values):  # values (len(sel), 3, d) at the corners -> (len(sel) * k, d)
            return np.einsum("kc,tcd->tkd", w, values).reshape(-1, values.shape[2])

        t = mesh.triangles[sel]
        pos.append(blend(mesh.positions.astype(np.float64)[t]))
        if mesh.texcoords is not None:
            uv.append(blend(mesh.texcoords.astype(np.float64)[t]))
        if mesh.colors is not None:
            col.append(blend(mesh.colors.astype(np.float64)[t]))
        tris.append((local[None, :, :] + (offset + k * np.arange(len(sel)))[:, None, None]).reshape(-1, 3))
        mat.append(np.repeat(mesh.triangle_material[sel], len(local)))
        inst.append(np.repeat(triangle_instance[sel], len(local)))
        offset += k * len(sel)
    out = TriangleMesh(np.concatenate(pos).astype(np.float32), np.concatenate(tris).astype(np.int32),
                       np.concatenate(uv).astype(np.float32) if uv else None,
                       np.concatenate(col).astype(np.float32) if col else None,
                       np.concatenate(mat).astype(np.int32), mesh.materials)
    return out, np.concatenate(inst).astype(np.int32)


def _poses(navgrid, count: int, seed: int = 0, floor_y: float = 0.0) -> list:
    rng = np.random.default_rng(seed)
    comp = navgrid.largest_component()
    out = []
    for k in range(count):
        x, z = navgrid.sample_navigable(rng, comp)
        out.append(((x, floor_y + CAMERA_HEIGHT, z), float(rng.uniform(-math.pi, math.pi)),
                    (0.0, 0.5236, -0.5236)[k % 3]))
    return out


def _rate(renderer, poses, frames: int, repeats: int) -> float:
    for pose in poses[:3]:
        renderer.render(*pose)
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        for k in range(frames):
            renderer.render(*poses[k % len(poses)])
        rates.append(frames / (time.perf_counter() - t))
    return float(statistics.median(rates))


def _measure(make_renderer, poses, frames: int, repeats: int) -> dict:
    return {f"{w}x{h}": round(_rate(make_renderer(w, h), poses, frames, repeats), 1) for w, h in RESOLUTIONS}


def bench_mesh_file(path: str | Path, frames: int = 100, repeats: int = 3) -> dict:
    """Frames/s of one mesh scene file."""
    from beyond.sim.assets import build_mesh_assets
    from beyond.sim.mesh_scene import MeshScene

    scene = MeshScene.load(path)
    assets = build_mesh_assets(scene)
    poses = _poses(assets.navgrid, 30, floor_y=scene.floor_y)
    return {"scene": str(path), "triangles": scene.render.num_triangles,
            "semantic_pass": scene.semantic is not None,
            "frames_per_s": _measure(lambda w, h: assets.renderer(w, h, HFOV), poses, frames, repeats)}


def bench_mesh_builtin(frames: int = 100, repeats: int = 3, seed: int = 1000000) -> dict:
    """Frames/s of the exported apartment (against the box renderer, same poses) and of its
    ~200 k-triangle tessellation."""
    from beyond.sim.apartment import generate_apartment
    from beyond.sim.assets import build_assets
    from beyond.sim.mesh_export import export_scene, scene_mesh
    from beyond.sim.rasterizer import MeshRenderer, RenderMesh

    scene = generate_apartment(seed, "val")
    box = build_assets(scene)
    poses = _poses(box.navgrid, 30)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        glb = export_scene(scene, tmp, "apt")
        exported = bench_mesh_file(glb, frames, repeats)
    exported["box_renderer_frames_per_s"] = _measure(lambda w, h: box.renderer(w, h, HFOV), poses, frames, repeats)
    exported["scene"] = f"exported val/apt_{seed}"
    out["exported_apartment"] = exported
    mesh, inst = scene_mesh(scene)
    dense, dense_inst = tessellate(mesh, inst, 200_000)
    rm = RenderMesh.build(dense, dense_inst)
    out["dense_200k"] = {"scene": f"val/apt_{seed} tessellated", "triangles": rm.num_triangles,
                         "frames_per_s": _measure(lambda w, h: MeshRenderer(rm, w, h, HFOV), poses, frames, repeats),
                         "culling_128x128": _culling(MeshRenderer(rm, 128, 128, HFOV), poses)}
    return out


def _culling(renderer, poses) -> dict:
    """What a frame draws, on average over ``poses``: clusters in view (in the frustum, their plane
    not facing away) and drawn (not hidden behind drawn tiles), their
    triangles, and those facing the camera (``MeshRenderer.stats``)."""
    renderer.stats[:] = 0
    for pose in poses:
        renderer.render(*pose)
    names = ("clusters_in_view", "clusters_drawn", "triangles_in_drawn_clusters", "triangles_facing")
    return {k: round(float(v) / len(poses), 1) for k, v in zip(names, renderer.stats)}
