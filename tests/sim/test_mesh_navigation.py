"""Floor plans of meshes: an exported apartment navigates as the box scene does; a cylinder, a
slope and a rotated apartment against analytic cases."""

import math

import numpy as np
import pytest

from beyond.sim.apartment import generate_apartment
from beyond.sim.assets import build_assets
from beyond.sim.builder import wall_with_gap_scene
from beyond.sim.mesh_export import scene_mesh
from beyond.sim.mesh_navigation import floor_levels, mesh_floor_plan
from beyond.sim.navigation import NavGrid, move_forward


def _corners(mesh):
    return mesh.positions.astype(np.float64)[mesh.triangles].reshape(-1, 9)


def _floor(x0, z0, x1, z1, y=0.0):
    """Two upward triangles covering the rectangle."""
    a, b, c, d = [x0, y, z0], [x0, y, z1], [x1, y, z1], [x1, y, z0]
    return np.array([a + b + c, a + c + d], dtype=np.float64)


def _prism(cx, cz, radius, y0, y1, sides=48):
    """The side faces of a vertical prism (a cylinder to within its sides), facing outwards."""
    ang = np.linspace(0, 2 * np.pi, sides + 1)
    out = []
    for a0, a1 in zip(ang[:-1], ang[1:]):
        p0 = [cx + radius * math.cos(a0), y0, cz + radius * math.sin(a0)]
        p1 = [cx + radius * math.cos(a1), y0, cz + radius * math.sin(a1)]
        q0, q1 = [p0[0], y1, p0[2]], [p1[0], y1, p1[2]]
        out += [p0 + q1 + p1, p0 + q0 + q1]
    return np.array(out, dtype=np.float64)


@pytest.fixture(scope="module")
def apartment():
    scene = generate_apartment(1000011, "val")
    mesh, _ = scene_mesh(scene)
    return build_assets(scene), _corners(mesh)


def test_the_exported_apartment_has_the_box_scenes_navigable_area_and_geodesics(apartment):
    assets, corners = apartment
    assert floor_levels(corners)[0][0] == pytest.approx(0.0, abs=1e-6)
    plan = mesh_floor_plan(corners, 0.0)
    mesh_grid, box_grid = NavGrid.build(plan), assets.navgrid
    # the grids are aligned (both on 0.05 m multiples): compare the box grid's largest component
    di = int(round((plan.bounds[0] - box_grid.origin[0]) / 0.05))
    dj = int(round((plan.bounds[1] - box_grid.origin[1]) / 0.05))
    box = box_grid.components[di:di + mesh_grid.shape[0], dj:dj + mesh_grid.shape[1]] == box_grid.largest_component()
    mesh = mesh_grid.components == mesh_grid.largest_component()
    assert np.count_nonzero(box != mesh) <= 0.002 * np.count_nonzero(box)
    rng = np.random.default_rng(0)
    comp = box_grid.largest_component()
    for _ in range(12):
        a, b = box_grid.sample_navigable(rng, comp), box_grid.sample_navigable(rng, comp)
        d_box = box_grid.geodesic_distance(a, b)
        assert mesh_grid.geodesic_distance(a, b) == pytest.approx(d_box, rel=0.02, abs=0.02)


def test_a_cylinder_blocks_exactly_its_inflated_disc():
    radius, r_agent = 0.5, 0.18
    corners = np.concatenate([_floor(-3, -3, 3, 3), _prism(0.0, 0.0, radius, 0.0, 2.0)])
    plan = mesh_floor_plan(corners, 0.0)
    grid = NavGrid.build(plan, radius=r_agent)
    outside = grid.component_at(2.0, 2.0)
    for i, j in np.ndindex(*grid.shape):
        x, z = grid.cell_to_world(i, j)
        d = math.hypot(x, z)
        if abs(x) > 2.7 or abs(z) > 2.7:
            continue
        if d < radius - r_agent:  # the hollow inside: an island no path from outside reaches
            assert grid.components[i, j] != outside, (x, z)
        elif d < radius + r_agent - 0.005:
            assert not grid.navigable[i, j], (x, z)
        elif d > radius + r_agent + 0.03:  # the raster of its faces rounds out by up to a cell (0.02 m)
            assert grid.navigable[i, j], (x, z)
    # walking straight at it stops at contact, within the raster's cell
    x, z, collided = move_forward(plan.rects, 0.0, 2.0, 0.0, 2.0, r_agent)
    assert collided and 2.0 - z == pytest.approx(2.0 - (radius + r_agent), abs=0.03)
    # around it, the geodesic is the taut string: tangents and an arc
    d = grid.geodesic_distance((0.0, 1.5), (0.0, -1.5))
    rr = radius + r_agent
    tangent = math.sqrt(1.5 ** 2 - rr ** 2)
    arc = rr * (math.pi - 2 * math.acos(rr / 1.5))
    assert d == pytest.approx(2 * tangent + arc, rel=0.03)


def test_a_slope_is_floor_below_the_climb_and_an_obstacle_above_it():
    floor = _floor(-3, -3, 3, 3)
    low = np.array([[-0.5, 0.0, 0.5, 0.5, 0.15, 0.5, 0.5, 0.15, -0.5]])  # a ramp up to 0.15 m (walkable)
    high = np.array([[1.0, 0.0, 0.5, 2.0, 0.6, 0.5, 2.0, 0.6, -0.5]])  # a ramp up to 0.6 m (in the agent's way)
    grid = NavGrid.build(mesh_floor_plan(np.concatenate([floor, low, high]), 0.0))
    assert grid.is_navigable(0.2, 0.0)  # over the low ramp
    assert not grid.is_navigable(1.7, 0.0)  # on the high one, above the climb
    assert grid.is_navigable(-2.0, 2.0)


def _check_rotated_geodesics(assets, corners, pairs, min_checked):
    theta = 0.7137
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    turned = (corners.reshape(-1, 3) @ rot.T).reshape(-1, 9)
    grid = NavGrid.build(mesh_floor_plan(turned, 0.0))
    rng = np.random.default_rng(1)
    box = assets.navgrid
    checked = 0
    for _ in range(pairs):
        a, b = box.sample_navigable(rng, box.largest_component()), box.sample_navigable(rng, box.largest_component())
        ra, rb = (rot @ [a[0], 0, a[1]])[[0, 2]], (rot @ [b[0], 0, b[1]])[[0, 2]]
        if not (grid.is_navigable(*ra) and grid.is_navigable(*rb)):
            continue  # within a cell of a rasterised (slanted) wall
        checked += 1
        assert grid.geodesic_distance(ra, rb) == pytest.approx(box.geodesic_distance(a, b), rel=0.05, abs=0.05)
    assert checked >= min_checked


def test_a_rotated_scene_keeps_its_geodesics_through_a_door():
    scene = wall_with_gap_scene()
    mesh, _ = scene_mesh(scene)
    _check_rotated_geodesics(build_assets(scene), _corners(mesh), 10, 7)


def test_a_rotated_apartment_keeps_its_geodesics(apartment):
    _check_rotated_geodesics(*apartment, 12, 8)


def test_a_mesh_without_that_floor_is_an_error_naming_it():
    with pytest.raises(ValueError, match="room.glb: no floor at height 1.00 m.*candidate floors: 0.00 m"):
        mesh_floor_plan(_floor(0, 0, 2, 2), 1.0, name="room.glb")


def test_a_fine_rotated_mesh_stays_a_compact_floor_plan_with_the_same_geodesics():
    """A scan-like mesh (every face cut into small triangles, turned by an odd angle) must not
    turn into a footprint per cell, and still navigates as its box scene does."""
    from beyond.sim.bench_mesh import tessellate

    scene = wall_with_gap_scene()
    mesh, inst = scene_mesh(scene)
    fine, _ = tessellate(mesh, inst, 20_000)
    theta = 0.7137
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    plan = mesh_floor_plan((_corners(fine).reshape(-1, 3) @ rot.T).reshape(-1, 9), 0.0)
    assert len(plan.rects) < 3000
    grid, box = NavGrid.build(plan), build_assets(scene).navgrid
    for a, b in (((1.0, 1.0), (7.0, 1.0)), ((2.0, 5.0), (6.0, 5.0)), ((1.0, 3.0), (3.0, 3.0))):
        ra, rb = (rot @ [a[0], 0, a[1]])[[0, 2]], (rot @ [b[0], 0, b[1]])[[0, 2]]
        assert grid.geodesic_distance(ra, rb) == pytest.approx(box.geodesic_distance(a, b), rel=0.05, abs=0.05)
