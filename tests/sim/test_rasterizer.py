"""The mesh rasteriser: analytic depths, watertight edges, culling, clipping, textures, and agreement
with the box renderer on an exported apartment (also rotated by an odd angle)."""

import math

import numpy as np
import pytest

from beyond.sim.apartment import generate_apartment
from beyond.sim.assets import build_assets
from beyond.sim.gltf import CLAMP_TO_EDGE, MIRRORED_REPEAT, MeshMaterial, TriangleMesh
from beyond.sim.mesh_export import scene_mesh
from beyond.sim.rasterizer import MeshRenderer, RenderMesh, cast_mesh_rays
from beyond.sim.renderer import Renderer


def _mesh(points, triangles, material=MeshMaterial(double_sided=True), uv=None, instance=1):
    m = TriangleMesh(np.asarray(points, np.float32), np.asarray(triangles, np.int32),
                     None if uv is None else np.asarray(uv, np.float32), None,
                     np.zeros(len(triangles), np.int32), (material,))
    return RenderMesh.build(m, np.full(len(triangles), instance, np.int32))


def _rays(width, height, hfov):
    f = (width / 2) / math.tan(math.radians(hfov) / 2)
    xc = (np.arange(width) + 0.5 - width / 2) / f
    yc = (height / 2 - np.arange(height) - 0.5) / f
    return xc, yc


def test_planes_have_their_analytic_z_depth():
    # camera at the origin looking along -z; the plane z = -2 - y (tilted towards the floor)
    m = _mesh([[-9, -1, -1], [9, -1, -1], [9, 1, -3], [-9, 1, -3]], [[0, 1, 2], [0, 2, 3]])
    out = MeshRenderer(m, 40, 30, 90.0).render((0, 0, 0), 0.0)
    xc, yc = _rays(40, 30, 90.0)
    want = np.broadcast_to((2 / (1 - yc))[:, None], (30, 40))  # on the ray, y = yc t and z = -t: -t = -2 - yc t
    hit = np.isfinite(out.depth)
    assert hit.sum() > 500
    assert np.allclose(out.depth[hit], want[hit], rtol=1e-5)
    assert np.all(out.instance[hit] == 1) and np.all(out.instance[~hit] == 0)


def test_a_fan_of_triangles_covers_every_pixel_exactly_once():
    # a disc cut into 37 thin triangles, against the same disc drawn behind it as one polygon's
    # worth of triangles with another id: no pixel of the back disc shows through the front one
    k = 37
    ang = np.linspace(0, 2 * np.pi, k + 1)[:-1]
    ring = np.stack([np.cos(ang), np.sin(ang), np.full(k, -2.0)], 1)
    front = np.concatenate([[[0, 0, -2.0]], ring])
    tris = [[0, 1 + i, 1 + (i + 1) % k] for i in range(k)]
    back = front.copy()
    back[:, 2] = -3.0
    back[:, :2] *= 2.0
    pts = np.concatenate([front, back])
    all_tris = tris + [[a + k + 1, b + k + 1, c + k + 1] for a, b, c in tris]
    m = TriangleMesh(pts.astype(np.float32), np.array(all_tris, np.int32), None, None,
                     np.zeros(2 * k, np.int32), (MeshMaterial(double_sided=True),))
    rm = RenderMesh.build(m, np.array([1] * k + [2] * k, np.int32))
    out = MeshRenderer(rm, 200, 200, 90.0).render((0, 0, 0), 0.0)
    xc, yc = _rays(200, 200, 90.0)
    r = np.hypot(xc[None, :] * 2, yc[:, None] * 2)  # radius of the ray at z = -2
    inner = r < np.cos(np.pi / k) * 0.999  # inside the 37-gon for sure
    assert np.all(out.instance[inner] == 1) and np.allclose(out.depth[inner], 2.0)


def test_back_faces_are_culled_unless_double_sided_and_the_near_plane_clips():
    # a closed cube seen from inside shows nothing of itself (as a box in the box renderer)
    lo, hi = np.array([-1.0, -1, -1]), np.array([1.0, 1, 1])
    from beyond.sim.mesh_export import _box_faces, _MeshBuilder
    from beyond.sim.scene import Material

    b = _MeshBuilder()
    _box_faces(b, lo, hi, b.material_of(Material((90, 90, 90), (90, 90, 90))), 0.5, 7)
    cube, inst = b.mesh()
    rm = RenderMesh.build(cube, inst)
    r = MeshRenderer(rm, 32, 24, 79.0)
    assert np.all(r.render((0, 0, 0), 0.3).instance == 0)
    seen = r.render((0, 0, 3.0), 0.0)  # from outside, in front of the +z face
    centre = seen.depth[10:14, 14:18]
    assert np.all(seen.instance[10:14, 14:18] == 7) and np.allclose(centre, 2.0, atol=1e-5)
    # a floor running from behind the camera to far ahead: clipped, with exact depths
    floor = _mesh([[-5, -1, 5], [5, -1, 5], [5, -1, -5], [-5, -1, -5]], [[0, 1, 2], [0, 2, 3]],
                  material=MeshMaterial(double_sided=False))
    out = MeshRenderer(floor, 16, 16, 90.0).render((0, 0, 0), 0.0)
    _, yc = _rays(16, 16, 90.0)
    rows = (yc < 0) & (-1 / np.minimum(yc, -1e-9) <= 5.0)
    assert np.allclose(out.depth[rows], (-1 / yc[rows])[:, None])
    assert np.all(np.isinf(out.depth[yc > 0]))


def test_textures_are_sampled_nearest_with_the_wrap_modes():
    tex = np.zeros((2, 2, 3), np.uint8)
    tex[0, 0], tex[0, 1], tex[1, 0], tex[1, 1] = (255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 255)
    quad = [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1]]
    # s runs with x, t with -y (image rows go down); the quad spans s, t in [-1, 1]
    uv = [[-1, 1], [1, 1], [1, -1], [-1, -1]]
    for wrap, corner in ((0, (255, 0, 0)), (CLAMP_TO_EDGE, (255, 0, 0)), (MIRRORED_REPEAT, (255, 255, 255))):
        mat = MeshMaterial(texture=tex, double_sided=True, wrap_s=wrap or 10497, wrap_t=wrap or 10497)
        out = MeshRenderer(_mesh(quad, [[0, 1, 2], [0, 2, 3]], mat, uv), 8, 8, 90.0).render((0, 0, 0), 0.0)
        # the top-left pixel sees s, t near -1 + 1/8: repeat -> texel (0, 0) region of the tile; clamp -> texel 0;
        # mirror -> the mirrored tile, texel (1, 1)
        assert tuple(out.rgb[0, 0]) == corner, wrap
        assert tuple(out.rgb[7, 7]) == (255, 255, 255)


def test_vertex_colours_are_interpolated_on_the_plane():
    """A quad at z = -1 whose vertex colour runs from black (x = -1) to white (x = 1), times a
    base colour: each pixel's red is the base's times (x + 1) / 2 at the point it sees; a quad of
    white vertices gives the base colour itself."""
    quad = [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1]]
    colours = np.array([[0, 0, 0, 1], [1, 1, 1, 1], [1, 1, 1, 1], [0, 0, 0, 1]], np.float32)
    mat = MeshMaterial(base_color=(0.8, 0.4, 1.0, 1.0), double_sided=True)
    mesh = TriangleMesh(np.asarray(quad, np.float32), np.array([[0, 1, 2], [0, 2, 3]], np.int32), None, colours,
                        np.zeros(2, np.int32), (mat,))
    rm = RenderMesh.build(mesh, np.ones(2, np.int32))
    out = MeshRenderer(rm, 16, 16, 90.0).render((0, 0, 0), 0.0)
    xc, _ = _rays(16, 16, 90.0)  # the plane at distance 1: the point seen has x = xc
    want_r = np.rint(0.8 * 255 * (xc + 1) / 2)
    assert np.abs(out.rgb[8, :, 0].astype(int) - want_r).max() <= 1
    assert np.abs(out.rgb[8, :, 1].astype(int) - np.rint(0.4 * 255 * (xc + 1) / 2)).max() <= 1
    white = TriangleMesh(mesh.positions, mesh.triangles, None, np.ones((4, 4), np.float32), mesh.triangle_material,
                         (mat,))
    rw = RenderMesh.build(white, np.ones(2, np.int32))
    plain = MeshRenderer(rw, 16, 16, 90.0).render((0, 0, 0), 0.0)
    assert (plain.rgb.reshape(-1, 3) == (204, 102, 255)).all()


def _poses(assets, n, seed=0):
    rng = np.random.default_rng(seed)
    g = assets.navgrid
    out = []
    for k in range(n):
        x, z = g.sample_navigable(rng, g.largest_component())
        out.append(((x, 0.88, z), float(rng.uniform(-math.pi, math.pi)), (0.0, 0.5236, -0.5236)[k % 3]))
    return out


@pytest.fixture(scope="module")
def apartment():
    scene = generate_apartment(1000011, "val")
    mesh, inst = scene_mesh(scene)
    return scene, build_assets(scene), mesh, inst


def test_an_exported_apartment_renders_as_the_box_renderer_does(apartment):
    scene, assets, mesh, inst = apartment
    mr, br = MeshRenderer(RenderMesh.build(mesh, inst), 160, 120, 79.0), Renderer(scene, 160, 120, 79.0)
    depth_ok = ids_ok = total = 0
    for pos, yaw, pitch in _poses(assets, 24):
        a, b = mr.render(pos, yaw, pitch), br.render(pos, yaw, pitch)
        depth_ok += int(np.count_nonzero(np.abs(a.depth - b.depth) <= 1e-3))
        ids_ok += int(np.count_nonzero(a.instance == b.instance))
        total += a.depth.size
        # colours: the same textures, without the box renderer's distance falloff
        assert np.abs(a.rgb.astype(int) - b.rgb.astype(int)).mean() < 25
    assert depth_ok / total >= 0.999 and ids_ok / total >= 0.999


def test_ray_casts_agree_with_the_box_scene(apartment):
    scene, assets, mesh, inst = apartment
    rm = RenderMesh.build(mesh, inst)
    rng = np.random.default_rng(2)
    origins = np.array([[p[0][0], 0.88, p[0][2]] for p in _poses(assets, 200, 3)])
    dirs = rng.normal(size=(200, 3))
    t_mesh, i_mesh = cast_mesh_rays(rm, origins, dirs)
    t_box, i_box = assets.cast_rays(origins, dirs)
    assert np.mean(np.isclose(t_mesh, t_box, rtol=1e-6, atol=1e-6)) >= 0.99
    assert np.mean(i_mesh == i_box) >= 0.99
    # with max_t short of the hit, nothing
    t, i = cast_mesh_rays(rm, origins, dirs, t_box * 0.5)
    assert np.all(np.isinf(t)) and np.all(i == 0)


def test_a_rotated_apartment_renders_the_same_views(apartment):
    scene, assets, mesh, inst = apartment
    theta = 0.7137  # radians, about +y: not a multiple of anything the apartment is aligned to
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])  # yaw theta (counter-clockwise seen from above)
    turned = TriangleMesh((mesh.positions.astype(np.float64) @ rot.T).astype(np.float32), mesh.triangles,
                          mesh.texcoords, mesh.colors, mesh.triangle_material, mesh.materials)
    a_r = MeshRenderer(RenderMesh.build(mesh, inst), 96, 72, 79.0)
    b_r = MeshRenderer(RenderMesh.build(turned, inst), 96, 72, 79.0)
    ok = total = 0
    for pos, yaw, pitch in _poses(assets, 12, 5):
        p = rot @ np.array(pos)
        a, b = a_r.render(pos, yaw, pitch), b_r.render(p, yaw + theta, pitch)
        ok += int(np.count_nonzero((np.abs(a.depth - b.depth) <= 1e-3) & (a.instance == b.instance)))
        total += a.depth.size
    assert ok / total >= 0.995  # float32 vertices moved by the rotation: edges shift by ~1e-7 m


def test_tessellation_keeps_surface_winding_and_ids_and_the_bench_measures_a_file(apartment, tmp_path):
    from beyond.sim.bench_mesh import bench_mesh_file, tessellate
    from beyond.sim.mesh_export import export_scene

    scene, assets, mesh, inst = apartment
    fine, fine_inst = tessellate(mesh, inst, 20_000)
    assert 15_000 <= fine.num_triangles <= 25_000

    def areas_normals(m):
        p = m.positions.astype(np.float64)[m.triangles]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        return 0.5 * np.linalg.norm(n, axis=1), n

    a0, n0 = areas_normals(mesh)
    a1, n1 = areas_normals(fine)
    assert a1.sum() == pytest.approx(a0.sum(), rel=1e-4)
    for i in np.unique(inst)[:20]:  # each instance keeps its area, facing the same way
        assert a1[fine_inst == i].sum() == pytest.approx(a0[inst == i].sum(), rel=1e-4)
    a, b = MeshRenderer(RenderMesh.build(mesh, inst), 64, 48, 79.0), MeshRenderer(RenderMesh.build(fine, fine_inst), 64, 48, 79.0)
    pos, yaw, pitch = _poses(assets, 1, 9)[0]
    fa, fb = a.render(pos, yaw, pitch), b.render(pos, yaw, pitch)
    assert np.mean(np.abs(fa.depth - fb.depth) <= 1e-3) >= 0.99 and np.mean(fa.instance == fb.instance) >= 0.99
    result = bench_mesh_file(export_scene(scene, tmp_path, "apt"), frames=3, repeats=1)
    assert result["triangles"] == mesh.num_triangles and set(result["frames_per_s"]) == {"640x480", "128x128"}
    assert all(v > 0 for v in result["frames_per_s"].values())


def test_culling_groups_of_a_fine_mesh_change_no_pixel(apartment):
    """A 20 k-triangle tessellation (hundreds of clusters, tens of culling groups) renders the
    views of the untessellated mesh (a handful of clusters), while most groups are culled whole."""
    from beyond.sim.bench_mesh import tessellate
    from beyond.sim.rasterizer import GROUP_SIZE

    scene, assets, mesh, inst = apartment
    fine, fine_inst = tessellate(mesh, inst, 20_000)
    coarse_mesh, fine_mesh = RenderMesh.build(mesh, inst), RenderMesh.build(fine, fine_inst)
    assert fine_mesh.group_box.shape == (-(-fine_mesh.cluster_box.shape[0] // GROUP_SIZE), 6)
    for g, box in enumerate(fine_mesh.group_box):  # each group's box holds its clusters' boxes
        part = fine_mesh.cluster_box[g * GROUP_SIZE:(g + 1) * GROUP_SIZE]
        assert (box[:3] <= part[:, :3]).all() and (box[3:] >= part[:, 3:]).all()
    coarse, dense = MeshRenderer(coarse_mesh, 80, 60, 79.0), MeshRenderer(fine_mesh, 80, 60, 79.0)
    poses = _poses(assets, 12, 3)
    depth_ok = ids_ok = total = 0
    for pos, yaw, pitch in poses:
        a, b = coarse.render(pos, yaw, pitch), dense.render(pos, yaw, pitch)
        depth_ok += int(np.count_nonzero(np.abs(a.depth - b.depth) <= 1e-3))
        ids_ok += int(np.count_nonzero(a.instance == b.instance))
        total += a.depth.size
    assert depth_ok / total >= 0.999 and ids_ok / total >= 0.99
    in_view = dense.stats[0] / len(poses)
    assert 0 < in_view < 0.6 * fine_mesh.cluster_box.shape[0]  # the frustum keeps well under all of them
