"""Obstacles, swept-circle motion, the navigable grid and geodesic distance fields."""

from __future__ import annotations

import math

import numpy as np
import pytest
import skfmm  # a test dependency (pyproject's "test" extra), as in tests/planning/test_astar.py

from beyond.sim.builder import single_room_scene, two_closed_rooms_scene, wall_with_gap_scene
from beyond.sim.navigation import (
    AGENT_RADIUS, CONTACT_EPS, NavGrid, _label_components, is_navigable_point, move_forward, obstacle_rects,
)

R = AGENT_RADIUS


# ------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------
def rect_dist(rects, x, z):
    dx = np.maximum.reduce([rects[:, 0] - x, np.zeros(len(rects)), x - rects[:, 2]])
    dz = np.maximum.reduce([rects[:, 1] - z, np.zeros(len(rects)), z - rects[:, 3]])
    return np.hypot(dx, dz)


def cluttered_room(seed: int, n: int = 10, width: float = 8.0, depth: float = 6.0):
    rng = np.random.default_rng(seed)
    objs = []
    for _ in range(n):
        x, z = rng.uniform(0.5, width - 1.0), rng.uniform(0.5, depth - 1.0)
        w, d = rng.uniform(0.2, 1.0), rng.uniform(0.2, 1.0)
        objs.append(("clutter", (x, 0, z), (min(x + w, width - 0.1), rng.uniform(0.3, 1.5), min(z + d, depth - 0.1))))
    return single_room_scene(width, depth, objects=objs)




def seg_rect_dist(p, q, rect):
    """Distance between segments p[m]-q[m] (M, 2) and an axis-aligned rect (x0, z0, x1, z1)."""
    x0, z0, x1, z1 = rect
    d = q - p
    # Liang-Barsky: does the segment touch the closed rect?
    t0, t1 = np.zeros(len(p)), np.ones(len(p))
    hit = np.ones(len(p), dtype=bool)
    for ax, lo, hi in ((0, x0, x1), (1, z0, z1)):
        dd, pp = d[:, ax], p[:, ax]
        par = np.abs(dd) < 1e-15
        hit &= ~par | ((pp >= lo) & (pp <= hi))
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = (lo - pp) / dd, (hi - pp) / dd
        a, b = np.where(par, -np.inf, np.minimum(u, v)), np.where(par, np.inf, np.maximum(u, v))
        t0, t1 = np.maximum(t0, a), np.minimum(t1, b)
    hit &= t0 <= t1

    def pt_rect(pt):
        return np.hypot(np.maximum.reduce([x0 - pt[:, 0], np.zeros(len(pt)), pt[:, 0] - x1]),
                        np.maximum.reduce([z0 - pt[:, 1], np.zeros(len(pt)), pt[:, 1] - z1]))

    out = np.minimum(pt_rect(p), pt_rect(q))
    L2 = np.maximum((d ** 2).sum(1), 1e-30)
    for cx, cz in ((x0, z0), (x1, z0), (x0, z1), (x1, z1)):
        t = np.clip(((cx - p[:, 0]) * d[:, 0] + (cz - p[:, 1]) * d[:, 1]) / L2, 0, 1)
        out = np.minimum(out, np.hypot(p[:, 0] + t * d[:, 0] - cx, p[:, 1] + t * d[:, 1] - cz))
    return np.where(hit, 0.0, out)


class VisibilityGraph:
    """Exact-to-1e-4 shortest paths for a disc of radius R among rects in a convex room: nodes on
    circumscribed 96-gons around the rect corners (so polygon edges never cut a rounded corner)."""

    def __init__(self, rects, inside, n=96):
        self.rects = rects
        big = R / math.cos(math.pi / n)
        nodes = []
        for x0, z0, x1, z1 in rects:
            for cx, cz in ((x0, z0), (x1, z0), (x0, z1), (x1, z1)):
                for a in np.arange(n) * 2 * math.pi / n:
                    px, pz = cx + big * math.cos(a), cz + big * math.sin(a)
                    if inside(px, pz) and rect_dist(rects, px, pz).min() >= R - 1e-12:
                        nodes.append((px, pz))
        self.nodes = np.array(nodes)
        n_ = len(self.nodes)
        i, j = np.triu_indices(n_, 1)
        ok = self.clear(self.nodes[i], self.nodes[j])
        w = np.full((n_, n_), np.inf)
        lens = np.hypot(*(self.nodes[i] - self.nodes[j]).T)
        w[i[ok], j[ok]] = lens[ok]
        w[j[ok], i[ok]] = lens[ok]
        self.w = w

    def clear(self, p, q):
        ok = np.ones(len(p), dtype=bool)
        for rect in self.rects:
            ok &= seg_rect_dist(p, q, rect) >= R - 1e-9
        return ok

    def shortest(self, a, b):
        a, b = np.asarray(a, float), np.asarray(b, float)
        if self.clear(a[None], b[None])[0]:
            return float(np.hypot(*(a - b)))
        n = len(self.nodes)
        da = np.where(self.clear(np.repeat(a[None], n, 0), self.nodes), np.hypot(*(self.nodes - a).T), np.inf)
        db = np.where(self.clear(np.repeat(b[None], n, 0), self.nodes), np.hypot(*(self.nodes - b).T), np.inf)
        dist, done = da.copy(), np.zeros(n, dtype=bool)
        for _ in range(n):  # dense Dijkstra
            u = int(np.argmin(np.where(done, np.inf, dist)))
            if not np.isfinite(dist[u]):
                break
            done[u] = True
            dist = np.minimum(dist, dist[u] + self.w[u])
        return float(np.min(dist + db))


# ------------------------------------------------------------------------------------------
# obstacles and kinematics
# ------------------------------------------------------------------------------------------
def test_obstacle_rects_filters_by_height():
    objs = [
        ("table", (1, 0, 1), (2, 0.75, 2)),          # obstacle
        ("rug", (2.5, 0, 0.5), (4, 0.02, 2)),         # walkable rug
        ("picture", (0.05, 1.2, 3), (0.1, 1.6, 3.5)),  # wall-mounted above the agent
        ("cabinet", (4.5, 0.6, 3), (5, 2.0, 3.6)),    # hanging cabinet reaching below 0.88 m
    ]
    cs = single_room_scene(6, 4, objects=objs).compile()
    rects = obstacle_rects(cs)
    assert rects.shape == (4 + 2, 4)  # four walls + table + cabinet
    as_set = {tuple(np.round(r, 6)) for r in rects}
    assert (1.0, 1.0, 2.0, 2.0) in as_set and (4.5, 3.0, 5.0, 3.6) in as_set
    assert (2.5, 0.5, 4.0, 2.0) not in as_set and (0.05, 3.0, 0.1, 3.5) not in as_set
    # A taller agent collides with the picture too.
    assert len(obstacle_rects(cs, agent_height=1.3)) == 7


def test_is_navigable_point_circle_and_floor():
    cs = single_room_scene(6, 4, objects=[("table", (2, 0, 1), (3, 0.75, 2))]).compile()
    rects = obstacle_rects(cs)
    assert is_navigable_point(rects, 1.0, 1.0, scene=cs)
    assert is_navigable_point(rects, 2.0 - R - 1e-6, 1.5)  # just touching the table from the left
    assert not is_navigable_point(rects, 2.0 - R + 1e-3, 1.5)
    assert not is_navigable_point(rects, 2.5, 1.5)  # inside
    # corner: distance to (2, 1) along the diagonal
    c = R / math.sqrt(2)
    assert is_navigable_point(rects, 2 - c - 1e-6, 1 - c - 1e-6)
    assert not is_navigable_point(rects, 2 - c + 1e-3, 1 - c + 1e-3)
    assert not is_navigable_point(rects, 0.1, 1.0)  # too close to the west wall (inner face x = 0.05)
    assert is_navigable_point(rects, 0.05 + R, 1.0)
    # outside the room: clear of the walls' circles but off every floor
    assert is_navigable_point(rects, 20.0, 20.0) and not is_navigable_point(rects, 20.0, 20.0, scene=cs)
    with pytest.raises(ValueError, match="finite"):
        is_navigable_point(rects, float("nan"), 1.0)


def test_move_forward_free_and_heading_convention():
    rects = obstacle_rects(single_room_scene(6, 4).compile())
    x, z, col = move_forward(rects, 3.0, 2.0, 0.0, 0.25)
    assert not col and x == pytest.approx(3.0) and z == pytest.approx(1.75)  # yaw 0 faces -z
    x, z, col = move_forward(rects, 3.0, 2.0, math.pi / 2, 0.25)
    assert not col and x == pytest.approx(2.75) and z == pytest.approx(2.0)  # positive yaw turns left (-x)
    x, z, col = move_forward(rects, 3.0, 2.0, math.radians(30), 0.5)
    assert not col and (x, z) == pytest.approx((3 - 0.25, 2 - 0.5 * math.cos(math.radians(30))))


def test_move_forward_head_on_corner_and_grazing():
    rects = np.array([[0.0, 0.0, 1.0, 1.0]])
    # head-on: from z = 2 moving -z toward the top face z = 1 -> stop at z = 1 + R + eps
    x, z, col = move_forward(rects, 0.5, 2.0, 0.0, 2.0)
    assert col and x == pytest.approx(0.5) and z == pytest.approx(1 + R + CONTACT_EPS, abs=1e-12)
    # already in contact: no further motion, still collided
    x2, z2, col2 = move_forward(rects, x, z, 0.0, 0.25)
    assert col2 and (x2, z2) == pytest.approx((x, z), abs=1e-12)
    # in contact, moving away or sideways works
    assert move_forward(rects, x, z, math.pi, 0.25) == pytest.approx((0.5, z + 0.25, False))
    x3, z3, col3 = move_forward(rects, 0.5, 1 + R, math.pi / 2, 0.25)  # tangent along the face
    assert not col3 and (x3, z3) == pytest.approx((0.25, 1 + R))
    # rounded corner: ray x = 1.1 hits the circle around (1, 1)
    x, z, col = move_forward(rects, 1.1, 2.0, 0.0, 2.0)
    assert col and z == pytest.approx(1 + math.sqrt(R * R - 0.01) + CONTACT_EPS, abs=1e-9)
    # grazing past the corner at x = 1 + R + 1e-6: no collision
    x, z, col = move_forward(rects, 1 + R + 1e-6, 2.0, 0.0, 3.0)
    assert not col and z == pytest.approx(-1.0)
    # short move that stops before contact is not a collision
    assert move_forward(rects, 0.5, 2.0, 0.0, 0.5)[2] is False
    with pytest.raises(ValueError, match="finite"):
        move_forward(rects, 0.5, float("nan"), 0.0)
    with pytest.raises(ValueError, match="distance"):
        move_forward(rects, 0.5, 2.0, 0.0, -1.0)


def test_move_forward_never_tunnels_and_stops_at_contact():
    cs = cluttered_room(3, n=14).compile()
    rects = obstacle_rects(cs)
    g = NavGrid.build(cs)
    rng = np.random.default_rng(0)
    n_col = 0
    for _ in range(400):
        x, z = g.sample_navigable(rng)
        x, z = x + rng.uniform(-0.02, 0.02), z + rng.uniform(-0.02, 0.02)
        if not is_navigable_point(rects, x, z):
            continue
        yaw, dist = rng.uniform(-math.pi, math.pi), rng.uniform(0.05, 1.5)
        nx, nz, col = move_forward(rects, x, z, yaw, dist)
        moved = math.hypot(nx - x, nz - z)
        assert moved <= dist + 1e-12
        ts = np.linspace(0, 1, 200)
        path = np.stack([x + ts * (nx - x), z + ts * (nz - z)], 1)
        assert min(rect_dist(rects, px, pz).min() for px, pz in path) >= R - 1e-9  # no overlap on the way
        dx, dz = -math.sin(yaw), -math.cos(yaw)
        if col:
            n_col += 1
            assert moved < dist
            # 2 * eps further along the heading would overlap an obstacle: it stopped at contact
            assert rect_dist(rects, nx + 2 * CONTACT_EPS * dx, nz + 2 * CONTACT_EPS * dz).min() < R
        else:
            assert moved == pytest.approx(dist)
    assert n_col > 40  # the sample exercised collisions


# ------------------------------------------------------------------------------------------
# NavGrid
# ------------------------------------------------------------------------------------------
def test_navgrid_matches_exact_circle_test():
    cs = cluttered_room(1).compile()
    g = NavGrid.build(cs, resolution=0.05)
    x0, z0, x1, z1 = cs.scene.bounds
    assert g.origin == (x0, z0) and g.shape == (round((x1 - x0) / 0.05), round((z1 - z0) / 0.05))
    rng = np.random.default_rng(0)
    for i, j in zip(rng.integers(0, g.shape[0], 3000), rng.integers(0, g.shape[1], 3000)):
        x, z = g.cell_to_world(i, j)
        assert g.world_to_cell(x, z) == (i, j)
        expect = rect_dist(g.rects, x, z).min() >= R and cs.floor_room[i, j] >= 0
        assert bool(g.navigable[i, j]) == expect == g.is_navigable(x, z)
    # an empty 6 x 4 room: centres with x in [0.05 + R, 5.95 - R], same for z
    e = NavGrid.build(single_room_scene(6, 4))
    xs = e.origin[0] + (np.arange(e.shape[0]) + 0.5) * 0.05
    zs = e.origin[1] + (np.arange(e.shape[1]) + 0.5) * 0.05
    nx_ok = np.sum((xs >= 0.05 + R - 1e-9) & (xs <= 5.95 - R + 1e-9))
    nz_ok = np.sum((zs >= 0.05 + R - 1e-9) & (zs <= 3.95 - R + 1e-9))
    assert e.navigable.sum() == nx_ok * nz_ok
    assert len(e.component_sizes) == 1 and e.component_sizes[0] == nx_ok * nz_ok


def test_components_and_sampling():
    g = NavGrid.build(two_closed_rooms_scene())
    assert len(g.component_sizes) == 2 and g.component_sizes.sum() == g.navigable.sum()
    a, b = g.component_at(2.0, 2.0), g.component_at(6.0, 2.0)
    assert a >= 0 and b >= 0 and a != b
    assert g.component_at(4.0, 2.0) == -1  # inside the dividing wall
    z = 0.05 + R + 0.001  # a navigable point whose own cell (centre z = 0.225) is not navigable
    assert g.is_navigable(2.0, z) and not g.navigable[g.world_to_cell(2.0, z)]
    assert g.component_at(2.0, z) == a
    rng = np.random.default_rng(0)
    for _ in range(50):
        x, z = g.sample_navigable(rng, component=b)
        assert x > 4 and g.is_navigable(x, z) and g.component_at(x, z) == b
    with pytest.raises(ValueError, match="component"):
        g.sample_navigable(rng, component=5)
    # a wall with a gap is one component
    assert len(NavGrid.build(wall_with_gap_scene()).component_sizes) == 1


def test_component_diagonal_rule():
    comp, sizes = _label_components(np.array([[1, 0], [0, 1]], dtype=bool))
    assert list(sizes) == [1, 1] and comp[0, 0] != comp[1, 1]
    comp, sizes = _label_components(np.array([[1, 1], [0, 1]], dtype=bool))
    assert list(sizes) == [3]
    comp, sizes = _label_components(np.array([[1, 0, 0], [0, 0, 0], [0, 0, 1]], dtype=bool))
    assert list(sizes) == [1, 1] and comp[1, 1] == -1


def test_navgrid_rejects_bad_parameters():
    with pytest.raises(ValueError, match="resolution"):
        NavGrid.build(single_room_scene(), resolution=0.0)
    with pytest.raises(ValueError, match="radius"):
        NavGrid.build(single_room_scene(), radius=-1)
    with pytest.raises(TypeError):
        NavGrid.build("scene")


# ------------------------------------------------------------------------------------------
# distance fields
# ------------------------------------------------------------------------------------------
def test_distance_field_open_room_is_euclidean():
    g = NavGrid.build(single_room_scene(8, 6))
    rng = np.random.default_rng(0)
    src = g.cell_to_world(*g.world_to_cell(3.0, 3.0))
    f = g.distance_field([src])
    assert f.field[g.world_to_cell(*src)] == 0.0 and f.distance(*src) == 0.0
    rel = []
    while len(rel) < 30:  # fresh fields from random continuous sources
        a = (rng.uniform(0.3, 7.7), rng.uniform(0.3, 5.7))
        b = (rng.uniform(0.3, 7.7), rng.uniform(0.3, 5.7))
        if math.dist(a, b) > 0.5:
            rel.append(g.geodesic_distance(a, b) / math.dist(a, b) - 1)
    fb = g.distance_field(np.array([[4.01, 2.97]]))
    pts = np.column_stack([rng.uniform(0.25, 7.75, 3000), rng.uniform(0.25, 5.75, 3000)])
    e = np.hypot(pts[:, 0] - 4.01, pts[:, 1] - 2.97)
    d = fb.distances(pts)
    sel = e > 0.5
    rel = np.concatenate([rel, d[sel] / e[sel] - 1])
    assert rel.min() >= -1e-9 and rel.max() < 0.02, (rel.min(), rel.max())  # an upper bound, within 2 %
    assert np.median(rel) < 0.01
    assert np.allclose(d[:20], [fb.distance(*p) for p in pts[:20]])


def test_distance_field_wall_with_gap_matches_visibility_graph():
    cs = wall_with_gap_scene().compile()
    g = NavGrid.build(cs)
    vg = VisibilityGraph(g.rects, inside=lambda x, z: 0.05 + R <= x <= 7.95 - R and 0.05 + R <= z <= 5.95 - R)
    assert len(vg.nodes) > 40
    rng = np.random.default_rng(1)
    rel = []
    for _ in range(8):
        b = g.sample_navigable(rng)
        f = g.distance_field([b])
        for _ in range(15):
            a = g.sample_navigable(rng)
            a = (a[0] + rng.uniform(-0.02, 0.02), a[1] + rng.uniform(-0.02, 0.02))
            if not g.is_navigable(*a):
                continue
            true = vg.shortest(a, b)
            if true < 0.5:
                continue
            rel.append(f.distance(*a) / true - 1)
    rel = np.array(rel)
    assert len(rel) > 80
    assert np.abs(rel).max() < 0.02, (rel.min(), rel.max())
    assert rel.min() > -0.005  # essentially an upper bound
    # a specific crossing pair: far below the gap on both sides, path hugs both gap corners
    a, b = (3.0, 1.0), (5.0, 1.0)
    true = vg.shortest(a, b)
    assert true > 2 * math.dist(a, (3.8, 4.2))  # the path really goes around the wall
    assert g.geodesic_distance(a, b) == pytest.approx(true, rel=0.02)


def test_distance_field_cluttered_room_matches_visibility_graph():
    cs = cluttered_room(11, n=8).compile()
    g = NavGrid.build(cs)
    vg = VisibilityGraph(g.rects, inside=lambda x, z: 0.05 + R <= x <= 7.95 - R and 0.05 + R <= z <= 5.95 - R, n=48)
    comp = g.largest_component()
    rng = np.random.default_rng(2)
    rel, detour = [], 0
    for _ in range(6):
        b = g.sample_navigable(rng, comp)
        f = g.distance_field([b])
        for _ in range(15):
            a = g.sample_navigable(rng, comp)
            true = vg.shortest(a, b)
            if true < 0.5:
                continue
            detour += true > math.dist(a, b) + 0.01
            rel.append(f.distance(*a) / true - 1)
    rel = np.array(rel)
    assert len(rel) > 60 and detour > 10  # many pairs have to go around something
    assert rel.max() < 0.02 and rel.min() > -0.003, (rel.min(), rel.max())


def test_distance_field_agrees_with_scikit_fmm():
    g = NavGrid.build(cluttered_room(7))
    comp = g.largest_component()
    rng = np.random.default_rng(3)
    while True:
        s = g.sample_navigable(rng, comp)
        if is_navigable_point(g.rects, *s, radius=R + 0.2):
            break
    f = g.distance_field([s])
    xs = g.origin[0] + (np.arange(g.shape[0]) + 0.5) * g.resolution
    zs = g.origin[1] + (np.arange(g.shape[1]) + 0.5) * g.resolution
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    rho = 0.15
    inside = g.components == comp
    fmm = skfmm.distance(np.ma.MaskedArray(np.hypot(X - s[0], Z - s[1]) - rho, ~inside), dx=g.resolution, order=2)
    fmm = np.ma.filled(fmm, np.nan) + rho
    sel = inside & (f.field > 1.0)
    rel = f.field[sel] / fmm[sel] - 1
    assert sel.sum() > 5000
    assert np.percentile(np.abs(rel), 99) < 0.03 and np.abs(np.median(rel)) < 0.01
    assert np.all(np.isinf(f.field[~inside]))


def test_many_sources_is_min_of_parts():
    cs = cluttered_room(5, n=12).compile()
    g = NavGrid.build(cs)
    # "view points": navigable points on a 0.1 m lattice within 1 m of an object
    xs, zs = np.meshgrid(np.arange(0.0, 8.0, 0.1), np.arange(0.0, 6.0, 0.1), indexing="ij")
    pts = np.column_stack([xs.ravel(), zs.ravel()])
    obj = g.rects[4:]  # skip the 4 walls
    near = np.array([rect_dist(obj, x, z).min() <= 1.0 for x, z in pts])
    pts = np.array([p for p, ok in zip(pts[near], near[near]) if g.is_navigable(*p)])
    assert len(pts) > 1000
    f = g.distance_field(pts)
    half = len(pts) // 2
    f1, f2 = g.distance_field(pts[:half]), g.distance_field(pts[half:])
    assert np.allclose(np.minimum(f1.field, f2.field), f.field, rtol=0, atol=1e-9, equal_nan=True)
    assert np.all(f.distances(pts) < 0.036)  # every source is (nearly) at distance 0


def test_unreachable_is_inf_and_bad_sources_raise():
    g = NavGrid.build(two_closed_rooms_scene())
    f = g.distance_field([(2.0, 2.0)])
    assert f.distance(6.0, 2.0) == math.inf and f.distance(3.0, 2.0) == pytest.approx(1.0, rel=0.02)
    assert f.distance(100.0, 100.0) == math.inf
    with pytest.raises(ValueError, match=r"\(4\.0000, 2\.0000\).*off the navigable"):
        g.distance_field([(2.0, 2.0), (4.0, 2.0)])  # second source inside the dividing wall
    with pytest.raises(ValueError, match="not finite"):
        g.distance_field([(float("nan"), 2.0)])
    with pytest.raises(ValueError, match=r"\(K, 2\)"):
        g.distance_field(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="off the navigable"):
        g.distance_field([(50.0, 50.0)])
    with pytest.raises(ValueError, match="finite"):
        f.distance(float("nan"), 1.0)




def test_distance_is_finite_where_the_agent_can_stand_but_the_grid_is_not_navigable():
    """The conservative grid leaves non-navigable cells where the agent's swept disc can still
    end up (squeezed between furniture). A point three cells from the nearest navigable one (out of
    reach of the 4x4 interpolation block; here in the band along a wall) gets the distance from the
    nearest reached cell, not inf; points off the grid or in a closed room stay inf."""
    g = NavGrid.build(single_room_scene(8, 6))
    f = g.distance_field(np.array([[4.0, 3.0]]))
    x, z = 0.1, 3.0
    i, j = g.world_to_cell(x, z)
    assert not g.navigable[i - 2:i + 3, j - 2:j + 3].any()  # no navigable cell in the block around it
    d = f.distance(x, z)
    assert math.isfinite(d) and 3.9 - 1e-6 <= d <= 3.9 + 0.35
    assert math.isinf(f.distance(-3.0, 3.0))  # off the grid
    closed = NavGrid.build(two_closed_rooms_scene())
    left = closed.cell_to_world(*closed.world_to_cell(2.0, 2.0))
    assert math.isinf(closed.distance_field([left]).distance(6.0, 2.0))  # the other room: unreachable


def test_waypoint_is_along_the_path_in_line_of_sight():
    g = NavGrid.build(wall_with_gap_scene().compile())  # wall at x = 4, gap over z in [4, 5]
    goal = (5.0, 1.0)
    f = g.distance_field([goal])
    # in the open, far from the goal's room: the point about 2 m along the path toward the gap
    a = (2.0, 2.0)
    w = f.waypoint(*a, 2.0)
    assert math.dist(a, w) <= 2.0 + 0.3
    assert f.distance(*a) - f.distance(*w) == pytest.approx(math.dist(a, w), abs=0.1)  # straight along the path
    assert f.distance(*w) < f.distance(*a) - 1.5
    # just before the gap: the path bends round the wall's end, the waypoint stops in sight of the agent
    b = (3.0, 4.5)
    wb = f.waypoint(*b, 3.0)
    assert g.is_navigable(*wb) or f.distance(*wb) < math.inf
    assert f.distance(*b) - f.distance(*wb) == pytest.approx(math.dist(b, wb), abs=0.1)  # not through the wall
    assert wb[0] > 3.5  # on its way through the gap
    # within the lookahead of the goal: the goal itself
    assert f.waypoint(5.5, 1.5, 1.0) == goal
    with pytest.raises(ValueError, match="lookahead"):
        f.waypoint(*a, 0.0)
    with pytest.raises(ValueError, match="finite"):
        f.waypoint(float("nan"), 1.0, 1.0)


def test_distance_is_finite_half_a_metre_into_a_gap_the_grid_does_not_resolve():
    """A held-out episode's agent squeezed 0.5 m into a 0.371 m gap between a sofa and a wall (its
    diameter 0.36 m): no cell centre there is navigable, yet it stood there; its distance is the
    nearest reached cell's plus the straight line to it, not inf."""
    g = NavGrid.build(single_room_scene(6, 4.0, objects=[("sofa", (2.0, 0.0, 2.0), (3.0, 0.8, 3.579))]))
    x, z = 2.5, 3.579 + R + 0.0055  # in the 0.371 m gap between the sofa and the wall (inside at z = 3.95)
    assert g.is_navigable(x, z)
    i, j = g.world_to_cell(x, z)
    assert not g.navigable[i - 9:i + 10, j - 3:j + 4].any()  # no navigable cell within 0.45 m along the gap
    f = g.distance_field(np.array([[5.0, 1.0]]))
    d = f.distance(x, z)
    assert math.isfinite(d) and math.dist((x, z), (5.0, 1.0)) <= d < 5.5


def test_distance_is_finite_in_a_long_passage_with_no_navigable_cell_at_all():
    """A val episode's agent walked 0.7 m along a passage between furniture and the outer wall
    that holds no navigable cell centre along its length: beyond the short fallback's reach, yet
    no cell around it is navigable, so the nearest reached cell within 2 m gives its distance; a
    point beside navigable cells the field does not reach (a closed room) stays inf."""
    g = NavGrid.build(single_room_scene(6, 4.0, objects=[("sofa", (1.0, 0.0, 2.0), (4.4, 0.8, 3.579))]))
    x, z = 2.7, 3.579 + R + 0.0055  # 1.7 m from either end of the 0.371 m passage
    assert g.is_navigable(x, z)
    i, j = g.world_to_cell(x, z)
    assert not g.navigable[i - 20:i + 21, j - 3:j + 4].any()  # nothing navigable within 1 m along it
    f = g.distance_field(np.array([[5.0, 1.0]]))
    d = f.distance(x, z)
    assert math.isfinite(d) and math.dist((x, z), (5.0, 1.0)) <= d < 7.0
    closed = NavGrid.build(two_closed_rooms_scene())
    left = closed.cell_to_world(*closed.world_to_cell(2.0, 2.0))
    assert math.isinf(closed.distance_field([left]).distance(6.0, 2.0))
