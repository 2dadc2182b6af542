"""The local goal: a point some distance along the A* path, in episodic polar coordinates.

Episodic frame (Habitat GPS+compass): gps = [metres forward, metres right] of the episode start,
compass = yaw since the start, positive = turned left. Pointgoal [rho, phi]: distance and angle
to the goal from the agent's heading, phi positive = goal to the left (``beyond.sim.geometry.polar``,
where ``episodic_polar`` is defined; it is re-exported here).
"""

from __future__ import annotations


import numpy as np
from numba import njit

from beyond.sim.geometry import episodic_polar

__all__ = ["local_goal_cell", "line_of_sight", "episodic_polar", "cell_to_polar"]


@njit(cache=True)
def _los(free, r0, c0, r1, c1):
    # Supercover walk between the two cell centres: every cell the segment touches, both side
    # cells where it passes exactly through a corner. Blocked cells are allowed only in a leading
    # run from the start (the agent may stand inside the inflation, see astar's escape rule).
    H, W = free.shape
    dr = r1 - r0
    dc = c1 - c0
    nr = abs(dr)
    nc = abs(dc)
    sr = 1 if dr > 0 else -1
    sc = 1 if dc > 0 else -1
    r = r0
    c = c0
    leading = True
    if free[r, c]:
        leading = False
    ir = 0
    ic = 0
    while ir < nr or ic < nc:
        a = (1 + 2 * ir) * nc  # compare the parameters of the next row / column boundary crossings
        b = (1 + 2 * ic) * nr
        if a == b:
            for k in range(2):
                rr = r + sr if k == 0 else r
                cc = c if k == 0 else c + sc
                if 0 <= rr < H and 0 <= cc < W and free[rr, cc]:
                    leading = False
                elif not leading:
                    return False
            r += sr
            c += sc
            ir += 1
            ic += 1
        elif a < b:
            r += sr
            ir += 1
        else:
            c += sc
            ic += 1
        if free[r, c]:
            leading = False
        elif not leading:
            return False
    return True


def line_of_sight(free: np.ndarray, a, b) -> bool:
    """Whether the straight segment between the centres of cells ``a`` and ``b`` crosses only free
    cells of ``free`` (bool (H, W), True = free); a leading run of blocked cells from ``a`` is
    allowed (the agent standing inside an inflated obstacle)."""
    free = np.ascontiguousarray(free, dtype=np.bool_)
    H, W = free.shape
    for p in (a, b):
        if not (0 <= int(p[0]) < H and 0 <= int(p[1]) < W):
            raise ValueError(f"cell {tuple(p)} outside the {H}x{W} grid")
    return bool(_los(free, int(a[0]), int(a[1]), int(b[0]), int(b[1])))


def local_goal_cell(path: np.ndarray, distance_cells: float, free: np.ndarray | None = None) -> tuple[int, int]:
    """The first path cell at arc length >= ``distance_cells`` from ``path[0]`` (steps of 1 or
    sqrt(2)), or the path's end if the path is shorter.

    With ``free`` (bool (H, W), True = free, e.g. ``~obstacles``), the farthest path cell up to
    that one in straight line of sight from the start (``line_of_sight``) instead, so that a
    local planner heading straight at it does not cut the corner the path goes around."""
    path = np.asarray(path)
    if path.ndim != 2 or path.shape[1] != 2 or len(path) == 0:
        raise ValueError(f"path must be a non-empty (N, 2) array, got shape {path.shape}")
    steps = np.hypot(*np.diff(path, axis=0).T.astype(np.float64)) if len(path) > 1 else np.zeros(0)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    i = int(np.searchsorted(arc, float(distance_cells) - 1e-9, side="left"))
    i = min(i, len(path) - 1)
    if free is not None and i > 1:
        free = np.ascontiguousarray(free, dtype=np.bool_)
        r0, c0 = int(path[0, 0]), int(path[0, 1])
        for j in range(i, 0, -1):
            if _los(free, r0, c0, int(path[j, 0]), int(path[j, 1])):
                i = j
                break
        else:
            i = 1  # always 8-adjacent and passable along the path
    return int(path[i, 0]), int(path[i, 1])


def cell_to_polar(cell, agent_cell, agent_compass: float, resolution: float, *, row_axis, col_axis) -> np.ndarray:
    """``episodic_polar`` to a map cell from the agent's (possibly fractional) map cell.

    The map's axes convention stays the mapping module's: ``row_axis`` / ``col_axis`` are the
    episodic (forward, right) unit displacements of +1 row / +1 column (orthonormal, either
    handedness); ``resolution`` metres per cell. Only the displacement matters, so no origin."""
    ra = np.asarray(row_axis, dtype=np.float64).reshape(2)
    ca = np.asarray(col_axis, dtype=np.float64).reshape(2)
    if abs(ra @ ra - 1) > 1e-6 or abs(ca @ ca - 1) > 1e-6 or abs(ra @ ca) > 1e-6:
        raise ValueError(f"row_axis {ra} and col_axis {ca} must be orthonormal")
    d = (float(cell[0]) - float(agent_cell[0])) * ra + (float(cell[1]) - float(agent_cell[1])) * ca
    return episodic_polar((0.0, 0.0), agent_compass, d * float(resolution))
