"""Renderer tests: against an independent brute-force numpy ray caster, analytic cases, conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beyond.sim.apartment import generate_apartment
from beyond.sim.builder import SceneBuilder, single_room_scene, wall_with_gap_scene
from beyond.sim.renderer import Renderer, RenderOutput, acceleration_grid, cast_rays
from beyond.sim.scene import Material, Pattern

RED = Material((200, 0, 0), (200, 0, 0), Pattern.PLAIN, 1.0)
CHECK = Material((200, 200, 200), (40, 40, 40), Pattern.CHECKER, 0.5)


# ------------------------------------------------------------------------------------------
# Independent reference: every ray against every box (slab test) and the two planes, in numpy
# ------------------------------------------------------------------------------------------
def _camera_rotation(yaw: float, pitch: float) -> np.ndarray:
    """World-from-camera rotation, camera axes x right, y up, -z forward (OpenGL style)."""
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])  # about +y (counter-clockwise from above)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])  # about camera x (positive looks up)
    return ry @ rx


def reference_cast(cs, origins, dirs):
    """Brute force nearest hit, t > 0, of rays o + t d: returns (t, instance); (inf, 0) if none."""
    origins = np.broadcast_to(np.asarray(origins, float), dirs.shape)
    n = dirs.shape[0]
    best_t = np.full(n, np.inf)
    best_i = np.zeros(n, dtype=np.int64)
    # floor y = 0 and ceiling y = h, two-sided infinite planes
    dy = dirs[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(dy != 0, -origins[:, 1] / dy, np.inf)
        t_ceil = np.where(dy != 0, (cs.ceiling_height - origins[:, 1]) / dy, np.inf)
    t_floor = np.where(t_floor > 0, t_floor, np.inf)
    t_ceil = np.where(t_ceil > 0, t_ceil, np.inf)
    res = cs.floor_resolution
    with np.errstate(invalid="ignore"):
        hit_pt = origins + t_floor[:, None] * dirs
        fi = np.floor((hit_pt[:, 0] - cs.floor_origin[0]) / res)
        fj = np.floor((hit_pt[:, 2] - cs.floor_origin[1]) / res)
    nx, nz = cs.floor_room.shape
    inside = np.isfinite(t_floor) & (fi >= 0) & (fj >= 0) & (fi < nx) & (fj < nz)
    room = np.full(n, -1)
    room[inside] = cs.floor_room[fi[inside].astype(int), fj[inside].astype(int)]
    floor_inst = np.append(cs.room_floor_instance, 0)[room]  # room -1 (outside every room): instance 0
    use_floor = t_floor <= t_ceil
    best_t = np.where(use_floor, t_floor, t_ceil)
    best_i = np.where(np.isfinite(best_t), np.where(use_floor, floor_inst, cs.ceiling_instance), 0)
    bmin, bmax = cs.box_min, cs.box_max
    for s in range(0, n, 512):
        o, d = origins[s:s + 512, None, :], dirs[s:s + 512, None, :]
        zero = d == 0
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (bmin[None] - o) / d
            t2 = (bmax[None] - o) / d
        inside_slab = (o >= bmin[None]) & (o <= bmax[None])
        lo = np.where(zero, np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
        hi = np.where(zero, np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
        tn, tf = lo.max(axis=2), hi.min(axis=2)
        tn = np.where((tn <= tf) & (tn > 0), tn, np.inf)
        if tn.shape[1]:
            k = tn.argmin(axis=1)
            tb = tn[np.arange(len(k)), k]
            closer = tb < best_t[s:s + 512]
            best_t[s:s + 512] = np.where(closer, tb, best_t[s:s + 512])
            best_i[s:s + 512] = np.where(closer, cs.box_instance[k], best_i[s:s + 512])
    return best_t, best_i


def reference_render(cs, width, height, hfov_deg, position, yaw, pitch):
    """(z-depth, instance) images from unit-length pixel rays."""
    f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    cam = np.stack([(u + 0.5 - width / 2) / f, (height / 2 - v - 0.5) / f, -np.ones_like(u, dtype=float)], -1)
    rot = _camera_rotation(yaw, pitch)
    d = cam.reshape(-1, 3) @ rot.T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t, inst = reference_cast(cs, np.asarray(position, float), d)
    forward = rot @ np.array([0.0, 0.0, -1.0])
    return (t * (d @ forward)).reshape(height, width), inst.reshape(height, width)


def assert_matches_reference(cs, width, height, hfov, position, yaw, pitch, general=False):
    r = Renderer(cs, width, height, hfov)
    out = (r.render_general if general else r.render)(position, yaw, pitch)
    ref_d, ref_i = reference_render(cs, width, height, hfov, position, yaw, pitch)
    agree = out.instance == ref_i
    frac = agree.mean()
    assert frac >= 0.995, f"labels agree on {frac:.4f} of pixels at {position}, yaw {yaw}, pitch {pitch}"
    both = agree & np.isfinite(ref_d)
    assert np.array_equal(np.isfinite(out.depth[agree]), np.isfinite(ref_d[agree]))
    err = np.abs(out.depth[both].astype(float) - ref_d[both])
    assert err.max(initial=0) < 1e-3, f"depth error {err.max():.2e} m at {position}, yaw {yaw}, pitch {pitch}"
    return out


# ------------------------------------------------------------------------------------------
# Test scenes
# ------------------------------------------------------------------------------------------
def furnished_scene():
    """Two rooms, a doorway with a lintel, furniture of many heights (some above the camera),
    a picture on a wall, a cushion on a sofa (overlapping footprints), different floor patterns."""
    b = SceneBuilder("furnished", 1, (-0.1, -0.1, 8.1, 6.1), 2.6)
    r0 = b.add_room("living_room", (0.0, 0.0, 4.0, 6.0), CHECK)
    r1 = b.add_room("bedroom", (4.0, 0.0, 8.0, 6.0), Material((120, 90, 60), (90, 60, 40), Pattern.PLANKS, 0.2))
    for x0, z0, x1, z1 in ((0, 0, 8, 0), (0, 6, 8, 6), (0, 0, 0, 6), (8, 0, 8, 6)):
        b.add_wall(x0, z0, x1, z1, Material((210, 200, 180), (190, 180, 160), Pattern.STRIPES, 0.4))
    b.add_wall(4.0, 0.0, 4.0, 2.45)
    b.add_wall(4.0, 3.45, 4.0, 6.0)
    b.add_box_object("door_lintel", "lintel", -1, (3.95, 2.05, 2.45), (4.05, 2.6, 3.45))
    wood = Material((150, 100, 60), (120, 80, 40), Pattern.NOISE, 0.3)
    b.add_box_object("table", "table", r0.room_id, (1.0, 0.0, 1.0), (2.0, 0.75, 1.8), wood)
    b.add_box_object("sofa", "sofa", r0.room_id, (0.2, 0.0, 4.0), (2.2, 0.45, 5.0), RED)
    b.add_box_object("cushion", "cushion", r0.room_id, (0.4, 0.45, 4.3), (0.9, 0.6, 4.8))
    b.add_box_object("picture", "picture", -1, (1.0, 1.2, 0.05), (2.0, 1.8, 0.08), CHECK)
    b.add_box_object("shelf", "shelf", r1.room_id, (6.0, 1.5, 5.7), (7.5, 1.55, 5.95), wood)
    b.add_box_object("cabinet", "cabinet", r1.room_id, (7.3, 0.0, 0.1), (7.9, 2.6, 0.7), wood)
    b.add_box_object("bed", "bed", r1.room_id, (5.0, 0.0, 3.5), (7.0, 0.55, 5.5))
    b.add_box_object("lamp", "lamp", r1.room_id, (4.5, 1.9, 1.5), (4.8, 2.1, 1.8))  # hanging, above the camera
    b.add_box_object("clutter", "book", r0.room_id, (1.2, 0.75, 1.2), (1.4, 0.8, 1.35))  # on the table
    b.add_box_object("plant", "plant", r0.room_id, (3.5, 0.0, 0.3), (3.8, 0.88, 0.6))  # top at camera height
    return b.build().compile()


def random_box_scene(seed: int, n_boxes: int = 60):
    rng = np.random.default_rng(seed)
    w, d = rng.uniform(4, 9), rng.uniform(4, 9)
    b = SceneBuilder(f"random{seed}", seed, (-0.1, -0.1, round(w / 0.05) * 0.05 + 0.1, round(d / 0.05) * 0.05 + 0.1), 2.6)
    w, d = round(w / 0.05) * 0.05, round(d / 0.05) * 0.05
    room = b.add_room("living_room", (0.0, 0.0, w, d))
    for x0, z0, x1, z1 in ((0, 0, w, 0), (0, d, w, d), (0, 0, 0, d), (w, 0, w, d)):
        b.add_wall(x0, z0, x1, z1)
    for _ in range(n_boxes):
        sx, sz = rng.uniform(0.05, 1.5, 2)
        x0, z0 = rng.uniform(0, w - sx), rng.uniform(0, d - sz)
        y0 = 0.0 if rng.uniform() < 0.6 else rng.uniform(0, 2.4)
        y1 = min(2.6, y0 + rng.uniform(0.05, 2.0))
        mat = Material(tuple(int(c) for c in rng.integers(0, 256, 3)), tuple(int(c) for c in rng.integers(0, 256, 3)),
                       int(rng.integers(0, 5)), float(rng.uniform(0.1, 1.0)))
        b.add_box_object("clutter", "box", room.room_id, (x0, y0, z0), (x0 + sx, y1, z0 + sz), mat)
    return b.build().compile()


def random_poses(cs, rng, n, y_choices=(0.88,)):
    """Camera positions inside the scene bounds but not inside any box."""
    x0, z0, x1, z1 = cs.scene.bounds
    out = []
    while len(out) < n:
        p = np.array([rng.uniform(x0 + 0.2, x1 - 0.2), float(rng.choice(y_choices)), rng.uniform(z0 + 0.2, z1 - 0.2)])
        if np.any(np.all((p >= cs.box_min - 1e-3) & (p <= cs.box_max + 1e-3), axis=1)):
            continue
        out.append((tuple(p), float(rng.uniform(-math.pi, math.pi))))
    return out


def _apartments():
    return [generate_apartment(seed).compile() for seed in (0, 1, 2)]


# ------------------------------------------------------------------------------------------
# Against the reference
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("hfov,size", [(79.0, (64, 48)), (60.0, (80, 60)), (100.0, (48, 64))])
def test_level_camera_matches_reference_furnished(hfov, size):
    cs = furnished_scene()
    rng = np.random.default_rng(int(hfov))
    for pos, yaw in random_poses(cs, rng, 12, y_choices=(0.88, 0.5, 1.3, 2.2)):
        assert_matches_reference(cs, size[0], size[1], hfov, pos, yaw, 0.0)


@pytest.mark.parametrize("pitch_deg", [30.0, -30.0, 60.0, -60.0])
def test_tilted_camera_matches_reference(pitch_deg):
    cs = furnished_scene()
    rng = np.random.default_rng(100 + int(pitch_deg))
    for pos, yaw in random_poses(cs, rng, 6):
        assert_matches_reference(cs, 64, 48, 79.0, pos, yaw, math.radians(pitch_deg))
    for pos, yaw in random_poses(cs, rng, 2):  # the per-pixel ray caster too
        assert_matches_reference(cs, 64, 48, 79.0, pos, yaw, math.radians(pitch_deg), general=True)


@pytest.mark.parametrize("seed", range(4))
def test_random_box_scenes_match_reference(seed):
    cs = random_box_scene(seed)
    rng = np.random.default_rng(seed)
    for pos, yaw in random_poses(cs, rng, 8, y_choices=(0.88, 0.3, 1.7)):
        assert_matches_reference(cs, 80, 60, 79.0, pos, yaw, 0.0)
    for pos, yaw in random_poses(cs, rng, 3):
        assert_matches_reference(cs, 64, 48, 79.0, pos, yaw, math.radians(float(rng.choice([-60, -30, 30, 60]))))


@pytest.mark.parametrize("size", [(33, 25), (1, 1), (7, 1), (1, 9), (17, 3)])
def test_odd_sizes_match_reference(size):
    cs = furnished_scene()  # odd heights have an exactly horizontal middle row
    for pos, yaw in random_poses(cs, np.random.default_rng(size[0] * 100 + size[1]), 6, y_choices=(0.88, 0.45, 1.55)):
        for pitch in (0.0, 0.3):
            r = Renderer(cs, size[0], size[1], 79.0)
            out = r.render(pos, yaw, pitch)
            ref_d, ref_i = reference_render(cs, size[0], size[1], 79.0, pos, yaw, pitch)
            assert (out.instance == ref_i).mean() >= (0.99 if out.instance.size > 100 else 1.0)
            ok = (out.instance == ref_i) & np.isfinite(ref_d)
            assert np.abs(out.depth[ok] - ref_d[ok]).max(initial=0) < 1e-3


def test_wall_with_gap_matches_reference():
    cs = wall_with_gap_scene().compile()
    rng = np.random.default_rng(7)
    for pos, yaw in random_poses(cs, rng, 10):
        assert_matches_reference(cs, 80, 60, 79.0, pos, yaw, 0.0)


def test_generated_apartments_match_reference():
    rng = np.random.default_rng(3)
    for cs in _apartments():
        for pos, yaw in random_poses(cs, rng, 6):
            assert_matches_reference(cs, 80, 60, 79.0, pos, yaw, 0.0)
        for pos, yaw in random_poses(cs, rng, 2):
            assert_matches_reference(cs, 64, 48, 79.0, pos, yaw, math.radians(-30.0))


@pytest.mark.parametrize("pitch", [0.0, 0.5, -1.0])
def test_fast_paths_equal_per_pixel_path(pitch):
    cs = furnished_scene()
    r = Renderer(cs, 80, 60, 79.0)
    for pos, yaw in random_poses(cs, np.random.default_rng(11), 8):
        a, b = r.render(pos, yaw, pitch), r.render_general(pos, yaw, pitch)
        assert (a.instance == b.instance).mean() > 0.998
        same = a.instance == b.instance
        assert np.abs(a.depth[same] - b.depth[same]).max() < 1e-4
        assert (a.rgb == b.rgb).all(axis=2).mean() > 0.99


def test_cast_rays_matches_reference():
    cs = furnished_scene()
    rng = np.random.default_rng(5)
    n = 3000
    origins = np.stack([rng.uniform(0.2, 7.8, n), rng.uniform(0.1, 2.5, n), rng.uniform(0.2, 5.8, n)], 1)
    dirs = rng.normal(size=(n, 3)) * rng.uniform(0.2, 3.0, (n, 1))  # not unit
    dirs[:50, 1] = 0.0  # horizontal rays
    dirs[50:60, [0, 2]] = 0.0  # vertical rays
    t, inst = cast_rays(cs, origins, dirs)
    assert t.dtype == np.float64 and inst.dtype == np.int32 and t.shape == inst.shape == (n,)
    ref_t, ref_i = reference_cast(cs, origins, dirs)
    assert (inst == ref_i).mean() > 0.998
    ok = (inst == ref_i) & np.isfinite(ref_t)
    assert np.abs(t[ok] - ref_t[ok]).max() < 1e-6
    # t is in units of the direction vector
    np.testing.assert_allclose(cast_rays(cs, origins, dirs * 2.0)[0], t / 2.0, rtol=1e-9)
    # max_t: hits further away are dropped (scalar and per-ray)
    t2, i2 = cast_rays(cs, origins, dirs, max_t=0.5)
    far = t > 0.5
    assert np.all(np.isinf(t2[far])) and np.all(i2[far] == 0)
    np.testing.assert_array_equal(t2[~far], t[~far])
    t3, _ = cast_rays(cs, origins, dirs, max_t=t * 0.999)
    assert np.all(np.isinf(t3[np.isfinite(t)]))
    # zero direction and an outside-the-world ray hit nothing
    t4, i4 = cast_rays(cs, [[1.0, 1.0, 1.0], [100.0, 1.0, 100.0]], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert np.all(np.isinf(t4)) and np.all(i4 == 0)


# ------------------------------------------------------------------------------------------
# Analytic cases and conventions
# ------------------------------------------------------------------------------------------
def test_facing_wall_depth_and_z_depth_is_constant():
    cs = single_room_scene(6.0, 4.0, 2.6).compile()
    r = Renderer(cs, 64, 48, 79.0)
    out = r.render((3.0, 0.88, 2.0), 0.0)  # yaw 0 looks along -z, at the wall z = 0 (0.1 thick)
    assert out.depth[23:25, 31:33] == pytest.approx(1.95, abs=1e-6)
    wall = out.instance == out.instance[24, 32]
    assert wall.sum() > 500
    np.testing.assert_allclose(out.depth[wall], 1.95, atol=1e-5)  # z-depth, not ray length
    assert wall[24, 0] and wall[24, -1]  # even at the borders, where the ray is 1.3 times longer


def test_horizon_is_symmetric_at_half_ceiling_height():
    cs = single_room_scene(6.0, 6.0, 2.6).compile()
    r = Renderer(cs, 80, 60, 79.0)
    out = r.render((3.0, 1.3, 3.0), 0.3)
    floor_id = cs.room_floor_instance[0]
    floor = out.instance == floor_id
    ceiling = out.instance == cs.ceiling_instance
    assert floor.sum() > 100
    np.testing.assert_array_equal(floor, ceiling[::-1])
    np.testing.assert_allclose(out.depth[floor], out.depth[::-1][ceiling[::-1]], rtol=1e-6)


def test_yaw_convention():
    box = ("chair", (2.8, 0.0, 0.8), (3.2, 1.5, 1.2))  # 1.8 m in -z of the camera at (3, ., 2.8)
    cs = single_room_scene(6.0, 6.0, 2.6, objects=[box, ("table", (0.8, 0.0, 2.6), (1.2, 1.5, 3.0))]).compile()
    chair = int(cs.box_instance[-2])
    table = int(cs.box_instance[-1])  # at -x of the camera
    r = Renderer(cs, 64, 48, 79.0)
    pos = (3.0, 0.88, 2.8)
    assert r.render(pos, 0.0).instance[24, 32] == chair
    assert r.render(pos, math.pi / 2).instance[24, 32] == table  # positive yaw turns left
    assert r.render(pos, -math.pi / 2).instance[24, 32] not in (chair, table)
    # the table at -x appears on the left half of the image when turned slightly left of it
    img = r.render(pos, math.pi / 2 - 0.3).instance
    cols = np.nonzero((img == table).any(axis=0))[0]
    assert cols.size and cols.max() < 32


def test_pitch_up_shows_more_ceiling():
    cs = single_room_scene(6.0, 6.0, 2.6).compile()
    r = Renderer(cs, 64, 48, 79.0)
    counts = [(r.render((3.0, 0.88, 3.0), 0.4, math.radians(p)).instance == cs.ceiling_instance).sum()
              for p in (-30, 0, 30, 60)]
    assert counts[0] < counts[1] < counts[2] < counts[3]


def test_outside_the_apartment_sees_nothing_horizontal():
    cs = single_room_scene().compile()
    out = Renderer(cs, 32, 25, 60.0).render((50.0, 1.0, 50.0), 0.0)  # far outside, looking away
    assert set(np.unique(out.instance)) == {0, cs.ceiling_instance}  # floor plane outside rooms: instance 0
    assert np.all(np.isinf(out.depth[12])) and np.all(out.instance[12] == 0)  # the horizontal row hits nothing
    assert np.all(np.isfinite(out.depth[:12])) and np.all(np.isfinite(out.depth[13:]))
    empty = SceneBuilder("empty", 0, (0, 0, 1, 1), 2.5).build().compile()
    out = Renderer(empty, 16, 12, 90.0).render((0.5, 1.0, 0.5), 0.0)
    assert np.all(out.instance[:6] == empty.ceiling_instance) and np.all(out.instance[6:] == 0)  # no rooms


def test_rgb_shading():
    cs = furnished_scene()
    r = Renderer(cs, 80, 60, 79.0)
    sofa = next(o.instance_id for o in cs.scene.objects if o.name == "sofa")
    out = r.render((1.2, 0.88, 2.0), math.pi)  # looking +z at the red sofa
    px = out.rgb[out.instance == sofa]
    assert len(px) > 50
    assert np.all(px[:, 0] > 80) and np.all(px[:, 1:] == 0)  # plain red, shaded
    # the checkered floor shows both of its colours
    floor = out.rgb[out.instance == cs.room_floor_instance[0]].astype(int)
    assert len(floor) > 20 and floor[:, 0].max() - floor[:, 0].min() > 100
    # faces differ in brightness (edges are visible): the sofa's top and front
    assert len(np.unique(px[:, 0])) >= 2
    # every surface hit is lit: the (plain, light grey) ceiling reads as light grey
    for pitch in (0.0, 0.5):
        out = r.render((2.0, 0.88, 3.0), 0.3, pitch)
        assert np.all(out.rgb[out.instance != 0].max(axis=1) > 20)
        ceiling = out.rgb[out.instance == cs.ceiling_instance].astype(int)
        assert len(ceiling) > 50 and ceiling.min() > 150 and np.abs(ceiling[:, 0] - ceiling[:, 1]).max() <= 3


def test_render_without_rgb():
    cs = furnished_scene()
    r = Renderer(cs, 64, 48, 79.0)
    a = r.render((2.0, 0.88, 3.0), 1.0)
    b = r.render((2.0, 0.88, 3.0), 1.0, rgb=False)
    assert b.rgb is None
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.instance, b.instance)
    c = r.render((2.0, 0.88, 3.0), 1.0, math.radians(30), rgb=False)
    assert c.rgb is None and c.depth.shape == (48, 64)


def test_output_types_and_determinism():
    cs = furnished_scene()
    r = Renderer(cs, 64, 48, 79.0)
    for pitch in (0.0, 0.5):
        a = r.render((2.0, 0.88, 3.0), 0.7, pitch)
        assert isinstance(a, RenderOutput)
        assert a.rgb.shape == (48, 64, 3) and a.rgb.dtype == np.uint8
        assert a.depth.shape == (48, 64) and a.depth.dtype == np.float32
        assert a.instance.shape == (48, 64) and a.instance.dtype == np.int32
        assert a.rgb.flags.c_contiguous and a.depth.flags.c_contiguous and a.instance.flags.c_contiguous
        b = Renderer(cs, 64, 48, 79.0).render((2.0, 0.88, 3.0), 0.7, pitch)
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
        assert np.all(a.instance > 0) and np.all(np.isfinite(a.depth)) and np.all(a.depth > 0)


def test_frames_held_by_the_caller_are_never_overwritten():
    cs = furnished_scene()
    r = Renderer(cs, 64, 48, 79.0)
    held = [r.render((2.0, 0.88, 3.0), yaw) for yaw in (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)]
    copies = [tuple(a.copy() for a in out) for out in held]
    for yaw in np.linspace(0, 6, 10):
        r.render((2.0, 0.88, 3.0), yaw)  # dropped at once: may recycle buffers
        r.render((2.0, 0.88, 3.0), yaw, 0.5)
    view = r.render((2.0, 0.88, 3.0), 0.0).depth[::2]  # only a view of a frame is kept
    view_copy = view.copy()
    for yaw in np.linspace(0, 6, 10):
        r.render((2.0, 0.88, 3.0), yaw)
    for out, cp in zip(held, copies):
        for x, y in zip(out, cp):
            np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(view, view_copy)


def test_dropped_frames_are_recycled():
    cs = furnished_scene()
    r = Renderer(cs, 64, 48, 79.0)
    for yaw in np.linspace(0, 6, 20):
        r.render((2.0, 0.88, 3.0), yaw)
    assert [len(p) for p in r._frames._pools] == [1, 1, 1]  # no fresh (page-faulting) allocation per frame


def test_bad_arguments():
    cs = single_room_scene().compile()
    for w, h in ((0, 48), (64, -1), (64.0, 48), (True, 48), ("64", 48)):
        with pytest.raises(ValueError, match="width|height"):
            Renderer(cs, w, h, 79.0)
    for hfov in (0.0, 180.0, -5.0, float("nan"), 200):
        with pytest.raises(ValueError, match="hfov"):
            Renderer(cs, 64, 48, hfov)
    with pytest.raises(TypeError):
        Renderer("not a scene", 64, 48, 79.0)
    r = Renderer(cs, 64, 48, 79.0)
    with pytest.raises(ValueError, match="position"):
        r.render((1.0, 2.0), 0.0)
    with pytest.raises(ValueError, match="position"):
        r.render((1.0, float("nan"), 2.0), 0.0)
    with pytest.raises(ValueError, match="pitch"):
        r.render((1.0, 1.0, 1.0), 0.0, 2.0)
    with pytest.raises(ValueError, match="yaw"):
        r.render((1.0, 1.0, 1.0), float("inf"))
    with pytest.raises(ValueError):
        cast_rays(cs, np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(TypeError):
        cast_rays(cs.scene, np.zeros((3, 3)), np.zeros((3, 3)))


def test_intrinsics_and_ray_directions():
    cs = single_room_scene().compile()
    r = Renderer(cs, 64, 48, 90.0)
    assert r.fx == r.fy == pytest.approx(32.0)
    np.testing.assert_allclose(r.K, [[32.0, 0, 31.5], [0, 32.0, 23.5], [0, 0, 1]])
    pos = np.array([3.0, 0.88, 2.0])
    for pitch in (0.0, 0.4):
        out = r.render(pos, 0.3, pitch)
        pts = pos + out.depth[..., None] * r.ray_directions(0.3, pitch)
        # the points seen on the back wall z = 0.05 lie on it
        wall = out.instance == out.instance[20, 32]
        np.testing.assert_allclose(pts[wall][:, 2], 0.05, atol=1e-5)
        # back-projection with K: camera-frame x = (u - cx) / fx * depth
        fwd, right, _ = r.camera_axes(0.3, pitch)
        rel = pts - pos
        u = np.arange(64)[None, :].repeat(48, 0)
        np.testing.assert_allclose((rel @ right)[wall], ((u - r.K[0, 2]) / r.fx * out.depth)[wall], atol=1e-5)
        np.testing.assert_allclose((rel @ fwd)[wall], out.depth[wall], atol=1e-5)


def test_acceleration_grid_is_cached_per_scene():
    cs = furnished_scene()
    g = acceleration_grid(cs)
    assert acceleration_grid(cs) is g
    assert acceleration_grid(furnished_scene()) is not g
    # every box is listed in the cell of each of its footprint corners
    for b in range(g.num_boxes):
        for x in (cs.box_min[b, 0], cs.box_max[b, 0]):
            for z in (cs.box_min[b, 2], cs.box_max[b, 2]):
                i = min(int((x - g.gridf[0]) / g.cell_size), g.gridi[0] - 1)
                j = min(int((z - g.gridf[1]) / g.cell_size), g.gridi[1] - 1)
                k = i * g.gridi[1] + j
                assert b in g.cell_items[g.cell_start[k]:g.cell_start[k + 1]]


def test_bench_render_smoke():
    from beyond.sim.bench_render import bench_render, dense_apartment_scene
    from beyond.sim.bench_render import random_poses as bench_poses

    scene = dense_apartment_scene(0)
    cs = scene.compile()
    assert cs.box_min.shape[0] >= 120
    r = Renderer(cs, 48, 36, 79.0)
    for pos, yaw in bench_poses(cs, 10, np.random.default_rng(0)):  # closed: every pixel hits something
        out = r.render(pos, yaw)
        assert np.all(out.instance > 0) and np.all(np.isfinite(out.depth))
    res = bench_render(resolutions=((32, 24),), frames=5, repeats=2, scene=scene, tilted_frames=2)
    assert res["num_boxes"] == [cs.box_min.shape[0]] and res["numba_threads"] >= 1
    assert res["resolutions"]["32x24"]["fps"] > 0 and res["tilted_640x480_fps"] > 0
