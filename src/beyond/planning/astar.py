"""Obstacle inflation and 8-connected A* on the top-down map (cells, row-major (r, c)).

Moves: the 8 neighbours, cost 1 (orthogonal) or sqrt(2) (diagonal); a diagonal move needs both
orthogonal cells it passes between to be free (no corner cutting). Under that rule a cell is
reachable 8-connected iff it is reachable 4-connected, which the reachability flood uses.

``plan`` always returns a path, to the goal or, when the goal is blocked or unreachable, to the
reachable cell closest (Euclidean) to it:

1. candidates: the goal if free, else the free cells nearest to it (ring search);
2. a 4-connected BFS from the start (cheap, no heap) that stops at the first candidate it meets;
   if it meets none, the target is the flooded cell closest to the goal. Ties between equally
   close cells go to the one the BFS reaches first (fewest steps from the start), not to the
   far side of a wall. A* therefore always has a reachable target and never floods a
   component through its heap;
3. an 8-connected BFS from the start, up to the target;
4. A* from the target back to the start with the heuristic
   max(octile, (sqrt 2 - 1) d4 + (2 - sqrt 2) d8), d4 / d8 the two BFS layer counts: admissible
   and consistent (see the kernel), equal to the octile distance in open space, and aware of
   the walls, so that A* expands about one cell per path cell even around a building (plain
   octile A* floods the region in front of an obstacle: 10-300 times more expansions on the
   benchmark maps). 4-ary heap on preallocated arrays, lazy deletion, ties on f broken towards
   smaller h, then by heap order: deterministic.

Cost: two BFS floods up to the target (a few ns per cell) dominate; see ``bench.py``.

Start inside an obstacle (the agent near a wall, within the inflation; ``PlanResult.start_blocked``):
the blocked cells reached from the start by steps that strictly decrease the (octile) distance to
the nearest free cell count as free for that plan. The search thus leaves the inflation downhill,
towards the free space on the agent's side, and cannot climb over the ridge of a wall's inflation
to the far side (a plain disk around the start would tunnel through thin walls). Every rule
above (target, closest, path) is on that working grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from beyond.heap import heap_pop, heap_push

__all__ = ["inflate", "plan", "path_length", "PlanResult", "SQRT2"]

SQRT2 = math.sqrt(2.0)
# Distinct octile costs p + q sqrt(2) differ by at least ~0.35 / |q|, far more than TIE_EPS * h
# (h < 1e3 on these maps) for any path under ~1e5 cells: the perturbation only orders ties.
TIE_EPS = 1e-9


# ------------------------------------------------------------------------------------------
# Inflation
# ------------------------------------------------------------------------------------------
@njit(cache=True)
def _inflate(occ, radius):
    H, W = occ.shape
    out = np.zeros((H, W), dtype=np.uint8)
    R = int(math.floor(radius))
    r2 = radius * radius
    # half-width of the disk on row offset dr: largest w with w^2 + dr^2 <= r^2 (same predicate
    # as a brute-force disk, no sqrt rounding)
    half = np.empty(2 * R + 1, dtype=np.int64)
    for dr in range(-R, R + 1):
        w = 0
        while (w + 1) * (w + 1) + dr * dr <= r2:
            w += 1
        half[dr + R] = w
    # hd[r, c]: distance along the row to the nearest occupied cell, capped (only <= R matters);
    # the disk dilation is then "some row r + dr has hd <= half[dr]": one compare per (cell, dr),
    # which vectorises, instead of a disk-sized scatter per occupied cell.
    cap = R + 1
    hd = np.empty((H, W), dtype=np.uint16)
    for r in range(H):
        d = cap
        for c in range(W):
            if occ[r, c] != 0:
                d = 0
            elif d < cap:
                d += 1
            hd[r, c] = d
        d = cap
        for c in range(W - 1, -1, -1):
            if occ[r, c] != 0:
                d = 0
            elif d < cap:
                d += 1
            if d < hd[r, c]:
                hd[r, c] = d
    for r in range(H):
        orow = out[r]
        for dr in range(-R, R + 1):
            rr = r + dr
            if rr < 0 or rr >= H:
                continue
            w = half[dr + R]
            hrow = hd[rr]
            for c in range(W):
                orow[c] |= np.uint8(hrow[c] <= w)
    return out


def inflate(occupied: np.ndarray, radius_cells: float) -> np.ndarray:
    """Dilation of ``occupied`` (H, W) by a disk: a cell is set iff some occupied cell centre lies
    within ``radius_cells`` (Euclidean, inclusive) of its centre. Returns bool (H, W)."""
    radius = float(radius_cells)
    if not (0.0 <= radius < 60000.0):
        raise ValueError(f"radius_cells must be in [0, 60000), got {radius_cells}")
    occ = _as_u8(occupied)
    return _inflate(occ, radius).view(np.bool_)


def _as_u8(a) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 2:
        raise ValueError(f"expected a 2-D grid, got shape {a.shape}")
    if a.dtype == np.bool_:
        return np.ascontiguousarray(a).view(np.uint8)
    return np.ascontiguousarray(a != 0).view(np.uint8)


# ------------------------------------------------------------------------------------------
# Planning kernels (flat indices on a grid padded by one blocked cell: no bounds checks)
# ------------------------------------------------------------------------------------------
@njit(cache=True)
def _nearest_free(free, Wp, H, W, r0, c0):
    """Free cell nearest (Euclidean; ties: smaller flat index) to (r0, c0), by Chebyshev rings.
    Padded coordinates in and out; returns (flat, d2) or (-1, -1)."""
    best = -1
    best_d2 = -1
    kmax = max(H, W)
    for k in range(kmax + 1):
        if best >= 0 and k * k > best_d2:
            break  # every cell of ring k is at least k away
        for r in range(r0 - k, r0 + k + 1):
            if r < 1 or r > H:
                continue
            # top and bottom rows of the ring in full, the rows between at its two ends only
            step = 1 if (k == 0 or r == r0 - k or r == r0 + k) else 2 * k
            c = c0 - k
            while c <= c0 + k:
                if 1 <= c <= W:
                    i = r * Wp + c
                    if free[i]:
                        d2 = (r - r0) * (r - r0) + (c - c0) * (c - c0)
                        if best < 0 or d2 < best_d2 or (d2 == best_d2 and i < best):
                            best = i
                            best_d2 = d2
                c += step
    return best, best_d2


@njit(cache=True)
def _escape(free, Wp, H, W, sr, sc, d2):
    """Marks free (in place) the blocked cells reached from the blocked start (sr, sc) by steps
    that strictly decrease the octile distance to the nearest free cell; returns their count.
    d2: squared Euclidean distance from the start to the nearest free cell. Padded coordinates."""
    # Such a descent covers at most ~2.4 cells sideways per unit of distance it loses (the
    # smallest decrease of an octile value per step is sqrt(2) - 1), so it stays within Rw of the
    # start; the distances it reads are exact when computed on a window 3 Rw wide (the nearest
    # free cell of any cell within Rw lies inside it).
    dmin = int(math.ceil(math.sqrt(d2)))
    Rw = 3 * dmin + 3
    Rd = 3 * Rw
    r0 = max(1, sr - Rd)
    r1 = min(H, sr + Rd)
    c0 = max(1, sc - Rd)
    c1 = min(W, sc + Rd)
    h = r1 - r0 + 1
    w = c1 - c0 + 1
    # two-pass chamfer distance transform (3x3 mask, weights 1 and sqrt 2: exact octile distance
    # to the nearest free cell, obstacles ignored)
    dt = np.empty((h, w), dtype=np.float64)
    for i in range(h):
        base = (r0 + i) * Wp + c0
        for j in range(w):
            dt[i, j] = 0.0 if free[base + j] else np.inf
    for i in range(h):
        for j in range(w):
            d = dt[i, j]
            if d == 0.0:
                continue
            if j > 0:
                d = min(d, dt[i, j - 1] + 1.0)
            if i > 0:
                d = min(d, dt[i - 1, j] + 1.0)
                if j > 0:
                    d = min(d, dt[i - 1, j - 1] + SQRT2)
                if j < w - 1:
                    d = min(d, dt[i - 1, j + 1] + SQRT2)
            dt[i, j] = d
    for i in range(h - 1, -1, -1):
        for j in range(w - 1, -1, -1):
            d = dt[i, j]
            if d == 0.0:
                continue
            if j < w - 1:
                d = min(d, dt[i, j + 1] + 1.0)
            if i < h - 1:
                d = min(d, dt[i + 1, j] + 1.0)
                if j > 0:
                    d = min(d, dt[i + 1, j - 1] + SQRT2)
                if j < w - 1:
                    d = min(d, dt[i + 1, j + 1] + SQRT2)
            dt[i, j] = d
    # downhill flood from the start (a ridge, such as the middle of a wall, is never crossed)
    inE = np.zeros((h, w), dtype=np.uint8)
    stack = np.empty(h * w, dtype=np.int64)
    si = sr - r0
    sj = sc - c0
    inE[si, sj] = 1
    stack[0] = si * w + sj
    top = 1
    count = 1
    while top > 0:
        top -= 1
        ui = stack[top] // w
        uj = stack[top] - ui * w
        du = dt[ui, uj]
        for di in range(-1, 2):
            vi = ui + di
            if vi < 0 or vi >= h or abs(vi - si) > Rw:
                continue
            for dj in range(-1, 2):
                vj = uj + dj
                if vj < 0 or vj >= w or abs(vj - sj) > Rw or inE[vi, vj]:
                    continue
                dv = dt[vi, vj]
                if dv > 0.0 and dv < du - 1e-9:
                    inE[vi, vj] = 1
                    stack[top] = vi * w + vj
                    top += 1
                    count += 1
    for i in range(h):
        base = (r0 + i) * Wp + c0
        for j in range(w):
            if inE[i, j]:
                free[base + j] = 1
    return count


@njit(cache=True, inline="always")
def _push(v, seen, dist, queue, tail, layer):
    # BFS state in one byte (0 blocked, 1 free, 2 reached): one load per neighbour test
    seen[v] = 2
    dist[v] = layer
    queue[tail] = v
    return tail + 1


@njit(cache=True)
def _plan_kernel(obst, sr, sc, gr, gc):
    H, W = obst.shape
    Wp = W + 2
    N = (H + 2) * Wp
    free = np.zeros(N, dtype=np.uint8)
    for r in range(H):
        base = (r + 1) * Wp + 1
        for c in range(W):
            free[base + c] = 1 - obst[r, c]
    sr += 1
    sc += 1
    gr += 1
    gc += 1
    s = sr * Wp + sc
    empty = np.zeros((0, 2), dtype=np.int64)

    start_blocked = free[s] == 0
    if start_blocked:
        nf, d2 = _nearest_free(free, Wp, H, W, sr, sc)
        if nf < 0:  # nothing free anywhere: stay put
            path = np.empty((1, 2), dtype=np.int64)
            path[0, 0] = sr - 1
            path[0, 1] = sc - 1
            return path, sr - 1, sc - 1, 0, True
        _escape(free, Wp, H, W, sr, sc, d2)

    # 1. candidates: the free cells nearest to the goal (the goal itself when free), marked
    _, d2min = _nearest_free(free, Wp, H, W, gr, gc)
    mark = np.zeros(N, dtype=np.uint8)
    R = int(math.sqrt(d2min)) + 1
    for r in range(max(1, gr - R), min(H, gr + R) + 1):
        for c in range(max(1, gc - R), min(W, gc + R) + 1):
            if (r - gr) * (r - gr) + (c - gc) * (c - gc) == d2min and free[r * Wp + c]:
                mark[r * Wp + c] = 1

    # 2. reachability: 4-connected BFS from the start, stopping at the first candidate reached
    # (of equally near ones, the one fewest steps from the start)
    seen = free.copy()  # 0 blocked, 1 free, 2 reached by the BFS
    queue = np.empty(N, dtype=np.int32)
    d4 = np.empty(N, dtype=np.int32)  # BFS layer (4-connected steps from the start) where seen
    head = 0
    tail = 1
    queue[0] = s
    seen[s] = 2
    d4[s] = 0
    t = s
    found = mark[s] != 0
    floor4 = 0  # a lower bound of d4 on the cells the BFS did not reach (when it stopped early)
    while head < tail and not found:
        u = queue[head]
        head += 1
        floor4 = d4[u] + 1
        t0 = tail
        v = u - Wp
        if seen[v] == 1:
            tail = _push(v, seen, d4, queue, tail, floor4)
        v = u + Wp
        if seen[v] == 1:
            tail = _push(v, seen, d4, queue, tail, floor4)
        v = u - 1
        if seen[v] == 1:
            tail = _push(v, seen, d4, queue, tail, floor4)
        v = u + 1
        if seen[v] == 1:
            tail = _push(v, seen, d4, queue, tail, floor4)
        for i in range(t0, tail):  # candidates in push order
            if mark[queue[i]]:
                t = queue[i]
                found = True
                break
    if not found:
        # the start's component is fully flooded: its cells closest to the goal, and of those
        # the first in BFS order (a grid scan for the distance, then one over the queue)
        best_d2 = -1
        for r in range(1, H + 1):
            dr2 = (r - gr) * (r - gr)
            base = r * Wp
            for c in range(1, W + 1):
                if seen[base + c] == 2:
                    d2 = dr2 + (c - gc) * (c - gc)
                    if best_d2 < 0 or d2 < best_d2:
                        best_d2 = d2
        R = int(math.sqrt(best_d2)) + 1
        for r in range(max(1, gr - R), min(H, gr + R) + 1):
            for c in range(max(1, gc - R), min(W, gc + R) + 1):
                if (r - gr) * (r - gr) + (c - gc) * (c - gc) == best_d2 and seen[r * Wp + c] == 2:
                    mark[r * Wp + c] = 2
        for i in range(tail):
            if mark[queue[i]] == 2:
                t = queue[i]
                break
    # 3. 8-connected BFS layers from the start (no corner cutting), up to the target
    seen8 = free.copy()
    d8 = np.empty(N, dtype=np.int32)
    head = 0
    tail = 1
    queue[0] = s
    seen8[s] = 2
    d8[s] = 0
    floor8 = 0
    found = s == t
    while head < tail and not found:
        u = queue[head]
        head += 1
        floor8 = d8[u] + 1
        fn = free[u - Wp] != 0
        fs = free[u + Wp] != 0
        fw = free[u - 1] != 0
        fe = free[u + 1] != 0
        if seen8[u - Wp] == 1:
            tail = _push(u - Wp, seen8, d8, queue, tail, floor8)
        if seen8[u + Wp] == 1:
            tail = _push(u + Wp, seen8, d8, queue, tail, floor8)
        if seen8[u - 1] == 1:
            tail = _push(u - 1, seen8, d8, queue, tail, floor8)
        if seen8[u + 1] == 1:
            tail = _push(u + 1, seen8, d8, queue, tail, floor8)
        # diagonals only between two free orthogonals (no corner cutting)
        if fn and fw and seen8[u - Wp - 1] == 1:
            tail = _push(u - Wp - 1, seen8, d8, queue, tail, floor8)
        if fn and fe and seen8[u - Wp + 1] == 1:
            tail = _push(u - Wp + 1, seen8, d8, queue, tail, floor8)
        if fs and fw and seen8[u + Wp - 1] == 1:
            tail = _push(u + Wp - 1, seen8, d8, queue, tail, floor8)
        if fs and fe and seen8[u + Wp + 1] == 1:
            tail = _push(u + Wp + 1, seen8, d8, queue, tail, floor8)
        found = seen8[t] == 2

    # 4. A* from t back to s, with the BFS layers from the start as an obstacle-aware heuristic.
    # A path of a orthogonal and b diagonal steps has d4 <= a + 2b and d8 <= a + b, and its
    # length a + b sqrt 2 = (sqrt 2 - 1)(a + 2b) + (2 - sqrt 2)(a + b), so
    # h = (sqrt 2 - 1) d4 + (2 - sqrt 2) d8 is admissible; a step changes d4 by at most 1
    # (orthogonal) or 2 (diagonal) and d8 by at most 1, so h changes by at most the step's cost:
    # consistent. In open space it is the octile distance exactly, around walls it knows the
    # way (cells the BFS did not reach take its last layer + 1, a lower bound that keeps both
    # properties). Max with the octile distance (also consistent). Heap key f + TIE_EPS * h:
    # ties on f go to the smaller h (deeper nodes first; an exact (f, h) comparison misses ties
    # whose g differ by rounding and expands twice as many nodes).
    g = np.full(N, np.inf)
    parent = np.empty(N, dtype=np.int32)
    closed = np.zeros(N, dtype=np.uint8)
    # a push is a strict decrease of g[v] from an expanded neighbour: at most 8 per node. Sized
    # for that bound (pages are only touched as used) rather than grown: reassigning the heap
    # arrays inside the loop doubled its cost
    keys = np.empty(8 * N + 1, dtype=np.float64)
    nodes = np.empty(8 * N + 1, dtype=np.int32)
    g[t] = 0.0
    parent[t] = -1
    keys[0] = 0.0
    nodes[0] = t
    n = 1
    expanded = 0
    DR = np.array([-1, 1, 0, 0, -1, -1, 1, 1])
    DC = np.array([0, 0, -1, 1, -1, 1, -1, 1])
    OFF = DR * Wp + DC
    while n > 0:
        _, u = heap_pop(keys, nodes, n)
        n -= 1
        if closed[u]:
            continue  # stale entry (lazy deletion)
        closed[u] = 1
        expanded += 1
        if u == s:
            break
        ur = u // Wp
        uc = u - ur * Wp
        gu = g[u]
        for k in range(8):
            v = u + OFF[k]
            if free[v] == 0 or closed[v] != 0:
                continue
            if k >= 4:
                if free[u + DR[k] * Wp] == 0 or free[u + DC[k]] == 0:
                    continue  # no corner cutting
                gv = gu + SQRT2
            else:
                gv = gu + 1.0
            if gv < g[v]:
                g[v] = gv
                parent[v] = u
                dx = abs(uc + DC[k] - sc)
                dy = abs(ur + DR[k] - sr)
                h = (dx + dy) + (SQRT2 - 2.0) * min(dx, dy)
                a4 = d4[v] if seen[v] == 2 else floor4
                a8 = d8[v] if seen8[v] == 2 else floor8
                hb = (SQRT2 - 1.0) * a4 + (2.0 - SQRT2) * a8
                if hb > h:
                    h = hb
                heap_push(keys, nodes, n, gv + h + TIE_EPS * h, v)
                n += 1

    tr = t // Wp
    tc = t - tr * Wp
    if not closed[s]:  # cannot happen (t is reachable from s); keep the kernel total
        return empty, tr - 1, tc - 1, expanded, start_blocked
    m = 0
    v = s
    while v != -1:
        m += 1
        v = parent[v]
    path = np.empty((m, 2), dtype=np.int64)
    v = s
    for i in range(m):
        vr = v // Wp
        path[i, 0] = vr - 1
        path[i, 1] = v - vr * Wp - 1
        v = parent[v]
    return path, tr - 1, tc - 1, expanded, start_blocked


# ------------------------------------------------------------------------------------------
# Public API
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlanResult:
    """``path``: (N, 2) int64 cells from the start to ``target`` inclusive (N >= 1).
    ``reached_goal``: the target is the (clamped) goal cell. ``target``: the cell planned to.
    ``length_cells``: octile length of the path (n_orthogonal + sqrt(2) n_diagonal).
    ``start_blocked``: the start was inside an obstacle (escape rule of the module docstring).
    ``expanded``: A* node expansions (diagnostics)."""

    path: np.ndarray
    reached_goal: bool
    target: tuple[int, int]
    length_cells: float
    start_blocked: bool
    expanded: int

    def length_m(self, resolution: float) -> float:
        """Path length in metres for cells of ``resolution`` metres."""
        return self.length_cells * float(resolution)


def path_length(path: np.ndarray) -> float:
    """Octile length of an 8-connected cell path (exact count of straight and diagonal steps)."""
    path = np.asarray(path)
    if len(path) < 2:
        return 0.0
    d = np.abs(np.diff(path, axis=0)).sum(axis=1)
    n_diag = int(np.count_nonzero(d == 2))
    return float((len(d) - n_diag) + SQRT2 * n_diag)


def plan(obstacles: np.ndarray, start, goal) -> PlanResult:
    """Shortest 8-connected path on the free cells of ``obstacles`` (bool (H, W), True = blocked,
    typically ``inflate(map[22] > 0, r)``) from ``start`` to ``goal`` ((r, c) cells).

    A goal outside the grid is clamped onto it. A blocked or unreachable goal gives the path to
    the reachable cell closest (Euclidean) to it; a blocked start escapes downhill as in the
    module docstring."""
    obst = _as_u8(obstacles)
    H, W = obst.shape
    sr, sc = int(start[0]), int(start[1])
    if not (0 <= sr < H and 0 <= sc < W):
        raise ValueError(f"start {tuple(start)} outside the {H}x{W} grid")
    gr = min(max(int(goal[0]), 0), H - 1)
    gc = min(max(int(goal[1]), 0), W - 1)
    path, tr, tc, expanded, start_blocked = _plan_kernel(obst, sr, sc, gr, gc)
    return PlanResult(
        path=path,
        reached_goal=bool(tr == gr and tc == gc),
        target=(int(tr), int(tc)),
        length_cells=path_length(path),
        start_blocked=bool(start_blocked),
        expanded=int(expanded),
    )
