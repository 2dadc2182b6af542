"""local_goal_cell, line_of_sight, and the episodic polar conversion against polar_goal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beyond.planning import cell_to_polar, episodic_polar, inflate, line_of_sight, local_goal_cell, plan
from beyond.sim.geometry import episodic_gps, forward_vector, polar_goal, wrap_angle


# ------------------------------------------------------------------------------------------
# local goal along the path
# ------------------------------------------------------------------------------------------
def test_local_goal_arc_length():
    straight = np.array([[5, c] for c in range(5, 40)])
    assert local_goal_cell(straight, 10) == (5, 15)
    assert local_goal_cell(straight, 9.5) == (5, 15)  # first cell at >= the distance
    assert local_goal_cell(straight, 0) == (5, 5)
    assert local_goal_cell(straight, 1000) == (5, 39)  # shorter path: its end
    diag = np.array([[i, i] for i in range(20)])
    assert local_goal_cell(diag, 10) == (8, 8)  # 7 sqrt 2 = 9.9 < 10 <= 8 sqrt 2
    assert local_goal_cell(diag, 7 * math.sqrt(2)) == (7, 7)
    assert local_goal_cell(np.array([[3, 4]]), 20) == (3, 4)
    # mixed: arc length is the sum of 1 / sqrt 2 steps
    mixed = np.array([[0, 0], [0, 1], [1, 2], [2, 3], [2, 4], [2, 5]])
    arc = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(mixed, axis=0).T))])
    for d in np.linspace(0, 7, 29):
        i = min(int(np.argmax(arc >= d - 1e-9)) if (arc >= d - 1e-9).any() else len(mixed) - 1, len(mixed) - 1)
        assert local_goal_cell(mixed, d) == tuple(mixed[i])
    with pytest.raises(ValueError):
        local_goal_cell(np.zeros((0, 2), int), 5)


def test_local_goal_line_of_sight_around_a_corner():
    occ = np.zeros((60, 60), dtype=bool)
    occ[0:40, 20:24] = True  # a wall to go around
    obst = inflate(occ, 2.0)
    res = plan(obst, (10, 10), (10, 35))
    free = ~obst
    far = local_goal_cell(res.path, 40)
    seen = local_goal_cell(res.path, 40, free)
    idx = {tuple(p): i for i, p in enumerate(res.path)}
    assert idx[seen] <= idx[far]
    assert line_of_sight(free, res.path[0], seen)
    # the wall hides the cell 40 cells along (seen 30 < far 37 path cells when written), and the
    # local goal is the farthest visible cell: the next path cell is hidden
    assert idx[seen] < idx[far]
    assert not line_of_sight(free, res.path[0], far)
    assert not line_of_sight(free, res.path[0], res.path[idx[seen] + 1])
    assert idx[seen] > 5
    # in the open, line of sight changes nothing
    straight = np.array([[30, c] for c in range(30, 55)])
    assert local_goal_cell(straight, 12, np.ones((60, 60), bool)) == local_goal_cell(straight, 12)


def _sampled_cells(a, b, n=2000):
    """Cells the segment between the centres of a and b passes through: dense samples, plus the
    points where it crosses cell boundaries nudged both ways across the segment (so that both
    side cells count where it runs exactly through a corner)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    d = b - a
    nrm = np.array([-d[1], d[0]]) / max(np.hypot(*d), 1e-12)
    ts = [np.linspace(0, 1, n)]
    for k in range(2):
        if d[k] != 0:
            lines = np.arange(min(a[k], b[k]) - 0.5, max(a[k], b[k]) + 0.5)
            t = (lines - a[k]) / d[k]
            ts.append(t[(t >= 0) & (t <= 1)])
    pts = [a + t[:, None] * d for t in ts]
    pts = np.concatenate(pts + [p + o * nrm for p in pts[1:] for o in (1e-6, -1e-6)])
    return {(int(p[0]), int(p[1])) for p in np.floor(pts + 0.5).astype(int)}


def test_line_of_sight_against_sampling():
    rng = np.random.default_rng(0)
    n_true = n_false = 0
    for _ in range(300):
        free = rng.random((30, 30)) > 0.08
        a, b = rng.integers(0, 30, size=(2, 2))
        if not free[tuple(a)]:
            continue
        cells = _sampled_cells(a, b)
        cells = {c for c in cells if 0 <= c[0] < 30 and 0 <= c[1] < 30}
        expect = all(free[c] for c in cells)
        assert line_of_sight(free, a, b) == expect, (a, b)
        n_true += expect
        n_false += not expect
    assert n_true > 20 and n_false > 20
    # exactly through a corner: both side cells count
    free = np.ones((5, 5), bool)
    free[0, 1] = False
    assert not line_of_sight(free, (0, 0), (1, 1)) and line_of_sight(free, (1, 0), (2, 1))
    # a blocked start: the leading blocked run is allowed, a later blocked cell is not
    free = np.ones((1, 10), bool)
    free[0, :3] = False
    assert line_of_sight(free, (0, 0), (0, 9))
    free[0, 6] = False
    assert not line_of_sight(free, (0, 0), (0, 9))


# ------------------------------------------------------------------------------------------
# polar conversion
# ------------------------------------------------------------------------------------------
def _right_vector(yaw):
    fx, fz = forward_vector(yaw)
    return -fz, fx  # as in episodic_gps


def _episodic_to_world(start_xz, start_yaw, fr):
    fx, fz = forward_vector(start_yaw)
    rx, rz = _right_vector(start_yaw)
    return start_xz[0] + fr[0] * fx + fr[1] * rx, start_xz[1] + fr[0] * fz + fr[1] * rz


def test_episodic_polar_matches_polar_goal():
    rng = np.random.default_rng(1)
    quadrants = set()
    for _ in range(2000):
        start_xz = rng.uniform(-20, 20, size=2)
        start_yaw = rng.uniform(-math.pi, math.pi)
        agent_fr = rng.uniform(-8, 8, size=2)
        goal_fr = agent_fr + rng.uniform(-6, 6, size=2)
        compass = rng.uniform(-math.pi, math.pi)
        agent_xz = _episodic_to_world(start_xz, start_yaw, agent_fr)
        goal_xz = _episodic_to_world(start_xz, start_yaw, goal_fr)
        np.testing.assert_allclose(episodic_gps(start_xz, start_yaw, agent_xz), agent_fr, atol=1e-4)
        ref = polar_goal(agent_xz, start_yaw + compass, goal_xz)
        got = episodic_polar(agent_fr, compass, goal_fr)
        assert got.dtype == np.float32 and got.shape == (2,)
        assert got[0] == pytest.approx(ref[0], abs=1e-4)
        assert abs(wrap_angle(float(got[1]) - float(ref[1]))) < 1e-4
        quadrants.add((ref[1] > 0, abs(ref[1]) > math.pi / 2))
    assert len(quadrants) == 4
    # by hand: ahead, to the left (negative right), behind-right
    np.testing.assert_allclose(episodic_polar((0, 0), 0.0, (2, 0)), [2, 0], atol=1e-6)
    np.testing.assert_allclose(episodic_polar((0, 0), 0.0, (0, -1)), [1, math.pi / 2], atol=1e-6)
    np.testing.assert_allclose(episodic_polar((0, 0), math.pi / 2, (0, -1)), [1, 0], atol=1e-6)
    np.testing.assert_allclose(episodic_polar((1, 1), 0.0, (0, 2)), [math.sqrt(2), -3 * math.pi / 4], atol=1e-6)
    np.testing.assert_array_equal(episodic_polar((1, 2), 0.3, (1, 2)), [0, 0])


@pytest.mark.parametrize("row_axis,col_axis", [((-1, 0), (0, 1)), ((0, 1), (1, 0)), ((1, 0), (0, -1))])
def test_cell_to_polar(row_axis, col_axis):
    rng = np.random.default_rng(2)
    ra, ca = np.array(row_axis, float), np.array(col_axis, float)
    origin = np.array([256.0, 256.0])  # cell of the episode start (any: only differences matter)
    for _ in range(200):
        cell = rng.integers(0, 512, size=2)
        agent_cell = rng.uniform(0, 512, size=2)
        compass = rng.uniform(-math.pi, math.pi)
        to_ep = lambda rc: 0.05 * ((rc[0] - origin[0]) * ra + (rc[1] - origin[1]) * ca)  # noqa: E731
        ref = episodic_polar(to_ep(agent_cell), compass, to_ep(cell))
        got = cell_to_polar(cell, agent_cell, compass, 0.05, row_axis=row_axis, col_axis=col_axis)
        np.testing.assert_allclose(got, ref, atol=1e-4)
    with pytest.raises(ValueError):
        cell_to_polar((0, 0), (1, 1), 0.0, 0.05, row_axis=(1, 0), col_axis=(1, 0))
