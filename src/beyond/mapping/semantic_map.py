"""The paper's 25-channel top-down semantic map (SPEC.md section 5), built from depth + labels.

Channels (``grid[k]``, uint8 0/1):

* 0: obstacles seen by depth without a semantic class (walls, clutter; label -1);
* 1..21: goal category ``task id + 1``;
* 22: max over channels 0..21 (occupied by anything);
* 23: every cell the agent has occupied since step 0 (the straight segments between the poses
  of consecutive updates are drawn, so the trajectory is connected);
* 24: the agent's current cell only.

Besides the 25 channels, ``explored`` marks every cell in which some in-range depth return at most
``max_height`` above the floor landed, the floor included (the area the camera has actually seen;
returns from the ceiling or the tops of walls do not count: they would mark the unseen inside of a
tall cabinet as seen). It defines "observed" in the tests and is there for exploration code. With
``explored_max_depth`` finite, only returns within that z-depth mark it (the rest still draw the
map): an agent exploring to its frontier then comes within that distance of everything, which
matters where labels are only trusted near.

Label votes (optional, ``MapConfig.label_votes``): learned labels are wrong in some frames, and a
cell marked once stays marked. With votes on, the map also counts, per cell, the frames in which a
point with each label landed in it (``votes[0]``: label -1, ``votes[k]``: the channel-k category).
A category is *confirmed* in a cell (``target_mask``, ``confirmed``) when at least
``vote_min_frames`` frames labelled it there and it has at least ``vote_min_share`` times the
votes of the strongest other label: a neighbouring seat that one view calls a sofa, and the other
views a seat, is outvoted. The rival is the strongest label, not all of them together, because
some cells hold two things in every view (a sink and the counter below it, a picture and the wall
around it).

Map frame
---------
Episodic coordinates are the GPS frame: ``forward`` / ``right`` metres from the start in the start
frame. Cell (row, col) is the square of side ``resolution`` centred on::

    forward = (origin_row - row) * resolution,    right = (col - origin_col) * resolution

so rows grow *backwards* (the start heading points up the image) and columns grow to the right:
``grid[k]`` shown as an image with row 0 at the top is an ordinary top-down view with the start
heading up. ``(origin_row, origin_col)`` is the (integer) cell of the start; it is
``(size // 2, size // 2)`` after ``reset()`` and changes only by whole cells when the map shifts.
A point maps to the cell whose centre is nearest (``round``, halves rounding up in
forward / right).

Shifting: at the start of ``update`` (before anything is drawn), if the agent's cell is less than
``edge_margin`` cells from an edge, the contents move by whole cells so that the agent is at
``(size // 2, size // 2)`` again and the origin moves by the same amount: every kept cell keeps its
episodic position exactly; what moves off the map is lost. With ``edge_margin`` >= max_depth /
resolution (default 128 > 100), no depth return can fall off the map.

Projection: the camera is the environment's (``SensorConfig``: HFOV, depth range, height above the
floor), given once to the map; the frame size is each frame's own. Pinhole with square pixels,
``f = fx = fy = (W / 2) / tan(HFOV / 2)``; pixel (v, u) has
camera ray ``(x_c, y_c, 1)`` with ``x_c = (u + 0.5 - W / 2) / f`` (right), ``y_c = (H / 2 - v - 0.5) / f``
(up), scaled by the z-depth ``min_depth + d (max_depth - min_depth)``; a camera pitch (positive =
up) rotates it about the camera's right axis. Normalised depth ``d == 0`` (nearer than min_depth or
nothing) and ``d == 1`` (max_depth or farther) carry no point and are dropped. A point is drawn if its
height above the floor is in ``[min_height, max_height]``; obstacles (label -1) also need it
at most ``obstacle_max_height``, which by default is below the lowest door lintel (2.0 m in this
project's apartments): a lintel seen across a doorway would otherwise close the doorway on the
occupancy channel that A* plans on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from beyond.sim.categories import NUM_CATEGORIES
from beyond.sim.config import SensorConfig
from beyond.sim.geometry import body_to_episodic

NUM_CHANNELS = 25
OBSTACLE = 0
OCCUPIED = NUM_CATEGORIES + 1  # 22
TRAJECTORY = NUM_CATEGORIES + 2  # 23
AGENT = NUM_CATEGORIES + 3  # 24
# Normalised depth within this of 0 or 1 is "no return" (the sensor's float32 normalisation of
# exactly max_depth can land a hair off 1.0).
_DEPTH_EPS = 1e-5
_BIG = 1 << 22  # cells (210 km at 5 cm): offset that turns truncation into floor
_MAX_GPS = 1e4  # metres; far beyond any scene, well within _BIG cells at any sane resolution

__all__ = [
    "AGENT",
    "NUM_CHANNELS",
    "OBSTACLE",
    "OCCUPIED",
    "TRAJECTORY",
    "MapConfig",
    "SemanticMap",
    "camera_rays",
    "category_channel",
    "focal_length",
]


def category_channel(task_id: int) -> int:
    """The map channel of a goal category's task id (0..20)."""
    if not 0 <= int(task_id) < NUM_CATEGORIES:
        raise ValueError(f"task id must be in 0..{NUM_CATEGORIES - 1}, got {task_id}")
    return int(task_id) + 1


@dataclass(frozen=True)
class MapConfig:
    """Geometry of the map. Lengths in metres, heights above the floor; sizes in cells."""

    SECTION = "map"
    CHANNELS = NUM_CHANNELS  # fixed by the paper's policy input

    size: int = 512  # cells per side (25.6 m at 5 cm)
    resolution: float = 0.05
    crop: int = 256  # side of the policy's agent-centred crop
    min_height: float = 0.04  # drops the floor (and 1 cm rugs) but keeps the 5-10 cm bases the agent bumps into
    max_height: float = 2.3  # keeps wall-mounted pictures / TVs, drops the ceiling (walls 2.5-3 m)
    obstacle_max_height: float = 1.9  # label -1 points only: below door lintels (>= 2.0 m)
    edge_margin: int = 128  # recentre when the agent comes closer than this to an edge
    stride: int = 1  # use every stride-th pixel in each direction (1 = all)
    label_votes: bool = False  # count per-cell label votes (for learned labels; see the module doc)
    vote_min_frames: int = 2
    vote_min_share: float = 0.5
    # points farther than this (z-depth, metres) map as usual but do not mark ``explored``: the
    # frontier then leads within this distance of everything (learned labels miss far targets)
    explored_max_depth: float = math.inf

    def __post_init__(self):
        def is_int(v):
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

        for name in ("size", "crop", "edge_margin", "stride"):
            if not is_int(getattr(self, name)):
                raise ValueError(f"MapConfig.{name} must be an integer, got {getattr(self, name)!r}")
        for name in ("resolution", "min_height", "max_height", "obstacle_max_height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
                raise ValueError(f"MapConfig.{name} must be a finite number, got {v!r}")
        if self.size < 8:
            raise ValueError(f"MapConfig.size must be >= 8 cells, got {self.size}")
        if not self.resolution > 0:
            raise ValueError(f"MapConfig.resolution must be > 0 metres, got {self.resolution}")
        if not 1 <= self.crop <= 4 * self.size:
            raise ValueError(f"MapConfig.crop must be in 1..{4 * self.size}, got {self.crop}")
        if not 0 <= self.min_height < self.obstacle_max_height <= self.max_height:
            raise ValueError("need 0 <= min_height < obstacle_max_height <= max_height, got "
                             f"{self.min_height}, {self.obstacle_max_height}, {self.max_height}")
        # The agent sits at size // 2 after a shift; it must then be outside the margin.
        if not 0 <= self.edge_margin <= (self.size - 1) // 2:
            raise ValueError(f"MapConfig.edge_margin must be in 0..{(self.size - 1) // 2} for size {self.size}, "
                             f"got {self.edge_margin}")
        if self.stride < 1:
            raise ValueError(f"MapConfig.stride must be >= 1, got {self.stride}")
        if not is_int(self.vote_min_frames) or self.vote_min_frames < 1:
            raise ValueError(f"MapConfig.vote_min_frames must be an integer >= 1, got {self.vote_min_frames!r}")
        if not 0.0 <= self.vote_min_share <= 1.0:
            raise ValueError(f"MapConfig.vote_min_share must be in [0, 1], got {self.vote_min_share!r}")
        v = self.explored_max_depth
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not v > 0:
            raise ValueError(f"MapConfig.explored_max_depth must be a number > 0 (inf: no limit), got {v!r}")


# ------------------------------------------------------------------------------------------
# numba kernels (single-threaded: one update must fit in a few ms of one core)
# ------------------------------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _inputs_ok(depth, labels, has_labels, max_label):
    """Branch-free reductions (NaN fails every comparison): True if every value is valid."""
    H, W = depth.shape
    hi = 1.0 + 1e-4
    bad = 0
    for v in range(H):
        for u in range(W):
            d = depth[v, u]
            bad |= not ((d >= 0.0) and (d <= hi))
    if has_labels:
        lmin, lmax = 0, 0
        for v in range(H):
            for u in range(W):
                lab = labels[v, u]
                lmin = min(lmin, lab)
                lmax = max(lmax, lab)
        bad |= (lmin < -1) or (lmax > max_label)
    return bad == 0


@njit(cache=True, nogil=True)
def _first_bad(depth, labels, has_labels, max_label):
    """The first invalid input: (1 non-finite depth | 2 depth outside [0, 1] | 3 bad label, v, u)."""
    H, W = depth.shape
    for v in range(H):
        for u in range(W):
            d = depth[v, u]
            if not math.isfinite(d):
                return 1, v, u
            if d < 0.0 or d > 1.0 + 1e-4:
                return 2, v, u
    if has_labels:
        for v in range(H):
            for u in range(W):
                if labels[v, u] < -1 or labels[v, u] > max_label:
                    return 3, v, u
    return 0, 0, 0


@njit(cache=True, nogil=True, fastmath=True)  # inputs are checked finite first
def _project(depth, labels, has_labels, stride, f, cos_p, sin_p, cam_h, dmin, dscale,
             hmin, hmax_obs, hmax, gf, gr, cth, sth, r0, c0, inv_res, grid, explored, zmax_explored,
             has_votes, votes, vote_stamp, frame_id):
    """Draws every valid pixel's point into grid / explored (and, with ``has_votes``, counts one
    vote per frame, cell and label: ``vote_stamp[k]`` holds the last frame id that voted for label
    k - 1); returns the number of points drawn."""
    H, W = depth.shape
    size = grid.shape[1]
    lo, hi = _DEPTH_EPS, 1.0 - _DEPTH_EPS
    # A point at z-depth z is (ahead, right) = z (ahead_v, x_c[u]) metres from the camera, and
    # body_to_episodic turns that into an episodic offset from the agent's GPS (gf, gr). The
    # rotation is linear, so it is applied once per column to (0, x_c[u]) and once per row to
    # (ahead_v, 0): a pixel's offset is z times the sum (in cells).
    cf = np.empty(W)
    cr = np.empty(W)
    for u in range(W):
        df, dr = body_to_episodic(cth, sth, 0.0, (u + 0.5 - 0.5 * W) / f)
        cf[u], cr[u] = df * inv_res, dr * inv_res
    # floor(q + 0.5) as int(q + 0.5 + BIG) - BIG: truncation, valid while |q| < BIG cells
    gfc = gf * inv_res + 0.5 + _BIG
    grc = gr * inv_res + 0.5 + _BIG
    off = stride // 2
    drawn = 0
    for v in range(off, H, stride):
        yc = (0.5 * H - v - 0.5) / f
        up = sin_p + yc * cos_p  # height gained per metre of z-depth
        ahead = cos_p - yc * sin_p  # level forward distance per metre of z-depth
        af, ar = body_to_episodic(cth, sth, ahead, 0.0)
        af, ar = af * inv_res, ar * inv_res
        for u in range(off, W, stride):
            d = depth[v, u]
            if d <= lo or d >= hi:
                continue
            z = dmin + d * dscale
            h = cam_h + z * up
            if h > hmax:
                continue  # ceiling, upper walls: they say nothing about the floor below
            row = r0 - (int(gfc + z * (af + cf[u])) - _BIG)
            col = c0 + (int(grc + z * (ar + cr[u])) - _BIG)
            if row < 0 or row >= size or col < 0 or col >= size:
                continue
            if z <= zmax_explored:
                explored[row, col] = 1
            if h < hmin:
                continue
            lab = labels[v, u] if has_labels else -1
            if has_votes and vote_stamp[lab + 1, row, col] != frame_id:
                vote_stamp[lab + 1, row, col] = frame_id
                votes[lab + 1, row, col] = min(votes[lab + 1, row, col] + 1, 65535)
            if lab < 0:
                if h > hmax_obs:
                    continue
                grid[0, row, col] = 1
            else:
                grid[lab + 1, row, col] = 1
            grid[22, row, col] = 1
            drawn += 1
    return drawn


@njit(cache=True, nogil=True)
def _draw_segment(plane, r0, c0, inv_res, f0, g0, f1, g1):
    """Marks the cells of the straight segment (f0, g0) -> (f1, g1) (episodic metres) on plane."""
    size = plane.shape[0]
    n = int(math.ceil(2.0 * max(abs(f1 - f0), abs(g1 - g0)) * inv_res)) + 1  # half-cell steps
    for k in range(n + 1):
        t = k / n
        fw = f0 + t * (f1 - f0)
        rt = g0 + t * (g1 - g0)
        row = r0 - int(math.floor(fw * inv_res + 0.5))
        col = c0 + int(math.floor(rt * inv_res + 0.5))
        if 0 <= row < size and 0 <= col < size:
            plane[row, col] = 1


_ERRORS = {1: "depth contains NaN or inf", 2: "depth must be normalised to [0, 1]",
           3: f"labels must be task ids in -1..{NUM_CATEGORIES - 1}"}


def _frame(name: str, a) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name} must have shape (H, W) or (H, W, 1), got {a.shape}")
    return a


def focal_length(width: int, hfov_deg: float) -> float:
    """Pixels: square pixels, f = fx = fy = (W / 2) / tan(HFOV / 2) (SPEC.md section 6.4)."""
    return (width / 2) / math.tan(math.radians(hfov_deg) / 2)


def camera_rays(v, u, shape, hfov_deg: float, pitch: float = 0.0):
    """(ahead, right): the level forward and sideways metres per metre of z-depth of pixels
    (v, u) of an (H, W) frame, the camera tilted up by ``pitch`` rad (the module doc's pinhole:
    ray (x_c, y_c, 1) has ahead = cos p - y_c sin p, right = x_c)."""
    h, w = shape
    f = focal_length(w, hfov_deg)
    x_c = (u + 0.5 - w / 2) / f
    y_c = (h / 2 - v - 0.5) / f
    return math.cos(pitch) - y_c * math.sin(pitch), x_c


def mark_disk(mask: np.ndarray, centre, radius_cells: int) -> None:
    """In place: sets the cells of the 2-D ``mask`` within ``radius_cells`` of the cell ``centre``
    (clipped at the edges)."""
    r, c = int(centre[0]), int(centre[1])
    n_r, n_c = mask.shape
    r0, r1 = max(r - radius_cells, 0), min(r + radius_cells + 1, n_r)
    c0, c1 = max(c - radius_cells, 0), min(c + radius_cells + 1, n_c)
    rr, cc = np.ogrid[r0:r1, c0:c1]
    mask[r0:r1, c0:c1] |= (rr - r) ** 2 + (cc - c) ** 2 <= radius_cells * radius_cells


def shift_cells(a: np.ndarray, dr: int, dc: int) -> None:
    """In place: ``a[..., r + dr, c + dc] = a[..., r, c]`` over the last two axes, zeros where
    nothing moves in. Layers kept beside the map follow its shifts with this."""
    n_r, n_c = a.shape[-2:]
    if abs(dr) >= n_r or abs(dc) >= n_c:
        a.fill(0)
        return
    src_r, dst_r = (slice(0, n_r - dr), slice(dr, n_r)) if dr >= 0 else (slice(-dr, n_r), slice(0, n_r + dr))
    src_c, dst_c = (slice(0, n_c - dc), slice(dc, n_c)) if dc >= 0 else (slice(-dc, n_c), slice(0, n_c + dc))
    a[..., dst_r, dst_c] = a[..., src_r, src_c].copy()
    if dr > 0:
        a[..., :dr, :] = 0
    elif dr < 0:
        a[..., n_r + dr:, :] = 0
    if dc > 0:
        a[..., :, :dc] = 0
    elif dc < 0:
        a[..., :, n_c + dc:] = 0


class SemanticMap:
    """A top-down 25-channel map in the episodic frame, updated from one frame at a time."""

    def __init__(self, config: MapConfig = MapConfig(), sensor: SensorConfig = SensorConfig()):
        """``sensor``: the environment's depth camera (field of view, depth range, height), the one
        definition of its geometry; the frame size comes from each frame itself."""
        if not isinstance(config, MapConfig):
            raise TypeError(f"config must be a MapConfig, got {type(config).__name__}")
        if not isinstance(sensor, SensorConfig):
            raise TypeError(f"sensor must be a SensorConfig, got {type(sensor).__name__}")
        self.config = config
        self.sensor = sensor
        n = config.size
        self.grid = np.zeros((NUM_CHANNELS, n, n), dtype=np.uint8)
        self.explored = np.zeros((n, n), dtype=np.uint8)
        self._dummy_labels = np.zeros((1, 1), dtype=np.int32)
        self.votes = np.zeros((NUM_CATEGORIES + 1, n, n) if config.label_votes else (1, 1, 1), dtype=np.uint16)
        self._vote_stamp = np.zeros(self.votes.shape, dtype=np.int32)
        self.reset()

    # ---- frame ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Empties the map and puts the start at the centre cell."""
        self.grid.fill(0)
        self.explored.fill(0)
        self.votes.fill(0)
        self._vote_stamp.fill(0)
        self.origin_row = self.origin_col = self.config.size // 2
        self.pose = (0.0, 0.0, 0.0)  # last (forward, right, compass) given to update
        self._has_pose = False
        self.num_updates = 0
        self.num_shifts = 0

    @property
    def origin(self) -> tuple[int, int]:
        """(row, col) of the start cell (may lie outside the map after shifts)."""
        return self.origin_row, self.origin_col

    def episodic_to_cell(self, forward, right):
        """(row, col) of the cell containing episodic point(s) (forward, right); ints, or int64
        arrays for array input. May be outside 0..size-1."""
        inv = 1.0 / self.config.resolution
        fr = np.floor(np.asarray(forward, dtype=np.float64) * inv + 0.5).astype(np.int64)
        rc = np.floor(np.asarray(right, dtype=np.float64) * inv + 0.5).astype(np.int64)
        row, col = self.origin_row - fr, self.origin_col + rc
        if row.ndim == 0:
            return int(row), int(col)
        return row, col

    def cell_to_episodic(self, row, col):
        """Episodic (forward, right) of cell centre(s) (row, col)."""
        res = self.config.resolution
        fw = (self.origin_row - np.asarray(row, dtype=np.float64)) * res
        rt = (np.asarray(col, dtype=np.float64) - self.origin_col) * res
        if fw.ndim == 0:
            return float(fw), float(rt)
        return fw, rt

    def agent_cell(self) -> tuple[int, int]:
        """(row, col) of the agent at the last update (the start cell before any)."""
        return self.episodic_to_cell(self.pose[0], self.pose[1])

    def in_map(self, row: int, col: int) -> bool:
        n = self.config.size
        return 0 <= row < n and 0 <= col < n

    # ---- update --------------------------------------------------------------------------
    def update(self, depth, labels, gps, compass, pitch: float = 0.0) -> int:
        """Adds one frame: normalised depth (H, W[, 1]), per-pixel task ids (H, W[, 1], -1 = none;
        ``None`` = all -1), gps [forward, right], compass (rad, left positive) and the camera pitch
        (rad, up positive); the field of view, depth range and camera height are the sensor's.
        Returns the number of points drawn. All input is checked before the map is touched."""
        cfg, sensor = self.config, self.sensor
        depth = _frame("depth", depth)
        if depth.dtype.kind != "f":
            raise ValueError(f"depth must be a float array (normalised to [0, 1]), got dtype {depth.dtype}")
        if labels is None:
            labels_arr, has_labels = self._dummy_labels, False
        else:
            labels_arr = _frame("labels", labels)
            if labels_arr.dtype.kind not in "iu":
                raise ValueError(f"labels must be an integer array of task ids, got dtype {labels_arr.dtype}")
            if labels_arr.shape != depth.shape:
                raise ValueError(f"labels shape {labels_arr.shape} does not match depth shape {depth.shape}")
            has_labels = True
        g = np.asarray(gps, dtype=np.float64)
        if g.shape != (2,):
            raise ValueError(f"gps must have shape (2,) [forward, right], got {g.shape}")
        c = np.asarray(compass, dtype=np.float64)
        if c.size != 1 or c.ndim > 1:
            raise ValueError(f"compass must be a scalar or shape (1,), got shape {c.shape}")
        if not np.all(np.isfinite(g)) or not np.isfinite(c).all():
            raise ValueError(f"gps and compass must be finite, got gps={g.tolist()}, compass={c.tolist()}")
        limit = min(_MAX_GPS, 0.5 * _BIG * cfg.resolution - sensor.max_depth)
        if np.abs(g).max() > limit:
            raise ValueError(f"gps {g.tolist()} is more than {limit:.0f} m from the start")
        theta = float(c.reshape(()))
        pitch = float(pitch)
        if not math.isfinite(pitch) or abs(pitch) >= math.pi / 2:
            raise ValueError(f"pitch must be a finite angle in (-pi/2, pi/2) rad, got {pitch}")
        if not _inputs_ok(depth, labels_arr, has_labels, NUM_CATEGORIES - 1):
            code, v, u = _first_bad(depth, labels_arr, has_labels, NUM_CATEGORIES - 1)
            bad = depth[v, u] if code < 3 else labels_arr[v, u]
            raise ValueError(f"{_ERRORS[code]}: value {bad} at pixel (row {v}, col {u})")

        # -- from here on the map changes --
        gf, gr = float(g[0]), float(g[1])
        row, col = self.episodic_to_cell(gf, gr)
        m, n = cfg.edge_margin, cfg.size
        if row < m or row > n - 1 - m or col < m or col > n - 1 - m:
            self._shift(n // 2 - row, n // 2 - col)
            row, col = n // 2, n // 2
        inv_res = 1.0 / cfg.resolution
        prev = self.pose if self._has_pose else (gf, gr)
        _draw_segment(self.grid[TRAJECTORY], self.origin_row, self.origin_col, inv_res, prev[0], prev[1], gf, gr)
        self.grid[AGENT].fill(0)
        if self.in_map(row, col):
            self.grid[AGENT, row, col] = 1
        f = focal_length(depth.shape[1], sensor.hfov)
        drawn = _project(depth, labels_arr, has_labels, cfg.stride, f, math.cos(pitch), math.sin(pitch),
                         sensor.sensor_height, sensor.min_depth, sensor.max_depth - sensor.min_depth, cfg.min_height,
                         cfg.obstacle_max_height, cfg.max_height, gf, gr, math.cos(theta), math.sin(theta),
                         self.origin_row, self.origin_col, inv_res, self.grid, self.explored,
                         min(cfg.explored_max_depth, 1e9), cfg.label_votes, self.votes, self._vote_stamp,
                         self.num_updates + 1)
        self.pose = (gf, gr, theta)
        self._has_pose = True
        self.num_updates += 1
        return int(drawn)

    def _shift(self, dr: int, dc: int) -> None:
        """Moves the contents by (dr, dc) cells (new[r + dr, c + dc] = old[r, c]) and the origin with them."""
        shift_cells(self.grid, dr, dc)
        shift_cells(self.explored[None], dr, dc)
        if self.config.label_votes:
            shift_cells(self.votes, dr, dc)
            # Stamps only tell the current frame's votes apart; older ones may move or not.
        self.origin_row += dr
        self.origin_col += dc
        self.num_shifts += 1

    # ---- targets ----------------------------------------------------------------------------
    def target_mask(self, task_id: int) -> np.ndarray:
        """(size, size) bool: the cells of goal category ``task_id``; with label votes, only those
        the votes confirm (module doc)."""
        ch = category_channel(task_id)
        if not self.config.label_votes:
            return self.grid[ch] > 0
        return self._confirm(ch, self.votes)

    def outvoted_mask(self, task_id: int) -> np.ndarray:
        """(size, size) bool: the cells marked with goal category ``task_id`` whose votes for it
        fall below ``vote_min_share`` times its strongest rival's: most views of the place saw
        something else there (all False without label votes). Unlike an unconfirmed cell, a cell
        seen once, as the category, is not outvoted."""
        ch = category_channel(task_id)
        if not self.config.label_votes:
            return np.zeros(self.grid.shape[1:], dtype=bool)
        mine = self.votes[ch].astype(np.int32)
        rival = np.maximum(self.votes[:ch].max(axis=0, initial=0), self.votes[ch + 1:].max(axis=0, initial=0))
        return (self.grid[ch] > 0) & (mine < self.config.vote_min_share * rival)

    def confirmed(self, task_id: int, rows, cols) -> np.ndarray:
        """Whether the votes confirm goal category ``task_id`` in cells (rows, cols), which must
        be on the map (module doc). Needs ``label_votes``."""
        if not self.config.label_votes:
            raise ValueError("confirmed() needs a map with MapConfig.label_votes=True")
        return self._confirm(category_channel(task_id), self.votes[:, rows, cols])

    def _confirm(self, ch: int, votes: np.ndarray) -> np.ndarray:
        """The vote rule on ``votes`` (labels first): channel ``ch`` against its strongest rival."""
        mine = votes[ch].astype(np.int32)
        rival = np.maximum(votes[:ch].max(axis=0, initial=0), votes[ch + 1:].max(axis=0, initial=0))
        return (mine >= self.config.vote_min_frames) & (mine >= self.config.vote_min_share * rival)

    def pixel_cells(self, depth, mask: np.ndarray, gps, compass, pitch: float = 0.0):
        """``(v, u, rows, cols)``: the pixels of ``mask`` that have a depth return and the map cells
        (int64, possibly outside the map) of the points they see, for a frame taken at ``gps`` /
        ``compass`` / ``pitch`` (the projection of ``update``)."""
        sensor = self.sensor
        d = _frame("depth", depth).astype(np.float64)
        v, u = np.nonzero(mask)
        dn = d[v, u]
        keep = (dn > _DEPTH_EPS) & (dn < 1.0 - _DEPTH_EPS)
        v, u, z = v[keep], u[keep], sensor.depth_as_metres(dn[keep])
        ahead, right = camera_rays(v, u, d.shape, sensor.hfov, pitch)
        th = float(np.asarray(compass).reshape(()))
        df, dr = body_to_episodic(math.cos(th), math.sin(th), z * ahead, z * right)
        g = np.asarray(gps, dtype=np.float64)
        rows, cols = self.episodic_to_cell(g[0] + df, g[1] + dr)
        return v, u, rows, cols

    # ---- policy input --------------------------------------------------------------------
    def crop(self, out: np.ndarray | None = None) -> np.ndarray:
        """(25, crop, crop) uint8 window centred on the agent (agent at index crop // 2 in both axes),
        in map orientation (not rotated), zeros where it runs off the map. ``out``: optional array
        of that shape (any dtype) to fill instead of allocating."""
        return self.crop_array(self.grid, out)

    def crop_array(self, planes: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The agent-centred ``crop`` window of any map-aligned array ``planes`` (..., size, size),
        e.g. ``explored[None]``: shape (..., crop, crop), zeros off the map."""
        k, n = self.config.crop, self.config.size
        if planes.shape[-2:] != (n, n):
            raise ValueError(f"planes must end in the map's shape {(n, n)}, got {planes.shape}")
        shape = planes.shape[:-2] + (k, k)
        if out is None:
            out = np.zeros(shape, dtype=planes.dtype)
        else:
            if out.shape != shape:
                raise ValueError(f"out must have shape {shape}, got {out.shape}")
            out[...] = 0
        row, col = self.agent_cell()
        r0, c0 = row - k // 2, col - k // 2
        sr0, sr1 = max(r0, 0), min(r0 + k, n)
        sc0, sc1 = max(c0, 0), min(c0 + k, n)
        if sr0 < sr1 and sc0 < sc1:
            out[..., sr0 - r0:sr1 - r0, sc0 - c0:sc1 - c0] = planes[..., sr0:sr1, sc0:sc1]
        return out
