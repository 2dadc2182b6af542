"""Episode videos and frames: RGB | depth | semantic labels | top-down map, side by side.

The map panel is the agent's own map when ``agent.debug_state()`` gives one (keys ``"map"``: a
(25, S, S) array in the agent's map frame, channels as in SPEC.md section 5; ``"agent_cell"``
(r, c); ``"global_goal"`` and ``"local_goal"`` (r, c) or None; ``"path"`` (N, 2) cells or None),
else the ground-truth floor plan (``TopDownCanvas``) with the goal's view points. Every key is
optional and malformed values are skipped, so a half-built debug state never stops a run.
All panels are letterboxed to the same square, so a video keeps one frame size even when the
map source changes between frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from beyond.sim.categories import NUM_CATEGORIES
from beyond.sim.topdown import category_colours
from beyond.sim.visualize import TopDownCanvas, depth_image, instance_image, side_by_side

PANEL = 240  # frame height in pixels; the map panel is PANEL x PANEL

MAP_CHANNELS = NUM_CATEGORIES + 4  # 25
OBSTACLE_CH, OCCUPIED_CH, TRAJECTORY_CH, AGENT_CH = 0, NUM_CATEGORIES + 1, NUM_CATEGORIES + 2, NUM_CATEGORIES + 3

FREE = (250, 250, 250)
UNKNOWN = (205, 205, 205)
OBSTACLE = (95, 95, 95)
TRAJECTORY = (40, 90, 230)
AGENT = (220, 30, 30)
GLOBAL_GOAL = (20, 170, 40)
LOCAL_GOAL = (250, 150, 0)
PATH = (0, 190, 200)
TARGET = (255, 0, 255)


def labels_image(obs: dict) -> np.ndarray:
    """Ground-truth labels as colours: instance ids (``semantic``) or goal categories
    (``semantic_category``, category colours, black for none); black if neither sensor is on."""
    if "semantic" in obs:
        return instance_image(obs["semantic"])
    h, w = obs["rgb"].shape[:2]
    img = np.zeros((h, w, 3), dtype=np.uint8)
    if "semantic_category" in obs:
        lab = np.asarray(obs["semantic_category"]).reshape(h, w)
        ok = (lab >= 0) & (lab < NUM_CATEGORIES)
        img[ok] = category_colours()[lab[ok]]
    return img


def letterbox(img: np.ndarray, size: int = PANEL, fill=(0, 0, 0)) -> np.ndarray:
    """``img`` scaled (nearest neighbour) to fit a ``size`` x ``size`` square, centred."""
    h, w = img.shape[:2]
    scale = size / max(h, w)
    nh, nw = max(1, int(round(h * scale))), max(1, int(round(w * scale)))
    rows = np.minimum((np.arange(nh) / scale).astype(int), h - 1)
    cols = np.minimum((np.arange(nw) / scale).astype(int), w - 1)
    out = np.empty((size, size, 3), dtype=np.uint8)
    out[:] = fill
    r0, c0 = (size - nh) // 2, (size - nw) // 2
    out[r0:r0 + nh, c0:c0 + nw] = img[rows][:, cols]
    return out


def _cell(v, shape):
    try:
        r, c = int(round(float(v[0]))), int(round(float(v[1])))
    except (TypeError, ValueError, IndexError, KeyError):
        return None
    if 0 <= r < shape[0] and 0 <= c < shape[1]:
        return r, c
    return None


def _square(img, rc, radius, colour):
    r, c = rc
    img[max(r - radius, 0):r + radius + 1, max(c - radius, 0):c + radius + 1] = colour


def agent_map_image(state: dict, target: int | None = None, crop: bool = True,
                    min_crop: int = 80, margin: int = 20) -> np.ndarray | None:
    """The agent's map (``state["map"]``, 25 x S x S) as an RGB picture, or None if there is no
    usable map. Obstacles grey, categories in their colours, the target category magenta and
    thickened, the trajectory (channel 23) blue, the path cyan, the local goal orange, the global
    goal green, the agent red; with an ``"explored"`` (S, S) mask, unexplored cells light grey.
    ``crop``: only the square around what is drawn (at least ``min_crop`` cells, ``margin`` cells
    around it), so a large, mostly empty map stays readable."""
    m = state.get("map") if isinstance(state, dict) else None
    if m is None:
        return None
    try:
        m = np.asarray(m)
    except Exception:  # noqa: BLE001 - anything odd: no map panel
        return None
    if m.ndim != 3 or m.shape[0] < NUM_CATEGORIES + 1 or m.shape[1] < 2 or m.shape[2] < 2:
        return None
    shape = m.shape[1:]

    # What there is to draw, and the window that holds it.
    explored = state.get("explored")
    if explored is not None:
        try:
            explored = np.asarray(explored).reshape(shape) > 0
        except (TypeError, ValueError):
            explored = None
    path_cells = []
    if state.get("path") is not None:
        try:
            p = np.asarray(state["path"], dtype=float).reshape(-1, 2)
        except (TypeError, ValueError):
            p = np.zeros((0, 2))
        path_cells = [c for c in (_cell(rc, shape) for rc in p) if c is not None]
    goals = [(_cell(state[k], shape) if state.get(k) is not None else None, colour)
             for k, colour in (("local_goal", LOCAL_GOAL), ("global_goal", GLOBAL_GOAL))]
    agent = _cell(state["agent_cell"], shape) if state.get("agent_cell") is not None else None
    if agent is None and m.shape[0] > AGENT_CH and (m[AGENT_CH] > 0).any():
        agent = tuple(int(v) for v in np.argwhere(m[AGENT_CH] > 0)[0])
    content = np.any(m[:min(m.shape[0], AGENT_CH + 1)] > 0, axis=0)
    if explored is not None:
        content |= explored
    for c in [*path_cells, *(g for g, _ in goals if g is not None), *([agent] if agent else [])]:
        content[c] = True
    window = _window(content, min_crop, margin) if crop and content.any() else (0, 0, *shape)
    dot = max(1, max(window[2], window[3]) // 120)  # markers stay visible at PANEL pixels

    img = np.empty(shape + (3,), dtype=np.uint8)
    img[:] = FREE
    if explored is not None:
        img[~explored] = UNKNOWN
    img[m[OBSTACLE_CH] > 0] = OBSTACLE
    colours = category_colours()
    for k in range(NUM_CATEGORIES):
        img[m[k + 1] > 0] = colours[k]
    if m.shape[0] > TRAJECTORY_CH:
        img[m[TRAJECTORY_CH] > 0] = TRAJECTORY
    if target is not None and 0 <= int(target) < NUM_CATEGORIES:
        tmask = m[int(target) + 1] > 0
        if tmask.any():
            grown = tmask.copy()
            for dr in range(-dot, dot + 1):
                for dc in range(-dot, dot + 1):
                    grown |= np.roll(np.roll(tmask, dr, 0), dc, 1)
            img[grown] = TARGET
    for c in path_cells:
        _square(img, c, dot // 2, PATH)
    for g, colour in goals:
        if g is not None:
            _square(img, g, 2 * dot, colour)
    if agent is not None:
        _square(img, agent, 2 * dot, AGENT)
    top, left, h, w = window
    return img[top:top + h, left:left + w]


def _window(content: np.ndarray, min_size: int, margin: int) -> tuple[int, int, int, int]:
    """(top, left, side, side): the square around the True cells of ``content``, inside the map."""
    rows, cols = np.nonzero(content)
    r0, r1, c0, c1 = rows.min() - margin, rows.max() + margin + 1, cols.min() - margin, cols.max() + margin + 1
    h, w = content.shape
    side = int(min(max(r1 - r0, c1 - c0, min_size), h, w))
    rc, cc = (r0 + r1) // 2, (c0 + c1) // 2
    top = int(np.clip(rc - side // 2, 0, h - side))
    left = int(np.clip(cc - side // 2, 0, w - side))
    return top, left, side, side


class EpisodeFrames:
    """Builds the frames of one episode: call ``frame(obs, debug_state)`` after reset and after
    every step. ``env`` gives the ground-truth floor plan for the fallback map panel."""

    def __init__(self, env, height: int = PANEL):
        from beyond.sim.goals import view_point_array

        task = env.task
        self.task = task
        self.height = height
        self.canvas = TopDownCanvas(task.assets.scene, view_points=view_point_array(task.goals))
        self.target = int(task.target)

    def map_panel(self, debug_state: dict | None) -> np.ndarray:
        s = self.task.agent_state
        canvas = self.canvas.draw(s.position[0], s.position[2], s.yaw)  # always: keeps the trail
        img = agent_map_image(debug_state or {}, self.target) if debug_state else None
        return letterbox(canvas if img is None else img, self.height)

    def frame(self, obs: dict, debug_state: dict | None = None) -> np.ndarray:
        panels = [obs["rgb"], depth_image(obs["depth"]), labels_image(obs)]
        return side_by_side([*panels, self.map_panel(debug_state)], self.height)

    def trajectory_image(self) -> np.ndarray:
        """The ground-truth floor plan with the whole trajectory so far."""
        s = self.task.agent_state
        return self.canvas.draw(s.position[0], s.position[2], s.yaw)


class EpisodeVideo:
    """One MP4 per episode (imageio + ffmpeg, ``macro_block_size=1``; frames have even sizes)."""

    def __init__(self, path: str | Path, env, fps: int = 8):
        import imageio.v2 as imageio

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.frames = EpisodeFrames(env)
        self.count = 0
        self._writer = imageio.get_writer(self.path, fps=fps, macro_block_size=1)

    def add(self, obs: dict, debug_state: dict | None = None) -> None:
        self._writer.append_data(self.frames.frame(obs, debug_state))
        self.count += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def safe_debug_state(agent) -> dict:
    """``agent.debug_state()``, or ``{}`` if it fails or is not a dict (videos must not crash a run)."""
    try:
        state = agent.debug_state()
    except Exception:  # noqa: BLE001
        return {}
    return state if isinstance(state, dict) else {}
