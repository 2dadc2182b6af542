"""SemanticMap: projection geometry on analytic frames, accuracy against the simulator's ground
truth, shifting on a long walk, the crop and input checking."""

import math

import numpy as np
import pytest

from beyond.mapping import AGENT, OBSTACLE, OCCUPIED, TRAJECTORY, MapConfig, SemanticMap
from beyond.sim.assets import build_assets
from beyond.sim.builder import SceneBuilder
from beyond.sim.config import EnvConfig, EpisodeConfig, SensorConfig
from beyond.sim.dataset import ObjectNavDataset, ObjectNavEpisode, goals_key
from beyond.sim.env import ObjectNavEnv
from beyond.sim.episodes import generate_dataset
from beyond.sim.geometry import forward_vector, yaw_to_quaternion
from beyond.sim.goals import category_goals
from beyond.sim.oracle import GreedyOracle
from beyond.sim.topdown import footprint_raster

W, H, HFOV = 640, 480, 79.0
F = (W / 2) / math.tan(math.radians(HFOV) / 2)
XC = (np.arange(W) + 0.5 - W / 2) / F  # right, per metre of z-depth
YC = (H / 2 - np.arange(H) - 0.5) / F  # up
RES, CENTRE = 0.05, 256
PICTURE, SOFA, TV, CUSHION = 2, 5, 13, 4


# ------------------------------------------------------------------------------------------
# analytic frames
# ------------------------------------------------------------------------------------------
def normalise(z):
    """Metric z-depth -> the sensor's normalised depth (0: nearer than 0.5 m or none, 1: >= 5 m)."""
    z = np.where(np.isfinite(z) & (z > 0), z, np.inf)
    return ((np.clip(z, 0.5, 5.0) - 0.5) / 4.5).astype(np.float32)


def wall_depth(distance, pitch=0.0):
    """z-depth of a vertical fronto-parallel wall ``distance`` m ahead (level), camera pitched."""
    ahead = math.cos(pitch) - YC * math.sin(pitch)  # level distance per metre of z
    z = np.where(ahead > 1e-9, distance / np.maximum(ahead, 1e-9), np.inf)
    return np.repeat(z[:, None], W, axis=1)


def heights(z, pitch=0.0):
    return 0.88 + z * (math.sin(pitch) + YC[:, None] * math.cos(pitch))


def nearest(x):
    """Nearest cell index of x / RES (halves up), asserting x is not at a cell boundary."""
    q = np.asarray(x) / RES
    assert np.all(np.abs(q - np.floor(q) - 0.5) > 1e-6), "test point on a cell boundary"
    return np.floor(q + 0.5).astype(int)


def cells(forward, right):
    """The cells of episodic points with the map at its initial origin: row = 256 - fwd, col = 256 + right."""
    return set(zip((CENTRE - nearest(forward)).tolist(), (CENTRE + nearest(right)).tolist()))


def on(plane):
    return set(map(tuple, np.argwhere(plane).tolist()))


def wall_points(distance, compass, gf, gr, b):
    """Episodic points of the wall at lateral offsets b (camera right), written out per heading."""
    return {
        0.0: (gf + distance + 0 * b, gr + b),
        90.0: (gf + b, gr - distance + 0 * b),  # turned left: camera forward = episodic -right
        180.0: (gf - distance + 0 * b, gr - b),
        -90.0: (gf - b, gr + distance + 0 * b),
    }[compass]


# ------------------------------------------------------------------------------------------
# projection geometry
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("gps", [(0.0, 0.0), (1.3, -0.7)])
@pytest.mark.parametrize("compass", [0.0, 90.0, 180.0, -90.0])
def test_wall_lands_in_obstacle_channel(compass, gps):
    d = 2.013
    m = SemanticMap()
    labels = np.full((H, W), -1, dtype=np.int32)
    m.update(normalise(wall_depth(d)), labels, np.array(gps, np.float32), np.array([math.radians(compass)]))
    expected = cells(*wall_points(d, compass, gps[0], gps[1], d * XC))
    assert on(m.grid[OBSTACLE]) == expected
    assert on(m.grid[OCCUPIED]) == expected
    assert m.grid[1:OCCUPIED].sum() == 0
    agent = next(iter(cells(np.array([gps[0]]), np.array([gps[1]]))))
    assert m.agent_cell() == agent
    assert on(m.grid[AGENT]) == {agent} and on(m.grid[TRAJECTORY]) == {agent}
    # the map's own conversions agree with the convention
    fw, rt = m.cell_to_episodic(*agent)
    assert (fw, rt) == pytest.approx((nearest(gps[0]) * RES, nearest(gps[1]) * RES))


def test_labelled_block_goes_to_its_channel_and_occupied():
    d = 2.013
    labels = np.full((H, W), -1, dtype=np.int32)
    labels[:, 300:400] = SOFA
    m = SemanticMap()
    m.update(normalise(wall_depth(d)), labels[..., None], [0.0, 0.0], [0.0])
    inside = np.zeros(W, bool)
    inside[300:400] = True
    assert on(m.grid[SOFA + 1]) == cells(d + 0 * XC[inside], d * XC[inside])
    assert on(m.grid[OBSTACLE]) == cells(d + 0 * XC[~inside], d * XC[~inside])
    assert on(m.grid[OCCUPIED]) == on(m.grid[OBSTACLE]) | on(m.grid[SOFA + 1])
    assert m.grid[[k for k in range(1, OCCUPIED) if k != SOFA + 1]].sum() == 0


def test_floor_and_ceiling_are_dropped():
    y = YC[:, None] + 0 * XC[None, :]
    z = np.where(y < 0, 0.88 / np.maximum(-y, 1e-9), (2.6 - 0.88) / np.maximum(y, 1e-9))
    m = SemanticMap()
    m.update(normalise(z), np.full((H, W), -1, np.int32), [0.0, 0.0], [0.0])
    assert m.grid[:OCCUPIED + 1].sum() == 0
    assert m.explored.sum() > 1000  # the floor was seen
    # the same with labels: a category on the floor or the ceiling is dropped too
    m.update(normalise(z), np.full((H, W), CUSHION, np.int32), [0.0, 0.0], [0.0])
    assert m.grid[:OCCUPIED + 1].sum() == 0


def test_explored_max_depth_limits_explored_only():
    """Floor and a wall at 3 m: with explored_max_depth 2 m the farther floor and the wall are
    still drawn (obstacles) but only points within 2 m of z-depth mark ``explored``."""
    d = 3.013
    y = YC[:, None] + 0 * XC[None, :]
    floor = np.where(y < 0, 0.88 / np.maximum(-y, 1e-9), np.inf)
    z = np.minimum(floor, wall_depth(d))
    depth, labels = normalise(z), np.full((H, W), -1, np.int32)
    full, near = SemanticMap(), SemanticMap(MapConfig(explored_max_depth=2.0))
    for m in (full, near):
        m.update(depth, labels, [0.0, 0.0], [0.0])
    assert np.array_equal(full.grid, near.grid)  # the map itself is the same
    ahead = (CENTRE - np.argwhere(full.explored)[:, 0]) * RES
    assert ahead.max() == pytest.approx(d, abs=RES)  # the wall's cells are explored without the limit
    kept = (CENTRE - np.argwhere(near.explored)[:, 0]) * RES
    assert 1.6 < kept.max() <= 2.0 + RES and near.explored.sum() < full.explored.sum()
    assert not (near.explored & ~full.explored).any()


def test_height_band():
    d = 3.013
    z = wall_depth(d)
    h = heights(z)
    labels = np.full((H, W), -1, np.int32)
    labels[(h > 1.3) & (h < 1.7)] = PICTURE  # above the camera: kept
    labels[(h > 2.0) & (h < 2.25)] = TV  # above obstacle_max_height (1.9), below max_height (2.3): kept
    labels[h > 2.35] = CUSHION  # above max_height: dropped
    m = SemanticMap()
    m.update(normalise(z), labels, [0.0, 0.0], [0.0])
    row = {CENTRE - nearest(d)}
    for k in (PICTURE, TV):
        assert m.grid[k + 1].sum() > 100
        assert {r for r, _ in on(m.grid[k + 1])} == row
    assert m.grid[CUSHION + 1].sum() == 0
    # unlabelled points are kept from min_height (0.04) to obstacle_max_height (1.9) only
    for lo, hi, kept in ((0.0, 0.035, False), (0.045, 1.89, True), (1.91, 2.29, False), (2.31, 3.0, False)):
        zz = np.where((h > lo) & (h < hi), z, np.inf)
        m = SemanticMap()
        m.update(normalise(zz), np.full((H, W), -1, np.int32), [0.0, 0.0], [0.0])
        assert (m.grid[OBSTACLE].sum() > 0) == kept, (lo, hi)


def test_pitched_camera():
    pitch = -math.radians(30)
    d = 2.013
    z = wall_depth(d, pitch)
    h = heights(z, pitch)
    m = SemanticMap()
    m.update(normalise(z), np.full((H, W), -1, np.int32), [0.0, 0.0], [0.0], pitch=pitch)
    band = (h >= MapConfig().min_height) & (h <= 1.9) & (z > 0.5) & (z < 5.0)
    right = (z * XC[None, :])[band]
    assert on(m.grid[OBSTACLE]) == cells(d + 0 * right, right)
    # a level frame of the same depths would put the wall elsewhere: pitch is really used
    m2 = SemanticMap()
    m2.update(normalise(z), np.full((H, W), -1, np.int32), [0.0, 0.0], [0.0])
    assert on(m2.grid[OBSTACLE]) != on(m.grid[OBSTACLE])


def test_depth_end_values_are_dropped():
    m = SemanticMap()
    for value in (0.0, 1.0):
        m.update(np.full((H, W), value, np.float32), np.full((H, W), SOFA, np.int32), [0.0, 0.0], [0.0])
    assert m.grid[:OCCUPIED + 1].sum() == 0 and m.explored.sum() == 0


def test_shift_keeps_world_positions_and_trajectory():
    cfg = MapConfig(size=64, crop=32, edge_margin=16)
    m = SemanticMap(cfg)
    labels = np.full((H, W), -1, np.int32)
    m.update(normalise(wall_depth(1.013)), labels, [0.0, 0.0], [0.0])
    before = {m.cell_to_episodic(r, c) for r, c in on(m.grid[OBSTACLE])}
    before_explored = {m.cell_to_episodic(r, c) for r, c in on(m.explored)}
    assert m.num_shifts == 0
    # 0.9 m forward: row 32 - 18 = 14 < edge_margin -> recentre; looking back (nothing in range)
    m.update(np.zeros((H, W), np.float32), labels, [0.9, 0.0], [math.pi])
    assert m.num_shifts == 1 and m.agent_cell() == (32, 32) and m.origin == (50, 32)
    after = {m.cell_to_episodic(r, c) for r, c in on(m.grid[OBSTACLE])}
    assert {(round(f, 6), round(r, 6)) for f, r in after} == {(round(f, 6), round(r, 6)) for f, r in before}
    assert {m.cell_to_episodic(r, c) for r, c in on(m.explored)} == before_explored
    # trajectory: every cell from the start to here (it is straight along forward), once
    traj = np.array(sorted(m.cell_to_episodic(r, c) for r, c in on(m.grid[TRAJECTORY])))
    assert traj == pytest.approx(np.array([(k * RES, 0.0) for k in range(19)]))
    assert on(m.grid[AGENT]) == {(32, 32)}
    # a further shift sideways: content moves off the far side, the rest stays put
    m.update(np.zeros((H, W), np.float32), labels, [0.9, -1.0], [0.0])
    assert m.num_shifts == 2 and m.origin == (50, 52)
    kept = {(round(f, 6), round(r, 6)) for f, r in before if -1.0 - 32 * RES <= r < -1.0 + 32 * RES}
    after = {(round(f, 6), round(r, 6)) for f, r in (m.cell_to_episodic(r, c) for r, c in on(m.grid[OBSTACLE]))}
    assert after == kept and len(kept) > 0


def test_random_walk_shifts_in_every_direction():
    """Small map shifting often (all four directions) vs a big map that never shifts, same frames:
    every set cell of the small map is set at the same episodic position on the big one, and each
    frame's own cells are all on the small map right after its update."""
    rng = np.random.default_rng(0)
    small = SemanticMap(MapConfig(size=64, crop=32, edge_margin=16))
    big_cfg = MapConfig(size=512, edge_margin=0)
    big, fresh = SemanticMap(big_cfg), SemanticMap(big_cfg)
    g = np.zeros(2)
    directions = set()
    for _ in range(80):
        g = np.clip(g + rng.uniform(-0.6, 0.6, 2), -8, 8)
        compass = np.array([rng.uniform(-math.pi, math.pi)])
        # walls within 0.75 m (15 cells < edge_margin): no return can fall off the small map
        z = wall_depth(rng.uniform(0.55, 0.75))
        labels = np.full((H, W), -1, np.int32)
        labels[:, int(rng.integers(0, W - 50)):][:, :50] = int(rng.integers(0, 21))
        before = small.origin
        fresh.reset()
        for m in (small, big, fresh):
            m.update(normalise(z), labels, g, compass)
        dr, dc = small.origin[0] - before[0], small.origin[1] - before[1]
        directions |= {("down" if dr > 0 else "up") if dr else None, ("right" if dc > 0 else "left") if dc else None}
        orow, ocol = big.origin[0] - small.origin[0], big.origin[1] - small.origin[1]
        k, r, c = np.nonzero(small.grid[:AGENT])
        assert big.grid[k, r + orow, c + ocol].all()
        k, r, c = np.nonzero(fresh.grid[:TRAJECTORY])
        assert (r - orow).min() >= 0 and (c - ocol).min() >= 0
        assert small.grid[k, r - orow, c - ocol].all()
        assert small.agent_cell() == (big.agent_cell()[0] - orow, big.agent_cell()[1] - ocol)
    assert directions >= {"up", "down", "left", "right"} and small.num_shifts >= 8 and big.num_shifts == 0


def test_episodic_cell_roundtrip():
    m = SemanticMap()
    rows, cols = np.mgrid[0:512:7, 0:512:11]
    fw, rt = m.cell_to_episodic(rows, cols)
    r2, c2 = m.episodic_to_cell(fw, rt)
    assert np.array_equal(r2, rows) and np.array_equal(c2, cols)
    assert m.episodic_to_cell(1.0, 0.5) == (236, 266)  # forward is up (smaller rows), right is right


# ------------------------------------------------------------------------------------------
# crop and errors
# ------------------------------------------------------------------------------------------
def test_crop_centred_on_agent():
    m = SemanticMap()
    m.grid[3] = np.arange(512)[:, None] % 7 + np.arange(512)[None, :] % 5  # a pattern to locate
    m.update(np.zeros((H, W), np.float32), None, [0.5, 0.25], [0.3])
    r, c = m.agent_cell()
    assert (r, c) == (246, 261)
    crop = m.crop()
    assert crop.shape == (25, 256, 256) and crop.dtype == np.uint8
    assert np.array_equal(crop, m.grid[:, r - 128:r + 128, c - 128:c + 128])
    assert crop[AGENT, 128, 128] == 1 and crop[AGENT].sum() == 1


def test_crop_zero_pads_off_the_map():
    cfg = MapConfig(size=64, crop=48, edge_margin=4)
    m = SemanticMap(cfg)
    m.update(np.zeros((H, W), np.float32), None, [1.2, -1.0], [0.0])  # row 8, col 12: no shift
    assert m.num_shifts == 0 and m.agent_cell() == (8, 12)
    m.grid[0] = 1
    crop = m.crop()
    assert crop.shape == (25, 48, 48)
    assert crop[0, :16].sum() == 0 and crop[0, :, :12].sum() == 0  # rows -16..-1 and cols -12..-1
    assert np.all(crop[0, 16:, 12:] == 1)
    assert crop[AGENT, 24, 24] == 1
    out = np.full((25, 48, 48), 7, np.float32)
    assert m.crop(out=out) is out and np.array_equal(out, crop)


def _good():
    return dict(depth=np.full((H, W, 1), 0.3, np.float32), labels=np.full((H, W), -1, np.int32),
                gps=np.zeros(2, np.float32), compass=np.zeros(1, np.float32))


def _bad_cases():
    nan = np.full((H, W), 0.3, np.float32)
    nan[10, 20] = np.nan
    inf = np.full((H, W), 0.3, np.float32)
    inf[5, 5] = np.inf
    lab21 = np.full((H, W), -1, np.int32)
    lab21[1, 2] = 21
    return {
        "depth 2 channels": dict(depth=np.zeros((H, W, 2), np.float32)),
        "depth 1-D": dict(depth=np.zeros(W, np.float32)),
        "depth NaN": dict(depth=nan),
        "depth inf": dict(depth=inf),
        "depth in metres": dict(depth=np.full((H, W), 2.5, np.float32)),
        "depth negative": dict(depth=np.full((H, W), -0.1, np.float32)),
        "depth integer": dict(depth=np.zeros((H, W), np.int32)),
        "labels shape": dict(labels=np.full((H, W - 1), -1, np.int32)),
        "labels 21": dict(labels=lab21),
        "labels -2": dict(labels=np.full((H, W), -2, np.int32)),
        "labels float": dict(labels=np.zeros((H, W), np.float32)),
        "gps shape": dict(gps=np.zeros(3)),
        "gps NaN": dict(gps=np.array([0.0, np.nan])),
        "gps absurd": dict(gps=np.array([0.0, 1e6])),
        "compass inf": dict(compass=np.array([np.inf])),
        "compass shape": dict(compass=np.zeros(2)),
        "pitch too steep": dict(pitch=1.6),
        "pitch": dict(pitch=float("nan")),
    }


@pytest.mark.parametrize("case", list(_bad_cases()))
def test_bad_input_raises_before_touching_the_map(case):
    m = SemanticMap()
    g = _good()
    g["gps"] = np.array([0.3, 0.1])
    m.update(**g)
    grid, explored, pose = m.grid.copy(), m.explored.copy(), m.pose
    args = _good()
    args["gps"] = np.array([12.0, 0.0])  # would shift the map if it got that far
    args.update(_bad_cases()[case])
    with pytest.raises(ValueError):
        m.update(**args)
    assert np.array_equal(m.grid, grid) and np.array_equal(m.explored, explored) and m.pose == pose
    assert m.num_updates == 1 and m.num_shifts == 0


@pytest.mark.parametrize("kwargs", [dict(size=4), dict(resolution=0.0), dict(crop=0), dict(min_height=2.5),
                                    dict(obstacle_max_height=2.5), dict(edge_margin=256),
                                    dict(edge_margin=-1), dict(stride=0), dict(size=512.0),
                                    dict(max_height=float("nan")), dict(explored_max_depth=0.0),
                                    dict(explored_max_depth=float("nan")), dict(explored_max_depth=True)])
def test_config_validation(kwargs):
    with pytest.raises(ValueError):
        MapConfig(**kwargs)


# ------------------------------------------------------------------------------------------
# against the simulator's ground truth
# ------------------------------------------------------------------------------------------
def dilate(a):
    """3x3 binary dilation (the 1-cell tolerance band)."""
    out = a.copy()
    p = np.pad(a, 1)
    for dr in (0, 1, 2):
        for dc in (0, 1, 2):
            out |= p[dr:dr + a.shape[0], dc:dc + a.shape[1]]
    return out


def cell_centres_world(m, start_xz, start_yaw):
    """World (x, z) of every map cell centre, via the ground-truth start pose."""
    n = m.config.size
    fw, rt = m.cell_to_episodic(*np.mgrid[0:n, 0:n])
    fx, fz = forward_vector(start_yaw)
    rx, rz = -fz, fx
    return start_xz[0] + fw * fx + rt * rx, start_xz[1] + fw * fz + rt * rz


def sample_raster(raster, origin, X, Z, res=RES):
    i = np.floor((X - origin[0]) / res).astype(int)
    j = np.floor((Z - origin[1]) / res).astype(int)
    ok = (i >= 0) & (i < raster.shape[0]) & (j >= 0) & (j < raster.shape[1])
    out = np.full(X.shape, -2, np.int16)
    out[ok] = raster[i[ok], j[ok]]
    return out


def category_truth(scene, task_id, cfg, X, Z):
    """Cells whose centre lies on the footprint of a box of that category within the height band."""
    out = np.zeros(X.shape, bool)
    for o in scene.objects:
        if o.task_id != task_id:
            continue
        for b in o.boxes:
            if b.max[1] > cfg.min_height and b.min[1] < cfg.max_height:
                out |= (X >= b.min[0]) & (X < b.max[0]) & (Z >= b.min[2]) & (Z < b.max[2])
    return out


def category_distance(scene, task_id, cfg, x, z):
    """Distance (m) from points (x, z) to the nearest footprint of a box of that category within the
    height band (0 on it)."""
    best = np.full(np.shape(x), np.inf)
    for o in scene.objects:
        if o.task_id != task_id:
            continue
        for b in o.boxes:
            if b.max[1] > cfg.min_height and b.min[1] < cfg.max_height:
                dx = np.maximum(np.maximum(b.min[0] - x, x - b.max[0]), 0)
                dz = np.maximum(np.maximum(b.min[2] - z, z - b.max[2]), 0)
                best = np.minimum(best, np.hypot(dx, dz))
    return best


def world_to_cells(m, start_xz, start_yaw, positions):
    fx, fz = forward_vector(start_yaw)
    rows, cols = [], []
    for x, z in positions:
        dx, dz = x - start_xz[0], z - start_xz[1]
        r, c = m.episodic_to_cell(dx * fx + dz * fz, dx * -fz + dz * fx)
        rows.append(r)
        cols.append(c)
    return np.array(rows), np.array(cols)


class Walk:
    """Drives an env, updating a map from ground-truth labels at every step."""

    def __init__(self, env, maps):
        self.env, self.maps = env, maps
        self.positions = []
        self.steps = 0

    def record(self, obs):
        task = self.env.task
        labels = task.assets.compiled.instance_task_id[obs["semantic"][..., 0]]
        for m in self.maps:
            m.update(obs["depth"], labels, obs["gps"], obs["compass"])
        p = task.agent_state.position
        self.positions.append((p[0], p[2]))

    def step(self, action):
        obs, _, _, _, info = self.env.step(action)
        self.steps += 1
        self.record(obs)
        return info

    def spin(self):
        for _ in range(12):
            self.step(2)


@pytest.fixture(scope="module")
def apartment_walk():
    """The oracle walks to (near) the centre of every room of a val apartment, turning 360 degrees
    at the start and in each room; the map is fed ground-truth labels."""
    ds = generate_dataset(EpisodeConfig(split="val", num_scenes=1, episodes_per_scene=2), progress=False)
    env = ObjectNavEnv(EnvConfig(sensor=SensorConfig(semantic=True)), dataset=ds)
    obs, _ = env.reset(options={"episode_index": 0})
    task = env.task
    m = SemanticMap()
    # the same with obstacles kept up to max_height, to show what obstacle_max_height is for
    walk = Walk(env, [m, SemanticMap(MapConfig(obstacle_max_height=MapConfig().max_height))])
    walk.record(obs)
    walk.spin()
    nav = task.assets.navgrid
    start_comp = nav.components[nav.world_to_cell(*task.start_xz)]
    ii, jj = np.nonzero(nav.components == start_comp)
    cx = nav.origin[0] + (ii + 0.5) * nav.resolution
    cz = nav.origin[1] + (jj + 0.5) * nav.resolution
    for room in task.assets.scene.rooms:
        x0, z0, x1, z1 = room.rect
        k = int(np.argmin((cx - (x0 + x1) / 2) ** 2 + (cz - (z0 + z1) / 2) ** 2))
        oracle = GreedyOracle(task.assets.compiled, nav, nav.distance_field(np.array([[cx[k], cz[k]]])),
                              goal_radius=0.3)
        for _ in range(150):
            s = task.agent_state
            a = oracle.act(s.position[0], s.position[2], s.yaw)
            if a == 0:
                break
            walk.step(a)
        walk.spin()
    X, Z = cell_centres_world(m, task.start_xz, task.start_yaw)
    env.close()
    return m, task, walk, X, Z


def test_obstacle_iou_against_ground_truth(apartment_walk):
    """Observed area = cells where a depth return at most max_height above the floor landed
    (``explored``: floor, obstacles, objects; the unseen inside of a tall cabinet is not observed).
    Truth = the simulator's footprint raster (obstacles up to obstacle_max_height, goal objects up to
    max_height) resampled at the map's cell centres. Strict IoU compares cells; the 1-cell-tolerant
    IoU counts a mapped cell right if a true cell is within one cell, and a true observed cell found
    if a mapped cell is within one cell (a surface on a cell boundary of the rotated grid belongs to
    either side)."""
    m, task, walk, X, Z = apartment_walk
    cfg, scene = m.config, task.assets.scene
    obst, origin = footprint_raster(scene, RES, cfg.min_height, cfg.obstacle_max_height)
    cats, _ = footprint_raster(scene, RES, cfg.min_height, cfg.max_height)
    cats = sample_raster(cats, origin, X, Z)
    truth = (sample_raster(obst, origin, X, Z) >= 0) | ((cats >= 0) & (cats < 21))
    mapped = m.grid[OCCUPIED] > 0
    observed = m.explored > 0
    assert mapped.sum() > 3000 and walk.steps > 100 and m.num_shifts >= 1
    t = truth & observed
    strict = (mapped & t).sum() / (mapped | t).sum()
    tp = (mapped & dilate(truth)).sum()
    fp = mapped.sum() - tp
    fn = (t & ~dilate(mapped)).sum()
    tolerant = tp / (tp + fp + fn)
    print(f"obstacle IoU strict {strict:.3f}, 1-cell tolerant {tolerant:.3f} "
          f"(precision {tp / mapped.sum():.4f}, recall {1 - fn / t.sum():.4f}), {mapped.sum()} cells")
    assert tolerant >= 0.9
    assert strict >= 0.7
    # channel 22 is exactly the union of channels 0..21
    assert np.array_equal(m.grid[OCCUPIED], m.grid[:OCCUPIED].max(axis=0))


def test_category_precision_against_ground_truth(apartment_walk):
    """Per category on the map: the share of its mapped cells whose centre is within one cell (5 cm)
    of the true footprint of that category (a box within the height band) is >= 0.9. Distances are
    to the exact footprints, so thin things (4 cm pictures) are not lost between cell centres; the
    strict share (centre on the footprint) is printed too. (The 4 cm pictures and 7 cm TVs
    rarely hold a cell centre: that is why the strict share means little.)"""
    m, task, _, X, Z = apartment_walk
    seen = 0
    for k in range(21):
        mk = m.grid[k + 1] > 0
        if not mk.any():
            continue
        seen += 1
        d = category_distance(task.assets.scene, k, m.config, X[mk], Z[mk])
        strict, tol = np.mean(d == 0), np.mean(d <= RES)
        print(f"category {k:2d}: {mk.sum():4d} cells, on footprint strict {strict:.3f}, within 1 cell {tol:.3f}, "
              f"farthest {d.max() * 100:.1f} cm")
        assert tol >= 0.9, k
        # in fact no cell is farther than a perfect discretisation allows (half a cell diagonal)
        assert d.max() <= RES / math.sqrt(2) + 1e-4, k
    assert seen >= 5


def test_doorways_stay_open(apartment_walk):
    """Door lintels (2.0-2.15 m up) are above obstacle_max_height: the doorway floor stays free."""
    m, task, walk, X, Z = apartment_walk
    scene = task.assets.scene
    obst, origin = footprint_raster(scene, RES, m.config.min_height, m.config.obstacle_max_height)
    near_obstacle = dilate(sample_raster(obst, origin, X, Z) >= 0)  # jambs, furniture by the door
    lintels = [o for o in scene.objects if o.name == "door_lintel"]
    assert lintels
    checked, doorways = 0, []
    for o in lintels:
        b = o.boxes[0]
        doorway = (X >= b.min[0]) & (X < b.max[0]) & (Z >= b.min[2]) & (Z < b.max[2])
        doorway &= ~near_obstacle & (m.explored > 0)
        checked += int(doorway.sum())
        doorways.append(doorway)
        assert m.grid[OCCUPIED][doorway].sum() == 0
    assert checked > 20
    # with the obstacle band up to max_height (2.3 m), the lintels close those doorways
    closed = sum(int(walk.maps[1].grid[OBSTACLE][d].sum()) for d in doorways)
    print(f"doorway cells checked {checked}; closed by lintels with a 2.3 m obstacle band: {closed}")
    assert closed > 0.5 * checked


def test_trajectory_and_agent_channels(apartment_walk):
    m, task, walk, *_ = apartment_walk
    rows, cols = world_to_cells(m, task.start_xz, task.start_yaw, walk.positions)
    traj = m.grid[TRAJECTORY] > 0
    assert traj[rows, cols].all()  # every pose of the walk
    # nothing else but the straight segments between them (within one cell of the true path)
    path = np.zeros_like(traj)
    for (r0, c0), (r1, c1) in zip(zip(rows, cols), zip(rows[1:], cols[1:])):
        for t in np.linspace(0, 1, 20):
            path[int(round(r0 + t * (r1 - r0))), int(round(c0 + t * (c1 - c0)))] = True
    assert not (traj & ~dilate(path)).any()
    assert not (traj & (m.grid[OCCUPIED] > 0)).any()  # the agent never walked through a mapped obstacle
    assert on(m.grid[AGENT]) == {(int(rows[-1]), int(cols[-1]))}


# ------------------------------------------------------------------------------------------
# a long walk: shifts
# ------------------------------------------------------------------------------------------
CORRIDOR_OBJECTS = ("chair", "table", "cabinet", "sofa", "chest_of_drawers", "plant", "sink", "toilet", "stool")


@pytest.fixture(scope="module")
def corridor(tmp_path_factory):
    b = SceneBuilder("corridor", 0, (-0.1, -0.1, 30.1, 3.1), 2.6)
    room = b.add_room("hallway", (0.0, 0.0, 30.0, 3.0))
    for x0, z0, x1, z1 in ((0, 0, 30, 0), (0, 3, 30, 3), (0, 0, 0, 3), (30, 0, 30, 3)):
        b.add_wall(x0, z0, x1, z1)
    for k, category in enumerate(CORRIDOR_OBJECTS):
        x = 2.0 + 3.0 * k
        z0 = 0.1 if k % 2 == 0 else 2.3
        b.add_box_object(category, category, room.room_id, (x, 0.0, z0), (x + 0.6, 0.5 + 0.1 * k, z0 + 0.6))
    for x in (6.5, 15.5, 24.5):
        b.add_box_object("picture", "picture", room.room_id, (x, 1.3, 2.91), (x + 0.8, 1.8, 2.95))
    scene = b.build()
    scene_dir = tmp_path_factory.mktemp("corridor")
    scene.to_json(scene_dir / f"{scene.scene_id}.scene.json")
    goals = category_goals(build_assets(scene), "chair")
    yaw = -math.pi / 2  # facing +x, down the corridor
    ep = ObjectNavEpisode("0", scene.scene_id, (0.5, 0.0, 1.5), tuple(yaw_to_quaternion(yaw)), "chair")
    ds = ObjectNavDataset([ep], {goals_key(scene.scene_id, "chair"): goals})
    env = ObjectNavEnv(EnvConfig(sensor=SensorConfig(semantic=True)), dataset=ds, scene_dir=str(scene_dir))
    obs, _ = env.reset()
    m = SemanticMap()
    # the same frames on a map big enough never to shift and to hold the other's whole window
    # (85 m, no margin)
    reference = SemanticMap(MapConfig(size=1700, edge_margin=0))
    walk = Walk(env, [m, reference])
    walk.record(obs)
    while env.task.agent_state.position[0] < 28.0:
        walk.step(1)
    assert not env.task.collided
    X, Z = cell_centres_world(m, env.task.start_xz, env.task.start_yaw)
    env.close()
    return m, reference, env.task, walk, X, Z


def test_long_walk_shifts_exactly(corridor):
    m, ref, *_ = corridor
    assert m.num_shifts >= 3 and ref.num_shifts == 0
    # every cell of the shifted map equals the reference map's cell at the same episodic position
    dr, dc = ref.origin_row - m.origin_row, ref.origin_col - m.origin_col
    n = m.config.size
    window = ref.grid[:, dr:dr + n, dc:dc + n]
    assert window.shape == m.grid.shape
    assert np.array_equal(m.grid, window)
    assert np.array_equal(m.explored, ref.explored[dr:dr + n, dc:dc + n])
    # what was lost is only what lies beyond the map: the reference holds more than the window
    assert ref.grid[OCCUPIED].sum() > m.grid[OCCUPIED].sum()


def test_long_walk_objects_stay_at_their_world_position(corridor):
    m, _, task, _, X, Z = corridor
    scene, cfg = task.assets.scene, m.config
    agent_x = task.agent_state.position[0]
    still, gone = 0, 0
    for o in scene.objects:
        if o.task_id < 0:
            continue
        truth = category_truth(scene, o.task_id, cfg, X, Z)
        mk = m.grid[o.task_id + 1] > 0
        # no copy anywhere else: every mapped cell of the category is within a cell of a true one
        assert np.all(category_distance(scene, o.task_id, cfg, X[mk], Z[mk]) <= RES), o.category
        x0, _, x1, _ = o.footprint()
        own = (X >= x0 - 0.1) & (X < x1 + 0.1)
        if x1 < agent_x - 0.3 and (m.grid[o.task_id + 1] & own).sum() > 0:
            still += 1  # seen before at least one shift (passed by), still there
        if truth.sum() == 0:
            gone += 1  # fully shifted off the map
            assert not mk.any()
    assert still >= 3 and gone >= 2
    # the trajectory: the straight path from the start, cut at the map's edge (the start is off it)
    r, c = m.agent_cell()
    assert m.origin_row >= m.config.size
    assert on(m.grid[TRAJECTORY]) == {(row, c) for row in range(r, m.config.size)}
    assert on(m.grid[AGENT]) == {(r, c)}


def test_bench_map_smoke():
    from beyond.mapping.bench import bench_map

    out = bench_map(frames=4, repeats=1, resolutions=((64, 48),), strides=(1, 2))
    for key in ("64x48_stride1", "64x48_stride2", "64x48_stride1_votes"):
        r = out[key]
        assert 0 < r["median_ms_per_update"] < 1000 and r["points_per_update"] > 0
    # Counting votes draws the same points.
    assert out["64x48_stride1_votes"]["points_per_update"] == out["64x48_stride1"]["points_per_update"]
