"""inflate and plan against brute-force references: disk dilation, an exact 8-connected Dijkstra
(heapq), a flood fill for the closest reachable cell, and scikit-fmm's geodesic distance."""

from __future__ import annotations

import heapq
import math
from collections import deque

import numpy as np
import pytest
import skfmm

from beyond.planning import inflate, path_length, plan
from beyond.planning.bench import apartment_map, bench_cases, bench_plan

SQ2 = math.sqrt(2.0)


# ------------------------------------------------------------------------------------------
# references
# ------------------------------------------------------------------------------------------
def brute_inflate(occ, radius):
    H, W = occ.shape
    out = np.zeros_like(occ, dtype=bool)
    R = int(math.floor(radius))
    for r, c in np.argwhere(occ):
        for dr in range(-R, R + 1):
            for dc in range(-R, R + 1):
                if dr * dr + dc * dc <= radius * radius and 0 <= r + dr < H and 0 <= c + dc < W:
                    out[r + dr, c + dc] = True
    return out


def dijkstra(free, start):
    """Exact 8-connected distances (1 / sqrt 2, diagonal only between two free orthogonals)."""
    H, W = free.shape
    dist = np.full((H, W), np.inf)
    dist[start] = 0.0
    heap = [(0.0, start)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if dr == 0 and dc == 0:
                    continue
                rr, cc = r + dr, c + dc
                if not (0 <= rr < H and 0 <= cc < W and free[rr, cc]):
                    continue
                if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                    continue
                nd = d + (SQ2 if dr and dc else 1.0)
                if nd < dist[rr, cc]:
                    dist[rr, cc] = nd
                    heapq.heappush(heap, (nd, (rr, cc)))
    return dist


def flood(free, start):
    H, W = free.shape
    seen = np.zeros_like(free, dtype=bool)
    seen[start] = True
    q = deque([start])
    while q:
        r, c = q.popleft()
        for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if 0 <= rr < H and 0 <= cc < W and free[rr, cc] and not seen[rr, cc]:
                seen[rr, cc] = True
                q.append((rr, cc))
    return seen


def working_free(obst, start):
    """The planner's free grid: ~obst, plus (blocked start) the blocked cells reached from the
    start by strictly decreasing the octile distance to the nearest free cell (brute force)."""
    free = ~obst
    if not obst[start]:
        return free
    cells = np.argwhere(free)
    H, W = obst.shape

    def dt(r, c):
        d = np.abs(cells - (r, c))
        return float((d.sum(axis=1) + (SQ2 - 2) * d.min(axis=1)).min())

    esc = {start}
    stack = [start]
    while stack:
        r, c = stack.pop()
        du = dt(r, c)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                v = (r + dr, c + dc)
                if 0 <= v[0] < H and 0 <= v[1] < W and obst[v] and v not in esc and dt(*v) < du - 1e-9:
                    esc.add(v)
                    stack.append(v)
    out = free.copy()
    for v in esc:
        out[v] = True
    return out


def check_path(res, free, start):
    p = res.path
    assert p.dtype == np.int64 and p.ndim == 2 and p.shape[1] == 2 and len(p) >= 1
    assert tuple(p[0]) == tuple(start) and tuple(p[-1]) == res.target
    assert free[p[:, 0], p[:, 1]].all()
    d = np.diff(p, axis=0)
    assert (np.abs(d).max(axis=1) == 1).all() if len(p) > 1 else True  # 8-adjacent, no repeats
    for (r, c), (dr, dc) in zip(p[:-1], d):
        if dr and dc:  # no corner cutting
            assert free[r + dr, c] and free[r, c + dc]
    assert res.length_cells == pytest.approx(path_length(p), abs=1e-12)


# ------------------------------------------------------------------------------------------
# maps
# ------------------------------------------------------------------------------------------
def rect_map(rng, size=80, n=25):
    occ = np.zeros((size, size), dtype=bool)
    for _ in range(n):
        h, w = rng.integers(2, 15, size=2)
        r, c = rng.integers(0, size, size=2)
        occ[r:r + h, c:c + w] = True
    return occ


def rooms_map(rng, size=90, rooms=3, door=6):
    occ = np.zeros((size, size), dtype=bool)
    step = size // rooms
    for k in range(1, rooms):
        occ[k * step, :] = True
        occ[:, k * step] = True
    for k in range(1, rooms):
        for j in range(rooms):
            if rng.random() < 0.8:  # some walls stay closed: unreachable goals happen
                d = j * step + int(rng.integers(1, step - door))
                occ[k * step, d:d + door] = False
            if rng.random() < 0.8:
                d = j * step + int(rng.integers(1, step - door))
                occ[d:d + door, k * step] = False
    for _ in range(6):
        r, c = rng.integers(0, size - 6, size=2)
        occ[r:r + rng.integers(2, 6), c:c + rng.integers(2, 6)] = True
    return occ


def maze_map(rng, cells=12, width=5):
    """Recursive-backtracker maze: corridors ``width`` cells wide, walls one cell thick."""
    size = cells * (width + 1) + 1
    occ = np.ones((size, size), dtype=bool)
    seen = np.zeros((cells, cells), dtype=bool)
    stack = [(0, 0)]
    seen[0, 0] = True

    def open_cell(i, j):
        r, c = 1 + i * (width + 1), 1 + j * (width + 1)
        occ[r:r + width, c:c + width] = False

    open_cell(0, 0)
    while stack:
        i, j = stack[-1]
        nb = [(i + di, j + dj) for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
              if 0 <= i + di < cells and 0 <= j + dj < cells and not seen[i + di, j + dj]]
        if not nb:
            stack.pop()
            continue
        ni, nj = nb[int(rng.integers(len(nb)))]
        seen[ni, nj] = True
        open_cell(ni, nj)
        r0, c0 = 1 + min(i, ni) * (width + 1), 1 + min(j, nj) * (width + 1)
        if ni != i:
            occ[r0 + width, c0:c0 + width] = False
        else:
            occ[r0:r0 + width, c0 + width] = False
        stack.append((ni, nj))
    return occ


def random_free(rng, free):
    cells = np.argwhere(free)
    return tuple(int(v) for v in cells[rng.integers(len(cells))])


MAPS = [("rects", rect_map), ("rooms", rooms_map), ("maze", maze_map)]


# ------------------------------------------------------------------------------------------
# inflate
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("radius", [0.0, 1.0, 1.5, 2.0, 2.5, 3.6, 5.0, 7.3])
def test_inflate_matches_brute_force(radius):
    rng = np.random.default_rng(int(radius * 10))
    for density in (0.002, 0.03, 0.3):
        occ = rng.random((47, 61)) < density
        out = inflate(occ, radius)
        assert out.dtype == np.bool_ and out.shape == occ.shape
        np.testing.assert_array_equal(out, brute_inflate(occ, radius))


def test_inflate_inputs():
    occ = np.zeros((20, 20), dtype=np.uint8)
    occ[0, 0] = 7
    out = inflate(occ, 2.0)
    assert out[2, 0] and out[1, 1] and not out[2, 1]
    assert not inflate(np.zeros((5, 5), bool), 3.0).any()
    with pytest.raises(ValueError):
        inflate(occ, -1.0)
    with pytest.raises(ValueError):
        inflate(np.zeros(5, bool), 1.0)


# ------------------------------------------------------------------------------------------
# plan
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind,make", MAPS)
def test_plan_optimal_and_closest_reachable(kind, make):
    """Free goals: A* length == Dijkstra exactly; other goals (blocked, unreachable): the path
    ends at a reachable cell at the minimum distance to the goal, optimally."""
    rng = np.random.default_rng({"rects": 1, "rooms": 2, "maze": 3}[kind])
    n_reached = n_other = 0
    for _ in range(6):
        occ = make(rng)
        obst = inflate(occ, 1.0) if kind != "maze" else occ
        free = ~obst
        start = random_free(rng, free)
        dist = dijkstra(free, start)
        reach = flood(free, start)
        np.testing.assert_array_equal(reach, np.isfinite(dist))
        reach_cells = np.argwhere(reach)
        for k in range(8):  # any cell, or a blocked one
            goal = tuple(int(v) for v in rng.integers(0, obst.shape, size=2)) if k % 2 else random_free(rng, obst)
            res = plan(obst, start, goal)
            check_path(res, free, start)
            d2 = ((reach_cells - np.asarray(goal)) ** 2).sum(axis=1).min()
            t = np.asarray(res.target)
            assert ((t - goal) ** 2).sum() == d2
            assert res.reached_goal == (d2 == 0)
            assert res.length_cells == pytest.approx(dist[res.target], abs=1e-9)
            n_reached += res.reached_goal
            n_other += not res.reached_goal
    assert n_reached > 5 and n_other > 5


@pytest.mark.parametrize("kind,make", MAPS)
def test_plan_vs_fast_marching(kind, make):
    """8-connected lengths lie between the Euclidean geodesic (fast marching) and 1.082 times it."""
    rng = np.random.default_rng({"rects": 4, "rooms": 5, "maze": 6}[kind])
    ratios = []
    for _ in range(3):
        occ = make(rng)
        obst = inflate(occ, 1.0) if kind != "maze" else occ
        free = ~obst
        start = random_free(rng, free)
        phi = np.ones(obst.shape)
        phi[start] = -1.0
        # distance to the zero contour, half a cell around the start
        geo = np.ma.filled(skfmm.distance(np.ma.MaskedArray(phi, obst), dx=1.0), np.inf) + 0.5
        for _ in range(15):
            goal = random_free(rng, free)
            res = plan(obst, start, goal)
            if not res.reached_goal or res.length_cells < 30:
                continue
            ratios.append(res.length_cells / geo[goal])
    ratios = np.array(ratios)
    assert len(ratios) > 10
    assert ratios.min() > 0.98 and ratios.max() < 1.0824 * 1.02, (ratios.min(), ratios.max())


def test_plan_optimal_on_an_apartment():
    """A smaller apartment (walls, doors, furniture, open outside): optimal lengths from inside
    and outside starts, and the BFS-layer heuristic keeps A* to about a cell per path cell."""
    rng = np.random.default_rng(8)
    occ = apartment_map(rng, size=200, rooms=(2, 2), room_cells=(60, 70), offset=(30, 30), closed_rooms=1)
    obst = inflate(occ, 4.0)
    free = ~obst
    inside = np.zeros_like(free)
    inside[100:150, 100:150] = True
    for start in ((5, 5), random_free(rng, free & inside)):
        assert free[start]
        dist = dijkstra(free, start)
        reach = np.argwhere(np.isfinite(dist))
        for _ in range(12):
            goal = tuple(int(v) for v in rng.integers(0, 200, size=2))
            res = plan(obst, start, goal)
            check_path(res, free, start)
            assert ((np.asarray(res.target) - goal) ** 2).sum() == ((reach - goal) ** 2).sum(axis=1).min()
            assert res.length_cells == pytest.approx(dist[res.target], abs=1e-9)
            assert res.expanded <= 3 * len(res.path) + 20


def test_start_inside_inflated_obstacle():
    """The start near a wall, inside its inflation: the path leaves through the escape disk, is
    optimal on that working grid, and never crosses the wall itself."""
    occ = np.zeros((60, 60), dtype=bool)
    occ[10:50, 30:32] = True  # a wall two cells thick
    obst = inflate(occ, 5.0)
    start = (30, 28)  # two cells from the wall
    goal = (30, 34)  # just behind it
    assert obst[start]
    res = plan(obst, start, goal)
    assert res.start_blocked
    free = working_free(obst, start)
    check_path(res, free, start)
    assert not occ[res.path[:, 0], res.path[:, 1]].any()
    assert res.length_cells == pytest.approx(dijkstra(free, start)[res.target], abs=1e-9)
    # blocked cells only in a leading run from the start
    blocked = obst[res.path[:, 0], res.path[:, 1]]
    first_free = int(np.argmin(blocked))
    assert first_free > 0 and not blocked[first_free:].any()
    # around the wall's end, not through it
    assert res.length_cells > 40
    # random blocked starts on random maps: optimal on the working grid
    rng = np.random.default_rng(3)
    for _ in range(10):
        occ = rect_map(rng, size=50)
        obst = inflate(occ, 2.5)
        cand = np.argwhere(obst & ~occ)
        start = tuple(int(v) for v in cand[rng.integers(len(cand))])
        goal = random_free(rng, ~obst)
        res = plan(obst, start, goal)
        free = working_free(obst, start)
        check_path(res, free, start)
        reach = np.argwhere(flood(free, start))
        assert ((np.asarray(res.target) - goal) ** 2).sum() == ((reach - goal) ** 2).sum(axis=1).min()
        assert res.length_cells == pytest.approx(dijkstra(free, start)[res.target], abs=1e-9)


def test_ties_go_to_the_start_side():
    """Equally close candidates: the one the start reaches first, not the far side of a wall."""
    occ = np.zeros((61, 61), dtype=bool)
    occ[29:32, 5:56] = True  # a wall 3 cells thick, the goal on its middle row
    obst = inflate(occ, 2.0)
    for start, side in (((55, 30), 1), ((5, 30), -1)):
        res = plan(obst, start, (30, 30))
        assert res.target == (30 + side * 4, 30)
    box = np.zeros((61, 61), dtype=bool)  # a closed box, the goal inside: four equal sides
    box[20:41, 20] = box[20:41, 40] = box[20, 20:41] = box[40, 20:41] = True
    for start, target in (((58, 30), (41, 30)), ((30, 2), (30, 19)), ((2, 30), (19, 30)), ((30, 58), (30, 41))):
        assert plan(box, start, (30, 30)).target == target


def test_plan_edge_cases():
    obst = np.zeros((20, 30), dtype=bool)
    res = plan(obst, (5, 5), (5, 5))
    assert res.reached_goal and res.path.tolist() == [[5, 5]] and res.length_cells == 0.0
    res = plan(obst, (0, 0), (100, -4))  # clamped onto the grid
    assert res.target == (19, 0) and res.reached_goal and res.length_cells == 19.0
    res = plan(obst, (0, 0), (19, 29))
    assert res.length_cells == pytest.approx(10 + 19 * SQ2)
    res = plan(np.ones((10, 10), bool), (3, 3), (8, 8))  # nothing free: stay put
    assert res.path.tolist() == [[3, 3]] and res.start_blocked and not res.reached_goal
    # a diagonal gap between two blocked cells is not passable
    obst = np.zeros((3, 3), dtype=bool)
    obst[0, 1] = obst[1, 0] = True
    res = plan(obst, (0, 0), (2, 2))
    assert res.start_blocked is False and res.target == (0, 0) and len(res.path) == 1
    with pytest.raises(ValueError):
        plan(np.zeros((5, 5), bool), (5, 0), (1, 1))


def test_plan_deterministic():
    cases, radius = bench_cases()
    for _name, occ, start, goal in cases[:2]:
        obst = inflate(occ, radius)
        a = plan(obst, start, goal)
        b = plan(obst.copy(), start, goal)
        assert np.array_equal(a.path, b.path) and a.target == b.target and a.expanded == b.expanded


def test_bench_plan_smoke():
    out = bench_plan(repeats=2)
    assert set(out["cases"]) == {"typical", "goal_on_wall", "long", "unreachable", "unreachable_far"}
    c = out["cases"]
    assert c["typical"]["reached_goal"] and c["long"]["reached_goal"]
    assert not c["unreachable"]["reached_goal"] and not c["goal_on_wall"]["reached_goal"]
    g = np.array(c["unreachable"]["goal"])
    d_in, d_out = (np.hypot(*(np.array(c[k]["target"]) - g)) for k in ("unreachable", "unreachable_far"))
    assert d_in == d_out  # equally close, each on its start's side
    for v in c.values():
        assert v["expanded"] <= 2 * v["path_cells"]  # the heuristic leads A* straight there
        assert v["plan_ms"] < 200 and v["inflate_ms"] < 100  # loose: catches only gross regressions
    occ = apartment_map(np.random.default_rng(1), closed_rooms=2)
    assert occ.shape == (512, 512) and 0.02 < occ.mean() < 0.2
